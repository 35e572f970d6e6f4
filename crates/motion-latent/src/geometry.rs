//! DART's motion representation and frames (`utils/smpl_utils.py`; `dart_motion.md` §1.2-1.3), generic in the
//! joint count J.
//!
//! Per frame, `12 + 12J` values in this order: `transl` 3 (the SMPL-X `transl` parameter, not the pelvis),
//! `poses_6d` 6J (global orient then body joints, pytorch3d 6D = the first two rows), `transl_delta` 3,
//! `global_orient_delta_6d` 6 (of `R[t+1]·R[t]ᵀ`), `joints` 3J, `joints_delta` 3J (forward differences).
//!
//! Canonical frames: from the joints of a window's first frame, `x` = right hip − left hip flattened to the floor,
//! `z` = up, `y = z × x`; origin at the pelvis. With `δ` the rest-pose pelvis offset (rotations act about the
//! pelvis, so `transl + δ` is the pelvis): world from canonical is `G_w = R·G`, `transl_w = R(transl + δ) − δ + t`,
//! `joints_w = R·joints + t`, deltas rotated by `R` (orientation deltas conjugated).

use crate::error::{MotionError, Result};
use glam::{DMat3, DVec3};

/// Where each part of a frame's features lies, for `joints` joints.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Layout {
    pub joints: usize,
}

impl Layout {
    pub const DART: Layout = Layout { joints: 22 };

    pub fn width(&self) -> usize {
        12 + 12 * self.joints
    }
    pub fn transl(&self) -> std::ops::Range<usize> {
        0..3
    }
    pub fn poses_6d(&self) -> std::ops::Range<usize> {
        3..3 + 6 * self.joints
    }
    pub fn transl_delta(&self) -> std::ops::Range<usize> {
        let s = 3 + 6 * self.joints;
        s..s + 3
    }
    pub fn orient_delta(&self) -> std::ops::Range<usize> {
        let s = 6 + 6 * self.joints;
        s..s + 6
    }
    pub fn joints_pos(&self) -> std::ops::Range<usize> {
        let s = 12 + 6 * self.joints;
        s..s + 3 * self.joints
    }
    pub fn joints_delta(&self) -> std::ops::Range<usize> {
        let s = 12 + 9 * self.joints;
        s..s + 3 * self.joints
    }
}

/// pytorch3d `rotation_6d_to_matrix`: Gram-Schmidt on the two rows, third row their cross product.
pub fn rot6d_to_matrix(d: &[f64]) -> DMat3 {
    let normalize = |v: DVec3| v / v.length().max(1e-12);
    let a1 = DVec3::new(d[0], d[1], d[2]);
    let a2 = DVec3::new(d[3], d[4], d[5]);
    let b1 = normalize(a1);
    let b2 = normalize(a2 - b1.dot(a2) * b1);
    let b3 = b1.cross(b2);
    DMat3::from_cols(b1, b2, b3).transpose()
}

/// pytorch3d `matrix_to_rotation_6d`: the first two rows.
pub fn matrix_to_rot6d(m: &DMat3) -> [f64; 6] {
    let (r0, r1) = (m.row(0), m.row(1));
    [r0.x, r0.y, r0.z, r1.x, r1.y, r1.z]
}

/// A row-major 3x3 from 9 values.
pub fn mat_from_rows(v: &[f64]) -> DMat3 {
    DMat3::from_cols_array(&[v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8]]).transpose()
}

/// Row-major values of a matrix.
pub fn mat_to_rows(m: &DMat3) -> [f64; 9] {
    m.transpose().to_cols_array()
}

pub(crate) fn vec3(v: &[f64]) -> DVec3 {
    DVec3::new(v[0], v[1], v[2])
}

/// DART's `get_new_coordinate` from one frame's joints: (rotation with columns x, y, z; origin).
pub fn canonical_frame(joints: &[DVec3]) -> (DMat3, DVec3) {
    let mut x = joints[2] - joints[1];
    x.z = 0.0;
    let x = x / x.length();
    let z = DVec3::Z;
    let y = z.cross(x);
    let y = y / y.length();
    (DMat3::from_cols(x, y, z), joints[0])
}

