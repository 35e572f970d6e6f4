//! [`build`]: the navmap pipeline, from a scene's Gaussians to a [`NavMap`] — opacity filter, isolation test,
//! alignment (up axis, floor, scale), huge-Gaussian filter, the grid (footprints of the 2σ ellipsoids in the body
//! and floor bands, floor closing, signed clearance by the exact distance transform), d(u) to the nearest centre,
//! walkability and its connected components. `AHA_NAVMAP_PROFILE=1` prints the time of each stage.

use glam::{DQuat, DVec3};
use gs_core::{GaussianCloud, Similarity};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::params::MAX_SDF_VOXELS;
use crate::volume::{SdfVolume, VolumeSpec};
use crate::{FilterCounts, GridSpec, MAX_FLOATERS_KEPT, MAX_GRID_SIDE, NavError, NavMap, NavParams, NavReport, align, filter, grid};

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

/// What the floater filters kept and removed (indices into the scene cloud).
pub struct FloaterFilter {
    /// Kept by all three filters: the scene Gaussians every stage uses.
    pub keep: Vec<u32>,
    /// Kept by the opacity and isolation filters (what the alignment is fitted to).
    pub before_huge: Vec<u32>,
    pub removed: Vec<u32>,
    pub low_opacity: usize,
    pub isolated: usize,
    pub huge: usize,
    pub isolation_threshold: f64,
}

/// The floater filters of the navmap, in order: opacity below `min_opacity`, the isolation test on the opaque
/// centres, then Gaussians larger than `max_sigma_m` (in metres through `metres_per_unit`). Contact refinement
/// uses the same filters so it sees the scene the navmap saw.
pub fn filter_floaters(cloud: &GaussianCloud, params: &NavParams) -> Result<FloaterFilter, NavError> {
    let input = cloud.len();
    if input < 3 {
        return Err(NavError::TooFewGaussians { count: input });
    }
    let min_logit = gs_core::cloud::logit(params.min_opacity, 1e-7);
    let (opaque, mut removed): (Vec<u32>, Vec<u32>) =
        (0..input as u32).partition(|&i| params.min_opacity <= 0.0 || cloud.opacity_logits[i as usize] >= min_logit);
    let low_opacity = removed.len();
    let opaque_centres: Vec<[f32; 3]> = opaque.iter().map(|&i| cloud.positions[i as usize]).collect();
    let (isolated, isolation_threshold) = filter::isolated(&opaque_centres, params.outlier_k, params.outlier_sigma)?;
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
    let before_huge = keep.clone();
    // Huge Gaussians, measured in metres.
    let max_log = (params.max_sigma_m / params.metres_per_unit).ln() as f32;
    keep.retain(|&i| {
        let big = cloud.log_scales[i as usize].iter().any(|&l| l > max_log);
        if big {
            removed.push(i);
        }
        !big
    });
    let huge = before_huge.len() - keep.len();
    if keep.len() < 3 {
        return Err(floaters_error(huge));
    }
    Ok(FloaterFilter { keep, before_huge, removed, low_opacity, isolated: isolated_count, huge, isolation_threshold })
}

/// Build a navmap from a scene.
pub fn build(cloud: &GaussianCloud, params: &NavParams) -> Result<NavMap, NavError> {
    params.validate()?;
    let mut profile = Profile::new();
    let input = cloud.len();
    if input < 3 {
        return Err(NavError::TooFewGaussians { count: input });
    }
    let f = filter_floaters(cloud, params)?;
    profile.mark("opacity+isolation");
    let kept_centres: Vec<[f32; 3]> = f.before_huge.iter().map(|&i| cloud.positions[i as usize]).collect();
    let alignment = align(&kept_centres, params.up, params.metres_per_unit, params.seed)?;
    let s = alignment.scene_to_nav;
    profile.mark("align");
    let FloaterFilter { keep, mut removed, low_opacity, isolated: isolated_count, huge, isolation_threshold, .. } = f;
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
    let (seats, surfaces) = crate::seats::find(&spec, &g.centres, &walkable, &params.seats);
    profile.mark("seats");

    let mut floaters_xy: Vec<[f32; 2]> = Vec::new();
    let step = removed.len().div_ceil(MAX_FLOATERS_KEPT).max(1);
    removed.sort_unstable();
    for &i in removed.iter().step_by(step) {
        let p = cloud.positions[i as usize];
        let c = s.apply_point(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        floaters_xy.push([c.x as f32, c.y as f32]);
    }
    profile.mark("walkable+labels");
    let mut warnings = alignment.warnings.clone();
    let sdf = (params.sdf_voxel_m > 0.0).then(|| {
        let (spec3, coarsened) = volume_spec(&spec, params);
        if coarsened {
            warnings.push(format!(
                "the φ volume was coarsened to {:.3} m voxels (at most {MAX_SDF_VOXELS} voxels; --sdf-voxel asked {} m)",
                spec3.voxel, params.sdf_voxel_m
            ));
        }
        let floor_column = |ix: usize, iy: usize| {
            let [x, y, _] = spec3.centre(ix, iy, 0);
            spec.cell_of(x, y).is_some_and(|(cx, cy)| floor_mask[cy * spec.width + cx])
        };
        // Floor support (thin Gaussians lying in the floor band) is the exact plane z = 0, not voxels.
        let is_floor =
            |c: &[f32; 3], s: &[f32; 6]| (c[2] as f64).abs() <= params.floor_band_m && 2.0 * (s[5] as f64).sqrt() <= params.floor_band_m;
        let (centres, covariances) = g.centres.iter().zip(&g.covariances).filter(|(c, s)| !is_floor(c, s)).map(|(c, s)| (*c, *s)).unzip();
        SdfVolume::build(spec3, &grid::NavGaussians { centres, covariances }, &floor_column, params.sdf_seal_m)
    });
    profile.mark("sdf");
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
        warnings,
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
        sdf,
        seats,
        surfaces,
    })
}

/// The φ volume over the grid's extent, from 0.1 m below the floor to `sdf_top_m`, at `sdf_voxel_m` (coarsened
/// until it fits [`MAX_SDF_VOXELS`]; the flag says whether it was).
fn volume_spec(grid: &GridSpec, params: &NavParams) -> (VolumeSpec, bool) {
    let (lo, hi) = grid.bounds();
    let z0 = -0.1;
    let mut voxel = params.sdf_voxel_m;
    loop {
        let n = |a: f64, b: f64| (((b - a) / voxel).ceil() as usize).max(1);
        let spec = VolumeSpec { origin: [lo[0], lo[1], z0], voxel, nx: n(lo[0], hi[0]), ny: n(lo[1], hi[1]), nz: n(z0, params.sdf_top_m) };
        if spec.len() <= MAX_SDF_VOXELS {
            return (spec, voxel != params.sdf_voxel_m);
        }
        voxel *= 1.25;
    }
}
