//! The push-out: small, smooth per-frame translations of the whole body that take every joint out of the scene.
//!
//! The latent optimisation pays φ on the joints but cannot forbid it: a walk has [`super::SceneOptions::iterations`] Adam
//! steps a primitive, and a swinging foot that clips a chair leg while stepping in to a seat, or a knee that
//! touches a table top while standing up, stays there. Over layouts 3000-3011 of the scene table every run had a
//! joint 2.2-5.5 cm inside φ (ankles and feet in walks, stops and turns next to the furniture, knees in stand-ups;
//! none under the floor), the depth issue 16 allows is 2 cm. After the rollout, the body of frame `t` moves by `δ_t`
//! minimising, by Gauss-Newton over all frames at once,
//!
//! `E(δ) = w_d Σ_t Σ_j [m_j − φ̃(x_tj + δ_t)]₊² + Σ_t δ_tᵀ T_t δ_t + w_v Σ_t ‖δ_{t+1} − δ_t‖²
//!        + w_a Σ_t ‖δ_{t+1} − 2δ_t + δ_{t−1}‖² + w_r Σ_t ‖δ_t‖²`
//!
//! with `m_j = min(clear_m, r_j)` ([`BODY_RADII_M`]: the feet's joints stand on the floor with margin 0; on frames
//! whose pelvis rests on its seat the pelvis and hips, and on frames whose hand touches its point that wrist, get
//! [`CONTACT_MARGIN_M`]), `T_t = w_t v̂v̂ᵀ` against a push
//! along the pelvis's horizontal direction of motion `v̂` (which would hold a walker back and let it catch up: a
//! stall and a jump), and `φ̃` φ with a way out of thin objects (`phi_out`). Weights (the defaults): the depth
//! `w_d = 10⁴` nearly a constraint; `√(w_v / w_r) ≈ 11` frames is how far a push spreads before and after the frames
//! that need it, and the acceleration term spreads the ramp's ends (a body carried past a table's edge, clipping it
//! by 4 cm at 1.2 m/s: the push changes by at most 6 mm a frame, 14 mm without it; test
//! `the_push_out_takes_a_body_clipping_a_table_out_of_it_smoothly`). Each Gauss-Newton step solves the normal
//! equations, banded (3 unknowns a frame, frames coupled two apart), by banded Cholesky; it is taken, lengthened
//! (×2, ×4) or halved, whichever first lowers `E`, and no frame moves farther than [`PushOut::max_m`]. The joints
//! move with the translation, rigidly: poses and the model's history are untouched, so it changes nothing the
//! rollout chose, only where the body stands.
//!
//! Measured on the scene table's layouts 3000-3011 (seed 0, the set it was tuned on): a joint deeper than 2 cm in
//! 12 → 1 of 12 runs, pushes of 3-9 cm, walks' skating ratio 0.230 → 0.233 and DART skate 0.049 → 0.047 m/s (means
//! of the runs), each action's successes unchanged; the one left is a foot through the middle of a chair leg, whose
//! φ is a 3.5 cm pit with gradients under 0.4 that point every way from its centre. Over seeds 0-2 (36 runs): 32 →
//! 8 runs with a joint deeper than 2 cm, skating 0.222 → 0.223, and two outcomes at their tolerance's edge lost (a
//! sit held 1.17 → 0.93 s, a reach 0.049 → 0.053 m).
//!
//! It is the motion's counterpart of `contact-refine`'s penetration term (which moves sparse human Gaussians after
//! posing, against the same φ); on its own it leaves contacts to that stage.

use glam::{DMat3, DVec3};
use navmap::NavMap;

use super::loss::BODY_RADII_M;
use super::{LEFT_WRIST, RIGHT_WRIST};
use crate::geometry::BodyFrame;

/// How the push-out weighs depth against moving the body (see the module notes).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PushOut {
    /// How far out of φ each joint is taken (metres), at most its body radius.
    pub clear_m: f64,
    pub w_depth: f64,
    pub w_smooth: f64,
    pub w_accel: f64,
    pub w_rest: f64,
    /// Weight of a push along the way the pelvis moves (horizontally, at walking speed; in proportion below
    /// [`TRACK_SPEED`]): a push along the track would hold the body back and let it catch up, a stall and a jump.
    pub w_track: f64,
    /// No frame moves farther than this (metres): a joint deeper than a push of this size can free (a shin through
    /// a seat, a joint caught in a panel thinner than a voxel, whose φ has no way out) stays where it is.
    pub max_m: f64,
    /// Gauss-Newton steps at most (it stops when a step moves no frame more than 0.1 mm).
    pub iterations: usize,
}

impl Default for PushOut {
    fn default() -> Self {
        PushOut { clear_m: 0.01, w_depth: 1e4, w_smooth: 5000.0, w_accel: 5e4, w_rest: 40.0, w_track: 1e3, max_m: 0.1, iterations: 20 }
    }
}

