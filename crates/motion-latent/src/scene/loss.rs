//! The losses of [`super`] on a primitive's world joints `[F·J·3]` (f32, the layout [`crate::grad::world_joints`]
//! returns), each adding its value and its gradient with respect to those joints: the anchor joint's reach and stop,
//! a hand's touch on its closest frame, the pelvis's smoothness, the hips' facing, the pelvis's [`Posture`] band,
//! and the collision terms (the 2D clearance and φ less each joint's body radius); [`transition_loss`] sums them
//! for a [`Target`], and `snippet_loss` scores a snippet's primitives. Also the hand point beyond the wrist and
//! the route's arc-length helpers the walks steer by.

use crate::geometry::BodyFrame;
use glam::DVec3;
use navmap::NavMap;

use super::{JointLoss, LEFT_HIP, LEFT_WRIST, PELVIS, RIGHT_HIP, RIGHT_WRIST, SceneOptions, SnippetLoss};

/// How far the hand lies beyond the wrist joint along the forearm (metres): the default body's wrist-to-hand-joint
/// distance (`data/body/default_body.npz`, SMPL's joints 20 → 22 and 21 → 23: 0.0999 m; its fingertips reach 0.17 m).
/// The motion model's 22 joints end at the wrists; a reach is judged on the hand ([`hand_point`]).
pub const HAND_M: f64 = 0.10;

/// The hand joint is inside the hand: touching a point on a surface puts it this far out of the scene (metres of φ;
/// about half the default body's hand at the knuckles).
pub const HAND_CLEARANCE_M: f64 = 0.02;

/// The hand of a wrist: [`HAND_M`] beyond the wrist along the forearm (elbow → wrist), SMPL's hand joint with a
/// straight wrist (the motion model has no wrist-to-hand rotation; the default body's rest hand is 22° off its
/// forearm's line).
pub fn hand_point(wrist: DVec3, elbow: DVec3) -> DVec3 {
    let v = wrist - elbow;
    let n = v.length();
    if n < 1e-9 { wrist } else { wrist + v * (HAND_M / n) }
}

/// The elbow of a wrist joint (SMPL: 20 → 18, 21 → 19), or `None` for a joint that is not a wrist.
pub fn elbow_of(wrist: usize) -> Option<usize> {
    matches!(wrist, LEFT_WRIST | RIGHT_WRIST).then(|| wrist - 2)
}

/// The point a reach brings to its target: the hand of a wrist ([`hand_point`]), any other joint itself.
pub fn reach_point(joints: &[DVec3], joint: usize) -> DVec3 {
    if joint >= joints.len() {
        return DVec3::NAN;
    }
    reach_point_of(joint, joints.len(), |i| joints[i])
}

/// The closest any of `frames` brings joint `joint`'s [`reach_point`] to `point` (metres; infinite without frames).
pub(super) fn closest_reach(frames: &[BodyFrame], joint: usize, point: DVec3) -> f64 {
    frames.iter().map(|f| (reach_point(&f.joints, joint) - point).length()).fold(f64::INFINITY, f64::min)
}

/// [`reach_point`] of joint `joint` (< `n`) of a frame of `n` joints read through `at` (a flat array, a motion's
/// frame): the hand when it is a wrist whose elbow the frame has, else the joint.
pub fn reach_point_of(joint: usize, n: usize, at: impl Fn(usize) -> DVec3) -> DVec3 {
    match elbow_of(joint).filter(|e| *e < n) {
        Some(e) => hand_point(at(joint), at(e)),
        None => at(joint),
    }
}

/// The most [`hand_goal`] lifts a reach's point: 2 cm inside the 5 cm a reach is judged by. φ, built from the
/// Gaussians with their extent, is −1 to −3 cm at the furnished rooms' `surface:0` points and reaches
/// [`HAND_CLEARANCE_M`] only 3.5-6 cm above them (layouts 3000-3011, `navmap::NavParams::default()`); with the old
/// 6 cm cap 8 of those 12 goals lay 5.5-6 cm above their point, so a hand that reached its goal missed the reach,
/// and the table's reach misses were all 0.05-0.06 m.
pub const HAND_LIFT_MAX_M: f64 = 0.03;

