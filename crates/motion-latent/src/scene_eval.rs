//! How a scripted motion went in its scene (`aha eval`): each step of `motion.npz` (its `step_*` arrays, written by
//! [`crate::scene::synthesise`]) judged against its target by issue 16's rules, and figures of the whole motion.
//!
//! Per step (`success` is `None` for steps without a rule: stay, idle, turn, stop):
//! - **walk**: the pelvis ends within 0.3 m (horizontally) of the walk's goal; also the pelvis's horizontal path
//!   length against the A* route's;
//! - **sit**: for at least 1 s (`round(fps)` consecutive frames) of the sit and the stay that follows it, the pelvis
//!   is within 0.10 m horizontally and ±5 cm vertically of the seated pelvis goal (seat top + the body's seated
//!   pelvis offset);
//! - **stand**: the pelvis ends within 0.25 m horizontally and 8 cm vertically of standing at its approach;
//! - **reach**: the hand comes within 5 cm of the point (its closest frame): for a wrist joint its hand
//!   ([`crate::scene::reach_point`], [`crate::scene::HAND_M`] beyond the wrist along the forearm), any other joint itself.
//!
//! Whole motion: φ of every joint of every frame (the navmap's 3D signed distance; negative inside the scene): the
//! deepest joint, and the share of frames with a joint deeper than 2 cm; floor penetration of the lowest joint; the
//! skating ratio and DART skate over the walk steps (foot rest heights: each foot joint's lowest height in the
//! motion) and the jerk of the whole motion ([`crate::quality`]).

use std::collections::BTreeMap;

use gs_core::motion::Motion;
use navmap::NavMap;

use crate::error::{MotionError, Result};
use crate::evaluate::FEET;
use crate::quality::quality;

/// Success thresholds (metres; frames of a sit in seconds).
pub const WALK_GOAL_M: f64 = 0.3;
pub const SIT_HORIZONTAL_M: f64 = 0.10;
pub const SIT_VERTICAL_M: f64 = 0.05;
pub const SIT_SECONDS: f64 = 1.0;
pub const STAND_HORIZONTAL_M: f64 = 0.25;
pub const STAND_VERTICAL_M: f64 = 0.08;
pub const REACH_M: f64 = 0.05;
/// A joint deeper than this in the scene (φ < −2 cm) is a collision.
pub const DEEP_M: f64 = 0.02;

/// One step's outcome.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct StepEval {
    pub action: usize,
    pub verb: String,
    pub frames: [usize; 2],
    /// The anchor joint's error against its target (metres; see the module notes), when it has one.
    pub error_m: Option<f64>,
    /// Whether the step met its rule, when it has one; and for a sit, its longest run on the seat (seconds).
    pub success: Option<bool>,
    pub seated_s: Option<f64>,
    /// A walk's pelvis path and its A* route (metres).
    pub path_m: Option<f64>,
    pub route_m: Option<f64>,
}

/// Successes of one verb.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct VerbTally {
    pub success: usize,
    pub judged: usize,
    pub mean_error_m: f64,
}

/// The whole motion's figures.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct SceneEval {
    pub frames: usize,
    pub seconds: f64,
    pub steps: Vec<StepEval>,
    pub per_verb: BTreeMap<String, VerbTally>,
    /// The deepest joint in the scene: depth (metres, ≥ 0), joint index and frame.
    pub deepest_m: f64,
    pub deepest_joint: usize,
    pub deepest_frame: usize,
    /// Share of frames with a joint deeper than [`DEEP_M`].
    pub collision_frame_share: f64,
    /// The largest depth of the lowest joint below the floor (metres).
    pub floor_penetration_max_m: f64,
    /// Over the walk steps (frame-weighted): the skating ratio and DART skate; over the whole motion: the jerk.
    pub walk_skating_ratio: f64,
    pub walk_dart_skate_m_s: f64,
    pub jerk_m_s3: f64,
    /// All walks: the pelvis's horizontal path and the A* routes (metres).
    pub walk_path_m: f64,
    pub walk_route_m: f64,
}

