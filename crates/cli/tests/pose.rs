//! `aha avatar` + `aha pose` from the shell: the default avatar driven by a motion, placement by a navmap, and
//! skeleton mismatches.

use glam::DVec3;
use gs_avatar::body::{BodyKind, joint_names};
use gs_core::Track;
use gs_core::artifact::ArtifactWriter;
use gs_core::motion::Motion;
use std::path::Path;

mod common;
use common::{aha, p, text};

/// A walk-like motion: forward along -y at 1 m/s with swinging legs and arms.
fn walk(frames: usize, names: Vec<String>) -> Motion {
    let j = names.len();
    let idx = |n: &str| names.iter().position(|x| x == n);
    let mut poses = vec![[0.0; 3]; frames * j];
    let mut trans = Vec::new();
    for t in 0..frames {
        let phase = t as f64 / 30.0 * std::f64::consts::TAU;
        for (name, amp) in [("left_hip", 0.4), ("right_hip", -0.4), ("left_shoulder", -0.3), ("right_shoulder", 0.3)] {
            if let Some(k) = idx(name) {
                poses[t * j + k] = [amp * phase.sin(), 0.0, 0.0];
            }
        }
        trans.push([0.0, -(t as f64) / 30.0, 0.0]);
    }
    Motion {
        fps: 30.0,
        joint_names: names,
        parents: None,
        poses,
        trans,
        betas: vec![0.0; 10],
        gender: "neutral".into(),
        joints: None,
        contacts: None,
        actions: None,
        steps: None,
    }
}

fn write_motion(m: &Motion, path: &Path) {
    m.write(std::fs::File::create(path).unwrap()).unwrap();
}

#[test]
fn the_default_avatar_walks_and_renders() {
    let dir = aha_testkit::scratch_dir("cli-pose");
    let avatar = dir.join("avatar.bin");
    let o = aha(&["avatar", "--default", "--count", "8000", "--out", p(&avatar)]);
    assert!(o.status.success(), "{}", text(&o));
    let motion = dir.join("motion.npz");
    write_motion(&walk(20, joint_names(BodyKind::Smpl, 24)), &motion);
    let track = dir.join("posed_gaussians.bin");
    let o = aha(&["pose", "--avatar", p(&avatar), "--motion", p(&motion), "--out", p(&track)]);
    assert!(o.status.success(), "{}", text(&o));
    let tr = Track::open(&track).unwrap();
    assert_eq!((tr.frame_count, tr.gaussian_count, tr.fps), (20, 8000, 30.0));
    let centroid = |t: usize| {
        let f = tr.frame(t).unwrap();
        f.means.iter().fold(DVec3::ZERO, |a, m| a + DVec3::from(m.map(f64::from))) / f.means.len() as f64
    };
    let moved = centroid(19) - centroid(0);
    assert!((moved.y + 19.0 / 30.0).abs() < 0.05 && moved.x.abs() < 0.02, "the avatar walked {moved}");
    // Frame 0 is the rest pose (all rotations zero at t = 0): Gaussians are where the avatar has them.
    let a = gs_avatar::avatar::Avatar::read(&avatar).unwrap();
    let f0 = tr.frame(0).unwrap();
    assert!(f0.means.iter().zip(&a.gaussians.positions).all(|(x, y)| (0..3).all(|c| (x[c] - y[c]).abs() < 1e-5)));
    let out = dir.join("render");
    let o =
        aha(&["render", "--track", p(&track), "--camera", "follow", "--up", "z", "--size", "64x48", "--frames", "0..2", "--out", p(&out)]);
    assert!(o.status.success(), "{}", text(&o));
}

#[test]
fn a_navmap_places_the_track_in_the_scene_frame() {
    let dir = aha_testkit::scratch_dir("cli-pose-navmap");
    let avatar = dir.join("avatar.bin");
    assert!(aha(&["avatar", "--default", "--count", "500", "--out", p(&avatar)]).status.success());
    let motion = dir.join("motion.npz");
    write_motion(&walk(3, joint_names(BodyKind::Smpl, 24)), &motion);
    // A scene that is -y up and in units of 1/2 m: p_nav = 0.5 · Rx(-90°) p_scene + (1, 2, 0).
    let s = gs_core::Similarity::new(glam::DQuat::from_rotation_x(-std::f64::consts::FRAC_PI_2), 0.5, DVec3::new(1.0, 2.0, 0.0));
    let navmap = dir.join("navmap.bin");
    let mut w = ArtifactWriter::new("aha.navmap", 1);
    w.f64("scene_to_nav", &[4, 4], &s.to_row_major());
    w.write(&navmap).unwrap();
    let (plain, placed) = (dir.join("plain.bin"), dir.join("placed.bin"));
    assert!(aha(&["pose", "--avatar", p(&avatar), "--motion", p(&motion), "--out", p(&plain)]).status.success());
    let o = aha(&["pose", "--avatar", p(&avatar), "--motion", p(&motion), "--navmap", p(&navmap), "--out", p(&placed)]);
    assert!(o.status.success(), "{}", text(&o));
    let (a, b) = (Track::open(&plain).unwrap().frame(2).unwrap(), Track::open(&placed).unwrap().frame(2).unwrap());
    for (x, y) in a.means.iter().zip(&b.means) {
        let back = s.apply_point(DVec3::from(y.map(f64::from)));
        assert!((back - DVec3::from(x.map(f64::from))).length() < 1e-5);
    }
    // Scales grow by 2 (scene units are half metres).
    assert!((b.log_scales[0][0] - a.log_scales[0][0] - 2f32.ln()).abs() < 1e-5);
}