/// One frame as SMPL parameters and joints.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyFrame {
    pub transl: DVec3,
    pub global_orient: DMat3,
    /// Local rotations of joints 1..J.
    pub body_pose: Vec<DMat3>,
    pub joints: Vec<DVec3>,
}

/// Features of one frame as SMPL parameters in the features' own (canonical) frame.
pub fn frame_from_features(f: &[f64], layout: Layout) -> BodyFrame {
    let p = &f[layout.poses_6d()];
    let rots: Vec<DMat3> = p.chunks_exact(6).map(rot6d_to_matrix).collect();
    BodyFrame {
        transl: vec3(&f[layout.transl()]),
        global_orient: rots[0],
        body_pose: rots[1..].to_vec(),
        joints: f[layout.joints_pos()].chunks_exact(3).map(vec3).collect(),
    }
}

/// A canonical frame placed in the world: `R`, `t` and the pelvis offset `δ`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub rotation: DMat3,
    pub translation: DVec3,
    pub pelvis_delta: DVec3,
}

impl Placement {
    /// `transform_primitive_to_world` for one frame.
    pub fn to_world(&self, b: &BodyFrame) -> BodyFrame {
        let (r, t, d) = (self.rotation, self.translation, self.pelvis_delta);
        BodyFrame {
            transl: r * (b.transl + d) - d + t,
            global_orient: r * b.global_orient,
            body_pose: b.body_pose.clone(),
            joints: b.joints.iter().map(|j| r * *j + t).collect(),
        }
    }
}

/// Re-canonicalise history features (`get_blended_feature`, `use_predicted_joints = True`): the new frame comes
/// from the predicted joints of the first history frame; returns the new features, the local frame (R, t) and the
/// updated placement.
pub fn recanonicalise(history: &[f64], layout: Layout, placement: &Placement) -> (Vec<f64>, DMat3, DVec3, Placement) {
    let w = layout.width();
    let first = frame_from_features(&history[..w], layout);
    let (r, t) = canonical_frame(&first.joints);
    let rt = r.transpose();
    let d = placement.pelvis_delta;
    let mut out = history.to_vec();
    for f in out.chunks_exact_mut(w) {
        let g = rot6d_to_matrix(&f[layout.poses_6d()][..6]);
        let g6 = matrix_to_rot6d(&(rt * g));
        f[layout.poses_6d()][..6].copy_from_slice(&g6);
        let od = rot6d_to_matrix(&f[layout.orient_delta()]);
        f[layout.orient_delta()].copy_from_slice(&matrix_to_rot6d(&(rt * od * r)));
        let td = rt * vec3(&f[layout.transl_delta()]);
        f[layout.transl_delta()].copy_from_slice(&td.to_array());
        let tr = rt * (vec3(&f[layout.transl()]) + d - t) - d;
        f[layout.transl()].copy_from_slice(&tr.to_array());
        for j in f[layout.joints_pos()].chunks_exact_mut(3) {
            j.copy_from_slice(&(rt * (vec3(j) - t)).to_array());
        }
        for j in f[layout.joints_delta()].chunks_exact_mut(3) {
            j.copy_from_slice(&(rt * vec3(j)).to_array());
        }
    }
    let new = Placement { rotation: placement.rotation * r, translation: placement.rotation * t + placement.translation, pelvis_delta: d };
    (out, r, t, new)
}

/// `a·bᵀ`.
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}

/// The matrix whose first two rows are a 6D gradient (the third row zero): `∂L/∂X` of `matrix_to_rot6d(X)`.
fn rot6d_grad_matrix(g: &[f64]) -> DMat3 {
    DMat3::from_cols(DVec3::new(g[0], g[1], g[2]), DVec3::new(g[3], g[4], g[5]), DVec3::ZERO).transpose()
}