/// Judge `m` (a scripted motion with world joints and steps) in `map`.
pub fn evaluate(m: &Motion, map: &NavMap) -> Result<SceneEval> {
    let joints = m.joints.as_deref().ok_or_else(|| MotionError::Invalid("the motion has no world joints (`joints`)".into()))?;
    let steps = m.steps.as_deref().ok_or_else(|| {
        MotionError::Invalid("the motion has no steps (`step_*`): aha eval judges motions `aha motion --script` wrote".into())
    })?;
    let (t, nj) = (m.frame_count(), m.joint_count());
    if nj <= FEET[1] || joints.len() != t * nj {
        return Err(MotionError::Shape(format!("the motion's joints are {} values for {t} frames of {nj} joints", joints.len())));
    }
    let at = |f: usize, j: usize| joints[f * nj + j];
    let dist2 = |a: [f64; 3], b: [f64; 2]| (a[0] - b[0]).hypot(a[1] - b[1]);
    let mut out = Vec::new();
    for (k, s) in steps.iter().enumerate() {
        let [a, b] = s.frames;
        let mut e = StepEval {
            action: s.action,
            verb: s.verb.clone(),
            frames: s.frames,
            error_m: None,
            success: None,
            seated_s: None,
            path_m: None,
            route_m: s.route_m,
        };
        if let (Some(j), Some(g), true) = (s.joint, s.target, b > a && s.joint.is_some_and(|j| j < nj)) {
            let last = at(b - 1, j);
            let (h, v) = (dist2(last, [g[0], g[1]]), if g[2].is_finite() { (last[2] - g[2]).abs() } else { 0.0 });
            match s.verb.as_str() {
                "walk" => {
                    e.error_m = Some(h);
                    e.success = Some(h <= WALK_GOAL_M);
                    e.path_m = Some((a + 1..b).map(|f| dist2(at(f, j), [at(f - 1, j)[0], at(f - 1, j)[1]])).sum());
                }
                "sit" => {
                    // The sit and the stay right after it, frame by frame.
                    let end = steps.get(k + 1).filter(|n| n.verb == "stay" && n.action == s.action + 1).map_or(b, |n| n.frames[1]);
                    let (mut best, mut run) = (0usize, 0usize);
                    for f in a..end.min(t) {
                        let p = at(f, j);
                        if dist2(p, [g[0], g[1]]) <= SIT_HORIZONTAL_M && (p[2] - g[2]).abs() <= SIT_VERTICAL_M {
                            run += 1;
                            best = best.max(run);
                        } else {
                            run = 0;
                        }
                    }
                    e.error_m = Some(h.max(v));
                    e.seated_s = Some(best as f64 / m.fps);
                    e.success = Some(best as f64 >= (SIT_SECONDS * m.fps).round());
                }
                "stand" => {
                    e.error_m = Some(h.max(v));
                    e.success = Some(h <= STAND_HORIZONTAL_M && v <= STAND_VERTICAL_M);
                }
                "reach" => {
                    let g = glam::DVec3::from_array(g);
                    let closest = (a..b)
                        .map(|f| (crate::scene::reach_point_of(j, nj, |i| glam::DVec3::from_array(at(f, i))) - g).length())
                        .fold(f64::INFINITY, f64::min);
                    e.error_m = Some(closest);
                    e.success = Some(closest <= REACH_M);
                }
                _ => e.error_m = Some(h.max(v)),
            }
        }
        out.push(e);
    }
    let mut per_verb: BTreeMap<String, VerbTally> = BTreeMap::new();
    for e in &out {
        if let (Some(ok), Some(err)) = (e.success, e.error_m) {
            let v = per_verb.entry(e.verb.clone()).or_default();
            v.success += ok as usize;
            v.judged += 1;
            v.mean_error_m += err;
        }
    }
    for v in per_verb.values_mut() {
        v.mean_error_m /= v.judged.max(1) as f64;
    }
    // φ of every joint.
    let (mut deepest_m, mut deepest_joint, mut deepest_frame, mut deep_frames, mut floor) = (0.0f64, 0, 0, 0usize, 0.0f64);
    for f in 0..t {
        let mut frame_deep = false;
        for j in 0..nj {
            let p = at(f, j);
            floor = floor.max(-p[2]);
            if let Some((phi, _)) = map.phi(p) {
                if -phi > deepest_m {
                    (deepest_m, deepest_joint, deepest_frame) = (-phi, j, f);
                }
                frame_deep |= phi < -DEEP_M;
            }
        }
        deep_frames += frame_deep as usize;
    }
    // Feet on the walks, jerk over everything.
    let rest: Vec<f64> = FEET.iter().map(|&j| (0..t).map(|f| at(f, j)[2]).fold(f64::INFINITY, f64::min)).collect();
    let (mut skate, mut dart, mut walk_frames, mut walk_path, mut walk_route) = (0.0, 0.0, 0usize, 0.0, 0.0);
    for (s, e) in steps.iter().zip(&out) {
        if s.verb != "walk" || s.frames[1] < s.frames[0] + 2 {
            continue;
        }
        let q = quality(&joints[s.frames[0] * nj..s.frames[1] * nj], nj, m.fps, &FEET, &rest, 0);
        let n = s.frames[1] - s.frames[0];
        (skate, dart, walk_frames) = (skate + q.skating_ratio * n as f64, dart + q.dart_skate * n as f64, walk_frames + n);
        walk_path += e.path_m.unwrap_or(0.0);
        walk_route += s.route_m.unwrap_or(0.0);
    }
    let w = walk_frames.max(1) as f64;
    let jerk = quality(joints, nj, m.fps, &FEET, &rest, 0).jerk;
    Ok(SceneEval {
        frames: t,
        seconds: t as f64 / m.fps,
        steps: out,
        per_verb,
        deepest_m,
        deepest_joint,
        deepest_frame,
        collision_frame_share: deep_frames as f64 / t.max(1) as f64,
        floor_penetration_max_m: floor,
        walk_skating_ratio: skate / w,
        walk_dart_skate_m_s: dart / w,
        jerk_m_s3: jerk,
        walk_path_m: walk_path,
        walk_route_m: walk_route,
    })
}

