//! Motion in a scene (AHA Sec. 3.2, the "Gaussian-aligned motion module"): a [`Plan`] (routes and action points from
//! a script and a navmap) rolled out primitive by primitive, each primitive's start noise chosen by a short latent
//! optimisation through the deterministic DDIM chain and the decoder ([`crate::grad`]), against a loss on the
//! primitive's world joints:
//!
//! - **walk** (label `walk`): `w_p‖p_F − g‖²` toward a look-ahead point `g` [`SceneOptions::step_m`] further along
//!   the route than the pelvis's projection on it, plus the 2D clearance `w_c Σ [m − c(j)]₊²` and φ, `w_φ Σ
//!   [−φ(j)]₊²`, over every joint of every frame, and a heading term (the hips facing the route 0.8 m ahead, as
//!   the transitions' facing term below); near the goal the label turns to `idle` with a stop term
//!   `w_v‖p_F − p_{F−1}‖²` until the pelvis stands still at the goal (a stop once begun is kept, at the
//!   transitions' Adam steps, [`STOP_RADIUS_M`]).
//! - **transitions** (sit, stand, reach, turn, stay): the paper's `L = L_reach + λ_v L_stop + λ_coll L_coll +
//!   λ_s L_smooth` with `L_reach = ‖x_F(j*) − g‖²` on the anchor joint (pelvis for sitting and standing, the hand
//!   for reaching), `L_stop = ‖x_F(j*) − x_{F−1}(j*)‖²`, `L_coll` the φ term above less each joint's body radius,
//!   `w_φ Σ [r_j − φ(j)]₊²` ([`BODY_RADII_M`]; not the 2D clearance: a sitter and a reaching hand must enter a
//!   footprint the top-down map blocks whole) and `L_smooth` the pelvis's squared
//!   acceleration over the primitive; labels `sit down` / `seated` / `stand up` when the model has them (else
//!   `sit-stand`), `turn`, `idle`, and for a reach [`REACH_LABELS`]. `L_start` is implicit: each primitive starts
//!   from the history the last one left, so the motion is continuous by construction. A reach is a touch: its
//!   `L_reach` is the hand's distance on the primitive's closest frame ([`Target::touch`]), not squared at the
//!   last frame with a stop term, since the reach ends on the first frame within 5 cm.
//!
//! Standing transitions (reach, stand, turn, stop) add a posture term `w_q/F Σ_t [‖p_t − a‖ − r]₊² + [z_t −
//! z_max]₊²` that keeps the pelvis within `r` of where it stands and no higher than standing ([`Posture`]); a
//! transition that is within tolerance but still moving settles with a still label (`idle`, `seated`). A reach
//! ends when the hand first comes within 5 cm of its goal (the point, lifted out of a surface by
//! [`HAND_CLEARANCE_M`]) and reports the hand's closest distance to the script's point. The hand is [`HAND_M`]
//! beyond the wrist joint along the forearm ([`hand_point`]; the model's joints end at the wrists): judged on the
//! wrist joint itself, 8-10 cm short of the palm, a standing body whose hanging hand touches a table top would count
//! as 9 cm away.
//!
//! Getting into position (not in the paper, which starts its transitions where locomotion ends): walkable cells keep
//! the body radius off every footprint, so a route ends 0.5-0.9 m from a seat point and 0.4-0.5 m from a reach point.
//! A sit first steps in to [`SIT_FRONT_M`] in front of the seat point and a reach to [`REACH_FRONT_M`] from its point
//! (a walk against φ only), a sit then turns round when the body faces more than [`SIT_TURN_DEG`] from the seat's
//! facing (a transition with a facing ends only within [`FACING_TOL_DEG`] of it). A seated stay keeps the pelvis
//! within [`SEATED_HOLD_M`] of its seated goal on every frame (a [`Posture`] band with a lower bound).
//!
//! Joint or greedy ([`SceneOptions::snippet`]): by default (`snippet = 3`) a transition optimises the start noises of
//! 3 chained primitives jointly, the gradient reaching each noise through every later primitive's history and
//! placement ([`crate::snippet`]), as the paper optimises all start noises of an f-frame snippet; it keeps the first
//! [`SceneOptions::snippet_commit`] primitive(s) and optimises the next snippet from where they end (receding horizon;
//! the noises not kept warm-start it) until the transition's tolerance is met. The snippet's loss ([`SnippetLoss`]) is
//! by default the sum of the transition loss on each of its primitives (the target at every primitive's end), or
//! the loss on all its frames at once (the paper's: the target at the snippet's last frame). With `snippet = 1` the
//! noises are optimised one primitive at a time (greedy, each against the transition's target, its history held
//! fixed). Measured with `scene_table` on 12 held-out layouts (3000-3011) x seed 0, greedy with 16 Adam steps per
//! primitive (the reach judged on the wrist joint) against the default (3 primitives, keep 1, each-primitive loss,
//! [`SceneOptions::snippet_iterations`] 32, seated stays at [`SceneOptions::transition_iterations`] 32): sit 5 → 7
//! of 12, stand 9 → 11, stay 12 and 12, walks 24 → 22 of 32 (the walks are optimised alike; they start where the
//! transitions left the body), reach 6 → 8 judged on the wrist and 11 of 12 on the hand ([`hand_point`]), at about
//! 2.3x the time. With the stays at 16 steps (layouts 3000-3005) no sit was held 1 s. Greedy with 32 steps (layouts
//! 3000-3005) did not do the same: sit 3, stand 5, reach 3 of 6 (greedy 16: 2, 5, 3; joint: 4, 6, 4, wrist), so the
//! gain is the look-ahead, not the steps. The paper's whole-snippet loss on layouts 3000-3002: sit 1, reach 0 of 3.
//! The walks' stop kept once begun, at 32 steps ([`STOP_RADIUS_M`]; same 12 layouts, reach on the hand): walks 22 →
//! 29 of 32, sit 7 → 9, stand 11 → 10, reach 11 → 10, stay 12 and 12; a joint deeper than 2 cm in 11 → 12 of 12 runs.
//!
//! The optimiser is Adam on the start noises with a prior `λ‖z‖²/D` on each, [`SceneOptions::iterations`] steps per
//! walking primitive, [`SceneOptions::snippet_iterations`] per transition snippet ([`SceneOptions::transition_iterations`]
//! per transition primitive optimised alone and per seated stay's primitive), keeping the best iterate. The same
//! plan, model, options and seed give the same motion, bit for bit.

use std::time::Instant;

use glam::{DMat3, DVec3};
use gs_core::linalg::SplitMix64;
use navmap::NavMap;

use crate::diffusion::{Condition, normal};
use crate::error::{MotionError, Result};
use crate::geometry::{BodyFrame, features_from_frames};
use crate::grad::{PrimitiveGrad, world_joints, world_joints_backward};
use crate::prompts::PromptTable;
use crate::rollout::{FloorTracking, MotionModel, RolloutState};
use crate::script::{Hand, Plan, Step};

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

/// [`reach_point`] of joint `joint` (< `n`) of a frame of `n` joints read through `at` (a flat array, a motion's
/// frame): the hand when it is a wrist whose elbow the frame has, else the joint.
pub fn reach_point_of(joint: usize, n: usize, at: impl Fn(usize) -> DVec3) -> DVec3 {
    match elbow_of(joint).filter(|e| *e < n) {
        Some(e) => hand_point(at(joint), at(e)),
        None => at(joint),
    }
}

