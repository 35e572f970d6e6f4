//! Seats and surfaces found from the Gaussians, against the truth of 20 procedural furnished rooms the finder was not
//! tuned on (seeds 1000-1019; seeds 0-19 were looked at while writing it), each placed in the scene frame by a
//! different yaw, scale and offset; the bonsai room (tests only) says what a real capture gives.

use glam::{DQuat, DVec3};
use gs_core::Similarity;
use gs_core::procedural::{SeatKind, furnished_room};
use navmap::{NavMap, NavParams};

/// Room (metres, z up) to scene: a yaw, 2.5 scene units per metre, +z up, an offset.
fn room_to_scene(seed: u64) -> Similarity {
    let yaw = DQuat::from_rotation_z(0.37 * seed as f64);
    Similarity::new(yaw, 2.5, DVec3::new(3.0, -2.0, 0.7))
}

/// A room-frame point to nav.
fn to_nav(map: &NavMap, s: &Similarity, p: [f64; 3]) -> DVec3 {
    map.scene_to_nav.apply_point(s.apply_point(DVec3::from_array(p)))
}

#[derive(Default)]
struct Tally {
    truths: usize,
    found: usize,
    recalled: usize,
    precise: usize,
    facing_checked: usize,
    facing_right: usize,
    worst_height: f64,
    worst_point: f64,
}

#[test]
fn seats_and_surfaces_of_held_out_furnished_rooms() {
    let mut seats = std::collections::BTreeMap::<String, Tally>::new();
    let mut tables = Tally::default();
    let mut failures = Vec::new();
    for seed in 1000..1020u64 {
        let (mut cloud, truth) = furnished_room(seed);
        let s = room_to_scene(seed);
        s.apply_to_cloud(&mut cloud);
        let map = navmap::build(&cloud, &NavParams { metres_per_unit: 0.4, ..NavParams::default() }).unwrap();
        let rot = map.scene_to_nav.rotation * s.rotation;
        // A found seat is right when it lies on a true seat's top (within 5 cm of its rectangle), within 25 cm of
        // its point and 5 cm of its height.
        let nav_truth: Vec<(DVec3, [DVec3; 4])> = truth
            .seats
            .iter()
            .map(|t| {
                let [x0, x1, y0, y1] = t.top;
                let c = [[x0, y0], [x1, y0], [x1, y1], [x0, y1]].map(|q| to_nav(&map, &s, [q[0], q[1], t.seat_z]));
                (to_nav(&map, &s, [t.point[0], t.point[1], t.seat_z]), c)
            })
            .collect();
        let on_top = |p: [f64; 2], k: usize| {
            // Back to the room frame, where the top is an axis-aligned rectangle.
            let q = s.inverse().apply_point(map.scene_to_nav.inverse().apply_point(DVec3::new(p[0], p[1], 0.0)));
            let [x0, x1, y0, y1] = truth.seats[k].top;
            q.x >= x0 - 0.05 && q.x <= x1 + 0.05 && q.y >= y0 - 0.05 && q.y <= y1 + 0.05
        };
        let matches = |f: &navmap::Seat, k: usize| {
            let (p, _) = nav_truth[k];
            on_top(f.point, k) && (f.point[0] - p.x).hypot(f.point[1] - p.y) <= 0.25 && (f.height - p.z).abs() <= 0.05
        };
        for (k, t) in truth.seats.iter().enumerate() {
            let tally = seats.entry(format!("{:?}", t.kind)).or_default();
            tally.truths += 1;
            let Some(f) = map.seats.iter().find(|f| matches(f, k)) else {
                failures.push(format!("seed {seed}: {:?} at {:?} ({:.2} m) not found", t.kind, t.point, t.seat_z));
                continue;
            };
            tally.recalled += 1;
            let (p, _) = nav_truth[k];
            tally.worst_height = tally.worst_height.max((f.height - p.z).abs());
            tally.worst_point = tally.worst_point.max((f.point[0] - p.x).hypot(f.point[1] - p.y));
            if let Some(facing) = t.facing {
                let want = rot * DVec3::new(facing[0], facing[1], 0.0);
                tally.facing_checked += 1;
                if f.backrest && f.facing[0] * want.x + f.facing[1] * want.y > 0.9 {
                    tally.facing_right += 1;
                } else {
                    failures.push(format!("seed {seed}: {:?} at {:?} faces {:?}, not {want:?}", t.kind, t.point, f.facing));
                }
            }
            let appr = f.approach;
            assert!(map.is_walkable(appr[0], appr[1]), "seed {seed}: approach {appr:?} not walkable");
        }
        for f in &map.seats {
            let hit = (0..truth.seats.len()).find(|&k| matches(f, k));
            let kind = hit.map_or("none".to_string(), |k| format!("{:?}", truth.seats[k].kind));
            let tally = seats.entry(kind).or_default();
            tally.found += 1;
            if hit.is_some() {
                tally.precise += 1;
            } else {
                failures.push(format!("seed {seed}: a seat found at {:?}, {:.2} m high, is not one", f.point, f.height));
            }
        }
        for t in &truth.surfaces {
            tables.truths += 1;
            let [x0, x1, y0, y1] = t.top;
            let c = to_nav(&map, &s, [(x0 + x1) / 2.0, (y0 + y1) / 2.0, t.top_z]);
            let hit = map.surfaces.iter().find(|f| (f.centre[0] - c.x).hypot(f.centre[1] - c.y) <= 0.1 && (f.height - c.z).abs() <= 0.05);
            match hit {
                Some(f) => {
                    tables.recalled += 1;
                    tables.worst_height = tables.worst_height.max((f.height - c.z).abs());
                    tables.worst_point = tables.worst_point.max((f.centre[0] - c.x).hypot(f.centre[1] - c.y));
                    let area = (x1 - x0) * (y1 - y0);
                    assert!((f.area_m2 - area).abs() < 0.2 * area, "seed {seed}: table area {} vs {area}", f.area_m2);
                }
                None => failures.push(format!("seed {seed}: table at {:?} ({:.2} m) not found", t.top, t.top_z)),
            }
        }
        for f in &map.surfaces {
            tables.found += 1;
            let true_table = truth.surfaces.iter().any(|t| {
                let [x0, x1, y0, y1] = t.top;
                let c = to_nav(&map, &s, [(x0 + x1) / 2.0, (y0 + y1) / 2.0, t.top_z]);
                (f.centre[0] - c.x).hypot(f.centre[1] - c.y) <= 0.1 && (f.height - c.z).abs() <= 0.05
            });
            if true_table {
                tables.precise += 1;
            } else {
                failures.push(format!("seed {seed}: a surface found at {:?}, {:.2} m high, is not a table", f.centre, f.height));
            }
        }
        if seed == 1000
            && let Some(dir) = std::env::var_os("AHA_TEST_IMAGES")
        {
            navmap::preview::write_png(&map, None, &std::path::Path::new(&dir).join("furnished_room_1000.png")).unwrap();
        }
    }
    eprintln!("| kind | truth | found | recall | precision | facing right | worst height error | worst point error |");
    eprintln!("|---|---|---|---|---|---|---|---|");
    let row = |name: &str, t: &Tally| {
        eprintln!(
            "| {name} | {} | {} | {:.3} | {:.3} | {}/{} | {:.3} m | {:.3} m |",
            t.truths,
            t.found,
            t.recalled as f64 / t.truths.max(1) as f64,
            t.precise as f64 / t.found.max(1) as f64,
            t.facing_right,
            t.facing_checked,
            t.worst_height,
            t.worst_point
        )
    };
    let mut all = Tally::default();
    for (k, t) in &seats {
        row(k, t);
        all.truths += t.truths;
        all.found += t.found;
        all.recalled += t.recalled;
        all.precise += t.precise;
        all.facing_checked += t.facing_checked;
        all.facing_right += t.facing_right;
        all.worst_height = all.worst_height.max(t.worst_height);
        all.worst_point = all.worst_point.max(t.worst_point);
    }
    row("all seats", &all);
    row("tables", &tables);
    for f in &failures {
        eprintln!("{f}");
    }
    let recall = all.recalled as f64 / all.truths as f64;
    let precision = all.precise as f64 / all.found.max(1) as f64;
    assert!(recall >= 0.9 && precision >= 0.9, "seats: recall {recall:.3}, precision {precision:.3}");
    let (tr, tp) = (tables.recalled as f64 / tables.truths as f64, tables.precise as f64 / tables.found.max(1) as f64);
    assert!(tr >= 0.9 && tp >= 0.9, "tables: recall {tr:.3}, precision {tp:.3}");
    for kind in [SeatKind::Chair, SeatKind::Sofa] {
        let t = &seats[&format!("{kind:?}")];
        assert!(
            t.facing_right as f64 >= 0.9 * t.facing_checked as f64,
            "{kind:?}: {} of {} face the right way",
            t.facing_right,
            t.facing_checked
        );
    }
}

