//! Avatars: the default avatar, binding rules, avatar.bin round trips and refusals, and posing invariants.

use glam::{DMat3, DVec3};
use gs_avatar::avatar::{Avatar, BindingRule, Region, default_avatar, region_of, weights_at};
use gs_avatar::{BodyModel, BodyPose, axis_angle_to_matrix};

fn cov(q: [f32; 4], ls: [f32; 3]) -> DMat3 {
    let r = DMat3::from_quat(glam::DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64).normalize());
    let s = DMat3::from_diagonal(DVec3::new(ls[0] as f64, ls[1] as f64, ls[2] as f64).exp());
    r * s * s * r.transpose()
}

#[test]
fn the_default_avatar_covers_the_body_with_coloured_discs() {
    let body = BodyModel::default_body();
    let a = default_avatar(&body, 45_000, 0).unwrap();
    assert_eq!(a.len(), 45_000);
    assert!(a.gaussians.invalid_entries().is_empty());
    // Discs: the normal axis is much thinner than the tangent axes, which are about the sample spacing.
    for ls in a.gaussians.log_scales.iter().take(100) {
        assert!(ls[2] < ls[0] - 1.5 && (ls[0] - ls[1]).abs() < 1e-6);
        assert!((0.002..0.01).contains(&ls[0].exp()), "tangent σ {}", ls[0].exp());
    }
    // Every region is present.
    let colours: Vec<[f32; 3]> = a
        .gaussians
        .sh
        .chunks_exact(3)
        .map(|c| c.iter().map(|&d| gs_core::sh::dc_to_colour(d)).collect::<Vec<_>>().try_into().unwrap())
        .collect();
    for r in [Region::Skin, Region::Hair, Region::Shirt, Region::Trousers, Region::Shoes] {
        let want = r.colour();
        let n = colours.iter().filter(|c| (0..3).all(|k| (c[k] - want[k]).abs() < 0.05)).count();
        assert!(n > 300, "{r:?}: {n} Gaussians");
    }
    // Shoes are at the bottom, hair at the top.
    let z_of = |r: Region| {
        let zs: Vec<f32> = a
            .gaussians
            .positions
            .iter()
            .zip(&colours)
            .filter(|(_, c)| (0..3).all(|k| (c[k] - r.colour()[k]).abs() < 0.05))
            .map(|(p, _)| p[2])
            .collect();
        zs.iter().sum::<f32>() / zs.len() as f32
    };
    assert!(z_of(Region::Shoes) < 0.15 && z_of(Region::Hair) > 1.5);
    // Seeded: the same seed gives the same avatar, another seed another one.
    assert_eq!(default_avatar(&body, 1000, 7).unwrap().gaussians, default_avatar(&body, 1000, 7).unwrap().gaussians);
    assert_ne!(default_avatar(&body, 1000, 7).unwrap().gaussians, default_avatar(&body, 1000, 8).unwrap().gaussians);
    assert!(default_avatar(&body, 0, 0).is_err());
}

#[test]
fn face_binding_at_vertices_equals_vertex_binding() {
    let body = BodyModel::default_body();
    let j = body.joint_count();
    let pts: Vec<DVec3> = body.v_template.iter().step_by(97).copied().collect();
    let face = weights_at(&body, &pts, BindingRule::NearestFace).unwrap();
    let vert = weights_at(&body, &pts, BindingRule::NearestVertex).unwrap();
    for (k, (f, v)) in face.iter().zip(&vert).enumerate() {
        let d = f.iter().zip(v).map(|(a, b)| (a - b).abs()).fold(0.0f64, f64::max);
        assert!(d < 1e-9, "point {k}: weights differ by {d}");
        // The shipped weights are f32, so rows sum to 1 within f32 rounding.
        assert!((f.iter().sum::<f64>() - 1.0).abs() < 1e-6 && f.len() == j);
    }
    // Between two vertices of a triangle the face rule interpolates.
    let f0 = body.faces[1234];
    let (a, b) = (body.v_template[f0[0] as usize], body.v_template[f0[1] as usize]);
    let mid = weights_at(&body, &[(a + b) * 0.5], BindingRule::NearestFace).unwrap().remove(0);
    for (k, m) in mid.iter().enumerate() {
        let want = 0.5 * (body.weights[f0[0] as usize * j + k] + body.weights[f0[1] as usize * j + k]);
        assert!((m - want).abs() < 1e-6);
    }
    assert_eq!(
        region_of(
            &body,
            body.rest_joints[15] + DVec3::new(0.0, 0.0, 0.1),
            &body.weights[..j].iter().enumerate().map(|(i, _)| if i == 15 { 1.0 } else { 0.0 }).collect::<Vec<_>>()
        ),
        Region::Hair
    );
}

