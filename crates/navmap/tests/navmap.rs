//! navmap against procedural rooms with known geometry, the real scenes in ../shared, and bad input.

use glam::{DQuat, DVec3};
use gs_core::procedural::{RoomTruth, room};
use gs_core::{GaussianCloud, Similarity};
use navmap::{NavError, NavMap, NavParams, RouteOptions, UpChoice};

/// The room test's placement: up becomes scene -y (after a yaw of 0.6 rad), scene units are 3.7 per metre, and the
/// room is shifted.
fn room_to_scene() -> Similarity {
    let yaw = DQuat::from_rotation_z(0.6);
    // Nav +z to scene -y: a rotation of +90 degrees about x sends z to -y.
    let tilt = DQuat::from_rotation_x(std::f64::consts::FRAC_PI_2);
    Similarity::new(tilt * yaw, 3.7, DVec3::new(4.0, -1.5, 7.25))
}

fn placed_room() -> (GaussianCloud, RoomTruth, Similarity) {
    let (mut cloud, truth) = room(300, 11);
    let s = room_to_scene();
    s.apply_to_cloud(&mut cloud);
    (cloud, truth, s)
}

/// Room-frame point (metres) to nav xy of `map`.
fn nav_xy(map: &NavMap, s: &Similarity, x: f64, y: f64) -> [f64; 2] {
    let p = map.scene_to_nav.apply_point(s.apply_point(DVec3::new(x, y, 0.0)));
    [p.x, p.y]
}

fn nav_to_room(map: &NavMap, s: &Similarity, p: [f64; 2]) -> DVec3 {
    s.inverse().apply_point(map.scene_to_nav.inverse().apply_point(DVec3::new(p[0], p[1], 0.0)))
}

