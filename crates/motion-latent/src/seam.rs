//! Seam blend: an inference-time correction on top of a model trained for continuity (on by default in `aha
//! motion`, `aha evaluate-model` and everything that rolls out; `--no-seam-blend` shows the raw decoding). A
//! primitive's decoded first frame should carry its history on; the small model misses by 1-2 cm (its decoder's
//! error, see the model card), a jump in position and a kink in velocity at every seam. The blend removes both inside
//! the new primitive, in its canonical frame, on the denormalised features of the frames that are *shown*; the
//! model's next history stays its own decoding, so the blend never changes what the model is conditioned on (and so
//! never changes where, or how fast, it goes).
//!
//! - **Targets** at the first future frame: the history carried on at its last velocity, `2h_{H−1} − h_{H−2}` for
//!   `transl` and the joints, and `(R_{H−1}R_{H−2}ᵀ)·R_{H−1}` for every rotation (global orient and the local body
//!   rotations). The errors `e` (vectors) and `E` (rotations, target · decodedᵀ) are measured there, and the
//!   first-step error `e_v`: what the first step lacks, once the position fade is in, to equal the history's last.
//! - **Blend**: frame `t` gets `w_t·e + φ_t·e_v` added and `slerp(I, E, w_t)` applied, with the fade
//!   `w_t = ½(1 + cos(πt/K))` and the bump `φ_t = t·(1 − t/K)²` for `t < K`, both 0 after; `K` is at most `F − H`
//!   (6 of DART's 8 future frames), so the last `H` frames, the next history, are untouched. `w_0 = 1`, `φ_0 = 0`
//!   put the first frame on the target; `φ` has unit slope at 0, so the first step equals the history's last; both
//!   fade with zero slope, so what they add in acceleration is spread over `K` frames.
//! - **Contacts**: a foot joint (ankles 7, 8, feet 10, 11) planted over the history's last step and the decoded first
//!   step (horizontal speed under 0.5 m/s, the skating threshold) must not slide while the correction fades. While it
//!   stays planted, the whole body (`transl` and every joint) is also shifted by the part of the planted joints'
//!   first-frame offset the fade has given back, so those joints keep their full first-frame correction: they stay
//!   where the history had them and move only as the decoded foot does. After the contact ends the shift is held ([`SeamReport::held`]),
//!   and the caller adds it to the placement of everything that follows (a constant offset moves nothing relative to
//!   the floor). With both feet planted their errors can differ; each then still moves by the change of its own
//!   offset less the mean one per frame ([`SeamReport::planted_slide`]).
//! - The deltas (`transl_delta`, `global_orient_delta`, `joints_delta`) of the changed frames are recomputed as the
//!   forward differences of the blended frames, so the shown rows are consistent features.

use glam::{DMat3, DQuat, DVec3};

use crate::geometry::{Layout, matrix_to_rot6d, rot6d_to_matrix};

/// How the seam blend runs (see the module header).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeamBlend {
    /// Frames over which the correction fades (`K`, at least 1).
    pub frames: usize,
    /// Frame rate of the features, for the planted-foot test.
    pub fps: f64,
}

impl Default for SeamBlend {
    fn default() -> Self {
        SeamBlend { frames: 6, fps: 30.0 }
    }
}

/// What one blend did, in metres: the mean joint error at the first frame, and the largest per-frame horizontal
/// movement the fade adds to a planted foot joint.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SeamReport {
    pub first_frame_error: f64,
    pub planted_slide: f64,
    /// The constant shift left on the primitive's last frames (canonical frame; nonzero only after a planted
    /// foot held the body), to be carried on by everything that follows.
    pub held: DVec3,
}

/// Foot joints looked at for a contact across the seam (SMPL: ankles 7, 8 and feet 10, 11), and the horizontal
/// speed below which one counts as planted (m/s).
const FEET: [usize; 4] = [7, 8, 10, 11];
const PLANTED_SPEED: f64 = 0.5;

