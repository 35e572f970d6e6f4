//! Importing a Habitat-GS canonical avatar whose canonical pose is not the rest pose: posing it reproduces
//! Habitat-GS's own LBS `Σ_j w_j (M_j · invBind_j) x`, and Gaussians bound to one bone land where the original did.

use glam::{DMat3, DVec3};
use gs_avatar::avatar::default_avatar;
use gs_avatar::import::import_habitat_npz;
use gs_avatar::{BodyModel, axis_angle_to_matrix};
use gs_core::npz::{NpyArray, NpyData, write_npz};

fn mat4(r: DMat3, t: DVec3) -> [f64; 16] {
    [
        r.x_axis.x, r.y_axis.x, r.z_axis.x, t.x, r.x_axis.y, r.y_axis.y, r.z_axis.y, t.y, r.x_axis.z, r.y_axis.z, r.z_axis.z, t.z, 0.0,
        0.0, 0.0, 1.0,
    ]
}

#[test]
fn a_da_pose_habitat_avatar_poses_like_habitat_gs() {
    let body = BodyModel::default_body();
    let j = body.joint_count();
    let avatar = default_avatar(&body, 3000, 2).unwrap();
    let n = avatar.len();
    // Canonical "da-pose": legs spread by ±0.5 rad.
    let mut cano = body.rest_rotations();
    cano[1] = axis_angle_to_matrix(DVec3::new(0.0, 0.5, 0.0));
    cano[2] = axis_angle_to_matrix(DVec3::new(0.0, -0.5, 0.0));
    let a_cano = body.skinning_transforms(&body.rest_joints, &cano, DVec3::ZERO);
    let canonical = avatar.pose(&a_cano);
    let inv: Vec<(DMat3, DVec3)> = a_cano.iter().map(|(r, t)| (r.inverse(), -(r.inverse() * *t))).collect();
    let dense: Vec<f64> = avatar
        .skin
        .iter()
        .flat_map(|b| {
            let mut row = vec![0.0; j];
            for k in 0..4 {
                row[b.joints[k] as usize] += b.weights[k] as f64;
            }
            row
        })
        .collect();
    let f = |v: Vec<f64>| NpyData::F64(v);
    let arrays = [
        ("means", NpyArray { shape: vec![n, 3], data: f(canonical.means.iter().flatten().map(|&x| x as f64).collect()) }),
        ("quats", NpyArray { shape: vec![n, 4], data: f(canonical.rotations.iter().flatten().map(|&x| x as f64).collect()) }),
        ("scales", NpyArray { shape: vec![n, 3], data: f(canonical.log_scales.iter().flatten().map(|&x| (x as f64).exp()).collect()) }),
        (
            "opacities",
            NpyArray {
                shape: vec![n, 1],
                data: f(avatar.gaussians.opacity_logits.iter().map(|&o| gs_core::cloud::sigmoid(o) as f64).collect()),
            },
        ),
        ("shs", NpyArray { shape: vec![n, 3], data: f(avatar.gaussians.sh.iter().map(|&x| x as f64).collect()) }),
        ("lbs_weights", NpyArray { shape: vec![n, j], data: f(dense) }),
        ("joints_inv_bind_matrix", NpyArray { shape: vec![j, 4, 4], data: f(inv.iter().flat_map(|(r, t)| mat4(*r, *t)).collect()) }),
    ];
    let dir = aha_testkit::scratch_dir("habitat-import");
    let path = dir.join("canonical_gs.npz");
    write_npz(std::fs::File::create(&path).unwrap(), &arrays, true).unwrap();
    let imported = import_habitat_npz(&path, &body).unwrap();
    assert_eq!(imported.len(), n);
    // Survives avatar.bin.
    imported.write(&dir.join("a.bin"), &[&path]).unwrap();
    let imported = gs_avatar::avatar::Avatar::read(&dir.join("a.bin")).unwrap();
    // Pose with a motion frame M.
    let mut rot = body.rest_rotations();
    rot[4] = axis_angle_to_matrix(DVec3::new(1.0, 0.0, 0.0));
    rot[16] = axis_angle_to_matrix(DVec3::new(0.0, 0.0, 0.8));
    let m = body.skinning_transforms(&body.rest_joints, &rot, DVec3::new(0.3, 0.0, 0.0));
    let posed = imported.pose_with(&rot, DVec3::new(0.3, 0.0, 0.0));
    let original = avatar.pose(&m);
    let (mut rigid, mut max_err) = (0, 0.0f64);
    for i in 0..n {
        // Habitat-GS's formula, directly.
        let b = &imported.skin[i];
        let x = DVec3::from(imported.gaussians.positions[i].map(f64::from));
        let mut want = DVec3::ZERO;
        for k in 0..4 {
            let (w, jj) = (b.weights[k] as f64, b.joints[k] as usize);
            let (ri, ti) = inv[jj];
            want += (m[jj].0 * (ri * x + ti) + m[jj].1) * w;
        }
        let got = DVec3::from(posed.means[i].map(f64::from));
        max_err = max_err.max((got - want).length());
        if b.weights[0] > 0.999 {
            rigid += 1;
            assert!((got - DVec3::from(original.means[i].map(f64::from))).length() < 1e-5, "a single-bone Gaussian moved elsewhere");
        }
    }
    assert!(max_err < 1e-5, "posed centres differ from Habitat-GS's LBS by {max_err}");
    assert!(rigid > 100, "{rigid} single-bone Gaussians checked");
    // A body with another joint count is refused, naming the array.
    let mut smaller = body.clone();
    smaller.parents.truncate(22);
    smaller.joint_names.truncate(22);
    smaller.rest_joints.truncate(22);
    let e = import_habitat_npz(&path, &smaller).unwrap_err().to_string();
    assert!(e.contains("lbs_weights") && e.contains("22 joints"), "{e}");
}