#[test]
fn procedural_room_up_floor_floaters_and_route() {
    let (cloud, truth, s) = placed_room();
    let params = NavParams { metres_per_unit: 1.0 / 3.7, ..NavParams::default() };
    let map = navmap::build(&cloud, &params).unwrap();
    let r = &map.report;

    // Up within 2 degrees, floor within 2 cm.
    let true_up = s.rotation * DVec3::Z;
    let angle = DVec3::from_array(r.up_scene).angle_between(true_up).to_degrees();
    assert!(angle < 2.0, "up is {angle:.3} degrees off ({:?} vs {true_up:?})", r.up_scene);
    assert!(r.floor_found, "{r:?}");
    for (x, y) in [(-2.5, -2.0), (2.5, 2.0), (0.0, 1.5), (-2.0, 2.2)] {
        let z = map.scene_to_nav.apply_point(s.apply_point(DVec3::new(x, y, 0.0))).z;
        eprintln!("room: floor at ({x}, {y}) -> nav z {:.4} m", z);
        assert!(z.abs() < 0.02, "floor at ({x}, {y}) maps to z = {z:.4} m");
    }
    // Nav heights are metres: the top of the walls is 2.5 m up.
    let top = map.scene_to_nav.apply_point(s.apply_point(DVec3::new(-3.0, 0.0, 2.5))).z;
    assert!((top - 2.5).abs() < 0.03, "{top}");
    assert!(r.counts.low_opacity >= 300, "{:?}", r.counts);
    assert!(r.counts.isolated >= 10, "the 10 opaque floaters are isolated: {:?}", r.counts);

    // Floaters do not block: every floater's cell that is far from furniture and walls is walkable.
    let mut checked = 0;
    for &i in &truth.floaters {
        let p = cloud.positions[i];
        let q = map.scene_to_nav.apply_point(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64));
        let room_p = nav_to_room(&map, &s, [q.x, q.y]);
        let [x0, x1, y0, y1] = truth.interior;
        let away = truth.table.footprint_distance(room_p.x, room_p.y) > 0.6
            && truth.chair.footprint_distance(room_p.x, room_p.y) > 0.6
            && room_p.x > x0 + 0.6
            && room_p.x < x1 - 0.6
            && room_p.y > y0 + 0.6
            && room_p.y < y1 - 0.6;
        if away {
            assert!(map.is_walkable(q.x, q.y), "floater {i} at room ({:.2}, {:.2}) blocks", room_p.x, room_p.y);
            checked += 1;
        }
    }
    assert!(checked > 100, "{checked}");

    // Outside the room there is no floor.
    let outside = nav_xy(&map, &s, 0.0, -2.9);
    assert!(!map.is_walkable(outside[0], outside[1]));

    // Door to chair: the straight line crosses the table; the route goes around it with clearance >= τ.
    let door = nav_xy(&map, &s, 0.0, -2.15);
    let by_chair = nav_xy(&map, &s, 1.45, 1.72);
    let route = map.route(door, by_chair, &RouteOptions::default()).unwrap();
    if let Some(dir) = std::env::var_os("AHA_TEST_IMAGES") {
        navmap::preview::write_png(&map, Some(&route.waypoints), &std::path::Path::new(&dir).join("room_navmap.png")).unwrap();
    }
    let tau = params.radius_m;
    let mut min_table = f64::INFINITY;
    for seg in route.waypoints.windows(2) {
        assert!(map.segment_walkable(seg[0], seg[1]));
        for k in 0..=200 {
            let t = k as f64 / 200.0;
            let p = [seg[0][0] + t * (seg[1][0] - seg[0][0]), seg[0][1] + t * (seg[1][1] - seg[0][1])];
            let rp = nav_to_room(&map, &s, p);
            min_table = min_table.min(truth.table.footprint_distance(rp.x, rp.y));
        }
    }
    eprintln!(
        "room: up {angle:.3} deg off; route {:.2} m (straight {:.2} m), {} waypoints, {min_table:.3} m from the table, sdf clearance {:.3} m",
        route.length_m,
        ((by_chair[0] - door[0]).powi(2) + (by_chair[1] - door[1]).powi(2)).sqrt(),
        route.waypoints.len(),
        route.min_clearance_m
    );
    assert!(min_table >= tau, "the route passes {min_table:.3} m from the table");
    let straight = ((by_chair[0] - door[0]).powi(2) + (by_chair[1] - door[1]).powi(2)).sqrt();
    assert!(route.length_m > straight && route.length_m < 1.6 * straight, "{} vs {straight}", route.length_m);
    assert!(route.min_clearance_m >= tau - 0.71 * params.cell_m, "{}", route.min_clearance_m);
    assert!(route.waypoints.len() <= 8, "{:?}", route.waypoints);

    // A goal inside the table is refused with the nearest free point, which is walkable and beside the table.
    let in_table = nav_xy(&map, &s, 0.2, -0.1);
    match map.route(door, in_table, &RouteOptions::default()) {
        Err(NavError::NotWalkable { which: "goal", nx, ny, why, .. }) => {
            assert_eq!(why, "inside an obstacle");
            assert!(map.is_walkable(nx, ny));
            let rp = nav_to_room(&map, &s, [nx, ny]);
            let d = truth.table.footprint_distance(rp.x, rp.y);
            eprintln!("room: goal in the table refused; nearest free point {d:.3} m from the table");
            assert!(d >= tau && d < tau + 0.35, "nearest free point is {d:.3} m from the table");
        }
        other => panic!("expected a NotWalkable error, got {other:?}"),
    }
    // The SDF proxy is negative inside the table and its gradient points out of it.
    let centre = nav_xy(&map, &s, 0.2, -0.1);
    let (v, _) = map.sdf(centre[0], centre[1]);
    assert!(v < -0.2, "{v}");
    let edge = nav_xy(&map, &s, 0.2, -0.9);
    let (v, g) = map.sdf(edge[0], edge[1]);
    let outward = nav_xy(&map, &s, 0.2, -1.4);
    let dir = [outward[0] - edge[0], outward[1] - edge[1]];
    assert!(v > 0.0 && g[0] * dir[0] + g[1] * dir[1] > 0.0, "{v} {g:?}");
}

