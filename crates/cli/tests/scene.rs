//! `aha scene`: composing a real capture (the shipped houseplant, CC-BY-4.0) into a generated room with `--place`,
//! and the errors of bad placements, each naming the file or the argument, with nothing written.

use std::path::PathBuf;

mod common;
use common::{aha, p, text};

fn plant() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../data/scenes/plant.splat")
}

#[test]
fn a_capture_is_placed_into_a_room_and_bad_placements_say_why() {
    let dir = aha_testkit::scratch_dir("cli-scene-compose");
    let base = dir.join("plain.ply");
    let o = aha(&["scene", "furnished", "--seed", "2", "--out", p(&base)]);
    assert!(o.status.success(), "{}", text(&o));
    let base_count = gs_core::read_scene(&base, &Default::default()).unwrap().cloud.len();

    let (out, truth) = (dir.join("with_plant.ply"), dir.join("truth.json"));
    let spec = format!("{}@0.5,-0.25,0:height=0.6:up=-y:yaw=45", p(&plant()));
    let o = aha(&["scene", "compose", "--base", p(&base), "--place", &spec, "--out", p(&out), "--truth", p(&truth)]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&truth).unwrap()).unwrap();
    let placed = &v["placed"][0];
    let (min, max) = (&placed["min"], &placed["max"]);
    let f = |x: &serde_json::Value, a: usize| x[a].as_f64().unwrap();
    // 0.6 m tall, standing on the floor, its footprint centred on (0.5, -0.25).
    assert!((f(max, 2) - f(min, 2) - 0.6).abs() < 0.01 && f(min, 2).abs() < 1e-6, "{placed}");
    assert!(((f(min, 0) + f(max, 0)) / 2.0 - 0.5).abs() < 0.01 && ((f(min, 1) + f(max, 1)) / 2.0 + 0.25).abs() < 0.01, "{placed}");
    let kept = placed["kept"].as_u64().unwrap() as usize;
    assert!(kept > 100_000, "{placed}");
    let cloud = gs_core::read_scene(&out, &Default::default()).unwrap().cloud;
    assert_eq!(cloud.len(), base_count + kept);
    // The plant's Gaussians are in its box (the opaque ones, most of them).
    let inside = cloud.positions[base_count..]
        .iter()
        .filter(|q| (0..3).all(|a| (q[a] as f64) >= f(min, a) - 0.01 && (q[a] as f64) <= f(max, a) + 0.01))
        .count();
    assert!(inside as f64 > 0.95 * kept as f64, "{inside} of {kept}");

    // Bad placements: each names what is wrong, and no output is written.
    let truncated = dir.join("truncated.splat");
    std::fs::write(&truncated, &std::fs::read(plant()).unwrap()[..1000]).unwrap();
    let missing = dir.join("missing.splat");
    let bad_out = dir.join("bad.ply");
    for (spec, want) in [
        (format!("{}@0,0,0", p(&missing)), "missing.splat"),
        (format!("{}@0,0,0", p(&truncated)), "truncated.splat"),
        (format!("{}@0,0", p(&plant())), "three numbers"),
        (format!("{}@0,0,0:height=0", p(&plant())), "positive"),
        (format!("{}@0,0,0:spin=3", p(&plant())), "unknown option"),
    ] {
        let o = aha(&["scene", "compose", "--base", p(&base), "--place", &spec, "--out", p(&bad_out)]);
        let t = text(&o);
        assert!(!o.status.success() && t.contains(want), "{spec}: {t}");
        assert!(!t.contains("panicked"), "{t}");
        assert!(!bad_out.exists(), "{spec}");
    }
    let o = aha(&["scene", "compose", "--out", p(&bad_out)]);
    assert!(!o.status.success() && text(&o).contains("--base"), "{}", text(&o));
}
