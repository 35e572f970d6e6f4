//! The rollout of a plan, primitive by primitive ([`Synth`]): Adam on start noises with the prior, keeping the best
//! iterate; one primitive optimised from the best of a warm start and fresh draws; a snippet of chained primitives
//! optimised jointly ([`crate::snippet`]) with its first ones kept; and on those the walk along a route (or by the
//! policy), a transition to its tolerance, the turn, the seated stay and the hold. [`super::synthesise_with`]
//! drives it step by step.

use glam::DVec3;
use gs_core::linalg::SplitMix64;
use navmap::NavMap;

use super::loss::{Reach, closest_reach, collision, facing_term, length, point_at, posture, project, radii, reach_and_stop, snippet_loss};
use super::*;
use crate::diffusion::{Condition, normal};
use crate::error::{MotionError, Result};
use crate::geometry::BodyFrame;
use crate::grad::{PrimitiveGrad, world_joints, world_joints_backward};
use crate::prompts::PromptTable;
use crate::rollout::{FloorTracking, MotionModel, RolloutState};

/// One transition: the labels to use (the first the model has), those to settle with once the anchor is within
/// tolerance but still moving (empty: the same), the label its frames get, its target, the tolerance (horizontal,
/// vertical, metres) that ends it, at most `max` primitives, and the contacts it intends. A touch transition (a
/// reach) ends as soon as one frame is within tolerance and reports its closest frame; the others end within
/// tolerance and still, and report their last frame.
#[derive(Clone, Copy)]
pub(super) struct Transition<'a> {
    pub(super) names: &'a [&'a str],
    pub(super) settle: &'a [&'a str],
    pub(super) label: &'a str,
    pub(super) target: Target,
    pub(super) tol: [f64; 2],
    pub(super) max: usize,
    /// The seated pelvis goal while the pelvis is meant to rest on a seat, and the reaching wrist (whose hand touches) with its point.
    pub(super) seat: Option<[f64; 3]>,
    pub(super) hand: Option<(usize, [f64; 3])>,
}

/// Adam (β 0.9 / 0.999, ε 1e-8, step size [`SceneOptions::lr`]) on start noises of `d` values each, with the prior's
/// gradient `2λz/d` added ([`SceneOptions::w_prior`]); the moments of several noises side by side.
pub(super) struct Adam {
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
pub(super) struct Emit<'t> {
    text: &'t [f32],
    label: &'t str,
    seat: Option<[f64; 3]>,
    hand: Option<(usize, [f64; 3])>,
}

/// The contacts of each frame that are reached, not only meant: the pelvis within 10 cm horizontally and 8 cm
/// vertically of its seated goal, a hand ([`reach_point`]) within 5 cm of its reach point.
pub(super) fn contacts(
    frames: &[BodyFrame],
    seat_goal: &[Option<[f64; 3]>],
    hand_goal: &[Option<(usize, [f64; 3])>],
) -> (Vec<bool>, Vec<[bool; 2]>) {
    let seat = frames
        .iter()
        .zip(seat_goal)
        .map(|(f, g)| {
            let p = f.joints[PELVIS];
            g.is_some_and(|g| (p.x - g[0]).hypot(p.y - g[1]) <= 0.10 && (p.z - g[2]).abs() <= 0.08)
        })
        .collect();
    let hand = frames
        .iter()
        .zip(hand_goal)
        .map(|(f, h)| {
            let touch =
                |side: usize| h.is_some_and(|(j, g)| j == side && (reach_point(&f.joints, j) - DVec3::from_array(g)).length() <= 0.05);
            [touch(LEFT_WRIST), touch(RIGHT_WRIST)]
        })
        .collect();
    (seat, hand)
}

/// A walk's primitives for a route of `route_m` metres: one per 0.15 m and 12 more for the stop.
fn walk_budget(route_m: f64) -> usize {
    (route_m / 0.15).ceil() as usize + 12
}