#[test]
fn given_up_axis_and_wrong_scale_warning() {
    let (cloud, _, s) = placed_room();
    let params = NavParams { up: UpChoice::Axis(-DVec3::Y), metres_per_unit: 1.0 / 3.7, ..NavParams::default() };
    let map = navmap::build(&cloud, &params).unwrap();
    let angle = DVec3::from_array(map.report.up_scene).angle_between(s.rotation * DVec3::Z).to_degrees();
    assert!(angle < 2.0 && map.report.up_method.starts_with("given"), "{angle} {}", map.report.up_method);
    // At the default 1 m per unit the room is 9 m tall: no warning; at 10 m per unit, 92 m: still none; at 100, one.
    let tall = navmap::build(
        &cloud,
        &NavParams { metres_per_unit: 100.0, cell_m: 5.0, radius_m: 25.0, max_sigma_m: 50.0, ..NavParams::default() },
    );
    let tall = tall.unwrap();
    assert!(tall.report.warnings.iter().any(|w| w.contains("implausible")), "{:?}", tall.report.warnings);
}

#[test]
fn navmap_file_round_trip_and_determinism() {
    let (cloud, _, _) = placed_room();
    let params = NavParams { metres_per_unit: 1.0 / 3.7, ..NavParams::default() };
    let map = navmap::build(&cloud, &params).unwrap();
    let dir = aha_testkit::scratch_dir("navmap_round_trip");
    let (a, b) = (dir.join("a.bin"), dir.join("b.bin"));
    map.write(&a, &[]).unwrap();
    navmap::build(&cloud, &params).unwrap().write(&b, &[]).unwrap();
    let (ba, bb) = (std::fs::read(&a).unwrap(), std::fs::read(&b).unwrap());
    // Same input, same bytes, apart from nothing: the metadata has no timestamps.
    assert_eq!(ba, bb);
    let back = NavMap::read(&a).unwrap();
    assert_eq!(back.spec, map.spec);
    assert_eq!(back.walkable, map.walkable);
    assert_eq!(back.clearance, map.clearance);
    assert_eq!(back.components, map.components);
    assert_eq!(back.params, map.params);
    assert_eq!(back.report, map.report);
    let m0 = map.scene_to_nav.to_row_major();
    let m1 = back.scene_to_nav.to_row_major();
    assert!(m0.iter().zip(&m1).all(|(x, y)| (x - y).abs() < 1e-12));
    // Truncated file: a clear error naming it.
    std::fs::write(dir.join("cut.bin"), &ba[..ba.len() / 2]).unwrap();
    let e = NavMap::read(&dir.join("cut.bin")).unwrap_err().to_string();
    assert!(e.contains("cut.bin"), "{e}");
    // Not a navmap.
    let e = NavMap::read(&dir.join("missing.bin")).unwrap_err().to_string();
    assert!(e.contains("missing.bin"), "{e}");
}

#[test]
fn egocentric_grid_follows_heading() {
    let (cloud, truth, s) = placed_room();
    let map = navmap::build(&cloud, &NavParams { metres_per_unit: 1.0 / 3.7, ..NavParams::default() }).unwrap();
    let spec = navmap::ego::EgoSpec::default();
    // Stand 0.9 m east of the table's east edge; face the table (room -x) and away from it.
    let y = 0.5 * (truth.table.min[1] + truth.table.max[1]);
    let at = nav_xy(&map, &s, truth.table.max[0] + 0.9, y);
    let ahead = nav_xy(&map, &s, truth.table.max[0] + 0.1, y);
    let heading = (ahead[1] - at[1]).atan2(ahead[0] - at[0]);
    let facing = map.egocentric(at, heading, &spec);
    let away = map.egocentric(at, heading + std::f64::consts::PI, &spec);
    let n = spec.n;
    let front_row_free = |g: &[u8]| g[(n - 1) * n..].iter().filter(|&&v| v != 0).count();
    let back_row_free = |g: &[u8]| g[..n].iter().filter(|&&v| v != 0).count();
    assert!(front_row_free(&facing) < n / 2, "the table is ahead: {facing:?}");
    assert!(back_row_free(&facing) > n / 2);
    assert_eq!(front_row_free(&away), back_row_free(&facing));
    // Batch equals single queries.
    let queries = [[at[0], at[1], heading], [at[0], at[1], heading + std::f64::consts::PI]];
    let mut out = vec![0u8; 2 * n * n];
    map.egocentric_batch(&queries, &spec, &mut out);
    assert_eq!(&out[..n * n], &facing[..]);
    assert_eq!(&out[n * n..], &away[..]);
}

