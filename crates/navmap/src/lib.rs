//! `navmap`: where a body can walk in a 3DGS scene, from the scene's Gaussians alone (no mesh), as the AHA!
//! method's "Gaussian-aligned" navigation cues.
//!
//! 1. [`align`]: up axis and floor plane from opacity-filtered centres (principal axes, sequential RANSAC planes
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
//!
//! [`NavMap`] is stored as the `aha.navmap` artifact (see [`file`]); [`preview`] draws it.

pub mod align;
pub mod ego;
pub mod file;
pub mod filter;
pub mod grid;
pub mod preview;
pub mod route;
pub mod synthetic;

use std::path::PathBuf;

use glam::{DQuat, DVec3};
use gs_core::{GaussianCloud, Similarity};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

pub use align::{Alignment, UpChoice, align};
pub use filter::FilterCounts;
pub use grid::GridSpec;
pub use route::{Route, RouteOptions};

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
}

/// Everything that shapes a navmap; stored in the artifact so a map can be rebuilt.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NavParams {
    pub up: UpChoice,
    pub metres_per_unit: f64,
    pub min_opacity: f32,
    /// Neighbours in the isolation test (0 turns it off).
    pub outlier_k: usize,
    /// Robust standard deviations above the median log kNN distance that make a centre isolated.
    pub outlier_sigma: f64,
    /// Gaussians with a standard deviation above this (metres) along any axis are dropped as huge.
    pub max_sigma_m: f64,
    pub cell_m: f64,
    pub band_low_m: f64,
    pub band_high_m: f64,
    /// Half-height of the floor band around z = 0.
    pub floor_band_m: f64,
    /// Radius of the closing that fills small gaps in the floor.
    pub floor_close_m: f64,
    /// Body radius τ.
    pub radius_m: f64,
    /// Treat every cell as floor (for captures whose floor was not reconstructed).
    pub assume_floor: bool,
    /// Border added around the scene's extent.
    pub margin_m: f64,
    pub seed: u64,
}

impl serde::Serialize for UpChoice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> serde::Deserialize<'de> for UpChoice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        parse_up_text(&s).map_err(serde::de::Error::custom)
    }
}

/// An up choice as written by `Display`: a named axis, `auto`, or `(x, y, z)`.
fn parse_up_text(s: &str) -> Result<UpChoice, String> {
    if let Ok(u) = s.parse::<UpChoice>() {
        return Ok(u);
    }
    let v: Vec<f64> = s
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("up `{s}`: {e}"))?;
    match v.as_slice() {
        [x, y, z] if (x * x + y * y + z * z) > 0.0 => Ok(UpChoice::Axis(DVec3::new(*x, *y, *z).normalize())),
        _ => Err(format!("up `{s}` is not an axis")),
    }
}

impl Default for NavParams {
    fn default() -> Self {
        NavParams {
            up: UpChoice::Auto,
            metres_per_unit: 1.0,
            min_opacity: 0.1,
            outlier_k: 8,
            outlier_sigma: 4.0,
            max_sigma_m: 0.5,
            cell_m: 0.05,
            band_low_m: 0.10,
            band_high_m: 1.80,
            floor_band_m: 0.10,
            floor_close_m: 0.10,
            radius_m: 0.25,
            assume_floor: false,
            margin_m: 0.5,
            seed: 0,
        }
    }
}

/// The most cells along either side of the grid.
pub const MAX_GRID_SIDE: usize = 8192;

impl NavParams {
    /// [`NavMap::body_distance`] is exact below this (τ + one cell) and holds this value beyond.
    pub fn body_distance_cap(&self) -> f64 {
        self.radius_m + self.cell_m
    }

    pub fn validate(&self) -> Result<(), NavError> {
        let positive = [
            ("--metres-per-unit", self.metres_per_unit),
            ("--cell", self.cell_m),
            ("--radius", self.radius_m),
            ("--max-sigma", self.max_sigma_m),
            ("--floor-band", self.floor_band_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(NavError::Parameter(format!("{name} must be a positive number, not {v}")));
            }
        }
        for (name, v) in [("--floor-close", self.floor_close_m), ("--margin", self.margin_m), ("--outlier-sigma", self.outlier_sigma)] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(NavError::Parameter(format!("{name} must be zero or positive, not {v}")));
            }
        }
        if !(self.min_opacity.is_finite() && (0.0..1.0).contains(&self.min_opacity)) {
            return Err(NavError::Parameter(format!("--min-opacity must be in [0, 1), not {}", self.min_opacity)));
        }
        if !(self.band_low_m.is_finite() && self.band_high_m.is_finite() && self.band_low_m >= 0.0 && self.band_high_m > self.band_low_m) {
            return Err(NavError::Parameter(format!(
                "the body band must satisfy 0 <= low < high, not {}..{} m",
                self.band_low_m, self.band_high_m
            )));
        }
        Ok(())
    }
}