/// Where the hand goes to touch `p`: `p` itself in free space; on or in a surface, lifted (at most 6 cm, in 5 mm
/// steps) until φ is [`HAND_CLEARANCE_M`], so the collision term and the reach term do not pull against each other.
pub fn hand_goal(map: &NavMap, p: [f64; 3]) -> [f64; 3] {
    let mut q = p;
    for _ in 0..12 {
        match map.phi(q) {
            Some((phi, _)) if phi < HAND_CLEARANCE_M => q[2] += 0.005,
            _ => break,
        }
    }
    q
}

/// Joints of the 22-joint SMPL body used by the losses.
pub const PELVIS: usize = 0;
pub const LEFT_HIP: usize = 1;
pub const RIGHT_HIP: usize = 2;
pub const LEFT_WRIST: usize = 20;
pub const RIGHT_WRIST: usize = 21;

/// The seated pelvis: how far the pelvis joint sits above the seat's top (metres), for the default body.
pub const SEATED_PELVIS_OFFSET: f64 = 0.10;

/// How far above its standing height the pelvis may rise in a standing transition ([`Posture`]).
pub const STANDING_SLACK_M: f64 = 0.03;

/// How far above its standing height the pelvis may rise while walking ([`Posture::ceiling`]): the real walks' pelvis
/// swings 0.81-0.92 m about a standing 0.86-0.90 m.
pub const WALKING_SLACK_M: f64 = 0.06;

/// The walking ceiling's weight, in units of [`SceneOptions::w_posture`] (at the transitions' weight a pelvis 0.3 m
/// too high cost 0.9, less than a foot 7 cm inside a chair by φ).
pub const WALKING_CEILING_WEIGHT: f64 = 10.0;

/// A walk stops (label `idle`, the stop term, [`SceneOptions::transition_iterations`] Adam steps a primitive) once
/// the route left to it is under [`SceneOptions::goal_m`] plus this, and does not go back to walking: a walker
/// that overshoots steps back under the stop. With the walks' 6 steps and the stop left again beyond the radius,
/// the furnished default room's first walk (seed 0, latent optimisation) came within 0.07 m of its goal at walking
/// speed, ran on 1.3 m, walked again (toward the goal, a U-turn one primitive cannot make) and looped behind the
/// sofa, a knee 13 cm inside it, ending 1.48 m from the goal.
pub const STOP_RADIUS_M: f64 = 0.4;

/// A policy walk has stalled when its pelvis moved less than [`STALL_M`] over its last `STALL_PRIMITIVES`
/// primitives (2.1 s): the optimiser then walks the route for [`STALL_TAKEOVER`] primitives, which the walk's budget
/// gains (up to twice the budget in all), and gives it back. The policy hovers so where an obstacle stands close
/// beside its route (the demo's walk from the sofa past a stool); on the 150 held-out walks of POLICY.md it fires in
/// 2, and changes no walk's outcome.
pub const STALL_PRIMITIVES: usize = 8;
pub const STALL_M: f64 = 0.3;
pub const STALL_TAKEOVER: usize = 6;

/// Starts tried per optimised primitive: the warm start and fresh draws, the one of lowest loss optimised
/// ([`SceneOptions::iterations`] Adam steps from it). With the warm start alone the optimised walks climbed: at the
/// switch from walking to the idle stop the walking noise, under the idle label, lifted the body 0.4 m in two
/// primitives that six Adam steps did not undo (best losses 10.7 and 35.1, the ceiling violated), and over 6 held-out
/// layouts x 2 seeds a walk to a table reached a pelvis of 1.25-1.65 m with the lowest joint 0.43-0.97 m off the floor
/// in 3 of 12 (the ceiling alone, at 1x or 10x its weight, left one); with 4 starts the pelvis stays below 1.01 m in all 12.
pub const START_CANDIDATES: usize = 4;

/// A seated stay keeps the pelvis this close to its seated goal, horizontally and in height (metres).
pub const SEATED_HOLD_M: f64 = 0.03;

/// What shapes a motion in a scene.
#[derive(Clone, Debug, PartialEq)]
pub struct SceneOptions {
    pub seed: u64,
    pub guidance: f32,
    /// Adam steps per walking or holding primitive, per transition primitive optimised alone (`snippet = 1`), per
    /// seated stay's primitive and per primitive of a walk's stop ([`STOP_RADIUS_M`]), and the step size (in units
    /// of the unit-variance noise). `transition_iterations` is 32: at 16 the seated stays drift off the seat
    /// (layouts 3000-3005 seed 0: no sit held 1 s, stays ending 0.03-0.29 m from the seated goal, against 4 of 6
    /// sits and 0.05-0.12 m at 32 steps).
    pub iterations: usize,
    pub transition_iterations: usize,
    pub lr: f32,
    /// How far past the pelvis's projection on the route the walk aims each primitive (metres).
    pub step_m: f64,
    /// A walk is done when its pelvis is this close to the goal (metres).
    pub goal_m: f64,
    /// Weights: progress, clearance, φ, stop, smoothness, prior.
    pub w_progress: f64,
    pub w_clearance: f64,
    pub w_phi: f64,
    pub w_stop: f64,
    pub w_smooth: f64,
    pub w_prior: f64,
    /// The [`Posture`] term's weight (per frame, averaged over the primitive).
    pub w_posture: f64,
    /// Joints keep this far from obstacles' footprints (metres).
    pub clearance_m: f64,
    /// At most this many primitives per transition, and per sit down. A sit carries the pelvis 0.3-0.4 m back and
    /// about 0.35 m down, and the model's `sit-stand` primitives go down late: with the sit at 12 (3.2 s) the demo's
    /// sit ran out 0.27 m from its goal, the pelvis still 0.16 m above its seated height (held 0.8 s of the 1 s asked),
    /// and layout 3001's ran out 0.11 m above it; at 18 both sit (held 1.3 s and 1.1 s). A sit that ends within its
    /// tolerance earlier is unchanged.
    pub max_transition_primitives: usize,
    pub max_sit_primitives: usize,
    /// Primitives whose start noises a transition optimises jointly, through the history each hands the next
    /// ([`crate::snippet`]); 1: one primitive at a time against the transition's target. Of each optimised snippet
    /// the first `snippet_commit` primitives are kept and the rest warm-start the next snippet (receding horizon).
    pub snippet: usize,
    pub snippet_commit: usize,
    /// Adam steps per jointly optimised snippet.
    pub snippet_iterations: usize,
    /// How a snippet's frames are scored ([`SnippetLoss`]).
    pub snippet_loss: SnippetLoss,
}

/// The loss of a jointly optimised snippet of primitives (`aha motion --snippet-loss whole|each`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum SnippetLoss {
    /// The transition loss on all the snippet's frames at once: the target at its last frame (the paper's).
    Whole,
    /// The sum of the transition loss on each primitive's frames: the target at every primitive's last frame, as one
    /// primitive at a time has it, with each noise's gradient reaching through the later primitives too.
    #[cfg_attr(feature = "clap", value(name = "each"))]
    EachPrimitive,
}