/// Where the hand goes to touch `p`: `p` itself in free space; on or in a surface, lifted (at most
/// [`HAND_LIFT_MAX_M`], in 5 mm steps) until φ is [`HAND_CLEARANCE_M`], so the collision term and the reach term
/// pull against each other as little as the reach's tolerance allows.
pub fn hand_goal(map: &NavMap, p: [f64; 3]) -> [f64; 3] {
    let mut q = p;
    for _ in 0..(HAND_LIFT_MAX_M / 0.005).round() as usize {
        match map.phi(q) {
            Some((phi, _)) if phi < HAND_CLEARANCE_M => q[2] += 0.005,
            _ => break,
        }
    }
    q
}

/// Route progress: the arc length of the point of `route` nearest `p`, and the point at arc length `s`.
pub(super) fn project(route: &[[f64; 2]], p: [f64; 2]) -> f64 {
    let (mut best, mut best_s, mut s) = (f64::INFINITY, 0.0, 0.0);
    for w in route.windows(2) {
        let (a, b) = (w[0], w[1]);
        let d = [b[0] - a[0], b[1] - a[1]];
        let len = d[0].hypot(d[1]);
        let t = if len > 1e-12 { (((p[0] - a[0]) * d[0] + (p[1] - a[1]) * d[1]) / (len * len)).clamp(0.0, 1.0) } else { 0.0 };
        let q = [a[0] + t * d[0], a[1] + t * d[1]];
        let dist = (q[0] - p[0]).hypot(q[1] - p[1]);
        if dist < best {
            (best, best_s) = (dist, s + t * len);
        }
        s += len;
    }
    best_s
}

pub(super) fn point_at(route: &[[f64; 2]], s: f64) -> [f64; 2] {
    let mut left = s.max(0.0);
    for w in route.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        if left <= len && len > 1e-12 {
            let t = left / len;
            return [a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])];
        }
        left -= len;
    }
    route.last().copied().unwrap_or([0.0, 0.0])
}

pub(super) fn length(route: &[[f64; 2]]) -> f64 {
    route.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum()
}

/// How far (metres) each of the 22 SMPL joints keeps from the scene in transitions' φ term (a joint pays once φ
/// falls below it): a lower bound on the body's flesh round the joint, so a seated pelvis rests on the seat instead
/// of sinking into it. Well under the joints' heights over their support in the default body (a CMU sitter whose
/// buttocks rest on a seat has its pelvis 0.11 m and its hips 0.09 m above it; standing, the ankles are 7-8 cm over
/// the floor); the feet's (toe) joints stand on the floor and keep 0. With joints alone (before), the demo's sit,
/// stay and stand-up let the pelvis down to 0.42 m on a 0.446 m seat: the hips 2-6 cm inside it on 4 % of the
/// frames. Twice these radii (0.09 m at the pelvis) kept the demo's sitter off the seat's front edge and its sit
/// failed (0.141 m from its goal).
pub const BODY_RADII_M: [f64; 22] =
    [0.05, 0.04, 0.04, 0.05, 0.03, 0.03, 0.05, 0.03, 0.03, 0.05, 0.0, 0.0, 0.04, 0.04, 0.04, 0.08, 0.04, 0.04, 0.03, 0.03, 0.03, 0.03];

/// [`BODY_RADII_M`] with the pelvis and the hips at [`super::push::CONTACT_MARGIN_M`]: the radii of a body going
/// onto a seat ([`Target::seated`]). φ's surface on a seat's top lies up to a voxel above it (the EDT's inside
/// distances are whole voxels): on the chairs of the scene table's layouts 3000-3011, φ at 0.10 m above the seat top
/// (the seated pelvis goal) reads 0.050-0.088 m and on the top itself −0.011 to −0.020 m, so hips 2 cm under a
/// pelvis at its goal cross their 4 cm radius (φ 0.031-0.039 m) on 5 of the 12 chairs the table sits on, and the φ
/// term lifts the sitter (the seated stays' pelvis was a median 2.9 cm above its goal on the 36 runs of layouts
/// 3000-3011 × seeds 0-2: most of issue 16's ±5 cm).
pub const SEATED_RADII_M: [f64; 22] = {
    let mut r = BODY_RADII_M;
    r[0] = super::push::CONTACT_MARGIN_M;
    r[1] = super::push::CONTACT_MARGIN_M;
    r[2] = super::push::CONTACT_MARGIN_M;
    r
};

/// [`BODY_RADII_M`] for a model of the 22 SMPL joints, else none.
pub(super) fn radii(nj: usize) -> &'static [f64] {
    if nj == BODY_RADII_M.len() { &BODY_RADII_M } else { &[] }
}

