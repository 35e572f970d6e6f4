//! The locomotion policy end to end: its rooms (procedural furnished rooms and corridors through the real
//! `navmap` pipeline), a training run with checkpoints and a curve (`aha train-policy`), and the evaluation of
//! walks on held-out rooms side by side with the optimisation controller (`aha evaluate-policy`).
//!
//! Rooms are named `furnished:SEED` ([`gs_core::procedural::furnished_room`]) and `corridor:SEED`
//! ([`fn@gs_core::procedural::corridor`]); training uses seeds below [`HELD_OUT_FIRST`], evaluation seeds from it.
//!
//! Outputs of a run in its folder: `checkpoint.safetensors` (every `checkpoint_every` iterations and at the end;
//! a run started again in the same folder with the same settings resumes from it), `curve.csv` (one row per
//! iteration, [`IterLog::HEADER`]) and `policy.safetensors` (at the end). Every file is written atomically.

use std::path::Path;
use std::time::Instant;

use navmap::{NavMap, NavParams, RouteOptions};
use rayon::prelude::*;

use crate::error::{MotionError, Result};
use crate::geometry::BodyFrame;
use crate::locomotion::{Env, EnvConfig, in_collision};
use crate::policy::{Policy, PolicyConfig};
use crate::ppo::{IterLog, PpoConfig, PpoState, curriculum, iterate};
use crate::prompts::PromptTable;
use crate::rollout::MotionModel;
use crate::scene::{Controller, PELVIS, SceneOptions, synthesise_with};
use crate::script::Script;

/// Layout seeds from here on are never trained on.
pub const HELD_OUT_FIRST: u64 = 5000;

/// A procedural room kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RoomKind {
    Furnished,
    Corridor,
}

/// A room by kind and seed.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct RoomSpec {
    pub kind: RoomKind,
    pub seed: u64,
}

impl RoomSpec {
    pub fn name(&self) -> String {
        match self.kind {
            RoomKind::Furnished => format!("furnished:{}", self.seed),
            RoomKind::Corridor => format!("corridor:{}", self.seed),
        }
    }

    /// The room's navmap, built from its Gaussians with the default navmap parameters and the generator's up axis
    /// (+z) given (the automatic up test took a long many-legged corridor for a standing object until 2026-12-22;
    /// it finds +z in every training and evaluation corridor now, but the given axis keeps the rooms the shipped
    /// policy was trained in).
    pub fn navmap(&self) -> Result<NavMap> {
        let cloud = match self.kind {
            RoomKind::Furnished => gs_core::procedural::furnished_room(self.seed).0,
            RoomKind::Corridor => gs_core::procedural::corridor(self.seed).0,
        };
        let params = NavParams { up: navmap::UpChoice::Axis(glam::DVec3::Z), ..NavParams::default() };
        navmap::build(&cloud, &params).map_err(|e| MotionError::Invalid(format!("room {}: {e}", self.name())))
    }
}

/// `count` rooms of alternating kinds (furnished, corridor, …) with seeds from `first`.
pub fn room_specs(first: u64, count: usize) -> Vec<RoomSpec> {
    (0..count)
        .map(|i| RoomSpec { kind: if i % 2 == 0 { RoomKind::Furnished } else { RoomKind::Corridor }, seed: first + (i / 2) as u64 })
        .collect()
}

/// The navmaps of `specs`, built in parallel.
pub fn build_rooms(specs: &[RoomSpec]) -> Result<Vec<NavMap>> {
    specs.par_iter().map(RoomSpec::navmap).collect()
}

/// A training run's settings.
#[derive(Clone, Debug, PartialEq)]
pub struct TrainOptions {
    pub ppo: PpoConfig,
    pub env: EnvConfig,
    /// The curriculum's farthest routes (metres), reached half-way through.
    pub far_m: f64,
    pub hidden: usize,
    /// Give the policy the walkability grid (side `env.ego.n`).
    pub grid: bool,
    pub checkpoint_every: usize,
    /// Also keep the policy of every this many iterations as `policy_iterNNNNN.safetensors` (0: never); not part of
    /// the run's description.
    pub snapshot_every: usize,
    pub rooms: Vec<RoomSpec>,
}

