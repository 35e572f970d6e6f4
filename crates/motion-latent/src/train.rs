//! Training a DART-architecture model from motion clips (DART's `train_mvae.py` and `train_mld.py`, scaled down;
//! `dart_motion.md` §1.11), on burn with reverse-mode autodiff and a hand-written AdamW.
//!
//! - Data: 10-frame primitives (H = 2 history + F = 8 future) cut from each clip every `stride` frames, each
//!   canonicalised in its own frame ([`features_from_frames`]), labelled by the majority label of its future frames,
//!   normalised per dimension with the training set's mean and standard deviation (floored at 1e-3 so constant
//!   dimensions stay finite).
//! - Stage 1, the VAE: `L = Huber_δ=1(x̂, x) + 1e-6·KL + 100·(Huber(Δtransl̂, transl̂ₜ₊₁ − transl̂ₜ) + the same for
//!   joints)` on the future frames (the delta-consistency terms of DART on de-normalised features; DART's SMPL-joint
//!   terms need SMPL-X and are left out). Then `latent_std` = the standard deviation of all training latents (DART's
//!   `get_latent_scale`).
//! - Stage 2, the denoiser: `x0 = μ/latent_std`, `t ~ U{0..T−1}`, `x_t = √ᾱ_t·x0 + √(1−ᾱ_t)·ε`, the label
//!   embedding zeroed with probability 0.1 (classifier-free guidance), `L = Huber(x̂0, x0) + Huber(decode(x̂0), x)`
//!   through the frozen decoder. Optionally Gaussian noise on the normalised history (a cheap stand-in for DART's
//!   scheduled rollout training, which feeds the model its own previous primitive), against rollout drift.
//! - AdamW (β 0.9/0.999, ε 1e-8, weight decay 0.01 on matrices), global gradient-norm clip 1.0, linear warm-up and
//!   linear decay of the learning rate; every step's randomness comes from `(seed, stage, step)`, so a resumed run
//!   continues exactly as an uninterrupted one.

use std::collections::BTreeMap;

use burn::tensor::Tensor;
use glam::DVec3;
use gs_core::linalg::SplitMix64;
use gs_core::motion::Motion;

use crate::diff::{DiffDecoder, DiffDenoiser, DiffEncoder, Maker, Param, Precision, values};
use crate::diffusion::{Schedule, normal};
use crate::geometry::{Layout, features_from_frames, frames_from_motion};
use crate::model::{DenoiserConfig, VaeConfig, VaeEncoder};
use crate::nn::Weights;
use crate::rollout::Normalizer;

/// Primitives cut from clips: `[N, H + F, nfeats]` raw features (f32) and a label per primitive.
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    pub features: Vec<f32>,
    pub labels: Vec<usize>,
    pub nfeats: usize,
    pub frames: usize,
}

impl Dataset {
    pub fn len(&self) -> usize {
        self.labels.len()
    }

    pub fn is_empty(&self) -> bool {
        self.labels.is_empty()
    }

    fn sample(&self, i: usize) -> &[f32] {
        let w = self.frames * self.nfeats;
        &self.features[i * w..(i + 1) * w]
    }
}

/// Cut primitives of `history + future` frames every `stride` frames from each `(motion, label per frame)`.
pub fn primitives(
    clips: &[(Motion, Vec<usize>)],
    layout: Layout,
    pelvis_delta: DVec3,
    history: usize,
    future: usize,
    stride: usize,
) -> Result<Dataset, String> {
    let n = history + future;
    let mut ds = Dataset { nfeats: layout.width(), frames: n, ..Dataset::default() };
    for (k, (m, labels)) in clips.iter().enumerate() {
        let frames = frames_from_motion(m, layout).map_err(|e| format!("clip {k}: {e}"))?;
        if labels.len() != frames.len() {
            return Err(format!("clip {k}: {} labels for {} frames", labels.len(), frames.len()));
        }
        let mut start = 0;
        // Features of n frames need n + 1 (the deltas look one frame ahead).
        while start + n < frames.len() {
            let (f, _) = features_from_frames(&frames[start..start + n + 1], layout, pelvis_delta).map_err(|e| format!("clip {k}: {e}"))?;
            if f.len() != n * ds.nfeats {
                return Err(format!("clip {k}: {} features for {n} frames", f.len()));
            }
            if f.iter().all(|v| v.is_finite()) {
                ds.features.extend(f.iter().map(|&v| v as f32));
                let mut count = BTreeMap::new();
                for &l in &labels[start + history..start + n] {
                    *count.entry(l).or_insert(0usize) += 1;
                }
                ds.labels.push(count.iter().max_by_key(|(l, c)| (**c, std::cmp::Reverse(**l))).map_or(0, |(l, _)| *l));
            }
            start += stride.max(1);
        }
    }
    Ok(ds)
}

