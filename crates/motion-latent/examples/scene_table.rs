//! Issue 16's success table: the script "in at the door → around a table to a chair → sit 3 s → stand → walk to the
//! table and reach a point on it → walk out" in procedural furnished rooms that no test or benchmark uses (layouts
//! from 3000 on), several seeds each, with the embedded default model and the seam blend `aha motion` uses. Per
//! action it counts a success by `motion_latent::scene_eval`'s rules (those of `aha eval`, the issue's): walk goal
//! within 0.3 m, sitting 1 s within 0.10 m / ±5 cm of the seated pelvis, standing within 0.25 m / 8 cm, the hand
//! within 5 cm of the reach point;
//!
//! and per run whether any joint went deeper than 2 cm into the scene (φ < −0.02 m). Prints one line per run and
//! the table; `--json FILE` writes every run.
//!
//! `cargo run --release -p motion-latent --features clap --example scene_table -- [--layouts 20] [--seeds 3]
//! [--seed-from 0] [--first 3000] [aha motion's scene options: --iterations N, --transition-iterations N,
//! --snippet K, --snippet-commit C, --snippet-iterations N, --snippet-loss each|whole, --sit-primitives N,
//! --reach-primitives N, --no-push-out] [--push-weights D,V,A,R[,C]] [--save DIR] [--repush DIR] [--model DIR]
//! [--policy FILE|default] [--trace VERBS] [--part sit] [--json FILE]` (`--help` lists them; `--policy`: the walks
//! by a locomotion policy, `default` the shipped one; `--part sit`: the sit alone, from the seat's approach facing
//! the seat: sit, stay 3 s, stand)

use gs_core::procedural::{SeatKind, furnished_room};
use motion_latent::scene::{Controller, SceneOptions, synthesise_with};
use motion_latent::scene_eval::evaluate;
use motion_latent::script::Script;
use motion_latent::seam::SeamBlend;
use navmap::{NavParams, RouteOptions};

#[derive(clap::Parser)]
#[command(about = "Issue 16's success table in held-out furnished rooms")]
struct Args {
    /// How many layouts, from --first
    #[arg(long, default_value_t = 20)]
    layouts: u64,
    /// Seeds 0..N of each layout (from --seed-from)
    #[arg(long, default_value_t = 3)]
    seeds: u64,
    /// The first seed
    #[arg(long, default_value_t = 0)]
    seed_from: u64,
    /// The first layout (`furnished_room` seed)
    #[arg(long, default_value_t = 3000)]
    first: u64,
    #[command(flatten)]
    scene: motion_latent::scene::SceneArgs,
    /// The push-out's weights DEPTH,VELOCITY,ACCELERATION,REST[,CLEAR_M] (for tuning with --repush)
    #[arg(long, value_name = "D,V,A,R[,C]")]
    push_weights: Option<String>,
    /// Write each run's motion.npz to DIR/LAYOUT_SEED.npz
    #[arg(long, value_name = "DIR")]
    save: Option<std::path::PathBuf>,
    /// Instead of synthesising: read the motions --save --no-push-out wrote to DIR and push them out (or not, with
    /// --no-push-out)
    #[arg(long, value_name = "DIR")]
    repush: Option<std::path::PathBuf>,
    /// A model folder (the embedded default model otherwise)
    #[arg(long, value_name = "DIR")]
    model: Option<std::path::PathBuf>,
    /// The walks by a locomotion policy: a policy file, or `default` for the shipped one
    #[arg(long, value_name = "FILE|default")]
    policy: Option<String>,
    /// Print the pelvis every 4th frame of the steps with these verbs (comma-separated)
    #[arg(long, value_name = "VERBS")]
    trace: Option<String>,
    /// `sit`: the sit alone, from the seat's approach facing the seat
    #[arg(long)]
    part: Option<String>,
    /// Write every run as JSON
    #[arg(long, value_name = "FILE")]
    json: Option<std::path::PathBuf>,
}

struct Run {
    layout: u64,
    seed: u64,
    /// Per script action: verb, success, error (m).
    actions: Vec<(String, bool, f64)>,
    /// Per sit: its longest run on the seat (seconds).
    seated_s: Vec<f64>,
    deepest_m: f64,
    deepest_at: String,
    /// Over the walks: the skating ratio and DART skate (m/s).
    skate: [f64; 2],
    push: Option<motion_latent::scene::PushReport>,
    seconds_of_motion: f64,
    seconds: f64,
    error: Option<String>,
}