impl TrainOptions {
    /// The sizes of the policy for `model`.
    pub fn policy_config(&self, model: &MotionModel) -> PolicyConfig {
        PolicyConfig::for_model(model, self.hidden, if self.grid { self.env.ego.n } else { 0 })
    }

    /// Refuse settings a run cannot use: empty batches, no rooms, a route range that is not `0 < min < max ≤ far`.
    pub fn check(&self) -> Result<()> {
        let [lo, hi] = self.env.route_m;
        if !(lo > 0.0 && lo < hi && hi <= self.far_m) {
            return Err(MotionError::Invalid(format!("need 0 < route min < route max <= farthest, not {lo} / {hi} / {}", self.far_m)));
        }
        if self.env.agents == 0 || self.ppo.steps == 0 || self.ppo.iterations == 0 || self.rooms.is_empty() || self.hidden == 0 {
            return Err(MotionError::Invalid("agents, steps, iterations, rooms and the hidden width must be at least 1".into()));
        }
        Ok(())
    }

    /// A description of everything that shapes the run; a checkpoint resumes only a run with the same one.
    /// The iteration count is left out, so a finished run can be carried on for more iterations.
    pub fn describe(&self, pc: &PolicyConfig) -> String {
        let p = PpoConfig { iterations: 0, ..self.ppo };
        // (`checkpoint_every` and `snapshot_every` only say what is written.)
        let rooms: Vec<String> = self.rooms.iter().map(RoomSpec::name).collect();
        format!("{p:?} {:?} far {} {pc:?} rooms {}", self.env, self.far_m, rooms.join(","))
    }
}

fn write_atomic(path: &Path, text: &str) -> Result<()> {
    let tmp = path.with_extension("tmp");
    std::fs::write(&tmp, text).map_err(|e| MotionError::file(&tmp, e))?;
    std::fs::rename(&tmp, path).map_err(|e| MotionError::file(path, e))
}

/// Train (or resume) a policy for `model` in `rooms` (the navmaps of `opts.rooms`), writing into `out`;
/// `progress` sees every iteration's figures and whether a checkpoint was saved after it. With `stop_after`, at
/// most that many iterations run now and the run stops with a checkpoint (the schedules stay those of the whole
/// run, so going on later ends as one run straight through); `policy.safetensors` is written when the run is done.
#[allow(clippy::too_many_arguments)]
pub fn train(
    model: &MotionModel,
    seed: &[BodyFrame],
    text: &[f32],
    rooms: &[NavMap],
    opts: &TrainOptions,
    out: &Path,
    stop_after: Option<usize>,
    progress: &mut dyn FnMut(&IterLog, bool),
) -> Result<PpoState> {
    opts.check()?;
    std::fs::create_dir_all(out).map_err(|e| MotionError::file(out, e))?;
    let pc = opts.policy_config(model);
    let run = opts.describe(&pc);
    let ck = out.join("checkpoint.safetensors");
    let mut state = if ck.exists() {
        PpoState::load(&ck, &run)?
    } else {
        PpoState { policy: Policy::init(pc, opts.ppo.seed), adam: Default::default(), iteration: 0, log: Vec::new() }
    };
    let total = opts.ppo.iterations;
    let make_env = |it: usize, s: u64| Env::new(model, rooms, seed, text.to_vec(), curriculum(&opts.env, opts.far_m, it, total), s);
    let until = stop_after.map_or(total, |n| (state.iteration + n).min(total));
    while state.iteration < until {
        let log = iterate(&mut state, &opts.ppo, &make_env)?;
        let done = state.iteration == until;
        let rows: Vec<String> = std::iter::once(IterLog::HEADER.to_string()).chain(state.log.iter().map(IterLog::csv)).collect();
        write_atomic(&out.join("curve.csv"), &(rows.join("\n") + "\n"))?;
        let save = done || state.iteration.is_multiple_of(opts.checkpoint_every.max(1));
        if save {
            state.save(&ck, &run)?;
        }
        if opts.snapshot_every > 0 && state.iteration.is_multiple_of(opts.snapshot_every) {
            state.policy.write(&out.join(format!("policy_iter{:05}.safetensors", state.iteration)))?;
        }
        progress(&log, save);
    }
    if state.iteration == total {
        state.policy.write(&out.join("policy.safetensors"))?;
    }
    Ok(state)
}