#[test]
fn avatar_files_round_trip_and_bad_ones_are_refused() {
    let dir = aha_testkit::scratch_dir("avatar-file");
    let path = dir.join("avatar.bin");
    let a = default_avatar(&BodyModel::default_body(), 2000, 3).unwrap();
    a.write(&path, &[]).unwrap();
    let b = Avatar::read(&path).unwrap();
    assert_eq!(a.gaussians, b.gaussians);
    assert_eq!(a.skin, b.skin);
    assert_eq!((a.joint_names.clone(), a.parents.clone(), a.rest_joints.clone()), (b.joint_names, b.parents, b.rest_joints));
    // A track is not an avatar; a truncated file is not one either.
    let bytes = std::fs::read(&path).unwrap();
    std::fs::write(&path, &bytes[..bytes.len() - 100]).unwrap();
    assert!(Avatar::read(&path).is_err());
    // Point a skin joint past the skeleton.
    std::fs::write(&path, &bytes).unwrap();
    let t = gs_core::Artifact::open(&path).unwrap().tensor("skin_joints").unwrap().clone();
    let mut forged = bytes.clone();
    forged[t.start as usize..t.start as usize + 4].copy_from_slice(&99u32.to_le_bytes());
    std::fs::write(&path, &forged).unwrap();
    let e = Avatar::read(&path).unwrap_err().to_string();
    assert!(e.contains("Gaussian 0") && e.contains("invalid"), "{e}");
}

#[test]
fn posing_the_default_avatar() {
    let body = BodyModel::default_body();
    let a = default_avatar(&body, 5000, 1).unwrap();
    // Rest pose: identity.
    let rest = a.pose(&body.skinning_transforms(&body.rest_joints, &body.rest_rotations(), DVec3::ZERO));
    for i in 0..a.len() {
        for c in 0..3 {
            assert!((rest.means[i][c] - a.gaussians.positions[i][c]).abs() < 1e-6);
            assert!((rest.log_scales[i][c] - a.gaussians.log_scales[i][c]).abs() < 1e-5);
        }
        let dot: f32 = (0..4).map(|k| rest.rotations[i][k] * a.gaussians.rotations[i][k]).sum();
        assert!(dot.abs() > 1.0 - 1e-5);
    }
    // A pure root rotation rotates every covariance exactly.
    let root = axis_angle_to_matrix(DVec3::new(0.0, 0.0, 2.0));
    let mut rots = body.rest_rotations();
    rots[0] = root;
    let posed = a.pose(&body.skinning_transforms(&body.rest_joints, &rots, DVec3::new(1.0, 2.0, 0.0)));
    for i in (0..a.len()).step_by(13) {
        let want = root * cov(a.gaussians.rotations[i], a.gaussians.log_scales[i]) * root.transpose();
        let got = cov(posed.rotations[i], posed.log_scales[i]);
        let err = (want - got).to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!(err < 1e-5 * want.to_cols_array().iter().fold(0.0f64, |m, v| m.max(v.abs())));
    }
    // Gaussians follow the skinned mesh: a bent knee moves the shin Gaussians with the shin vertices.
    let mut rots = body.rest_rotations();
    rots[4] = axis_angle_to_matrix(DVec3::new(1.5, 0.0, 0.0));
    let mesh = body.pose(&BodyPose { betas: vec![], rotations: rots.clone(), translation: DVec3::ZERO }).unwrap();
    let g = a.pose(&mesh.skinning);
    let ankle = mesh.joints[7];
    let moved_near_ankle = g.means.iter().filter(|m| (DVec3::from(m.map(f64::from)) - ankle).length() < 0.08).count();
    assert!(moved_near_ankle > 20, "the left shin's Gaussians moved with the left ankle ({moved_near_ankle})");
}
