//! The tiny DART checkpoints, loaded through the `.pt` path, against the outputs of DART's own code
//! (`golden/dart/dart_tiny_golden.safetensors`).

use gs_core::Artifact;
use motion_latent::diffusion::{Condition, Schedule, ddim};
use motion_latent::model::{Denoiser, DenoiserConfig, VaeConfig, VaeDecoder};
use motion_latent::pt;

fn max_abs(a: &[f32], b: &[f32]) -> f32 {
    assert_eq!(a.len(), b.len());
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f32::max)
}

#[test]
fn ddim_trace_and_decode_match_dart() {
    let golden = Artifact::open(&aha_testkit::shared_or_skip!("golden/dart/dart_tiny_golden.safetensors")).unwrap();
    let vae_pt = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints/mvae/tiny_vae/checkpoint_000001.pt");
    let den_pt = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints/mld_denoiser/tiny_den/checkpoint_000001.pt");
    let vae_w = pt::state_dict(&pt::read_pt(&vae_pt).unwrap()).unwrap();
    let den_w = pt::state_dict(&pt::read_pt(&den_pt).unwrap()).unwrap();
    let vae_cfg = VaeConfig {
        nfeats: 276,
        latent_tokens: 1,
        latent_width: 16,
        h_dim: 32,
        ff_size: 64,
        num_layers: 3,
        num_heads: 4,
        history: 2,
        future: 8,
    };
    let den_cfg = DenoiserConfig {
        h_dim: 32,
        ff_size: 64,
        num_layers: 2,
        num_heads: 4,
        clip_dim: 512,
        history: 2,
        nfeats: 276,
        latent_tokens: 1,
        latent_width: 16,
    };
    let vae = VaeDecoder::load(&vae_w, vae_cfg).unwrap();
    let den = Denoiser::load(&den_w, den_cfg).unwrap();

    let sched = Schedule::cosine(10);
    let betas: Vec<f32> = sched.betas.iter().map(|&b| b as f32).collect();
    let abar: Vec<f32> = sched.alphas_cumprod.iter().map(|&b| b as f32).collect();
    let e_sched =
        max_abs(&betas, &golden.read_f32("sched.betas").unwrap()).max(max_abs(&abar, &golden.read_f32("sched.alphas_cumprod").unwrap()));
    assert!(e_sched <= 1e-7, "schedule off by {e_sched}");

    let noise = golden.read_f32("in.noise_xT").unwrap();
    let history = golden.read_f32("in.history_normalized").unwrap();
    let text = golden.read_f32("in.text_embedding").unwrap();
    let guidance = golden.read_f32("in.guidance").unwrap()[0];
    let trace_x = golden.read_f32("out.trace_x_t").unwrap();
    let trace_x0 = golden.read_f32("out.trace_pred_x0").unwrap();
    let final_x0 = golden.read_f32("out.ddim10_x0_scaled_latent").unwrap();
    let decoded = golden.read_f32("out.vae_decode_features_normalized").unwrap();
    let (batch, lat, hist, feats) = (2, 16, 2 * 276, 8 * 276);
    let (mut e_trace, mut e_final, mut e_decode) = (0.0f32, 0.0f32, 0.0f32);
    for b in 0..batch {
        let c = Condition { history: &history[b * hist..(b + 1) * hist], text: &text[b * 512..(b + 1) * 512], guidance };
        let (x0, trace) = ddim(&den, &sched, &noise[b * lat..(b + 1) * lat], &c);
        for (i, (x_t, pred)) in trace.iter().enumerate() {
            let at = (i * batch + b) * lat;
            e_trace = e_trace.max(max_abs(x_t, &trace_x[at..at + lat])).max(max_abs(pred, &trace_x0[at..at + lat]));
        }
        e_final = e_final.max(max_abs(&x0, &final_x0[b * lat..(b + 1) * lat]));
        let out = vae.decode(&x0, c.history);
        e_decode = e_decode.max(max_abs(&out, &decoded[b * feats..(b + 1) * feats]));
    }
    eprintln!(
        "tiny DART parity: schedule {e_sched:.2e}, DDIM trace {e_trace:.2e}, final latent {e_final:.2e}, decoded features {e_decode:.2e}"
    );
    assert!(e_trace <= 1e-5 && e_final <= 1e-5, "trace {e_trace}, final {e_final}");
    assert!(e_decode <= 1e-4, "decode {e_decode}");
}