/// Per-dimension mean and standard deviation over every frame of every primitive (std floored at 1e-3).
pub fn fit_normalizer(ds: &Dataset) -> Result<Normalizer, String> {
    let f = ds.nfeats;
    let rows = ds.features.len() / f;
    if rows < 2 {
        return Err("too little data to normalise".into());
    }
    let mut mean = vec![0.0f64; f];
    for row in ds.features.chunks_exact(f) {
        for (m, v) in mean.iter_mut().zip(row) {
            *m += *v as f64;
        }
    }
    mean.iter_mut().for_each(|m| *m /= rows as f64);
    let mut var = vec![0.0f64; f];
    for row in ds.features.chunks_exact(f) {
        for ((s, v), m) in var.iter_mut().zip(row).zip(&mean) {
            *s += (*v as f64 - m).powi(2);
        }
    }
    let std: Vec<f32> = var.iter().map(|s| ((s / rows as f64).sqrt() as f32).max(1e-3)).collect();
    Normalizer::new(mean.iter().map(|&m| m as f32).collect(), std)
}

/// AdamW state per weight.
#[derive(Clone, Debug, Default)]
pub struct Adam {
    pub m: BTreeMap<String, Vec<f32>>,
    pub v: BTreeMap<String, Vec<f32>>,
    pub t: u64,
}

impl Adam {
    /// One step on `weights` with the gradients `grads` (name → gradient of the leading values).
    pub fn step(&mut self, weights: &mut Weights, grads: &BTreeMap<String, Vec<f32>>, lr: f32, clip: f32) {
        self.t += 1;
        let norm = grads.values().flatten().map(|g| (*g as f64).powi(2)).sum::<f64>().sqrt() as f32;
        let scale = if norm > clip { clip / norm } else { 1.0 };
        let (b1, b2, eps, wd) = (0.9f32, 0.999f32, 1e-8f32, 0.01f32);
        let (c1, c2) = (1.0 - b1.powi(self.t as i32), 1.0 - b2.powi(self.t as i32));
        for (name, g) in grads {
            let Some(w) = weights.get_mut(name) else { continue };
            let m = self.m.entry(name.clone()).or_insert_with(|| vec![0.0; w.data.len()]);
            let v = self.v.entry(name.clone()).or_insert_with(|| vec![0.0; w.data.len()]);
            // No decay on vectors and on the learned position tables (`*.pe`).
            let decay = if w.shape.len() >= 2 && !name.ends_with(".pe") { wd } else { 0.0 };
            for (k, gk) in g.iter().enumerate().take(w.data.len()) {
                let gk = gk * scale;
                m[k] = b1 * m[k] + (1.0 - b1) * gk;
                v[k] = b2 * v[k] + (1.0 - b2) * gk * gk;
                let update = (m[k] / c1) / ((v[k] / c2).sqrt() + eps);
                w.data[k] -= lr * (update + decay * w.data[k]);
            }
        }
    }
}

