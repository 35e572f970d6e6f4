//! Up axis, floor plane and the scene-to-nav similarity, from Gaussian centres alone.
//!
//! Automatic choice of the up line, in order:
//! 1. A scene much longer along one principal axis than the others (standard deviations in a ratio of at least
//!    [`TALL_RATIO`]) is a standing object (a person, a guitar): up is that axis, pointing away from its wider end
//!    (objects stand on their broad base) — unless its dominant plane (step 2) is a long floor: at least
//!    [`LONG_FLOOR_SHARE`] of the centres, running along the long axis, the scene on one side (a corridor, whose
//!    length makes it as elongated as a standing person; before this check corridors were stood on end).
//! 2. Otherwise dominant planes are extracted by sequential RANSAC. A plane scores `inliers x (majority side
//!    share)^2`: floors are large and have the scene on one side; table tops are large but have mass on both sides.
//!    Up is the best plane's normal, turned toward the side the scene lies on.
//! 3. With no plane, the smallest principal axis, turned so the denser end is down.
//!
//! Then, for an automatic or a given up axis alike, the floor is fitted on the low side: RANSAC over the lowest 35% of
//! centres for planes within 15 degrees of the up axis that have at most 2% of the scene below them, refined by least
//! squares. The fitted normal becomes the nav z axis. Without such a plane the floor is put at the 0.5% height
//! quantile and a warning says so.

use glam::{DMat3, DQuat, DVec3};
use gs_core::Similarity;
use gs_core::linalg::{SplitMix64, symmetric_eigen};

use crate::NavError;

/// Principal-axis standard-deviation ratio above which a scene is treated as one standing object.
pub const TALL_RATIO: f64 = 2.5;
/// The most centres the alignment looks at (an even, deterministic subsample of larger scenes).
const SAMPLE: usize = 60_000;
/// A tilted floor is accepted up to this angle from the chosen up line.
const FLOOR_MAX_TILT_DEG: f64 = 15.0;

/// Which way is up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UpChoice {
    Auto,
    /// A unit vector in scene coordinates, e.g. `-y`.
    Axis(DVec3),
}

impl std::str::FromStr for UpChoice {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        if s.trim().eq_ignore_ascii_case("auto") {
            return Ok(UpChoice::Auto);
        }
        gs_core::transform::parse_signed_axis(s)
            .map(UpChoice::Axis)
            .ok_or_else(|| format!("`{}` is not an up axis; use auto, x, -x, y, -y, z or -z", s.trim()))
    }
}

impl std::fmt::Display for UpChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            UpChoice::Auto => write!(f, "auto"),
            UpChoice::Axis(v) => write!(f, "{}", axis_name(*v)),
        }
    }
}

/// `-y`, `+z`, ... for a vector within 1 degree of a coordinate axis, else its components.
pub fn axis_name(v: DVec3) -> String {
    let names = [(DVec3::X, "x"), (DVec3::Y, "y"), (DVec3::Z, "z")];
    for (axis, name) in names {
        let c = v.normalize_or_zero().dot(axis);
        if c > 0.99985 {
            return format!("+{name}");
        }
        if c < -0.99985 {
            return format!("-{name}");
        }
    }
    format!("({:.3}, {:.3}, {:.3})", v.x, v.y, v.z)
}

/// The result of [`align`].
#[derive(Clone, Debug)]
pub struct Alignment {
    pub scene_to_nav: Similarity,
    /// Unit up vector in scene coordinates (the floor normal when a floor plane was found).
    pub up_scene: DVec3,
    /// `up_scene · p` on the floor, in scene units.
    pub floor_offset_scene: f64,
    /// Whether a floor plane was fitted (false: the floor is the 0.5% height quantile).
    pub floor_found: bool,
    /// Share of the sampled centres within the inlier band of the floor plane.
    pub floor_inlier_share: f64,
    /// How the up line was chosen, in words.
    pub method: String,
    /// Height of the scene above the floor (98% quantile), metres.
    pub height_m: f64,
    pub warnings: Vec<String>,
}

/// Deterministic subsample of at most `SAMPLE` centres as f64.
fn sample_points(points: &[[f32; 3]]) -> Vec<DVec3> {
    let step = points.len().div_ceil(SAMPLE).max(1);
    points.iter().step_by(step).map(|p| DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).collect()
}