/// Reverse mode of [`rot6d_to_matrix`] (Gram-Schmidt and the cross product): `∂L/∂d` from `∂L/∂M`.
pub fn rot6d_to_matrix_backward(d: &[f64], g: DMat3) -> [f64; 6] {
    let a1 = DVec3::new(d[0], d[1], d[2]);
    let a2 = DVec3::new(d[3], d[4], d[5]);
    let n1 = a1.length().max(1e-12);
    let b1 = a1 / n1;
    let u = a2 - b1.dot(a2) * b1;
    let nu = u.length().max(1e-12);
    let b2 = u / nu;
    let (mut gb1, mut gb2, gb3) = (g.row(0), g.row(1), g.row(2));
    // b3 = b1 × b2.
    gb1 += b2.cross(gb3);
    gb2 += gb3.cross(b1);
    // b2 = u/|u|, u = a2 − (b1·a2) b1.
    let gu = (gb2 - b2 * b2.dot(gb2)) / nu;
    let ga2 = gu - b1 * b1.dot(gu);
    gb1 -= a2 * b1.dot(gu) + gu * b1.dot(a2);
    // b1 = a1/|a1|.
    let ga1 = (gb1 - b1 * b1.dot(gb1)) / n1;
    [ga1.x, ga1.y, ga1.z, ga2.x, ga2.y, ga2.z]
}

/// What [`recanonicalise`]'s outputs are worth: `∂L/∂(new history)` (denormalised features, as it returns them)
/// and `∂L/∂` the new placement's rotation (`∂L/∂R_ij` at `(i, j)`) and translation.
pub struct RecanonGrad<'a> {
    pub history: &'a [f64],
    pub rotation: DMat3,
    pub translation: DVec3,
}

/// Reverse mode of [`recanonicalise`] (`pelvis_delta` a constant): `∂L/∂history` and `∂L/∂` the old placement's
/// rotation and translation from [`RecanonGrad`]. The local frame depends on the first row's joints: the origin on
/// the pelvis, the angle `θ = atan2(Δy, Δx)` of right hip − left hip.
pub fn recanonicalise_backward(history: &[f64], layout: Layout, placement: &Placement, g: &RecanonGrad) -> (Vec<f64>, DMat3, DVec3) {
    let w = layout.width();
    let first = frame_from_features(&history[..w], layout);
    let (r, t) = canonical_frame(&first.joints);
    let rt = r.transpose();
    let d = placement.pelvis_delta;
    // The new placement: R' = R·r, t' = R·t + t_old.
    let g_place_r = g.rotation * rt + outer(g.translation, t);
    let g_place_t = g.translation;
    let mut g_r = placement.rotation.transpose() * g.rotation;
    let mut g_t = placement.rotation.transpose() * g.translation;
    let mut out = vec![0.0; history.len()];
    for (row, (f, go)) in history.chunks_exact(w).zip(g.history.chunks_exact(w)).enumerate() {
        let gi = &mut out[row * w..(row + 1) * w];
        gi.copy_from_slice(go);
        // Global orientation: X = rᵀ·G.
        let p6 = &f[layout.poses_6d()][..6];
        let gm = rot6d_to_matrix(p6);
        let gx = rot6d_grad_matrix(&go[layout.poses_6d()][..6]);
        g_r += gm * gx.transpose();
        gi[layout.poses_6d()][..6].copy_from_slice(&rot6d_to_matrix_backward(p6, r * gx));
        // Orientation delta: X = rᵀ·O·r.
        let o6 = &f[layout.orient_delta()];
        let om = rot6d_to_matrix(o6);
        let gx = rot6d_grad_matrix(&go[layout.orient_delta()]);
        g_r += om * r * gx.transpose() + om.transpose() * r * gx;
        gi[layout.orient_delta()].copy_from_slice(&rot6d_to_matrix_backward(o6, r * gx * rt));
        // Vectors: rᵀ(a − o) for an offset o that is t or 0 (plus δ for transl).
        let mut vector = |range: std::ops::Range<usize>, offset: DVec3, moves: bool, gi: &mut [f64]| {
            for k in range.step_by(3) {
                let gv = vec3(&go[k..k + 3]);
                let a = vec3(&f[k..k + 3]) + offset;
                g_r += outer(a, gv);
                let back = r * gv;
                gi[k..k + 3].copy_from_slice(&back.to_array());
                if moves {
                    g_t -= back;
                }
            }
        };
        vector(layout.transl(), d - t, true, gi);
        vector(layout.transl_delta(), DVec3::ZERO, false, gi);
        vector(layout.joints_pos(), -t, true, gi);
        vector(layout.joints_delta(), DVec3::ZERO, false, gi);
    }
    // r = R_z(θ): ∂r/∂θ has columns (−sin θ, cos θ, 0), (−cos θ, −sin θ, 0), 0.
    let (c, s) = (r.x_axis.x, r.x_axis.y);
    let dr = DMat3::from_cols(DVec3::new(-s, c, 0.0), DVec3::new(-c, -s, 0.0), DVec3::ZERO);
    let g_theta = g_r.x_axis.dot(dr.x_axis) + g_r.y_axis.dot(dr.y_axis);
    let hips = first.joints[2] - first.joints[1];
    let n2 = hips.x * hips.x + hips.y * hips.y;
    let (gx, gy) = (-g_theta * hips.y / n2, g_theta * hips.x / n2);
    let jp = layout.joints_pos().start;
    out[jp] += g_t.x;
    out[jp + 1] += g_t.y;
    out[jp + 2] += g_t.z;
    out[jp + 3] -= gx;
    out[jp + 4] -= gy;
    out[jp + 6] += gx;
    out[jp + 7] += gy;
    (out, g_place_r, g_place_t)
}

