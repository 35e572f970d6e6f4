//! The locomotion environment the policy is trained and evaluated in: batches of agents, each a rollout of the
//! frozen motion model in a navmap built by the real `navmap` code from a procedural scene, walking an A* route
//! waypoint by waypoint. One step = one primitive for every agent at once ([`MotionModel::step_many`]): the action
//! is the DDIM start noise (η = 0, the model's guidance), as in DART's `env_reach_location_mld.py`
//! (`dart_motion.md` §2.1).
//!
//! Goals: a start and a goal on walkable cells of one component whose A* route length is within the curriculum's
//! range; the route is resampled every [`EnvConfig::waypoint_m`] and the waypoint moves on when the pelvis comes
//! within [`EnvConfig::pass_m`] of it (on any frame of the primitive, as DART's success test), the last one within
//! [`EnvConfig::success_m`], which ends the episode as a success (a body that misses an intermediate waypoint by
//! more than a step hardly turns back: with 0.3 m for every waypoint as DART has, the first 50 iterations kept a
//! negative mean progress while their success rose to 31 %), otherwise it is truncated after [`EnvConfig::primitives`] steps. The start
//! facing is the route's first direction turned by up to ±[`EnvConfig::start_turn_deg`].
//!
//! Rewards per step, with F future frames, pelvis p, feet = joints 10/11, heights above the seed's standing
//! contact height (weights [`RewardWeights`]: DART's, except foot–floor 10 and skating 20 where DART has 100 and
//! 100, and collision 2, which DART lacks. With DART's weights this model's feet, ~9 mm off the floor on average
//! where DART's are on it, made the foot–floor term −0.6 to −0.9 per step against +0.06 to +0.12 of progress, and
//! 50 PPO iterations learnt to keep the feet down while the waypoint success fell from 12 % to 8 %):
//! - progress `d(p_old, w) − d(p_new, w)` to the waypoint `w` current before the step;
//! - success 1 for each waypoint reached;
//! - collision −(the share of frames in collision: the pelvis over a blocked cell of the 2D map, or any joint
//!   with φ < 0) — DART's env has no obstacles; the weight is ours;
//! - foot–floor `−mean_t max(|min_feet z_t| − 0.03, 0)`;
//! - skating `−mean_{t,foot} ‖f_t − f_{t−1}‖ · (2 − 2^{clamp(max(h_{t−1}, h_t)/0.03, 0, 1)})`;
//! - facing `(m̂·ĝ + 1)/2` (m̂ the pelvis's horizontal motion direction, ĝ the old direction to the waypoint; per
//!   agent, without DART's `[0]` broadcast);
//! - rotation `mean_t (x̂_t·x̂_{t−1}) − 1`, x̂ the unit horizontal right-hip − left-hip direction.

use glam::{DMat3, DVec3};
use gs_core::linalg::SplitMix64;
use navmap::ego::EgoSpec;
use navmap::{NavMap, RouteOptions};

use crate::error::{MotionError, Result};
use crate::geometry::{BodyFrame, features_from_frames};
use crate::policy::{GOAL_ANGLE_CLIP_DEG, GOAL_DIST_CLIP_M, Input, PolicyConfig};
use crate::rollout::{FloorTracking, MotionModel, RolloutState};
use crate::scene::{LEFT_HIP, PELVIS, RIGHT_HIP, facing_of, place_seed};

/// The SMPL foot joints.
pub const FEET: [usize; 2] = [10, 11];
/// Frames kept per agent (floor tracking looks back one second).
const KEEP_FRAMES: usize = 48;

/// Reward weights.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RewardWeights {
    pub progress: f64,
    pub success: f64,
    pub collision: f64,
    pub foot_floor: f64,
    pub skate: f64,
    pub facing: f64,
    pub rotation: f64,
}

/// The reward terms, in the order of [`StepResult::terms`] and [`RewardWeights::as_array`].
pub const TERMS: [&str; 7] = ["progress", "success", "collision", "foot_floor", "skate", "facing", "rotation"];

impl RewardWeights {
    pub fn as_array(&self) -> [f64; 7] {
        [self.progress, self.success, self.collision, self.foot_floor, self.skate, self.facing, self.rotation]
    }
}

impl Default for RewardWeights {
    fn default() -> Self {
        RewardWeights { progress: 1.0, success: 1.0, collision: 2.0, foot_floor: 10.0, skate: 20.0, facing: 0.1, rotation: 10.0 }
    }
}