impl SceneOptions {
    /// The options a rollout can run with: a snippet of at least one primitive, keeping at least one and no more
    /// than it has.
    pub fn check(&self) -> Result<()> {
        if self.snippet == 0 || self.snippet_commit == 0 || self.snippet_commit > self.snippet {
            return Err(MotionError::Invalid(format!(
                "snippet_commit {} must be between 1 and the snippet's {} primitives (snippet at least 1)",
                self.snippet_commit, self.snippet
            )));
        }
        Ok(())
    }
}

impl Default for SceneOptions {
    fn default() -> Self {
        SceneOptions {
            seed: 0,
            guidance: 5.0,
            iterations: 6,
            transition_iterations: 32,
            lr: 0.15,
            step_m: 0.45,
            goal_m: 0.2,
            w_progress: 1.0,
            w_clearance: 20.0,
            w_phi: 200.0,
            w_stop: 10.0,
            w_smooth: 1.0,
            w_prior: 0.002,
            w_posture: 10.0,
            clearance_m: 0.05,
            max_transition_primitives: 12,
            max_sit_primitives: 18,
            snippet: 3,
            snippet_commit: 1,
            snippet_iterations: 32,
            snippet_loss: SnippetLoss::EachPrimitive,
        }
    }
}

/// How one step of the plan went.
#[derive(Clone, Debug, PartialEq)]
pub struct StepOutcome {
    /// The script action the step comes from, and its verb.
    pub action: usize,
    pub verb: &'static str,
    /// Frames `[start, end)` of the motion.
    pub frames: [usize; 2],
    /// The anchor joint's distance from its target at the end (metres; horizontal for walks; for a reach the
    /// hand's closest approach, [`reach_point`]).
    pub error_m: f64,
    /// The anchor joint, its target (nav; a NaN height: horizontal only) and a walk's A* route length.
    pub joint: Option<usize>,
    pub target: Option<[f64; 3]>,
    pub route_m: Option<f64>,
    /// Seconds of computation.
    pub seconds: f64,
}

/// A motion in a scene: world frames, a label per frame (the verb of its step), the contacts the transitions meant
/// and reached (the pelvis on its seat, a hand at its reach point; see `primitive`) and how each step went.
pub struct SceneMotion {
    pub frames: Vec<BodyFrame>,
    pub labels: Vec<String>,
    /// Per frame: the pelvis meant to rest on a seat; the left and right hands meant to touch their reach point.
    pub seat_contact: Vec<bool>,
    pub hand_contact: Vec<[bool; 2]>,
    pub outcomes: Vec<StepOutcome>,
}

/// A loss on a primitive's world joints `[F·J·3]`: its value and gradient.
type JointLoss<'a> = dyn Fn(&[f32]) -> (f64, Vec<f32>) + 'a;

/// A transition with a facing is done when the body faces within this many degrees of it.
pub const FACING_TOL_DEG: f64 = 30.0;

/// A sit starts standing this far in front of the seat point (metres; the pelvis moves about as far back as it sits).
pub const SIT_FRONT_M: f64 = 0.3;

/// The labels a reach's primitives are drawn with (the first the model knows). The default model's `pick-reach`
/// primitives keep the wrist 8-39 cm from points on table tops at 0.72-0.78 m, mostly 11-13 cm above them: 0 of 12
/// reaches within 5 cm on the scene table's layouts 3000-3011 (seed 0); its `sit-stand` primitives bend the knees
/// and lower the body, and with them 6 of 12 are (the others 5-11 cm).
pub const REACH_LABELS: &[&str] = &["sit-stand", "pick-reach"];

/// A reach starts with the pelvis this far from the point horizontally (metres).
pub const REACH_FRONT_M: f64 = 0.3;

/// A sit starts with a turn when the body faces more than this many degrees away from the way the seat faces.
pub const SIT_TURN_DEG: f64 = 60.0;

/// The angle between a body's facing ([`facing_of`]) and `want` (degrees).
pub fn facing_error_deg(joints: &[DVec3], want: [f64; 2]) -> f64 {
    let f = facing_of(joints);
    let n = want[0].hypot(want[1]).max(1e-12);
    ((f[0] * want[0] + f[1] * want[1]) / n).clamp(-1.0, 1.0).acos().to_degrees()
}

/// The facing of a body from its hips: `up × (left − right)`, unit, in the floor plane.
pub fn facing_of(joints: &[DVec3]) -> [f64; 2] {
    let r = joints[LEFT_HIP] - joints[RIGHT_HIP];
    let f = [r.y, -r.x];
    let n = f[0].hypot(f[1]).max(1e-9);
    [f[0] / n, f[1] / n]
}

/// Turn and move seed frames so the first frame's pelvis stands at `at` and faces `facing`.
pub fn place_seed(seed: &[BodyFrame], at: [f64; 2], facing: [f64; 2], pelvis_delta: DVec3) -> Vec<BodyFrame> {
    let first = &seed[0];
    let f0 = facing_of(&first.joints);
    let angle = facing[1].atan2(facing[0]) - f0[1].atan2(f0[0]);
    let r = DMat3::from_rotation_z(angle);
    let pivot = DVec3::new(first.joints[PELVIS].x, first.joints[PELVIS].y, 0.0);
    let target = DVec3::new(at[0], at[1], 0.0);
    seed.iter()
        .map(|b| BodyFrame {
            transl: r * (b.transl + pelvis_delta - pivot) - pelvis_delta + target,
            global_orient: r * b.global_orient,
            body_pose: b.body_pose.clone(),
            joints: b.joints.iter().map(|j| r * (*j - pivot) + target).collect(),
        })
        .collect()
}