fn quantile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let k = ((v.len() - 1) as f64 * q).round() as usize;
    let (_, x, _) = v.select_nth_unstable_by(k, f64::total_cmp);
    *x
}

/// Principal axes: (mean, standard deviations descending, unit axes).
fn principal_axes(pts: &[DVec3]) -> (DVec3, [f64; 3], [DVec3; 3]) {
    let n = pts.len() as f64;
    let mean = pts.iter().copied().sum::<DVec3>() / n;
    let mut c = [0.0f64; 9];
    for p in pts {
        let d = *p - mean;
        let d = [d.x, d.y, d.z];
        for i in 0..3 {
            for j in 0..3 {
                c[i * 3 + j] += d[i] * d[j] / n;
            }
        }
    }
    let (vals, vecs) = symmetric_eigen(c.to_vec(), 3);
    let axis = |k: usize| DVec3::new(vecs[k * 3], vecs[k * 3 + 1], vecs[k * 3 + 2]).normalize_or_zero();
    (mean, [vals[0].max(0.0).sqrt(), vals[1].max(0.0).sqrt(), vals[2].max(0.0).sqrt()], [axis(0), axis(1), axis(2)])
}

/// Least-squares plane through `pts`: (centroid, unit normal).
fn fit_plane(pts: &[DVec3]) -> (DVec3, DVec3) {
    let (mean, _, axes) = principal_axes(pts);
    (mean, axes[2])
}

/// A plane `n · p = d` found by RANSAC.
#[derive(Clone, Copy, Debug)]
struct Plane {
    normal: DVec3,
    offset: f64,
    inliers: usize,
}

/// Best plane by RANSAC among `pts` (inlier band `thr`), with normals restricted to within `max_angle` of `axis`
/// when given; `accept` may veto a candidate (called only for new bests).
fn ransac_plane(
    pts: &[DVec3],
    thr: f64,
    iterations: usize,
    rng: &mut SplitMix64,
    axis: Option<(DVec3, f64)>,
    mut accept: impl FnMut(&Plane) -> bool,
) -> Option<Plane> {
    if pts.len() < 3 {
        return None;
    }
    let mut best: Option<Plane> = None;
    for _ in 0..iterations {
        let (a, b, c) = (pts[rng.below(pts.len())], pts[rng.below(pts.len())], pts[rng.below(pts.len())]);
        let n = (b - a).cross(c - a);
        if n.length_squared() <= 1e-30 {
            continue;
        }
        let mut n = n.normalize();
        if let Some((ax, cos_max)) = axis {
            if n.dot(ax) < 0.0 {
                n = -n;
            }
            if n.dot(ax) < cos_max {
                continue;
            }
        }
        let d = n.dot(a);
        let inliers = pts.iter().filter(|p| (n.dot(**p) - d).abs() <= thr).count();
        if best.is_none_or(|b| inliers > b.inliers) {
            let cand = Plane { normal: n, offset: d, inliers };
            if accept(&cand) {
                best = Some(cand);
            }
        }
    }
    best
}

/// Refit `plane` by least squares on its inliers, twice; keeps the normal's orientation.
fn refine_plane(pts: &[DVec3], plane: Plane, thr: f64) -> Plane {
    let mut p = plane;
    for _ in 0..2 {
        let inl: Vec<DVec3> = pts.iter().copied().filter(|q| (p.normal.dot(*q) - p.offset).abs() <= thr).collect();
        if inl.len() < 3 {
            break;
        }
        let (c, mut n) = fit_plane(&inl);
        if n.dot(p.normal) < 0.0 {
            n = -n;
        }
        let offset = n.dot(c);
        let inliers = pts.iter().filter(|q| (n.dot(**q) - offset).abs() <= thr).count();
        p = Plane { normal: n, offset, inliers };
    }
    p
}

/// Robust diameter of a point set: the length of the 2%-98% box along the principal axes.
fn robust_extent(pts: &[DVec3], axes: &[DVec3; 3]) -> f64 {
    axes.iter()
        .map(|a| {
            let h: Vec<f64> = pts.iter().map(|p| a.dot(*p)).collect();
            let lo = quantile(h.clone(), 0.02);
            let hi = quantile(h, 0.98);
            (hi - lo).powi(2)
        })
        .sum::<f64>()
        .sqrt()
}

