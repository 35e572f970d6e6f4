//! Composing scenes: a captured object (a 3DGS file of one thing, in its capture's own frame and units) stood upright,
//! levelled, scaled and placed in another scene, then appended to it.
//!
//! [`place`] works in four steps on the object's Gaussians:
//! 1. **Upright**: the shortest rotation taking the object's up axis (e.g. `-y` for COLMAP-style captures) to `+z`.
//! 2. **Clean**: the object's extent is that of its opaque Gaussians (opacity > [`OPAQUE`]) between the
//!    [`EXTENT_QUANTILE`] and `1 − EXTENT_QUANTILE` quantiles on each axis; Gaussians farther than [`MARGIN`] (of the
//!    extent) outside it are the capture's floaters and are dropped.
//! 3. **Level**: a plane `z = a x + b y + c` is fitted by least squares to the opaque Gaussians of the lowest
//!    [`BASE_BAND`] of the height (the ground the object stood on, or its base); when it tilts by less than
//!    [`MAX_LEVEL_DEG`], the object is turned about the horizontal axis that makes it level (the capture's up axis
//!    is rarely exactly vertical). Unless asked to keep it, the ground the capture stood on is then dropped: the
//!    Gaussians of that lowest band that lie outside the footprint (2-98 % quantile box) of the Gaussians above it.
//! 4. **Scale and place**: a uniform scale giving the cleaned object `height_m` metres (or `metres_per_unit`), a
//!    turn of `yaw_deg` about `+z`, and a translation putting the centre of its footprint's box on `at` with its
//!    lowest point at `at.z`.
//!
//! The whole placement is one [`Similarity`], applied with [`Similarity::apply_to_cloud`] (covariances and SH bands
//! rotated exactly). [`append`] joins two clouds, raising the lower SH degree (zero coefficients) to the higher.
//! [`PlaceSpec`] parses the command-line form `FILE@X,Y,Z[:height=H][:yaw=D][:up=AXIS][:keep-ground]`.

use std::path::PathBuf;
use std::str::FromStr;

use glam::{DQuat, DVec3};

use crate::cloud::quantile;
use crate::transform::parse_signed_axis;
use crate::{GaussianCloud, Similarity};

/// Gaussians at least this opaque define an object's extent and base.
pub const OPAQUE: f32 = 0.3;
/// The extent is taken between this quantile and its complement on each axis.
pub const EXTENT_QUANTILE: f64 = 0.005;
/// Gaussians farther than this fraction of the extent outside it are floaters.
pub const MARGIN: f64 = 0.1;
/// The lowest fraction of the height that holds the base (and the ground the capture stood on).
pub const BASE_BAND: f64 = 0.03;
/// Levelling corrects tilts up to this many degrees; a steeper base plane is taken as part of the object.
pub const MAX_LEVEL_DEG: f64 = 20.0;

/// How to put an object into a scene (see the module notes).
#[derive(Clone, Debug, PartialEq)]
pub struct Placement {
    /// Where the centre of the object's footprint goes, its lowest point at `at[2]` (the scene's frame, metres).
    pub at: [f64; 3],
    /// The object's up axis in its own file.
    pub up: DVec3,
    /// How big: the object's height in metres, or metres per object unit.
    pub size: Size,
    /// A turn about `+z` after standing it up (degrees).
    pub yaw_deg: f64,
    /// Keep the ground the capture stood on.
    pub keep_ground: bool,
}

/// How big a placed object is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Size {
    /// The cleaned object is this tall (metres).
    Height(f64),
    /// Metres per unit of the object's file.
    MetresPerUnit(f64),
}

impl Placement {
    /// The object upright with `+z` up, at its own scale, at `at`.
    pub fn at(at: [f64; 3]) -> Self {
        Placement { at, up: DVec3::Z, size: Size::MetresPerUnit(1.0), yaw_deg: 0.0, keep_ground: false }
    }
}

/// What [`place`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Placed {
    /// The placement as one similarity (object file → scene).
    pub transform: Similarity,
    /// Gaussians kept, dropped as floaters, dropped as the capture's ground.
    pub kept: usize,
    pub floaters: usize,
    pub ground: usize,
    /// The tilt levelling removed (degrees; 0 when the base was steeper than [`MAX_LEVEL_DEG`]).
    pub levelled_deg: f64,
    /// The placed object's box in the scene, `min` and `max` (its cleaned extent).
    pub min: [f64; 3],
    pub max: [f64; 3],
}

/// Why an object cannot be placed.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlaceError {
    #[error("the object has {0} Gaussians at least {OPAQUE} opaque; it needs 10 to find its extent")]
    TooFewOpaque(usize),
    #[error("the object has no height along its up axis (check `up`)")]
    Flat,
    #[error("{0}")]
    Invalid(String),
}

