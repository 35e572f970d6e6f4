//! The differentiable (burn) path: same outputs as DART's code, and gradients with respect to the start noise
//! that agree with central finite differences.

use gs_core::Artifact;

mod common;
use motion_latent::diff::{DiffDecoder, DiffDenoiser, DiffPrimitive, Maker, Precision, values};
use motion_latent::diffusion::Schedule;
use motion_latent::geometry::Layout;
use motion_latent::store::ModelFiles;

struct Tiny {
    golden: Artifact,
    files: ModelFiles,
}

fn tiny() -> Option<Tiny> {
    let (files, golden) = common::tiny_checkpoint()?;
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
    let t = aha_testkit::shared_or_skip!(tiny());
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
    let t = aha_testkit::shared_or_skip!(tiny());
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

/// The hand-written backward of the plain f32 path against burn's autodiff in float64 on the same loss (which the
/// test above checks against central differences; differences of the f32 path itself drown in rounding, the loss
/// being ~200 and the gradient ~1e-3), for two samples at once (the batched passes must keep samples apart).
#[test]
fn hand_written_gradient_matches_autodiff_and_finite_differences() {
    use motion_latent::diffusion::Condition;
    use motion_latent::grad::{PrimitiveGrad, world_joints, world_joints_backward};
    use motion_latent::model::{Denoiser, VaeDecoder};
    let t = aha_testkit::shared_or_skip!(tiny());
    let f = &t.files;
    let g = &t.golden;
    let den = Denoiser::load(&f.denoiser, f.den_cfg).unwrap();
    let dec = VaeDecoder::load(&f.vae, f.vae_cfg).unwrap();
    let sched = Schedule::cosine(10);
    let pg = PrimitiveGrad::new(&den, &dec, &sched);
    let noise_all = g.read_f32("in.noise_xT").unwrap();
    let hist_all = g.read_f32("in.history_normalized").unwrap();
    let text_all = g.read_f32("in.text_embedding").unwrap();
    let rot = [0.6, -0.8, 0.0, 0.8, 0.6, 0.0, 0.0, 0.0, 1.0];
    let shift = glam::DVec3::new(1.0, -2.0, 0.9);
    let (jn, frames) = (22usize, 8usize);
    // The burn test's loss, with its gradient with respect to the joints.
    let loss_and_grad = |j: &[f32]| {
        let mut l = 0.0f64;
        let mut d = vec![0.0f32; j.len()];
        for k in 0..jn * 3 {
            let v = j[7 * jn * 3 + k] as f64 - 0.3;
            l += v * v;
            d[7 * jn * 3 + k] += (2.0 * v) as f32;
        }
        for fr in 0..frames - 1 {
            for k in 0..jn * 3 {
                let (a, b) = ((fr + 1) * jn * 3 + k, fr * jn * 3 + k);
                let v = j[a] as f64 - j[b] as f64;
                l += 0.1 * v * v;
                d[a] += (0.2 * v) as f32;
                d[b] -= (0.2 * v) as f32;
            }
        }
        (l, d)
    };
    let noises: Vec<Vec<f32>> = noise_all.chunks(16).map(|c| c.to_vec()).collect();
    let conds: Vec<Condition> = (0..2)
        .map(|i| Condition { history: &hist_all[i * 552..(i + 1) * 552], text: &text_all[i * 512..(i + 1) * 512], guidance: 5.0 })
        .collect();
    let plain_loss = |noises: &[Vec<f32>]| -> (Vec<f64>, Vec<Vec<f32>>) {
        let (feats, tape) = pg.forward(noises, &conds);
        let mut losses = Vec::new();
        let mut dfeat = Vec::new();
        for fe in &feats {
            let j = world_joints(fe, &f.normalizer, Layout::DART, &rot, shift);
            let (l, dj) = loss_and_grad(&j);
            losses.push(l);
            dfeat.push(world_joints_backward(&dj, &f.normalizer, Layout::DART, &rot));
        }
        let grads = pg.backward(&tape, &dfeat);
        (losses, grads)
    };
    let (losses, grads) = plain_loss(&noises);

    let m = Maker::cpu(Precision::F64);
    let p = primitive(&t, &m);
    let mut worst_ad = 0.0f64;
    for s in 0..2 {
        let hist = m.tensor(&hist_all[s * 552..(s + 1) * 552], [1, 2, 276]);
        let text = m.tensor(&text_all[s * 512..(s + 1) * 512], [1, 1, 512]);
        let noise: Vec<f64> = noises[s].iter().map(|&v| v as f64).collect();
        let x = m.tensor_f64(&noise, [1, 1, 16]).require_grad();
        let j = p.world_joints(x.clone(), hist, text, 5.0, &rot, shift);
        let last = j.clone().narrow(1, 7, 1).sub_scalar(0.3).powi_scalar(2).sum();
        let vel = j.clone().narrow(1, 1, 7).sub(j.narrow(1, 0, 7)).powi_scalar(2).sum();
        let l = last.add(vel.mul_scalar(0.1));
        let burn_loss = values(l.clone())[0];
        let ad = values(x.grad(&l.backward()).unwrap());
        let norm = ad.iter().map(|v| v * v).sum::<f64>().sqrt();
        let diff = ad.iter().zip(&grads[s]).map(|(a, b)| (a - *b as f64).powi(2)).sum::<f64>().sqrt();
        eprintln!(
            "sample {s}: loss plain {:.6} burn {burn_loss:.6}; |grad| {norm:.4e}, |hand − autodiff| / |grad| {:.2e}",
            losses[s],
            diff / norm
        );
        assert!((losses[s] - burn_loss).abs() <= 1e-4 * burn_loss.abs().max(1.0));
        worst_ad = worst_ad.max(diff / norm);
    }
    assert!(worst_ad <= 1e-3, "hand-written gradient off autodiff by {worst_ad}");
}

/// The VAE encoder, two independent implementations (plain f32 and burn in float64) on the tiny checkpoint: the
/// golden history with DART's own decoded future as the primitive to encode.
#[test]
fn vae_encoder_plain_and_burn_agree() {
    use motion_latent::diff::DiffEncoder;
    use motion_latent::model::VaeEncoder;
    let t = aha_testkit::shared_or_skip!(tiny());
    let f = &t.files;
    let g = &t.golden;
    let hist = g.read_f32("in.history_normalized").unwrap();
    let fut = g.read_f32("out.vae_decode_features_normalized").unwrap();
    let enc = VaeEncoder::load(&f.vae, f.vae_cfg).unwrap();
    let inputs: Vec<(&[f32], &[f32])> = (0..2).map(|s| (&hist[s * 552..(s + 1) * 552], &fut[s * 2208..(s + 1) * 2208])).collect();
    let plain = enc.encode_many(&inputs);
    // One sample alone gives the same numbers as in the batch.
    let alone = enc.encode_many(&inputs[1..]);
    assert_eq!(alone[0], plain[1]);
    let m = Maker::cpu_inference(Precision::F64);
    let de = DiffEncoder::load(&m, &f.vae, f.vae_cfg).unwrap();
    let (mu, logvar) = de.encode(m.tensor(&hist, [2, 2, 276]), m.tensor(&fut, [2, 8, 276]));
    let (mu, logvar) = (values(mu), values(logvar));
    let mut worst = 0.0f64;
    for s in 0..2 {
        for k in 0..16 {
            worst = worst.max((plain[s].0[k] as f64 - mu[s * 16 + k]).abs()).max((plain[s].1[k] as f64 - logvar[s * 16 + k]).abs());
        }
    }
    let spread = mu.iter().map(|v| v.abs()).fold(0.0, f64::max);
    eprintln!("VAE encoder: plain f32 vs burn f64 max abs {worst:.2e} (|mu| up to {spread:.3})");
    assert!(worst <= 1e-5 && spread > 1e-3, "{worst} {spread}");
    assert!(logvar.iter().all(|v| (-10.0..=10.0).contains(v)));
}
