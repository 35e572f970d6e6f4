//! `motion-latent`: the DART latent motion model (Zhao et al., "DartControl", ICLR 2025): 10-frame motion
//! primitives (2 history + 8 future frames of 12 + 12J features), a transformer VAE over them, a latent denoiser with
//! a 10-step cosine schedule and classifier-free guidance, and autoregressive rollout with re-canonicalisation.
//! Layouts and maths follow `shared/reference/dart_motion.md`, which cites DART's files line by line.
//!
//! - [`pt`]: PyTorch checkpoints (zip `torch.save` archives and the legacy stream format) read without Python,
//!   building only tensors and dicts; [`config`]: `args_read.yaml`, strict key/shape checks, random weights.
//! - [`nn`], [`model`]: the VAE encoder and decoder and the denoiser in f32 with PyTorch's exact layer semantics
//!   (batched; weights packed in 32-output panels, each panel read once per pass); [`kernels`]: the AVX-512 /
//!   AVX2 / portable micro-kernels of those products, chosen by `gs_core::cpu`; [`diffusion`]: cosine schedule,
//!   DDIM/DDPM, classifier-free guidance.
//! - [`grad`]: hand-written reverse mode of that f32 chain with respect to the start noises and the history (the
//!   fast path for latent optimisation); [`snippet`]: the same through K chained primitives (re-canonicalisation
//!   included), for optimising a transition's start noises jointly.
//! - [`geometry`]: the 12 + 12J feature layout, pytorch3d 6D, canonical frames, world transform and
//!   re-canonicalisation; [`rollout`]: primitives chained into world frames and `motion.npz`.
//! - [`diff`]: the same chain on burn tensors with reverse-mode autodiff, for optimising the start noises.
//! - [`prompts`]: text-embedding tables and DART's prompt scripts; [`store`]: the project's model folder;
//!   [`default_model`]: the embedded default model, unpacked to a cache folder, and any model folder loaded for
//!   rollouts ([`default_model::load`]).
//!
//! - [`labels`]: the labels file of a training set and the per-frame labelling rules; [`train`]: datasets of
//!   canonical primitives, the VAE and denoiser training steps (burn with trainable leaves, AdamW), DART's scheduled
//!   rollout training and MDM's foot-contact loss; [`trainer`]: a whole run (stages, standing seed, model folder)
//!   with progress events; [`checkpoint`]: the resumable training state.
//! - [`quality`]: skating, penetration, floating, jerk and speed of motions; [`evaluate`]: a model against
//!   held-out real clips (`aha evaluate-model`).
//! - [`script`]: motion scripts (`script.toml`: walk, sit, stay, stand, reach, turn, idle, stop) resolved against a
//!   navmap (`navmap.bin`, read through the `navmap` crate) into a checked plan of routes and action points.
//! - [`scene`]: a plan rolled out in a scene, each primitive's start noise chosen by latent optimisation (route
//!   following, sit / stand / reach / stop transitions against the navmap's clearance and φ); its files: the step
//!   driver and options (`scene/mod.rs`), the joint losses (`scene/loss.rs`), the optimised rollout (`scene/synth.rs`),
//!   and the push-out after it (`scene/push.rs`: smooth per-frame translations of the whole body, by Gauss-Newton
//!   over all frames, that take every joint out of φ).
//! - [`visit`]: the visit script of a generated furnished room (door → sofa → sit → stand → reach), for the demo and
//!   experiments.
//! - [`scene_eval`]: how a scripted motion went in its scene (`aha eval`): each step against its target by issue 16's
//!   rules (walk goal, seated 1 s, standing, reach), the deepest joint in the scene, skating on the walks, jerk.
//! - [`policy`]: the locomotion policy (DART's reach-location network, `dart_motion.md` §2.1, plus an encoder of
//!   DIMOS's egocentric walkability grid), forward, hand-written reverse mode, Gaussian actions, DART state dicts;
//!   [`locomotion`]: its environment (batches of agents walking A* routes waypoint by waypoint in procedural rooms
//!   and corridors, one batched primitive per step, DART's rewards plus collision); [`ppo`]: PPO (cleanRL's
//!   algorithm as DART trains with it) with exact resume; [`policy_train`]: rooms, a whole training run, and walks
//!   on held-out rooms against the optimisation controller (`aha train-policy`, `aha evaluate-policy`). The
//!   policy plugs into [`scene`] as [`scene::Controller::Policy`].
//! - [`seam`]: the inference-time seam blend (each decoded primitive's first shown frames faded onto the history
//!   carried on, planted feet held, the model's own history untouched; on by default, `--no-seam-blend`).
//! - [`error`]: [`MotionError`], the one error type of the crate.
//!
//! Not implemented: the `use_predicted_joints = False` branch (needs SMPL-X).

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

pub mod checkpoint;
pub mod config;
pub mod default_model;
pub mod diff;
pub mod diffusion;
pub mod error;
pub mod evaluate;
pub mod geometry;
pub mod grad;
pub mod kernels;
pub mod labels;
pub mod locomotion;
pub mod model;
pub mod nn;
pub mod policy;
pub mod policy_train;
pub mod ppo;
pub mod prompts;
pub mod pt;
pub mod quality;
pub mod rollout;
pub mod scene;
pub mod scene_eval;
pub mod script;
pub mod seam;
pub mod snippet;
pub mod store;
pub mod train;
pub mod trainer;
pub mod visit;

pub use error::{MotionError, Result};