/// An opaque Gaussian's index test.
fn opaque(cloud: &GaussianCloud, i: usize) -> bool {
    cloud.opacity(i) > OPAQUE
}

/// Quantile box `[min, max]` of the points `idx` of `pos`.
fn quantile_box(pos: &[[f32; 3]], idx: &[usize], q: f64) -> ([f64; 3], [f64; 3]) {
    let mut lo = [0.0; 3];
    let mut hi = [0.0; 3];
    for a in 0..3 {
        let mut v: Vec<f32> = idx.iter().map(|&i| pos[i][a]).collect();
        lo[a] = quantile(&mut v, q) as f64;
        hi[a] = quantile(&mut v, 1.0 - q) as f64;
    }
    (lo, hi)
}

/// Indices of opaque Gaussians, and their box `lo`, `hi`.
type Extent = (Vec<usize>, [f64; 3], [f64; 3]);

/// The opaque, finite Gaussians of `cloud` and their [`EXTENT_QUANTILE`] box; at least 10 of them.
fn opaque_extent(cloud: &GaussianCloud) -> Result<Extent, PlaceError> {
    let solid: Vec<usize> = (0..cloud.len()).filter(|&i| opaque(cloud, i) && cloud.positions[i].iter().all(|v| v.is_finite())).collect();
    if solid.len() < 10 {
        return Err(PlaceError::TooFewOpaque(solid.len()));
    }
    let (lo, hi) = quantile_box(&cloud.positions, &solid, EXTENT_QUANTILE);
    Ok((solid, lo, hi))
}

/// Least-squares plane `z = a x + b y + c` through `pts`; `None` when degenerate.
fn fit_plane(pts: &[DVec3]) -> Option<(f64, f64)> {
    let n = pts.len() as f64;
    let mean = pts.iter().fold(DVec3::ZERO, |s, p| s + *p) / n;
    let (mut sxx, mut sxy, mut syy, mut sxz, mut syz) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for p in pts {
        let d = *p - mean;
        sxx += d.x * d.x;
        sxy += d.x * d.y;
        syy += d.y * d.y;
        sxz += d.x * d.z;
        syz += d.y * d.z;
    }
    let det = sxx * syy - sxy * sxy;
    if det.abs() < 1e-18 {
        return None;
    }
    Some(((sxz * syy - syz * sxy) / det, (syz * sxx - sxz * sxy) / det))
}

