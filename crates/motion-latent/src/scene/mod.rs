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
//!   `w_φ Σ [r_j − φ(j)]₊²` ([`BODY_RADII_M`], onto a seat [`SEATED_RADII_M`]; not the 2D clearance: a sitter and a reaching hand must enter a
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
//! aims at the point lifted out of a surface toward [`HAND_CLEARANCE_M`] of φ (at most [`HAND_LIFT_MAX_M`]), ends
//! when the hand first comes within 5 cm of the script's point, and reports the hand's closest distance to it. The hand is [`HAND_M`]
//! beyond the wrist joint along the forearm ([`hand_point`]; the model's joints end at the wrists): judged on the
//! wrist joint itself, 8-10 cm short of the palm, a standing body whose hanging hand touches a table top would count
//! as 9 cm away.
//!
//! Getting into position (not in the paper, which starts its transitions where locomotion ends): walkable cells keep
//! the body radius off every footprint, so a route ends 0.5-0.9 m from a seat point and 0.4-0.5 m from a reach point.
//! A sit first steps in to [`SIT_FRONT_M`] in front of the seat point and a reach to [`REACH_FRONT_M`] from its point
//! (a walk against φ only), a sit then turns round when the body faces more than [`SIT_TURN_DEG`] from the seat's
//! facing (a transition with a facing ends only within [`FACING_TOL_DEG`] of it). A sit ends within [`SIT_TOL_M`]
//! of its seated goal, and a seated stay keeps the pelvis within [`SEATED_HOLD_M`] of where the sit left it (no
//! farther than [`SEATED_ANCHOR_M`] from the goal) on every frame (a [`Posture`] band with a lower bound). A walk
//! whose stop runs away from its goal walks again on a new route ([`RUNAWAY_M`]).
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
//! After the rollout, the push-out ([`push`], [`SceneOptions::push`]) moves the body of each frame by a small,
//! smooth translation so that no joint stays inside φ: the latent optimisation pays φ but cannot forbid it (every
//! run of the scene table's layouts 3000-3011 had a joint 2.2-5.5 cm inside, a swinging foot by a chair or a knee
//! under a table top). The anchored steps are measured again after it ([`StepOutcome::error_m`]).
//!
//! The optimiser is Adam on the start noises with a prior `λ‖z‖²/D` on each, [`SceneOptions::iterations`] steps per
//! walking primitive, [`SceneOptions::snippet_iterations`] per transition snippet ([`SceneOptions::transition_iterations`]
//! per transition primitive optimised alone and per seated stay's primitive), keeping the best iterate. The same
//! plan, model, options and seed give the same motion, bit for bit.

//! Files: `mod.rs` (this: the options, the outcome types and [`synthesise_with`], which turns each plan step into
//! walks and transitions), `loss.rs` (the losses on a primitive's world joints with their gradients — progress,
//! stop, touch, facing, posture, collision — the hand and route geometry), `synth.rs` (the rollout state, Adam on
//! the start noises, one primitive, a jointly optimised snippet, and the walk, transition and hold that build on
//! them, and the contacts each frame reaches), `push.rs` (the push-out) and `args.rs` (with the `clap` feature:
//! `SceneArgs`, the options a command line sets).

#[cfg(feature = "clap")]
mod args;
mod loss;
pub mod push;
mod synth;

use std::time::Instant;

use glam::{DMat3, DVec3};
use gs_core::linalg::SplitMix64;
use navmap::NavMap;

use crate::diffusion::normal;
use crate::error::{MotionError, Result};
use crate::geometry::{BodyFrame, features_from_frames};
use crate::grad::PrimitiveGrad;
use crate::prompts::PromptTable;
use crate::rollout::{FloorTracking, MotionModel};
use crate::script::{Hand, Plan, Step};

#[cfg(feature = "clap")]
pub use args::SceneArgs;
use loss::length;
pub use loss::{
    BODY_RADII_M, HAND_CLEARANCE_M, HAND_LIFT_MAX_M, HAND_M, Posture, SEATED_RADII_M, TOUCH_WEIGHT, Target, elbow_of, hand_goal,
    hand_point, reach_point, reach_point_of, transition_loss,
};
pub use push::{Contacts, PushOut, PushReport};
use synth::{Synth, Transition};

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
///
/// It applies from standing too, so a sit's step-in (a walk of 0.3-0.6 m from standing to [`SIT_FRONT_M`] before
/// the seat) is a stop from its first primitive, and its `idle` primitives mostly shuffle in place (layout 3000: 16
/// primitives, 0.48 → 0.37 m from the point). Making the radius a braking distance (none from standing) made the
/// step-ins walk there, but on layouts 3000-3011 the sits after them fell from 10 to 7 of 12 (walks 28 → 30, stands
/// 10 → 11, reaches 9 → 7), so the rule stays.
pub const STOP_RADIUS_M: f64 = 0.4;