/// Features of world `frames` (`calc_features` after `canonicalize`): the frames are expressed in the canonical
/// frame of the first frame's joints, and deltas are forward differences, so T frames give T − 1 feature rows.
/// Returns the rows and the placement of that canonical frame.
pub fn features_from_frames(frames: &[BodyFrame], layout: Layout, pelvis_delta: DVec3) -> Result<(Vec<f64>, Placement)> {
    if frames.len() < 2 {
        return Err(MotionError::Shape(format!("{} frames give no features; at least 2 are needed", frames.len())));
    }
    if let Some(bad) = frames.iter().position(|f| f.joints.len() != layout.joints || f.body_pose.len() + 1 != layout.joints) {
        return Err(MotionError::Shape(format!("frame {bad} does not have {} joints", layout.joints)));
    }
    let (r, t) = canonical_frame(&frames[0].joints);
    let place = Placement { rotation: r, translation: t, pelvis_delta };
    Ok((features_in_frame(frames, layout, &place), place))
}

/// Features of world `frames` expressed in the given canonical frame (`place`, as [`Placement::to_world`] maps it
/// back): T frames give T − 1 rows. Scheduled rollout training uses it to put the real future of a clip into the
/// frame the model's own predicted history defines.
pub fn features_in_frame(frames: &[BodyFrame], layout: Layout, place: &Placement) -> Vec<f64> {
    let (r, t, d) = (place.rotation, place.translation, place.pelvis_delta);
    let rt = r.transpose();
    let canon: Vec<BodyFrame> = frames
        .iter()
        .map(|f| BodyFrame {
            transl: rt * (f.transl + d - t) - d,
            global_orient: rt * f.global_orient,
            body_pose: f.body_pose.clone(),
            joints: f.joints.iter().map(|j| rt * (*j - t)).collect(),
        })
        .collect();
    let w = layout.width();
    let mut out = vec![0.0; frames.len().saturating_sub(1) * w];
    for (k, row) in out.chunks_exact_mut(w).enumerate() {
        let (a, b) = (&canon[k], &canon[k + 1]);
        row[layout.transl()].copy_from_slice(&a.transl.to_array());
        let p = &mut row[layout.poses_6d()];
        p[..6].copy_from_slice(&matrix_to_rot6d(&a.global_orient));
        for (j, m) in a.body_pose.iter().enumerate() {
            p[6 * (j + 1)..6 * (j + 2)].copy_from_slice(&matrix_to_rot6d(m));
        }
        row[layout.transl_delta()].copy_from_slice(&(b.transl - a.transl).to_array());
        row[layout.orient_delta()].copy_from_slice(&matrix_to_rot6d(&(b.global_orient * a.global_orient.transpose())));
        for (j, (pa, pb)) in a.joints.iter().zip(&b.joints).enumerate() {
            row[layout.joints_pos()][3 * j..3 * j + 3].copy_from_slice(&pa.to_array());
            row[layout.joints_delta()][3 * j..3 * j + 3].copy_from_slice(&(*pb - *pa).to_array());
        }
    }
    out
}

