//! Motion in a scene: the transition loss's gradient against finite differences (in joint space, and through the
//! whole chain — DDIM, decoder, world placement — on DART's tiny checkpoint), and a plan rolled out twice on the
//! tiny checkpoint giving the same motion bit for bit.

use gs_core::linalg::SplitMix64;
use gs_core::procedural::furnished_room;
use motion_latent::diff::{DiffDecoder, DiffDenoiser, DiffPrimitive, Maker, Precision, values};
use motion_latent::diffusion::{Condition, Schedule};
use motion_latent::geometry::Layout;
use motion_latent::grad::{PrimitiveGrad, world_joints, world_joints_backward};
use motion_latent::prompts::PromptTable;
use motion_latent::scene::{PELVIS, Posture, SceneOptions, Target, synthesise, transition_loss};
use motion_latent::script::{Plan, Step};
use motion_latent::store::ModelFiles;
use navmap::{NavMap, NavParams};

mod common;

fn room() -> NavMap {
    let (cloud, _) = furnished_room(11);
    navmap::build(&cloud, &NavParams::default()).unwrap()
}

#[test]
fn the_transition_loss_gradient_matches_finite_differences_in_joint_space() {
    let map = room();
    let s = map.seats[0];
    let o = SceneOptions::default();
    let nj = 22;
    let mut rng = SplitMix64::new(4);
    // Eight frames of joints scattered around the seat, some inside it and its backrest, so every term is active.
    let joints: Vec<f32> = (0..8 * nj)
        .flat_map(|_| {
            let p = [s.point[0] + 0.6 * (rng.unit() - 0.5), s.point[1] + 0.6 * (rng.unit() - 0.5), 1.2 * rng.unit()];
            p.map(|v| v as f32)
        })
        .collect();
    let standing = Target {
        joint: PELVIS,
        goal: [s.point[0], s.point[1], s.height + 0.1],
        facing: Some(s.facing),
        pelvis: Some(Posture::standing(s.point, 0.1, 0.5)),
        touch: false,
        seated: false,
    };
    // And the seated band of a stay: the pelvis kept between two heights (both bounds active on some frames), the
    // pelvis and hips with their seated radii.
    let z = s.height + 0.1;
    let seated = Target { pelvis: Some(Posture { at: s.point, slack: 0.03, min_z: z - 0.03, max_z: z + 0.03 }), seated: true, ..standing };
    // And a reach's touch: the right hand's distance (10 cm beyond the wrist along the forearm, so the elbow's
    // coordinates carry gradient too) on its closest frame.
    let touching = Target { joint: 21, goal: [s.point[0], s.point[1], s.height + 0.3], touch: true, ..standing };
    for target in [standing, seated, touching] {
        check_gradient(&joints, nj, &target, &map, &o);
    }
}

fn check_gradient(joints: &[f32], nj: usize, target: &Target, map: &NavMap, o: &SceneOptions) {
    let (l0, g) = transition_loss(joints, nj, target, map, o);
    assert!(l0 > 0.0 && g.iter().any(|v| *v != 0.0));
    let (mut checked, mut kinks) = (0, 0);
    let h = 1e-4f32;
    for i in 0..joints.len() {
        // The step as f32 represents it, so the difference quotient divides by the true step.
        let at = |d: f32| {
            let mut x = joints.to_vec();
            x[i] += d;
            ((x[i] - joints[i]) as f64, transition_loss(&x, nj, target, map, o).0)
        };
        let ((hp, lp), (hm, lm)) = (at(h), at(-h));
        let (fwd, bwd) = ((lp - l0) / hp, (l0 - lm) / -hm);
        let scale = fwd.abs().max(bwd.abs()).max(1e-2);
        // A kink (a hinge or a voxel face) between the two sides: finite differences say nothing there.
        if (fwd - bwd).abs() > 0.05 * scale {
            kinks += 1;
            continue;
        }
        let fd = 0.5 * (fwd + bwd);
        assert!((fd - g[i] as f64).abs() <= 0.02 * scale, "coordinate {i}: finite differences {fd}, gradient {}", g[i]);
        checked += 1;
    }
    eprintln!("transition loss {l0:.4}: {checked} coordinates agree with finite differences, {kinks} at kinks");
    assert!(checked > joints.len() * 3 / 4, "{checked} of {}", joints.len());
}

