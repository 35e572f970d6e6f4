//! The locomotion policy (issue 19) with the shipped default model in procedural rooms built by the navmap
//! pipeline: PPO runs that are deterministic and resume exactly, the environment's rewards and collision test on
//! known geometry, the policy driving a script's walk through the scene controller, and shape errors.

use motion_latent::locomotion::{Env, EnvConfig, in_collision};
use motion_latent::policy::{Policy, PolicyConfig};
use motion_latent::policy_train::{RoomKind, RoomSpec, TrainOptions, build_rooms, train};
use motion_latent::ppo::PpoConfig;
use motion_latent::prompts::PromptTable;
use motion_latent::rollout::{MotionModel, read_seed};
use motion_latent::scene::{Controller, PELVIS, SceneOptions, synthesise_with};
use motion_latent::script::Script;
use motion_latent::store::ModelFiles;

struct Fixture {
    model: MotionModel,
    prompts: PromptTable,
    seed: Vec<motion_latent::geometry::BodyFrame>,
}

fn fixture() -> Fixture {
    let dir = motion_latent::default_model::dir().unwrap();
    Fixture {
        model: ModelFiles::read(&dir).unwrap().build().unwrap(),
        prompts: PromptTable::read(&dir.join("labels.json")).unwrap(),
        seed: read_seed(&dir.join("seed.npz")).unwrap(),
    }
}

fn tiny_options(rooms: Vec<RoomSpec>, iterations: usize) -> TrainOptions {
    TrainOptions {
        ppo: PpoConfig { iterations, steps: 3, minibatch: 4, epochs: 2, seed: 7, ..PpoConfig::default() },
        env: EnvConfig { agents: 3, primitives: 3, ..EnvConfig::default() },
        far_m: 6.0,
        hidden: 16,
        grid: true,
        checkpoint_every: 1,
        snapshot_every: 0,
        rooms,
    }
}

/// A run of 3 iterations straight through, and the same run stopped after 1 and resumed by the same call: the same
/// weights and Adam moments, bit for bit; and the learning changed the weights.
#[test]
fn ppo_is_deterministic_and_resumes_exactly() {
    let f = fixture();
    let specs = vec![RoomSpec { kind: RoomKind::Furnished, seed: 1000 }, RoomSpec { kind: RoomKind::Corridor, seed: 1000 }];
    let rooms = build_rooms(&specs).unwrap();
    let text = f.prompts.embedding("walk").unwrap();
    let opts = tiny_options(specs, 3);
    let tmp = std::env::temp_dir().join(format!("aha-ppo-{}", std::process::id()));
    let (a, b) = (tmp.join("straight"), tmp.join("resumed"));
    let _ = std::fs::remove_dir_all(&tmp);
    let straight = train(&f.model, &f.seed, &text, &rooms, &opts, &a, None, &mut |_, _| {}).unwrap();
    let first = train(&f.model, &f.seed, &text, &rooms, &opts, &b, Some(1), &mut |_, _| {}).unwrap();
    assert_eq!(first.iteration, 1);
    assert!(!b.join("policy.safetensors").exists(), "a stopped run writes no final policy");
    let resumed = train(&f.model, &f.seed, &text, &rooms, &opts, &b, None, &mut |_, _| {}).unwrap();
    assert_eq!(resumed.iteration, 3);
    assert_eq!(straight.policy.weights, resumed.policy.weights);
    assert_eq!(straight.adam, resumed.adam);
    let fresh = Policy::init(opts.policy_config(&f.model), opts.ppo.seed);
    assert_ne!(fresh.weights, straight.policy.weights);
    // The written policy reads back as the run's, and the curve has one row per iteration.
    let back = Policy::read(&a.join("policy.safetensors"), 2).unwrap();
    assert_eq!(back.weights, straight.policy.weights);
    let curve = std::fs::read_to_string(a.join("curve.csv")).unwrap();
    assert_eq!(curve.lines().count(), 4, "{curve}");
    // Another run's checkpoint is refused, naming it.
    let other = TrainOptions { hidden: 8, ..opts.clone() };
    let e = train(&f.model, &f.seed, &text, &rooms, &other, &b, None, &mut |_, _| {}).unwrap_err().to_string();
    assert!(e.contains("checkpoint.safetensors") && e.contains("another run"), "{e}");
    let _ = std::fs::remove_dir_all(&tmp);
}