fn cloud_from_points(points: &[[f32; 3]], sigma: f32, opacity: f32) -> GaussianCloud {
    let mut c = GaussianCloud::with_capacity(points.len(), 0);
    for p in points {
        c.push(*p, [1.0, 0.0, 0.0, 0.0], [sigma.ln(); 3], gs_core::cloud::logit(opacity, 1e-6), &[0.0, 0.0, 0.0]);
    }
    c
}

#[test]
fn bad_scenes_are_clear_errors() {
    let p = NavParams::default();
    let e = navmap::build(&GaussianCloud::with_capacity(0, 0), &p).unwrap_err().to_string();
    assert!(e.contains("has 0 Gaussians"), "{e}");

    let mut rng = gs_core::linalg::SplitMix64::new(2);
    let pts: Vec<[f32; 3]> = (0..2000).map(|_| [rng.unit() as f32 * 4.0, rng.unit() as f32 * 4.0, rng.unit() as f32 * 2.0]).collect();
    let e = navmap::build(&cloud_from_points(&pts, 0.02, 0.02), &p).unwrap_err().to_string();
    assert!(e.contains("all 2000 Gaussians were removed as floaters") && e.contains("2000 below opacity"), "{e}");

    let flat: Vec<[f32; 3]> = (0..2000).map(|_| [rng.unit() as f32 * 4.0, rng.unit() as f32 * 4.0, 0.5]).collect();
    let e = navmap::build(&cloud_from_points(&flat, 0.02, 0.9), &p).unwrap_err().to_string();
    assert!(e.contains("one plane") && e.contains("--up"), "{e}");
    // With the up axis given, a bare floor is a valid (empty) map.
    let map = navmap::build(&cloud_from_points(&flat, 0.02, 0.9), &NavParams { up: UpChoice::Axis(DVec3::Z), ..p.clone() }).unwrap();
    assert_eq!(map.report.blocked_cells, 0);
    assert!(map.report.walkable_cells > 1000);

    let line: Vec<[f32; 3]> = (0..2000).map(|i| [i as f32 * 0.01, 2.0 * i as f32 * 0.01, 0.3]).collect();
    let e = navmap::build(&cloud_from_points(&line, 0.02, 0.9), &p).unwrap_err().to_string();
    assert!(e.contains("one line"), "{e}");

    let one: Vec<[f32; 3]> = vec![[1.0, 2.0, 3.0]; 50];
    let e = navmap::build(&cloud_from_points(&one, 0.02, 0.9), &p).unwrap_err().to_string();
    assert!(e.contains("one point"), "{e}");

    for bad in [
        NavParams { cell_m: 0.0, ..p.clone() },
        NavParams { metres_per_unit: f64::NAN, ..p.clone() },
        NavParams { band_low_m: 1.0, band_high_m: 0.5, ..p.clone() },
        NavParams { min_opacity: 1.5, ..p.clone() },
    ] {
        let e = navmap::build(&cloud_from_points(&pts, 0.02, 0.9), &bad).unwrap_err().to_string();
        assert!(e.starts_with("invalid parameter"), "{e}");
    }
    // A scale that makes the grid enormous is refused before allocating it.
    let e = navmap::build(
        &cloud_from_points(&pts, 0.02, 0.9),
        &NavParams { up: UpChoice::Axis(DVec3::Z), metres_per_unit: 1e4, max_sigma_m: 1e9, ..p },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("cells a side"), "{e}");
}

