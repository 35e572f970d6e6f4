//! Gaussian LBS on a real skinned body (the synthetic SMPL-layout model in ../shared, 4 weights per vertex):
//! the rest pose is the identity, a root rotation rotates every covariance exactly, and Gaussians placed at the
//! vertices follow mesh LBS.

use glam::{DMat3, DVec3};
use gs_avatar::lbs::{SkinBinding, pose_gaussians};
use gs_avatar::{BodyModel, BodyPose, axis_angle_to_matrix};

struct Fixture {
    model: BodyModel,
    means: Vec<[f32; 3]>,
    rotations: Vec<[f32; 4]>,
    log_scales: Vec<[f32; 3]>,
    skin: Vec<SkinBinding>,
}

fn fixture() -> Option<Fixture> {
    let path = aha_testkit::shared_file("golden/smpl/synthetic_smpl_model.npz")?;
    let model = BodyModel::load_npz(&path).unwrap();
    let j = model.joint_count();
    let means: Vec<[f32; 3]> = model.v_template.iter().map(|v| v.as_vec3().to_array()).collect();
    let n = means.len();
    let rotations: Vec<[f32; 4]> = (0..n)
        .map(|i| {
            let q = glam::DQuat::from_axis_angle(DVec3::new(1.0, (i % 7) as f64, 0.5).normalize(), i as f64 * 0.37);
            [q.w as f32, q.x as f32, q.y as f32, q.z as f32]
        })
        .collect();
    let log_scales = (0..n).map(|i| [-4.0 + (i % 3) as f32 * 0.3, -4.5, -6.0]).collect();
    let skin = (0..n).map(|i| SkinBinding::from_dense(&model.weights[i * j..(i + 1) * j])).collect();
    Some(Fixture { model, means, rotations, log_scales, skin })
}

type Posed = (Vec<[f32; 3]>, Vec<[f32; 4]>, Vec<[f32; 3]>);

fn pose(f: &Fixture, transforms: &[(DMat3, DVec3)]) -> Posed {
    let n = f.means.len();
    let (mut m, mut r, mut s) = (vec![[0.0; 3]; n], vec![[0.0; 4]; n], vec![[0.0; 3]; n]);
    pose_gaussians(&f.means, &f.rotations, &f.log_scales, &f.skin, transforms, &mut m, &mut r, &mut s);
    (m, r, s)
}

fn cov(q: [f32; 4], ls: [f32; 3]) -> DMat3 {
    let r = DMat3::from_quat(glam::DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64).normalize());
    let s = DMat3::from_diagonal(DVec3::new(ls[0] as f64, ls[1] as f64, ls[2] as f64).exp());
    r * s * s * r.transpose()
}

#[test]
fn rest_pose_is_the_identity() {
    let f = aha_testkit::shared_or_skip!(fixture());
    let rest = f.model.skinning_transforms(&f.model.rest_joints, &f.model.rest_rotations(), DVec3::ZERO);
    let (m, r, s) = pose(&f, &rest);
    for i in 0..f.means.len() {
        for c in 0..3 {
            assert!((m[i][c] - f.means[i][c]).abs() < 1e-6);
            assert!((s[i][c] - f.log_scales[i][c]).abs() < 1e-6);
        }
        let dot: f32 = (0..4).map(|k| r[i][k] * f.rotations[i][k]).sum();
        assert!(dot.abs() > 1.0 - 1e-6);
    }
}

#[test]
fn a_root_rotation_rotates_every_covariance_exactly() {
    let f = aha_testkit::shared_or_skip!(fixture());
    let root = axis_angle_to_matrix(DVec3::new(0.4, -1.1, 0.7));
    let mut rots = f.model.rest_rotations();
    rots[0] = root;
    let tr = DVec3::new(0.5, -0.2, 1.0);
    let transforms = f.model.skinning_transforms(&f.model.rest_joints, &rots, tr);
    let (m, r, s) = pose(&f, &transforms);
    let j0 = f.model.rest_joints[0];
    for i in (0..f.means.len()).step_by(7) {
        let want = root * cov(f.rotations[i], f.log_scales[i]) * root.transpose();
        let err = (cov(r[i], s[i]) - want).to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs()));
        assert!(err < 1e-6 * want.to_cols_array().iter().fold(0.0f64, |a, v| a.max(v.abs())), "Gaussian {i}: {err}");
        let mu = DVec3::from(f.means[i].map(f64::from));
        let want_mu = root * (mu - j0) + j0 + tr;
        assert!((DVec3::from(m[i].map(f64::from)) - want_mu).length() < 1e-5);
    }
}

#[test]
fn gaussians_at_the_vertices_follow_mesh_lbs() {
    let f = aha_testkit::shared_or_skip!(fixture());
    let mut rotations = f.model.rest_rotations();
    for (k, r) in rotations.iter_mut().enumerate() {
        *r = axis_angle_to_matrix(DVec3::new((k as f64 * 0.7).sin(), (k as f64 * 1.3).cos(), 0.3) * 0.4);
    }
    // Mesh LBS without pose blend shapes, which only the mesh has.
    let mut no_blend = f.model.clone();
    no_blend.posedirs = None;
    let posed = no_blend.pose(&BodyPose { betas: vec![], rotations, translation: DVec3::new(0.1, 0.2, 0.3) }).unwrap();
    let (m, _, s) = pose(&f, &posed.skinning);
    let mut max_err = 0.0f64;
    for (i, v) in posed.vertices.iter().enumerate() {
        max_err = max_err.max((DVec3::from(m[i].map(f64::from)) - *v).length());
        assert!(s[i].iter().all(|x| x.is_finite()));
    }
    assert!(max_err < 1e-5, "max distance to the skinned vertices {max_err}");
}