struct Tiny {
    files: ModelFiles,
    history: Vec<f32>,
    text: Vec<f32>,
}

/// The tiny checkpoint's primitive on burn's float64 path (the reference chain of the gradient tests).
fn float64_primitive(f: &ModelFiles) -> (Maker, DiffPrimitive) {
    let m = Maker::cpu_inference(Precision::F64);
    let p = DiffPrimitive::new(
        &m,
        DiffDenoiser::load(&m, &f.denoiser, f.den_cfg).unwrap(),
        DiffDecoder::load(&m, &f.vae, f.vae_cfg).unwrap(),
        Schedule::cosine(10),
        &f.normalizer,
        Layout::DART,
    );
    (m, p)
}

fn tiny() -> Option<Tiny> {
    let (files, golden) = common::tiny_checkpoint()?;
    let history = golden.read_f32("in.history_normalized").unwrap()[..552].to_vec();
    let text = golden.read_f32("in.text_embedding").unwrap()[..1024].to_vec();
    Some(Tiny { files, history, text })
}

#[test]
fn the_whole_chain_gradient_matches_finite_differences_on_the_tiny_checkpoint() {
    let t = aha_testkit::shared_or_skip!(tiny());
    let model = t.files.build().unwrap();
    let pg = PrimitiveGrad::new(&model.denoiser, &model.vae, &model.schedule);
    let map = room();
    let o = SceneOptions::default();
    // The primitive placed in the open middle of the room; the target 40 cm ahead and 30 cm down.
    let (lo, hi) = map.spec.bounds();
    let centre = map.nearest_walkable((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0).unwrap();
    let rot = [0.6, -0.8, 0.0, 0.8, 0.6, 0.0, 0.0, 0.0, 1.0];
    let tr = glam::DVec3::new(centre[0], centre[1], 0.9);
    let target = Target {
        joint: PELVIS,
        goal: [centre[0] + 0.4, centre[1], 0.6],
        facing: Some([0.0, 1.0]),
        pelvis: Some(Posture::standing([centre[0], centre[1]], 0.1, 0.5)),
        touch: false,
        seated: false,
    };
    let cond = Condition { history: &t.history, text: &t.text[..512], guidance: 5.0 };
    // Finite differences of the f32 chain drown in its rounding (see tests/gradients.rs): the loss is taken on the
    // joints of burn's float64 path, which the gradients test checks against the same chain.
    let (m, p) = float64_primitive(&t.files);
    let loss = |z: &[f64]| {
        let j = values(p.world_joints(
            m.tensor_f64(z, [1, 1, 16]),
            m.tensor(&t.history, [1, 2, 276]),
            m.tensor(&t.text[..512], [1, 1, 512]),
            5.0,
            &rot,
            tr,
        ));
        let j: Vec<f32> = j.iter().map(|v| *v as f32).collect();
        transition_loss(&j, 22, &target, &map, &o).0
    };
    let mut rng = SplitMix64::new(9);
    let z: Vec<f32> = motion_latent::diffusion::normal(&mut rng, 16);
    let (f, tape) = pg.forward(std::slice::from_ref(&z), std::slice::from_ref(&cond));
    let j = world_joints(&f[0], &model.normalizer, Layout::DART, &rot, tr);
    let (l0, dj) = transition_loss(&j, 22, &target, &map, &o);
    let g = &pg.backward(&tape, &[world_joints_backward(&dj, &model.normalizer, Layout::DART, &rot)])[0];
    for k in 0..3 {
        let u: Vec<f32> = motion_latent::diffusion::normal(&mut rng, 16);
        let h = 1e-2f32;
        let at = |s: f32| loss(&z.iter().zip(&u).map(|(a, b)| (*a as f64) + (s as f64) * (*b as f64)).collect::<Vec<_>>());
        let fd = (at(h) - at(-h)) / (2.0 * h as f64);
        let an: f64 = g.iter().zip(&u).map(|(a, b)| *a as f64 * *b as f64).sum();
        eprintln!("direction {k}: loss {l0:.4}, finite differences {fd:.5}, chain gradient {an:.5}");
        assert!((fd - an).abs() <= 0.02 * fd.abs().max(an.abs()) + 1e-4, "direction {k}: {fd} vs {an}");
    }
}

#[test]
fn a_plan_on_the_tiny_checkpoint_converges_identically_twice() {
    let t = aha_testkit::shared_or_skip!(tiny());
    let model = t.files.build().unwrap();
    let map = room();
    let mut prompts = PromptTable { dim: 512, prompts: Default::default() };
    for (k, name) in ["walk", "idle", "sit-stand"].iter().enumerate() {
        prompts.prompts.insert(name.to_string(), t.text[(k % 2) * 512..(k % 2 + 1) * 512].to_vec());
    }
    // A standing seed from the golden history's frames.
    let hist = model.normalizer.denormalize(&t.history);
    let frames: Vec<_> = hist.chunks_exact(276).map(|f| motion_latent::geometry::frame_from_features(f, Layout::DART)).collect();
    let seed = vec![frames[0].clone(), frames[0].clone(), frames[1].clone()];
    let s = map.seats[0];
    let start = map.nearest_walkable(s.approach[0] + 1.0, s.approach[1]).unwrap_or(s.approach);
    let route = map.route(start, s.approach, &Default::default()).unwrap();
    let plan = Plan {
        start,
        facing: [1.0, 0.0],
        steps: vec![
            (0, Step::Walk { route: route.waypoints.clone(), length_m: route.length_m }),
            (1, Step::Sit { point: s.point, height: s.height, facing: s.facing, from: s.approach }),
        ],
        route_options: Default::default(),
    };
    // One primitive at a time, and (the second pair) the sit's noises optimised jointly over snippets of 2.
    let greedy = SceneOptions { iterations: 3, max_transition_primitives: 3, max_sit_primitives: 3, snippet: 1, ..SceneOptions::default() };
    let joint = SceneOptions { snippet: 2, snippet_iterations: 8, ..greedy.clone() };
    let key =
        |m: &motion_latent::scene::SceneMotion| m.outcomes.iter().map(|s| (s.action, s.verb, s.frames, s.error_m)).collect::<Vec<_>>();
    let mut ends = Vec::new();
    for o in [greedy, joint] {
        let a = synthesise(&model, &prompts, &seed, &plan, &map, &o).unwrap();
        let b = synthesise(&model, &prompts, &seed, &plan, &map, &o).unwrap();
        assert!(!a.frames.is_empty() && a.frames.len() == b.frames.len());
        for (x, y) in a.frames.iter().zip(&b.frames) {
            assert!(x.joints == y.joints && x.transl == y.transl, "the two runs differ (snippet {})", o.snippet);
        }
        assert_eq!(key(&a), key(&b));
        let m = a.to_motion(model.fps);
        assert_eq!(m.actions.as_ref().map(Vec::len), Some(m.frame_count()));
        eprintln!(
            "tiny checkpoint, snippet {}: {} frames, outcomes {:?}",
            o.snippet,
            a.frames.len(),
            a.outcomes.iter().map(|s| (s.verb, s.error_m)).collect::<Vec<_>>()
        );
        assert!(a.outcomes.iter().any(|s| s.verb == "sit"));
        ends.push(a.frames.last().map(|f| f.joints.clone()));
    }
    // The joint optimisation is a different motion, not the greedy one under another name.
    assert_ne!(ends[0], ends[1]);
}

#[test]
fn the_snippet_gradient_through_three_chained_primitives_matches_finite_differences_on_the_tiny_checkpoint() {
    use motion_latent::geometry::{Placement, recanonicalise};
    use motion_latent::snippet::SnippetGrad;
    let t = aha_testkit::shared_or_skip!(tiny());
    let model = t.files.build().unwrap();
    let map = room();
    let o = SceneOptions::default();
    let (lo, hi) = map.spec.bounds();
    let centre = map.nearest_walkable((lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0).unwrap();
    // Three primitives from the golden history placed at the room's middle, turned 53°; the whole transition loss
    // (pelvis 0.5 m ahead and 0.3 m down at the snippet's last frame, a facing, a posture band, φ) on all 24 frames.
    let start = Placement {
        rotation: glam::DMat3::from_cols(glam::DVec3::new(0.6, 0.8, 0.0), glam::DVec3::new(-0.8, 0.6, 0.0), glam::DVec3::Z),
        translation: glam::DVec3::new(centre[0], centre[1], 0.0),
        pelvis_delta: model.pelvis_delta,
    };
    let hist0 = model.normalizer.denormalize(&t.history);
    let state = model.start_state(&hist0, start).unwrap();
    let p0 = hist0[Layout::DART.joints_pos()].to_vec();
    let pelvis0 = start.rotation * glam::DVec3::new(p0[0], p0[1], p0[2]) + start.translation;
    let target = Target {
        joint: PELVIS,
        goal: [pelvis0.x + 0.5, pelvis0.y, pelvis0.z - 0.3],
        facing: Some([0.0, 1.0]),
        pelvis: Some(Posture::standing([pelvis0.x, pelvis0.y], 0.2, pelvis0.z - 0.1)),
        touch: false,
        seated: false,
    };
    let text = &t.text[..512];
    let k = 3;
    // The float64 chain on burn: sample, decode, place, re-canonicalise, normalise, again.
    let (m, p) = float64_primitive(&t.files);
    let (mean, std) = (&model.normalizer.mean, &model.normalizer.std);
    let w = Layout::DART.width();
    let chain = |zs: &[Vec<f64>]| -> f64 {
        let (mut hist, mut place) = (hist0.clone(), start);
        let mut joints = Vec::new();
        for z in zs {
            let hn: Vec<f64> = hist.iter().enumerate().map(|(i, v)| (v - mean[i % w] as f64) / std[i % w] as f64).collect();
            let ht = m.tensor_f64(&hn, [1, 2, w]);
            let x0 = p.sample(m.tensor_f64(z, [1, 1, 16]), ht.clone(), m.tensor(text, [1, 1, 512]), 5.0);
            let feats: Vec<f64> =
                values(p.decoder.decode(x0, ht)).iter().enumerate().map(|(i, v)| v * std[i % w] as f64 + mean[i % w] as f64).collect();
            for row in feats.chunks_exact(w) {
                for jt in row[Layout::DART.joints_pos()].chunks_exact(3) {
                    let q = place.rotation * glam::DVec3::new(jt[0], jt[1], jt[2]) + place.translation;
                    joints.extend([q.x as f32, q.y as f32, q.z as f32]);
                }
            }
            let window: Vec<f64> = hist.iter().chain(&feats).copied().collect();
            let (next, _, _, np) = recanonicalise(&window[window.len() - 2 * w..], Layout::DART, &place);
            (hist, place) = (next, np);
        }
        transition_loss(&joints, 22, &target, &map, &o).0
    };
    let sg = SnippetGrad::new(&model);
    let mut rng = SplitMix64::new(21);
    let zs: Vec<Vec<f32>> = (0..k).map(|_| motion_latent::diffusion::normal(&mut rng, 16)).collect();
    let texts = vec![text; k];
    let pass = sg.forward(&state, &texts, &zs, 5.0, None);
    let all: Vec<f32> = pass.joints.concat();
    let (l0, dj) = transition_loss(&all, 22, &target, &map, &o);
    let per = all.len() / k;
    let d_joints: Vec<Vec<f32>> = dj.chunks_exact(per).map(<[f32]>::to_vec).collect();
    let g = sg.backward(&pass, &d_joints);
    // The loss reaches through every link: the first primitive's noise moves the last frame.
    let norms: Vec<f64> = g.iter().map(|v| v.iter().map(|x| (*x as f64).powi(2)).sum::<f64>().sqrt()).collect();
    assert!(norms.iter().all(|n| *n > 1e-6), "a primitive's noise has no gradient: {norms:?}");
    for dir in 0..4 {
        // Random directions, and (dir 0) one moving the first primitive's noise only.
        let u: Vec<Vec<f32>> = (0..k)
            .map(|i| {
                let v = motion_latent::diffusion::normal(&mut rng, 16);
                if dir == 0 && i > 0 { vec![0.0; 16] } else { v }
            })
            .collect();
        let h = 1e-2f64;
        let at = |s: f64| {
            chain(&zs.iter().zip(&u).map(|(a, b)| a.iter().zip(b).map(|(x, y)| *x as f64 + s * *y as f64).collect()).collect::<Vec<_>>())
        };
        let fd = (at(h) - at(-h)) / (2.0 * h);
        let an: f64 = g.iter().zip(&u).flat_map(|(a, b)| a.iter().zip(b).map(|(x, y)| *x as f64 * *y as f64)).sum();
        eprintln!("direction {dir}: loss {l0:.4}, finite differences {fd:.5}, snippet gradient {an:.5}");
        assert!((fd - an).abs() <= 0.02 * fd.abs().max(an.abs()) + 1e-4, "direction {dir}: {fd} vs {an}");
    }
}

/// A reach aims its hand at the point lifted out of the surface, but never beyond the 5 cm the reach is judged by:
/// at the furnished rooms' `surface:0` points φ is −1 to −3 cm (the Gaussians' extent), and lifting the goal until
/// φ is `HAND_CLEARANCE_M` took 3.5-6 cm, so with the old 6 cm cap a hand that reached its goal missed the reach.
#[test]
fn a_reachs_hand_goal_lies_within_the_reachs_tolerance_of_its_point() {
    use motion_latent::scene::{HAND_CLEARANCE_M, HAND_LIFT_MAX_M, hand_goal};
    const { assert!(HAND_LIFT_MAX_M <= 0.05 - 0.02 + 1e-12, "the cap keeps 2 cm of the 5 cm tolerance") };
    for layout in [11u64, 3000, 3004] {
        let (cloud, truth) = furnished_room(layout);
        let map = navmap::build(&cloud, &NavParams::default()).unwrap();
        let door = map.scene_to_nav.apply_point(glam::DVec3::new(truth.inside_door[0], truth.inside_door[1], 0.0));
        let text = format!("[start]\nat = [{}, {}]\n[[action]]\nreach = \"surface:0\"\n", door.x, door.y);
        let plan = motion_latent::script::Script::parse(&text).unwrap().plan(&map, &navmap::RouteOptions::default()).unwrap();
        let point = plan
            .steps
            .iter()
            .find_map(|(_, s)| match s {
                Step::Reach { point, .. } => Some(*point),
                _ => None,
            })
            .unwrap();
        let phi = |p: [f64; 3]| map.phi(p).unwrap().0;
        let goal = hand_goal(&map, point);
        let lift = goal[2] - point[2];
        assert_eq!((goal[0], goal[1]), (point[0], point[1]), "layout {layout}: the goal is above the point");
        assert!((0.0..=HAND_LIFT_MAX_M + 1e-9).contains(&lift), "layout {layout}: lifted {lift:.3} m");
        // The point is inside the surface here, so the goal is lifted toward the clearance (φ grows with it).
        assert!(phi(point) < HAND_CLEARANCE_M && lift > 0.0 && phi(goal) > phi(point), "layout {layout}: φ {:.3} at the point", phi(point));
    }
}

/// The push-out on a body carried past a table so close that it clips the table's edge by 4-8 cm: every joint comes
/// out of φ (to within the 2 cm the issue allows), the body moves smoothly (no frame-to-frame change of the push
/// over 1 cm, where the walk itself moves 4 cm a frame), the poses are untouched, and frames that never came near
/// the table stay put.
#[test]
fn the_push_out_takes_a_body_clipping_a_table_out_of_it_smoothly() {
    use motion_latent::geometry::BodyFrame;
    use motion_latent::scene::push::{PushOut, deepest, push_out};
    let (cloud, truth) = furnished_room(11);
    let map = navmap::build(&cloud, &NavParams::default()).unwrap();
    let [x0, x1, y0, y1] = truth.surfaces[0].top;
    let motion_latent::default_model::Loaded { seed, .. } = motion_latent::default_model::load(None).unwrap();
    let first = &seed[0];
    let p0 = first.joints[PELVIS];
    // The standing seed's first frame, its pelvis carried at 1.2 m/s (4 cm a frame) along one of the table's sides,
    // `off` beyond it, from 1.5 m before the table to 1.5 m past it (sides: beyond y1, before y0, beyond x1, before x0).
    let walk = |side: usize, off: f64| -> Vec<BodyFrame> {
        let (len, along) = if side < 2 { (x1 - x0, [1.0, 0.0]) } else { (y1 - y0, [0.0, 1.0]) };
        let start = match side {
            0 => [x0 - 1.5, y1 + off],
            1 => [x0 - 1.5, y0 - off],
            2 => [x1 + off, y0 - 1.5],
            _ => [x0 - off, y0 - 1.5],
        };
        let n = ((len + 3.0) / 0.04) as usize;
        (0..n)
            .map(|t| {
                let s = 0.04 * t as f64;
                let d = glam::DVec3::new(start[0] + s * along[0] - p0.x, start[1] + s * along[1] - p0.y, 0.0);
                BodyFrame {
                    transl: first.transl + d,
                    global_orient: first.global_orient,
                    body_pose: first.body_pose.clone(),
                    joints: first.joints.iter().map(|j| *j + d).collect(),
                }
            })
            .collect()
    };
    // A side with room to walk 0.6 m from it, then the largest distance from it at which the body clips the table
    // by at least 4 cm.
    let side = (0..4).find(|s| deepest(&walk(*s, 0.6), &map) == 0.0).expect("a side of the table to walk along");
    let off = (0..60).map(|k| 0.6 - 0.01 * k as f64).find(|o| deepest(&walk(side, *o), &map) >= 0.04).unwrap();
    let frames = walk(side, off);
    let before = deepest(&frames, &map);
    assert!(before <= 0.08, "{before} m deep at {off} m from the edge");
    let mut pushed = frames.clone();
    let report = push_out(&mut pushed, &Default::default(), &map, &PushOut::default(), 30.0);
    eprintln!("{:.2} m from the edge: {report:?}", off);
    assert_eq!(report.deepest_before_m, before);
    let after = deepest(&pushed, &map);
    assert!(after <= 0.02 && report.deepest_after_m == after && report.frames_moved > 0, "{report:?}");
    for t in 0..frames.len() {
        let d = pushed[t].transl - frames[t].transl;
        for (a, b) in pushed[t].joints.iter().zip(&frames[t].joints) {
            assert!((*a - *b - d).length() < 1e-12, "frame {t}: the joints moved with the translation");
        }
        assert_eq!(pushed[t].body_pose, frames[t].body_pose);
        if t > 0 {
            let step = d - (pushed[t - 1].transl - frames[t - 1].transl);
            assert!(step.length() < 0.01, "frame {t}: the push changed by {:.3} m in one frame", step.length());
        }
    }
    // The first and last frames are 1.5 m from the table's ends: beyond a push's reach.
    for t in [0, frames.len() - 1] {
        assert!((pushed[t].transl - frames[t].transl).length() < 0.01, "frame {t} moved");
    }
    // Nothing inside: nothing moves.
    let mut clear = frames[..5].to_vec();
    let r = push_out(&mut clear, &Default::default(), &map, &PushOut::default(), 30.0);
    assert_eq!((r.frames_moved, r.max_push_m), (0, 0.0));
    assert!(clear.iter().zip(&frames).all(|(a, b)| a.transl == b.transl));
}

/// The push-out spares the contacts the rollout reached: a pelvis and hips 1 cm inside a seat's φ stay where they
/// are on frames flagged as seated (within `CONTACT_MARGIN_M`), and are pushed out (to φ ≥ their 1 cm margin, give
/// or take the smoothing) when the same frames are not.
#[test]
fn the_push_out_leaves_a_seated_pelvis_on_its_seat() {
    use motion_latent::geometry::BodyFrame;
    use motion_latent::scene::push::{CONTACT_MARGIN_M, PushOut, push_out};
    use motion_latent::scene::{Contacts, PushReport};
    let map = room();
    let s = map.seats[0];
    // Coming down onto the seat point from 15 cm above the seat: the first height where φ is below −0.5 cm.
    let phi = |z: f64| map.phi([s.point[0], s.point[1], z]).unwrap().0;
    let z = (0..150).map(|k| s.height + 0.15 - 0.002 * k as f64).find(|z| phi(*z) < -0.005).unwrap();
    assert!(phi(z) < 0.0 && phi(z) > CONTACT_MARGIN_M, "φ {} at {z}", phi(z));
    // Pelvis and hips (3 joints) side by side over the seat point, 30 still frames.
    let frame = BodyFrame {
        transl: glam::DVec3::new(s.point[0], s.point[1], z),
        global_orient: glam::DMat3::IDENTITY,
        body_pose: Vec::new(),
        joints: [0.0, -0.002, 0.002].iter().map(|dx| glam::DVec3::new(s.point[0] + dx, s.point[1], z)).collect(),
    };
    let frames = vec![frame; 30];
    let run = |seated: bool| -> (Vec<BodyFrame>, PushReport) {
        let mut f = frames.clone();
        let flags = vec![seated; f.len()];
        let r = push_out(&mut f, &Contacts { seat: &flags, hands: &[] }, &map, &PushOut::default(), 30.0);
        (f, r)
    };
    let (kept, r) = run(true);
    assert_eq!(r.max_push_m, 0.0, "{r:?}");
    assert!(kept.iter().zip(&frames).all(|(a, b)| a.joints == b.joints));
    let (pushed, r) = run(false);
    assert!(r.max_push_m > 0.005 && r.deepest_after_m == 0.0, "{r:?}");
    assert!(pushed.iter().all(|f| f.joints.iter().all(|j| map.phi(j.to_array()).unwrap().0 > 0.0)));
}

/// On a found chair seat of the held-out layouts, φ at the seated hips (2 cm under the seated pelvis goal) reads less
/// than their body radius (φ's surface lies up to a voxel above the seat top), so a sitter at its goal paid the φ
/// term, which pushes it up; with the seated radii (`Target::seated`) a pelvis and hips at the goal pay nothing, and the same body
/// inside the seat's φ beyond the contact margin still pays.
#[test]
fn a_seated_pelvis_at_its_goal_pays_no_phi_on_a_found_seat() {
    use motion_latent::scene::{BODY_RADII_M, LEFT_HIP, RIGHT_HIP, SEATED_PELVIS_OFFSET, SEATED_RADII_M};
    let o = SceneOptions::default();
    let mut biased = 0;
    for layout in [3000u64, 3006, 3009] {
        let (cloud, _) = furnished_room(layout);
        let map = navmap::build(&cloud, &NavParams::default()).unwrap();
        for s in map.seats.iter().filter(|s| s.backrest) {
            let goal = [s.point[0], s.point[1], s.height + SEATED_PELVIS_OFFSET];
            let phi = |z: f64| map.phi([s.point[0], s.point[1], z]).unwrap().0;
            biased += (phi(goal[2] - 0.02) < BODY_RADII_M[LEFT_HIP]) as usize;
            // Three still frames: the pelvis at `z`, the hips 2 cm lower beside it, every other joint 1.4 m above it.
            let frames = |z: f64| -> Vec<f32> {
                let one = (0..22).flat_map(|j| match j {
                    PELVIS => [goal[0], goal[1], z],
                    LEFT_HIP | RIGHT_HIP => [goal[0] + if j == LEFT_HIP { 0.08 } else { -0.08 }, goal[1], z - 0.02],
                    _ => [goal[0], goal[1], z + 1.4],
                });
                one.map(|v| v as f32).collect::<Vec<_>>().repeat(3)
            };
            let target = |seated| Target { joint: PELVIS, goal, facing: None, pelvis: None, touch: false, seated };
            let loss = |z: f64, seated| transition_loss(&frames(z), 22, &target(seated), &map, &o).0;
            let (standing, seated) = (loss(goal[2], false), loss(goal[2], true));
            assert!(seated < 1e-9, "layout {layout}: a seated pelvis at its goal pays {seated:.4}");
            assert!(standing >= seated, "layout {layout}");
            // Inside the seat's φ beyond the contact margin the seated radii still pay.
            let mut z = goal[2];
            while phi(z) >= SEATED_RADII_M[PELVIS] && z > s.height - 0.05 {
                z -= 0.002;
            }
            assert!(phi(z) < SEATED_RADII_M[PELVIS] && loss(z, true) > 0.0, "layout {layout}: φ {:.3} at z {z:.3}", phi(z));
        }
    }
    assert!(biased >= 1, "φ at the seated hips read at least their radius on every seat; the test shows nothing");
}