#[test]
fn skeleton_mismatches_name_the_joints() {
    let dir = aha_testkit::scratch_dir("cli-pose-mismatch");
    let avatar = dir.join("avatar.bin");
    assert!(aha(&["avatar", "--default", "--count", "100", "--out", p(&avatar)]).status.success());
    let mut names = joint_names(BodyKind::Smpl, 24);
    names[22] = "left_palm".into();
    names[23] = "right_palm".into();
    let motion = dir.join("motion.npz");
    write_motion(&walk(2, names), &motion);
    let out = dir.join("posed.bin");
    let o = aha(&["pose", "--avatar", p(&avatar), "--motion", p(&motion), "--out", p(&out)]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("left_hand") && t.contains("right_hand") && t.contains("skeletons differ"), "{t}");
    assert!(!out.exists());
    // An SMPL-X (55-joint) AMASS-style motion without joint names lacks SMPL's hand joints.
    let mut amass = walk(2, joint_names(BodyKind::SmplX, 55));
    amass.joint_names = joint_names(BodyKind::SmplX, 55);
    write_motion(&amass, &motion);
    let o = aha(&["pose", "--avatar", p(&avatar), "--motion", p(&motion), "--out", p(&out)]);
    assert!(!o.status.success() && text(&o).contains("left_hand"), "{}", text(&o));
    let o = aha(&["pose", "--avatar", p(&avatar), "--motion", p(&dir.join("none.npz")), "--out", p(&out)]);
    assert!(!o.status.success() && text(&o).contains("none.npz"), "{}", text(&o));
}