/// A built navigation map. Grids are row-major `[spec.height, spec.width]`.
#[derive(Clone, Debug)]
pub struct NavMap {
    pub scene_to_nav: Similarity,
    pub spec: GridSpec,
    /// Floor support after closing (1 = floor).
    pub floor: Vec<u8>,
    /// 1 where Gaussians occupy the body band.
    pub blocked: Vec<u8>,
    /// 1 where a body of radius τ can stand.
    pub walkable: Vec<u8>,
    /// Signed distance to the blocked cells (metres; negative inside).
    pub clearance: Vec<f32>,
    /// d(u): distance from the cell's body axis to the nearest kept Gaussian centre (metres), capped at
    /// [`NavParams::body_distance_cap`] (τ + one cell: beyond it the value only says "farther than the cap").
    pub body_distance: Vec<f32>,
    /// Walkable component label per cell (0 = not walkable), 4-connected (the same reachability as 8-connected
    /// moves without corner cutting).
    pub components: Vec<u32>,
    /// Nav xy of the Gaussians the filters removed (at most [`MAX_FLOATERS_KEPT`]), for previews.
    pub floaters_xy: Vec<[f32; 2]>,
    pub params: NavParams,
    pub report: NavReport,
}

/// At most this many removed floaters are kept for the preview.
pub const MAX_FLOATERS_KEPT: usize = 200_000;

/// What the build found, for people and scripts.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NavReport {
    pub counts: FilterCounts,
    /// `+y`, `-z`, or the vector.
    pub up_axis: String,
    pub up_scene: [f64; 3],
    pub up_method: String,
    pub floor_found: bool,
    pub floor_inlier_share: f64,
    /// The floor plane `up · p = floor_offset_scene` in scene units.
    pub floor_offset_scene: f64,
    pub height_m: f64,
    /// Isolation threshold (mean kNN distance, scene units).
    pub isolation_threshold: f64,
    pub floor_cells: usize,
    pub blocked_cells: usize,
    pub walkable_cells: usize,
    pub warnings: Vec<String>,
}

