//! BVH import and retargeting onto the default body, against the BVH's own forward kinematics, on the shipped CMU
//! clips (`../shared/data/mocap/cmu`).

use glam::DVec3;
use gs_avatar::BodyModel;
use gs_avatar::retarget::{RetargetOptions, cmu_joint_map, retarget_cmu};
use gs_core::bvh::Bvh;

struct Clip {
    file: String,
    fps: f64,
    frames: usize,
    tpose: bool,
    category: String,
}

fn manifest() -> Option<(std::path::PathBuf, Vec<Clip>)> {
    let dir = aha_testkit::shared_file("data/mocap/cmu")?;
    let text = std::fs::read_to_string(dir.join("MANIFEST.md")).ok()?;
    let clips = text
        .lines()
        .filter(|l| l.starts_with("| ") && l.contains(".bvh.gz"))
        .map(|l| {
            let c: Vec<&str> = l.split('|').map(str::trim).collect();
            Clip {
                file: c[1].into(),
                category: c[3].into(),
                fps: c[5].parse().unwrap(),
                frames: c[6].parse().unwrap(),
                tpose: c[7] == "yes",
            }
        })
        .collect();
    Some((dir, clips))
}

#[test]
fn every_cmu_clip_reads_with_the_manifest_frame_count() {
    let (dir, clips) = aha_testkit::shared_or_skip!(manifest());
    assert!(clips.len() > 200);
    for c in &clips {
        let b = Bvh::read(&dir.join(&c.file)).unwrap();
        assert_eq!(b.frame_count(), c.frames, "{}", c.file);
        assert_eq!(b.joints.len(), 31, "{}", c.file);
        cmu_joint_map(&b).unwrap_or_else(|e| panic!("{}: {e}", c.file));
    }
}

/// Angle in degrees between two directions.
fn angle(a: DVec3, b: DVec3) -> f64 {
    a.normalize().dot(b.normalize()).clamp(-1.0, 1.0).acos().to_degrees()
}

#[test]
fn retargeted_bones_follow_the_capture() {
    let (dir, clips) = aha_testkit::shared_or_skip!(manifest());
    let body = BodyModel::default_body();
    // A walk (MotionBuilder names, T-pose frame), a sit, and a clip with the other naming.
    let wanted: Vec<&Clip> = ["02_01.bvh.gz"]
        .iter()
        .filter_map(|f| clips.iter().find(|c| c.file == *f))
        .chain(clips.iter().find(|c| c.category == "sit-stand"))
        .chain(clips.iter().find(|c| {
            !c.file.is_empty() && {
                let b = Bvh::read(&dir.join(&c.file)).unwrap();
                b.joints[0].name != "Hips"
            }
        }))
        .collect();
    assert_eq!(wanted.len(), 3);
    let pairs = [
        ("left_hip", "left_knee", "LeftUpLeg", "LeftLeg"),
        ("left_knee", "left_ankle", "LeftLeg", "LeftFoot"),
        ("right_knee", "right_ankle", "RightLeg", "RightFoot"),
        ("spine2", "spine3", "Spine", "Spine1"),
        ("left_shoulder", "left_elbow", "LeftArm", "LeftForeArm"),
        ("right_elbow", "right_wrist", "RightForeArm", "RightHand"),
        ("left_ankle", "left_foot", "LeftFoot", "LeftToeBase"),
    ];
    for c in wanted {
        let mut b = Bvh::read(&dir.join(&c.file)).unwrap();
        if c.tpose {
            b.drop_frames(1);
        }
        let opts = RetargetOptions { source_fps: Some(c.fps), ..RetargetOptions::default() };
        let m = retarget_cmu(&b, &body, &opts).unwrap();
        let step = c.fps / 30.0;
        assert_eq!(m.frame_count(), ((b.frame_count() - 1) as f64 / step).floor() as usize + 1, "{}", c.file);
        let joints = m.joints.as_ref().unwrap();
        let map = cmu_joint_map(&b).unwrap();
        let bvh_index = |name: &str| {
            let k = gs_avatar::retarget::CMU_JOINTS.iter().position(|j| j.0 == name).unwrap();
            map.iter().position(|&m| m == k).unwrap()
        };
        let body_index = |name: &str| m.joint_names.iter().position(|n| n == name).unwrap();
        let mut worst = 0.0f64;
        for k in 0..m.frame_count() {
            let f = (k as f64 * step).round() as usize;
            let fk = b.forward_kinematics(Some(f));
            let z_up = |v: DVec3| DVec3::new(v.x, -v.z, v.y);
            for (a, bb, ca, cb) in pairs {
                let body_dir = DVec3::from(joints[k * 22 + body_index(bb)]) - DVec3::from(joints[k * 22 + body_index(a)]);
                let cmu_dir = z_up(fk[bvh_index(cb)].1 - fk[bvh_index(ca)].1);
                worst = worst.max(angle(body_dir, cmu_dir));
            }
        }
        // Pelvis height and the floor: a standing adult's pelvis is about 0.9 m up; the lowest foot contact is 0.
        let pelvis: Vec<f64> = (0..m.frame_count()).map(|k| joints[k * 22][2]).collect();
        let lowest_foot = (0..m.frame_count())
            .map(|k| [7usize, 8, 10, 11].iter().map(|&j| joints[k * 22 + j][2]).fold(f64::INFINITY, f64::min))
            .fold(f64::INFINITY, f64::min);
        let speed = {
            let (a, z) = (DVec3::from(m.trans[0]), DVec3::from(m.trans[m.frame_count() - 1]));
            (z - a).truncate().length() / ((m.frame_count() - 1) as f64 / 30.0)
        };
        eprintln!(
            "{} ({}): {} frames at 30 fps, worst bone direction {worst:.3}°, pelvis z {:.2}..{:.2} m, lowest foot joint {lowest_foot:.3} m, mean xy speed {speed:.2} m/s",
            c.file,
            c.category,
            m.frame_count(),
            pelvis.iter().copied().fold(f64::INFINITY, f64::min),
            pelvis.iter().copied().fold(f64::NEG_INFINITY, f64::max)
        );
        assert!(worst < 3.0, "{}: bone directions off by {worst}°", c.file);
        assert!(lowest_foot > -0.05 && lowest_foot < 0.15, "{}: {lowest_foot}", c.file);
        if c.category == "walk" {
            assert!((0.5..2.0).contains(&speed), "{speed}");
            assert!(pelvis.iter().all(|z| (0.75..1.15).contains(z)), "{}", c.file);
        }
    }
}

#[test]
fn other_skeletons_are_refused_by_name() {
    let text = "HIERARCHY\nROOT a\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n End Site\n {\n  OFFSET 0 1 0\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.01\n0 0 0\n0 0 0\n";
    let b = Bvh::parse(text, std::path::Path::new("x.bvh")).unwrap();
    let e = retarget_cmu(&b, &BodyModel::default_body(), &RetargetOptions::default()).unwrap_err().to_string();
    assert!(e.contains("not the CMU 31-joint skeleton") && e.contains("joints: a"), "{e}");
}