/// `--trace VERBS`: the pelvis every 4th frame of the steps with those verbs (comma-separated), against the step's
/// target.
fn trace(m: &motion_latent::scene::SceneMotion, map: &navmap::NavMap, verbs: &str) {
    for o in &m.outcomes {
        if !verbs.split(',').any(|v| v == o.verb) {
            continue;
        }
        let t = o.target.unwrap_or([f64::NAN; 3]);
        println!("  {} frames {}..{} target ({:.2}, {:.2}, {:.2})", o.verb, o.frames[0], o.frames[1], t[0], t[1], t[2]);
        for f in (o.frames[0]..o.frames[1]).step_by(4) {
            let p = m.frames[f].joints[0];
            let (mut deep, mut at) = (f64::INFINITY, 0);
            for (k, j) in m.frames[f].joints.iter().enumerate() {
                if let Some((d, _)) = map.phi(j.to_array())
                    && d < deep
                {
                    (deep, at) = (d, k);
                }
            }
            // A step anchored on another joint (a reach's wrist): its reach point's (the hand's) offset from the
            // target too.
            let anchor = match o.joint {
                Some(j) if j != 0 => {
                    let w = motion_latent::scene::reach_point(&m.frames[f].joints, j);
                    format!(" | hand of joint {j} ({:+.2}, {:+.2}, {:+.2})", w.x - t[0], w.y - t[1], w.z - t[2])
                }
                _ => String::new(),
            };
            println!(
                "    {f} {} pelvis ({:.2}, {:.2}, {:.2}) off {:.2} dz {:+.2} | min phi {deep:+.3} joint {at} | facing {:?}{anchor}",
                m.labels[f],
                p.x,
                p.y,
                p.z,
                (p.x - t[0]).hypot(p.y - t[1]),
                p.z - t[2],
                motion_latent::scene::facing_of(&m.frames[f].joints).map(|v| (v * 100.0).round() / 100.0),
            );
        }
    }
}

/// A run's frames and their labels.
struct Made {
    frames: Vec<motion_latent::geometry::BodyFrame>,
    labels: Vec<String>,
}

