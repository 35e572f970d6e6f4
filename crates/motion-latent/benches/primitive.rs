//! DART primitive benchmark: `cargo bench -p motion-latent --bench primitive`.
//!
//! The full-size DART architecture (VAE: h 256, 7 layers; denoiser: h 512, 8 layers; latent 1 x 256; 276
//! features) with seeded random weights. Cases: one primitive (10 guided DDIM steps + decode) at batch 1 and 16 on
//! the plain f32 path and on burn (inference device), and one latent-optimisation iteration (forward and backward
//! through the whole chain to the world joints, burn with autodiff) at batch 1. Prints best and median ms.

use std::time::Instant;

use motion_latent::config::{denoiser_keys, random_weights, vae_keys};
use motion_latent::diff::{DiffDecoder, DiffDenoiser, DiffPrimitive, Maker, Precision};
use motion_latent::diffusion::{Condition, Schedule, ddim, ddim_many, normal};
use motion_latent::geometry::Layout;
use motion_latent::model::{Denoiser, DenoiserConfig, VaeConfig, VaeDecoder};
use motion_latent::rollout::Normalizer;

fn stats(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

fn time(runs: usize, mut f: impl FnMut()) -> (f64, f64) {
    f();
    stats(
        (0..runs)
            .map(|_| {
                let t = Instant::now();
                f();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect(),
    )
}

fn main() {
    // `cargo bench --bench primitive -- plain` runs only the cases whose label contains `plain`.
    let filter = std::env::args().skip(1).find(|a| !a.starts_with("--")).unwrap_or_default();
    let wanted = |label: &str| label.contains(&filter);
    let vae_cfg = VaeConfig::DART;
    let den_cfg = DenoiserConfig::DART;
    let vw = random_weights(&vae_keys(&vae_cfg), 1);
    let dw = random_weights(&denoiser_keys(&den_cfg), 2);
    let vae = VaeDecoder::load(&vw, vae_cfg).unwrap();
    let den = Denoiser::load(&dw, den_cfg).unwrap();
    let sched = Schedule::cosine(10);
    let mut rng = gs_core::linalg::SplitMix64::new(3);
    let history = normal(&mut rng, 2 * 276);
    let text = normal(&mut rng, 512);
    let noises: Vec<Vec<f32>> = (0..16).map(|_| normal(&mut rng, 256)).collect();
    let norm = Normalizer::new(vec![0.0; 276], vec![1.0; 276]).unwrap();
    println!("DART primitive benchmark (full-size architecture, random weights), {} rayon threads", rayon::current_num_threads());
    println!("{:<58} {:>9} {:>10}", "case", "best ms", "median ms");
    let c = Condition { history: &history, text: &text, guidance: 5.0 };
    let conds: Vec<Condition> = (0..16).map(|_| Condition { history: &history, text: &text, guidance: 5.0 }).collect();
    if wanted("plain f32, batch 1 ") {
        let (b, m) = time(5, || {
            let (z, _) = ddim(&den, &sched, &noises[0], &c);
            std::hint::black_box(vae.decode(&z, &history));
        });
        println!("{:<58} {b:>9.1} {m:>10.1}", "plain f32, batch 1 (guidance batched, + decode)");
    }
    if wanted("plain f32, batch 16 ") {
        let (b, m) = time(3, || {
            let zs = ddim_many(&den, &sched, &noises, &conds);
            let inputs: Vec<(&[f32], &[f32])> = zs.iter().map(|z| (&z[..], &history[..])).collect();
            std::hint::black_box(vae.decode_many(&inputs));
        });
        println!("{:<58} {b:>9.1} {m:>10.1}", "plain f32, batch 16 (32 sequences per pass, + decode)");
    }

    if wanted("optimisation iteration, batch 1 (plain") {
        let pg = motion_latent::grad::PrimitiveGrad::new(&den, &vae, &sched);
        let rot = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let (b, m) = time(5, || {
            let (feats, tape) = pg.forward(&noises[..1], &conds[..1]);
            let j = motion_latent::grad::world_joints(&feats[0], &norm, Layout::DART, &rot, glam::DVec3::ZERO);
            let dj: Vec<f32> = j.iter().map(|v| 2.0 * v).collect();
            let df = motion_latent::grad::world_joints_backward(&dj, &norm, Layout::DART, &rot);
            std::hint::black_box(pg.backward(&tape, &[df]));
        });
        println!("{:<58} {b:>9.1} {m:>10.1}", "optimisation iteration, batch 1 (plain f32, hand backward)");
    }

    // The embedded default model (the one every scene transition optimises through): one start noise's forward
    // and backward, as a snippet's Adam step runs it per primitive.
    if wanted("default model: optimisation iteration") {
        let loaded = motion_latent::default_model::load(None).unwrap();
        let m = &loaded.model;
        let pg = motion_latent::grad::PrimitiveGrad::new(&m.denoiser, &m.vae, &m.schedule);
        let (h, l) = (m.vae.cfg.history * m.vae.cfg.nfeats, m.vae.cfg.latent_tokens * m.vae.cfg.latent_width);
        let hist = normal(&mut rng, h);
        let txt = normal(&mut rng, m.denoiser.cfg.clip_dim);
        let z = normal(&mut rng, l);
        let cond = [Condition { history: &hist, text: &txt, guidance: 5.0 }];
        let rot = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
        let iteration = || {
            let (feats, tape) = pg.forward(std::slice::from_ref(&z), &cond);
            let j = motion_latent::grad::world_joints(&feats[0], &m.normalizer, m.layout, &rot, glam::DVec3::ZERO);
            let dj: Vec<f32> = j.iter().map(|v| 2.0 * v).collect();
            let df = motion_latent::grad::world_joints_backward(&dj, &m.normalizer, m.layout, &rot);
            std::hint::black_box(pg.backward_inputs(&tape, &[df]));
        };
        // Begun outside the rayon pool and on a pool thread (as `scene::synthesise_with` runs it), interleaved
        // run by run so that the machine's drift falls on both.
        let (mut outside, mut inside) = (Vec::new(), Vec::new());
        iteration();
        for _ in 0..40 {
            let t = Instant::now();
            iteration();
            outside.push(t.elapsed().as_secs_f64() * 1e3);
            let t = Instant::now();
            rayon::scope(|_| iteration());
            inside.push(t.elapsed().as_secs_f64() * 1e3);
        }
        let (b, md) = stats(outside);
        println!("{:<58} {b:>9.1} {md:>10.1}", "default model: optimisation iteration, batch 1 (+ history)");
        let (b, md) = stats(inside);
        println!("{:<58} {b:>9.1} {md:>10.1}", "default model: the same, begun on a pool thread");
    }

    for (label, maker) in [("burn flex, inference", Maker::cpu_inference(Precision::F32))] {
        if !wanted(label) {
            continue;
        }
        let p = DiffPrimitive::new(
            &maker,
            DiffDenoiser::load(&maker, &dw, den_cfg).unwrap(),
            DiffDecoder::load(&maker, &vw, vae_cfg).unwrap(),
            sched.clone(),
            &norm,
            Layout::DART,
        );
        for batch in [1usize, 16] {
            let flat: Vec<f32> = noises[..batch].iter().flatten().copied().collect();
            let hist: Vec<f32> = (0..batch).flat_map(|_| history.clone()).collect();
            let txt: Vec<f32> = (0..batch).flat_map(|_| text.clone()).collect();
            let (b, m) = time(5, || {
                let z = p.sample(
                    maker.tensor(&flat, [batch, 1, 256]),
                    maker.tensor(&hist, [batch, 2, 276]),
                    maker.tensor(&txt, [batch, 1, 512]),
                    5.0,
                );
                let out = p.decoder.decode(z, maker.tensor(&hist, [batch, 2, 276]));
                std::hint::black_box(out.into_data());
            });
            println!("{:<58} {b:>9.1} {m:>10.1}", format!("{label}, batch {batch} (guidance batched, + decode)"));
        }
    }
    if !wanted("optimisation iteration, batch 1 (burn") {
        return;
    }
    let maker = Maker::cpu(Precision::F32);
    let p = DiffPrimitive::new(
        &maker,
        DiffDenoiser::load(&maker, &dw, den_cfg).unwrap(),
        DiffDecoder::load(&maker, &vw, vae_cfg).unwrap(),
        sched,
        &norm,
        Layout::DART,
    );
    let rot = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0];
    let (b, m) = time(5, || {
        let x = maker.tensor(&noises[0], [1, 1, 256]).require_grad();
        let j =
            p.world_joints(x.clone(), maker.tensor(&history, [1, 2, 276]), maker.tensor(&text, [1, 1, 512]), 5.0, &rot, glam::DVec3::ZERO);
        let g = j.powi_scalar(2).sum().backward();
        std::hint::black_box(x.grad(&g).map(|t| t.into_data()));
    });
    println!("{:<58} {b:>9.1} {m:>10.1}", "optimisation iteration, batch 1 (burn autodiff)");
}