#[test]
fn unreachable_goal_is_refused() {
    // Two rooms side by side with no door between them (the procedural room's door opens to nothing).
    let (a, _) = room(0, 1);
    let (mut b, _) = room(0, 2);
    Similarity::new(DQuat::IDENTITY, 1.0, DVec3::new(7.0, 0.0, 0.0)).apply_to_cloud(&mut b);
    let mut both = a.clone();
    for i in 0..b.len() {
        both.push(b.positions[i], b.rotations[i], b.log_scales[i], b.opacity_logits[i], b.sh_of(i));
    }
    let map = navmap::build(&both, &NavParams { up: UpChoice::Axis(DVec3::Z), ..NavParams::default() }).unwrap();
    let to_nav = |x: f64, y: f64| {
        let p = map.scene_to_nav.apply_point(DVec3::new(x, y, 0.0));
        [p.x, p.y]
    };
    match map.route(to_nav(-2.0, 1.5), to_nav(7.0, -1.5), &RouteOptions::default()) {
        Err(NavError::Unreachable { .. }) => {}
        other => panic!("expected Unreachable, got {other:?}"),
    }
    map.route(to_nav(-2.0, 1.5), to_nav(-2.0, -1.5), &RouteOptions::default()).unwrap();
    let e = map.route(to_nav(-2.0, 1.5), to_nav(90.0, 1.5), &RouteOptions::default()).unwrap_err().to_string();
    assert!(e.contains("outside the map"), "{e}");
}

// ---- real scenes -------------------------------------------------------------------------------------------

fn load(rel: &str) -> Option<GaussianCloud> {
    let path = aha_testkit::shared_file(rel)?;
    Some(gs_core::read_scene(&path, &Default::default()).unwrap().cloud)
}

#[test]
fn bonsai_room() {
    let cloud = aha_testkit::shared_or_skip!(load("data/scenes/test_only/bonsai-7k-mini.splat"));
    let map = navmap::build(&cloud, &NavParams::default()).unwrap();
    let r = &map.report;
    let up = DVec3::from_array(r.up_scene);
    // -y up (the capture's COLMAP frame).
    assert!(up.angle_between(-DVec3::Y).to_degrees() < 5.0, "{up:?}");
    // The crop ends at y = 3 inside the table cloth: there is no floor plane below it.
    assert!(!r.floor_found);
    assert!(r.counts.low_opacity > 100_000 && r.counts.isolated > 100, "{:?}", r.counts);
    // The table (its cloth, which reaches the floor) rings the middle of the map: every straight line from the
    // centre to the border crosses obstacle cells.
    let centre = map.scene_to_nav.apply_point(DVec3::new(0.0, 1.5, 0.0));
    let (cx, cy) = map.spec.cell_of(centre.x, centre.y).unwrap();
    let w = map.spec.width as i64;
    for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1), (1, 1), (-1, -1), (1, -1), (-1, 1)] {
        let (mut x, mut y) = (cx as i64, cy as i64);
        let mut hit = false;
        while x >= 0 && y >= 0 && x < w && y < map.spec.height as i64 {
            hit |= map.blocked[(y * w + x) as usize] == 1;
            x += dx;
            y += dy;
        }
        assert!(hit, "no obstacle in direction ({dx}, {dy})");
    }
    // With the floor assumed, a route goes around the table from one side to the other.
    let assumed = navmap::build(&cloud, &NavParams { assume_floor: true, ..NavParams::default() }).unwrap();
    let (lo, hi) = assumed.spec.bounds();
    let mid_y = 0.5 * (lo[1] + hi[1]);
    let west = assumed.nearest_walkable(lo[0], mid_y).unwrap();
    let east = assumed.nearest_walkable(hi[0], mid_y).unwrap();
    let route = assumed.route(west, east, &RouteOptions::default()).unwrap();
    let straight = ((east[0] - west[0]).powi(2) + (east[1] - west[1]).powi(2)).sqrt();
    assert!(route.length_m > 1.2 * straight, "{} vs {straight}: the route must go around the table", route.length_m);
    if let Some(dir) = std::env::var_os("AHA_TEST_IMAGES") {
        navmap::preview::write_png(&assumed, Some(&route.waypoints), &std::path::Path::new(&dir).join("bonsai_navmap.png")).unwrap();
    }
}

