//! `aha scene furnished` (the room and its truth), `aha navmap` on it (seats and surfaces printed), then `aha motion --navmap --script`:
//! a script's errors come before the model loads and name the action; a short script runs with the default model
//! and writes per-frame actions, the intended contacts and its steps, which `aha eval` judges.

use glam::DVec3;
use gs_core::motion::Motion;
use navmap::NavMap;

mod common;
use common::{aha, p, text};

#[test]
fn a_script_in_a_furnished_room() {
    let dir = aha_testkit::scratch_dir("cli-scene-motion");
    let (_, truth) = gs_core::procedural::furnished_room(21);
    let (scene, truth_json) = (dir.join("room.ply"), dir.join("truth.json"));
    let o = aha(&["scene", "furnished", "--seed", "21", "--out", p(&scene), "--truth", p(&truth_json)]);
    assert!(o.status.success() && text(&o).contains("seats"), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&truth_json).unwrap()).unwrap();
    assert_eq!(v["seats"].as_array().map(Vec::len), Some(truth.seats.len()));
    assert!((v["inside_door"][0].as_f64().unwrap() - truth.inside_door[0]).abs() < 1e-9);
    let nav = dir.join("navmap.bin");
    let o = aha(&["navmap", "--scene", p(&scene), "--out", p(&nav)]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("seat:0 at") && t.contains("surface:0 at"), "{t}");
    let map = NavMap::read(&nav).unwrap();
    let start = map.scene_to_nav.apply_point(DVec3::new(truth.inside_door[0], truth.inside_door[1], 0.0));
    let head = format!("[start]\nat = [{}, {}]\n", start.x, start.y);
    let write = |name: &str, body: &str| {
        let path = dir.join(name);
        std::fs::write(&path, format!("{head}{body}")).unwrap();
        path
    };
    let out = dir.join("motion.npz");
    // Errors, each before any synthesis, naming the action; nothing written.
    for (body, want) in [
        ("[[action]]\nsit = \"seat:99\"\n", "action 0 (sit): seat:99 was not found"),
        ("[[action]]\nwalk = [50.0, 0.0]\n", "outside the map"),
        ("[[action]]\nstay = 2\n[[action]]\nstand = true\n", "action 1 (stand): the body is not seated"),
        ("[[action]]\nwalk = [1.0, 2.0]\nhop = true\n", "action 0 (walk): unknown key `hop`"),
    ] {
        let script = write("bad.toml", body);
        let o = aha(&["motion", "--navmap", p(&nav), "--script", p(&script), "--out", p(&out)]);
        let t = text(&o);
        assert!(!o.status.success() && t.contains(want) && t.contains("bad.toml"), "{body}: {t}");
        assert!(!out.exists());
    }
    // A walk to the first surface's approach and a stop, with the default model, shown raw (`--no-seam-blend`): this
    // pins the script mechanics on one known trajectory. The controller's success here is seed-dependent (issue 16
    // is open): over seeds 0-3 at the default iterations it ends 0.19, 1.27, 1.17, 0.10 m from the approach raw and
    // 0.53, 0.96, 0.33, 0.19 m with the seam blend.
    let script = write("walk.toml", "[[action]]\nwalk = \"surface:0\"\n[[action]]\nstop = true\n");
    let o = aha(&["motion", "--navmap", p(&nav), "--script", p(&script), "--out", p(&out), "--iterations", "3", "--no-seam-blend"]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("action 0 walk") && t.contains("action 1 stop"), "{t}");
    // The same motion on the AVX2 kernels as on the best this CPU has (on an AVX-512 machine the latent
    // optimisation's gradients once came out in another summation order, and the motion with them).
    let avx2 = dir.join("motion_avx2.npz");
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_aha"))
        .args(["motion", "--navmap", p(&nav), "--script", p(&script), "--out", p(&avx2), "--iterations", "3", "--no-seam-blend"])
        .env("AHA_KERNEL", "avx2")
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert!(std::fs::read(&out).unwrap() == std::fs::read(&avx2).unwrap(), "AHA_KERNEL=avx2 changed the motion");
    let m = Motion::read(&out, |_| None).unwrap();
    let actions = m.actions.clone().unwrap();
    assert_eq!(actions.len(), m.frame_count());
    assert!(actions.iter().any(|a| a == "walk"), "{actions:?}");
    let (cols, c) = m.contacts.clone().unwrap();
    assert_eq!(cols, 5);
    assert!(c.chunks_exact(5).all(|r| r[0] == -1.0 && r[1] == -1.0), "the soles are left to detection");
    // The walk ends near the approach.
    let goal = map.surfaces[0].approach;
    let last = m.trans[m.frame_count() - 1];
    assert!((last[0] - goal[0]).hypot(last[1] - goal[1]) < 0.5, "ends at {last:?}, goal {goal:?}");
    // The steps are in the file, and `aha eval` judges them: the walk's error is the pelvis's last distance to the
    // approach, horizontally.
    let steps = m.steps.clone().unwrap();
    assert_eq!(steps.iter().map(|s| s.verb.as_str()).collect::<Vec<_>>(), ["walk", "stop"]);
    assert_eq!((steps[0].frames[0], steps[1].frames[1]), (0, m.frame_count()));
    let metrics = dir.join("metrics.json");
    let o = aha(&["eval", "--motion", p(&out), "--navmap", p(&nav), "--out", p(&metrics)]);
    let t = text(&o);
    assert!(o.status.success() && t.contains("| walk |"), "{t}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&metrics).unwrap()).unwrap();
    let walk = &v["scene_motion"]["steps"][0];
    let pelvis = m.joints.as_ref().unwrap()[(steps[0].frames[1] - 1) * m.joint_count()];
    let want = (pelvis[0] - goal[0]).hypot(pelvis[1] - goal[1]);
    assert!((walk["error_m"].as_f64().unwrap() - want).abs() < 1e-6, "{walk} against {want}");
    assert_eq!(walk["success"].as_bool(), Some(want <= 0.3));
    // A motion without steps is refused with a message naming the file.
    let free = dir.join("free.npz");
    assert!(aha(&["motion", "--label", "idle", "--seconds", "1", "--out", p(&free)]).status.success());
    let o = aha(&["eval", "--motion", p(&free), "--navmap", p(&nav), "--out", p(&metrics)]);
    assert!(!o.status.success() && text(&o).contains("free.npz") && text(&o).contains("no steps"), "{}", text(&o));
}