/// What a push-out did: the deepest joint (φ below zero, metres) before and after, the largest translation and how
/// many frames moved more than a millimetre.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize)]
pub struct PushReport {
    pub deepest_before_m: f64,
    pub deepest_after_m: f64,
    pub max_push_m: f64,
    pub frames_moved: usize,
}

/// The deepest joint of `frames` in φ (metres below φ's zero level; 0 when none is inside or there is no φ).
pub fn deepest(frames: &[BodyFrame], map: &NavMap) -> f64 {
    frames.iter().flat_map(|f| f.joints.iter()).filter_map(|j| map.phi(j.to_array())).fold(0.0, |d, (phi, _)| d.max(-phi))
}

/// Speed at which [`PushOut::w_track`] applies in full (m/s).
pub const TRACK_SPEED: f64 = 0.5;

/// Per frame, the track term's matrix `w v̂v̂ᵀ` (`v̂` the pelvis's horizontal direction of motion, by central
/// differences, its weight in proportion to its speed up to [`TRACK_SPEED`]).
fn track(frames: &[BodyFrame], w: f64, fps: f64) -> Vec<DMat3> {
    let n = frames.len();
    (0..n)
        .map(|t| {
            let (a, b) = (t.saturating_sub(1), (t + 1).min(n.saturating_sub(1)));
            if b <= a {
                return DMat3::ZERO;
            }
            let v = (frames[b].joints[0] - frames[a].joints[0]) * (fps / (b - a) as f64);
            let v = DVec3::new(v.x, v.y, 0.0);
            let speed = v.length();
            if speed < 1e-6 {
                return DMat3::ZERO;
            }
            let u = v / speed;
            DMat3::from_cols(u * u.x, u * u.y, u * u.z) * (w * (speed / TRACK_SPEED).min(1.0))
        })
        .collect()
}

/// How far into φ a contact the rollout reached may stay (metres): the pelvis and hips on the frames where they rest
/// on a seat, a reaching wrist on the frames where its hand touches its point. φ's zero level lies 1-3 cm above a
/// seat's or a table's top, and the sit and the reach are judged against the top (the pelvis ±5 cm over its seated
/// height, the hand within 5 cm of the point): a push there would lift a sitter off the seat it was put on and take
/// a hand off what it touches.
pub const CONTACT_MARGIN_M: f64 = -0.015;

/// The contacts of each frame that the push-out spares ([`CONTACT_MARGIN_M`]): the pelvis on its seat, and each hand
/// (left, right) at its point; frames beyond a slice have none.
#[derive(Clone, Copy, Debug, Default)]
pub struct Contacts<'a> {
    pub seat: &'a [bool],
    pub hands: &'a [[bool; 2]],
}

impl Contacts<'_> {
    /// Frame `t`'s contacts as a code: seat 1, left hand 2, right hand 4.
    fn code(&self, t: usize) -> usize {
        let [l, r] = self.hands.get(t).copied().unwrap_or([false; 2]);
        self.seat.get(t).copied().unwrap_or(false) as usize | (l as usize) << 1 | (r as usize) << 2
    }
}

/// Each joint's margin for contact code `code`: `min(clear_m, r_j)` (none beyond the 22 body joints' radii), and
/// [`CONTACT_MARGIN_M`] for the pelvis and hips on a seat and for a touching hand's wrist.
fn margins(nj: usize, clear_m: f64, code: usize) -> Vec<f64> {
    (0..nj)
        .map(|j| {
            let spared = (code & 1 != 0 && j < 3) || (code & 2 != 0 && j == LEFT_WRIST) || (code & 4 != 0 && j == RIGHT_WRIST);
            if spared { CONTACT_MARGIN_M } else { BODY_RADII_M.get(j).map_or(0.0, |r| r.min(clear_m)) }
        })
        .collect()
}

/// φ at `p` as the push-out sees it, with a gradient that leads out of thin objects. Where φ's gradient is at
/// least 0.5: φ and its gradient. Elsewhere the gradient is central differences over the six points 1.5 voxels
/// from `p` along the axes, and the value φ's own, except on a plateau: inside a panel two voxels thick φ is
/// −voxel/2 with no gradient over the 4 cm between the voxel centres (a wall, a table top, a seat), so a push that
/// moved a joint there would pay for moving and gain nothing until the joint left the panel, and would never be
/// taken; there the value is φ averaged over `p` and the six points, which falls toward the panel's nearer face.
fn phi_out(map: &NavMap, p: DVec3) -> Option<(f64, DVec3)> {
    let (v, g) = map.phi(p.to_array())?;
    let g = DVec3::from_array(g);
    if g.length() >= 0.5 {
        return Some((v, g));
    }
    let voxel = map.sdf.as_ref().map_or(0.04, |s| s.spec.voxel);
    let h = 1.5 * voxel;
    let at = |q: DVec3| map.phi(q.to_array()).map_or(v, |(w, _)| w);
    let (mut sum, mut grad) = (v, DVec3::ZERO);
    for (a, e) in [DVec3::X, DVec3::Y, DVec3::Z].into_iter().enumerate() {
        let (hi, lo) = (at(p + e * h), at(p - e * h));
        sum += hi + lo;
        grad[a] = (hi - lo) / (2.0 * h);
    }
    let plateau = (v + 0.5 * voxel).abs() < 1e-5;
    Some((if plateau { sum / 7.0 } else { v }, grad))
}