#[test]
fn garden_sfm_points() {
    let path = aha_testkit::shared_or_skip!("data/scenes/gsplat_test_garden.npz");
    let npz = aha_testkit::read_npz(&path);
    let m = &npz["means3d"];
    let points: Vec<[f32; 3]> = m.data.chunks_exact(3).map(|c| [c[0] as f32, c[1] as f32, c[2] as f32]).collect();
    // Small isotropic Gaussians (σ = 1 cm) at the SfM points.
    let cloud = cloud_from_points(&points, 0.01, 0.9);
    let map = navmap::build(&cloud, &NavParams::default()).unwrap();
    if let Some(dir) = std::env::var_os("AHA_TEST_IMAGES") {
        navmap::preview::write_png(&map, None, &std::path::Path::new(&dir).join("garden_navmap.png")).unwrap();
    }
    let r = &map.report;
    let up = DVec3::from_array(r.up_scene);
    assert!(up.angle_between(DVec3::Z).to_degrees() < 10.0, "garden is +z up: {up:?}");
    assert!(r.floor_found, "{r:?}");
    // The table stands at the scene's centre (the cameras look at it): blocked there, floor around it.
    let c = map.scene_to_nav.apply_point(DVec3::ZERO);
    let (ix, iy) = map.spec.cell_of(c.x, c.y).unwrap();
    let w = map.spec.width;
    assert_eq!(map.blocked[iy * w + ix], 1, "the table blocks");
    // Around the table lies a ring of bare ground (radius 0.3-0.6 scene units) before the flower beds: floor there,
    // and mostly unobstructed.
    let (mut ring, mut ring_floor, mut ring_free) = (0, 0, 0);
    for k in 0..72 {
        let a = k as f64 * std::f64::consts::TAU / 72.0;
        let p = map.scene_to_nav.apply_point(DVec3::new(0.45 * a.cos(), 0.45 * a.sin(), 0.0));
        if let Some((x, y)) = map.spec.cell_of(p.x, p.y) {
            ring += 1;
            ring_floor += map.floor[y * w + x] as usize;
            ring_free += (map.blocked[y * w + x] == 0) as usize;
        }
    }
    eprintln!("garden ring: {ring_floor}/{ring} floor, {ring_free}/{ring} unobstructed; {r:?}");
    assert!(ring == 72 && ring_floor >= 54 && ring_free >= 36, "{ring_floor} {ring_free}");
    assert!(r.walkable_cells > 0, "{r:?}");
}

#[test]
fn object_captures_get_plausible_up_axes() {
    // (file, expected up line in the capture's frame, whether its sign is asserted)
    let cases = [
        ("data/scenes/playcanvas_engine/biker.compressed.ply", -DVec3::Y, true),
        ("data/scenes/playcanvas_engine/guitar.compressed.ply", -DVec3::Y, true),
        ("data/scenes/marcelpadilla_splats/plant/plant.splat", -DVec3::Y, true),
        // The donut's flat icing top outweighs its flat base, so only the line is asserted.
        ("data/scenes/gshairlod_donut/fused.ply", DVec3::Z, false),
    ];
    for (rel, expected, signed) in cases {
        let cloud = aha_testkit::shared_or_skip!(load(rel), continue);
        let map = navmap::build(&cloud, &NavParams::default()).unwrap();
        let up = DVec3::from_array(map.report.up_scene);
        let angle = if signed { up.angle_between(expected) } else { up.angle_between(expected).min(up.angle_between(-expected)) };
        assert!(angle.to_degrees() < 15.0, "{rel}: up {up:?} is {:.1} degrees from {expected:?}", angle.to_degrees());
    }
}