/// Waypoint spacing along a route, the radius an intermediate waypoint is passed within and the one the last is
/// reached within (metres): the environment's defaults and what the scene controller deploys a policy with.
pub const WAYPOINT_M: f64 = 1.0;
pub const PASS_M: f64 = 0.6;
pub const SUCCESS_M: f64 = 0.3;

/// How episodes are drawn.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EnvConfig {
    pub agents: usize,
    /// Steps (primitives) before an episode is truncated.
    pub primitives: usize,
    pub success_m: f64,
    /// An intermediate waypoint is passed this close (metres).
    pub pass_m: f64,
    pub waypoint_m: f64,
    /// A* route length range of the goals drawn (metres).
    pub route_m: [f64; 2],
    /// The start facing is the route's first direction turned by up to this many degrees either way.
    pub start_turn_deg: f64,
    pub ego: EgoSpec,
    pub guidance: f32,
    pub weights: RewardWeights,
}

impl Default for EnvConfig {
    fn default() -> Self {
        EnvConfig {
            agents: 64,
            primitives: 32,
            success_m: SUCCESS_M,
            pass_m: PASS_M,
            waypoint_m: WAYPOINT_M,
            route_m: [1.0, 4.0],
            start_turn_deg: 60.0,
            ego: EgoSpec::default(),
            guidance: 5.0,
            weights: RewardWeights::default(),
        }
    }
}

/// One agent: its rollout, its room, its route.
#[derive(Clone, Debug)]
pub struct Agent {
    pub room: usize,
    pub state: RolloutState,
    pub waypoints: Vec<[f64; 2]>,
    pub next: usize,
    pub route_m: f64,
    pub steps: usize,
    /// Frames of this episode with a body point in collision, and frames in all.
    pub collided_frames: usize,
    pub frames: usize,
}

/// What one step returned, per agent.
#[derive(Clone, Debug, Default)]
pub struct StepResult {
    pub reward: Vec<f64>,
    /// The episode ended (success or truncation); the agent has been reset.
    pub done: Vec<bool>,
    /// The episode ended by reaching its last waypoint.
    pub success: Vec<bool>,
    /// Per-term reward sums over the agents (progress, success, collision, foot-floor, skate, facing, rotation),
    /// unweighted.
    pub terms: [f64; 7],
    /// Finished episodes: (success, route length, steps, collided frame share).
    pub finished: Vec<(bool, f64, usize, f64)>,
}

/// Agents in rooms.
pub struct Env<'a> {
    pub model: &'a MotionModel,
    pub rooms: &'a [NavMap],
    pub cfg: EnvConfig,
    pub text: Vec<f32>,
    seed: Vec<BodyFrame>,
    floor: FloorTracking,
    /// Walkable cells of each room (indices), to draw starts and goals from.
    cells: Vec<Vec<usize>>,
    pub agents: Vec<Agent>,
    rng: SplitMix64,
}

fn unit(v: [f64; 2]) -> [f64; 2] {
    let n = v[0].hypot(v[1]);
    if n > 1e-9 { [v[0] / n, v[1] / n] } else { [0.0, 0.0] }
}

/// `route` resampled every `step` metres from its start; the last point is always the route's end.
pub fn resample(route: &[[f64; 2]], step: f64) -> Vec<[f64; 2]> {
    let mut out = Vec::new();
    let mut carry = step;
    for w in route.windows(2) {
        let (a, b) = (w[0], w[1]);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let mut s = carry;
        while s < len {
            out.push([a[0] + (b[0] - a[0]) * s / len, a[1] + (b[1] - a[1]) * s / len]);
            s += step;
        }
        carry = s - len;
    }
    if let Some(&end) = route.last() {
        if out.last().is_some_and(|l| (l[0] - end[0]).hypot(l[1] - end[1]) < 0.5 * step) {
            out.pop();
        }
        out.push(end);
    }
    out
}

/// A body frame in collision: the pelvis over a blocked cell, or any joint deeper than `depth` in φ.
pub fn in_collision(map: &NavMap, joints: &[DVec3], depth: f64) -> bool {
    let p = joints[PELVIS];
    if map.sdf(p.x, p.y).0 < 0.0 {
        return true;
    }
    joints.iter().any(|j| map.phi([j.x, j.y, j.z]).is_some_and(|(d, _)| d < -depth))
}

