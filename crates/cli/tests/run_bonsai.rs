//! A real capture through `aha run`: the bonsai room (`../shared/data/scenes/test_only/`, tests only — never shipped)
//! at a tiny size, with a walk around its table. The capture is cropped at ±3 units, inside the table cloth, so no
//! floor was reconstructed: the pipeline's navmap assumes one (`assume_floor`), takes `-y` as up (its COLMAP frame)
//! and 0.4 m per unit, which puts the table top 0.76 m above the floor (a dining table; `navmap`'s seats test finds
//! that surface at 0.6-0.9 m). The walk's ends are the walkable points nearest the map's west and east edges, found
//! by the navmap code the stage itself runs, so the route has to go around the table.

use std::path::Path;

use glam::DVec3;

mod common;
use common::{aha, p, text};

#[test]
fn the_bonsai_room_through_aha_run_with_a_walk_around_its_table() {
    let bonsai = aha_testkit::shared_or_skip!("data/scenes/test_only/bonsai-7k-mini.splat");
    let cloud = gs_core::read_scene(&bonsai, &Default::default()).unwrap().cloud;
    let params =
        navmap::NavParams { up: navmap::UpChoice::Axis(-DVec3::Y), metres_per_unit: 0.4, assume_floor: true, ..Default::default() };
    let map = navmap::build(&cloud, &params).unwrap();
    let (lo, hi) = map.spec.bounds();
    let mid_y = 0.5 * (lo[1] + hi[1]);
    let west = map.nearest_walkable(lo[0] + 0.3, mid_y).unwrap();
    let east = map.nearest_walkable(hi[0] - 0.3, mid_y).unwrap();
    let straight = (east[0] - west[0]).hypot(east[1] - west[1]);

    let dir = aha_testkit::scratch_dir("cli-run-bonsai");
    let file = dir.join("pipeline.toml");
    let pipeline = format!(
        r#"out = "out"
[scene]
file = "{}"
[navmap]
up = "-y"
metres_per_unit = 0.4
assume_floor = true
[motion]
seed = 0
[motion.script]
start = {{ at = [{}, {}] }}
[[motion.script.action]]
walk = [{}, {}]
[render]
cameras = ["follow"]
size = "64x36"
frames = "0..40"
"#,
        p(&bonsai),
        west[0],
        west[1],
        east[0],
        east[1]
    );
    std::fs::write(&file, pipeline).unwrap();
    let o = aha(&["run", p(&file)]);
    let log = text(&o);
    assert!(o.status.success(), "{log}");
    let out = dir.join("out");
    for f in ["navmap.bin", "motion.npz", "posed_gaussians.bin", "refined_gaussians.bin", "metrics.json", "render_follow/frames/000039.png"]
    {
        assert!(out.join(f).is_file(), "{f} missing: {log}");
    }
    // The stage's navmap is the one this test planned with (same code, same parameters).
    let stage_map = navmap::NavMap::read(&out.join("navmap.bin")).unwrap();
    let (a, b) = (stage_map.scene_to_nav.to_row_major(), map.scene_to_nav.to_row_major());
    assert!(a.iter().zip(&b).all(|(x, y)| (x - y).abs() < 1e-9), "{a:?} vs {b:?}");
    // The walk follows a route around the table, and the body went along it: its pelvis path is longer than the
    // straight line too, and it ends nearer the east end than it started.
    let m: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("metrics.json")).unwrap()).unwrap();
    let walk = &m["scene_motion"]["steps"][0];
    let route = walk["route_m"].as_f64().unwrap();
    assert!(route > 1.2 * straight, "route {route} m vs straight {straight} m: {walk}");
    let motion = gs_core::motion::Motion::read(&out.join("motion.npz"), |_| None).unwrap();
    // motion.npz is in the nav frame.
    let (joints, nj) = (motion.joints.clone().unwrap(), motion.joint_count());
    let pelvis: Vec<DVec3> = (0..motion.frame_count()).map(|t| DVec3::from_array(joints[t * nj])).collect();
    let path: f64 = pelvis.windows(2).map(|w| (w[1] - w[0]).truncate().length()).sum();
    let end = pelvis[pelvis.len() - 1];
    let to_east = |q: DVec3| (q.x - east[0]).hypot(q.y - east[1]);
    assert!(path > 1.1 * straight, "pelvis path {path} m vs straight {straight} m");
    assert!(to_east(end) < 0.5 * to_east(pelvis[0]), "ends {} m from the east end: {walk}", to_east(end));
    // Seed 0 ends 0.20 m from the goal (issue 16's 0.3 m success); 0.5 m leaves room for controller changes.
    assert!(walk["error_m"].as_f64().unwrap() < 0.5, "{walk}");
    keep_images(&out);
}

/// With AHA_TEST_IMAGES set, keep the navmap preview and the last follow frame.
fn keep_images(out: &Path) {
    if let Some(dir) = std::env::var_os("AHA_TEST_IMAGES") {
        let dir = Path::new(&dir);
        std::fs::create_dir_all(dir).ok();
        std::fs::copy(out.join("navmap.png"), dir.join("bonsai_run_navmap.png")).ok();
        std::fs::copy(out.join("render_follow/frames/000039.png"), dir.join("bonsai_run_follow.png")).ok();
    }
}