/// One evaluated walk.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct WalkEval {
    pub room: String,
    pub seed: u64,
    pub controller: String,
    pub route_m: f64,
    /// Pelvis within [`EnvConfig::success_m`] of the goal at the end.
    pub success: bool,
    pub final_error_m: f64,
    /// Seconds of motion until the pelvis first came within the success distance (None: never).
    pub time_to_goal_s: Option<f64>,
    /// Share of frames with the pelvis over a blocked cell or a joint deeper than 2 cm (φ).
    pub collision_share: f64,
    pub skating_ratio: f64,
    pub seconds_of_motion: f64,
    pub frames: usize,
    /// Computation: seconds, and frames of motion per second.
    pub seconds: f64,
    pub frames_per_s: f64,
}

/// An evaluation walk: start, goal, start facing and the A* route's length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalWalk {
    pub from: [f64; 2],
    pub to: [f64; 2],
    pub facing: [f64; 2],
    pub route_m: f64,
}

/// The evaluation walk of `room` under `seed`: walkable points whose A* route is `route_m` long, a random start
/// facing (drawn with a generator keyed by the room index and seed).
pub fn eval_walk(map: &NavMap, room: usize, seed: u64, route_m: [f64; 2]) -> Result<EvalWalk> {
    let cells: Vec<usize> = (0..map.walkable.len()).filter(|&i| map.walkable[i] == 1).collect();
    if cells.is_empty() {
        return Err(MotionError::Invalid(format!("room {room} has no walkable cell")));
    }
    let mut rng = gs_core::linalg::SplitMix64::keyed(&[0xE7A1, room as u64, seed]);
    let s = &map.spec;
    for _ in 0..500 {
        let (a, b) = (cells[rng.below(cells.len())], cells[rng.below(cells.len())]);
        let (from, to) = (s.centre(a % s.width, a / s.width), s.centre(b % s.width, b / s.width));
        let Ok(r) = map.route(from, to, &RouteOptions::default()) else { continue };
        if r.length_m < route_m[0] || r.length_m > route_m[1] || r.waypoints.len() < 2 {
            continue;
        }
        let ang = rng.unit() * std::f64::consts::TAU;
        return Ok(EvalWalk { from, to, facing: [ang.cos(), ang.sin()], route_m: r.length_m });
    }
    Err(MotionError::Invalid(format!("room {room}: no start and goal {:.1}-{:.1} m apart by A* in 500 draws", route_m[0], route_m[1])))
}