impl<'a> Env<'a> {
    /// Agents over `rooms` from the model's standing `seed` frames, walking with `text`; seeded.
    pub fn new(
        model: &'a MotionModel,
        rooms: &'a [NavMap],
        seed: &[BodyFrame],
        text: Vec<f32>,
        cfg: EnvConfig,
        rng_seed: u64,
    ) -> Result<Self> {
        if rooms.is_empty() {
            return Err(MotionError::Invalid("the environment needs at least one room".into()));
        }
        if seed.len() < 2 {
            return Err(MotionError::Shape("the seed needs at least 2 frames".into()));
        }
        let cells: Vec<Vec<usize>> = rooms.iter().map(|m| (0..m.walkable.len()).filter(|&i| m.walkable[i] == 1).collect()).collect();
        if let Some(i) = cells.iter().position(Vec::is_empty) {
            return Err(MotionError::Invalid(format!("room {i} has no walkable cell")));
        }
        let mut env = Env {
            model,
            rooms,
            cfg,
            text,
            seed: seed.to_vec(),
            floor: FloorTracking::for_seed(seed, model.fps),
            cells,
            agents: Vec::new(),
            rng: SplitMix64::new(rng_seed),
        };
        for _ in 0..cfg.agents {
            let a = env.draw()?;
            env.agents.push(a);
        }
        Ok(env)
    }

    /// A new episode: a room, a start and a goal with a route in range, the seed placed at the start.
    fn draw(&mut self) -> Result<Agent> {
        for _ in 0..200 {
            let room = self.rng.below(self.rooms.len());
            let map = &self.rooms[room];
            let cells = &self.cells[room];
            let (a, b) = (cells[self.rng.below(cells.len())], cells[self.rng.below(cells.len())]);
            let s = &map.spec;
            let (from, to) = (s.centre(a % s.width, a / s.width), s.centre(b % s.width, b / s.width));
            let straight = (to[0] - from[0]).hypot(to[1] - from[1]);
            if straight > self.cfg.route_m[1] || straight < self.cfg.route_m[0] * 0.5 {
                continue;
            }
            let Ok(route) = map.route(from, to, &RouteOptions::default()) else { continue };
            if route.length_m < self.cfg.route_m[0] || route.length_m > self.cfg.route_m[1] || route.waypoints.len() < 2 {
                continue;
            }
            let waypoints = resample(&route.waypoints, self.cfg.waypoint_m);
            let first = unit([waypoints[0][0] - from[0], waypoints[0][1] - from[1]]);
            let turn = (2.0 * self.rng.unit() - 1.0) * self.cfg.start_turn_deg.to_radians();
            let (sin, cos) = turn.sin_cos();
            let facing = [cos * first[0] - sin * first[1], sin * first[0] + cos * first[1]];
            let placed = place_seed(&self.seed, from, facing, self.model.pelvis_delta);
            let (history, start) = features_from_frames(&placed, self.model.layout, self.model.pelvis_delta)?;
            let mut state = self.model.start_state(&history, start)?;
            state.frames = placed[placed.len() - self.model.vae.cfg.history..].to_vec();
            return Ok(Agent { room, state, waypoints, next: 0, route_m: route.length_m, steps: 0, collided_frames: 0, frames: 0 });
        }
        Err(MotionError::Invalid(format!(
            "no start and goal with an A* route of {:.1}-{:.1} m found in 200 draws over {} rooms",
            self.cfg.route_m[0],
            self.cfg.route_m[1],
            self.rooms.len()
        )))
    }

    /// The observation rows of every agent for a policy of `pc`'s sizes (`agents × pc.obs_dim()`).
    pub fn observe(&self, pc: &PolicyConfig) -> Vec<f32> {
        let dim = pc.obs_dim();
        let mut out = vec![0.0f32; self.agents.len() * dim];
        for (a, row) in self.agents.iter().zip(out.chunks_exact_mut(dim)) {
            let w = a.waypoints[a.next.min(a.waypoints.len() - 1)];
            let ob = Observer { pc, model: self.model, map: &self.rooms[a.room], text: &self.text, ego: self.cfg.ego };
            ob.fill(row, &a.state, w);
        }
        out
    }