/// A policy walk has stalled when its pelvis moved less than [`STALL_M`] over its last `STALL_PRIMITIVES`
/// primitives (2.1 s): the optimiser then walks the route for [`STALL_TAKEOVER`] primitives, which the walk's budget
/// gains (up to twice the budget in all), and gives it back. The policy hovers so where an obstacle stands close
/// beside its route (the demo's walk from the sofa past a stool); on the 150 held-out walks of POLICY.md it fires in
/// 2, and changes no walk's outcome.
pub const STALL_PRIMITIVES: usize = 8;
pub const STALL_M: f64 = 0.3;
pub const STALL_TAKEOVER: usize = 6;

/// A walk whose stop ([`STOP_RADIUS_M`]) has carried the pelvis farther than this from the goal walks again, on a
/// new A* route from where it stands (once per walk): a stop begun at walking speed can run on. Layout 3004 seed 2
/// of the scene table: the first walk came within 0.54 m of its goal at 1 m/s, its `idle` primitives ran 2.4 m past
/// it in 1.6 s, and the walk ended 1.47 m from the goal (idle primitives barely walk); the sit after it started from
/// there. Walking again along the old route instead (before [`STOP_RADIUS_M`] kept the stop) looped behind a sofa.
pub const RUNAWAY_M: f64 = 1.0;

/// Starts tried per optimised primitive: the warm start and fresh draws, the one of lowest loss optimised
/// ([`SceneOptions::iterations`] Adam steps from it). With the warm start alone the optimised walks climbed: at the
/// switch from walking to the idle stop the walking noise, under the idle label, lifted the body 0.4 m in two
/// primitives that six Adam steps did not undo (best losses 10.7 and 35.1, the ceiling violated), and over 6 held-out
/// layouts x 2 seeds a walk to a table reached a pelvis of 1.25-1.65 m with the lowest joint 0.43-0.97 m off the floor
/// in 3 of 12 (the ceiling alone, at 1x or 10x its weight, left one); with 4 starts the pelvis stays below 1.01 m in all 12.
pub const START_CANDIDATES: usize = 4;

/// A seated stay keeps the pelvis this close to where it holds it, horizontally and in height (metres), at this
/// many times [`SceneOptions::w_posture`].
pub const SEATED_HOLD_M: f64 = 0.03;
pub const SEATED_HOLD_WEIGHT: f64 = 10.0;

/// A seated stay holds the pelvis where the sit left it, no farther than this from the seated goal horizontally
/// (metres). The default model's sitters settle back toward a backrest: held about the seat point (the middle of
/// the seat's top) they slid 0.1-0.2 m behind it, a spine joint came to the backrest, and some stood up to get off it
/// (layout 3009 seed 1). With the sit's tolerance [`SIT_TOL_M`], the band weight [`SEATED_HOLD_WEIGHT`] and this,
/// the sits held for 1 s (issue 16's rule: 0.10 m and ±5 cm) on `scene_table --part sit` (layouts 3000-3011 × seeds
/// 0-2, from the seats' approach) went from 23 to 32 of 36 (the stands after them 33 → 31); the band weight alone,
/// about the seat point, gave 25 (stands 34).
pub const SEATED_ANCHOR_M: f64 = 0.05;

/// A sit is done when its pelvis is within this of the seated goal (horizontally, in height; metres) and still:
/// well inside issue 16's 0.10 m and ±5 cm, so that the stay starts with room to move. At 0.10 / 0.05 (before),
/// sits ended on the rule's edge and the stays' first few centimetres of drift left it.
pub const SIT_TOL_M: [f64; 2] = [0.06, 0.03];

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
    /// At most this many primitives for a reach (the hand to its point; the transitions' 12 until it had its own
    /// budget). At 18, with the hand goal still lifted up to 6 cm, one of the three reaches that missed on layouts
    /// 3000-3011 reached (3002: 0.06 → 0.02 m) and two stayed at 0.05 m; the cause was the lift
    /// ([`HAND_LIFT_MAX_M`]), so this stays 12.
    pub max_reach_primitives: usize,
    /// Primitives whose start noises a transition optimises jointly, through the history each hands the next
    /// ([`crate::snippet`]); 1: one primitive at a time against the transition's target. Of each optimised snippet
    /// the first `snippet_commit` primitives are kept and the rest warm-start the next snippet (receding horizon).
    pub snippet: usize,
    pub snippet_commit: usize,
    /// Adam steps per jointly optimised snippet.
    pub snippet_iterations: usize,
    /// How a snippet's frames are scored ([`SnippetLoss`]).
    pub snippet_loss: SnippetLoss,
    /// The push-out after the rollout ([`push`]: every joint out of φ by small smooth translations); `None` leaves
    /// the frames where the rollout put them.
    pub push: Option<push::PushOut>,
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
            max_reach_primitives: 12,
            snippet: 3,
            snippet_commit: 1,
            snippet_iterations: 32,
            snippet_loss: SnippetLoss::EachPrimitive,
            push: Some(push::PushOut::default()),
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
    /// hand's closest approach, [`reach_point`]; the larger of the horizontal and vertical distances for a sit and a
    /// stand). Measured on the final frames, after the push-out, for the steps with an anchor; a turn's (the facing
    /// vector's error), a stop's, an idle's and a standing stay's (the pelvis from where it stood) as the rollout
    /// left them, before it.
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
    /// What the push-out did, when it ran ([`SceneOptions::push`]).
    pub push: Option<push::PushReport>,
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

