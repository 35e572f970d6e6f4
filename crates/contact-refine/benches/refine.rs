//! Refinement benchmark (issue 15's figure): the 45,000-Gaussian default avatar, 300 frames (10 s) of the CMU walk
//! 91_04 retargeted onto the default body (a synthetic gait when `../shared` is absent), sunk 2 cm into the floor,
//! in a 1,000,000-Gaussian procedural scene (a 20 x 20 m floor with boxes and pillars,
//! `gs_core::procedural::field`, cleared of obstacles within 1 m of the walk so the walker does not pass through
//! them). Prints the time of each phase of `contact_refine::refine` (the scene's floater filters, the k-d tree,
//! contact detection, reading the track, the solve, applying + measuring + writing), best of 2. The navmap and the
//! posed track are built first and not timed.
//!
//! `cargo bench -p contact-refine --bench refine`

use std::time::Instant;

use contact_refine::{InputPaths, Inputs, RefineParams, refine};
use glam::{DMat3, DVec3};
use gs_avatar::avatar::default_avatar;
use gs_avatar::pose::{JointMap, pose_motion};
use gs_avatar::{BodyModel, BodyPose, axis_angle_to_matrix};
use gs_core::motion::Motion;
use navmap::{NavMap, NavParams, UpChoice};

/// A walk at 1.2 m/s along +x: hips and knees swing, the body posed by the default body's forward kinematics,
/// floor contact at the rest height, then sunk by `sink` metres.
fn synthetic_walk(body: &BodyModel, frames: usize, fps: f64, sink: f64) -> Motion {
    let idx = |n: &str| body.joint_names.iter().position(|x| x == n).unwrap_or(0);
    let (lh, rh, lk, rk) = (idx("left_hip"), idx("right_hip"), idx("left_knee"), idx("right_knee"));
    let mut poses = Vec::new();
    let mut trans = Vec::new();
    let mut joints = Vec::new();
    // Facing +x: the default body faces -y, so turn it by +90 degrees about z.
    let face = axis_angle_to_matrix(DVec3::Z * std::f64::consts::FRAC_PI_2);
    for t in 0..frames {
        let s = t as f64 / fps;
        let phase = s * std::f64::consts::TAU * 0.9;
        let mut rotations = body.rest_rotations();
        rotations[0] = face;
        rotations[lh] = axis_angle_to_matrix(DVec3::X * (-0.45 * phase.sin()));
        rotations[rh] = axis_angle_to_matrix(DVec3::X * (0.45 * phase.sin()));
        rotations[lk] = axis_angle_to_matrix(DVec3::X * (0.6 * (0.5 - 0.5 * phase.cos()).max(0.0) * (phase.sin() > 0.0) as u8 as f64));
        rotations[rk] = axis_angle_to_matrix(DVec3::X * (0.6 * (0.5 - 0.5 * phase.cos()).max(0.0) * (phase.sin() < 0.0) as u8 as f64));
        let tr = DVec3::new(-8.0 + 1.2 * s, 0.5, 0.0);
        let posed = body.pose(&BodyPose { betas: vec![], rotations: rotations.clone(), translation: tr }).unwrap();
        // Keep the lowest foot on the floor at its rest height, then sink.
        let lowest = posed.joints.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        let rest_low = body.rest_joints.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        let dz = rest_low - lowest - sink;
        trans.push((tr + DVec3::Z * dz).to_array());
        joints.extend(posed.joints.iter().map(|p| (*p + DVec3::Z * dz).to_array()));
        poses.extend(rotations.iter().map(|r: &DMat3| {
            let (axis, angle) = glam::DQuat::from_mat3(r).normalize().to_axis_angle();
            (axis * angle).to_array()
        }));
    }
    Motion {
        fps,
        joint_names: body.joint_names.clone(),
        parents: Some(body.parents.clone()),
        poses,
        trans,
        betas: vec![0.0; 10],
        gender: "neutral".into(),
        joints: Some(joints),
        contacts: None,
        actions: None,
        steps: None,
    }
}