/// The demo's motion (`aha demo`'s scene, navmap and motion stages, at its defaults: the default room of layout 0,
/// the visit script, seed 0, the policy walking): both walks reach their goals. The walk from the sofa to the table
/// passes a stool beside its route; the policy hovered in front of it until the walk's budget ran out (1.05 m short)
/// until a stalled policy walk was handed to the optimiser for a few primitives (`motion_latent::scene::STALL_M`).
#[test]
fn the_demos_walks_reach_their_goals() {
    let dir = aha_testkit::scratch_dir("cli-demo-walks");
    let (scene, script, nav, motion, metrics) =
        (dir.join("scene.ply"), dir.join("visit.toml"), dir.join("navmap.bin"), dir.join("motion.npz"), dir.join("metrics.json"));
    for words in [
        vec!["scene", "room", "--seed", "0", "--out", p(&scene), "--script", p(&script)],
        vec!["navmap", "--scene", p(&scene), "--out", p(&nav)],
        vec!["motion", "--navmap", p(&nav), "--script", p(&script), "--seed", "0", "--controller", "policy", "--out", p(&motion)],
        vec!["eval", "--motion", p(&motion), "--navmap", p(&nav), "--out", p(&metrics)],
    ] {
        let o = aha(&words);
        assert!(o.status.success(), "aha {}: {}", words.join(" "), text(&o));
    }
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(&metrics).unwrap()).unwrap();
    let walks: Vec<&serde_json::Value> = m["scene_motion"]["steps"].as_array().unwrap().iter().filter(|s| s["verb"] == "walk").collect();
    assert_eq!(walks.len(), 2);
    for w in walks {
        assert_eq!(w["success"], true, "a walk of the demo missed its goal: {w}");
    }
}
