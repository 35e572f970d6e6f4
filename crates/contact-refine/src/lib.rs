//! `contact-refine`: AHA's fourth stage, "Differentiable Contact Refinement in 3DGS" (Mir et al., ICLR 2026,
//! Sec. 3.3). A naive composite of posed human Gaussians and scene Gaussians sinks feet into floors, floats above
//! seats and slides; the refinement moves a sparse set of human Gaussians by small per-frame translations so
//! contacts touch the scene and nothing else penetrates it, never touching the body mesh. `refined_gaussians.bin`
//! has the track format of `posed_gaussians.bin`, so "refinement on vs off" is rendering one or the other.
//!
//! - Contact parts (each sole, the seat, each palm) are chosen on the body by rule and lifted to the canonical
//!   Gaussians by nearest neighbour (`gs_avatar::parts`; stored in `avatar.bin`).
//! - [`detect`]: contact frames from joint kinematics, the paper's `|v^z| < τ_v ∧ a^z < τ_a` plus a height gate;
//!   or the `contacts` of `motion.npz` when it has them (so contacts can be edited).
//! - [`proximity`]: the paper's soft distance `d_β(x) = −(1/β) log Σ_j exp(−β‖x − μ_j‖)` over the scene centres
//!   the navmap kept (same floater filters), with its gradient, summed over the centres a k-d tree finds within a
//!   margin that bounds what the dropped ones change.
//! - [`mod@refine`]: the energy — snap to the nearest scene centre, `d_β²` at contact, `max(0, r − d_β)²` elsewhere,
//!   `‖T‖²`, temporal smoothness, plus a penetration term on the navmap's φ — per Gaussian as the paper
//!   ([`refine::Mode::Paper`]) or per part with a smooth spread to its neighbours ([`refine::Mode::Spread`], the
//!   default), solved by [`solve`] (Gauss-Newton, block-tridiagonal over frames) to a step tolerance; its per-frame
//!   terms and the spread weights are built in `refine/problem.rs`.
//! - `apply`: the solved translations applied frame by frame, measured and written.
//! - [`metrics`]: penetration, contact distance, sliding, tearing and displacement of the input and output tracks.
//! - [`error`]: [`RefineError`], naming the file at fault.

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

mod apply;
pub mod detect;
pub mod error;
pub mod metrics;
pub mod proximity;
pub mod refine;
pub mod solve;

pub use error::RefineError;
pub use refine::{InputPaths, Inputs, Mode, RefineParams, Report, measure, refine};