/// `--repush DIR`: a motion `--save DIR --no-push-out` wrote, pushed out with `o`'s push-out (none: as it is) instead
/// of synthesised again (the push-out runs after the rollout and changes nothing it chose).
type Repushed = (gs_core::motion::Motion, Vec<motion_latent::geometry::BodyFrame>, Vec<String>, Option<motion_latent::scene::PushReport>);
fn repush(
    path: &std::path::Path,
    map: &navmap::NavMap,
    o: &SceneOptions,
    model: &motion_latent::rollout::MotionModel,
) -> Result<Repushed, String> {
    let mut motion = gs_core::motion::Motion::read(path, |_| None).map_err(|e| e.to_string())?;
    let mut frames = motion_latent::geometry::frames_from_motion(&motion, model.layout).map_err(|e| e.to_string())?;
    // contact-refine's part order: left sole, right sole, seat, left palm, right palm.
    let rows: Vec<&[f64]> = motion.contacts.as_ref().map_or(Vec::new(), |(c, v)| v.chunks_exact(*c).collect());
    let seat: Vec<bool> = rows.iter().map(|r| r[2] > 0.5).collect();
    let hands: Vec<[bool; 2]> = rows.iter().map(|r| [r[3] > 0.5, r[4] > 0.5]).collect();
    let reached = motion_latent::scene::Contacts { seat: &seat, hands: &hands };
    let push = o.push.as_ref().map(|p| motion_latent::scene::push::push_out(&mut frames, &reached, map, p, model.fps));
    motion.trans = frames.iter().map(|f| f.transl.to_array()).collect();
    motion.joints = Some(frames.iter().flat_map(|f| f.joints.iter().map(|j| j.to_array())).collect());
    let labels = motion.actions.clone().unwrap_or_default();
    Ok((motion, frames, labels, push))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = <Args as clap::Parser>::parse();
    let motion_latent::default_model::Loaded { mut model, prompts, seed: seed_frames, .. } =
        motion_latent::default_model::load(args.model.as_deref())?;
    model.seam = Some(SeamBlend { fps: model.fps, ..SeamBlend::default() });
    let mut opts = args.scene.options(0, SceneOptions::default().guidance)?;
    if let Some(w) = &args.push_weights {
        let v: Vec<f64> = w.split(',').map(|x| x.parse()).collect::<Result<_, _>>()?;
        if let (Some(p), [d, s, a, r, rest @ ..]) = (opts.push.as_mut(), v.as_slice()) {
            (p.w_depth, p.w_smooth, p.w_accel, p.w_rest) = (*d, *s, *a, *r);
            if let [c, ..] = rest {
                p.clear_m = *c;
            }
        }
    }
    // `--policy FILE` (or `--policy default`): the walks by a locomotion policy.
    let policy = match &args.policy {
        None => None,
        Some(p) => {
            let path = if p == "default" { motion_latent::default_model::policy_path()? } else { std::path::PathBuf::from(p) };
            Some(motion_latent::policy::Policy::read(&path, model.vae.cfg.history)?)
        }
    };
    let mut runs = Vec::new();
    for layout in args.first..args.first + args.layouts {
        let (cloud, truth) = furnished_room(layout);
        let map = navmap::build(&cloud, &NavParams::default())?;
        let nav = |p: [f64; 3]| map.scene_to_nav.apply_point(glam::DVec3::from_array(p));
        let door = nav([truth.inside_door[0], truth.inside_door[1], 0.0]);
        let out = nav([truth.outside_door[0], truth.outside_door[1], 0.0]);
        // The chair whose seat the navmap found (the script names found seats), and the first surface.
        let Some(seat) = truth.seats.iter().filter(|s| s.kind == SeatKind::Chair).find_map(|c| {
            let c = nav([c.point[0], c.point[1], 0.0]);
            map.seats.iter().position(|s| (s.point[0] - c.x).hypot(s.point[1] - c.y) < 0.25)
        }) else {
            println!("layout {layout}: no chair seat found by the navmap; skipped");
            continue;
        };
        let text = if args.part.as_deref() == Some("sit") {
            // The sit alone: from the seat's approach, facing the seat (as a walk there ends), sit, stay, stand.
            let s = &map.seats[seat];
            format!(
                "[start]\nat = [{}, {}]\nfacing = [{}, {}]\n[[action]]\nsit = \"seat:{seat}\"\n[[action]]\nstay = 3\n\
                 [[action]]\nstand = true\n",
                s.approach[0], s.approach[1], -s.facing[0], -s.facing[1]
            )
        } else {
            format!(
                "[start]\nat = [{}, {}]\n[[action]]\nsit = \"seat:{seat}\"\n[[action]]\nstay = 3\n[[action]]\nstand = true\n\
                 [[action]]\nreach = \"surface:0\"\n[[action]]\nwalk = [{}, {}]\n",
                door.x, door.y, out.x, out.y
            )
        };
        let plan = match Script::parse(&text).and_then(|s| s.plan(&map, &RouteOptions::default())) {
            Ok(p) => p,
            Err(e) => {
                println!("layout {layout}: the script does not plan: {e}");
                continue;
            }
        };
        for seed in args.seed_from..args.seeds {
            let clock = std::time::Instant::now();
            let o = SceneOptions { seed, ..opts.clone() };
            let mut run = Run {
                layout,
                seed,
                actions: Vec::new(),
                seated_s: Vec::new(),
                deepest_m: 0.0,
                deepest_at: String::new(),
                skate: [f64::NAN; 2],
                push: None,
                seconds_of_motion: 0.0,
                seconds: 0.0,
                error: None,
            };
            let controller = match &policy {
                Some(p) => Controller::Policy(p),
                None => Controller::Optimise,
            };
            let name = format!("{layout}_{seed}.npz");
            let made = match &args.repush {
                Some(dir) => repush(&dir.join(&name), &map, &o, &model),
                None => synthesise_with(&model, &prompts, &seed_frames, &plan, &map, &o, controller).map_err(|e| e.to_string()).map(|m| {
                    if let Some(verbs) = &args.trace {
                        trace(&m, &map, verbs);
                    }
                    (m.to_motion(model.fps), m.frames.clone(), m.labels.clone(), m.push)
                }),
            };
            match made {
                Err(e) => run.error = Some(e),
                Ok((motion, frames, labels, push)) => {
                    if let Some(dir) = &args.save {
                        std::fs::create_dir_all(dir)?;
                        gs_core::write_atomically(&dir.join(&name), |w| motion.write(w))?;
                    }
                    let m = Made { frames, labels };
                    run.seconds_of_motion = m.frames.len() as f64 / model.fps;
                    run.push = push;
                    // The deepest joint, which it is and in which step.
                    for (t, f) in m.frames.iter().enumerate() {
                        for (k, j) in f.joints.iter().enumerate() {
                            if let Some((d, _)) = map.phi(j.to_array())
                                && -d > run.deepest_m
                            {
                                run.deepest_m = -d;
                                run.deepest_at = format!(
                                    "joint {k} in {} at frame {t}, ({:.2}, {:.2}, {:.3}){}",
                                    m.labels.get(t).map_or("the seed", |l| l.as_str()),
                                    j.x,
                                    j.y,
                                    j.z,
                                    if j.z < d + 1e-9 { ", under the floor" } else { "" }
                                );
                            }
                        }
                    }
                    // Issue 16's rules, as `aha eval` applies them.
                    let e = evaluate(&motion, &map)?;
                    run.skate = [e.walk_skating_ratio, e.walk_dart_skate_m_s];
                    for s in &e.steps {
                        // Steps without a rule (stay) count as done.
                        run.actions.push((s.verb.clone(), s.success.unwrap_or(true), s.error_m.unwrap_or(0.0)));
                        if let Some(sec) = s.seated_s {
                            run.seated_s.push(sec);
                        }
                    }
                }
            }
            run.seconds = clock.elapsed().as_secs_f64();
            let line: Vec<String> =
                run.actions.iter().map(|(v, ok, e)| format!("{v} {} {e:.2}", if *ok { "ok" } else { "MISS" })).collect();
            println!(
                "layout {layout} seed {seed}: {} | seated {:?} s | deepest {:.3} m ({}){} | {:.1} s of motion in {:.1} s{}",
                line.join(", "),
                run.seated_s.iter().map(|v| (v * 10.0).round() / 10.0).collect::<Vec<_>>(),
                run.deepest_m,
                run.deepest_at,
                run.push
                    .map(|p| format!(", {:.3} m before the push-out (pushed at most {:.3} m)", p.deepest_before_m, p.max_push_m))
                    .unwrap_or_default(),
                run.seconds_of_motion,
                run.seconds,
                run.error.as_deref().map(|e| format!(" | error: {e}")).unwrap_or_default()
            );
            runs.push(run);
        }
    }
    // The table: successes per verb (walks pooled), runs without a joint 2 cm deep.
    let mut verbs: Vec<String> = Vec::new();
    for r in &runs {
        for (v, _, _) in &r.actions {
            if !verbs.contains(v) {
                verbs.push(v.clone());
            }
        }
    }
    println!("\n| action | success | runs |\n|---|---|---|");
    for v in &verbs {
        let all: Vec<bool> = runs.iter().flat_map(|r| r.actions.iter().filter(|a| &a.0 == v).map(|a| a.1)).collect();
        let ok = all.iter().filter(|b| **b).count();
        println!("| {v} | {:.0}% ({ok}/{}) | {} |", 100.0 * ok as f64 / all.len().max(1) as f64, all.len(), runs.len());
    }
    let clean = runs.iter().filter(|r| r.error.is_none() && r.deepest_m <= 0.02).count();
    println!("| no joint deeper than 2 cm | {:.0}% ({clean}/{}) | |", 100.0 * clean as f64 / runs.len().max(1) as f64, runs.len());
    let done: Vec<&Run> = runs.iter().filter(|r| r.error.is_none()).collect();
    let mean = |k: usize| done.iter().map(|r| r.skate[k]).sum::<f64>() / done.len().max(1) as f64;
    println!("| walks' skating ratio, DART skate (mean of runs) | {:.3}, {:.3} m/s | |", mean(0), mean(1));
    let failed = runs.iter().filter(|r| r.error.is_some()).count();
    println!("| errors | {failed} | |");
    if let Some(path) = &args.json {
        let rows: Vec<serde_json::Value> = runs
            .iter()
            .map(|r| {
                serde_json::json!({"layout": r.layout, "seed": r.seed, "actions": r.actions, "seated_s": r.seated_s, "deepest_m": r.deepest_m, "deepest_at": r.deepest_at, "skate": r.skate, "push": r.push,
                    "seconds_of_motion": r.seconds_of_motion, "seconds": r.seconds, "error": r.error})
            })
            .collect();
        std::fs::write(path, serde_json::to_string_pretty(&rows)?)?;
    }
    Ok(())
}
