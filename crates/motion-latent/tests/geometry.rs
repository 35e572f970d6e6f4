//! Features to world SMPL parameters and joints, and re-canonicalisation of the history, against DART's code
//! (`golden/dart/dart_geometry_golden.safetensors`).

use glam::DVec3;
use gs_core::Artifact;
use motion_latent::geometry::{Layout, Placement, frame_from_features, mat_from_rows, mat_to_rows, recanonicalise};

fn f64s(a: &Artifact, name: &str) -> Vec<f64> {
    a.read_f32(name).unwrap().iter().map(|&v| v as f64).collect()
}

fn err(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn world_transform_and_recanonicalisation_match_dart() {
    let g = Artifact::open(&aha_testkit::shared_or_skip!("golden/dart/dart_geometry_golden.safetensors")).unwrap();
    let layout = Layout::DART;
    let w = layout.width();
    let feats = f64s(&g, "in.features_denorm");
    let delta = f64s(&g, "in.pelvis_delta");
    let rot = f64s(&g, "in.transf_rotmat");
    let transl = f64s(&g, "in.transf_transl");
    let (out_t, out_go, out_bp, out_j) =
        (f64s(&g, "out.world_transl"), f64s(&g, "out.world_global_orient"), f64s(&g, "out.world_body_pose"), f64s(&g, "out.world_joints"));
    let (out_hist, out_lr, out_lt, out_r, out_tt) = (
        f64s(&g, "out.new_history_features"),
        f64s(&g, "out.local_frame_R_from_hist0_joints"),
        f64s(&g, "out.local_frame_t_from_hist0_joints"),
        f64s(&g, "out.new_transf_rotmat"),
        f64s(&g, "out.new_transf_transl"),
    );
    let frames = 8;
    let mut worst = [0.0f64; 9];
    for b in 0..2 {
        let place = Placement {
            rotation: mat_from_rows(&rot[b * 9..b * 9 + 9]),
            translation: DVec3::from_slice(&transl[b * 3..b * 3 + 3]),
            pelvis_delta: DVec3::from_slice(&delta[b * 3..b * 3 + 3]),
        };
        for f in 0..frames {
            let at = (b * frames + f) * w;
            let world = place.to_world(&frame_from_features(&feats[at..at + w], layout));
            let i = b * frames + f;
            worst[0] = worst[0].max(err(&world.transl.to_array(), &out_t[i * 3..i * 3 + 3]));
            worst[1] = worst[1].max(err(&mat_to_rows(&world.global_orient), &out_go[i * 9..i * 9 + 9]));
            let bp: Vec<f64> = world.body_pose.iter().flat_map(mat_to_rows).collect();
            worst[2] = worst[2].max(err(&bp, &out_bp[i * 189..(i + 1) * 189]));
            let j: Vec<f64> = world.joints.iter().flat_map(|v| v.to_array()).collect();
            worst[3] = worst[3].max(err(&j, &out_j[i * 66..(i + 1) * 66]));
        }
        let hist = &feats[(b * frames + frames - 2) * w..(b * frames + frames) * w];
        let (new_hist, lr, lt, new_place) = recanonicalise(hist, layout, &place);
        worst[4] = worst[4].max(err(&new_hist, &out_hist[b * 2 * w..(b + 1) * 2 * w]));
        worst[5] = worst[5].max(err(&mat_to_rows(&lr), &out_lr[b * 9..b * 9 + 9]));
        worst[6] = worst[6].max(err(&lt.to_array(), &out_lt[b * 3..b * 3 + 3]));
        worst[7] = worst[7].max(err(&mat_to_rows(&new_place.rotation), &out_r[b * 9..b * 9 + 9]));
        worst[8] = worst[8].max(err(&new_place.translation.to_array(), &out_tt[b * 3..b * 3 + 3]));
    }
    eprintln!(
        "geometry parity (transl, orient, body pose, joints, new history, local R, local t, new R, new t): {:?}",
        worst.map(|e| format!("{e:.1e}"))
    );
    assert!(worst.iter().all(|&e| e <= 1e-5), "{worst:?}");
}

/// The pull-back of re-canonicalisation against central differences, coordinate by coordinate, on two rows of
/// random features (6D blocks far from orthonormal, so Gram-Schmidt's own derivative is exercised) and a placement
/// turned about z: every input, and the old placement's rotation and translation.
#[test]
fn recanonicalisation_backward_matches_finite_differences() {
    use glam::DMat3;
    use gs_core::linalg::SplitMix64;
    use motion_latent::geometry::{RecanonGrad, recanonicalise_backward};
    let layout = Layout::DART;
    let w = layout.width();
    let mut rng = SplitMix64::new(5);
    let mut r = |s: f64| s * (2.0 * rng.unit() - 1.0);
    let history: Vec<f64> = (0..2 * w).map(|_| r(1.0)).collect();
    let (c, s) = (0.3f64.cos(), 0.3f64.sin());
    let place = Placement {
        rotation: DMat3::from_cols(DVec3::new(c, s, 0.0), DVec3::new(-s, c, 0.0), DVec3::Z),
        translation: DVec3::new(1.0, -2.0, 0.1),
        pelvis_delta: DVec3::new(0.0, -0.2, 0.05),
    };
    let g_hist: Vec<f64> = (0..2 * w).map(|_| r(1.0)).collect();
    let g_rot = DMat3::from_cols_array(&std::array::from_fn(|_| r(1.0)));
    let g_trans = DVec3::new(r(1.0), r(1.0), r(1.0));
    let value = |h: &[f64], p: &Placement| {
        let (out, _, _, np) = recanonicalise(h, layout, p);
        let a: f64 = out.iter().zip(&g_hist).map(|(x, y)| x * y).sum();
        let b: f64 = (0..3).map(|j| np.rotation.col(j).dot(g_rot.col(j))).sum();
        a + b + np.translation.dot(g_trans)
    };
    let g = RecanonGrad { history: &g_hist, rotation: g_rot, translation: g_trans };
    let (dh, dr, dt) = recanonicalise_backward(&history, layout, &place, &g);
    let eps = 1e-6;
    let mut worst = 0.0f64;
    for i in 0..history.len() {
        let (mut a, mut b) = (history.clone(), history.clone());
        a[i] += eps;
        b[i] -= eps;
        let fd = (value(&a, &place) - value(&b, &place)) / (2.0 * eps);
        assert!((fd - dh[i]).abs() <= 1e-6 * (1.0 + fd.abs()), "history[{i}]: finite differences {fd}, backward {}", dh[i]);
        worst = worst.max((fd - dh[i]).abs());
    }
    for j in 0..3 {
        for i in 0..3 {
            let mut a = place;
            let mut b = place;
            a.rotation.col_mut(j)[i] += eps;
            b.rotation.col_mut(j)[i] -= eps;
            let fd = (value(&history, &a) - value(&history, &b)) / (2.0 * eps);
            assert!((fd - dr.col(j)[i]).abs() <= 1e-6 * (1.0 + fd.abs()), "R[{i}][{j}]: {fd} vs {}", dr.col(j)[i]);
        }
        let mut a = place;
        let mut b = place;
        a.translation[j] += eps;
        b.translation[j] -= eps;
        let fd = (value(&history, &a) - value(&history, &b)) / (2.0 * eps);
        assert!((fd - dt[j]).abs() <= 1e-6 * (1.0 + fd.abs()), "t[{j}]: {fd} vs {}", dt[j]);
    }
    eprintln!("re-canonicalisation backward: worst |fd − backward| over {} inputs {worst:.2e}", history.len());
}