/// For a standing object along `axis`: the direction from its wider end to its narrower end.
fn away_from_base(pts: &[DVec3], axis: DVec3) -> DVec3 {
    let h: Vec<f64> = pts.iter().map(|p| axis.dot(*p)).collect();
    let lo = quantile(h.clone(), 0.15);
    let hi = quantile(h.clone(), 0.85);
    let spread = |sel: &dyn Fn(f64) -> bool| {
        let ps: Vec<DVec3> = pts.iter().zip(&h).filter(|(_, hh)| sel(**hh)).map(|(p, hh)| *p - axis * *hh).collect();
        if ps.is_empty() {
            return 0.0;
        }
        let m = ps.iter().copied().sum::<DVec3>() / ps.len() as f64;
        (ps.iter().map(|p| (*p - m).length_squared()).sum::<f64>() / ps.len() as f64).sqrt()
    };
    if spread(&|x| x <= lo) >= spread(&|x| x >= hi) { axis } else { -axis }
}

/// The best of up to 5 dominant planes by sequential RANSAC (see the module notes): the normal turned toward the side
/// the scene lies on, its share of the centres and the share of the off-plane centres on that side.
struct Dominant {
    up: DVec3,
    share: f64,
    side: f64,
}

fn dominant_plane(pts: &[DVec3], ext: f64, rng: &mut SplitMix64) -> Option<Dominant> {
    let thr = 0.005 * ext;
    let margin = 0.03 * ext;
    let mut remaining: Vec<DVec3> = pts.to_vec();
    let mut best: Option<(f64, Dominant)> = None;
    for _ in 0..5 {
        let Some(plane) = ransac_plane(&remaining, thr, 400, rng, None, |_| true) else { break };
        let plane = refine_plane(&remaining, plane, thr);
        let share = plane.inliers as f64 / pts.len() as f64;
        if share < 0.03 {
            break;
        }
        let (mut above, mut below) = (0usize, 0usize);
        for p in pts {
            let d = plane.normal.dot(*p) - plane.offset;
            if d > margin {
                above += 1;
            } else if d < -margin {
                below += 1;
            }
        }
        let major = above.max(below) as f64;
        let side = if above + below == 0 { 0.5 } else { major / (above + below) as f64 };
        let score = share * side * side;
        let up = if above >= below { plane.normal } else { -plane.normal };
        if best.as_ref().is_none_or(|b| score > b.0) {
            best = Some((score, Dominant { up, share, side }));
        }
        remaining.retain(|p| (plane.normal.dot(*p) - plane.offset).abs() > thr);
    }
    best.map(|b| b.1)
}

/// A scene long along one axis is a long floor (a corridor, a street), not a standing object, when its dominant
/// plane holds at least this share of the centres, runs along the long axis (normal within [`LONG_FLOOR_TILT_DEG`]
/// of perpendicular to it) and has at least [`LONG_FLOOR_SIDE`] of the off-plane centres on one side.
pub const LONG_FLOOR_SHARE: f64 = 0.15;
/// See [`LONG_FLOOR_SHARE`].
pub const LONG_FLOOR_TILT_DEG: f64 = 15.0;
/// See [`LONG_FLOOR_SHARE`]. A floor has nothing under it; the front of the guitar capture in the shared scenes (a
/// standing object, 37 % of its centres on its face, the scene behind it) has 2.5 % of the off-plane centres on the
/// other side, the generated corridors that are this elongated under 0.05 %.
pub const LONG_FLOOR_SIDE: f64 = 0.995;

