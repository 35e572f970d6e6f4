//! Retargeting CMU-skeleton BVH motion onto a body in SMPL topology (the default body or any SMPL-family model).
//!
//! The two skeletons differ in proportions and in rest pose (the BVH's zero-rotation T-pose against the body's rest
//! pose, MakeHuman's A-pose for the default body). Each SMPL joint `j` is driven by the CMU bone `B_j` that moves the
//! same body segment ([`crate::makehuman::SMPL_FROM_CMU`]). A fixed rest correction `C_j` turns the body's rest
//! bone direction (joint → its primary child) onto the CMU rest direction of the same bone — the minimal rotation
//! for single bones, a two-direction frame (up and left–right) for the pelvis and the upper spine, whose children
//! fan out — and the posed global rotation is `R_j(t) = G_{B_j}(t)·C_j`, so `R_j(t)·d_body = G_{B_j}(t)·d_cmu`: the
//! body's bones point exactly where the capture's do, with the capture's twist. Local rotations are
//! `R_parent(t)ᵀ·R_j(t)`. The root follows the CMU hips scaled by the ratio of leg lengths (hip–knee–ankle), the
//! frame is converted from BVH y-up (+z forward) to the project's z-up (−y forward, the body's facing), and the whole
//! motion is lifted so the lowest foot contact is on z = 0. Rotations are resampled with quaternion slerp and the
//! root linearly to the target frame rate.

use glam::{DMat3, DQuat, DVec3};
use gs_core::bvh::{Bvh, BvhError};
use gs_core::motion::Motion;

use crate::body::{BodyModel, skinning_transforms};
use crate::makehuman::SMPL_FROM_CMU;

/// The CMU 31-joint hierarchy in file order (MotionBuilder names) and each joint's parent index.
pub const CMU_JOINTS: [(&str, i32); 31] = [
    ("Hips", -1),
    ("LHipJoint", 0),
    ("LeftUpLeg", 1),
    ("LeftLeg", 2),
    ("LeftFoot", 3),
    ("LeftToeBase", 4),
    ("RHipJoint", 0),
    ("RightUpLeg", 6),
    ("RightLeg", 7),
    ("RightFoot", 8),
    ("RightToeBase", 9),
    ("LowerBack", 0),
    ("Spine", 11),
    ("Spine1", 12),
    ("Neck", 13),
    ("Neck1", 14),
    ("Head", 15),
    ("LeftShoulder", 13),
    ("LeftArm", 17),
    ("LeftForeArm", 18),
    ("LeftHand", 19),
    ("LeftFingerBase", 20),
    ("LeftHandIndex1", 21),
    ("LThumb", 20),
    ("RightShoulder", 13),
    ("RightArm", 24),
    ("RightForeArm", 25),
    ("RightHand", 26),
    ("RightFingerBase", 27),
    ("RightHandIndex1", 28),
    ("RThumb", 27),
];

/// Metres per CMU BVH unit (CMU inches × 1/0.45).
pub const CMU_METRES_PER_UNIT: f64 = 0.056444;