/// Stand `object` up, clean, level, scale and place it (see the module notes). The input is not changed.
pub fn place(object: &GaussianCloud, p: &Placement) -> Result<(GaussianCloud, Placed), PlaceError> {
    if !p.at.iter().all(|v| v.is_finite()) || !p.yaw_deg.is_finite() {
        return Err(PlaceError::Invalid(format!("the position ({}, {}, {}) or yaw is not finite", p.at[0], p.at[1], p.at[2])));
    }
    let up = p.up.normalize_or_zero();
    if up == DVec3::ZERO || !up.is_finite() {
        return Err(PlaceError::Invalid("the up axis is zero".into()));
    }
    match p.size {
        Size::Height(v) | Size::MetresPerUnit(v) if !(v.is_finite() && v > 0.0) => {
            return Err(PlaceError::Invalid(format!("the size {v} is not a positive number")));
        }
        _ => {}
    }
    // 1. Upright.
    let upright = DQuat::from_rotation_arc(up, DVec3::Z);
    let mut cloud = object.clone();
    Similarity::new(upright, 1.0, DVec3::ZERO).apply_to_cloud(&mut cloud);
    // 2. Clean.
    let (_, lo, hi) = opaque_extent(&cloud)?;
    let size = [hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]];
    if size[2] <= 1e-9 {
        return Err(PlaceError::Flat);
    }
    let inside = |q: &[f32; 3]| (0..3).all(|a| (q[a] as f64) >= lo[a] - MARGIN * size[a] && (q[a] as f64) <= hi[a] + MARGIN * size[a]);
    let before = cloud.len();
    let pos = cloud.positions.clone();
    cloud.retain_indices(|i| inside(&pos[i]));
    let floaters = before - cloud.len();
    // 3. Level on the base band.
    let band = lo[2] + BASE_BAND * size[2];
    let base: Vec<DVec3> = (0..cloud.len())
        .filter(|&i| opaque(&cloud, i) && (cloud.positions[i][2] as f64) <= band)
        .map(|i| DVec3::from(cloud.positions[i].map(f64::from)))
        .collect();
    let mut level = DQuat::IDENTITY;
    let mut levelled_deg = 0.0;
    if base.len() >= 10
        && let Some((a, b)) = fit_plane(&base)
    {
        let normal = DVec3::new(-a, -b, 1.0).normalize();
        let tilt = normal.angle_between(DVec3::Z).to_degrees();
        if tilt < MAX_LEVEL_DEG {
            level = DQuat::from_rotation_arc(normal, DVec3::Z);
            levelled_deg = tilt;
        }
    }
    if level != DQuat::IDENTITY {
        Similarity::new(level, 1.0, DVec3::ZERO).apply_to_cloud(&mut cloud);
    }
    // The capture's ground: lowest band, outside the footprint of what stands on it.
    let (solid, lo, hi) = opaque_extent(&cloud)?;
    let band = lo[2] + BASE_BAND * (hi[2] - lo[2]);
    let mut ground = 0;
    if !p.keep_ground {
        let above: Vec<usize> = solid.iter().copied().filter(|&i| cloud.positions[i][2] as f64 > band).collect();
        if above.len() >= 10 {
            let (flo, fhi) = quantile_box(&cloud.positions, &above, 0.02);
            let before = cloud.len();
            let pos = cloud.positions.clone();
            cloud.retain_indices(|i| {
                let q = pos[i];
                let low = (q[2] as f64) <= band;
                let outside = (q[0] as f64) < flo[0] || (q[0] as f64) > fhi[0] || (q[1] as f64) < flo[1] || (q[1] as f64) > fhi[1];
                !(low && outside)
            });
            ground = before - cloud.len();
        }
    }
    let (_, lo, hi) = opaque_extent(&cloud)?;
    // 4. Scale, turn, place.
    let scale = match p.size {
        Size::Height(h) => h / (hi[2] - lo[2]),
        Size::MetresPerUnit(m) => m,
    };
    let yaw = DQuat::from_rotation_z(p.yaw_deg.to_radians());
    let centre = DVec3::new(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]), lo[2]);
    let to_scene = Similarity::new(yaw, scale, DVec3::from_array(p.at) - yaw * centre * scale);
    to_scene.apply_to_cloud(&mut cloud);
    let transform = to_scene.compose(&Similarity::new(level * upright, 1.0, DVec3::ZERO));
    let corners = [lo, hi];
    let (mut min, mut max) = ([f64::INFINITY; 3], [f64::NEG_INFINITY; 3]);
    for k in 0..8 {
        let c = DVec3::new(corners[k & 1][0], corners[(k >> 1) & 1][1], corners[(k >> 2) & 1][2]);
        let w = to_scene.apply_point(c);
        for a in 0..3 {
            min[a] = min[a].min(w[a]);
            max[a] = max[a].max(w[a]);
        }
    }
    let kept = cloud.len();
    Ok((cloud, Placed { transform, kept, floaters, ground, levelled_deg, min, max }))
}

/// Append `other` to `scene`, raising the lower SH degree of the two to the higher (zero coefficients).
pub fn append(scene: &mut GaussianCloud, other: &GaussianCloud) {
    let degree = scene.sh_degree.max(other.sh_degree);
    if scene.sh_degree < degree {
        scene.set_sh_degree(degree);
    }
    let mut o = other.clone();
    if o.sh_degree < degree {
        o.set_sh_degree(degree);
    }
    scene.positions.extend_from_slice(&o.positions);
    scene.rotations.extend_from_slice(&o.rotations);
    scene.log_scales.extend_from_slice(&o.log_scales);
    scene.opacity_logits.extend_from_slice(&o.opacity_logits);
    scene.sh.extend_from_slice(&o.sh);
}