/// Evaluate walks in `maps` (named by `names`) over `seeds`, with each controller; rows in room, seed,
/// controller order. Controllers are `Sync` references, so walks run in parallel.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_walks(
    model: &MotionModel,
    prompts: &PromptTable,
    seed_frames: &[BodyFrame],
    maps: &[NavMap],
    names: &[String],
    seeds: &[u64],
    route_m: [f64; 2],
    controllers: &[(String, Controller)],
) -> Result<Vec<WalkEval>> {
    let success_m = crate::locomotion::SUCCESS_M;
    let jobs: Vec<(usize, u64)> = (0..maps.len()).flat_map(|r| seeds.iter().map(move |&s| (r, s))).collect();
    // Walks run two at a time (rayon), each walk's own computation single-threaded in effect (batch 1), so its
    // seconds are its own.
    let per_job: Vec<Result<Vec<WalkEval>>> = jobs
        .par_iter()
        .map(|&(ri, seed)| {
            let map = &maps[ri];
            let EvalWalk { from, to, facing, route_m: len } = eval_walk(map, ri, seed, route_m)?;
            let text = format!(
                "[start]\nat = [{}, {}]\nfacing = [{}, {}]\n[[action]]\nwalk = [{}, {}]\n",
                from[0], from[1], facing[0], facing[1], to[0], to[1]
            );
            let plan = Script::parse(&text)?.plan(map, &RouteOptions::default())?;
            let mut rows = Vec::new();
            for (cname, c) in controllers {
                let o = SceneOptions { seed, ..SceneOptions::default() };
                let clock = Instant::now();
                let m = synthesise_with(model, prompts, seed_frames, &plan, map, &o, *c)?;
                let secs = clock.elapsed().as_secs_f64();
                let n = m.frames.len();
                let d = |f: &BodyFrame| (f.joints[PELVIS].x - to[0]).hypot(f.joints[PELVIS].y - to[1]);
                let first = m.frames.iter().position(|f| d(f) < success_m);
                let err = m.frames.last().map_or(f64::INFINITY, d);
                let collided = m.frames.iter().filter(|f| in_collision(map, &f.joints, crate::scene_eval::DEEP_M)).count();
                let ev = crate::scene_eval::evaluate(&m.to_motion(model.fps), map)?;
                rows.push(WalkEval {
                    room: names.get(ri).cloned().unwrap_or_else(|| format!("room {ri}")),
                    seed,
                    controller: cname.clone(),
                    route_m: len,
                    success: err < success_m,
                    final_error_m: err,
                    time_to_goal_s: first.map(|f| f as f64 / model.fps),
                    collision_share: collided as f64 / n.max(1) as f64,
                    skating_ratio: ev.walk_skating_ratio,
                    seconds_of_motion: n as f64 / model.fps,
                    frames: n,
                    seconds: secs,
                    frames_per_s: n as f64 / secs.max(1e-9),
                });
            }
            Ok(rows)
        })
        .collect();
    let mut rows = Vec::new();
    for r in per_job {
        rows.extend(r?);
    }
    Ok(rows)
}

/// What [`evaluate_policies`] compares: named policies, the optimisation controller or not, held-out rooms and
/// other named navmaps, seeds and the walks' A* route lengths.
pub struct Comparison<'a> {
    pub policies: &'a [(String, Policy)],
    pub optimise: bool,
    pub rooms: &'a [RoomSpec],
    pub navmaps: Vec<(String, NavMap)>,
    pub seeds: &'a [u64],
    pub route_m: [f64; 2],
}

/// Every walk of `c` with each controller ([`evaluate_walks`]), and the free walk's skating over seeds 0-2
/// ([`free_walk_skating`]).
pub fn evaluate_policies(model: &MotionModel, prompts: &PromptTable, seed: &[BodyFrame], c: Comparison) -> Result<(Vec<WalkEval>, f64)> {
    let [lo, hi] = c.route_m;
    if !(lo > 0.0 && lo < hi) {
        return Err(MotionError::Invalid(format!("need 0 < route min < route max, not {lo} / {hi}")));
    }
    let mut maps = build_rooms(c.rooms)?;
    let mut names: Vec<String> = c.rooms.iter().map(RoomSpec::name).collect();
    for (n, m) in c.navmaps {
        names.push(n);
        maps.push(m);
    }
    let mut controllers: Vec<(String, Controller)> = c.policies.iter().map(|(n, p)| (n.clone(), Controller::Policy(p))).collect();
    if c.optimise {
        controllers.push(("optimise".into(), Controller::Optimise));
    }
    let rows = evaluate_walks(model, prompts, seed, &maps, &names, c.seeds, c.route_m, &controllers)?;
    Ok((rows, free_walk_skating(model, prompts, seed, &[0, 1, 2])?))
}