/// Rewards on the real rooms: walking toward the waypoint is progress; a body put over a table is in collision.
#[test]
fn environment_rewards_progress_and_finds_collisions() {
    let f = fixture();
    let specs = vec![RoomSpec { kind: RoomKind::Furnished, seed: 1001 }];
    let rooms = build_rooms(&specs).unwrap();
    let text = f.prompts.embedding("walk").unwrap();
    let pc = PolicyConfig { history: 2, nfeats: 276, text_dim: 7, action: 64, hidden: 16, grid: 16 };
    let cfg = EnvConfig { agents: 4, start_turn_deg: 0.0, ..EnvConfig::default() };
    let mut env = Env::new(&f.model, &rooms, &f.seed, text, cfg, 3).unwrap();
    let obs = env.observe(&pc);
    assert_eq!(obs.len(), 4 * pc.obs_dim());
    assert!(obs.iter().all(|v| v.is_finite()));
    // Grid cells are ±1 and the goal direction a unit vector.
    let dim = pc.obs_dim();
    for row in obs.chunks_exact(dim) {
        let g = &row[pc.range(motion_latent::policy::Input::Goal)];
        assert!(((g[0] * g[0] + g[1] * g[1] + g[2] * g[2]).sqrt() - 1.0).abs() < 1e-4, "{g:?}");
        assert!(row[pc.range(motion_latent::policy::Input::Grid)].iter().all(|v| *v == 1.0 || *v == -1.0));
    }
    // Facing the first waypoint, zero noise walks toward it: positive progress over the first steps.
    let (mut progress, mut steps) = (0.0, 0);
    for _ in 0..4 {
        let r = env.step(&vec![vec![0.0; 64]; 4]).unwrap();
        progress += r.terms[0];
        steps += 4;
    }
    assert!(progress / steps as f64 > 0.02, "mean progress {:.3} m per step", progress / steps as f64);
    // A table top's footprint is blocked: a body standing there is in collision; at the start it is not.
    let (cloud, truth) = gs_core::procedural::furnished_room(1001);
    drop(cloud);
    let map = &rooms[0];
    let t = &truth.surfaces[0];
    let c = map.scene_to_nav.apply_point(glam::DVec3::new(0.5 * (t.top[0] + t.top[1]), 0.5 * (t.top[2] + t.top[3]), 0.0));
    let standing = &f.seed[0];
    let shift = glam::DVec3::new(c.x, c.y, 0.0) - glam::DVec3::new(standing.joints[PELVIS].x, standing.joints[PELVIS].y, 0.0);
    let moved: Vec<glam::DVec3> = standing.joints.iter().map(|j| *j + shift).collect();
    assert!(in_collision(map, &moved, 0.02));
    let a = &env.agents[0];
    assert!(!in_collision(&rooms[a.room], &a.state.frames.last().unwrap().joints, 0.02));
}

/// A fresh policy drives a script's walk through the scene controller (labels `walk`, then the optimiser's stop);
/// the same plan twice gives the same frames; a policy for another model is refused before any primitive.
#[test]
fn policy_drives_the_scene_controller() {
    let f = fixture();
    let specs = vec![RoomSpec { kind: RoomKind::Corridor, seed: 1002 }];
    let rooms = build_rooms(&specs).unwrap();
    let map = &rooms[0];
    let walk = motion_latent::policy_train::eval_walk(map, 0, 0, [2.0, 4.0]).unwrap();
    let (from, to) = (walk.from, walk.to);
    let text = format!("[start]\nat = [{}, {}]\n[[action]]\nwalk = [{}, {}]\n", from[0], from[1], to[0], to[1]);
    let plan = Script::parse(&text).unwrap().plan(map, &navmap::RouteOptions::default()).unwrap();
    let pc = PolicyConfig { history: 2, nfeats: 276, text_dim: 7, action: 64, hidden: 16, grid: 16 };
    let p = Policy::init(pc, 1);
    let o = SceneOptions::default();
    let m = synthesise_with(&f.model, &f.prompts, &f.seed, &plan, map, &o, Controller::Policy(&p)).unwrap();
    assert!(m.labels.iter().filter(|l| *l == "walk").count() >= 16, "{:?}", m.labels);
    let again = synthesise_with(&f.model, &f.prompts, &f.seed, &plan, map, &o, Controller::Policy(&p)).unwrap();
    assert_eq!(m.frames.len(), again.frames.len());
    assert!(m.frames.iter().zip(&again.frames).all(|(a, b)| a.joints == b.joints));
    let wrong = Policy::init(PolicyConfig { action: 32, ..pc }, 1);
    let e = synthesise_with(&f.model, &f.prompts, &f.seed, &plan, map, &o, Controller::Policy(&wrong)).err().unwrap().to_string();
    assert!(e.contains("latent 32"), "{e}");
}