/// Why a file could not be placed: the file and what went wrong.
#[derive(Debug, thiserror::Error)]
pub enum ComposeError {
    #[error("{0}")]
    Read(#[from] crate::SceneError),
    #[error("{path}: cannot place it: {problem}")]
    Place { path: PathBuf, problem: PlaceError },
}

/// Read the object `spec` names, place it and append it to `scene`.
pub fn place_file(scene: &mut GaussianCloud, spec: &PlaceSpec) -> Result<Placed, ComposeError> {
    let object = crate::read_scene(&spec.file, &crate::ReadOptions::default())?.cloud;
    let (placed, info) = place(&object, &spec.placement).map_err(|problem| ComposeError::Place { path: spec.file.clone(), problem })?;
    append(scene, &placed);
    Ok(info)
}

/// Place every spec's object into `scene` ([`place_file`], in order) and note them in the scene's `truth` (a JSON
/// object) as `placed`: per object its file, its box in the scene and what cleaning kept and dropped. Nothing is
/// noted when `specs` is empty.
pub fn place_all(scene: &mut GaussianCloud, specs: &[PlaceSpec], truth: &mut serde_json::Value) -> Result<(), ComposeError> {
    let mut placed = Vec::with_capacity(specs.len());
    for spec in specs {
        let info = place_file(scene, spec)?;
        placed.push(info.to_json(&spec.file));
    }
    if !placed.is_empty()
        && let Some(t) = truth.as_object_mut()
    {
        t.insert("placed".into(), serde_json::Value::Array(placed));
    }
    Ok(())
}

impl Placed {
    /// How the scene's truth records the object placed from `file`.
    pub fn to_json(&self, file: &std::path::Path) -> serde_json::Value {
        serde_json::json!({"file": file, "min": self.min, "max": self.max, "kept": self.kept,
            "floaters": self.floaters, "ground": self.ground, "levelled_deg": self.levelled_deg})
    }
}

/// A `--place` argument: `FILE@X,Y,Z[:height=H | :metres-per-unit=M][:yaw=D][:up=AXIS][:keep-ground]`.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaceSpec {
    pub file: PathBuf,
    pub placement: Placement,
}