/// The body frames of a 22-joint (or any `layout`) motion with world joints.
pub fn frames_from_motion(m: &gs_core::motion::Motion, layout: Layout) -> Result<Vec<BodyFrame>> {
    let j = m.joint_count();
    if j != layout.joints {
        return Err(MotionError::Shape(format!("the motion has {j} joints; the model needs {}", layout.joints)));
    }
    let joints = m.joints.as_ref().ok_or_else(|| MotionError::Shape("the motion has no `joints` array".into()))?;
    let rot = |p: &[f64; 3]| {
        let v = DVec3::from_array(*p);
        DMat3::from_axis_angle(v.normalize_or(DVec3::X), v.length())
    };
    Ok((0..m.frame_count())
        .map(|t| {
            let poses = m.frame_poses(t);
            BodyFrame {
                transl: DVec3::from_array(m.trans[t]),
                global_orient: rot(&poses[0]),
                body_pose: poses[1..].iter().map(rot).collect(),
                joints: joints[t * j..(t + 1) * j].iter().map(|p| DVec3::from_array(*p)).collect(),
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn six_d_round_trip() {
        let m = DMat3::from_euler(glam::EulerRot::XYZ, 0.3, -1.1, 2.0);
        let back = rot6d_to_matrix(&matrix_to_rot6d(&m));
        assert!((back - m).abs().to_cols_array().iter().all(|&e| e < 1e-12));
        assert_eq!(Layout::DART.width(), 276);
        assert_eq!(Layout::DART.joints_delta().end, 276);
    }

    #[test]
    fn features_round_trip_through_the_world() {
        // Three world frames of a 4-joint toy skeleton walking and turning: features then back to the world.
        let layout = Layout { joints: 4 };
        let d = DVec3::new(0.0, -0.3, 0.01);
        let frames: Vec<BodyFrame> = (0..3)
            .map(|k| {
                let yaw = DMat3::from_rotation_z(0.4 + 0.1 * k as f64);
                let base = DVec3::new(0.1 * k as f64, 0.05, 0.9);
                BodyFrame {
                    transl: base - d,
                    global_orient: yaw * DMat3::from_rotation_x(0.05 * k as f64),
                    body_pose: vec![DMat3::from_rotation_y(0.2 * k as f64); 3],
                    joints: vec![
                        base,
                        base + yaw * DVec3::new(0.1, 0.0, -0.1),
                        base + yaw * DVec3::new(-0.1, 0.0, -0.1),
                        base + DVec3::Z * 0.3,
                    ],
                }
            })
            .collect();
        let (feats, place) = features_from_frames(&frames, layout, d).unwrap();
        assert_eq!(feats.len(), 2 * layout.width());
        for k in 0..2 {
            let back = place.to_world(&frame_from_features(&feats[k * layout.width()..(k + 1) * layout.width()], layout));
            assert!((back.transl - frames[k].transl).length() < 1e-12);
            assert!((back.global_orient - frames[k].global_orient).abs().to_cols_array().iter().all(|&e| e < 1e-12));
            for (a, b) in back.joints.iter().zip(&frames[k].joints) {
                assert!((*a - *b).length() < 1e-12);
            }
        }
        // The canonical frame: pelvis at the origin, hips along x.
        let j = frame_from_features(&feats[..layout.width()], layout).joints;
        assert!(j[0].length() < 1e-12 && (j[2] - j[1]).y.abs() < 1e-12);
    }
}
