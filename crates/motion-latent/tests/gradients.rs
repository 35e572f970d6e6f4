//! The differentiable (burn) path: same outputs as DART's code, and gradients with respect to the start noise
//! that agree with central finite differences.

use gs_core::Artifact;
use motion_latent::diff::{DiffDecoder, DiffDenoiser, DiffPrimitive, Maker, Precision, values};
use motion_latent::diffusion::Schedule;
use motion_latent::geometry::Layout;
use motion_latent::store::ModelFiles;

struct Tiny {
    golden: Artifact,
    files: ModelFiles,
}

fn tiny() -> Option<Tiny> {
    let golden = Artifact::open(&aha_testkit::shared_file("golden/dart/dart_tiny_golden.safetensors")?).unwrap();
    let root = aha_testkit::shared_file("golden/dart/tiny_checkpoints")?;
    let files = ModelFiles::from_dart(
        &root.join("mvae/tiny_vae"),
        &root.join("mld_denoiser/tiny_den"),
        &root.join("mean_std_h2_f8.pkl"),
        [0.0; 3],
        30.0,
    )
    .unwrap();
    Some(Tiny { golden, files })
}

fn primitive(t: &Tiny, m: &Maker) -> DiffPrimitive {
    let f = &t.files;
    let den = DiffDenoiser::load(m, &f.denoiser, f.den_cfg).unwrap();
    let dec = DiffDecoder::load(m, &f.vae, f.vae_cfg).unwrap();
    DiffPrimitive::new(m, den, dec, Schedule::cosine(10), &f.normalizer, Layout::DART)
}

#[test]
fn burn_path_matches_dart() {
    let Some(t) = tiny() else {
        eprintln!("skipping: ../shared is absent");
        return;
    };
    let m = Maker::cpu(Precision::F32);
    let p = primitive(&t, &m);
    let g = &t.golden;
    let noise = m.tensor(&g.read_f32("in.noise_xT").unwrap(), [2, 1, 16]);
    let hist = m.tensor(&g.read_f32("in.history_normalized").unwrap(), [2, 2, 276]);
    let text = m.tensor(&g.read_f32("in.text_embedding").unwrap(), [2, 1, 512]);
    let guidance = g.read_f32("in.guidance").unwrap()[0] as f64;
    let z = p.sample(noise, hist.clone(), text, guidance);
    let want = g.read_f32("out.ddim10_x0_scaled_latent").unwrap();
    let got = values(z.clone());
    let e = got.iter().zip(&want).map(|(a, b)| (a - *b as f64).abs()).fold(0.0, f64::max);
    let dec = values(p.decoder.decode(z, hist));
    let want_dec = g.read_f32("out.vae_decode_features_normalized").unwrap();
    let e_dec = dec.iter().zip(&want_dec).map(|(a, b)| (a - *b as f64).abs()).fold(0.0, f64::max);
    eprintln!("burn path vs DART: final latent {e:.2e}, decoded features {e_dec:.2e}");
    assert!(e <= 1e-5 && e_dec <= 1e-4, "{e} {e_dec}");
}

#[test]
fn gradient_wrt_start_noise_matches_finite_differences() {
    let Some(t) = tiny() else {
        eprintln!("skipping: ../shared is absent");
        return;
    };
    let m = Maker::cpu(Precision::F64);
    let p = primitive(&t, &m);
    let g = &t.golden;
    let noise0: Vec<f64> = g.read_f32("in.noise_xT").unwrap()[..16].iter().map(|&v| v as f64).collect();
    let hist = m.tensor(&g.read_f32("in.history_normalized").unwrap()[..552], [1, 2, 276]);
    let text = m.tensor(&g.read_f32("in.text_embedding").unwrap()[..512], [1, 1, 512]);
    let rot = [0.6, -0.8, 0.0, 0.8, 0.6, 0.0, 0.0, 0.0, 1.0];
    let shift = glam::DVec3::new(1.0, -2.0, 0.9);
    // A scalar loss on the rolled-out world joints: squared distance of the last frame's joints to a goal plus
    // a smoothness term.
    let loss = |noise: burn::tensor::Tensor<3>| {
        let j = p.world_joints(noise, hist.clone(), text.clone(), 5.0, &rot, shift);
        let last = j.clone().narrow(1, 7, 1).sub_scalar(0.3).powi_scalar(2).sum();
        let vel = j.clone().narrow(1, 1, 7).sub(j.narrow(1, 0, 7)).powi_scalar(2).sum();
        last.add(vel.mul_scalar(0.1))
    };
    let x = m.tensor_f64(&noise0, [1, 1, 16]).require_grad();
    let l = loss(x.clone());
    let grads = l.backward();
    let grad = values(x.grad(&grads).unwrap());
    let h = 1e-5;
    let mut worst = 0.0f64;
    for k in [0usize, 3, 7, 12, 15] {
        let mut plus = noise0.clone();
        plus[k] += h;
        let mut minus = noise0.clone();
        minus[k] -= h;
        let fp = values(loss(m.tensor_f64(&plus, [1, 1, 16])))[0];
        let fm = values(loss(m.tensor_f64(&minus, [1, 1, 16])))[0];
        let fd = (fp - fm) / (2.0 * h);
        let rel = (grad[k] - fd).abs() / fd.abs().max(1e-8);
        eprintln!("d loss / d noise[{k}]: autodiff {:.6e}, finite difference {fd:.6e}, relative error {rel:.2e}", grad[k]);
        worst = worst.max(rel);
    }
    assert!(worst <= 1e-2, "worst relative error {worst}");
}
