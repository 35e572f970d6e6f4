//! SMPL parity: the synthetic SMPL-layout model posed like the reference `smplx` package.

use glam::DVec3;
use gs_avatar::{BodyKind, BodyModel, BodyPose, axis_angle_to_matrix};

#[test]
fn synthetic_smpl_bodies_match_smplx() {
    let model_path = aha_testkit::shared_or_skip!("golden/smpl/synthetic_smpl_model.npz");
    let golden_path = aha_testkit::shared_or_skip!("golden/smpl/synthetic_smpl_golden.npz");
    let model = BodyModel::load_npz(&model_path).unwrap();
    assert_eq!((model.kind, model.joint_count(), model.vertex_count()), (BodyKind::Smpl, 24, 6890));
    assert_eq!(model.parents, [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21]);
    let g = aha_testkit::read_npz(&golden_path);
    let n = g["betas"].shape[0];
    let (mut ej, mut ev) = (0.0f64, 0.0f64);
    for b in 0..n {
        let betas = g["betas"].data[b * 10..(b + 1) * 10].to_vec();
        let aa = |s: &[f64]| axis_angle_to_matrix(DVec3::new(s[0], s[1], s[2]));
        let mut rotations = vec![aa(&g["global_orient"].data[b * 3..b * 3 + 3])];
        for k in 0..23 {
            rotations.push(aa(&g["body_pose"].data[b * 69 + k * 3..b * 69 + k * 3 + 3]));
        }
        let t = &g["transl"].data[b * 3..b * 3 + 3];
        let posed = model.pose(&BodyPose { betas, rotations, translation: DVec3::new(t[0], t[1], t[2]) }).unwrap();
        for (k, jp) in posed.joints.iter().enumerate() {
            for c in 0..3 {
                ej = ej.max((jp[c] - g["joints"].data[(b * 24 + k) * 3 + c]).abs());
            }
        }
        for (k, vp) in posed.vertices.iter().enumerate() {
            for c in 0..3 {
                ev = ev.max((vp[c] - g["vertices"].data[(b * 6890 + k) * 3 + c]).abs());
            }
        }
    }
    eprintln!("SMPL parity over {n} bodies: joints max abs error {ej:.2e}, vertices {ev:.2e}");
    assert!(ej <= 1e-5 && ev <= 1e-5, "joints {ej}, vertices {ev}");
}