/// The depth term of frame `f` moved by `d`: its value, and its Gauss-Newton gradient half and Hessian half
/// (`Σ w r ∇φ`, `Σ w ∇φ∇φᵀ` over the joints with `r = m − φ > 0`).
fn depth_term(f: &BodyFrame, d: DVec3, map: &NavMap, m: &[f64], w: f64) -> (f64, DVec3, DMat3) {
    let (mut e, mut g, mut h) = (0.0, DVec3::ZERO, DMat3::ZERO);
    for (j, x) in f.joints.iter().enumerate() {
        let Some((phi, n)) = phi_out(map, *x + d) else { continue };
        let r = m.get(j).copied().unwrap_or(0.0) - phi;
        if r > 0.0 {
            e += w * r * r;
            g += w * r * n;
            h += DMat3::from_cols(n * n.x, n * n.y, n * n.z) * w;
        }
    }
    (e, g, h)
}

fn energy(frames: &[BodyFrame], d: &[DVec3], map: &NavMap, m: &[Vec<f64>], c: &Contacts, p: &PushOut, track: &[DMat3]) -> f64 {
    let depth: f64 = frames.iter().zip(d).enumerate().map(|(t, (f, d))| depth_term(f, *d, map, &m[c.code(t)], p.w_depth).0).sum();
    let along: f64 = d.iter().zip(track).map(|(d, a)| d.dot(*a * *d)).sum();
    let smooth: f64 = d.windows(2).map(|w| (w[1] - w[0]).length_squared()).sum();
    let accel: f64 = d.windows(3).map(|w| (w[0] - 2.0 * w[1] + w[2]).length_squared()).sum();
    let rest: f64 = d.iter().map(|v| v.length_squared()).sum();
    depth + along + p.w_smooth * smooth + p.w_accel * accel + p.w_rest * rest
}

/// Half-bandwidth of the normal equations (3 unknowns a frame, frames coupled two apart by the acceleration term).
const BAND: usize = 8;

/// A symmetric banded matrix of `n` rows, its lower band: `l[i][k]` is entry `(i, i − k)`, `k ≤ BAND`.
struct Banded {
    l: Vec<[f64; BAND + 1]>,
}

impl Banded {
    fn new(n: usize) -> Banded {
        Banded { l: vec![[0.0; BAND + 1]; n] }
    }

    /// Add `v` to entries `(i, j)` and `(j, i)` (`|i − j| ≤ BAND`).
    fn add(&mut self, i: usize, j: usize, v: f64) {
        let (i, j) = if i >= j { (i, j) } else { (j, i) };
        self.l[i][i - j] += v;
    }

    /// `x ↦ A x`.
    fn apply(&self, x: &[f64]) -> Vec<f64> {
        let n = x.len();
        let mut y = vec![0.0; n];
        for i in 0..n {
            for k in 0..=BAND.min(i) {
                let j = i - k;
                y[i] += self.l[i][k] * x[j];
                if k > 0 {
                    y[j] += self.l[i][k] * x[i];
                }
            }
        }
        y
    }

    /// Solve `A x = b` by banded Cholesky (`A` positive definite); `None` when a pivot is not positive.
    fn solve(mut self, b: &[f64]) -> Option<Vec<f64>> {
        let n = b.len();
        for i in 0..n {
            for k in (0..=BAND.min(i)).rev() {
                let j = i - k;
                // A_ij − Σ_{m < j} L_im L_jm, over the m both rows' bands reach.
                let mut v = self.l[i][k];
                for m in i.saturating_sub(BAND)..j {
                    v -= self.l[i][i - m] * self.l[j][j - m];
                }
                if k == 0 {
                    if v.is_nan() || v <= 0.0 {
                        return None;
                    }
                    self.l[i][0] = v.sqrt();
                } else {
                    self.l[i][k] = v / self.l[j][0];
                }
            }
        }
        let mut y = b.to_vec();
        for i in 0..n {
            for k in 1..=BAND.min(i) {
                y[i] -= self.l[i][k] * y[i - k];
            }
            y[i] /= self.l[i][0];
        }
        for i in (0..n).rev() {
            for k in 1..=BAND.min(n - 1 - i) {
                y[i] -= self.l[i + k][k] * y[i + k];
            }
            y[i] /= self.l[i][0];
        }
        Some(y)
    }
}