    /// One primitive for every agent from its start noise; rewards, episode ends (and resets).
    pub fn step(&mut self, actions: &[Vec<f32>]) -> Result<StepResult> {
        if actions.len() != self.agents.len() {
            return Err(MotionError::Shape(format!("{} actions for {} agents", actions.len(), self.agents.len())));
        }
        let before: Vec<(DVec3, Vec<DVec3>)> = self
            .agents
            .iter()
            .map(|a| a.state.frames.last().map_or((DVec3::ZERO, Vec::new()), |f| (f.joints[PELVIS], f.joints.clone())))
            .collect();
        let mut states: Vec<RolloutState> = self.agents.iter_mut().map(|a| std::mem::replace(&mut a.state, empty_state())).collect();
        let texts: Vec<&[f32]> = vec![&self.text[..]; states.len()];
        self.model.step_many(&mut states, &texts, actions, self.cfg.guidance, Some(&self.floor));
        let f = self.model.vae.cfg.future;
        let contact = self.floor.contact_height;
        let wt = self.cfg.weights;
        let mut res = StepResult {
            reward: vec![0.0; states.len()],
            done: vec![false; states.len()],
            success: vec![false; states.len()],
            ..Default::default()
        };
        for (i, mut state) in states.into_iter().enumerate() {
            let n = state.frames.len();
            if n > KEEP_FRAMES {
                state.frames.drain(..n - KEEP_FRAMES);
            }
            let a = &mut self.agents[i];
            a.state = state;
            let map = &self.rooms[a.room];
            let frames = &a.state.frames[a.state.frames.len() - f..];
            let (p_old, j_old) = (&before[i].0, &before[i].1);
            let w = a.waypoints[a.next];
            let d = |p: DVec3| (p.x - w[0]).hypot(p.y - w[1]);
            let p_new = frames[f - 1].joints[PELVIS];
            let progress = d(*p_old) - d(p_new);
            let radius = if a.next + 1 == a.waypoints.len() { self.cfg.success_m } else { self.cfg.pass_m };
            let reached = frames.iter().any(|fr| d(fr.joints[PELVIS]) < radius);
            let collided = frames.iter().filter(|fr| in_collision(map, &fr.joints, 0.0)).count();
            let mut foot_floor = 0.0;
            let mut skate = 0.0;
            let mut rotation = 0.0;
            let mut prev: &[DVec3] = j_old;
            for fr in frames {
                let low = FEET.iter().map(|&k| fr.joints[k].z - contact).fold(f64::INFINITY, f64::min);
                foot_floor += (low.abs() - 0.03).max(0.0);
                if prev.len() > RIGHT_HIP {
                    for &k in &FEET {
                        let h = (prev[k].z - contact).max(fr.joints[k].z - contact);
                        skate += (fr.joints[k] - prev[k]).length() * (2.0 - 2f64.powf((h / 0.03).clamp(0.0, 1.0)));
                    }
                    let x = |j: &[DVec3]| unit([j[RIGHT_HIP].x - j[LEFT_HIP].x, j[RIGHT_HIP].y - j[LEFT_HIP].y]);
                    let (x0, x1) = (x(prev), x(&fr.joints));
                    rotation += x0[0] * x1[0] + x0[1] * x1[1] - 1.0;
                }
                prev = &fr.joints;
            }
            let (foot_floor, skate, rotation) = (-foot_floor / f as f64, -skate / (2 * f) as f64, rotation / f as f64);
            let m = unit([p_new.x - p_old.x, p_new.y - p_old.y]);
            let gdir = unit([w[0] - p_old.x, w[1] - p_old.y]);
            let facing = (m[0] * gdir[0] + m[1] * gdir[1] + 1.0) / 2.0;
            let success = if reached { 1.0 } else { 0.0 };
            let collision = -(collided as f64) / f as f64;
            let terms = [progress, success, collision, foot_floor, skate, facing, rotation];
            let weights = wt.as_array();
            res.reward[i] = terms.iter().zip(&weights).map(|(t, w)| t * w).sum();
            for (s, t) in res.terms.iter_mut().zip(&terms) {
                *s += t;
            }
            a.steps += 1;
            a.collided_frames += collided;
            a.frames += f;
            if reached {
                a.next += 1;
            }
            let won = a.next >= a.waypoints.len();
            if won || a.steps >= self.cfg.primitives {
                res.done[i] = true;
                res.success[i] = won;
                res.finished.push((won, a.route_m, a.steps, a.collided_frames as f64 / a.frames.max(1) as f64));
            }
        }
        for i in 0..self.agents.len() {
            if res.done[i] {
                self.agents[i] = self.draw()?;
            }
        }
        Ok(res)
    }
}

fn empty_state() -> RolloutState {
    RolloutState {
        history: Vec::new(),
        placement: crate::geometry::Placement { rotation: DMat3::IDENTITY, translation: DVec3::ZERO, pelvis_delta: DVec3::ZERO },
        frames: Vec::new(),
    }
}

