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

/// DART's tiny checkpoint folders as a model (DART's SMPL-X male pelvis offset, 30 fps).
fn tiny_files() -> Option<motion_latent::store::ModelFiles> {
    let root = aha_testkit::shared_file("golden/dart/tiny_checkpoints")?;
    Some(
        motion_latent::store::ModelFiles::from_dart(
            &root.join("mvae/tiny_vae"),
            &root.join("mld_denoiser/tiny_den"),
            &root.join("mean_std_h2_f8.pkl"),
            [0.0031, -0.3514, 0.012],
            30.0,
        )
        .unwrap(),
    )
}

fn tiny_model() -> Option<motion_latent::rollout::MotionModel> {
    Some(tiny_files()?.build().unwrap())
}

#[test]
fn rollout_chains_primitives_deterministically() {
    use motion_latent::geometry::Placement;
    use motion_latent::rollout::{RolloutRequest, Sampler};
    let model = aha_testkit::shared_or_skip!(tiny_model());
    let golden = Artifact::open(&aha_testkit::shared_or_skip!("golden/dart/dart_tiny_golden.safetensors")).unwrap();
    let hist_norm = golden.read_f32("in.history_normalized").unwrap();
    let seed = model.normalizer.denormalize(&hist_norm[..2 * 276]);
    let text = golden.read_f32("in.text_embedding").unwrap()[..512].to_vec();
    let noise = golden.read_f32("in.noise_xT").unwrap()[..16].to_vec();
    let start = Placement { rotation: glam::DMat3::IDENTITY, translation: glam::DVec3::ZERO, pelvis_delta: model.pelvis_delta };
    let texts = vec![text.clone(); 3];
    let noises = vec![noise.clone(); 3];
    let guidance = golden.read_f32("in.guidance").unwrap()[0];
    let req = RolloutRequest { texts: &texts, guidance, sampler: Sampler::Ddim, seed: 1, noises: Some(&noises), floor: None };
    let a = model.rollout(&seed, start, &req).unwrap();
    assert_eq!(a.frames.len(), 2 + 8 * 3);
    // The first primitive's future frames are DART's decoded features, denormalised and placed (identity here).
    let decoded = model.normalizer.denormalize(&golden.read_f32("out.vae_decode_features_normalized").unwrap()[..8 * 276]);
    let first = motion_latent::geometry::frame_from_features(&decoded[..276], model.layout);
    let placed = start.to_world(&first);
    let e = placed.joints.iter().zip(&a.frames[2].joints).map(|(p, q)| (*p - *q).length()).fold(0.0, f64::max);
    assert!(e < 1e-4, "{e}");
    // Seeded sampling is reproducible; a different seed differs.
    let r1 = RolloutRequest { texts: &texts, guidance, sampler: Sampler::Ddpm, seed: 7, noises: None, floor: None };
    let b1 = model.rollout(&seed, start, &r1).unwrap();
    let b2 = model.rollout(&seed, start, &r1).unwrap();
    assert_eq!(b1.frames, b2.frames);
    let r3 = RolloutRequest { seed: 8, ..r1 };
    assert_ne!(model.rollout(&seed, start, &r3).unwrap().frames, b1.frames);
    // As motion.npz.
    let names: Vec<String> = (0..22).map(|i| format!("j{i}")).collect();
    let parents = vec![-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19];
    let m = motion_latent::rollout::frames_to_motion(&a.frames, names, parents, 30.0, "male");
    assert_eq!(m.frame_count(), 26);
    assert_eq!(m.poses.len(), 26 * 22);
    assert!(m.poses.iter().flatten().all(|v| v.is_finite()));
}

#[test]
fn dart_model_converts_to_the_project_format() {
    use motion_latent::store::ModelFiles;
    let files = aha_testkit::shared_or_skip!(tiny_files());
    let dir = aha_testkit::scratch_dir("model-store");
    files.write(&dir).unwrap();
    let back = ModelFiles::read(&dir).unwrap();
    // The sinusoid buffers are not stored but rebuilt; they must equal the ones PyTorch made.
    let buffers = ["sequence_pos_encoder.pe", "embed_timestep.sequence_pos_encoder.pe"];
    let plain = |w: &motion_latent::nn::Weights| {
        w.iter()
            .filter(|(k, _)| !buffers.contains(&k.as_str()))
            .map(|(k, t)| (k.clone(), t.shape.clone(), t.data.clone()))
            .collect::<Vec<_>>()
    };
    assert!(plain(&back.vae) == plain(&files.vae), "VAE tensors differ after the round trip");
    assert!(plain(&back.denoiser) == plain(&files.denoiser), "denoiser tensors differ after the round trip");
    for k in buffers {
        let (a, b) = (&files.denoiser[k], &back.denoiser[k]);
        assert_eq!(a.shape, b.shape);
        let e = a.data.iter().zip(&b.data).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(e < 2e-4, "{k}: rebuilt sinusoid differs from PyTorch's by {e}");
    }
    assert_eq!((back.vae_cfg, back.den_cfg, back.joints), (files.vae_cfg, files.den_cfg, 22));
    let (a, b) = (files.build().unwrap(), back.build().unwrap());
    let seed = vec![0.1f64; 552];
    let start = motion_latent::geometry::Placement {
        rotation: glam::DMat3::IDENTITY,
        translation: glam::DVec3::ZERO,
        pelvis_delta: a.pelvis_delta,
    };
    let texts = vec![vec![0.05f32; 512]; 2];
    let req = motion_latent::rollout::RolloutRequest {
        texts: &texts,
        guidance: 5.0,
        sampler: motion_latent::rollout::Sampler::Ddim,
        seed: 4,
        noises: None,
        floor: None,
    };
    assert_eq!(a.rollout(&seed, start, &req).unwrap().frames, b.rollout(&seed, start, &req).unwrap().frames);
    // A damaged folder names what is wrong.
    let text = std::fs::read_to_string(dir.join("config.json")).unwrap().replace("\"num_heads\": 4", "\"num_heads\": 3");
    std::fs::write(dir.join("config.json"), text).unwrap();
    assert!(ModelFiles::read(&dir).and_then(|f| f.build().map(|_| ())).is_err());
}