/// Route progress: the arc length of the point of `route` nearest `p`, and the point at arc length `s`.
fn project(route: &[[f64; 2]], p: [f64; 2]) -> f64 {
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

fn point_at(route: &[[f64; 2]], s: f64) -> [f64; 2] {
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

fn length(route: &[[f64; 2]]) -> f64 {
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

/// [`BODY_RADII_M`] for a model of the 22 SMPL joints, else none.
fn radii(nj: usize) -> &'static [f64] {
    if nj == BODY_RADII_M.len() { &BODY_RADII_M } else { &[] }
}

/// The scene terms: φ of each joint (less its body radius, `radii[j]` for joint `j` of `radii.len()` per frame; none
/// when `radii` is empty), and with `clearance` (walks) the 2D clearance of each joint's footprint too. Transitions
/// pay φ alone: a sitter's legs and a reaching hand must enter a seat's or a table's footprint (which the top-down map
/// blocks whole) without entering the furniture itself.
fn collision(joints: &[f32], grad: &mut [f32], map: &NavMap, o: &SceneOptions, clearance: bool, radii: &[f64]) -> f64 {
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
struct Reach<'a> {
    joint: usize,
    goal: [f64; 3],
    axes: &'a [usize],
    w: f64,
    w_stop: f64,
}

/// `w‖x_F(j) − g‖²` over the axes of joint `j` at the last frame, and `w_v‖x_F(j) − x_{F−1}(j)‖²`.
fn reach_and_stop(joints: &[f32], grad: &mut [f32], nj: usize, r: &Reach) -> f64 {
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
fn touch_term(joints: &[f32], grad: &mut [f32], nj: usize, j: usize, goal: [f64; 3], w: f64) -> f64 {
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
fn smooth(joints: &[f32], grad: &mut [f32], nj: usize, j: usize, w: f64) -> f64 {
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
fn facing_term(joints: &[f32], grad: &mut [f32], nj: usize, want: [f64; 2], w: f64) -> f64 {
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
fn posture(joints: &[f32], grad: &mut [f32], nj: usize, q: &Posture, w: f64) -> f64 {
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
    l += collision(joints, &mut grad, map, o, false, radii(nj));
    (l, grad)
}

/// One transition: the labels to use (the first the model has), those to settle with once the anchor is within
/// tolerance but still moving (empty: the same), the label its frames get, its target, the tolerance (horizontal,
/// vertical, metres) that ends it, at most `max` primitives, and the contacts it intends. A touch transition (a
/// reach) ends as soon as one frame is within tolerance and reports its closest frame; the others end within
/// tolerance and still, and report their last frame.
#[derive(Clone, Copy)]
struct Transition<'a> {
    names: &'a [&'a str],
    settle: &'a [&'a str],
    label: &'a str,
    target: Target,
    tol: [f64; 2],
    max: usize,
    /// The seated pelvis goal while the pelvis is meant to rest on a seat, and the reaching wrist (whose hand touches) with its point.
    seat: Option<[f64; 3]>,
    hand: Option<(usize, [f64; 3])>,
}

/// A transition loss over a snippet's primitives (world joints each), as [`SnippetLoss`] says.
fn snippet_loss(loss: &JointLoss, joints: &[Vec<f32>], how: SnippetLoss) -> (f64, Vec<Vec<f32>>) {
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

/// Adam (β 0.9 / 0.999, ε 1e-8, step size [`SceneOptions::lr`]) on start noises of `d` values each, with the prior's
/// gradient `2λz/d` added ([`SceneOptions::w_prior`]); the moments of several noises side by side.
struct Adam {
    m: Vec<f64>,
    v: Vec<f64>,
    lr: f64,
    w_prior: f64,
}

impl Adam {
    fn new(n: usize, o: &SceneOptions) -> Adam {
        Adam { m: vec![0.0; n], v: vec![0.0; n], lr: o.lr as f64, w_prior: o.w_prior }
    }

    /// `iterations` steps from the noises `z` on `eval` (the loss with its prior, and when asked the gradient of
    /// each noise), keeping the best iterate: its loss and noises.
    fn descend(
        mut self,
        iterations: usize,
        mut z: Vec<Vec<f32>>,
        label: &str,
        mut eval: impl FnMut(&[Vec<f32>], bool) -> (f64, Vec<Vec<f32>>),
    ) -> Result<(f64, Vec<Vec<f32>>)> {
        let (mut best, mut best_z) = (f64::INFINITY, z.clone());
        for it in 0..=iterations {
            let last = it == iterations;
            let (l, g) = eval(&z, !last);
            if !l.is_finite() {
                return Err(MotionError::NotFinite(format!("the {label} loss is not finite")));
            }
            if l < best {
                (best, best_z) = (l, z.clone());
            }
            if last {
                break;
            }
            let d = z.first().map_or(0, Vec::len);
            for (i, (zi, gi)) in z.iter_mut().zip(&g).enumerate() {
                self.step((it + 1) as i32, i * d, zi, gi);
            }
        }
        Ok((best, best_z))
    }

    /// Step `t` (from 1) on the noise `z` whose moments start at `at`, with the loss's gradient `g`.
    fn step(&mut self, t: i32, at: usize, z: &mut [f32], g: &[f32]) {
        let d = z.len();
        for k in 0..d {
            let g = g[k] as f64 + 2.0 * self.w_prior * z[k] as f64 / d as f64;
            let (m, v) = (&mut self.m[at + k], &mut self.v[at + k]);
            *m = 0.9 * *m + 0.1 * g;
            *v = 0.999 * *v + 0.001 * g * g;
            let (mh, vh) = (*m / (1.0 - 0.9f64.powi(t)), *v / (1.0 - 0.999f64.powi(t)));
            z[k] -= (self.lr * mh / (vh.sqrt() + 1e-8)) as f32;
        }
    }
}

/// What an optimised primitive is drawn with and appended as: its text embedding, its label, and the contacts it means
/// (the seated pelvis goal, the reaching wrist with its point, judged on its hand; see [`Synth::primitive`]).
#[derive(Clone, Copy)]
struct Emit<'t> {
    text: &'t [f32],
    label: &'t str,
    seat: Option<[f64; 3]>,
    hand: Option<(usize, [f64; 3])>,
}

/// Rolls a plan out.
struct Synth<'a> {
    model: &'a MotionModel,
    grad: PrimitiveGrad<'a>,
    prompts: &'a PromptTable,
    map: &'a NavMap,
    o: &'a SceneOptions,
    state: RolloutState,
    floor: FloorTracking,
    rng: SplitMix64,
    /// The last primitive's optimised noise (the warm start of the next), and the optimised noises of a snippet's
    /// primitives not kept (the warm start of the next snippet's first ones).
    warm: Vec<f32>,
    warm_rest: Vec<Vec<f32>>,
    labels: Vec<String>,
    seat_contact: Vec<bool>,
    hand_contact: Vec<[bool; 2]>,
    standing_pelvis: f64,
    /// The placed seed's last pelvis: where the body is before the first primitive.
    start_pelvis: DVec3,
    controller: Controller<'a>,
}

/// What chooses a walk's start noises: latent optimisation, or a trained policy ([`crate::policy`]) observing the
/// route's next waypoint (the route resampled every [`crate::locomotion::WAYPOINT_M`]) — the walk's
/// stop at its goal and every transition stay optimisation.
#[derive(Clone, Copy, Debug)]
pub enum Controller<'a> {
    Optimise,
    /// The policy's mean action (no sampling: the same plan gives the same motion).
    Policy(&'a crate::policy::Policy),
}

impl Synth<'_> {
    fn text(&self, names: &[&str]) -> Result<Vec<f32>> {
        for n in names {
            if self.prompts.prompts.contains_key(*n) {
                return self.prompts.embedding(n);
            }
        }
        Err(MotionError::Invalid(format!("the model knows none of the labels {}", names.join(", "))))
    }

    /// Optimise one primitive's start noise against `loss` and append the primitive, labelled `label`.
    /// The contacts of a frame are those achieved, not only intended: the pelvis within 10 cm horizontally and 8 cm
    /// vertically of its seated goal, a hand ([`reach_point`]) within 5 cm of its reach point.
    fn primitive(&mut self, iterations: usize, loss: &JointLoss, emit: Emit) -> Result<f64> {
        let (m, text, label) = (self.model, emit.text, emit.label);
        let d = self.warm.len();
        let fresh = normal(&mut self.rng, d);
        // Warm start: the previous solution, refreshed with a little new noise so a rollout does not lock in.
        let warm: Vec<f32> = self.warm.iter().zip(&fresh).map(|(w, f)| 0.8 * w + 0.6 * f).collect();
        let history_norm = m.normalizer.normalize(&self.state.history);
        let rot = self.state.placement.rotation;
        let rot9 =
            [rot.x_axis.x, rot.y_axis.x, rot.z_axis.x, rot.x_axis.y, rot.y_axis.y, rot.z_axis.y, rot.x_axis.z, rot.y_axis.z, rot.z_axis.z];
        let tr = self.state.placement.translation;
        let w_prior = self.o.w_prior;
        let prior = |z: &[f32]| z.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() * w_prior / d as f64;
        // The start: the warm start or one of [`START_CANDIDATES`] − 1 fresh draws, whichever has the lowest loss (a
        // warm start carried across a change of label or target can sit where a few Adam steps do not get out).
        let mut candidates = vec![warm];
        candidates.extend((1..START_CANDIDATES).map(|_| normal(&mut self.rng, d)));
        let conds: Vec<Condition> =
            candidates.iter().map(|_| Condition { history: &history_norm, text, guidance: self.o.guidance }).collect();
        let (features, _) = self.grad.forward(&candidates, &conds);
        let start_loss = |f: &[f32], z: &[f32]| {
            let joints = world_joints(f, &m.normalizer, m.layout, &rot9, tr);
            loss(&joints).0 + prior(z)
        };
        let pick = (0..candidates.len())
            .map(|i| (i, start_loss(&features[i], &candidates[i])))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .map_or(0, |(i, _)| i);
        let z = candidates.swap_remove(pick);
        let (best, mut best_z) = Adam::new(d, self.o).descend(iterations, vec![z], label, |z, want_grad| {
            let cond = Condition { history: &history_norm, text, guidance: self.o.guidance };
            let (features, tape) = self.grad.forward(&z[..1], std::slice::from_ref(&cond));
            let joints = world_joints(&features[0], &m.normalizer, m.layout, &rot9, tr);
            let (l, dj) = loss(&joints);
            if !want_grad {
                return (l + prior(&z[0]), Vec::new());
            }
            let df = world_joints_backward(&dj, &m.normalizer, m.layout, &rot9);
            (l + prior(&z[0]), self.grad.backward(&tape, &[df]))
        })?;
        let best_z = best_z.swap_remove(0);
        self.append(&best_z, emit);
        self.warm = best_z;
        Ok(best)
    }

    /// Optimise the start noises of `k` chained primitives jointly against `loss` on all their frames (their world
    /// joints concatenated, `[k·F·J·3]`), through each primitive's history ([`crate::snippet`]), and append the first
    /// `keep` of them, labelled `label`. Starts as [`Synth::primitive`]: the warm start (the last snippet's noises
    /// not kept, then the last noise, each refreshed) or fresh draws, whichever has the lowest loss; Adam on all `k`
    /// noises with the prior on each; the best iterate kept.
    fn snippet(&mut self, [k, keep]: [usize; 2], iterations: usize, loss: &JointLoss, emit: Emit) -> Result<f64> {
        let (m, text, label) = (self.model, emit.text, emit.label);
        let sg = crate::snippet::SnippetGrad::new(m);
        let d = self.warm.len();
        let texts = vec![text; k];
        let w_prior = self.o.w_prior;
        let prior = |z: &[Vec<f32>]| z.iter().flatten().map(|v| (*v as f64).powi(2)).sum::<f64>() * w_prior / d as f64;
        let warm: Vec<Vec<f32>> = (0..k)
            .map(|i| {
                let fresh = normal(&mut self.rng, d);
                self.warm_rest.get(i).unwrap_or(&self.warm).iter().zip(&fresh).map(|(w, f)| 0.8 * w + 0.6 * f).collect()
            })
            .collect();
        let mut candidates = vec![warm];
        candidates.extend((1..START_CANDIDATES).map(|_| (0..k).map(|_| normal(&mut self.rng, d)).collect::<Vec<_>>()));
        let (mut z, mut best) = (Vec::new(), f64::INFINITY);
        for c in candidates {
            let pass = sg.forward(&self.state, &texts, &c, self.o.guidance, Some(&self.floor));
            let l = snippet_loss(loss, &pass.joints, self.o.snippet_loss).0 + prior(&c);
            if z.is_empty() || l < best {
                (z, best) = (c, l);
            }
        }
        let (best, mut best_z) = Adam::new(k * d, self.o).descend(iterations, z, label, |z, want_grad| {
            let pass = sg.forward(&self.state, &texts, z, self.o.guidance, Some(&self.floor));
            let (l, d_joints) = snippet_loss(loss, &pass.joints, self.o.snippet_loss);
            (l + prior(z), if want_grad { sg.backward(&pass, &d_joints) } else { Vec::new() })
        })?;
        let keep = keep.clamp(1, k);
        for zi in &best_z[..keep] {
            self.append(zi, emit);
        }
        self.warm = best_z[keep - 1].clone();
        self.warm_rest = best_z.split_off(keep);
        Ok(best)
    }

    /// Append the primitive of start noise `z`, labelled `label`, with the contacts it achieves (see
    /// [`Synth::primitive`]).
    fn append(&mut self, z: &[f32], emit: Emit) {
        let Emit { text, label, seat, hand } = emit;
        let m = self.model;
        let before = self.state.frames.len();
        m.step(&mut self.state, text, z, self.o.guidance, None, Some(&self.floor));
        let added = self.state.frames.len() - before;
        self.labels.extend(std::iter::repeat_n(label.to_string(), added));
        for f in &self.state.frames[before..] {
            let on_seat = seat.is_some_and(|g| {
                let p = f.joints[PELVIS];
                (p.x - g[0]).hypot(p.y - g[1]) <= 0.10 && (p.z - g[2]).abs() <= 0.08
            });
            let touch =
                |side: usize| hand.is_some_and(|(j, g)| j == side && (reach_point(&f.joints, j) - DVec3::from_array(g)).length() <= 0.05);
            self.seat_contact.push(on_seat);
            self.hand_contact.push([touch(LEFT_WRIST), touch(RIGHT_WRIST)]);
        }
    }

    /// One walking primitive from the policy's mean action toward `waypoint`.
    fn policy_primitive(&mut self, policy: &crate::policy::Policy, text: &[f32], waypoint: [f64; 2]) -> Result<()> {
        let pc = &policy.cfg;
        let ob = crate::locomotion::Observer { pc, model: self.model, map: self.map, text, ego: navmap::ego::EgoSpec::default() };
        let mut row = vec![0.0f32; pc.obs_dim()];
        ob.fill(&mut row, &self.state, waypoint);
        let (out, _) = policy.forward(&row)?;
        if out.mean.iter().any(|v| !v.is_finite()) {
            return Err(MotionError::NotFinite("the policy's action is not finite".into()));
        }
        self.append(&out.mean, Emit { text, label: "walk", seat: None, hand: None });
        // The optimiser that takes over near the goal starts from the policy's last noise.
        self.warm = out.mean;
        Ok(())
    }

    /// The pelvis now: the last frame's, or before the first primitive the placed seed's (the nav origin stood in
    /// for it, and a first walk whose goal lay within [`SceneOptions::goal_m`] of the origin ended before it began,
    /// with no frames; one of 150 held-out policy-evaluation walks did).
    fn pelvis(&self) -> DVec3 {
        self.state.frames.last().map_or(self.start_pelvis, |f| f.joints[PELVIS])
    }

    /// Stand where the pelvis is, at the standing height, within `slack` metres of here.
    fn standing_still(&self, slack: f64) -> Target {
        let p = self.pelvis();
        let pelvis = Some(Posture::standing([p.x, p.y], slack, self.standing_pelvis + STANDING_SLACK_M));
        Target { joint: PELVIS, goal: [p.x, p.y, self.standing_pelvis], facing: None, pelvis, touch: false }
    }

    fn pelvis_speed(&self) -> f64 {
        let n = self.state.frames.len();
        if n < 2 {
            return 0.0;
        }
        (self.state.frames[n - 1].joints[PELVIS] - self.state.frames[n - 2].joints[PELVIS]).truncate().length() * self.model.fps
    }

    fn walk(&mut self, route: &[[f64; 2]]) -> Result<f64> {
        self.walk_with(route, true)
    }

    /// [`Synth::walk`], against the 2D clearance as well as φ (`clearance`), or against φ only (a step off the
    /// walkable cells, up to a seat's front).
    fn walk_with(&mut self, route: &[[f64; 2]], clearance: bool) -> Result<f64> {
        let nj = self.model.layout.joints;
        let total = length(route);
        let goal = route.last().copied().unwrap_or([0.0, 0.0]);
        let walk = self.text(&["walk"])?;
        let idle = self.text(&["idle"])?;
        let mut budget = (total / 0.15).ceil() as usize + 12;
        let most = 2 * budget;
        let (map, o) = (self.map, self.o);
        let policy = match self.controller {
            Controller::Policy(p) if clearance => Some(p),
            _ => None,
        };
        let waypoints = crate::locomotion::resample(route, crate::locomotion::WAYPOINT_M);
        let ceiling = Posture::ceiling(self.standing_pelvis + WALKING_SLACK_M);
        let mut next = 0;
        // The pelvis after each policy primitive since the last takeover, and how many primitives the optimiser
        // still has (see [`STALL_PRIMITIVES`]).
        let (mut trail, mut takeover) = (Vec::new(), 0usize);
        let mut used = 0;
        // Near the goal: stopping, which once begun is not left (see [`STOP_RADIUS_M`]).
        let mut near = false;
        while used < budget {
            used += 1;
            let p = self.pelvis();
            let s = project(route, [p.x, p.y]);
            let on_route = point_at(route, s);
            let left = (total - s).max(0.0) + (p.x - on_route[0]).hypot(p.y - on_route[1]);
            near |= left < o.goal_m + STOP_RADIUS_M;
            if near && self.pelvis_speed() < 0.2 && (p.x - goal[0]).hypot(p.y - goal[1]) < o.goal_m {
                break;
            }
            let pass_m = crate::locomotion::PASS_M;
            while next + 1 < waypoints.len() && (p.x - waypoints[next][0]).hypot(p.y - waypoints[next][1]) < pass_m {
                next += 1;
            }
            if let (Some(pol), false, 0) = (policy, near, takeover) {
                self.policy_primitive(pol, &walk, waypoints[next.min(waypoints.len().saturating_sub(1))])?;
                let q = self.pelvis();
                trail.push([q.x, q.y]);
                if let Some(back) = trail.len().checked_sub(STALL_PRIMITIVES + 1).map(|k| trail[k])
                    && (q.x - back[0]).hypot(q.y - back[1]) < STALL_M
                {
                    trail.clear();
                    takeover = STALL_TAKEOVER;
                    budget = (budget + STALL_TAKEOVER).min(most);
                }
                continue;
            }
            takeover = takeover.saturating_sub(1);
            let target = if near { goal } else { point_at(route, s + o.step_m) };
            let g = [target[0], target[1], 0.0];
            // Heading: toward the route 0.8 m ahead (turns start before the corner), while walking.
            let ahead = point_at(route, s + 0.8);
            let (dx, dy) = (ahead[0] - p.x, ahead[1] - p.y);
            let n = dx.hypot(dy);
            let heading = (!near && n > 0.1).then(|| [dx / n, dy / n]);
            let loss = move |j: &[f32]| {
                let mut grad = vec![0.0f32; j.len()];
                let reach = Reach { joint: PELVIS, goal: g, axes: &[0, 1], w: o.w_progress, w_stop: if near { o.w_stop } else { 0.0 } };
                let mut l = reach_and_stop(j, &mut grad, nj, &reach);
                if let Some(h) = heading {
                    l += facing_term(j, &mut grad, nj, h, 0.5 * o.w_progress);
                }
                l += posture(j, &mut grad, nj, &ceiling, WALKING_CEILING_WEIGHT * o.w_posture);
                l += collision(j, &mut grad, map, o, clearance, &[]);
                (l, grad)
            };
            let (text, label, iterations) = if near { (&idle, "stop", o.transition_iterations) } else { (&walk, "walk", o.iterations) };
            self.primitive(iterations, &loss, Emit { text, label, seat: None, hand: None })?;
        }
        let p = self.pelvis();
        Ok((p.x - goal[0]).hypot(p.y - goal[1]))
    }

    /// Primitives of the transition's labels toward its target until the joint is within tolerance and still, at
    /// most `max` of them (see [`Transition`]).
    fn transition(&mut self, tr: Transition) -> Result<f64> {
        let Transition { names, settle, label, target, tol, max, seat, hand } = tr;
        let touch = target.touch;
        let (j, goal) = (target.joint, target.goal);
        let nj = self.model.layout.joints;
        let text = self.text(names)?;
        let settle = if settle.is_empty() { text.clone() } else { self.text(settle)? };
        let (map, o) = (self.map, self.o);
        let error = |s: &Self| {
            let x = s.state.frames.last().map_or(DVec3::ZERO, |f| f.joints[j]);
            ((x.x - goal[0]).hypot(x.y - goal[1]), (x.z - goal[2]).abs())
        };
        let from = self.state.frames.len();
        // A touch: the joint's closest distance to its point (a reach's script point, not the goal lifted out of the
        // surface, so it ends by the rule `aha eval` judges it by).
        let touch_at = DVec3::from_array(hand.map_or(goal, |h| h.1));
        let closest =
            |s: &Self| s.state.frames[from..].iter().map(|f| (reach_point(&f.joints, j) - touch_at).length()).fold(f64::INFINITY, f64::min);
        // A transition with a facing also has to face it (a turn standing still is otherwise done before it starts).
        let facing_ok = |s: &Self| {
            target.facing.is_none_or(|f| s.state.frames.last().is_some_and(|fr| facing_error_deg(&fr.joints, f) <= FACING_TOL_DEG))
        };
        let mut used = 0;
        while used < max {
            let (h, v) = error(self);
            let within = h <= tol[0] && v <= tol[1] && facing_ok(self);
            if touch && closest(self) <= tol[0] || !touch && within && self.pelvis_speed() < 0.2 {
                break;
            }
            let loss = move |x: &[f32]| transition_loss(x, nj, &target, map, o);
            let text = if within { &settle } else { &text };
            let (k, keep) = (o.snippet.clamp(1, max - used), o.snippet_commit.clamp(1, o.snippet.max(1)));
            if k > 1 {
                self.snippet([k, keep], o.snippet_iterations, &loss, Emit { text, label, seat, hand })?;
                used += keep.min(k);
            } else {
                self.primitive(o.transition_iterations, &loss, Emit { text, label, seat, hand })?;
                used += 1;
            }
        }
        self.warm_rest.clear();
        let (h, v) = error(self);
        Ok(if touch { closest(self) } else { h.max(v) })
    }

    /// Walk straight to `to` against φ only (off the walkable cells, up to a seat's or a table's front), when the
    /// pelvis is farther than [`SceneOptions::goal_m`] from it.
    fn step_in(&mut self, to: [f64; 2]) -> Result<()> {
        let p = self.pelvis();
        if (p.x - to[0]).hypot(p.y - to[1]) > self.o.goal_m {
            self.walk_with(&[[p.x, p.y], to], false)?;
        }
        Ok(())
    }

    /// Turn on the spot to face `facing` (within [`FACING_TOL_DEG`]), at most 6 primitives.
    fn turn(&mut self, facing: [f64; 2]) -> Result<f64> {
        let target = Target { facing: Some(facing), ..self.standing_still(0.15) };
        self.transition(Transition {
            names: &["turn", "idle"],
            settle: &["idle"],
            label: "turn",
            target,
            tol: [0.15, 0.1],
            max: 6,
            seat: None,
            hand: None,
        })
    }

    /// Stay seated for `seconds`: every primitive's pelvis within [`SEATED_HOLD_M`] of the seated `goal` on every
    /// frame (horizontally and in height), facing `facing`, optimised with the transition budget. The free hold
    /// below, which pulls only the last frame toward where the pelvis was, let the `seated` primitives drift 0.3-0.9 m
    /// off the seat and stand up within 2-3 s (layouts 3000/3001 of the scene table).
    fn hold_seated(&mut self, seconds: f64, goal: [f64; 3], facing: [f64; 2]) -> Result<f64> {
        let nj = self.model.layout.joints;
        let text = self.text(&["seated", "idle"])?;
        let f = self.model.vae.cfg.future as f64 / self.model.fps;
        let (map, o) = (self.map, self.o);
        let pelvis =
            Some(Posture { at: [goal[0], goal[1]], slack: SEATED_HOLD_M, min_z: goal[2] - SEATED_HOLD_M, max_z: goal[2] + SEATED_HOLD_M });
        let target = Target { joint: PELVIS, goal, facing: Some(facing), pelvis, touch: false };
        let n = (seconds / f).ceil().max(1.0) as usize;
        for _ in 0..n {
            let loss = move |x: &[f32]| transition_loss(x, nj, &target, map, o);
            self.primitive(o.transition_iterations, &loss, Emit { text: &text, label: "stay seated", seat: Some(goal), hand: None })?;
        }
        Ok((self.pelvis() - DVec3::from_array(goal)).length())
    }

    /// Hold the current posture for `seconds` with the pelvis where it is.
    fn hold(&mut self, names: &[&str], label: &str, seconds: f64) -> Result<f64> {
        let nj = self.model.layout.joints;
        let text = self.text(names)?;
        let p = self.pelvis();
        let goal = [p.x, p.y, p.z];
        let f = self.model.vae.cfg.future as f64 / self.model.fps;
        let (map, o) = (self.map, self.o);
        let n = (seconds / f).ceil().max(1.0) as usize;
        for _ in 0..n {
            let loss = move |x: &[f32]| {
                let mut grad = vec![0.0f32; x.len()];
                let reach = Reach { joint: PELVIS, goal, axes: &[0, 1, 2], w: 4.0 * o.w_progress, w_stop: o.w_stop };
                let mut l = reach_and_stop(x, &mut grad, nj, &reach);
                l += collision(x, &mut grad, map, o, false, radii(nj));
                (l, grad)
            };
            self.primitive(o.iterations, &loss, Emit { text: &text, label, seat: None, hand: None })?;
        }
        let q = self.pelvis();
        Ok((q - DVec3::from_array(goal)).length())
    }
}

/// Roll `plan` out in `map` with `model` from the standing `seed` frames (see the module notes), every start noise
/// by latent optimisation.
pub fn synthesise(
    model: &MotionModel,
    prompts: &PromptTable,
    seed: &[BodyFrame],
    plan: &Plan,
    map: &NavMap,
    o: &SceneOptions,
) -> Result<SceneMotion> {
    synthesise_with(model, prompts, seed, plan, map, o, Controller::Optimise)
}

/// [`synthesise`] with the walks' start noises chosen by `controller`.
pub fn synthesise_with(
    model: &MotionModel,
    prompts: &PromptTable,
    seed: &[BodyFrame],
    plan: &Plan,
    map: &NavMap,
    o: &SceneOptions,
    controller: Controller,
) -> Result<SceneMotion> {
    if let Controller::Policy(p) = controller {
        let (c, want) = (p.cfg, crate::policy::PolicyConfig::for_model(model, p.cfg.hidden, p.cfg.grid));
        if c != want {
            return Err(MotionError::Shape(format!(
                "the policy is for a model of {} history frames of {} features, text {} and latent {}; this model has {}, {}, {}, {}",
                c.history, c.nfeats, c.text_dim, c.action, want.history, want.nfeats, want.text_dim, want.action
            )));
        }
    }
    o.check()?;
    if model.layout.joints != 22 {
        return Err(MotionError::Shape(format!("motion in a scene needs the 22-joint body; the model has {}", model.layout.joints)));
    }
    if seed.len() < 2 {
        return Err(MotionError::Shape("the seed needs at least 2 frames".into()));
    }
    let placed = place_seed(seed, plan.start, plan.facing, model.pelvis_delta);
    let (history, start) = features_from_frames(&placed, model.layout, model.pelvis_delta)?;
    let state = model.start_state(&history, start)?;
    let latent = model.vae.cfg.latent_tokens * model.vae.cfg.latent_width;
    let mut rng = SplitMix64::new(o.seed);
    let warm = normal(&mut rng, latent);
    let standing_pelvis = placed[0].joints[PELVIS].z;
    let mut s = Synth {
        model,
        grad: PrimitiveGrad::new(&model.denoiser, &model.vae, &model.schedule),
        prompts,
        map,
        o,
        state,
        floor: FloorTracking::for_seed(&placed, model.fps),
        rng,
        warm,
        warm_rest: Vec::new(),
        labels: Vec::new(),
        seat_contact: Vec::new(),
        hand_contact: Vec::new(),
        standing_pelvis,
        start_pelvis: placed.last().map_or(DVec3::ZERO, |f| f.joints[PELVIS]),
        controller,
    };
    let mut outcomes = Vec::new();
    // The seated pelvis goal of the last sit (for the stay that follows it).
    let mut seat_goal: Option<([f64; 3], [f64; 2])> = None;
    for (action, step) in &plan.steps {
        let clock = Instant::now();
        let from = s.state.frames.len();
        // What the step's anchor joint has to reach (a NaN height: horizontally only), and a walk's route length.
        let (mut anchor, mut route_m): (Option<(usize, [f64; 3])>, Option<f64>) = (None, None);
        let (verb, error_m) = match step {
            Step::Walk { route, .. } => {
                let g = route.last().copied().unwrap_or([f64::NAN; 2]);
                (anchor, route_m) = (Some((PELVIS, [g[0], g[1], f64::NAN])), Some(length(route)));
                ("walk", s.walk(route)?)
            }
            Step::Sit { point, height, facing, .. } => {
                // Turn the back to the seat, then go down onto it.
                let goal = [point[0], point[1], height + SEATED_PELVIS_OFFSET];
                seat_goal = Some((goal, *facing));
                anchor = Some((PELVIS, goal));
                // Step in from the approach (walkable cells keep the body radius off the seat's front, 0.5-0.9 m
                // from the seat point) to SIT_FRONT_M in front of it: a sit carries the pelvis that far back, not
                // more.
                s.step_in([point[0] + SIT_FRONT_M * facing[0], point[1] + SIT_FRONT_M * facing[1]])?;
                // The approach walk ends facing the seat: turn round (the model cannot sit down backwards and turn
                // half a circle within one transition; untouched, sits ended standing in the sofa facing its
                // backrest).
                if s.state.frames.last().is_some_and(|f| facing_error_deg(&f.joints, *facing) > SIT_TURN_DEG) {
                    s.turn(*facing)?;
                }
                let target = Target { joint: PELVIS, goal, facing: Some(*facing), pelvis: None, touch: false };
                let max = o.max_sit_primitives;
                (
                    "sit",
                    s.transition(Transition {
                        names: &["sit down", "sit-stand"],
                        settle: &["seated", "sit-stand"],
                        label: "sit",
                        target,
                        tol: [0.1, 0.05],
                        max,
                        seat: Some(goal),
                        hand: None,
                    })?,
                )
            }
            Step::Stay { seconds } => {
                let seated = s.labels.last().is_some_and(|l| l == "sit" || l == "stay seated");
                if let (true, Some((goal, facing))) = (seated, seat_goal) {
                    anchor = Some((PELVIS, goal));
                    ("stay", s.hold_seated(*seconds, goal, facing)?)
                } else {
                    ("stay", s.hold(&["idle"], "stay", *seconds)?)
                }
            }
            Step::Stand { to } => {
                // Up, no higher than standing and not away from the approach; standing, settle still with `idle`.
                let p = s.pelvis();
                let slack = (p.x - to[0]).hypot(p.y - to[1]) + 0.15;
                let pelvis = Some(Posture::standing(*to, slack, s.standing_pelvis + STANDING_SLACK_M));
                let target = Target { joint: PELVIS, goal: [to[0], to[1], s.standing_pelvis], facing: None, pelvis, touch: false };
                anchor = Some((PELVIS, target.goal));
                let max = o.max_transition_primitives;
                (
                    "stand",
                    s.transition(Transition {
                        names: &["stand up", "sit-stand"],
                        settle: &["idle"],
                        label: "stand",
                        target,
                        tol: [0.25, 0.08],
                        max,
                        seat: None,
                        hand: None,
                    })?,
                )
            }
            Step::Reach { point, hand, .. } => {
                let joint = match hand {
                    Hand::Left => LEFT_WRIST,
                    Hand::Right => RIGHT_WRIST,
                };
                anchor = Some((joint, *point));
                // Step in from the walkable cells (the body radius off the table's edge) to REACH_FRONT_M from the
                // point, so the hand reaches it without the body leaning over.
                let p = s.pelvis();
                let (dx, dy) = (point[0] - p.x, point[1] - p.y);
                let n = dx.hypot(dy);
                if n > REACH_FRONT_M {
                    s.step_in([point[0] - REACH_FRONT_M * dx / n, point[1] - REACH_FRONT_M * dy / n])?;
                }
                // Face the point while reaching for it.
                let p = s.pelvis();
                let (dx, dy) = (point[0] - p.x, point[1] - p.y);
                let n = dx.hypot(dy);
                let facing = (n > 0.05).then(|| [dx / n, dy / n]);
                // The feet stay where they are, the pelvis no higher than standing.
                let pelvis = Some(Posture::standing([p.x, p.y], 0.2, s.standing_pelvis + STANDING_SLACK_M));
                let target = Target { joint, goal: hand_goal(map, *point), facing, pelvis, touch: true };
                let max = o.max_transition_primitives;
                // A touch transition returns the hand's closest approach to the point itself (its frames only).
                let e = s.transition(Transition {
                    names: REACH_LABELS,
                    settle: &[],
                    label: "reach",
                    target,
                    tol: [0.05, 0.05],
                    max,
                    seat: None,
                    hand: Some((joint, *point)),
                })?;
                // Back to standing.
                let target = s.standing_still(0.1);
                s.transition(Transition {
                    names: &["idle"],
                    settle: &[],
                    label: "reach",
                    target,
                    tol: [0.1, 0.05],
                    max: 4,
                    seat: None,
                    hand: None,
                })?;
                ("reach", e)
            }
            Step::Turn { facing } => {
                s.turn(*facing)?;
                let f = s.state.frames.last().map_or([0.0, 0.0], |fr| facing_of(&fr.joints));
                ("turn", (f[0] - facing[0]).hypot(f[1] - facing[1]))
            }
            Step::Idle { seconds } => ("idle", s.hold(&["idle"], "idle", *seconds)?),
            Step::Stop => {
                let target = s.standing_still(0.3);
                (
                    "stop",
                    s.transition(Transition {
                        names: &["idle"],
                        settle: &[],
                        label: "stop",
                        target,
                        tol: [0.3, 0.1],
                        max: 4,
                        seat: None,
                        hand: None,
                    })?,
                )
            }
        };
        outcomes.push(StepOutcome {
            action: *action,
            verb,
            frames: [from, s.state.frames.len()],
            error_m,
            joint: anchor.map(|a| a.0),
            target: anchor.map(|a| a.1),
            route_m,
            seconds: clock.elapsed().as_secs_f64(),
        });
    }
    Ok(SceneMotion { frames: s.state.frames, labels: s.labels, seat_contact: s.seat_contact, hand_contact: s.hand_contact, outcomes })
}

impl SceneMotion {
    /// One line per step: the action, its verb, its frames, how far its anchor ended from its target, its time.
    pub fn summary(&self) -> String {
        self.outcomes
            .iter()
            .map(|s| {
                format!(
                    "action {} {}: frames {}..{}, {:.3} m from its target, {:.1} s\n",
                    s.action, s.verb, s.frames[0], s.frames[1], s.error_m, s.seconds
                )
            })
            .collect()
    }

    /// As `motion.npz`: the 22 body joints, `actions` (a label per frame) and `contacts` `[T, 5]` in contact-refine's
    /// part order (left sole, right sole, seat, left palm, right palm): the seat and palms as the transitions meant and reached
    /// them (1 or 0), the soles −1 (not given: `aha refine` detects them).
    pub fn to_motion(&self, fps: f64) -> gs_core::motion::Motion {
        let mut m = crate::rollout::body_motion(&self.frames, fps);
        let contacts = (0..self.frames.len())
            .flat_map(|t| {
                let seat = self.seat_contact.get(t).copied().unwrap_or(false);
                let [l, r] = self.hand_contact.get(t).copied().unwrap_or([false; 2]);
                [-1.0, -1.0, seat as u8 as f64, l as u8 as f64, r as u8 as f64]
            })
            .collect();
        m.contacts = Some((5, contacts));
        m.actions = Some(self.labels.clone());
        m.steps = Some(
            self.outcomes
                .iter()
                .map(|o| gs_core::motion::MotionStep {
                    action: o.action,
                    verb: o.verb.to_string(),
                    frames: o.frames,
                    joint: o.joint,
                    target: o.target,
                    route_m: o.route_m,
                })
                .collect(),
        );
        m
    }
}