/// Builds observation rows: the policy's sizes, the model, the agent's map and text, the grid's extent.
pub struct Observer<'a> {
    pub pc: &'a PolicyConfig,
    pub model: &'a MotionModel,
    pub map: &'a NavMap,
    pub text: &'a [f32],
    pub ego: EgoSpec,
}

impl Observer<'_> {
    /// Fill one observation row (see [`crate::policy`] for its layout) for a rollout at `state` heading for
    /// `waypoint`. A state without frames leaves the row zero.
    pub fn fill(&self, row: &mut [f32], state: &RolloutState, waypoint: [f64; 2]) {
        let pc = self.pc;
        let Some(last) = state.frames.last().map(|f| &f.joints[..]).filter(|j| j.len() > RIGHT_HIP) else { return };
        let p = last[PELVIS];
        let f = facing_of(last);
        row[pc.range(Input::Goal)].copy_from_slice(&goal_features(&state.placement.rotation, [p.x, p.y], f, waypoint));
        let tr = pc.range(Input::Text);
        let tl = tr.len().min(self.text.len());
        row[tr.start..tr.start + tl].copy_from_slice(&self.text[..tl]);
        for (o, v) in row[pc.range(Input::Motion)].iter_mut().zip(&state.history) {
            *o = *v as f32;
        }
        let h = self.model.vae.cfg.history;
        let first = &state.frames[state.frames.len().saturating_sub(h)];
        row[pc.range(Input::Scene).start] = -first.joints[PELVIS].z as f32;
        let n = pc.grid;
        if n > 0 {
            let ego = EgoSpec { n, ..self.ego };
            let mut grid = vec![0u8; n * n];
            self.map.egocentric_into([p.x, p.y], f[1].atan2(f[0]), &ego, &mut grid);
            for (o, c) in row[pc.range(Input::Grid)].iter_mut().zip(&grid) {
                *o = if *c == 1 { 1.0 } else { -1.0 };
            }
        }
    }
}

/// The goal features of DART's policy: the unit horizontal direction from `pelvis` to `goal`, clipped to
/// ±[`GOAL_ANGLE_CLIP_DEG`] around `facing`, turned into the canonical frame (`rotation` maps canonical to world),
/// and the distance clipped to [`GOAL_DIST_CLIP_M`].
pub fn goal_features(rotation: &DMat3, pelvis: [f64; 2], facing: [f64; 2], goal: [f64; 2]) -> [f32; 4] {
    let (dx, dy) = (goal[0] - pelvis[0], goal[1] - pelvis[1]);
    let dist = dx.hypot(dy);
    let fa = facing[1].atan2(facing[0]);
    let mut rel = dy.atan2(dx) - fa;
    rel = (rel + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU) - std::f64::consts::PI;
    let clip = GOAL_ANGLE_CLIP_DEG.to_radians();
    let ang = fa + rel.clamp(-clip, clip);
    let world = DVec3::new(ang.cos(), ang.sin(), 0.0);
    let c = rotation.transpose() * world;
    [c.x as f32, c.y as f32, c.z as f32, dist.min(GOAL_DIST_CLIP_M) as f32]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn resampling_keeps_the_end_and_spacing() {
        let r = resample(&[[0.0, 0.0], [2.5, 0.0], [2.5, 1.0]], 1.0);
        assert_eq!(r.len(), 4);
        assert!((r[0][0] - 1.0).abs() < 1e-12 && (r[1][0] - 2.0).abs() < 1e-12);
        assert!((r[2][1] - 0.5).abs() < 1e-12);
        assert_eq!(r[3], [2.5, 1.0]);
    }

    #[test]
    fn goal_direction_is_clipped_around_the_facing() {
        // Facing +x, canonical = world: a goal straight behind is clipped to 60° left/right, the distance to 5 m.
        let g = goal_features(&DMat3::IDENTITY, [0.0, 0.0], [1.0, 0.0], [-9.0, 0.1]);
        assert!((g[0] - 0.5).abs() < 1e-6 && (g[1].abs() - 0.75f32.sqrt()).abs() < 1e-6, "{g:?}");
        assert_eq!(g[3], 5.0);
        let g = goal_features(&DMat3::from_rotation_z(0.5), [0.0, 0.0], [1.0, 0.0], [1.0, 0.0]);
        assert!((g[0] - 0.5f32.cos()).abs() < 1e-6 && (g[1] + 0.5f32.sin()).abs() < 1e-6, "{g:?}");
    }
}