/// Per controller: runs, success share, mean collision share, share of runs with at most 3 % collision frames,
/// mean skating ratio, mean time to goal of the successes, frames of motion per second of computation.
pub fn summary(rows: &[WalkEval]) -> String {
    let mut names: Vec<&str> = rows.iter().map(|r| r.controller.as_str()).collect();
    names.sort();
    names.dedup();
    let mut out = format!(
        "{:<16} {:>5} {:>8} {:>10} {:>11} {:>8} {:>11} {:>9}\n",
        "controller", "runs", "success", "collision", "runs ≤3 %", "skating", "to goal s", "frames/s"
    );
    for n in names {
        let r: Vec<&WalkEval> = rows.iter().filter(|r| r.controller == n).collect();
        let k = r.len().max(1) as f64;
        let wins: Vec<f64> = r.iter().filter_map(|r| r.time_to_goal_s).collect();
        let frames: usize = r.iter().map(|r| r.frames).sum();
        let secs: f64 = r.iter().map(|r| r.seconds).sum::<f64>();
        out += &format!(
            "{:<16} {:>5} {:>7.1}% {:>9.2}% {:>10.1}% {:>8.3} {:>11.2} {:>9.1}\n",
            n,
            r.len(),
            100.0 * r.iter().filter(|r| r.success).count() as f64 / k,
            100.0 * r.iter().map(|r| r.collision_share).sum::<f64>() / k,
            100.0 * r.iter().filter(|r| r.collision_share <= 0.03).count() as f64 / k,
            r.iter().map(|r| r.skating_ratio).sum::<f64>() / k,
            wins.iter().sum::<f64>() / wins.len().max(1) as f64,
            frames as f64 / secs.max(1e-9),
        );
    }
    out
}

/// The skating ratio of free walks (the model's `walk` label for 10 s from its standing seed, floor tracking on,
/// one per seed), measured as [`crate::scene_eval`] measures a script's walks (each foot's rest height its lowest
/// in the motion): the reference the policy's walks are held to (≤ 1.5x).
pub fn free_walk_skating(model: &MotionModel, prompts: &PromptTable, seed: &[BodyFrame], seeds: &[u64]) -> Result<f64> {
    let walk = prompts.embedding("walk")?;
    let primitives = (10.0 * model.fps / model.vae.cfg.future as f64).ceil() as usize;
    let mut sum = 0.0;
    for &s in seeds {
        let how = crate::rollout::GenerateOptions { seed: s, guidance: 5.0, sampler: crate::rollout::Sampler::Ddim, floor_tracking: true };
        let m = model.generate(&vec![walk.clone(); primitives], seed, &how)?;
        let joints = m.joints.as_deref().ok_or_else(|| MotionError::Invalid("the free walk has no joints".into()))?;
        let (t, nj) = (m.frame_count(), m.joint_count());
        let feet = crate::evaluate::FEET;
        let rest: Vec<f64> = feet.iter().map(|&j| (0..t).map(|f| joints[f * nj + j][2]).fold(f64::INFINITY, f64::min)).collect();
        sum += crate::quality::quality(joints, nj, model.fps, &feet, &rest, 0).skating_ratio;
    }
    Ok(sum / seeds.len().max(1) as f64)
}

/// An `aha evaluate-policy --also` policy's name in the table and the JSON: its file stem, or when that is taken
/// (`runs/nogrid/policy.safetensors` beside the shipped `policy`, or the `optimise` row) its folder and stem, then a
/// count; so no two rows share a name and their walks are never pooled.
pub fn comparison_name(p: &std::path::Path, taken: &[&str]) -> String {
    let stem = p.file_stem().map_or("other".into(), |s| s.to_string_lossy().into_owned());
    let folder = p.parent().and_then(|d| d.file_name()).map(|d| format!("{}/{stem}", d.to_string_lossy()));
    let free = |n: &str| n != "optimise" && !taken.contains(&n);
    std::iter::once(stem.clone()).chain(folder).chain((2..).map(|k| format!("{stem}#{k}"))).find(|n| free(n)).unwrap_or(stem)
}

#[cfg(test)]
mod naming_tests {
    use std::path::Path;

    #[test]
    fn compared_policies_never_share_a_name() {
        assert_eq!(super::comparison_name(Path::new("runs/nogrid/policy_iter00400.safetensors"), &["policy"]), "policy_iter00400");
        assert_eq!(super::comparison_name(Path::new("runs/nogrid/policy.safetensors"), &["policy"]), "nogrid/policy");
        assert_eq!(super::comparison_name(Path::new("runs/nogrid/policy.safetensors"), &["policy", "nogrid/policy"]), "policy#2");
        assert_eq!(super::comparison_name(Path::new("optimise.safetensors"), &["policy"]), "optimise#2");
    }
}