/// Choose the up direction automatically; returns it with a description.
fn auto_up(pts: &[DVec3], sd: [f64; 3], axes: [DVec3; 3], ext: f64, rng: &mut SplitMix64) -> (DVec3, String) {
    if sd[0] >= TALL_RATIO * sd[1] {
        // Probe with a copy of the random stream, so a standing object's floor fit draws what it drew before.
        let mut probe = rng.clone();
        if let Some(d) = dominant_plane(pts, ext, &mut probe).filter(|d| {
            d.share >= LONG_FLOOR_SHARE && d.side >= LONG_FLOOR_SIDE && d.up.dot(axes[0]).abs() <= LONG_FLOOR_TILT_DEG.to_radians().sin()
        }) {
            *rng = probe;
            return (
                d.up,
                format!(
                    "dominant plane ({:.0}% of centres) along the scene's long axis (spread ratio {:.1}) with the scene on its upper side: a long floor",
                    100.0 * d.share,
                    sd[0] / sd[1]
                ),
            );
        }
        let up = away_from_base(pts, axes[0]);
        return (up, format!("standing object: long principal axis (spread ratio {:.1}), away from its wider end", sd[0] / sd[1]));
    }
    if let Some(d) = dominant_plane(pts, ext, rng) {
        return (d.up, format!("dominant plane ({:.0}% of centres) with the scene on its upper side", 100.0 * d.share));
    }
    let axis = axes[2];
    let h: Vec<f64> = pts.iter().map(|p| axis.dot(*p)).collect();
    let (lo, mid, hi) = (quantile(h.clone(), 0.02), quantile(h.clone(), 0.5), quantile(h, 0.98));
    let up = if mid - lo <= hi - mid { axis } else { -axis };
    (up, "no dominant plane: smallest principal axis, denser end down".into())
}