/// What chooses a walk's start noises: latent optimisation, or a trained policy ([`crate::policy`]) observing the
/// route's next waypoint (the route resampled every [`crate::locomotion::WAYPOINT_M`]) — the walk's
/// stop at its goal and every transition stay optimisation.
#[derive(Clone, Copy, Debug)]
pub enum Controller<'a> {
    Optimise,
    /// The policy's mean action (no sampling: the same plan gives the same motion).
    Policy(&'a crate::policy::Policy),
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
///
/// The rollout runs on a thread of the rayon pool (the caller's thread waits): each DDIM step splits its two
/// guidance branches with `rayon::join`, and a join begun on a pool thread hands one branch to the other thread,
/// where one begun outside the pool hands both to it and sleeps until they are done (the default model's
/// optimisation iteration, `cargo bench -p motion-latent --bench primitive -- "default model"`, both ways
/// interleaved: about 3 % faster on a pool thread on the 2-vCPU VM, with the same gradient bits).
pub fn synthesise_with(
    model: &MotionModel,
    prompts: &PromptTable,
    seed: &[BodyFrame],
    plan: &Plan,
    map: &NavMap,
    o: &SceneOptions,
    controller: Controller,
) -> Result<SceneMotion> {
    rayon::scope(|_| {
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
            seat_goal: Vec::new(),
            hand_goal: Vec::new(),
            standing_pelvis,
            start_pelvis: placed.last().map_or(DVec3::ZERO, |f| f.joints[PELVIS]),
            controller,
            route_options: plan.route_options,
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
                    let target = Target { joint: PELVIS, goal, facing: Some(*facing), pelvis: None, touch: false, seated: true };
                    let max = o.max_sit_primitives;
                    (
                        "sit",
                        s.transition(Transition {
                            names: &["sit down", "sit-stand"],
                            settle: &["seated", "sit-stand"],
                            label: "sit",
                            target,
                            tol: SIT_TOL_M,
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
                    let target = Target {
                        joint: PELVIS,
                        goal: [to[0], to[1], s.standing_pelvis],
                        facing: None,
                        pelvis,
                        touch: false,
                        seated: false,
                    };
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
                    let target = Target { joint, goal: hand_goal(map, *point), facing, pelvis, touch: true, seated: false };
                    let max = o.max_reach_primitives;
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
        let Synth { state, labels, seat_goal, hand_goal, .. } = s;
        let mut frames = state.frames;
        // The push-out spares the contacts the rollout reached ([`push::CONTACT_MARGIN_M`]).
        let (seat, hands) = synth::contacts(&frames, &seat_goal, &hand_goal);
        let reached = push::Contacts { seat: &seat, hands: &hands };
        let push = o.push.as_ref().map(|p| push::push_out(&mut frames, &reached, map, p, model.fps));
        let (seat_contact, hand_contact) = synth::contacts(&frames, &seat_goal, &hand_goal);
        let mut m = SceneMotion { frames, labels, seat_contact, hand_contact, outcomes, push };
        if push.is_some() {
            m.remeasure();
        }
        Ok(m)
    })
}

impl SceneMotion {
    /// Measure the anchored steps again on the frames as they are (after the push-out), by the rules the rollout
    /// measured them with.
    fn remeasure(&mut self) {
        for o in &mut self.outcomes {
            let (Some(j), Some(g), [a, b]) = (o.joint, o.target, o.frames) else { continue };
            let Some(last) = b.checked_sub(1).and_then(|t| self.frames.get(t)) else { continue };
            let x = last.joints[j];
            let (h, v) = ((x.x - g[0]).hypot(x.y - g[1]), (x.z - g[2]).abs());
            o.error_m = match o.verb {
                "walk" => h,
                "sit" | "stand" => h.max(v),
                "reach" => loss::closest_reach(&self.frames[a..b], j, DVec3::from_array(g)),
                _ => (x - DVec3::from_array(g)).length(),
            };
        }
    }

    /// One line per step: the action, its verb, its frames, how far its anchor ended from its target, its time; and
    /// what the push-out did.
    pub fn summary(&self) -> String {
        let mut out: String = self
            .outcomes
            .iter()
            .map(|s| {
                format!(
                    "action {} {}: frames {}..{}, {:.3} m from its target, {:.1} s\n",
                    s.action, s.verb, s.frames[0], s.frames[1], s.error_m, s.seconds
                )
            })
            .collect();
        if let Some(p) = &self.push {
            out += &format!(
                "push-out: deepest joint {:.3} -> {:.3} m inside the scene, {} frames moved, at most {:.3} m\n",
                p.deepest_before_m, p.deepest_after_m, p.frames_moved, p.max_push_m
            );
        }
        out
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