/// The scene terms: φ of each joint (less its body radius, `radii[j]` for joint `j` of `radii.len()` per frame; none
/// when `radii` is empty), and with `clearance` (walks) the 2D clearance of each joint's footprint too. Transitions
/// pay φ alone: a sitter's legs and a reaching hand must enter a seat's or a table's footprint (which the top-down map
/// blocks whole) without entering the furniture itself.
pub(super) fn collision(joints: &[f32], grad: &mut [f32], map: &NavMap, o: &SceneOptions, clearance: bool, radii: &[f64]) -> f64 {
    let mut loss = 0.0;
    for (k, (j, g)) in joints.chunks_exact(3).zip(grad.chunks_exact_mut(3)).enumerate() {
        let p = [j[0] as f64, j[1] as f64, j[2] as f64];
        let r = if radii.is_empty() { 0.0 } else { radii[k % radii.len()] };
        let (c, cg) = if clearance { map.sdf(p[0], p[1]) } else { (f64::INFINITY, [0.0; 2]) };
        if c < o.clearance_m {
            let d = o.clearance_m - c;
            loss += o.w_clearance * d * d;
            g[0] -= (2.0 * o.w_clearance * d * cg[0]) as f32;
            g[1] -= (2.0 * o.w_clearance * d * cg[1]) as f32;
        }
        if let Some((phi, pg)) = map.phi(p).map(|(v, g)| (v - r, g))
            && phi < 0.0
        {
            loss += o.w_phi * phi * phi;
            for a in 0..3 {
                g[a] += (2.0 * o.w_phi * phi * pg[a]) as f32;
            }
        }
    }
    loss
}

/// A reach-and-stop term: joint `joint` at `goal` on the axes `axes` at the last frame (weight `w`), still there
/// (weight `w_stop`).
#[derive(Clone, Copy)]
pub(super) struct Reach<'a> {
    pub(super) joint: usize,
    pub(super) goal: [f64; 3],
    pub(super) axes: &'a [usize],
    pub(super) w: f64,
    pub(super) w_stop: f64,
}

/// `w‖x_F(j) − g‖²` over the axes of joint `j` at the last frame, and `w_v‖x_F(j) − x_{F−1}(j)‖²`.
pub(super) fn reach_and_stop(joints: &[f32], grad: &mut [f32], nj: usize, r: &Reach) -> f64 {
    let Reach { joint: j, goal, axes, w, w_stop } = *r;
    let frames = joints.len() / (3 * nj);
    let at = |f: usize, a: usize| (f * nj + j) * 3 + a;
    let mut loss = 0.0;
    for &a in axes {
        let d = joints[at(frames - 1, a)] as f64 - goal[a];
        loss += w * d * d;
        grad[at(frames - 1, a)] += (2.0 * w * d) as f32;
    }
    if frames >= 2 && w_stop > 0.0 {
        for a in 0..3 {
            let d = (joints[at(frames - 1, a)] - joints[at(frames - 2, a)]) as f64;
            loss += w_stop * d * d;
            grad[at(frames - 1, a)] += (2.0 * w_stop * d) as f32;
            grad[at(frames - 2, a)] -= (2.0 * w_stop * d) as f32;
        }
    }
    loss
}

/// The weight of `touch_term`, in units of [`SceneOptions::w_progress`].
pub const TOUCH_WEIGHT: f64 = 4.0;

/// `w min_t ‖x_t(j) − g‖`: the distance (not squared, so its pull does not fade as the point closes in) of joint
/// `j`'s reach point ([`reach_point`]: a wrist's hand) on the primitive's frame closest to `g`; the gradient goes to
/// that frame (for a hand `h = w + L·u`, `u = (w − e)/|w − e|`: `∂h/∂w = I + L(I − uuᵀ)/|w − e|`, `∂h/∂e = I − ∂h/∂w`).
pub(super) fn touch_term(joints: &[f32], grad: &mut [f32], nj: usize, j: usize, goal: [f64; 3], w: f64) -> f64 {
    let frames = joints.len() / (3 * nj);
    let at = |f: usize, j: usize| (f * nj + j) * 3;
    let joint = |f: usize, j: usize| {
        let i = at(f, j);
        DVec3::new(joints[i] as f64, joints[i + 1] as f64, joints[i + 2] as f64)
    };
    let elbow = elbow_of(j).filter(|e| *e < nj);
    let point = |f: usize| reach_point_of(j, nj, |i| joint(f, i));
    let g = DVec3::from_array(goal);
    let Some((best, d, n)) = (0..frames)
        .map(|f| {
            let d = point(f) - g;
            (f, d, d.length())
        })
        .min_by(|a, b| a.2.total_cmp(&b.2))
    else {
        return 0.0;
    };
    if n > 1e-9 {
        // ∂(w·n)/∂h, then through the hand to the wrist and the elbow.
        let dh = d * (w / n);
        let v = elbow.map(|e| (e, joint(best, j) - joint(best, e)));
        let (dw, de) = match v {
            // The forearm of zero length: `hand_point` is the wrist itself there.
            Some((e, v)) if v.length() >= 1e-9 => {
                let len = v.length();
                let u = v / len;
                let across = (dh - u * u.dot(dh)) * (HAND_M / len);
                (dh + across, Some((e, -across)))
            }
            _ => (dh, None),
        };
        for a in 0..3 {
            grad[at(best, j) + a] += dw[a] as f32;
        }
        if let Some((e, de)) = de {
            for a in 0..3 {
                grad[at(best, e) + a] += de[a] as f32;
            }
        }
    }
    w * n
}