/// Rolls a plan out.
pub(super) struct Synth<'a> {
    pub(super) model: &'a MotionModel,
    pub(super) grad: PrimitiveGrad<'a>,
    pub(super) prompts: &'a PromptTable,
    pub(super) map: &'a NavMap,
    pub(super) o: &'a SceneOptions,
    pub(super) state: RolloutState,
    pub(super) floor: FloorTracking,
    pub(super) rng: SplitMix64,
    /// The last primitive's optimised noise (the warm start of the next), and the optimised noises of a snippet's
    /// primitives not kept (the warm start of the next snippet's first ones).
    pub(super) warm: Vec<f32>,
    pub(super) warm_rest: Vec<Vec<f32>>,
    pub(super) labels: Vec<String>,
    /// Per frame, the contacts its primitive meant: the seated pelvis goal, the reaching wrist with its point.
    pub(super) seat_goal: Vec<Option<[f64; 3]>>,
    pub(super) hand_goal: Vec<Option<(usize, [f64; 3])>>,
    pub(super) standing_pelvis: f64,
    /// The placed seed's last pelvis: where the body is before the first primitive.
    pub(super) start_pelvis: DVec3,
    pub(super) controller: Controller<'a>,
    /// The plan's route options, for a walk planned again ([`RUNAWAY_M`]).
    pub(super) route_options: navmap::RouteOptions,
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

    /// Optimise one primitive's start noise against `loss` and append the primitive, labelled `label`, with the
    /// contacts it means (judged on the final frames, [`contacts`]).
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
        self.seat_goal.extend(std::iter::repeat_n(seat, added));
        self.hand_goal.extend(std::iter::repeat_n(hand, added));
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
    pub(super) fn pelvis(&self) -> DVec3 {
        self.state.frames.last().map_or(self.start_pelvis, |f| f.joints[PELVIS])
    }

    /// Stand where the pelvis is, at the standing height, within `slack` metres of here.
    pub(super) fn standing_still(&self, slack: f64) -> Target {
        let p = self.pelvis();
        let pelvis = Some(Posture::standing([p.x, p.y], slack, self.standing_pelvis + STANDING_SLACK_M));
        Target { joint: PELVIS, goal: [p.x, p.y, self.standing_pelvis], facing: None, pelvis, touch: false, seated: false }
    }

    fn pelvis_speed(&self) -> f64 {
        let n = self.state.frames.len();
        if n < 2 {
            return 0.0;
        }
        (self.state.frames[n - 1].joints[PELVIS] - self.state.frames[n - 2].joints[PELVIS]).truncate().length() * self.model.fps
    }

    pub(super) fn walk(&mut self, route: &[[f64; 2]]) -> Result<f64> {
        self.walk_with(route, true)
    }

    /// [`Synth::walk`], against the 2D clearance as well as φ (`clearance`), or against φ only (a step off the
    /// walkable cells, up to a seat's front).
    fn walk_with(&mut self, route: &[[f64; 2]], clearance: bool) -> Result<f64> {
        let nj = self.model.layout.joints;
        let mut route = route.to_vec();
        let mut total = length(&route);
        let goal = route.last().copied().unwrap_or([0.0, 0.0]);
        let walk = self.text(&["walk"])?;
        let idle = self.text(&["idle"])?;
        let mut budget = walk_budget(total);
        let most = 2 * budget;
        let (map, o) = (self.map, self.o);
        let policy = match self.controller {
            Controller::Policy(p) if clearance => Some(p),
            _ => None,
        };
        let mut waypoints = crate::locomotion::resample(&route, crate::locomotion::WAYPOINT_M);
        // A stop that ran away is walked again on a new route, once (see [`RUNAWAY_M`]).
        let mut rerouted = false;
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
            if near && clearance && !rerouted && (p.x - goal[0]).hypot(p.y - goal[1]) > RUNAWAY_M {
                let from = if map.is_walkable(p.x, p.y) { Some([p.x, p.y]) } else { map.nearest_walkable(p.x, p.y) };
                if let Some(r) = from.and_then(|f| map.route(f, goal, &self.route_options).ok()) {
                    rerouted = true;
                    route = r.waypoints;
                    total = length(&route);
                    waypoints = crate::locomotion::resample(&route, crate::locomotion::WAYPOINT_M);
                    (near, next, trail, takeover) = (false, 0, Vec::new(), 0);
                    budget = (used + walk_budget(total)).min(most);
                }
            }
            let s = project(&route, [p.x, p.y]);
            let on_route = point_at(&route, s);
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
            let target = if near { goal } else { point_at(&route, s + o.step_m) };
            let g = [target[0], target[1], 0.0];
            // Heading: toward the route 0.8 m ahead (turns start before the corner), while walking.
            let ahead = point_at(&route, s + 0.8);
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
    pub(super) fn transition(&mut self, tr: Transition) -> Result<f64> {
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
        let closest = |s: &Self| closest_reach(&s.state.frames[from..], j, touch_at);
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
    pub(super) fn step_in(&mut self, to: [f64; 2]) -> Result<()> {
        let p = self.pelvis();
        if (p.x - to[0]).hypot(p.y - to[1]) > self.o.goal_m {
            self.walk_with(&[[p.x, p.y], to], false)?;
        }
        Ok(())
    }

    /// Turn on the spot to face `facing` (within [`FACING_TOL_DEG`]), at most 6 primitives.
    pub(super) fn turn(&mut self, facing: [f64; 2]) -> Result<f64> {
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

    /// Stay seated for `seconds`: every primitive's pelvis within [`SEATED_HOLD_M`] on every frame (horizontally and
    /// in height) of where the sit left it, moved to within [`SEATED_ANCHOR_M`] of the seated `goal` when farther,
    /// at the seated height, facing `facing`, the band at [`SEATED_HOLD_WEIGHT`] times the posture weight, optimised
    /// with the transition budget. The free hold below, which pulls only the last frame toward where the pelvis was,
    /// let the `seated` primitives drift 0.3-0.9 m off the seat and stand up within 2-3 s (layouts 3000/3001 of the
    /// scene table); held about the seat point itself at the posture weight, the sitters slid back toward the
    /// backrest, 0.1-0.2 m behind the point, and stood up to get off it (see [`SEATED_ANCHOR_M`]).
    pub(super) fn hold_seated(&mut self, seconds: f64, goal: [f64; 3], facing: [f64; 2]) -> Result<f64> {
        let nj = self.model.layout.joints;
        let text = self.text(&["seated", "idle"])?;
        let f = self.model.vae.cfg.future as f64 / self.model.fps;
        let map = self.map;
        let p = self.pelvis();
        let (dx, dy) = (p.x - goal[0], p.y - goal[1]);
        let r = dx.hypot(dy);
        let k = if r > SEATED_ANCHOR_M { SEATED_ANCHOR_M / r } else { 1.0 };
        let at = [goal[0] + k * dx, goal[1] + k * dy, goal[2]];
        let pelvis = Some(Posture { at: [at[0], at[1]], slack: SEATED_HOLD_M, min_z: at[2] - SEATED_HOLD_M, max_z: at[2] + SEATED_HOLD_M });
        let target = Target { joint: PELVIS, goal: at, facing: Some(facing), pelvis, touch: false, seated: true };
        let held = SceneOptions { w_posture: SEATED_HOLD_WEIGHT * self.o.w_posture, ..self.o.clone() };
        let n = (seconds / f).ceil().max(1.0) as usize;
        for _ in 0..n {
            let loss = |x: &[f32]| transition_loss(x, nj, &target, map, &held);
            let emit = Emit { text: &text, label: "stay seated", seat: Some(goal), hand: None };
            self.primitive(held.transition_iterations, &loss, emit)?;
        }
        Ok((self.pelvis() - DVec3::from_array(goal)).length())
    }

    /// Hold the current posture for `seconds` with the pelvis where it is.
    pub(super) fn hold(&mut self, names: &[&str], label: &str, seconds: f64) -> Result<f64> {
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
