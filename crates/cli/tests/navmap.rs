//! `aha navmap` and `aha path` from the shell, on a procedural room written as a PLY.

use glam::{DQuat, DVec3};
use gs_core::Similarity;
use navmap::NavMap;

mod common;
use common::{aha, p, text};

/// The procedural room placed with -y up, shifted, at 3.7 scene units per metre; returns the scene file and the
/// room-to-scene transform.
fn room_scene(dir: &std::path::Path) -> (std::path::PathBuf, Similarity) {
    let (mut cloud, _) = gs_core::procedural::room(200, 5);
    let s = Similarity::new(DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2), 3.7, DVec3::new(-2.0, 0.5, 1.0));
    s.apply_to_cloud(&mut cloud);
    let path = dir.join("room.ply");
    gs_core::write_scene(&path, &cloud).unwrap();
    (path, s)
}

fn nav_xy(map: &NavMap, s: &Similarity, x: f64, y: f64) -> String {
    let q = map.scene_to_nav.apply_point(s.apply_point(DVec3::new(x, y, 0.0)));
    format!("{},{}", q.x, q.y)
}

#[test]
fn navmap_then_path() {
    let dir = aha_testkit::scratch_dir("cli-navmap");
    let (scene, s) = room_scene(&dir);
    let (nav, png) = (dir.join("navmap.bin"), dir.join("navmap.png"));
    let mpu = (1.0f64 / 3.7).to_string();
    let o = aha(&["navmap", "--scene", p(&scene), "--out", p(&nav), "--preview", p(&png), "--metres-per-unit", &mpu]);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    assert!(t.contains("up -y") && t.contains("floor plane fitted"), "{t}");
    assert!(t.contains("below opacity 0.1") && t.contains("isolated") && t.contains("walkable"), "{t}");
    let img = image::open(&png).unwrap();
    assert!(img.width() >= 400 && img.height() >= 400);

    let t = text(&aha(&["inspect", p(&nav)]));
    assert!(t.contains("aha.navmap") && t.contains("scene_to_nav") && t.contains("walkable"), "{t}");

    let map = NavMap::read(&nav).unwrap();
    let (from, to) = (nav_xy(&map, &s, 0.0, -2.1), nav_xy(&map, &s, 1.45, 1.72));
    let route_json = dir.join("route.json");
    let with_route = dir.join("route.png");
    let o = aha(&["path", "--navmap", p(&nav), "--from", &from, "--to", &to, "--out", p(&route_json), "--preview", p(&with_route)]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(&route_json).unwrap()).unwrap();
    let waypoints = v["waypoints"].as_array().unwrap();
    assert!(waypoints.len() >= 3, "{v}");
    assert!(v["length_m"].as_f64().unwrap() > 3.9, "{v}");
    assert!(with_route.exists());
    // Without --out the route goes to stdout.
    let o = aha(&["path", "--navmap", p(&nav), "--from", &from, "--to", &to]);
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["waypoints"].as_array().unwrap().len(), waypoints.len());

    // A goal inside the table: refused, naming the nearest walkable point; nothing written.
    let bad_out = dir.join("bad_route.json");
    let in_table = nav_xy(&map, &s, 0.2, -0.1);
    let o = aha(&["path", "--navmap", p(&nav), "--from", &from, "--to", &in_table, "--out", p(&bad_out)]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("inside an obstacle") && t.contains("nearest walkable point"), "{t}");
    assert!(!bad_out.exists());
    // Malformed points.
    for bad in ["1", "a,b", "1,2,3", "nan,1"] {
        let o = aha(&["path", "--navmap", p(&nav), "--from", bad, "--to", &to]);
        assert!(!o.status.success() && text(&o).contains("--from"), "{bad}: {}", text(&o));
    }
}

#[test]
fn navmap_bad_input() {
    let dir = aha_testkit::scratch_dir("cli-navmap-bad");
    let (scene, _) = room_scene(&dir);
    // Truncated scene: the reader's error, naming the file; no navmap written.
    let bytes = std::fs::read(&scene).unwrap();
    let cut = dir.join("cut.ply");
    std::fs::write(&cut, &bytes[..bytes.len() / 3]).unwrap();
    let out = dir.join("out.bin");
    let o = aha(&["navmap", "--scene", p(&cut), "--out", p(&out)]);
    assert!(!o.status.success() && text(&o).contains("cut.ply"), "{}", text(&o));
    assert!(!out.exists());
    // Bad parameters.
    for args in [["--up", "sideways"], ["--cell", "0"], ["--band", "1.8,0.1"], ["--metres-per-unit", "-1"]] {
        let mut all = vec!["navmap", "--scene", p(&scene), "--out", p(&out)];
        all.extend(args);
        let o = aha(&all);
        assert!(!o.status.success(), "{args:?}: {}", text(&o));
        assert!(!out.exists());
    }
    // A scene file is not a navmap.
    let o = aha(&["path", "--navmap", p(&scene), "--from", "0,0", "--to", "1,1"]);
    assert!(!o.status.success() && text(&o).contains("room.ply"), "{}", text(&o));
}
