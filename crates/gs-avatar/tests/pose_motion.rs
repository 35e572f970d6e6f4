//! A motion driving an avatar through the library: joints matched by name (a 22-joint DART motion on the 24-joint
//! default avatar), every frame written as a track equal to posing frame by frame, the placement applied, and the
//! errors that name the joints.

use glam::{DQuat, DVec3};
use gs_avatar::BodyModel;
use gs_avatar::avatar::default_avatar;
use gs_avatar::pose::{JointMap, PoseError, pose_motion};
use gs_core::motion::{Motion, SMPL_JOINTS, SMPL_PARENTS};
use gs_core::{Similarity, Track};

fn body_motion(frames: usize) -> Motion {
    let j = 22;
    let mut poses = Vec::new();
    for t in 0..frames {
        for k in 0..j {
            let a = 0.05 * (t + 1) as f64;
            poses.push([a * (k as f64).sin(), a * 0.5, -a * (k as f64).cos()]);
        }
    }
    Motion {
        fps: 30.0,
        joint_names: SMPL_JOINTS[..j].iter().map(|s| s.to_string()).collect(),
        parents: Some(SMPL_PARENTS[..j].to_vec()),
        poses,
        trans: (0..frames).map(|t| [0.1 * t as f64, 0.0, 0.02]).collect(),
        betas: vec![0.0; 10],
        gender: "male".into(),
        joints: None,
        contacts: None,
        actions: None,
        steps: None,
    }
}

#[test]
fn a_body_motion_poses_the_default_avatar_frame_by_frame() {
    let avatar = default_avatar(&BodyModel::default_body(), 2000, 3).unwrap();
    let motion = body_motion(4);
    let map = JointMap::new(&avatar, &motion).unwrap();
    assert_eq!(map.resting_leaves, ["left_hand", "right_hand"]);
    assert_eq!(map.ignored, 0);
    let dir = aha_testkit::scratch_dir("avatar-pose-motion");
    let out = dir.join("posed.bin");
    pose_motion(&avatar, &motion, &map, None, &[], &out).unwrap();
    let track = Track::open(&out).unwrap();
    assert_eq!((track.frame_count, track.gaussian_count), (4, 2000));
    for t in [0, 3] {
        let want = avatar.pose_with(&map.rotations(&motion, t), DVec3::from(motion.trans[t]));
        assert_eq!(track.frame(t).unwrap().means, want.means, "frame {t}");
    }
    // Placed in a scene: every mean goes through the similarity.
    let place = Similarity::new(DQuat::from_rotation_x(1.2), 2.5, DVec3::new(1.0, -2.0, 0.5));
    let placed = dir.join("placed.bin");
    pose_motion(&avatar, &motion, &map, Some(&place), &[], &placed).unwrap();
    let (a, b) = (track.frame(2).unwrap().means, Track::open(&placed).unwrap().frame(2).unwrap().means);
    for (p, q) in a.iter().zip(&b).step_by(97) {
        let want = place.apply_point(DVec3::from(p.map(f64::from)));
        assert!((want - DVec3::from(q.map(f64::from))).length() < 1e-4, "{want} vs {q:?}");
    }
}

#[test]
fn skeletons_that_do_not_match_are_errors_naming_the_joints() {
    let avatar = default_avatar(&BodyModel::default_body(), 200, 1).unwrap();
    // A renamed inner joint: not a leaf the avatar can leave at rest.
    let mut renamed = body_motion(2);
    renamed.joint_names[3] = "torso".into();
    let e = JointMap::new(&avatar, &renamed).unwrap_err();
    assert!(matches!(&e, PoseError::MissingJoints { missing, .. } if missing.contains(&"spine1".to_string())), "{e}");
    assert!(e.to_string().contains("spine1") && e.to_string().contains("torso"), "{e}");
    // The same names under other parents.
    let mut reparented = body_motion(2);
    reparented.parents.as_mut().unwrap()[4] = 2;
    let e = JointMap::new(&avatar, &reparented).unwrap_err().to_string();
    assert!(e.contains("left_knee") && e.contains("different parents"), "{e}");
    // No frames: an error, and no file.
    let empty = body_motion(0);
    let map = JointMap::new(&avatar, &empty).unwrap();
    let out = aha_testkit::scratch_dir("avatar-pose-empty").join("posed.bin");
    assert!(matches!(pose_motion(&avatar, &empty, &map, None, &[], &out), Err(PoseError::NoFrames)));
    assert!(!out.exists());
}