fn v3(row: &[f64], at: usize) -> DVec3 {
    crate::geometry::vec3(&row[at..at + 3])
}

fn put(row: &mut [f64], at: usize, v: DVec3) {
    row[at..at + 3].copy_from_slice(&v.to_array());
}

impl SeamBlend {
    /// The fade weight `w_t`.
    pub fn weight(&self, t: usize) -> f64 {
        let k = self.frames.max(1);
        if t >= k { 0.0 } else { 0.5 * (1.0 + (std::f64::consts::PI * t as f64 / k as f64).cos()) }
    }

    /// The velocity bump `φ_t = t·(1 − t/K)²` for `t < K`, 0 after.
    pub fn bump(&self, t: usize) -> f64 {
        let k = self.frames.max(1) as f64;
        let t = t as f64;
        if t >= k { 0.0 } else { t * (1.0 - t / k).powi(2) }
    }

    /// Blend the denormalised decoded `future` `[F, nfeats]` onto the denormalised `history` `[H ≥ 2, nfeats]` it
    /// was decoded from, in place (see the module header). The fade lasts at most `F − H` frames. Meant for the
    /// frames that are shown: the model's next history is the unblended decoding (so the blend never changes what
    /// the model is conditioned on), placed with [`SeamReport::held`] added.
    pub fn apply(&self, history: &[f64], future: &mut [f64], layout: Layout) -> SeamReport {
        let nf = layout.width();
        let (h, f) = (history.len() / nf, future.len() / nf);
        if h < 2 || f < 2 || !history.len().is_multiple_of(nf) || !future.len().is_multiple_of(nf) {
            return SeamReport::default();
        }
        // The fade ends H frames before the primitive does: its last H frames, the next history, are then the
        // decoded ones up to a constant shift (`held`), which the caller carries on in the placement.
        let k = SeamBlend { frames: self.frames.clamp(1, (f - h).max(1)), fps: self.fps };
        let (h1, h0) = (&history[(h - 1) * nf..h * nf], &history[(h - 2) * nf..(h - 1) * nf]);
        let (jp, tr, poses) = (layout.joints_pos().start, layout.transl().start, layout.poses_6d().start);
        let nj = layout.joints;
        // Errors at the first future frame.
        let carried = |at: usize| 2.0 * v3(h1, at) - v3(h0, at);
        let joint_err: Vec<DVec3> = (0..nj).map(|j| carried(jp + 3 * j) - v3(future, jp + 3 * j)).collect();
        let transl_err = carried(tr) - v3(future, tr);
        // The velocity error left at the first step once the position fade is in (what the first step lacks to
        // equal the history's last one), added through the bump `φ_t·e_v`, which starts at 0 with unit slope and is
        // back to 0 at K: the first step is the history's, and the primitive ends where the decoder put it.
        let (w1, phi1) = (k.weight(1), k.bump(1));
        let step_err =
            |at: usize, e: DVec3| ((v3(h1, at) - v3(h0, at)) - (v3(future, nf + at) - v3(future, at)) - (w1 - 1.0) * e) / phi1.max(1e-6);
        let joint_verr: Vec<DVec3> = (0..nj).map(|j| step_err(jp + 3 * j, joint_err[j])).collect();
        let transl_verr = step_err(tr, transl_err);
        // Offsets per frame: the position fade plus the velocity bump.
        let offset = |t: usize, e: DVec3, ev: DVec3| k.weight(t) * e + k.bump(t) * ev;
        let rot_err: Vec<DQuat> = (0..nj)
            .map(|j| {
                let at = poses + 6 * j;
                let (r1, r0) = (rot6d_to_matrix(&h1[at..at + 6]), rot6d_to_matrix(&h0[at..at + 6]));
                let target = r1 * r0.transpose() * r1;
                DQuat::from_mat3(&(target * rot6d_to_matrix(&future[at..at + 6]).transpose())).normalize()
            })
            .collect();
        // Planted foot joints and how long the decoded future keeps them planted.
        let speed = |a: DVec3, b: DVec3| (a.x - b.x).hypot(a.y - b.y) * k.fps;
        let planted: Vec<usize> = FEET
            .iter()
            .copied()
            .filter(|&j| j < nj)
            .filter(|&j| speed(v3(h1, jp + 3 * j), v3(h0, jp + 3 * j)) < PLANTED_SPEED)
            .filter(|&j| speed(v3(future, nf + jp + 3 * j), v3(future, jp + 3 * j)) < PLANTED_SPEED)
            .collect();
        let span = (1..f)
            .take_while(|&t| {
                planted.iter().all(|&j| speed(v3(future, t * nf + jp + 3 * j), v3(future, (t - 1) * nf + jp + 3 * j)) < PLANTED_SPEED)
            })
            .count();
        // While planted, the body is shifted so the planted joints keep their first-frame offset; held after.
        let shift = |t: usize| {
            if planted.is_empty() {
                return DVec3::ZERO;
            }
            let t = t.min(span);
            let lost: DVec3 = planted.iter().map(|&j| joint_err[j] - offset(t, joint_err[j], joint_verr[j])).sum();
            lost / planted.len() as f64
        };
        let mut report = SeamReport {
            first_frame_error: joint_err.iter().map(|e| e.length()).sum::<f64>() / nj.max(1) as f64,
            planted_slide: 0.0,
            held: shift(f),
        };
        for &j in &planted {
            for t in 0..span.min(f - 1) {
                let moved = |t: usize| offset(t, joint_err[j], joint_verr[j]) + shift(t);
                let d = moved(t + 1) - moved(t);
                report.planted_slide = report.planted_slide.max(d.x.hypot(d.y));
            }
        }
        // The changed frames: those with a nonzero weight or a changing shift; later ones only move rigidly.
        let changed = k.frames.max(span + 1).min(f);
        for t in 0..f {
            let (w, s) = (k.weight(t), shift(t));
            let row = &mut future[t * nf..(t + 1) * nf];
            put(row, tr, v3(row, tr) + offset(t, transl_err, transl_verr) + s);
            for j in 0..nj {
                let at = jp + 3 * j;
                put(row, at, v3(row, at) + offset(t, joint_err[j], joint_verr[j]) + s);
                if w > 0.0 {
                    let at = poses + 6 * j;
                    let r = DMat3::from_quat(DQuat::IDENTITY.slerp(rot_err[j], w)) * rot6d_to_matrix(&row[at..at + 6]);
                    row[at..at + 6].copy_from_slice(&matrix_to_rot6d(&r));
                }
            }
        }
        // Forward-difference deltas of the changed frames (the last frame's delta looks past the primitive: kept).
        for t in 0..changed.min(f - 1) {
            let (a, b) = future.split_at_mut((t + 1) * nf);
            let (row, next) = (&mut a[t * nf..], &b[..nf]);
            put(row, layout.transl_delta().start, v3(next, tr) - v3(row, tr));
            let (ga, gb) = (rot6d_to_matrix(&row[poses..poses + 6]), rot6d_to_matrix(&next[poses..poses + 6]));
            row[layout.orient_delta()].copy_from_slice(&matrix_to_rot6d(&(gb * ga.transpose())));
            for j in 0..nj {
                put(row, layout.joints_delta().start + 3 * j, v3(next, jp + 3 * j) - v3(row, jp + 3 * j));
            }
        }
        report
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A frame of features: every joint at `x + 0.1j` along x (foot 10 at `foot`), identity rotations.
    fn frame(layout: Layout, x: f64, foot: f64, y: f64) -> Vec<f64> {
        let nf = layout.width();
        let mut row = vec![0.0; nf];
        let id = matrix_to_rot6d(&DMat3::IDENTITY);
        for j in 0..layout.joints {
            let at = layout.poses_6d().start + 6 * j;
            row[at..at + 6].copy_from_slice(&id);
            let p = layout.joints_pos().start + 3 * j;
            row[p] = if j == 10 { foot } else { x + 0.1 * j as f64 };
            row[p + 1] = y;
        }
        row[0] = x;
        row
    }

    #[test]
    fn the_blend_makes_the_seam_continuous_and_fades_out() {
        let layout = Layout::DART;
        let nf = layout.width();
        // The history walks 2 cm/frame along x (foot 10 swinging with it); the decoded future continues at the
        // same speed but starts 3 cm off along y.
        let history = [frame(layout, 0.0, 1.0, 0.0), frame(layout, 0.02, 1.02, 0.0)].concat();
        let mut future: Vec<f64> = (0..8).flat_map(|t| frame(layout, 0.04 + 0.02 * t as f64, 1.04 + 0.02 * t as f64, 0.03)).collect();
        let blend = SeamBlend::default();
        let report = blend.apply(&history, &mut future, layout);
        assert!((report.first_frame_error - 0.03).abs() < 1e-9, "{report:?}");
        let y = |t: usize, j: usize| future[t * nf + layout.joints_pos().start + 3 * j + 1];
        assert!(y(0, 3).abs() < 1e-12, "the first frame lands on the carried-on history");
        // By frame K the decoded motion is back as it was.
        let mut long: Vec<f64> = (0..10).flat_map(|t| frame(layout, 0.04 + 0.02 * t as f64, 1.04 + 0.02 * t as f64, 0.03)).collect();
        SeamBlend::default().apply(&history, &mut long, layout);
        let yl = |t: usize| long[t * nf + layout.joints_pos().start + 3 * 3 + 1];
        assert!((yl(8) - 0.03).abs() < 1e-12 && (yl(9) - 0.03).abs() < 1e-12);
        // The first step equals the history's last (no step in y), and the deltas are forward differences.
        assert!(y(1, 3).abs() < 1e-12);
        for t in 0..7 {
            assert!(y(t + 1, 3) >= y(t, 3) - 1e-12);
            let d = future[t * nf + layout.joints_delta().start + 3 * 3 + 1];
            assert!((d - (y(t + 1, 3) - y(t, 3))).abs() < 1e-12);
        }
    }

    #[test]
    fn a_planted_foot_keeps_its_place_while_the_correction_fades() {
        let layout = Layout::DART;
        let nf = layout.width();
        // Foot 10 stands at x = 0.5 in the history; the decoded future plants it 3 cm off along y for 5 frames.
        let history = [frame(layout, 0.0, 0.5, 0.0), frame(layout, 0.02, 0.5, 0.0)].concat();
        let mut future: Vec<f64> = (0..8)
            .flat_map(|t| {
                let foot = if t < 5 { 0.5 } else { 0.5 + 0.03 * (t - 4) as f64 };
                frame(layout, 0.04 + 0.02 * t as f64, foot, 0.03)
            })
            .collect();
        let report = SeamBlend::default().apply(&history, &mut future, layout);
        let foot = |t: usize| v3(&future[t * nf..], layout.joints_pos().start + 30);
        for t in 0..5 {
            assert!((foot(t) - DVec3::new(0.5, 0.0, 0.0)).length() < 1e-9, "frame {t}: {:?}", foot(t));
        }
        assert!(report.planted_slide < 1e-9, "{report:?}");
        // A rotation error is blended in the same way: the first frame's orientation is the carried-on one.
        let mut turned = future.clone();
        let at = layout.poses_6d().start;
        turned[at..at + 6].copy_from_slice(&matrix_to_rot6d(&DMat3::from_rotation_z(0.1)));
        SeamBlend::default().apply(&history, &mut turned, layout);
        let r = rot6d_to_matrix(&turned[at..at + 6]);
        assert!((r - DMat3::IDENTITY).abs_diff_eq(DMat3::ZERO, 1e-9));
    }
}