#[test]
fn seats_survive_the_file() {
    let (cloud, _) = furnished_room(7);
    let map = navmap::build(&cloud, &NavParams::default()).unwrap();
    assert!(!map.seats.is_empty() && !map.surfaces.is_empty());
    let dir = std::env::temp_dir().join(format!("aha-seats-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("navmap.bin");
    map.write(&path, &[]).unwrap();
    let back = NavMap::read(&path).unwrap();
    assert_eq!(back.seats, map.seats);
    assert_eq!(back.surfaces, map.surfaces);
    assert!(map.summary().contains("seat:0 at"));
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn what_the_bonsai_room_offers() {
    // A real capture (tests only): the crop ends in the table cloth, so the floor is assumed; 0.4 m per unit puts the
    // table top 0.76 m above it. The table is the one surface this capture can have; whatever seats are found are
    // printed with the preview (AHA_TEST_IMAGES) for a person to judge.
    let path = aha_testkit::shared_or_skip!("data/scenes/test_only/bonsai-7k-mini.splat");
    let cloud = gs_core::read_scene(&path, &Default::default()).unwrap().cloud;
    let params = NavParams { up: navmap::UpChoice::Axis(-DVec3::Y), metres_per_unit: 0.4, assume_floor: true, ..NavParams::default() };
    let map = navmap::build(&cloud, &params).unwrap();
    for line in map.summary().lines().filter(|l| l.contains("seat") || l.contains("surface")) {
        eprintln!("bonsai: {line}");
    }
    if let Some(dir) = std::env::var_os("AHA_TEST_IMAGES") {
        navmap::preview::write_png(&map, None, &std::path::Path::new(&dir).join("bonsai_seats.png")).unwrap();
    }
    let table = map.surfaces.iter().max_by(|a, b| a.area_m2.total_cmp(&b.area_m2));
    let table = table.unwrap_or_else(|| panic!("no surface found: {}", map.summary()));
    assert!((0.6..=0.9).contains(&table.height) && table.area_m2 > 0.5, "{table:?}");
    for s in &map.seats {
        assert!(map.is_walkable(s.approach[0], s.approach[1]) && (0.35..=0.65).contains(&s.height), "{s:?}");
    }
}
