//! `navmap`: where a body can walk in a 3DGS scene, from the scene's Gaussians alone (no mesh), as the AHA!
//! method's "Gaussian-aligned" navigation cues.
//!
//! 1. [`mod@align`]: up axis and floor plane from opacity-filtered centres (principal axes, sequential RANSAC planes
//!    scored by size and one-sidedness, a floor fit on the low side) and the scene-to-nav similarity: nav is z-up,
//!    metres, floor at z = 0 (the AMASS/DART frame).
//! 2. [`filter`]: floaters removed by opacity, by a robust statistical outlier test on k-nearest-neighbour
//!    distances (kiddo), and by size (huge thin Gaussians).
//! 3. [`grid`]: a top-down grid. A cell is blocked where a Gaussian's 2σ ellipsoid meets the body's height band
//!    (default 0.10-1.80 m) above it; it is floor where one meets the floor band (±0.10 m), closed over small gaps.
//!    The exact Euclidean distance transform (Felzenszwalb-Huttenlocher) gives the signed clearance to obstacles;
//!    the paper's d(u) is the distance from the cell's vertical body axis to the nearest Gaussian centre. A cell is
//!    walkable when it is floor, unblocked, and both distances exceed the body radius τ.
//! 4. [`route`]: A* (the `pathfinding` crate) on the walkable cells, 8-connected without corner cutting, octile
//!    costs plus a clearance penalty, then shortened to the fewest waypoints with walkable straight segments.
//! 5. [`ego`]: the DIMOS-style egocentric walkability grid (16 x 16 over ±0.8 m) in the agent's heading frame.
//! 6. [`volume`]: φ, a 3D signed distance to the scene on 4 cm voxels from below the floor to 2.2 m (occupancy of
//!    the 2σ ellipsoids, solid ground, enclosed interiors filled, exact 3D distance transform), trilinear with its
//!    gradient: the collision proxy of motion synthesis and contact refinement.
//! 7. [`seats`]: seats (horizontal supports at 0.35-0.65 m, big enough, free above, reachable, facing away from a
//!    backrest) and table-height surfaces, found from the Gaussians.
//!
//! [`pipeline::build`] runs these steps on a scene with [`NavParams`] ([`params`]) into a [`NavMap`] ([`map`]: the
//! grids and their queries); it is stored as the `aha.navmap` artifact ([`mod@file`], which also reads a map's
//! `scene_to_nav` alone for the stages that only place things in the scene); [`preview`] draws it. Procedural test
//! scenes live in `gs_core::procedural`. With the `clap` feature, `args` gives `NavArgs`: the build options as the
//! command line's arguments, turned into [`NavParams`].

#![deny(clippy::unwrap_used, clippy::expect_used, clippy::print_stdout)]

pub mod align;
#[cfg(feature = "clap")]
mod args;
pub mod ego;
pub mod file;
pub mod filter;
pub mod grid;
pub mod map;
pub mod params;
pub mod pipeline;
pub mod preview;
pub mod route;
pub mod seats;
pub mod volume;

use std::path::PathBuf;

pub use align::{Alignment, UpChoice, align};
#[cfg(feature = "clap")]
pub use args::NavArgs;
pub use filter::FilterCounts;
pub use grid::GridSpec;
pub use map::{MAX_FLOATERS_KEPT, NavMap, NavReport};
pub use params::{MAX_GRID_SIDE, NavParams};
pub use pipeline::{build, label_components};
pub use route::{Route, RouteOptions};
pub use seats::{Seat, SeatParams, Surface};
pub use volume::{SdfVolume, VolumeSpec};

/// Why a navmap could not be built or used.
#[derive(Debug, thiserror::Error)]
pub enum NavError {
    #[error("the scene has {count} Gaussians; a navmap needs at least 3")]
    TooFewGaussians { count: usize },
    #[error(
        "all {input} Gaussians were removed as floaters ({low_opacity} below opacity {min_opacity}, {isolated} isolated, {huge} huge); lower --min-opacity, raise --outlier-sigma or --max-sigma, or check --metres-per-unit"
    )]
    OnlyFloaters { input: usize, low_opacity: usize, isolated: usize, huge: usize, min_opacity: f32 },
    #[error("degenerate scene: {0}")]
    Degenerate(String),
    #[error("invalid parameter: {0}")]
    Parameter(String),
    #[error(
        "the grid would be {width} x {height} cells ({extent_x:.1} x {extent_y:.1} m at {cell} m); the limit is {limit} cells a side: raise --cell or check --metres-per-unit"
    )]
    GridTooLarge { width: usize, height: usize, extent_x: f64, extent_y: f64, cell: f64, limit: usize },
    #[error("{which} ({x:.3}, {y:.3}) is outside the map, which covers x {xmin:.2}..{xmax:.2}, y {ymin:.2}..{ymax:.2}")]
    OutsideMap { which: &'static str, x: f64, y: f64, xmin: f64, xmax: f64, ymin: f64, ymax: f64 },
    #[error("{which} ({x:.3}, {y:.3}) is not walkable ({why}); the nearest walkable point is ({nx:.3}, {ny:.3})")]
    NotWalkable { which: &'static str, x: f64, y: f64, why: &'static str, nx: f64, ny: f64 },
    #[error("{which} ({x:.3}, {y:.3}) is not walkable ({why}) and the map has no walkable cell")]
    NothingWalkable { which: &'static str, x: f64, y: f64, why: &'static str },
    #[error("no route: the goal ({gx:.3}, {gy:.3}) cannot be reached from ({sx:.3}, {sy:.3}); they are in separate walkable regions")]
    Unreachable { sx: f64, sy: f64, gx: f64, gy: f64 },
    #[error(transparent)]
    Artifact(#[from] gs_core::ArtifactError),
    #[error("{path}: {why}")]
    File { path: PathBuf, why: String },
    /// An output could not be written; the message names the file.
    #[error("{0}")]
    Write(std::io::Error),
}