impl FromStr for PlaceSpec {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        let form = "FILE@X,Y,Z[:height=H][:metres-per-unit=M][:yaw=DEG][:up=AXIS][:keep-ground]";
        let Some((file, rest)) = s.rsplit_once('@') else {
            return Err(format!("`{s}`: expected {form}"));
        };
        if file.is_empty() {
            return Err(format!("`{s}`: no file before '@' (expected {form})"));
        }
        let mut parts = rest.split(':');
        let xyz: Vec<f64> = parts
            .next()
            .unwrap_or_default()
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| format!("`{s}`: the position must be three numbers X,Y,Z (expected {form})"))?;
        let [x, y, z] = xyz[..] else {
            return Err(format!("`{s}`: the position must be three numbers X,Y,Z, got {}", xyz.len()));
        };
        let mut placement = Placement::at([x, y, z]);
        if !placement.at.iter().all(|v| v.is_finite()) {
            return Err(format!("`{s}`: the position is not finite"));
        }
        for opt in parts {
            let (key, value) = opt.split_once('=').unwrap_or((opt, ""));
            let number = || value.parse::<f64>().map_err(|_| format!("`{s}`: `{key}` needs a number, got `{value}`"));
            match key {
                "height" => placement.size = Size::Height(number()?),
                "metres-per-unit" => placement.size = Size::MetresPerUnit(number()?),
                "yaw" => placement.yaw_deg = number()?,
                "up" => placement.up = parse_signed_axis(value).ok_or_else(|| format!("`{s}`: `up` must be one of x, -x, y, -y, z, -z"))?,
                "keep-ground" if value.is_empty() => placement.keep_ground = true,
                _ => return Err(format!("`{s}`: unknown option `{opt}` (expected {form})")),
            }
        }
        if let Size::Height(v) | Size::MetresPerUnit(v) = placement.size
            && !(v.is_finite() && v > 0.0)
        {
            return Err(format!("`{s}`: the size must be a positive number, got {v}"));
        }
        Ok(PlaceSpec { file: PathBuf::from(file), placement })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::SplitMix64;

    /// A box `w x d x h` standing on a wide thin disc of "ground", in a frame with `-y` up, tilted by `tilt` rad
    /// about x, plus two floaters.
    fn capture(tilt: f64) -> GaussianCloud {
        let mut c = GaussianCloud::with_capacity(0, 0);
        let mut rng = SplitMix64::new(5);
        let turn = DQuat::from_rotation_x(tilt) * DQuat::from_rotation_arc(DVec3::Z, -DVec3::Y);
        let mut push = |p: DVec3| {
            let q = turn * p;
            c.push(q.as_vec3().to_array(), [1.0, 0.0, 0.0, 0.0], [-5.0; 3], 3.0, &[0.1, 0.2, 0.3]);
        };
        for _ in 0..4000 {
            // The box 0.2 x 0.1 x 0.5 (z up in the unturned frame), centred on (1, 2).
            push(DVec3::new(1.0 + 0.2 * (rng.unit() - 0.5), 2.0 + 0.1 * (rng.unit() - 0.5), 0.5 * rng.unit()));
        }
        for _ in 0..1500 {
            // The ground: a 1.0 x 1.0 square at z = 0.
            push(DVec3::new(0.5 + rng.unit(), 1.5 + rng.unit(), 0.0));
        }
        push(DVec3::new(1.0, 2.0, 3.0));
        push(DVec3::new(-2.0, 2.0, 0.2));
        c
    }

    #[test]
    fn a_tilted_capture_is_stood_up_levelled_cleaned_scaled_and_placed() {
        let object = capture(0.1);
        let p = Placement { at: [3.0, -1.0, 0.75], up: -DVec3::Y, size: Size::Height(0.25), yaw_deg: 90.0, keep_ground: false };
        let (placed, info) = place(&object, &p).unwrap();
        assert_eq!(info.floaters, 2, "{info:?}");
        assert!((info.levelled_deg - 0.1f64.to_degrees()).abs() < 0.5, "{info:?}");
        assert!(info.ground > 1000, "{info:?}");
        assert_eq!(info.kept + info.floaters + info.ground, object.len());
        // 0.25 m tall, standing on z = 0.75, footprint centred on (3, -1), turned 90°: 0.1 wide along x, 0.2 along y
        // (times the scale 0.5).
        assert!((info.max[2] - info.min[2] - 0.25).abs() < 0.01, "{info:?}");
        assert!((info.min[2] - 0.75).abs() < 1e-6, "{info:?}");
        assert!(((info.min[0] + info.max[0]) / 2.0 - 3.0).abs() < 0.01 && ((info.min[1] + info.max[1]) / 2.0 + 1.0).abs() < 0.01);
        assert!((info.max[0] - info.min[0] - 0.05).abs() < 0.01 && (info.max[1] - info.min[1] - 0.1).abs() < 0.01, "{info:?}");
        // Every kept Gaussian stands where the transform puts it, and none hangs below the base.
        for (k, q) in placed.positions.iter().enumerate() {
            assert!(q[2] as f64 >= 0.75 - 0.01, "Gaussian {k} at {q:?}");
        }
        let s = placed.scale(0)[0] as f64;
        assert!((s / (-5.0f64).exp() - 0.5).abs() < 0.01, "scales follow the size: {s}");
        // Keeping the ground keeps it.
        let (_, kept) = place(&object, &Placement { keep_ground: true, ..p.clone() }).unwrap();
        assert_eq!(kept.ground, 0);
    }

    #[test]
    fn bad_placements_are_refused() {
        let object = capture(0.0);
        let bad = |p: Placement| place(&object, &p).unwrap_err();
        assert!(matches!(bad(Placement { size: Size::Height(0.0), ..Placement::at([0.0; 3]) }), PlaceError::Invalid(_)));
        assert!(matches!(bad(Placement::at([f64::NAN, 0.0, 0.0])), PlaceError::Invalid(_)));
        // Seen along +z, the -y-up box is 0.5 deep: not flat; an empty object has nothing opaque.
        assert!(place(&object, &Placement::at([0.0; 3])).is_ok());
        let empty = GaussianCloud::with_capacity(0, 0);
        assert_eq!(place(&empty, &Placement::at([0.0; 3])).unwrap_err(), PlaceError::TooFewOpaque(0));
    }

    #[test]
    fn place_specs_parse_and_bad_ones_say_why() {
        let s: PlaceSpec = "objects/plant.splat@1.5,-2,0:height=0.7:yaw=30:up=-y".parse().unwrap();
        assert_eq!(s.file, PathBuf::from("objects/plant.splat"));
        assert_eq!(s.placement.at, [1.5, -2.0, 0.0]);
        assert_eq!(s.placement.size, Size::Height(0.7));
        assert_eq!(s.placement.up, -DVec3::Y);
        assert_eq!(s.placement.yaw_deg, 30.0);
        assert!("a@b@1,2,3:keep-ground".parse::<PlaceSpec>().unwrap().placement.keep_ground);
        for (bad, says) in [
            ("plant.splat", "expected"),
            ("@1,2,3", "no file"),
            ("p@1,2", "three numbers"),
            ("p@1,x,2", "three numbers"),
            ("p@1,2,3:height=-1", "positive"),
            ("p@1,2,3:up=w", "up"),
            ("p@1,2,3:colour=red", "unknown option"),
            ("p@1,2,nan", "not finite"),
        ] {
            let e = bad.parse::<PlaceSpec>().unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn append_raises_the_sh_degree() {
        let mut a = capture(0.0);
        let mut b = GaussianCloud::with_capacity(1, 1);
        b.push([0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3], 0.0, &[0.5; 12]);
        let n = a.len();
        append(&mut a, &b);
        assert_eq!((a.len(), a.sh_degree), (n + 1, 1));
        assert!(a.check().is_ok());
        b.set_sh_degree(1);
        assert_eq!(a.sh_of(n), b.sh_of(0));
    }
}