/// φ in the default room (the demo's): the sofa's base is solid, so a seated shin that passes into it is inside
/// and pushed out through its front; the space under the table is free. The base's lowest wall splats lie in the
/// floor band and count as floor support, so its walls stop 6 cm above the floor in φ; without the seal band
/// (`--sdf-seal 0`, as before it existed) the flood fill ran in under them and the base read +0.2 m at its centre.
#[test]
fn the_default_rooms_sofa_base_is_solid_and_the_table_stands_over_free_space() {
    use gs_core::procedural::{SeatKind, default_room};
    let (cloud, truth) = default_room(0).unwrap();
    let sofa = truth.seats.iter().find(|s| s.kind == SeatKind::Sofa).expect("the default room has a sofa");
    let table = truth.surfaces.first().expect("the default room has a table");
    let nav = |map: &NavMap, x: f64, y: f64, z: f64| map.scene_to_nav.apply_point(DVec3::new(x, y, z)).to_array();
    let facing = sofa.facing.expect("a sofa faces somewhere");
    // The seat's front edge, and a point 6 cm behind it at shin height.
    let [cx, cy] = sofa.point;
    let depth = sofa.front_depth().unwrap();
    let front = [cx + facing[0] * depth, cy + facing[1] * depth];
    let shin = [front[0] - facing[0] * 0.06, front[1] - facing[1] * 0.06];
    let map = navmap::build(&cloud, &NavParams::default()).unwrap();
    let phi = |map: &NavMap, p: [f64; 3]| map.phi(p).unwrap();
    let (centre, _) = phi(&map, nav(&map, cx, cy, sofa.seat_z / 2.0));
    let (inside, g) = phi(&map, nav(&map, shin[0], shin[1], 0.25));
    let [tx0, tx1, ty0, ty1] = table.top;
    let (under, _) = phi(&map, nav(&map, (tx0 + tx1) / 2.0, (ty0 + ty1) / 2.0, 0.35));
    eprintln!("sofa base centre φ {centre:.3} m, 6 cm behind its front φ {inside:.3} m ∇φ {g:?}; under the table φ {under:.3} m");
    assert!(centre < -0.15, "the sofa's base is solid: φ {centre:.3} at its centre");
    let out = g[0] * facing[0] + g[1] * facing[1];
    assert!(inside < -0.02 && out > 0.7, "a shin behind the front is inside and pushed out through it: φ {inside:.3}, ∇φ {g:?}");
    assert!(under > 0.2, "the table stands over free space: φ {under:.3}");
    // Without the seal the base is hollow (what the flood fill did before the band).
    let open = navmap::build(&cloud, &NavParams { sdf_seal_m: 0.0, ..NavParams::default() }).unwrap();
    let (hollow, _) = phi(&open, nav(&open, cx, cy, sofa.seat_z / 2.0));
    assert!(hollow > 0.0, "without the seal the fill runs in under the walls: φ {hollow:.3}");
}

/// Long corridors are as elongated as a standing person (principal spreads in a ratio of 3.0-3.3 for corridors 1001
/// and 1005), and the automatic up test stood them on end: up along the corridor, no floor, nothing walkable. Their
/// floor is a dominant plane along the long axis with the scene above it, which now wins; every generated corridor of
/// the training and evaluation seeds finds +z and the same walkable floor as with `--up z`.
#[test]
fn long_corridors_lie_on_their_floor() {
    let given = NavParams { up: UpChoice::Axis(DVec3::Z), ..NavParams::default() };
    for seed in (1000..1012).chain(5000..5012) {
        let (cloud, _) = gs_core::procedural::corridor(seed);
        let auto = navmap::build(&cloud, &NavParams::default()).unwrap();
        let r = &auto.report;
        let angle = DVec3::from_array(r.up_scene).angle_between(DVec3::Z).to_degrees();
        assert!(angle < 2.0 && r.floor_found, "corridor {seed}: up {:?} ({}), {angle:.1} degrees from +z", r.up_scene, r.up_method);
        let fixed = navmap::build(&cloud, &given).unwrap().report.walkable_cells as f64;
        let w = r.walkable_cells as f64;
        assert!(w > 0.0 && (w - fixed).abs() <= 0.02 * fixed, "corridor {seed}: {w} walkable cells by auto up, {fixed} with +z given");
    }
}