fn main() {
    let dir = std::env::temp_dir().join(format!("aha-bench-refine-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let body = BodyModel::default_body();
    let t0 = Instant::now();
    let motion = match aha_testkit::shared_file("data/mocap/cmu/91_04.bvh.gz") {
        Some(p) => {
            let bvh = gs_core::bvh::Bvh::read(&p).unwrap();
            let opts = gs_avatar::retarget::RetargetOptions { source_fps: Some(120.0), ..Default::default() };
            let m = gs_avatar::retarget::retarget_cmu(&bvh, &body, &opts).unwrap().slice(0, 300);
            // Start near (-6, 0) and sink 2 cm.
            let d = [-6.0 - m.trans[0][0], -m.trans[0][1], -0.02];
            let mut m = m;
            let add = |p: &mut [f64; 3]| (0..3).for_each(|k| p[k] += d[k]);
            m.trans.iter_mut().for_each(add);
            m.joints.iter_mut().flatten().for_each(add);
            m
        }
        None => synthetic_walk(&body, 300, 30.0, 0.02),
    };
    let mut scene = gs_core::procedural::field(1_000_000, 20.0, 7);
    // A corridor along the walk: obstacles within 1 m of any joint's path are removed.
    let path: Vec<[f64; 2]> = motion.joints.iter().flatten().step_by(11).map(|t| [t[0], t[1]]).collect();
    let keep: Vec<bool> =
        scene.positions.iter().map(|p| p[2] < 0.05 || path.iter().all(|q| (p[0] as f64 - q[0]).hypot(p[1] as f64 - q[1]) > 1.0)).collect();
    scene.retain_indices(|i| keep[i]);
    let scene_path = dir.join("scene.ply");
    gs_core::write_scene(&scene_path, &scene).unwrap();
    let map = navmap::build(&scene, &NavParams { up: UpChoice::Axis(DVec3::Z), ..NavParams::default() }).unwrap();
    let navmap_path = dir.join("navmap.bin");
    map.write(&navmap_path, &[&scene_path]).unwrap();
    let avatar = default_avatar(&body, 45_000, 0).unwrap();
    let avatar_path = dir.join("avatar.bin");
    avatar.write(&avatar_path, &[]).unwrap();
    let motion_path = dir.join("walk.npz");
    gs_core::write_atomically(&motion_path, |w| motion.write(w)).unwrap();
    let jm = JointMap::new(&avatar, &motion).unwrap();
    let track_path = dir.join("posed.bin");
    pose_motion(&avatar, &motion, &jm, Some(&map.scene_to_nav.inverse()), &[], &track_path).unwrap();
    eprintln!(
        "set-up (not timed): {} scene Gaussians, {} avatar Gaussians, {} frames, {:.1} s",
        scene.len(),
        avatar.len(),
        motion.frame_count(),
        t0.elapsed().as_secs_f64()
    );
    let track = gs_core::Track::open(&track_path).unwrap();
    let map = NavMap::read(&navmap_path).unwrap();
    let paths = InputPaths { track: &track_path, motion: &motion_path, avatar: &avatar_path, scene: &scene_path, navmap: &navmap_path };
    let inputs = Inputs { track: &track, avatar: &avatar, motion: &motion, scene: &scene, navmap: &map, paths };
    let mut best: Option<contact_refine::Report> = None;
    for _ in 0..2 {
        let r = refine(&inputs, &RefineParams::default(), &dir.join("refined.bin")).unwrap();
        if best.as_ref().is_none_or(|b| r.timings.total_s < b.timings.total_s) {
            best = Some(r);
        }
    }
    let r = best.unwrap();
    let t = &r.timings;
    println!("refine: 45k-Gaussian avatar, 300 frames, 1M-Gaussian scene (best of 2)");
    println!("| phase | seconds |");
    println!("|---|---|");
    for (name, s) in [
        ("scene floater filters", t.scene_filter_s),
        ("k-d tree", t.kd_tree_s),
        ("contact detection", t.contacts_s),
        ("read the track", t.read_s),
        ("solve", t.solve_s),
        ("apply, measure, write", t.write_and_metrics_s),
        ("total", t.total_s),
    ] {
        println!("| {name} | {s:.2} |");
    }
    for s in &r.solves {
        println!(
            "solve {}: {} Gaussians, {} iterations, converged {}, largest translation {:.1} mm",
            s.part,
            s.gaussians,
            s.iterations,
            s.converged,
            s.max_translation_m * 1e3
        );
    }
    println!(
        "contact frames {:?}; soles' median contact distance {:.4} -> {:.4} m; penetration share {:.4} -> {:.4}",
        r.contact_frames,
        0.5 * (r.before.parts["left_sole"].contact_distance_median_m + r.before.parts["right_sole"].contact_distance_median_m),
        0.5 * (r.after.parts["left_sole"].contact_distance_median_m + r.after.parts["right_sole"].contact_distance_median_m),
        r.before.penetration_share,
        r.after.penetration_share
    );
    let _ = std::fs::remove_dir_all(&dir);
}