/// `w Σ_t ‖x_{t+1} − 2x_t + x_{t−1}‖²` of joint `j`.
pub(super) fn smooth(joints: &[f32], grad: &mut [f32], nj: usize, j: usize, w: f64) -> f64 {
    let frames = joints.len() / (3 * nj);
    let at = |f: usize, a: usize| (f * nj + j) * 3 + a;
    let mut loss = 0.0;
    for t in 1..frames.saturating_sub(1) {
        for a in 0..3 {
            let d = (joints[at(t + 1, a)] - 2.0 * joints[at(t, a)] + joints[at(t - 1, a)]) as f64;
            loss += w * d * d;
            let g = (2.0 * w * d) as f32;
            grad[at(t + 1, a)] += g;
            grad[at(t, a)] -= 2.0 * g;
            grad[at(t - 1, a)] += g;
        }
    }
    loss
}

/// A hip-based facing term: `w‖f(x_F) − want‖²` with `f = (r_y, −r_x)/‖r‖` (`up × r`, unit), `r` the left hip
/// minus the right hip at the last frame. Exact gradient: `∂L/∂r = (2w/‖r‖)·(Rᵀd − (d·f) r/‖r‖)`, `d = f − want`,
/// `R = [[0, 1], [−1, 0]]`.
pub(super) fn facing_term(joints: &[f32], grad: &mut [f32], nj: usize, want: [f64; 2], w: f64) -> f64 {
    let frames = joints.len() / (3 * nj);
    let at = |j: usize, a: usize| ((frames - 1) * nj + j) * 3 + a;
    let r = [(joints[at(LEFT_HIP, 0)] - joints[at(RIGHT_HIP, 0)]) as f64, (joints[at(LEFT_HIP, 1)] - joints[at(RIGHT_HIP, 1)]) as f64];
    let n = r[0].hypot(r[1]).max(1e-6);
    let f = [r[1] / n, -r[0] / n];
    let d = [f[0] - want[0], f[1] - want[1]];
    let loss = w * (d[0] * d[0] + d[1] * d[1]);
    let df = d[0] * f[0] + d[1] * f[1];
    let gx = (2.0 * w / n * (-d[1] - df * r[0] / n)) as f32;
    let gy = (2.0 * w / n * (d[0] - df * r[1] / n)) as f32;
    grad[at(LEFT_HIP, 0)] += gx;
    grad[at(LEFT_HIP, 1)] += gy;
    grad[at(RIGHT_HIP, 0)] -= gx;
    grad[at(RIGHT_HIP, 1)] -= gy;
    loss
}

/// What a transition aims at: joint `joint` at `goal` (nav), still, optionally the body facing `facing` and its
/// pelvis kept in a [`Posture`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Target {
    pub joint: usize,
    pub goal: [f64; 3],
    pub facing: Option<[f64; 2]>,
    pub pelvis: Option<Posture>,
    /// A touch (a reach): the joint has to come to the goal on some frame of the primitive, not rest there at the
    /// last one (`touch_term` instead of the reach-and-stop term).
    pub touch: bool,
    /// The pelvis goes onto a seat (a sit, a seated stay): the pelvis's and the hips' φ term pays only below
    /// [`super::push::CONTACT_MARGIN_M`], as the push-out's does on seated frames, not below their body radii
    /// ([`SEATED_RADII_M`]).
    pub seated: bool,
}