/// The quadratic part of `E` (velocity, acceleration, rest and track terms) as a banded matrix over the `3n`
/// unknowns (frame-major).
fn quadratic(n: usize, p: &PushOut, track: &[DMat3]) -> Banded {
    let mut q = Banded::new(3 * n);
    for (t, tr) in track.iter().enumerate().take(n) {
        for a in 0..3 {
            q.add(3 * t + a, 3 * t + a, p.w_rest);
            for c in 0..=a {
                q.add(3 * t + a, 3 * t + c, 0.5 * (tr.col(c)[a] + tr.col(a)[c]));
            }
        }
    }
    for t in 0..n.saturating_sub(1) {
        for a in 0..3 {
            let (i, j) = (3 * t + a, 3 * (t + 1) + a);
            q.add(i, i, p.w_smooth);
            q.add(j, j, p.w_smooth);
            q.add(i, j, -p.w_smooth);
        }
    }
    for t in 1..n.saturating_sub(1) {
        let c = [(t - 1, 1.0), (t, -2.0), (t + 1, 1.0)];
        for a in 0..3 {
            for (u, cu) in c {
                for (v, cv) in c {
                    if u >= v {
                        q.add(3 * u + a, 3 * v + a, p.w_accel * cu * cv);
                    }
                }
            }
        }
    }
    q
}

/// Move `frames` (at `fps`) out of the scene (see the module notes) and say what it did, sparing the contacts
/// `contacts` reached. Without φ, or with nothing inside
/// it, the frames are not touched.
pub fn push_out(frames: &mut [BodyFrame], contacts: &Contacts, map: &NavMap, p: &PushOut, fps: f64) -> PushReport {
    let before = deepest(frames, map);
    let mut report = PushReport { deepest_before_m: before, deepest_after_m: before, ..PushReport::default() };
    let n = frames.len();
    let nj = frames.first().map_or(0, |f| f.joints.len());
    let m: Vec<Vec<f64>> = (0..8).map(|code| margins(nj, p.clear_m, code)).collect();
    let mut d = vec![DVec3::ZERO; n];
    let along = track(frames, p.w_track, fps);
    let mut e = energy(frames, &d, map, &m, contacts, p, &along);
    if n == 0 || e == 0.0 {
        return report;
    }
    let q = quadratic(n, p, &along);
    for _ in 0..p.iterations {
        // The normal equations (Q + H) Δ = g − Q δ, H and g the depth term's Gauss-Newton halves.
        let flat: Vec<f64> = d.iter().flat_map(|v| v.to_array()).collect();
        let qd = q.apply(&flat);
        let mut a = Banded { l: q.l.clone() };
        let mut b = vec![0.0; 3 * n];
        for t in 0..n {
            let (_, g, h) = depth_term(&frames[t], d[t], map, &m[contacts.code(t)], p.w_depth);
            for r in 0..3 {
                b[3 * t + r] = g[r] - qd[3 * t + r];
                for c in 0..=r {
                    a.add(3 * t + r, 3 * t + c, h.col(c)[r]);
                }
            }
        }
        let Some(x) = a.solve(&b) else { break };
        let step: Vec<DVec3> = x.chunks_exact(3).map(|v| DVec3::new(v[0], v[1], v[2])).collect();
        if step.iter().any(|v| !v.is_finite()) {
            break;
        }
        // The step, or a longer one (a joint on one of φ's plateaus, where its true value does not change, leaves
        // it only by going farther than its linearisation says), or halved until the energy falls (the depth term is
        // piecewise: its active set changes).
        let mut moved = None;
        for scale in [1.0, 2.0, 4.0, 0.5, 0.25, 0.125, 0.0625, 0.03125] {
            let trial: Vec<DVec3> = d.iter().zip(&step).map(|(a, s)| (*a + *s * scale).clamp_length_max(p.max_m)).collect();
            let et = energy(frames, &trial, map, &m, contacts, p, &along);
            if et < e {
                moved = Some(trial.iter().zip(&d).fold(0.0f64, |a, (x, y)| a.max((*x - *y).length())));
                (d, e) = (trial, et);
                break;
            }
        }
        if moved.is_none_or(|v| v < 1e-4) {
            break;
        }
    }
    for (f, v) in frames.iter_mut().zip(&d) {
        f.transl += *v;
        f.joints.iter_mut().for_each(|j| *j += *v);
    }
    report.deepest_after_m = deepest(frames, map);
    report.max_push_m = d.iter().fold(0.0f64, |a, v| a.max(v.length()));
    report.frames_moved = d.iter().filter(|v| v.length() > 1e-3).count();
    report
}