#[derive(Debug, thiserror::Error)]
pub enum RetargetError {
    #[error("{0}")]
    Skeleton(String),
    #[error("{0}")]
    Options(String),
    /// The BVH file could not be read (its message names the file).
    #[error(transparent)]
    Bvh(#[from] BvhError),
    /// Retargeting the file `path` failed.
    #[error("{}: {error}", path.display())]
    File { path: std::path::PathBuf, error: Box<RetargetError> },
}

#[derive(Clone, Debug)]
pub struct RetargetOptions {
    /// The capture's true frame rate (overrides the header's frame time).
    pub source_fps: Option<f64>,
    pub target_fps: f64,
    /// Metres per BVH unit.
    pub metres_per_unit: f64,
    /// How many body joints the motion drives (22 for DART's layout; the rest keep their rest rotation).
    pub joints: usize,
}

impl Default for RetargetOptions {
    fn default() -> Self {
        RetargetOptions { source_fps: None, target_fps: 30.0, metres_per_unit: CMU_METRES_PER_UNIT, joints: 22 }
    }
}

/// For each joint of `bvh`, its index in [`CMU_JOINTS`]: by MotionBuilder name when every name is one, otherwise
/// by position when the hierarchy has the CMU topology (the 3dsMax-style and lower-case namings of the same
/// skeleton).
pub fn cmu_joint_map(bvh: &Bvh) -> Result<Vec<usize>, RetargetError> {
    let by_name: Option<Vec<usize>> = bvh.joints.iter().map(|j| CMU_JOINTS.iter().position(|c| c.0 == j.name)).collect();
    if let Some(map) = by_name {
        let mut seen = [false; 31];
        for &m in &map {
            seen[m] = true;
        }
        let needed =
            ["Hips", "LeftUpLeg", "LeftLeg", "LeftFoot", "RightUpLeg", "RightLeg", "RightFoot", "LowerBack", "Spine1", "Neck", "Head"];
        if let Some(missing) = needed.iter().find(|n| !seen[CMU_JOINTS.iter().position(|c| c.0 == **n).unwrap_or(0)]) {
            return Err(RetargetError::Skeleton(format!("the skeleton has no `{missing}` joint")));
        }
        return Ok(map);
    }
    let same_shape = bvh.joints.len() == CMU_JOINTS.len()
        && bvh.joints.iter().zip(CMU_JOINTS.iter()).all(|(j, c)| j.parent.map_or(-1, |p| p as i32) == c.1);
    if same_shape {
        return Ok((0..CMU_JOINTS.len()).collect());
    }
    let names: Vec<&str> = bvh.joints.iter().map(|j| j.name.as_str()).collect();
    Err(RetargetError::Skeleton(format!(
        "not the CMU 31-joint skeleton (neither its MotionBuilder joint names nor its hierarchy); joints: {}",
        names.join(", ")
    )))
}

/// BVH y-up (+z forward, +x left) to z-up (−y forward, +x left).
fn to_z_up(v: DVec3) -> DVec3 {
    DVec3::new(v.x, -v.z, v.y)
}

fn to_z_up_rot(r: DMat3) -> DMat3 {
    let m = DMat3::from_cols(DVec3::X, DVec3::Z, -DVec3::Y);
    m * r * m.transpose()
}

/// The orthonormal frame with `up` as z and `side` (made orthogonal) as x.
fn frame(up: DVec3, side: DVec3) -> DMat3 {
    let z = up.normalize();
    let x = (side - z * side.dot(z)).normalize();
    DMat3::from_cols(x, z.cross(x), z)
}

fn smpl_index(body: &BodyModel, name: &str) -> Result<usize, RetargetError> {
    body.joint_names.iter().position(|n| n == name).ok_or_else(|| RetargetError::Skeleton(format!("the body has no `{name}` joint")))
}

/// How each driven body joint's rest correction is found.
enum Aim {
    /// Towards one child.
    Child(&'static str),
    /// Up towards a child, sideways from the right child to the left one.
    Frame(&'static str, &'static str, &'static str),
    /// No child in the driven set: keep the parent's correction.
    Parent,
}

fn aim(joint: &str) -> Aim {
    match joint {
        "pelvis" => Aim::Frame("spine1", "left_hip", "right_hip"),
        "spine3" => Aim::Frame("neck", "left_shoulder", "right_shoulder"),
        "left_hip" => Aim::Child("left_knee"),
        "right_hip" => Aim::Child("right_knee"),
        "spine1" => Aim::Child("spine2"),
        "left_knee" => Aim::Child("left_ankle"),
        "right_knee" => Aim::Child("right_ankle"),
        "spine2" => Aim::Child("spine3"),
        "left_ankle" => Aim::Child("left_foot"),
        "right_ankle" => Aim::Child("right_foot"),
        "neck" => Aim::Child("head"),
        "left_collar" => Aim::Child("left_shoulder"),
        "right_collar" => Aim::Child("right_shoulder"),
        "left_shoulder" => Aim::Child("left_elbow"),
        "right_shoulder" => Aim::Child("right_elbow"),
        "left_elbow" => Aim::Child("left_wrist"),
        "right_elbow" => Aim::Child("right_wrist"),
        _ => Aim::Parent,
    }
}

/// The CMU BVH file `path` read and retargeted onto `body` ([`retarget_cmu`]), its first frame dropped first when
/// `drop_first_frame` (the T-pose some exports put there); the BVH comes back too (its frame count and rate), and a
/// retargeting error names the file.
pub fn retarget_cmu_file(
    path: &std::path::Path,
    drop_first_frame: bool,
    body: &BodyModel,
    opts: &RetargetOptions,
) -> Result<(Bvh, Motion), RetargetError> {
    let mut bvh = Bvh::read(path)?;
    if drop_first_frame {
        bvh.drop_frames(1);
    }
    let motion = retarget_cmu(&bvh, body, opts).map_err(|e| RetargetError::File { path: path.to_path_buf(), error: Box::new(e) })?;
    Ok((bvh, motion))
}

/// Retarget a CMU-skeleton BVH onto `body`'s first `opts.joints` joints (SMPL names and order).
pub fn retarget_cmu(bvh: &Bvh, body: &BodyModel, opts: &RetargetOptions) -> Result<Motion, RetargetError> {
    let fps_in = opts.source_fps.unwrap_or(1.0 / bvh.frame_time);
    if !(fps_in.is_finite() && fps_in > 0.0 && opts.target_fps.is_finite() && opts.target_fps > 0.0) {
        return Err(RetargetError::Options(format!("frame rates must be positive (source {fps_in}, target {})", opts.target_fps)));
    }
    if !(opts.metres_per_unit.is_finite() && opts.metres_per_unit > 0.0) {
        return Err(RetargetError::Options(format!("metres per unit must be positive, not {}", opts.metres_per_unit)));
    }
    let frames_in = bvh.frame_count();
    if frames_in < 2 {
        return Err(RetargetError::Options(format!("the motion has {frames_in} frame(s); at least 2 are needed")));
    }
    let nj = opts.joints.min(body.joint_count());
    let cmu = cmu_joint_map(bvh)?;
    let bone = |name: &str| -> Result<usize, RetargetError> {
        let c = CMU_JOINTS.iter().position(|c| c.0 == name).unwrap_or(usize::MAX);
        cmu.iter().position(|&m| m == c).ok_or_else(|| RetargetError::Skeleton(format!("the skeleton has no `{name}` joint")))
    };
    // The CMU bone driving each body joint (by SMPL name).
    let mut driver = Vec::with_capacity(nj);
    for j in 0..nj {
        let name = &body.joint_names[j];
        let entry =
            SMPL_FROM_CMU.iter().find(|e| e.0 == name).ok_or_else(|| RetargetError::Skeleton(format!("no CMU bone drives `{name}`")))?;
        // The MakeHuman rig calls the index knuckle `LeftHandFinger1`; the BVH calls it `LeftHandIndex1`.
        driver.push(bone(&entry.1.replace("HandFinger1", "HandIndex1"))?);
    }
    let scale = opts.metres_per_unit;
    let rest_fk = bvh.forward_kinematics(None);
    let cmu_rest = |b: usize| to_z_up(rest_fk[b].1) * scale;
    let body_rest = &body.rest_joints;

    // Rest corrections. CMU bones can have zero length (LowerBack and Neck start where Hips and Spine1 do), so a
    // span whose capture direction vanishes is extended to the next joint down the chain, for both skeletons.
    let child_of = |j: usize| -> Option<usize> {
        match aim(&body.joint_names[j]) {
            Aim::Child(c) | Aim::Frame(c, _, _) => smpl_index(body, c).ok().filter(|&c| c < nj),
            Aim::Parent => None,
        }
    };
    let span = |j: usize, mut c: usize| -> Result<(DVec3, DVec3), RetargetError> {
        loop {
            let dc = cmu_rest(driver[c]) - cmu_rest(driver[j]);
            if dc.length() > 1e-6 {
                return Ok((body_rest[c] - body_rest[j], dc));
            }
            c = child_of(c)
                .ok_or_else(|| RetargetError::Skeleton(format!("the capture's `{}` bone has no length", bvh.joints[driver[j]].name)))?;
        }
    };
    let mut correction = vec![DMat3::IDENTITY; nj];
    for j in 0..nj {
        let name = body.joint_names[j].clone();
        correction[j] = match aim(&name) {
            Aim::Child(c) => {
                let (db, dc) = span(j, smpl_index(body, c)?)?;
                DMat3::from_quat(DQuat::from_rotation_arc(db.normalize(), dc.normalize()))
            }
            Aim::Frame(up, left, right) => {
                let (ub, uc) = span(j, smpl_index(body, up)?)?;
                let (l, r) = (smpl_index(body, left)?, smpl_index(body, right)?);
                let fb = frame(ub, body_rest[l] - body_rest[r]);
                let fc = frame(uc, cmu_rest(driver[l]) - cmu_rest(driver[r]));
                fc * fb.transpose()
            }
            Aim::Parent => {
                let p = body.parents[j];
                if p < 0 { DMat3::IDENTITY } else { correction[p as usize] }
            }
        };
        if !correction[j].is_finite() {
            return Err(RetargetError::Skeleton(format!("cannot align the rest pose at `{name}` (degenerate bones)")));
        }
    }
    let leg = |hip: &str, knee: &str, ankle: &str| -> Result<(f64, f64), RetargetError> {
        let (h, k, a) = (smpl_index(body, hip)?, smpl_index(body, knee)?, smpl_index(body, ankle)?);
        let lb = (body_rest[k] - body_rest[h]).length() + (body_rest[a] - body_rest[k]).length();
        let lc = (cmu_rest(driver[k]) - cmu_rest(driver[h])).length() + (cmu_rest(driver[a]) - cmu_rest(driver[k])).length();
        Ok((lb, lc))
    };
    let (lb, lc) = leg("left_hip", "left_knee", "left_ankle")?;
    let (rb, rc) = leg("right_hip", "right_knee", "right_ankle")?;
    if lc <= 0.0 || rc <= 0.0 {
        return Err(RetargetError::Skeleton("the capture's legs have zero length".into()));
    }
    let root_scale = (lb + rb) / (lc + rc);

    // Per source frame: body local rotations (as quaternions) and pelvis position.
    let mut local_q: Vec<DQuat> = Vec::with_capacity(frames_in * nj);
    let mut pelvis: Vec<DVec3> = Vec::with_capacity(frames_in);
    for f in 0..frames_in {
        let fk = bvh.forward_kinematics(Some(f));
        let global: Vec<DMat3> = (0..nj).map(|j| to_z_up_rot(fk[driver[j]].0) * correction[j]).collect();
        for j in 0..nj {
            let p = body.parents[j];
            let local = if p < 0 { global[j] } else { global[p as usize].transpose() * global[j] };
            local_q.push(DQuat::from_mat3(&local).normalize());
        }
        pelvis.push(to_z_up(fk[driver[0]].1) * scale * root_scale);
    }
    if local_q.iter().any(|q| !q.is_finite()) || pelvis.iter().any(|p| !p.is_finite()) {
        return Err(RetargetError::Skeleton("the motion produces non-finite rotations or positions".into()));
    }

    // Resample.
    let duration = (frames_in - 1) as f64 / fps_in;
    let frames_out = (duration * opts.target_fps + 1e-9).floor() as usize + 1;
    let mut rotations: Vec<DMat3> = Vec::with_capacity(frames_out * body.joint_count());
    let mut trans: Vec<DVec3> = Vec::with_capacity(frames_out);
    for k in 0..frames_out {
        let s = k as f64 / opts.target_fps * fps_in;
        let i = (s.floor() as usize).min(frames_in - 1);
        let (i1, w) = if i + 1 < frames_in { (i + 1, s - i as f64) } else { (i, 0.0) };
        for j in 0..body.joint_count() {
            rotations.push(if j < nj {
                let (a, mut b) = (local_q[i * nj + j], local_q[i1 * nj + j]);
                if a.dot(b) < 0.0 {
                    b = -b;
                }
                DMat3::from_quat(a.slerp(b, w).normalize())
            } else {
                DMat3::IDENTITY
            });
        }
        trans.push(pelvis[i].lerp(pelvis[i1], w) - body_rest[0]);
    }

    // Lift onto the floor: the lowest foot contact, as a low percentile of the per-frame lowest foot joint relative
    // to its rest height (robust to a few glitched frames).
    let feet: Vec<usize> =
        ["left_ankle", "right_ankle", "left_foot", "right_foot"].iter().filter_map(|n| smpl_index(body, n).ok()).collect();
    let jc = body.joint_count();
    let posed = |k: usize, t: DVec3| -> Vec<DVec3> {
        skinning_transforms(&body.parents, body_rest, &rotations[k * jc..(k + 1) * jc], t)
            .iter()
            .zip(body_rest)
            .map(|((r, tt), jr)| *r * *jr + *tt)
            .collect()
    };
    let mut lows: Vec<f64> = (0..frames_out)
        .map(|k| {
            let p = posed(k, trans[k]);
            feet.iter().map(|&f| p[f].z - body_rest[f].z).fold(f64::INFINITY, f64::min)
        })
        .collect();
    lows.sort_by(f64::total_cmp);
    let floor = lows[(lows.len() as f64 * 0.02) as usize];
    for t in trans.iter_mut() {
        t.z -= floor;
    }

    let mut poses = Vec::with_capacity(frames_out * nj);
    let mut joints = Vec::with_capacity(frames_out * nj);
    for k in 0..frames_out {
        for j in 0..nj {
            let (axis, angle) = DQuat::from_mat3(&rotations[k * jc + j]).normalize().to_axis_angle();
            let v = if angle.abs() < 1e-12 { DVec3::ZERO } else { axis * angle };
            poses.push(v.to_array());
        }
        let p = posed(k, trans[k]);
        joints.extend(p[..nj].iter().map(|v| v.to_array()));
    }
    Ok(Motion {
        fps: opts.target_fps,
        joint_names: body.joint_names[..nj].to_vec(),
        parents: Some(body.parents[..nj].to_vec()),
        poses,
        trans: trans.iter().map(|t| t.to_array()).collect(),
        betas: Vec::new(),
        gender: "neutral".into(),
        joints: Some(joints),
        contacts: None,
        actions: None,
        steps: None,
    })
}