/// Where a transition or a hold keeps the pelvis: within `slack` metres horizontally of `at` and between `min_z` and
/// `max_z` high, on every frame (standing transitions: no lower bound; a seated stay: a band about the seated height). Without it the model's `pick-reach` primitives, pulled by a hand
/// target alone, walk off or climb (its free rollouts lift the pelvis to 1.36 m, the real clips to 1.17 m).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Posture {
    pub at: [f64; 2],
    pub slack: f64,
    pub min_z: f64,
    pub max_z: f64,
}

impl Posture {
    /// Within `slack` of `at`, no higher than `max_z`.
    pub fn standing(at: [f64; 2], slack: f64, max_z: f64) -> Posture {
        Posture { at, slack, min_z: f64::NEG_INFINITY, max_z }
    }

    /// Anywhere horizontally, no higher than `max_z` (a walk).
    pub fn ceiling(max_z: f64) -> Posture {
        Posture { at: [0.0, 0.0], slack: f64::INFINITY, min_z: f64::NEG_INFINITY, max_z }
    }
}

/// `w/F Σ_t ([‖p_t − at‖ − slack]₊² + [z_t − max_z]₊² + [min_z − z_t]₊²)` over the pelvis `p_t` of each of the `F` frames.
pub(super) fn posture(joints: &[f32], grad: &mut [f32], nj: usize, q: &Posture, w: f64) -> f64 {
    let frames = joints.len() / (3 * nj);
    let w = w / frames.max(1) as f64;
    let mut loss = 0.0;
    for t in 0..frames {
        let i = t * nj * 3 + PELVIS * 3;
        let (dx, dy) = (joints[i] as f64 - q.at[0], joints[i + 1] as f64 - q.at[1]);
        let r = dx.hypot(dy);
        if r > q.slack {
            let e = r - q.slack;
            loss += w * e * e;
            grad[i] += (2.0 * w * e * dx / r) as f32;
            grad[i + 1] += (2.0 * w * e * dy / r) as f32;
        }
        let z = joints[i + 2] as f64;
        let e = if z > q.max_z {
            z - q.max_z
        } else if z < q.min_z {
            z - q.min_z
        } else {
            0.0
        };
        if e != 0.0 {
            loss += w * e * e;
            grad[i + 2] += (2.0 * w * e) as f32;
        }
    }
    loss
}

/// The transition loss of one primitive's world joints `[F·J·3]` (`nj` joints) and its gradient: `4·w_p L_reach +
/// w_v L_stop + w_s L_smooth (pelvis) + w_p L_facing + w_q L_posture + L_coll` (see the module notes).
pub fn transition_loss(joints: &[f32], nj: usize, t: &Target, map: &NavMap, o: &SceneOptions) -> (f64, Vec<f32>) {
    let mut grad = vec![0.0f32; joints.len()];
    let mut l = if t.touch {
        touch_term(joints, &mut grad, nj, t.joint, t.goal, TOUCH_WEIGHT * o.w_progress)
    } else {
        let reach = Reach { joint: t.joint, goal: t.goal, axes: &[0, 1, 2], w: 4.0 * o.w_progress, w_stop: o.w_stop };
        reach_and_stop(joints, &mut grad, nj, &reach)
    };
    l += smooth(joints, &mut grad, nj, PELVIS, o.w_smooth);
    if let Some(f) = t.facing {
        l += facing_term(joints, &mut grad, nj, f, o.w_progress);
    }
    if let Some(q) = &t.pelvis {
        l += posture(joints, &mut grad, nj, q, o.w_posture);
    }
    let r = if t.seated && nj == SEATED_RADII_M.len() { &SEATED_RADII_M } else { radii(nj) };
    l += collision(joints, &mut grad, map, o, false, r);
    (l, grad)
}

/// A transition loss over a snippet's primitives (world joints each), as [`SnippetLoss`] says.
pub(super) fn snippet_loss(loss: &JointLoss, joints: &[Vec<f32>], how: SnippetLoss) -> (f64, Vec<Vec<f32>>) {
    if how == SnippetLoss::EachPrimitive {
        let (mut l, mut g) = (0.0, Vec::with_capacity(joints.len()));
        for j in joints {
            let (li, gi) = loss(j);
            l += li;
            g.push(gi);
        }
        return (l, g);
    }
    let all = joints.concat();
    let (l, g) = loss(&all);
    let per = all.len() / joints.len().max(1);
    (l, g.chunks_exact(per.max(1)).map(<[f32]>::to_vec).collect())
}