impl SceneEval {
    /// A short table: one line per step, the success per verb, the whole motion's figures.
    pub fn table(&self) -> String {
        let mut s = String::from("| step | verb | frames | error (m) | success |\n|---|---|---|---|---|\n");
        for (i, e) in self.steps.iter().enumerate() {
            let err = e.error_m.map_or("–".into(), |v| format!("{v:.3}"));
            let ok = match (e.success, e.seated_s) {
                (Some(ok), Some(sec)) => format!("{} ({sec:.1} s seated)", if ok { "yes" } else { "no" }),
                (Some(ok), None) => (if ok { "yes" } else { "no" }).to_string(),
                (None, _) => "–".into(),
            };
            s += &format!("| {i} (action {}) | {} | {}..{} | {err} | {ok} |\n", e.action, e.verb, e.frames[0], e.frames[1]);
        }
        s += "\n| verb | success | mean error (m) |\n|---|---|---|\n";
        for (v, t) in &self.per_verb {
            s += &format!("| {v} | {}/{} | {:.3} |\n", t.success, t.judged, t.mean_error_m);
        }
        s += &format!(
            "\n{} frames ({:.1} s); deepest joint {:.3} m (joint {} at frame {}); frames with a joint > 2 cm deep {:.1}%; \
             floor penetration {:.3} m; walks: skating ratio {:.3}, DART skate {:.3} m/s, path {:.2} m against A* {:.2} m; \
             jerk {:.0} m/s³\n",
            self.frames,
            self.seconds,
            self.deepest_m,
            self.deepest_joint,
            self.deepest_frame,
            100.0 * self.collision_frame_share,
            self.floor_penetration_max_m,
            self.walk_skating_ratio,
            self.walk_dart_skate_m_s,
            self.walk_path_m,
            self.walk_route_m,
            self.jerk_m_s3
        );
        s
    }
}