/// Gradients of the recorded leaves, summed per weight name (a weight loaded twice, such as the VAE's shared
/// `skel_embedding`, gets the sum).
fn gradients(params: Vec<Param>, grads: &burn::tensor::Gradients) -> BTreeMap<String, Vec<f32>> {
    let mut out: BTreeMap<String, Vec<f32>> = BTreeMap::new();
    for p in params {
        let g: Vec<f32> =
            p.tensor.grad(grads).map(|t| values(t).into_iter().map(|v| v as f32).collect()).unwrap_or_else(|| vec![0.0; p.len]);
        let e = out.entry(p.name).or_insert_with(|| vec![0.0; p.len]);
        if e.len() < g.len() {
            e.resize(g.len(), 0.0);
        }
        for (a, b) in e.iter_mut().zip(&g) {
            *a += b;
        }
    }
    out
}

fn huber(d: Tensor<3>) -> Tensor<1> {
    let a = d.abs();
    let q = a.clone().clamp_max(1.0);
    q.clone().powi_scalar(2).mul_scalar(0.5).add(a.sub(q)).mean()
}

/// The learning rate at `step` of `steps`: linear warm-up over the first 5%, then linear decay to 5%.
pub fn learning_rate(base: f32, step: usize, steps: usize) -> f32 {
    let warm = (steps / 20).max(1);
    if step < warm {
        base * (step + 1) as f32 / warm as f32
    } else {
        base * (1.0 - 0.95 * (step - warm) as f32 / (steps - warm).max(1) as f32)
    }
}

/// Losses of one step, for the progress line and the model card.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepLoss {
    pub total: f64,
    pub reconstruction: f64,
    pub other: f64,
}

