//! The linear pose-dependent correction on a synthetic avatar with a known pose-dependent bulge: held-out poses are
//! reproduced much better with it than without, and out-of-distribution poses stay bounded.

use glam::{DMat3, DVec3};
use gs_avatar::avatar::default_avatar;
use gs_avatar::body::skinning_transforms;
use gs_avatar::correction::{PoseCorrection, TrainingFrame, pose_feature};
use gs_avatar::{BodyModel, axis_angle_to_matrix};

struct Rng(u64);
impl Rng {
    fn f(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
}

/// The joints whose bending makes the bulge: knees and elbows.
const BENDING: [usize; 4] = [4, 5, 18, 19];

/// Poses that bend the knees and elbows (mostly about their hinge axis) by up to `amp` radians.
fn random_pose(rng: &mut Rng, joints: usize, amp: f64) -> Vec<DMat3> {
    (0..joints)
        .map(|j| {
            if BENDING.contains(&j) {
                axis_angle_to_matrix(DVec3::new(rng.f(), rng.f() * 0.2, rng.f() * 0.2) * amp)
            } else {
                DMat3::IDENTITY
            }
        })
        .collect()
}

#[test]
fn correction_reproduces_a_known_bulge_and_stays_bounded() {
    let body = BodyModel::default_body();
    let avatar = default_avatar(&body, 3000, 5).unwrap();
    let j = body.joint_count();
    let g = avatar.len();
    let canonical: Vec<DVec3> = avatar.gaussians.positions.iter().map(|p| DVec3::from(p.map(f64::from))).collect();
    // Ground truth: offsets linear in the pose feature (up to ~2 cm), like SMPL's pose blend shapes.
    let mut rng = Rng(99);
    let d = 9 * (j - 1);
    // Each Gaussian bulges with one knee or elbow: offsets linear in that joint's 9 feature values.
    let mut truth = vec![0.0; g * 3 * d];
    for i in 0..g {
        let jb = BENDING[(rng.f().abs() * 4.0) as usize % 4];
        for c in 0..3 {
            for k in 0..9 {
                truth[(i * 3 + c) * d + (jb - 1) * 9 + k] = rng.f() * 0.01;
            }
        }
    }
    let true_offsets = |rot: &[DMat3]| -> Vec<DVec3> {
        let f = pose_feature(rot);
        (0..g).map(|i| DVec3::from([0, 1, 2].map(|c| (0..d).map(|k| truth[(i * 3 + c) * d + k] * f[k]).sum::<f64>()))).collect()
    };
    let observe = |rot: &[DMat3]| -> TrainingFrame {
        let transforms = skinning_transforms(&avatar.parents, &avatar.rest_joints, rot, DVec3::ZERO);
        let blended = avatar.blended_maps(&transforms);
        let off = true_offsets(rot);
        let posed_means = (0..g).map(|i| blended[i].0 * (canonical[i] + off[i]) + blended[i].1).collect();
        TrainingFrame { rotations: rot.to_vec(), posed_means, blended }
    };
    let train: Vec<TrainingFrame> = (0..120).map(|_| observe(&random_pose(&mut rng, j, 0.8))).collect();
    let corr = PoseCorrection::fit(&canonical, &train, 15, 1e-3).unwrap();
    assert_eq!(corr.components(), 15);
    // Held-out poses from the same distribution.
    let (mut with, mut without) = (0.0f64, 0.0f64);
    for _ in 0..20 {
        let rot = random_pose(&mut rng, j, 0.8);
        let t = true_offsets(&rot);
        let p = corr.offsets_for(&rot);
        for i in 0..g {
            with += (p[i] - t[i]).length_squared();
            without += t[i].length_squared();
        }
    }
    let (with, without) = ((with / (20.0 * g as f64)).sqrt(), (without / (20.0 * g as f64)).sqrt());
    eprintln!("held-out RMS offset error: {with:.5} m with the correction, {without:.5} m without");
    assert!(with < 0.25 * without, "with {with}, without {without}");
    // An out-of-distribution pose (3 rad bends everywhere) gives offsets no larger than the clipped range allows.
    let wild: Vec<DMat3> = (0..j).map(|k| axis_angle_to_matrix(DVec3::new(3.0, -2.0, 1.0 + k as f64 * 0.1))).collect();
    let c = corr.coefficients(&wild);
    assert!(c.iter().zip(&corr.sigma).all(|(x, s)| x.abs() <= 2.0 * s + 1e-12));
    let worst = corr.offsets_for(&wild).iter().map(|o| o.length()).fold(0.0, f64::max);
    let train_max = train.iter().map(|f| corr.offsets_for(&f.rotations).iter().map(|o| o.length()).fold(0.0, f64::max)).fold(0.0, f64::max);
    assert!(worst < 3.0 * train_max.max(1e-3), "OOD offset {worst} vs training {train_max}");
    // Stored in the avatar and applied by pose_with.
    let mut with_corr = avatar.clone();
    with_corr.correction = Some(corr.clone());
    let dir = aha_testkit::scratch_dir("pose-correction");
    with_corr.write(&dir.join("a.bin"), &[]).unwrap();
    let back = gs_avatar::avatar::Avatar::read(&dir.join("a.bin")).unwrap();
    assert_eq!(back.correction.as_ref(), Some(&corr));
    let rot = random_pose(&mut rng, j, 0.8);
    let obs = observe(&rot);
    let posed = back.pose_with(&rot, DVec3::ZERO);
    let err = posed.means.iter().zip(&obs.posed_means).map(|(a, b)| (DVec3::from(a.map(f64::from)) - *b).length()).fold(0.0, f64::max);
    let err_plain = avatar
        .pose_with(&rot, DVec3::ZERO)
        .means
        .iter()
        .zip(&obs.posed_means)
        .map(|(a, b)| (DVec3::from(a.map(f64::from)) - *b).length())
        .fold(0.0, f64::max);
    assert!(err < 0.5 * err_plain, "posed error {err} with, {err_plain} without");
}