/// Find up, floor and the scene-to-nav similarity from `points` (scene units). `metres_per_unit` scales the nav
/// frame; `seed` drives RANSAC.
pub fn align(points: &[[f32; 3]], up: UpChoice, metres_per_unit: f64, seed: u64) -> Result<Alignment, NavError> {
    if points.len() < 3 {
        return Err(NavError::TooFewGaussians { count: points.len() });
    }
    let pts = sample_points(points);
    let (_, sd, axes) = principal_axes(&pts);
    if sd[0] <= 1e-12 {
        return Err(NavError::Degenerate("all Gaussian centres are at one point".into()));
    }
    if sd[1] <= 1e-6 * sd[0] {
        return Err(NavError::Degenerate("all Gaussian centres lie on one line, so there is no floor to find".into()));
    }
    let ext = robust_extent(&pts, &axes).max(sd[0]);
    let flat = sd[2] <= 1e-3 * sd[0];
    let mut rng = SplitMix64::new(seed ^ 0x6e61_766d_6170);
    let mut warnings = Vec::new();
    let (up0, method) = match up {
        UpChoice::Axis(v) => (v.normalize(), format!("given: {}", axis_name(v))),
        UpChoice::Auto if flat => {
            return Err(NavError::Degenerate(format!(
                "all Gaussian centres lie within {:.2e} scene units of one plane: nothing stands on the floor, so which \
                 side is up cannot be told; pass --up",
                3.0 * sd[2]
            )));
        }
        UpChoice::Auto => auto_up(&pts, sd, axes, ext, &mut rng),
    };

    // Floor on the low side of up0.
    let h: Vec<f64> = pts.iter().map(|p| up0.dot(*p)).collect();
    let low_cut = quantile(h.clone(), 0.35);
    let low: Vec<DVec3> = pts.iter().zip(&h).filter(|(_, hh)| **hh <= low_cut).map(|(p, _)| *p).collect();
    let thr = (0.02 / metres_per_unit).min(0.01 * ext).max(1e-9 * ext);
    let cos_max = FLOOR_MAX_TILT_DEG.to_radians().cos();
    let max_below = (0.02 * pts.len() as f64) as usize;
    let below_count = |pl: &Plane| pts.iter().filter(|p| pl.normal.dot(**p) - pl.offset < -3.0 * thr).count();
    let floor = ransac_plane(&low, thr, 600, &mut rng, Some((up0, cos_max)), |pl| below_count(pl) <= max_below)
        .map(|pl| refine_plane(&pts, pl, thr))
        .filter(|pl| pl.inliers as f64 >= 0.01 * pts.len() as f64 && pl.normal.dot(up0) >= cos_max && below_count(pl) <= max_below);
    let (up_scene, floor_offset, floor_found, share) = match floor {
        Some(pl) => (pl.normal, pl.offset, true, pl.inliers as f64 / pts.len() as f64),
        None => {
            warnings.push(format!(
                "no floor plane found below the scene (up {}): the floor is put at the lowest 0.5% of Gaussian centres; \
                 if the capture has no floor, --assume-floor treats the whole map as floor",
                axis_name(up0)
            ));
            (up0, quantile(h.clone(), 0.005), false, 0.0)
        }
    };
    if floor_found && up_scene.angle_between(up0).to_degrees() > 1.0 {
        warnings.push(format!(
            "the floor is tilted {:.1} degrees from {}; nav z follows the floor",
            up_scene.angle_between(up0).to_degrees(),
            axis_name(up0)
        ));
    }

    // Nav axes: z = up; x = the scene axis most perpendicular to up, projected onto the floor.
    let candidates = [DVec3::X, DVec3::Y, DVec3::Z];
    let mut xs = candidates;
    xs.sort_by(|a, b| a.dot(up_scene).abs().total_cmp(&b.dot(up_scene).abs()));
    let x_nav = (xs[0] - up_scene * xs[0].dot(up_scene)).normalize();
    let y_nav = up_scene.cross(x_nav);
    let rot = DMat3::from_cols(x_nav, y_nav, up_scene).transpose();
    let rotation = DQuat::from_mat3(&rot).normalize();
    let heights: Vec<f64> = pts.iter().map(|p| up_scene.dot(*p) - floor_offset).collect();
    let height_m = quantile(heights, 0.98) * metres_per_unit;
    let mx = quantile(pts.iter().map(|p| x_nav.dot(*p)).collect(), 0.5);
    let my = quantile(pts.iter().map(|p| y_nav.dot(*p)).collect(), 0.5);
    let translation = DVec3::new(-mx, -my, -floor_offset) * metres_per_unit;
    let scene_to_nav = Similarity::new(rotation, metres_per_unit, translation);
    if !(1.0..=100.0).contains(&height_m) {
        warnings.push(format!(
            "the scene reaches {height_m:.2} m above its floor at {metres_per_unit} m per scene unit, which is implausible \
             for a walkable scene; set --metres-per-unit"
        ));
    }
    Ok(Alignment {
        scene_to_nav,
        up_scene,
        floor_offset_scene: floor_offset,
        floor_found,
        floor_inlier_share: share,
        method,
        height_m,
        warnings,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn up_choice_parses_and_prints() {
        assert_eq!("-y".parse::<UpChoice>().unwrap(), UpChoice::Axis(-DVec3::Y));
        assert_eq!("Z".parse::<UpChoice>().unwrap(), UpChoice::Axis(DVec3::Z));
        assert_eq!("auto".parse::<UpChoice>().unwrap(), UpChoice::Auto);
        assert!("up".parse::<UpChoice>().is_err());
        assert_eq!(UpChoice::Axis(-DVec3::Y).to_string(), "-y");
    }

    #[test]
    fn nav_frame_is_right_handed_with_floor_at_zero() {
        // A tilted square floor with a box standing on it.
        let mut rng = SplitMix64::new(3);
        let up = DVec3::new(0.2, -0.95, 0.1).normalize();
        let a = up.any_orthonormal_vector();
        let b = up.cross(a);
        let mut pts = Vec::new();
        for _ in 0..20_000 {
            let (u, v) = (rng.unit() * 6.0 - 3.0, rng.unit() * 6.0 - 3.0);
            pts.push(a * u + b * v + up * 0.5);
        }
        for _ in 0..5_000 {
            let (u, v, w) = (rng.unit() - 0.5, rng.unit() - 0.5, rng.unit() * 1.5);
            pts.push(a * u + b * v + up * (0.5 + w));
        }
        let pts: Vec<[f32; 3]> = pts.iter().map(|p| p.as_vec3().to_array()).collect();
        let al = align(&pts, UpChoice::Auto, 1.0, 0).unwrap();
        assert!(al.floor_found);
        assert!(al.up_scene.angle_between(up).to_degrees() < 0.5, "{:?}", al.up_scene);
        let m = al.scene_to_nav.rotation_matrix();
        assert!((m.determinant() - 1.0).abs() < 1e-9);
        let z = al.scene_to_nav.apply_point(a * 1.0 + up * 0.5).z;
        assert!(z.abs() < 0.01, "{z}");
    }
}