/// The batch of primitive indices for `(seed, stage, step)`.
fn batch_indices(seed: u64, stage: u64, step: usize, n: usize, batch: usize) -> (Vec<usize>, SplitMix64) {
    let mut rng = SplitMix64::new(seed ^ (stage << 56) ^ (step as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    ((0..batch).map(|_| rng.below(n)).collect(), rng)
}

fn normalised_batch(ds: &Dataset, norm: &Normalizer, idx: &[usize], history: usize) -> (Vec<f32>, Vec<f32>) {
    let f = ds.nfeats;
    let (mut h, mut fut) = (Vec::new(), Vec::new());
    for &i in idx {
        let s = ds.sample(i);
        for (r, row) in s.chunks_exact(f).enumerate() {
            let dst = if r < history { &mut h } else { &mut fut };
            dst.extend(row.iter().enumerate().map(|(k, v)| (v - norm.mean[k]) / norm.std[k]));
        }
    }
    (h, fut)
}

/// Delta-consistency of de-normalised future features `[B, F, nfeats]`: each frame's transl and joint deltas against
/// the next frame's positions minus its own.
fn delta_consistency(x: Tensor<3>, layout: Layout) -> Tensor<1> {
    let f = x.dims()[1];
    let part = |r: std::ops::Range<usize>, from: usize, len: usize| x.clone().narrow(2, r.start, r.len()).narrow(1, from, len);
    let term = |pos: std::ops::Range<usize>, delta: std::ops::Range<usize>| {
        let diff = part(pos.clone(), 1, f - 1).sub(part(pos, 0, f - 1));
        huber(part(delta, 0, f - 1).sub(diff))
    };
    term(layout.transl(), layout.transl_delta()).add(term(layout.joints_pos(), layout.joints_delta()))
}

/// The end of a training step: the losses read back (an error when not finite), the gradients of the recorded
/// leaves, and one AdamW step on `weights`.
fn finish_step(
    stage: &str,
    step: usize,
    (loss, reconstruction, other): (Tensor<1>, Tensor<1>, Tensor<1>),
    params: Vec<Param>,
    weights: &mut Weights,
    adam: &mut Adam,
    lr: f32,
) -> Result<StepLoss, String> {
    let out = StepLoss { total: values(loss.clone())[0], reconstruction: values(reconstruction)[0], other: values(other)[0] };
    if !out.total.is_finite() {
        return Err(format!("{stage} step {step}: the loss is not finite"));
    }
    let grads = gradients(params, &loss.backward());
    adam.step(weights, &grads, lr, 1.0);
    Ok(out)
}

/// One VAE training step: returns the losses; `weights` are updated in place.
#[allow(clippy::too_many_arguments)]
pub fn vae_step(
    weights: &mut Weights,
    adam: &mut Adam,
    cfg: VaeConfig,
    ds: &Dataset,
    norm: &Normalizer,
    layout: Layout,
    seed: u64,
    step: usize,
    batch: usize,
    lr: f32,
) -> Result<StepLoss, String> {
    let (idx, mut rng) = batch_indices(seed, 1, step, ds.len(), batch);
    let (h, f) = normalised_batch(ds, norm, &idx, cfg.history);
    let m = Maker::cpu_training(Precision::F32);
    let enc = DiffEncoder::load(&m, weights, cfg)?;
    let dec = DiffDecoder::load(&m, weights, cfg)?;
    let params = m.take_params();
    let (b, nf) = (idx.len(), cfg.nfeats);
    let hist = m.tensor(&h, [b, cfg.history, nf]);
    let fut = m.tensor(&f, [b, cfg.future, nf]);
    let (mu, logvar) = enc.encode(hist.clone(), fut.clone());
    let eps = m.tensor(&normal(&mut rng, b * cfg.latent_tokens * cfg.latent_width), [b, cfg.latent_tokens, cfg.latent_width]);
    let z = mu.clone().add(logvar.clone().mul_scalar(0.5).exp().mul(eps));
    let rec = dec.decode(z, hist);
    let rec_loss = huber(rec.clone().sub(fut));
    let kl = logvar.clone().add_scalar(1.0).sub(mu.powi_scalar(2)).sub(logvar.exp()).mean().mul_scalar(-0.5);
    let mean = m.tensor(&norm.mean, [1, 1, nf]);
    let std = m.tensor(&norm.std, [1, 1, nf]);
    let delta = delta_consistency(rec.mul(std).add(mean), layout);
    let loss = rec_loss.clone().add(kl.mul_scalar(1e-6)).add(delta.clone().mul_scalar(100.0));
    finish_step("VAE", step, (loss, rec_loss, delta), params, weights, adam, lr)
}

/// `latent_std` of DART's `get_latent_scale`: the standard deviation of all elements of the encoded means of the
/// training primitives (plain f32 encoder, batches of 256).
pub fn latent_scale(weights: &Weights, cfg: VaeConfig, ds: &Dataset, norm: &Normalizer) -> Result<(f32, Vec<Vec<f32>>), String> {
    let enc = VaeEncoder::load(weights, cfg)?;
    let idx: Vec<usize> = (0..ds.len()).collect();
    let mut mus = Vec::with_capacity(ds.len());
    for chunk in idx.chunks(256) {
        let (h, f) = normalised_batch(ds, norm, chunk, cfg.history);
        let (hw, fw) = (cfg.history * cfg.nfeats, cfg.future * cfg.nfeats);
        let inputs: Vec<(&[f32], &[f32])> = (0..chunk.len()).map(|i| (&h[i * hw..(i + 1) * hw], &f[i * fw..(i + 1) * fw])).collect();
        mus.extend(enc.encode_many(&inputs).into_iter().map(|(mu, _)| mu));
    }
    let all: Vec<f64> = mus.iter().flatten().map(|&v| v as f64).collect();
    let mean = all.iter().sum::<f64>() / all.len().max(1) as f64;
    let std = (all.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / all.len().max(1) as f64).sqrt();
    if !(std.is_finite() && std > 0.0) {
        return Err(format!("the latents have standard deviation {std}"));
    }
    Ok((std as f32, mus))
}

/// What the denoiser stage trains on: the data, its scaled latents and the label embeddings.
pub struct DenoiserData<'a> {
    pub ds: &'a Dataset,
    pub norm: &'a Normalizer,
    /// `μ / latent_std` per primitive.
    pub latents: &'a [Vec<f32>],
    /// Embedding per label index.
    pub label_embeddings: &'a [Vec<f32>],
    /// Standard deviation of Gaussian noise added to the normalised history the denoiser sees (0 = none), so it
    /// learns to recover from the small errors its own rollouts feed back as history.
    pub history_noise: f32,
    /// When set, batches draw a label uniformly, then a primitive of that label (primitive indices per label), so
    /// rare actions are seen as often as common ones.
    pub by_label: Option<Vec<Vec<usize>>>,
}

/// One denoiser training step through the frozen decoder `vae`.
#[allow(clippy::too_many_arguments)]
pub fn denoiser_step(
    weights: &mut Weights,
    adam: &mut Adam,
    cfg: DenoiserConfig,
    vae: &Weights,
    vae_cfg: VaeConfig,
    data: &DenoiserData,
    schedule: &Schedule,
    seed: u64,
    step: usize,
    batch: usize,
    lr: f32,
) -> Result<StepLoss, String> {
    let ds = data.ds;
    let (mut idx, mut rng) = batch_indices(seed, 2, step, ds.len(), batch);
    if let Some(groups) = &data.by_label {
        let groups: Vec<&Vec<usize>> = groups.iter().filter(|g| !g.is_empty()).collect();
        for i in idx.iter_mut() {
            let g = groups[rng.below(groups.len())];
            *i = g[rng.below(g.len())];
        }
    }
    let (mut h, f) = normalised_batch(ds, data.norm, &idx, cfg.history);
    if data.history_noise > 0.0 {
        let noise = normal(&mut rng, h.len());
        for (v, n) in h.iter_mut().zip(noise) {
            *v += data.history_noise * n;
        }
    }
    let m = Maker::cpu_training(Precision::F32);
    let den = DiffDenoiser::load(&m, weights, cfg)?;
    let params = m.take_params();
    // The decoder's weights are constants of this graph.
    let frozen = Maker::cpu(Precision::F32);
    let dec = DiffDecoder::load(&frozen, vae, vae_cfg)?;
    let b = idx.len();
    let lw = cfg.latent_tokens * cfg.latent_width;
    let steps: Vec<usize> = (0..b).map(|_| rng.below(schedule.steps())).collect();
    let noise = normal(&mut rng, b * lw);
    let mut x0 = Vec::with_capacity(b * lw);
    let mut xt = Vec::with_capacity(b * lw);
    for (i, &s) in idx.iter().enumerate() {
        let ab = schedule.alphas_cumprod[steps[i]];
        for (k, &v) in data.latents[s].iter().enumerate() {
            x0.push(v);
            xt.push((ab.sqrt() * v as f64 + (1.0 - ab).sqrt() * noise[i * lw + k] as f64) as f32);
        }
    }
    let mut text = Vec::with_capacity(b * cfg.clip_dim);
    for &s in &idx {
        if rng.unit() < 0.1 {
            text.extend(std::iter::repeat_n(0.0f32, cfg.clip_dim));
        } else {
            text.extend_from_slice(&data.label_embeddings[ds.labels[s]]);
        }
    }
    let shape = [b, cfg.latent_tokens, cfg.latent_width];
    let hist = m.tensor(&h, [b, cfg.history, cfg.nfeats]);
    let pred = den.forward_steps(m.tensor(&xt, shape), &steps, hist.clone(), m.tensor(&text, [b, 1, cfg.clip_dim]));
    let lat_loss = huber(pred.clone().sub(m.tensor(&x0, shape)));
    let feat_loss = huber(dec.decode(pred, hist).sub(m.tensor(&f, [b, vae_cfg.future, cfg.nfeats])));
    let loss = lat_loss.clone().add(feat_loss.clone());
    finish_step("denoiser", step, (loss, lat_loss, feat_loss), params, weights, adam, lr)
}

/// One-hot label embeddings (the fixed table shipped with a trained model).
pub fn one_hot_table(labels: &[String]) -> crate::prompts::PromptTable {
    let dim = labels.len();
    let prompts = labels
        .iter()
        .enumerate()
        .map(|(i, l)| {
            let mut v = vec![0.0f32; dim];
            v[i] = 1.0;
            (l.clone(), v)
        })
        .collect();
    crate::prompts::PromptTable { dim, prompts }
}
