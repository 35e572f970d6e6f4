//! `scene_eval::evaluate` on hand-made motions in a furnished room: each rule's success and failure on either side
//! of its threshold, the sit's seated run counted over the stay after it, the deepest joint found where it was put.

use gs_core::motion::{Motion, MotionStep};
use gs_core::procedural::furnished_room;
use motion_latent::scene_eval::evaluate;
use navmap::{NavMap, NavParams};

const NJ: usize = 22;

fn room() -> NavMap {
    let (cloud, _) = furnished_room(11);
    navmap::build(&cloud, &NavParams::default()).unwrap()
}

/// A motion of `frames` frames whose every joint stands at `place(frame, joint)`, with `steps`.
fn motion(frames: usize, place: impl Fn(usize, usize) -> [f64; 3], steps: Vec<MotionStep>) -> Motion {
    Motion {
        fps: 30.0,
        joint_names: (0..NJ).map(|j| format!("j{j}")).collect(),
        parents: None,
        poses: vec![[0.0; 3]; frames * NJ],
        trans: vec![[0.0; 3]; frames],
        betas: vec![],
        gender: "neutral".into(),
        joints: Some((0..frames).flat_map(|f| (0..NJ).map(move |j| (f, j))).map(|(f, j)| place(f, j)).collect()),
        contacts: None,
        actions: None,
        steps: Some(steps),
    }
}

fn step(verb: &str, action: usize, frames: [usize; 2], joint: usize, target: [f64; 3]) -> MotionStep {
    MotionStep { action, verb: verb.into(), frames, joint: Some(joint), target: Some(target), route_m: None }
}

#[test]
fn each_rule_passes_and_fails_on_either_side_of_its_threshold() {
    let map = room();
    let free = map.nearest_walkable(0.0, 0.0).unwrap();
    // A body 1 m tall, a column of joints, moving along x by `dx(frame)`.
    let body = |f: usize, j: usize, dx: &dyn Fn(usize) -> f64| [free[0] + dx(f), free[1], 0.1 + j as f64 * 0.04];
    let seat = [free[0], free[1], 0.1];
    for (seated_frames, want) in [(29, false), (30, true)] {
        // Sit for 20 frames then stay: the pelvis (joint 0) on the seat goal for `seated_frames` frames in all.
        let m = motion(
            60,
            |f, j| body(f, j, &|f| if f >= 60 - seated_frames { 0.0 } else { 0.5 }),
            vec![step("sit", 0, [0, 40], 0, seat), step("stay", 1, [40, 60], 0, seat)],
        );
        let e = evaluate(&m, &map).unwrap();
        assert_eq!(e.steps[0].success, Some(want), "{seated_frames} frames: {:?}", e.steps[0]);
        assert!((e.steps[0].seated_s.unwrap() - seated_frames as f64 / 30.0).abs() < 1e-9);
        assert_eq!(e.steps[1].success, None);
    }
    for (end, want) in [(0.29, true), (0.31, false)] {
        let goal = [free[0] + end, free[1], f64::NAN];
        let mut s = step("walk", 0, [0, 10], 0, goal);
        s.route_m = Some(1.0);
        let m = motion(10, |f, j| body(f, j, &|_| 0.0), vec![s]);
        let e = evaluate(&m, &map).unwrap();
        assert_eq!(e.steps[0].success, Some(want));
        assert!((e.steps[0].error_m.unwrap() - end).abs() < 1e-9 && e.walk_route_m == 1.0);
    }
    // A reach counts its closest frame and judges the hand: HAND_M beyond the wrist (joint 21) along the forearm
    // from the elbow (joint 19), here straight up. The hand passes 4 cm from the point, then leaves.
    let hand_z = 0.1 + 21.0 * 0.04 + motion_latent::scene::HAND_M;
    let m = motion(
        20,
        |f, j| body(f, j, &|f| 0.04 + (f as f64 - 10.0).abs() * 0.05),
        vec![step("reach", 0, [0, 20], 21, [free[0], free[1], hand_z])],
    );
    let e = evaluate(&m, &map).unwrap();
    assert_eq!(e.steps[0].success, Some(true));
    assert!((e.steps[0].error_m.unwrap() - 0.04).abs() < 1e-9);
    let m = motion(20, |f, j| body(f, j, &|_| 0.06), vec![step("reach", 0, [0, 20], 21, [free[0], free[1], hand_z])]);
    assert_eq!(evaluate(&m, &map).unwrap().steps[0].success, Some(false));
    // The wrist itself 4 cm from the point leaves the hand 10.8 cm from it: a miss.
    let m = motion(20, |f, j| body(f, j, &|_| 0.04), vec![step("reach", 0, [0, 20], 21, [free[0], free[1], hand_z - 0.1])]);
    let e = evaluate(&m, &map).unwrap();
    assert_eq!(e.steps[0].success, Some(false));
    assert!((e.steps[0].error_m.unwrap() - 0.04f64.hypot(0.1)).abs() < 1e-9);
    // Standing: 0.25 m horizontally and 8 cm vertically.
    for (dz, want) in [(0.07, true), (0.09, false)] {
        let m = motion(5, |f, j| body(f, j, &|_| 0.2), vec![step("stand", 0, [0, 5], 0, [free[0], free[1], 0.1 + dz])]);
        assert_eq!(evaluate(&m, &map).unwrap().steps[0].success, Some(want), "dz {dz}");
    }
}

#[test]
fn the_deepest_joint_is_found_and_a_motion_without_steps_is_refused() {
    let map = room();
    let free = map.nearest_walkable(0.0, 0.0).unwrap();
    // Frame 3's joint 5 is 6 cm below the floor.
    let m = motion(
        8,
        |f, j| [free[0], free[1], if f == 3 && j == 5 { -0.06 } else { 0.1 + j as f64 * 0.04 }],
        vec![step("stand", 0, [0, 8], 0, [free[0], free[1], 0.1])],
    );
    let e = evaluate(&m, &map).unwrap();
    assert_eq!((e.deepest_joint, e.deepest_frame), (5, 3));
    assert!((e.deepest_m - 0.06).abs() < 0.01 && (e.floor_penetration_max_m - 0.06).abs() < 1e-9, "{e:?}");
    assert!((e.collision_frame_share - 1.0 / 8.0).abs() < 1e-9);
    let mut bare = m.clone();
    bare.steps = None;
    assert!(evaluate(&bare, &map).unwrap_err().to_string().contains("no steps"));
}
