//! Parity with gsplat: brush's gsplat-CUDA golden cases and numpy-reference renders of real scenes.

use aha_testkit::shared_or_skip;
use glam::{DMat3, DMat4, DVec3};
use gs_core::artifact::Artifact;
use gs_core::{GaussianCloud, ReadOptions, read_scene};
use splat_render::{Camera, Intrinsics, RenderOptions, render_cloud};

fn golden_case(name: &str) {
    let path = shared_or_skip!(&format!("golden/render/{name}.safetensors"));
    let st = Artifact::open(&path).unwrap();
    let means = st.read_f32("means").unwrap();
    let quats = st.read_f32("quats").unwrap();
    let scales = st.read_f32("scales").unwrap();
    let opac = st.read_f32("opacities").unwrap();
    let coeffs = st.read_f32("coeffs").unwrap();
    let expected = st.read_f32("out_img").unwrap();
    let n = opac.len();
    let mut cloud = GaussianCloud::with_capacity(n, 3);
    for i in 0..n {
        cloud.push(
            [means[i * 3], means[i * 3 + 1], means[i * 3 + 2]],
            [quats[i * 4], quats[i * 4 + 1], quats[i * 4 + 2], quats[i * 4 + 3]],
            [scales[i * 3], scales[i * 3 + 1], scales[i * 3 + 2]],
            opac[i],
            &coeffs[i * 48..(i + 1) * 48],
        );
    }
    cloud.normalise_rotations();
    let (w, h) = (123u32, 82u32);
    let k = Intrinsics { fx: w as f64 / 2.0, fy: w as f64 / 2.0, cx: w as f64 / 2.0, cy: h as f64 / 2.0, width: w, height: h };
    let cam = Camera::new(DMat3::IDENTITY, -DVec3::new(0.123, 0.456, -8.0), k).unwrap();
    let frame = render_cloud(&cam, &cloud, &RenderOptions::default()).unwrap();
    let mut max_err = 0.0f32;
    for px in 0..(w * h) as usize {
        for ch in 0..3 {
            max_err = max_err.max((frame.rgb[px * 3 + ch] - expected[px * 4 + ch]).abs());
        }
        max_err = max_err.max((frame.alpha[px] - expected[px * 4 + 3]).abs());
    }
    eprintln!("{name}: max abs RGBA error {max_err:.3e}");
    assert!(max_err <= 1e-4, "{name}: max abs error {max_err}");
}

#[test]
fn tiny_case_matches_gsplat() {
    golden_case("tiny_case");
}

#[test]
fn basic_case_matches_gsplat() {
    golden_case("basic_case");
}

/// Renders `scene` with the camera of a golden `.npz` and returns (PSNR in dB, mean abs alpha error).
pub fn compare_with_npz(scene: &str, npz: &str) -> Option<(f64, f64)> {
    let scene_path = aha_testkit::shared_file(scene)?;
    let npz_path = aha_testkit::shared_file(npz)?;
    let g = aha_testkit::read_npz(&npz_path);
    let vm = &g["viewmat"].data;
    let kk = &g["K"].data;
    let (w, h) = (g["width"].data[0] as u32, g["height"].data[0] as u32);
    let bg = &g["background"].data;
    let m = DMat4::from_cols_array(&[
        vm[0], vm[4], vm[8], vm[12], vm[1], vm[5], vm[9], vm[13], vm[2], vm[6], vm[10], vm[14], vm[3], vm[7], vm[11], vm[15],
    ]);
    let k = Intrinsics { fx: kk[0], fy: kk[4], cx: kk[2], cy: kk[5], width: w, height: h };
    let cam = Camera::from_matrix(m, k).unwrap();
    let cloud = read_scene(&scene_path, &ReadOptions::default()).unwrap().cloud;
    let opts = RenderOptions { background: [bg[0] as f32, bg[1] as f32, bg[2] as f32], ..Default::default() };
    let frame = render_cloud(&cam, &cloud, &opts).unwrap();
    let rgb = &g["rgb"].data;
    let alpha = &g["alpha"].data;
    let mse = frame.rgb.iter().zip(rgb).map(|(a, b)| (*a as f64 - b).powi(2)).sum::<f64>() / rgb.len() as f64;
    let psnr = 10.0 * (1.0 / mse.max(1e-30)).log10();
    let alpha_err = frame.alpha.iter().zip(alpha).map(|(a, b)| (*a as f64 - b).abs()).sum::<f64>() / alpha.len() as f64;
    Some((psnr, alpha_err))
}

#[test]
fn real_scenes_match_the_numpy_reference() {
    let cases = [
        ("data/scenes/playcanvas_engine/biker.compressed.ply", "biker"),
        ("data/scenes/gshairlod_donut/fused.ply", "donut"),
        ("data/scenes/marcelpadilla_splats/plant/plant.splat", "plant"),
    ];
    for (scene, name) in cases {
        for cam in 0..2 {
            let (psnr, alpha_err) =
                aha_testkit::shared_or_skip!(compare_with_npz(scene, &format!("golden/render/{name}_cam{cam}.npz")), continue);
            eprintln!("{name} cam{cam}: PSNR {psnr:.2} dB, mean abs alpha error {alpha_err:.2e}");
            assert!(psnr >= 45.0, "{name} cam{cam}: PSNR {psnr}");
            assert!(alpha_err <= 1e-3, "{name} cam{cam}: alpha error {alpha_err}");
        }
    }
}