#[test]
fn a_posed_ply_sequence_imports_as_a_track() {
    let dir = aha_testkit::scratch_dir("cli-ply-sequence");
    let seq = dir.join("posed_gaussians");
    std::fs::create_dir_all(&seq).unwrap();
    for t in 0..3 {
        let mut c = gs_core::GaussianCloud::with_capacity(10, 0);
        for i in 0..10 {
            c.push([i as f32, t as f32, 0.0], [1.0, 0.0, 0.0, 0.0], [-3.0; 3], 1.0, &[0.1, 0.2, 0.3]);
        }
        gs_core::write_scene(&seq.join(format!("{t:08}.ply")), &c).unwrap();
    }
    let out = dir.join("track.bin");
    let o = aha(&["pose", "--ply-sequence", p(&seq), "--fps", "25", "--out", p(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    let tr = Track::open(&out).unwrap();
    assert_eq!((tr.frame_count, tr.gaussian_count, tr.fps), (3, 10, 25.0));
    assert_eq!(tr.frame(2).unwrap().means[4], [4.0, 2.0, 0.0]);
    // A frame with another Gaussian count is refused, naming the file.
    let mut c = gs_core::GaussianCloud::with_capacity(1, 0);
    c.push([0.0; 3], [1.0, 0.0, 0.0, 0.0], [-3.0; 3], 1.0, &[0.1, 0.2, 0.3]);
    gs_core::write_scene(&seq.join("00000003.ply"), &c).unwrap();
    let o = aha(&["pose", "--ply-sequence", p(&seq), "--out", p(&dir.join("bad.bin"))]);
    assert!(!o.status.success() && text(&o).contains("00000003.ply"), "{}", text(&o));
    assert!(!dir.join("bad.bin").exists());
}

#[test]
fn fit_pose_correction_from_the_shell() {
    let dir = aha_testkit::scratch_dir("cli-fit-correction");
    let avatar = dir.join("avatar.bin");
    assert!(aha(&["avatar", "--default", "--count", "600", "--out", p(&avatar)]).status.success());
    let motion = dir.join("motion.npz");
    write_motion(&walk(40, joint_names(BodyKind::Smpl, 24)), &motion);
    let track = dir.join("train.bin");
    assert!(aha(&["pose", "--avatar", p(&avatar), "--motion", p(&motion), "--out", p(&track)]).status.success());
    let fitted = dir.join("avatar_pc.bin");
    let o = aha(&[
        "avatar",
        "fit-pose-correction",
        "--avatar",
        p(&avatar),
        "--frames",
        p(&track),
        "--motion",
        p(&motion),
        "--out",
        p(&fitted),
        "--components",
        "10",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    let a = gs_avatar::avatar::Avatar::read(&fitted).unwrap();
    let c = a.correction.as_ref().expect("a correction");
    assert_eq!(c.components(), 10);
    // The training frames are plain LBS, so the fitted offsets are (numerically) zero.
    assert!(c.bias.iter().chain(&c.offsets).all(|v| v.abs() < 1e-5), "offsets should vanish");
    let o = aha(&[
        "avatar",
        "fit-pose-correction",
        "--avatar",
        p(&avatar),
        "--frames",
        p(&track),
        "--motion",
        p(&motion),
        "--out",
        p(&fitted),
        "--components",
        "30",
    ]);
    assert!(!o.status.success() && text(&o).contains("30"), "{}", text(&o));
    let short = dir.join("short.npz");
    write_motion(&walk(5, joint_names(BodyKind::Smpl, 24)), &short);
    let o =
        aha(&["avatar", "fit-pose-correction", "--avatar", p(&avatar), "--frames", p(&track), "--motion", p(&short), "--out", p(&fitted)]);
    assert!(!o.status.success() && text(&o).contains("frames"), "{}", text(&o));
}

#[test]
fn view_dependent_colour_turns_with_the_body() {
    let dir = aha_testkit::scratch_dir("cli-pose-sh");
    let body = gs_avatar::BodyModel::default_body();
    let mut avatar = gs_avatar::avatar::default_avatar(&body, 300, 4).unwrap();
    avatar.gaussians.set_sh_degree(1);
    for (i, v) in avatar.gaussians.sh.iter_mut().enumerate() {
        if i % 12 >= 3 {
            *v = ((i as f32) * 0.37).sin() * 0.3;
        }
    }
    let path = dir.join("avatar_sh1.bin");
    avatar.write(&path, &[]).unwrap();
    // One frame: the whole body turned 90° about z.
    let names = joint_names(BodyKind::Smpl, 24);
    let mut m = walk(1, names);
    m.poses[0] = [0.0, 0.0, std::f64::consts::FRAC_PI_2];
    m.trans[0] = [0.0; 3];
    let motion = dir.join("turn.npz");
    write_motion(&m, &motion);
    let track = dir.join("posed.bin");
    let o = aha(&["pose", "--avatar", p(&path), "--motion", p(&motion), "--out", p(&track)]);
    assert!(o.status.success(), "{}", text(&o));
    let cloud = Track::open(&track).unwrap().frame_cloud(0).unwrap();
    let r = glam::DMat3::from_rotation_z(std::f64::consts::FRAC_PI_2);
    for i in 0..avatar.len() {
        let d = DVec3::new(0.3, -0.8, 0.5).normalize();
        let before = gs_core::sh::eval_colour(avatar.gaussians.sh_of(i), 1, d.to_array());
        let after = gs_core::sh::eval_colour(cloud.sh_of(i), 1, (r * d).to_array());
        for c in 0..3 {
            assert!((before[c] - after[c]).abs() < 1e-4, "Gaussian {i}: {before:?} vs {after:?}");
        }
    }
}

#[test]
fn binding_to_a_shaped_smpl_body() {
    let model_path = aha_testkit::shared_or_skip!("golden/smpl/synthetic_smpl_model.npz");
    let dir = aha_testkit::scratch_dir("cli-avatar-betas");
    let body = gs_avatar::BodyModel::load_npz(&model_path).unwrap();
    let betas = [1.5, -0.8, 0.3];
    let shaped = body.shaped_vertices(&betas).unwrap();
    let mut c = gs_core::GaussianCloud::with_capacity(shaped.len() / 10, 0);
    for v in shaped.iter().step_by(10) {
        c.push(v.as_vec3().to_array(), [1.0, 0.0, 0.0, 0.0], [-4.0; 3], 2.0, &[0.1, 0.2, 0.3]);
    }
    let ply = dir.join("canonical.ply");
    gs_core::write_scene(&ply, &c).unwrap();
    let out = dir.join("avatar.bin");
    let o = aha(&["avatar", "--gaussians", p(&ply), "--body", p(&model_path), "--betas", "1.5,-0.8,0.3", "--out", p(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    let a = gs_avatar::avatar::Avatar::read(&out).unwrap();
    let want = body.shaped_joints(&betas).unwrap();
    for (got, want) in a.rest_joints.iter().zip(&want) {
        assert!((*got - *want).length() < 1e-9);
    }
    assert!((a.rest_joints[0] - body.rest_joints[0]).length() > 1e-4, "the betas moved the joints");
    // The default body has no shape space.
    let o = aha(&["avatar", "--gaussians", p(&ply), "--body", "default", "--betas", "0.5", "--out", p(&out)]);
    assert!(!o.status.success() && text(&o).contains("betas"), "{}", text(&o));
}