/// Scene Gaussians mapped into the nav frame (centres, covariances, metres).
fn to_nav(cloud: &GaussianCloud, keep: &[u32], s: &Similarity) -> grid::NavGaussians {
    let rot = s.rotation;
    let scale = s.scale;
    let (centres, covariances): (Vec<[f32; 3]>, Vec<[f32; 6]>) = keep
        .par_iter()
        .map(|&i| {
            let i = i as usize;
            let p = cloud.positions[i];
            let c = s.apply_point(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
            let [w, x, y, z] = cloud.rotations[i];
            let q = rot * DQuat::from_xyzw(x as f64, y as f64, z as f64, w as f64).normalize();
            let m = glam::DMat3::from_quat(q);
            let sd = cloud.log_scales[i].map(|l| ((l as f64).exp() * scale).max(1e-4));
            let a = [m.x_axis * sd[0], m.y_axis * sd[1], m.z_axis * sd[2]];
            let cov = |r: usize, col: usize| a.iter().map(|v| v[r] * v[col]).sum::<f64>() as f32;
            (c.as_vec3().to_array(), [cov(0, 0), cov(0, 1), cov(0, 2), cov(1, 1), cov(1, 2), cov(2, 2)])
        })
        .unzip();
    grid::NavGaussians { centres, covariances }
}

/// Label 4-connected components of `mask` (labels from 1; 0 = not in the mask).
pub fn label_components(mask: &[u8], width: usize, height: usize) -> Vec<u32> {
    let mut label = vec![0u32; mask.len()];
    let mut next = 0u32;
    let mut stack = Vec::new();
    for start in 0..mask.len() {
        if mask[start] == 0 || label[start] != 0 {
            continue;
        }
        next += 1;
        label[start] = next;
        stack.push(start);
        while let Some(i) = stack.pop() {
            let (x, y) = (i % width, i / width);
            let mut visit = |j: usize| {
                if mask[j] != 0 && label[j] == 0 {
                    label[j] = next;
                    stack.push(j);
                }
            };
            if x > 0 {
                visit(i - 1);
            }
            if x + 1 < width {
                visit(i + 1);
            }
            if y > 0 {
                visit(i - width);
            }
            if y + 1 < height {
                visit(i + width);
            }
        }
    }
    label
}

/// d(u) for every cell, capped at `cap`: the distance from the vertical segment `z ∈ [lo, hi]` above the cell
/// centre to the nearest centre. Centres within the height range are searched in 2-D (horizontal distance), those
/// below and above in 3-D from the segment's end points; the minimum of the three is exact below `cap`. Only
/// centres within `cap` of the segment's height range can matter, so only those are indexed, and every search is
/// bounded by `cap`, which keeps empty floor cheap.
fn body_distances(spec: &GridSpec, centres: &[[f32; 3]], lo: f64, hi: f64, cap: f64) -> Result<Vec<f32>, NavError> {
    let mut mid: Vec<[f32; 2]> = Vec::new();
    let mut below: Vec<[f32; 3]> = Vec::new();
    let mut above: Vec<[f32; 3]> = Vec::new();
    for c in centres {
        let z = c[2] as f64;
        if z < lo - cap || z > hi + cap {
            continue;
        }
        if z < lo {
            below.push(*c);
        } else if z > hi {
            above.push(*c);
        } else {
            mid.push([c[0], c[1]]);
        }
    }
    let index_err = |e| NavError::Degenerate(format!("cannot index the Gaussian centres: {e}"));
    let t_mid: Option<ImmutableKdTree<f32, 2>> =
        if mid.is_empty() { None } else { Some(ImmutableKdTree::new_from_slice(&mid).map_err(index_err)?) };
    let t_below: Option<ImmutableKdTree<f32, 3>> =
        if below.is_empty() { None } else { Some(ImmutableKdTree::new_from_slice(&below).map_err(index_err)?) };
    let t_above: Option<ImmutableKdTree<f32, 3>> =
        if above.is_empty() { None } else { Some(ImmutableKdTree::new_from_slice(&above).map_err(index_err)?) };
    // Cells farther than `cap` (horizontally) from every indexed centre keep the cap without a search: the
    // distance from a cell centre to a centre in cell c is at least the distance between the cell centres minus
    // half a cell diagonal.
    let mut occupied = vec![false; spec.len()];
    for c in mid.iter().map(|m| [m[0], m[1]]).chain(below.iter().chain(&above).map(|c| [c[0], c[1]])) {
        if let Some((ix, iy)) = spec.cell_of(c[0] as f64, c[1] as f64) {
            occupied[iy * spec.width + ix] = true;
        }
    }
    let near = grid::squared_distance_to(&occupied, spec.width, spec.height);
    let reach = ((cap / spec.cell + std::f64::consts::FRAC_1_SQRT_2).powi(2)) as f32;
    let cap2 = (cap * cap) as f32;
    let one = std::num::NonZero::<usize>::MIN;
    let mut out = vec![cap as f32; spec.len()];
    out.par_chunks_mut(spec.width).enumerate().for_each(|(iy, row)| {
        for (ix, o) in row.iter_mut().enumerate() {
            if near[iy * spec.width + ix] > reach {
                continue;
            }
            let [x, y] = spec.centre(ix, iy);
            let (x, y) = (x as f32, y as f32);
            let mut best = cap2;
            if let Some(t) = &t_mid
                && let Some(h) = t.query(&[x, y]).nearest_n::<SquaredEuclidean<f32>>(one).within(best).execute().first()
            {
                best = best.min(h.distance);
            }
            if let Some(t) = &t_below
                && let Some(h) = t.query(&[x, y, lo as f32]).nearest_n::<SquaredEuclidean<f32>>(one).within(best).execute().first()
            {
                best = best.min(h.distance);
            }
            if let Some(t) = &t_above
                && let Some(h) = t.query(&[x, y, hi as f32]).nearest_n::<SquaredEuclidean<f32>>(one).within(best).execute().first()
            {
                best = best.min(h.distance);
            }
            *o = best.sqrt();
        }
    });
    Ok(out)
}

/// Stage timings printed to stderr when `AHA_NAVMAP_PROFILE` is set.
struct Profile {
    on: bool,
    last: std::time::Instant,
    stages: Vec<(&'static str, f64)>,
}

impl Profile {
    fn new() -> Self {
        Profile { on: std::env::var_os("AHA_NAVMAP_PROFILE").is_some(), last: std::time::Instant::now(), stages: Vec::new() }
    }

    fn mark(&mut self, stage: &'static str) {
        if self.on {
            let now = std::time::Instant::now();
            self.stages.push((stage, (now - self.last).as_secs_f64() * 1e3));
            self.last = now;
        }
    }

    fn print(&self) {
        if self.on {
            let parts: Vec<String> = self.stages.iter().map(|(n, t)| format!("{n} {t:.1}")).collect();
            eprintln!("navmap profile (ms): {}", parts.join(", "));
        }
    }
}

/// Build a navmap from a scene.
pub fn build(cloud: &GaussianCloud, params: &NavParams) -> Result<NavMap, NavError> {
    params.validate()?;
    let mut profile = Profile::new();
    let input = cloud.len();
    if input < 3 {
        return Err(NavError::TooFewGaussians { count: input });
    }
    let min_logit = gs_core::cloud::logit(params.min_opacity, 1e-7);
    let (opaque, mut removed): (Vec<u32>, Vec<u32>) =
        (0..input as u32).partition(|&i| params.min_opacity <= 0.0 || cloud.opacity_logits[i as usize] >= min_logit);
    let low_opacity = removed.len();
    let opaque_centres: Vec<[f32; 3]> = opaque.iter().map(|&i| cloud.positions[i as usize]).collect();
    profile.mark("opacity");
    let (isolated, isolation_threshold) = filter::isolated(&opaque_centres, params.outlier_k, params.outlier_sigma)?;
    profile.mark("isolation");
    let mut keep: Vec<u32> = Vec::with_capacity(opaque.len());
    for (k, &i) in opaque.iter().enumerate() {
        if isolated[k] { removed.push(i) } else { keep.push(i) }
    }
    let isolated_count = opaque.len() - keep.len();
    let floaters_error =
        |huge| NavError::OnlyFloaters { input, low_opacity, isolated: isolated_count, huge, min_opacity: params.min_opacity };
    if keep.len() < 3 {
        return Err(floaters_error(0));
    }
    let kept_centres: Vec<[f32; 3]> = keep.iter().map(|&i| cloud.positions[i as usize]).collect();
    let alignment = align(&kept_centres, params.up, params.metres_per_unit, params.seed)?;
    let s = alignment.scene_to_nav;
    profile.mark("align");

    // Huge Gaussians, measured in metres.
    let max_log = (params.max_sigma_m / params.metres_per_unit).ln() as f32;
    let before_huge = keep.len();
    keep.retain(|&i| {
        let big = cloud.log_scales[i as usize].iter().any(|&l| l > max_log);
        if big {
            removed.push(i);
        }
        !big
    });
    let huge = before_huge - keep.len();
    if keep.len() < 3 {
        return Err(floaters_error(huge));
    }
    let g = to_nav(cloud, &keep, &s);
    profile.mark("to_nav");

    // Grid over the 0.1-99.9% horizontal extent of the kept centres plus a margin.
    let q = |axis: usize, p: f64| {
        let mut v: Vec<f32> = g.centres.iter().map(|c| c[axis]).collect();
        gs_core::cloud::quantile(&mut v, p) as f64
    };
    let (x0, x1, y0, y1) = (q(0, 0.001), q(0, 0.999), q(1, 0.001), q(1, 0.999));
    let cell = params.cell_m;
    let origin = [((x0 - params.margin_m) / cell).floor() * cell, ((y0 - params.margin_m) / cell).floor() * cell];
    let width = (((x1 + params.margin_m - origin[0]) / cell).ceil() as usize).max(1);
    let height = (((y1 + params.margin_m - origin[1]) / cell).ceil() as usize).max(1);
    if width > MAX_GRID_SIDE || height > MAX_GRID_SIDE {
        return Err(NavError::GridTooLarge { width, height, extent_x: x1 - x0, extent_y: y1 - y0, cell, limit: MAX_GRID_SIDE });
    }
    let spec = GridSpec { origin, cell, width, height };
    let (hits, floor_hits) =
        grid::footprints(&spec, &g, (params.band_low_m, params.band_high_m), (-params.floor_band_m, params.floor_band_m));
    profile.mark("footprints");
    let blocked_mask: Vec<bool> = hits.iter().map(|&h| h > 0).collect();
    let floor_mask: Vec<bool> = if params.assume_floor {
        vec![true; spec.len()]
    } else {
        let raw: Vec<bool> = floor_hits.iter().map(|&h| h > 0).collect();
        grid::close(&raw, width, height, params.floor_close_m / cell)
    };
    let clearance = grid::signed_clearance(&blocked_mask, width, height, cell);
    profile.mark("floor+edt");
    let seg_lo = params.band_low_m + params.radius_m;
    let seg_hi = (params.band_high_m - params.radius_m).max(seg_lo);
    let body_distance = body_distances(&spec, &g.centres, seg_lo, seg_hi, params.body_distance_cap())?;
    profile.mark("d(u)");
    let tau = params.radius_m as f32;
    let walkable: Vec<u8> =
        (0..spec.len()).map(|i| (floor_mask[i] && !blocked_mask[i] && clearance[i] > tau && body_distance[i] > tau) as u8).collect();
    let components = label_components(&walkable, width, height);

    let mut floaters_xy: Vec<[f32; 2]> = Vec::new();
    let step = removed.len().div_ceil(MAX_FLOATERS_KEPT).max(1);
    removed.sort_unstable();
    for &i in removed.iter().step_by(step) {
        let p = cloud.positions[i as usize];
        let c = s.apply_point(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        floaters_xy.push([c.x as f32, c.y as f32]);
    }
    profile.mark("walkable+labels");
    profile.print();
    let counts = FilterCounts { input, low_opacity, isolated: isolated_count, huge, kept: keep.len() };
    let report = NavReport {
        counts,
        up_axis: align::axis_name(alignment.up_scene),
        up_scene: alignment.up_scene.to_array(),
        up_method: alignment.method.clone(),
        floor_found: alignment.floor_found,
        floor_inlier_share: alignment.floor_inlier_share,
        floor_offset_scene: alignment.floor_offset_scene,
        height_m: alignment.height_m,
        isolation_threshold,
        floor_cells: floor_mask.iter().filter(|&&f| f).count(),
        blocked_cells: blocked_mask.iter().filter(|&&b| b).count(),
        walkable_cells: walkable.iter().filter(|&&w| w != 0).count(),
        warnings: alignment.warnings.clone(),
    };
    Ok(NavMap {
        scene_to_nav: s,
        spec,
        floor: floor_mask.iter().map(|&b| b as u8).collect(),
        blocked: blocked_mask.iter().map(|&b| b as u8).collect(),
        walkable,
        clearance,
        body_distance,
        components,
        floaters_xy,
        params: params.clone(),
        report,
    })
}

impl NavMap {
    /// The scene's signed-distance proxy at nav `(x, y)`: the bilinearly interpolated clearance to obstacles
    /// (metres, negative inside) and its gradient. For the motion collision loss and contact refinement.
    pub fn sdf(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        grid::bilinear(&self.spec, &self.clearance, x, y)
    }

    /// Whether a body centred at nav `(x, y)` can stand there.
    pub fn is_walkable(&self, x: f64, y: f64) -> bool {
        self.spec.cell_of(x, y).is_some_and(|(ix, iy)| self.walkable[iy * self.spec.width + ix] != 0)
    }

    /// Why the cell `i` is not walkable, in words.
    pub fn why_not_walkable(&self, i: usize) -> &'static str {
        if self.blocked[i] != 0 {
            "inside an obstacle"
        } else if self.floor[i] == 0 {
            "no captured floor there"
        } else {
            "closer than the body radius to an obstacle"
        }
    }

    /// The centre of the walkable cell nearest to nav `(x, y)`, if any.
    pub fn nearest_walkable(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let s = &self.spec;
        let mut best: Option<(f64, [f64; 2])> = None;
        for iy in 0..s.height {
            for ix in 0..s.width {
                if self.walkable[iy * s.width + ix] == 0 {
                    continue;
                }
                let c = s.centre(ix, iy);
                let d = (c[0] - x).powi(2) + (c[1] - y).powi(2);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, c));
                }
            }
        }
        best.map(|b| b.1)
    }
}