/// DART's policy architecture (the released key listing's names and shapes, 3,831,809 values) runs on DART's
/// 1069-value observation; a file that is not a policy is refused, naming the file.
#[test]
fn dart_architecture_and_bad_files() {
    let dart = Policy::init(PolicyConfig::DART, 2);
    let (out, _) = dart.forward(&vec![0.1f32; 2 * 1069]).unwrap();
    assert_eq!(out.mean.len(), 512);
    assert!(out.mean.iter().all(|v| v.abs() <= 4.0));
    if let Some(shared) = aha_testkit::shared_dir() {
        let listing = std::fs::read_to_string(shared.join("golden/dart/dart_policy_state_dict.txt")).unwrap();
        for (k, shape) in PolicyConfig::DART.keys() {
            let line = format!("{k} ({}", shape.iter().map(|s| s.to_string()).collect::<Vec<_>>().join(", "));
            assert!(listing.contains(&line), "{line} is not in the listing");
        }
        // A DART VAE checkpoint is a real .pt, but not a policy.
        let vae = shared.join("golden/dart/tiny_checkpoints");
        if let Some(pt) = std::fs::read_dir(&vae).ok().and_then(|d| {
            d.filter_map(|e| e.ok().map(|e| e.path())).find(|p| p.is_dir()).and_then(|p| motion_latent::store::dart_checkpoint(&p).ok())
        }) {
            let e = Policy::read(&pt, 2).unwrap_err().to_string();
            assert!(e.contains(&pt.display().to_string()) || e.contains("motion_encoder"), "{e}");
        }
    }
    let tmp = std::env::temp_dir().join(format!("aha-bad-policy-{}.safetensors", std::process::id()));
    std::fs::write(&tmp, b"not a policy").unwrap();
    let e = Policy::read(&tmp, 2).unwrap_err().to_string();
    assert!(e.contains(&tmp.display().to_string()), "{e}");
    let _ = std::fs::remove_file(&tmp);
}

/// One batched primitive over several rollouts ends each where its own `step` from the same noise does.
#[test]
fn batched_step_matches_single_steps() {
    let f = fixture();
    let text = f.prompts.embedding("walk").unwrap();
    let placed = motion_latent::scene::place_seed(&f.seed, [0.0, 0.0], [1.0, 0.0], f.model.pelvis_delta);
    let (history, start) = motion_latent::geometry::features_from_frames(&placed, f.model.layout, f.model.pelvis_delta).unwrap();
    let floor = motion_latent::rollout::FloorTracking::for_seed(&placed, f.model.fps);
    let mut rng = gs_core::linalg::SplitMix64::new(9);
    let noises: Vec<Vec<f32>> = (0..3).map(|_| motion_latent::diffusion::normal(&mut rng, 64)).collect();
    let mut batch: Vec<_> = (0..3).map(|_| f.model.start_state(&history, start).unwrap()).collect();
    let texts: Vec<&[f32]> = vec![&text[..]; 3];
    for _ in 0..2 {
        f.model.step_many(&mut batch, &texts, &noises, 5.0, Some(&floor));
    }
    for (k, noise) in noises.iter().enumerate() {
        let mut one = f.model.start_state(&history, start).unwrap();
        for _ in 0..2 {
            f.model.step(&mut one, &text, noise, 5.0, None, Some(&floor));
        }
        assert_eq!(one.frames.len(), batch[k].frames.len());
        let worst = one
            .frames
            .iter()
            .zip(&batch[k].frames)
            .flat_map(|(a, b)| a.joints.iter().zip(&b.joints).map(|(p, q)| (*p - *q).length()))
            .fold(0.0f64, f64::max);
        assert!(worst < 1e-5, "rollout {k}: joints differ by {worst} m");
    }
}

/// A first walk whose goal is at the nav origin walks (the controller once took the origin for the body before its
/// first primitive and ended such a walk before it began, with no frames).
#[test]
fn a_first_walk_to_the_nav_origin_walks() {
    let f = fixture();
    let specs: Vec<RoomSpec> = (1000..1012).map(|seed| RoomSpec { kind: RoomKind::Furnished, seed }).collect();
    let rooms = build_rooms(&specs).unwrap();
    let Some(map) = rooms.iter().find(|m| m.nearest_walkable(0.0, 0.0).is_some_and(|p| p[0].hypot(p[1]) < 0.1)) else {
        panic!("none of the rooms has walkable ground at its nav origin");
    };
    let goal = map.nearest_walkable(0.0, 0.0).unwrap();
    let walk = motion_latent::policy_train::eval_walk(map, 0, 0, [2.0, 5.0]).unwrap();
    let text = format!("[start]\nat = [{}, {}]\n[[action]]\nwalk = [{}, {}]\n", walk.from[0], walk.from[1], goal[0], goal[1]);
    let plan = Script::parse(&text).unwrap().plan(map, &navmap::RouteOptions::default()).unwrap();
    let p = Policy::read(&motion_latent::default_model::policy_path().unwrap(), 2).unwrap();
    let m = synthesise_with(&f.model, &f.prompts, &f.seed, &plan, map, &SceneOptions::default(), Controller::Policy(&p)).unwrap();
    assert!(m.frames.len() > 30, "{} frames", m.frames.len());
    let end = m.frames.last().unwrap().joints[PELVIS];
    assert!((end.x - goal[0]).hypot(end.y - goal[1]) < 0.5, "ends at ({:.2}, {:.2}), goal ({:.2}, {:.2})", end.x, end.y, goal[0], goal[1]);
}
