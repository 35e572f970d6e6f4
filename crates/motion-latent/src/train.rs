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
//!   through the frozen decoder. Options: Gaussian noise on the normalised history; DART's scheduled rollout
//!   training ([`RolloutTraining`]: the history is, with a probability that rises over training, the model's own
//!   rollout of the 1..K previous primitives, the target the real future in that history's frame); MDM's
//!   foot-contact loss ([`FootContact`]); label-balanced batches with an extra group of locomotion starts.
//! - Continuity (issue 17): [`seam_loss`] on the VAE (the first decoded frame and first step against the real ones,
//!   metres) and [`continuation_loss`] (the first decoded frame against the history carried on at its last
//!   velocity), on the denoiser's decoded prediction and on the VAE's decoding of mismatched latents.
//! - AdamW (β 0.9/0.999, ε 1e-8, weight decay 0.01 on matrices), global gradient-norm clip 1.0, linear warm-up and
//!   linear decay of the learning rate; every step's randomness comes from `(seed, stage, step)`, so a resumed run
//!   continues exactly as an uninterrupted one.

use crate::error::{MotionError, Result};
use std::collections::BTreeMap;

use burn::tensor::Tensor;
use glam::DVec3;
use gs_core::linalg::SplitMix64;
use gs_core::motion::Motion;

use crate::diff::{DiffDecoder, DiffDenoiser, DiffEncoder, Maker, Param, Precision, values};
use crate::diffusion::{Condition, ddim_many};
use crate::diffusion::{Schedule, normal};
use crate::geometry::{BodyFrame, Layout, Placement, features_from_frames, features_in_frame, frames_from_motion, recanonicalise};
use crate::model::{Denoiser, DenoiserConfig, VaeConfig, VaeDecoder, VaeEncoder};
use crate::nn::Weights;
use crate::rollout::Normalizer;

/// Primitives cut from clips: `[N, H + F, nfeats]` raw features (f32) and a label per primitive, with where each
/// came from (the clips' world frames are kept for scheduled rollout training).
#[derive(Clone, Debug, Default)]
pub struct Dataset {
    pub features: Vec<f32>,
    pub labels: Vec<usize>,
    pub nfeats: usize,
    pub frames: usize,
    /// `(clip, first frame)` per primitive.
    pub origin: Vec<(usize, usize)>,
    /// The canonical frame of each primitive in its clip's world.
    pub placements: Vec<Placement>,
    /// World frames per clip.
    pub clip_frames: Vec<Vec<BodyFrame>>,
    /// Primitive index by `(clip, first frame)`.
    pub by_origin: BTreeMap<(usize, usize), usize>,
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
) -> Result<Dataset> {
    let n = history + future;
    let mut ds = Dataset { nfeats: layout.width(), frames: n, ..Dataset::default() };
    for (k, (m, labels)) in clips.iter().enumerate() {
        let frames = frames_from_motion(m, layout).map_err(|e| MotionError::Data(format!("clip {k}: {e}")))?;
        if labels.len() != frames.len() {
            return Err(MotionError::Data(format!("clip {k}: {} labels for {} frames", labels.len(), frames.len())));
        }
        let mut start = 0;
        // Features of n frames need n + 1 (the deltas look one frame ahead).
        while start + n < frames.len() {
            let (f, place) = features_from_frames(&frames[start..start + n + 1], layout, pelvis_delta)
                .map_err(|e| MotionError::Data(format!("clip {k}: {e}")))?;
            if f.len() != n * ds.nfeats {
                return Err(MotionError::Data(format!("clip {k}: {} features for {n} frames", f.len())));
            }
            if f.iter().all(|v| v.is_finite()) {
                ds.features.extend(f.iter().map(|&v| v as f32));
                let mut count = BTreeMap::new();
                for &l in &labels[start + history..start + n] {
                    *count.entry(l).or_insert(0usize) += 1;
                }
                ds.labels.push(count.iter().max_by_key(|(l, c)| (**c, std::cmp::Reverse(**l))).map_or(0, |(l, _)| *l));
                ds.by_origin.insert((k, start), ds.origin.len());
                ds.origin.push((k, start));
                ds.placements.push(place);
            }
            start += stride.max(1);
        }
        ds.clip_frames.push(frames);
    }
    Ok(ds)
}

/// Per-dimension mean and standard deviation over every frame of every primitive (std floored at 1e-3).
pub fn fit_normalizer(ds: &Dataset) -> Result<Normalizer> {
    let f = ds.nfeats;
    let rows = ds.features.len() / f;
    if rows < 2 {
        return Err(MotionError::Data("too little data to normalise".into()));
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

/// The batch of primitive indices for `(seed, stage, step)`, and the generator for the step's other draws. Until
/// this was keyed with [`SplitMix64::keyed`], the key stepped by SplitMix64's own constant, so consecutive steps drew
/// nearly the same batch (63 of 64 primitives, and their noises, shifted by one): every model up to K4 trained on
/// far fewer distinct batches than its step count says.
fn batch_indices(seed: u64, stage: u64, step: usize, n: usize, batch: usize) -> (Vec<usize>, SplitMix64) {
    let mut rng = SplitMix64::keyed(&[seed, stage, step as u64]);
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

/// Normalised features `[B, F, nfeats]` back in metres and radians.
fn denormalised(m: &Maker, x: Tensor<3>, norm: &Normalizer) -> Tensor<3> {
    let nf = norm.mean.len();
    x.mul(m.tensor(&norm.std, [1, 1, nf])).add(m.tensor(&norm.mean, [1, 1, nf]))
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
) -> Result<StepLoss> {
    let out = StepLoss { total: values(loss.clone())[0], reconstruction: values(reconstruction)[0], other: values(other)[0] };
    if !out.total.is_finite() {
        return Err(MotionError::NotFinite(format!("{stage} step {step}: the loss is not finite")));
    }
    let grads = gradients(params, &loss.backward());
    adam.step(weights, &grads, lr, 1.0);
    Ok(out)
}

/// How a VAE step trains: everything, or only the decoder (its latent space, and so a trained denoiser, stays
/// valid), optionally with the foot-contact loss on the reconstruction.
#[derive(Clone, Debug, Default)]
pub struct VaeTraining {
    pub decoder_only: bool,
    pub foot_contact: Option<FootContact>,
    /// Weight of the seam loss ([`seam_loss`]; 0 = off).
    pub seam: f32,
    /// Weight of the continuation loss ([`continuation_loss`]) on the decoding of each history with another
    /// sample's latent (the batch's latents shifted by one): whatever the latent, the first decoded frame must carry
    /// the history on, as it must when a denoiser's sample meets the model's own history in a rollout (0 = off).
    pub continuation: f32,
}

/// The seam loss, in metres, on denormalised decoded `x` and real `real` futures `[B, F, nfeats]`: the mean
/// distance of the first future frame's joints and `transl` from the real ones, plus that of the first frame-to-frame
/// step of the joints. The next primitive's history is the end of this one, so a decoder that places a primitive a
/// few centimetres off (which the per-dimension Huber loss on normalised features hardly sees) makes every seam of a
/// rollout jump by the difference of two such offsets; this is the position and velocity the history fixes.
pub fn seam_loss(x: Tensor<3>, real: Tensor<3>, layout: Layout) -> Tensor<1> {
    let joints = |t: Tensor<3>, frame: usize| frame_joints(t, frame, layout);
    let first = mean_distance(joints(x.clone(), 0).sub(joints(real.clone(), 0)));
    let step = mean_distance(joints(x.clone(), 1).sub(joints(x.clone(), 0)).sub(joints(real.clone(), 1).sub(joints(real.clone(), 0))));
    let transl = |t: Tensor<3>| t.narrow(1, 0, 1).narrow(2, layout.transl().start, 3);
    first.add(step).add(mean_distance(transl(x).sub(transl(real))))
}

/// The joints of one frame of features `[B, F, nfeats]`, as `[B, J, 3]`.
fn frame_joints(t: Tensor<3>, frame: usize, layout: Layout) -> Tensor<3> {
    let b = t.dims()[0];
    t.narrow(1, frame, 1).narrow(2, layout.joints_pos().start, 3 * layout.joints).reshape([b, layout.joints, 3])
}

/// The mean length of the 3-vectors `d` `[B, N, 3]` (with a 1e-8 floor under the root, so the gradient is finite).
fn mean_distance(d: Tensor<3>) -> Tensor<1> {
    d.powi_scalar(2).sum_dim(2).add_scalar(1e-8).sqrt().mean()
}

/// The continuation loss, in metres, on denormalised decoded futures `x` `[B, F, nfeats]` against the histories
/// `history` `[B, H, nfeats]` they were decoded from (H ≥ 2): the mean distance of the first future frame's joints
/// from the history's last frame carried on at its last velocity, `‖x̂_0 − (2h_{H−1} − h_{H−2})‖`. Unlike
/// [`seam_loss`] it needs no real future, so it also holds where the history is the model's own rollout and the
/// real target future does not join it (scheduled rollout training teaches a jump there without it). Real motion
/// meets it to within one frame's acceleration (under 1 cm at 30 fps for walking).
pub fn continuation_loss(x: Tensor<3>, history: Tensor<3>, layout: Layout) -> Tensor<1> {
    let h = history.dims()[1];
    let carried = frame_joints(history.clone(), h - 1, layout).mul_scalar(2.0).sub(frame_joints(history, h - 2, layout));
    mean_distance(frame_joints(x, 0, layout).sub(carried))
}

/// Whether a VAE weight belongs to the decoder alone (the shared `skel_embedding` does not).
pub fn is_decoder_weight(name: &str) -> bool {
    ["decoder.", "decoder_latent_proj.", "final_layer.", "query_pos_decoder."].iter().any(|p| name.starts_with(p))
}

/// What the steps of the VAE stage train on and how (fixed for the stage).
pub struct VaeStage<'a> {
    pub cfg: VaeConfig,
    pub ds: &'a Dataset,
    pub norm: &'a Normalizer,
    pub layout: Layout,
    pub seed: u64,
    pub batch: usize,
    pub how: VaeTraining,
}

impl VaeStage<'_> {
    /// One VAE training step at `step` with learning rate `lr`: returns the losses; `weights` and `adam` are
    /// updated in place.
    pub fn step(&self, weights: &mut Weights, adam: &mut Adam, step: usize, lr: f32) -> Result<StepLoss> {
        let VaeStage { cfg, ds, norm, layout, seed, batch, ref how } = *self;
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
        let mismatched = (how.continuation > 0.0 && b > 1).then(|| {
            let shifted = Tensor::cat(vec![z.clone().narrow(0, 1, b - 1), z.clone().narrow(0, 0, 1)], 0);
            denormalised(&m, dec.decode(shifted, hist.clone()), norm)
        });
        let rec = dec.decode(z, hist.clone());
        let rec_loss = huber(rec.clone().sub(fut));
        let kl = logvar.clone().add_scalar(1.0).sub(mu.powi_scalar(2)).sub(logvar.exp()).mean().mul_scalar(-0.5);
        let rec_world = denormalised(&m, rec, norm);
        let delta = delta_consistency(rec_world.clone(), layout);
        let mut loss = rec_loss.clone().add(kl.mul_scalar(1e-6)).add(delta.clone().mul_scalar(100.0));
        if how.seam > 0.0 {
            let real = denormalised(&m, m.tensor(&f, [b, cfg.future, nf]), norm);
            loss = loss.add(seam_loss(rec_world.clone(), real, layout).mul_scalar(how.seam as f64));
        }
        if let Some(world) = mismatched {
            let history = denormalised(&m, hist, norm);
            loss = loss.add(continuation_loss(world, history, layout).mul_scalar(how.continuation as f64));
        }
        if let Some(foot) = &how.foot_contact {
            loss = loss.add(foot.term(&m, rec_world, &f, norm));
        }
        let params = if how.decoder_only { params.into_iter().filter(|p| is_decoder_weight(&p.name)).collect() } else { params };
        finish_step("VAE", step, (loss, rec_loss, delta), params, weights, adam, lr)
    }
}

/// `latent_std` of DART's `get_latent_scale`: the standard deviation of all elements of the encoded means of the
/// training primitives (plain f32 encoder, batches of 256).
pub fn latent_scale(weights: &Weights, cfg: VaeConfig, ds: &Dataset, norm: &Normalizer) -> Result<(f32, Vec<Vec<f32>>)> {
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
        return Err(MotionError::NotFinite(format!("the latents have standard deviation {std}")));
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
    /// Scheduled rollout training (DART `train_mld.py` stages 2–3); `None` trains on real histories only.
    pub rollout: Option<RolloutTraining<'a>>,
    /// The foot-contact loss; `None` leaves it out.
    pub foot_contact: Option<FootContact>,
    /// Weight of the continuation loss on the decoded prediction against the (clean) history it continues
    /// ([`continuation_loss`]; 0 = off).
    pub continuation: f32,
    pub layout: Layout,
}

/// The foot-contact loss of MDM (Tevet et al., ICLR 2023, `L_foot`), on the decoded future: wherever a foot joint
/// of the real future is planted (horizontal speed below `planted_speed`), the horizontal speed of the same joint
/// in the decoded prediction is penalised, `weight · mean_planted ‖p̂_xy,t+1 − p̂_xy,t‖·fps` (m/s). Without it the
/// small model's feet slide through their stance phases.
#[derive(Clone, Debug, PartialEq)]
pub struct FootContact {
    pub weight: f32,
    /// Weight of the foot-velocity term (MDM's velocity loss on the foot joints, in m/s): the decoded feet move as
    /// the real ones do on every frame, so keeping planted feet still does not slow the swing.
    pub velocity_weight: f32,
    /// Foot joint indices (SMPL: ankles 7, 8 and feet 10, 11).
    pub joints: Vec<usize>,
    pub planted_speed: f32,
    pub fps: f32,
    pub layout: Layout,
}

impl FootContact {
    /// The planted mask `[B, F − 1, feet]` of denormalised future features `[B, F, nfeats]` (f32, row-major).
    fn mask(&self, future: &[f32], batch: usize, frames: usize, nfeats: usize) -> Vec<f32> {
        let base = self.layout.joints_pos().start;
        let mut out = Vec::with_capacity(batch * (frames - 1) * self.joints.len());
        for b in 0..batch {
            for t in 0..frames - 1 {
                for &j in &self.joints {
                    let at = |f: usize, c: usize| future[(b * frames + f) * nfeats + base + 3 * j + c];
                    let speed = (at(t + 1, 0) - at(t, 0)).hypot(at(t + 1, 1) - at(t, 1)) * self.fps;
                    out.push(if speed < self.planted_speed { 1.0 } else { 0.0 });
                }
            }
        }
        out
    }

    /// The weighted loss on the denormalised decoded future `world` `[B, F, nfeats]`, planted where the real
    /// future (`real`, normalised, row-major) is.
    fn term(&self, m: &Maker, world: Tensor<3>, real: &[f32], norm: &Normalizer) -> Tensor<1> {
        let [b, frames, nf] = world.dims();
        let real: Vec<f32> = real.iter().enumerate().map(|(k, v)| v * norm.std[k % nf] + norm.mean[k % nf]).collect();
        let mask = m.tensor(&self.mask(&real, b, frames, nf), [b, frames - 1, self.joints.len()]);
        let contact = self.loss(world.clone(), mask);
        if self.velocity_weight <= 0.0 {
            return contact;
        }
        let velocity = self.velocity_loss(world, m.tensor(&real, [b, frames, nf]));
        contact.add(velocity)
    }

    /// `velocity_weight · mean_{b,t,foot} ‖Δx̂ − Δx‖·fps` on the denormalised decoded `x` and real `real` futures.
    fn velocity_loss(&self, x: Tensor<3>, real: Tensor<3>) -> Tensor<1> {
        let errors: Vec<Tensor<3>> = self
            .joints
            .iter()
            .map(|&j| self.steps(x.clone(), j, 3).sub(self.steps(real.clone(), j, 3)).powi_scalar(2).sum_dim(2).add_scalar(1e-8).sqrt())
            .collect();
        Tensor::cat(errors, 2).mean().mul_scalar((self.fps * self.velocity_weight) as f64)
    }

    /// Frame-to-frame steps `[B, F − 1, dims]` of the first `dims` coordinates of joint `j` in `x` `[B, F, nfeats]`.
    fn steps(&self, x: Tensor<3>, j: usize, dims: usize) -> Tensor<3> {
        let frames = x.dims()[1];
        let p = x.narrow(2, self.layout.joints_pos().start + 3 * j, dims);
        p.clone().narrow(1, 1, frames - 1).sub(p.narrow(1, 0, frames - 1))
    }

    /// The loss on the denormalised decoded future `x` `[B, F, nfeats]` with the planted `mask`.
    fn loss(&self, x: Tensor<3>, mask: Tensor<3>) -> Tensor<1> {
        let speeds: Vec<Tensor<3>> = self
            .joints
            .iter()
            .map(|&j| self.steps(x.clone(), j, 2).powi_scalar(2).sum_dim(2).add_scalar(1e-8).sqrt().mul_scalar(self.fps as f64))
            .collect();
        let speed = Tensor::cat(speeds, 2);
        let planted = mask.clone().sum().add_scalar(1.0);
        speed.mul(mask).sum().div(planted).mul_scalar(self.weight as f64)
    }
}

/// Scheduled rollout training: with probability `probability(step)` a training primitive's history is not the real
/// one but what the model itself predicts when it rolls out 1..=`max_chain` primitives from the real history that
/// many primitives earlier (guided DDIM, as `aha motion` samples); the target future is the clip's real one,
/// expressed in the canonical frame of the predicted history (so the model learns to steer back to the real
/// trajectory), and the target latent is its encoding with that history. This is what removes the exposure bias of
/// training on real histories only (drift, and never leaving a standing history).
pub struct RolloutTraining<'a> {
    /// The frozen VAE's decoder and encoder (plain f32) and its latent scale.
    pub decoder: &'a VaeDecoder,
    pub encoder: &'a VaeEncoder,
    pub latent_std: f32,
    pub layout: Layout,
    pub guidance: f32,
    /// Longest chain of predicted primitives before the trained one.
    pub max_chain: usize,
    /// Final probability of a predicted history; it rises linearly from 0 over the first `ramp` of the steps.
    pub probability: f32,
    pub ramp: f32,
}

impl RolloutTraining<'_> {
    /// The probability of a predicted history at `step` of `steps`.
    pub fn probability_at(&self, step: usize, steps: usize) -> f32 {
        let ramp_steps = (self.ramp * steps as f32).max(1.0);
        self.probability * (step as f32 / ramp_steps).min(1.0)
    }
}

/// One training sample of the denoiser stage: normalised history and future, and the scaled target latent.
struct DenoiserSample {
    history: Vec<f32>,
    future: Vec<f32>,
    latent: Vec<f32>,
}

/// The real future frames of primitive `target` (after its `history` frames) as features in the canonical frame
/// `place`; with the primitive's own placement these are its stored future rows.
pub fn real_future_in_frame(ds: &Dataset, target: usize, history: usize, layout: Layout, place: &Placement) -> Vec<f64> {
    let (clip, start) = ds.origin[target];
    let future = ds.frames - history;
    features_in_frame(&ds.clip_frames[clip][start + history..start + history + future + 1], layout, place)
}

/// What the steps of the denoiser stage train on and how (fixed for the stage).
pub struct DenoiserStage<'a> {
    pub cfg: DenoiserConfig,
    /// The frozen VAE the decoded-feature loss runs through.
    pub vae: &'a Weights,
    pub vae_cfg: VaeConfig,
    pub data: DenoiserData<'a>,
    pub schedule: &'a Schedule,
    pub seed: u64,
    /// The stage's length (the rollout probability ramps over it).
    pub steps: usize,
    pub batch: usize,
}

/// Replace the samples of the `chains` (`(batch slot, chain length)`) by scheduled-rollout ones: each target
/// primitive's history is the current denoiser's own rollout from the real history `length` primitives earlier.
fn rollout_samples(
    den: &Denoiser,
    stage: &DenoiserStage,
    r: &RolloutTraining,
    (idx, chains): (&[usize], &[(usize, usize)]),
    rng: &mut SplitMix64,
    samples: &mut [DenoiserSample],
) -> Result<()> {
    let (data, schedule) = (&stage.data, stage.schedule);
    let ds = data.ds;
    let (h, fut) = (den.cfg.history, ds.frames - den.cfg.history);
    let w = ds.nfeats;
    let latent = den.cfg.latent_tokens * den.cfg.latent_width;
    // Per chain: the current (denormalised) history, its placement, and the primitive being generated next.
    let mut state: Vec<(Vec<f64>, Placement, usize)> = chains
        .iter()
        .map(|&(slot, len)| {
            let (clip, start) = ds.origin[idx[slot]];
            let first = ds.by_origin[&(clip, start - len * fut)];
            let hist: Vec<f64> = ds.sample(first)[..h * w].iter().map(|&v| v as f64).collect();
            (hist, ds.placements[first], first)
        })
        .collect();
    let longest = chains.iter().map(|c| c.1).max().unwrap_or(0);
    for step in 0..longest {
        let active: Vec<usize> = (0..chains.len()).filter(|&c| chains[c].1 > step).collect();
        let norm_hist: Vec<Vec<f32>> = active.iter().map(|&c| data.norm.normalize(&state[c].0)).collect();
        let conds: Vec<Condition> = active
            .iter()
            .zip(&norm_hist)
            .map(|(&c, hn)| Condition { history: hn, text: &data.label_embeddings[ds.labels[state[c].2]], guidance: r.guidance })
            .collect();
        let noises: Vec<Vec<f32>> = active.iter().map(|_| normal(rng, latent)).collect();
        let x0 = ddim_many(den, schedule, &noises, &conds);
        let inputs: Vec<(&[f32], &[f32])> = x0.iter().zip(&norm_hist).map(|(z, hn)| (z.as_slice(), hn.as_slice())).collect();
        let futures = r.decoder.decode_many(&inputs);
        for (&c, future) in active.iter().zip(futures) {
            let (hist, place, current) = &state[c];
            let mut window = hist.clone();
            window.extend(data.norm.denormalize(&future));
            let (next_hist, _, _, next_place) = recanonicalise(&window[window.len() - h * w..], r.layout, place);
            let (clip, start) = ds.origin[*current];
            let next = *ds.by_origin.get(&(clip, start + fut)).ok_or_else(|| MotionError::Data("a rollout chain left its clip".into()))?;
            if next_hist.iter().any(|v| !v.is_finite()) {
                return Err(MotionError::NotFinite("a training rollout produced a non-finite history".into()));
            }
            state[c] = (next_hist, next_place, next);
        }
    }
    let mut pairs = Vec::with_capacity(chains.len());
    for (c, &(slot, _)) in chains.iter().enumerate() {
        let (hist, place, target) = &state[c];
        let future = real_future_in_frame(ds, *target, h, r.layout, place);
        pairs.push((slot, data.norm.normalize(hist), data.norm.normalize(&future)));
    }
    let inputs: Vec<(&[f32], &[f32])> = pairs.iter().map(|(_, a, b)| (a.as_slice(), b.as_slice())).collect();
    let encoded = r.encoder.encode_many(&inputs);
    for ((slot, history, future), (mu, _)) in pairs.into_iter().zip(encoded) {
        samples[slot] = DenoiserSample { history, future, latent: mu.iter().map(|v| v / r.latent_std).collect() };
    }
    Ok(())
}

impl DenoiserStage<'_> {
    /// One denoiser training step at `step` with learning rate `lr`, through the frozen decoder: returns the
    /// losses; `weights` and `adam` are updated in place.
    pub fn step(&self, weights: &mut Weights, adam: &mut Adam, step: usize, lr: f32) -> Result<StepLoss> {
        denoiser_step(self, weights, adam, step, lr)
    }
}

fn denoiser_step(stage: &DenoiserStage, weights: &mut Weights, adam: &mut Adam, step: usize, lr: f32) -> Result<StepLoss> {
    let DenoiserStage { cfg, vae, vae_cfg, ref data, schedule, seed, steps, batch } = *stage;
    let ds = data.ds;
    let (mut idx, mut rng) = batch_indices(seed, 2, step, ds.len(), batch);
    if let Some(groups) = &data.by_label {
        let groups: Vec<&Vec<usize>> = groups.iter().filter(|g| !g.is_empty()).collect();
        for i in idx.iter_mut() {
            let g = groups[rng.below(groups.len())];
            *i = g[rng.below(g.len())];
        }
    }
    let (hw, fw) = (cfg.history * ds.nfeats, (ds.frames - cfg.history) * ds.nfeats);
    let (h, f) = normalised_batch(ds, data.norm, &idx, cfg.history);
    let mut samples: Vec<DenoiserSample> = idx
        .iter()
        .enumerate()
        .map(|(i, &s)| DenoiserSample {
            history: h[i * hw..(i + 1) * hw].to_vec(),
            future: f[i * fw..(i + 1) * fw].to_vec(),
            latent: data.latents[s].clone(),
        })
        .collect();
    if let Some(r) = &data.rollout {
        let p = r.probability_at(step, steps);
        let fut = ds.frames - cfg.history;
        let mut chains = Vec::new();
        for (slot, &i) in idx.iter().enumerate() {
            if r.max_chain == 0 || rng.unit() >= p as f64 {
                continue;
            }
            let (clip, start) = ds.origin[i];
            // The longest chain (up to a random length) whose earlier primitives all exist.
            let want = 1 + rng.below(r.max_chain);
            let len = (1..=want).take_while(|k| start >= k * fut && ds.by_origin.contains_key(&(clip, start - k * fut))).count();
            if len > 0 {
                chains.push((slot, len));
            }
        }
        if !chains.is_empty() {
            let den = Denoiser::load(weights, cfg)?;
            rollout_samples(&den, stage, r, (&idx, &chains), &mut rng, &mut samples)?;
        }
    }
    let mut h: Vec<f32> = samples.iter().flat_map(|s| s.history.iter().copied()).collect();
    let clean_history = (data.continuation > 0.0).then(|| h.clone());
    let f: Vec<f32> = samples.iter().flat_map(|s| s.future.iter().copied()).collect();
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
    let t: Vec<usize> = (0..b).map(|_| rng.below(schedule.steps())).collect();
    let noise = normal(&mut rng, b * lw);
    let mut x0 = Vec::with_capacity(b * lw);
    let mut xt = Vec::with_capacity(b * lw);
    for (i, sample) in samples.iter().enumerate() {
        let ab = schedule.alphas_cumprod[t[i]];
        for (k, &v) in sample.latent.iter().enumerate() {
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
    let pred = den.forward_steps(m.tensor(&xt, shape), &t, hist.clone(), m.tensor(&text, [b, 1, cfg.clip_dim]));
    let lat_loss = huber(pred.clone().sub(m.tensor(&x0, shape)));
    let decoded = dec.decode(pred, hist);
    let feat_loss = huber(decoded.clone().sub(m.tensor(&f, [b, vae_cfg.future, cfg.nfeats])));
    let mut loss = lat_loss.clone().add(feat_loss.clone());
    // The decoded prediction in metres, only when a loss needs it.
    let world = (clean_history.is_some() || data.foot_contact.is_some()).then(|| denormalised(&m, decoded, data.norm));
    if let (Some(clean), Some(world)) = (clean_history, &world) {
        let history = denormalised(&m, m.tensor(&clean, [b, cfg.history, cfg.nfeats]), data.norm);
        loss = loss.add(continuation_loss(world.clone(), history, data.layout).mul_scalar(data.continuation as f64));
    }
    if let (Some(foot), Some(world)) = (&data.foot_contact, world) {
        loss = loss.add(foot.term(&m, world, &f, data.norm));
    }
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

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A 22-joint toy clip: the pelvis walks along a curve at about 1 m/s, the other joints sway around it.
    pub(crate) fn toy_clip(frames: usize) -> Motion {
        let j = 22;
        let mut poses = Vec::new();
        let mut joints = Vec::new();
        let mut trans = Vec::new();
        for t in 0..frames {
            let s = t as f64 / 30.0;
            let yaw = 0.3 * s;
            let pelvis = DVec3::new(s.sin() * 2.0, 1.0 - s.cos(), 0.9 + 0.02 * (6.0 * s).sin());
            trans.push(pelvis.to_array());
            for k in 0..j {
                poses.push([0.1 * (s + k as f64).sin(), 0.05 * k as f64 * s.cos(), if k == 0 { yaw } else { 0.02 }]);
                let off = DVec3::new(0.1 * (k % 3) as f64 - 0.1, 0.05 * (k % 5) as f64, -0.04 * k as f64 + 0.5);
                joints.push((pelvis + glam::DMat3::from_rotation_z(yaw) * off + DVec3::Z * 0.01 * (s * k as f64).sin()).to_array());
            }
        }
        Motion {
            fps: 30.0,
            joint_names: (0..j).map(|k| format!("j{k}")).collect(),
            parents: None,
            poses,
            trans,
            betas: vec![0.0; 10],
            gender: "neutral".into(),
            joints: Some(joints),
            contacts: None,
            actions: None,
            steps: None,
        }
    }

    #[test]
    fn the_real_future_in_a_primitives_own_frame_is_its_stored_future() {
        let clip = toy_clip(60);
        let ds = primitives(&[(clip, vec![0; 60])], Layout::DART, DVec3::new(0.0, -0.2, 0.0), 2, 8, 4).unwrap();
        assert_eq!(ds.len(), 13);
        let w = ds.nfeats;
        for i in [0, 5, 10] {
            assert_eq!(ds.by_origin[&ds.origin[i]], i);
            let future = real_future_in_frame(&ds, i, 2, Layout::DART, &ds.placements[i]);
            let stored = &ds.sample(i)[2 * w..];
            assert_eq!(future.len(), stored.len());
            let worst = future.iter().zip(stored).map(|(a, b)| (*a as f32 - b).abs()).fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "primitive {i}: {worst}");
            // In the frame of the primitive 8 frames later the same frames are not the stored rows.
            let later = ds.by_origin[&(0, ds.origin[i].1 + 8)];
            let moved = real_future_in_frame(&ds, i, 2, Layout::DART, &ds.placements[later]);
            assert!(moved.iter().zip(stored).any(|(a, b)| (*a as f32 - b).abs() > 0.05));
        }
    }

    #[test]
    fn the_continuation_loss_is_the_distance_from_the_history_carried_on() {
        let layout = Layout::DART;
        let nf = layout.width();
        let base = layout.joints_pos().start;
        // Every joint moves 2 cm/frame along x over the history; the future's first frame continues it exactly,
        // or lands 3 cm off along y.
        let frame = |x: f32, y: f32| -> Vec<f32> {
            let mut row = vec![0.0f32; nf];
            for j in 0..layout.joints {
                row[base + 3 * j] = x + 0.1 * j as f32;
                row[base + 3 * j + 1] = y;
            }
            row
        };
        let history: Vec<f32> = [frame(0.0, 0.0), frame(0.02, 0.0)].concat();
        let m = Maker::cpu_training(Precision::F64);
        let loss = |first: Vec<f32>| {
            let future: Vec<f32> = [first, frame(0.06, 0.0)].concat();
            let l = continuation_loss(m.tensor(&future, [1, 2, nf]), m.tensor(&history, [1, 2, nf]), layout);
            crate::diff::values(l)[0]
        };
        assert!(loss(frame(0.04, 0.0)) < 1e-3);
        assert!((loss(frame(0.04, 0.03)) - 0.03).abs() < 1e-3);
        // Stopping dead is a 2 cm miss.
        assert!((loss(frame(0.02, 0.0)) - 0.02).abs() < 1e-3);
    }

    #[test]
    fn foot_losses_penalise_planted_feet_that_move_and_swing_feet_that_lag() {
        // DART's layout, one foot joint (10) looked at.
        let layout = Layout::DART;
        let nf = layout.width();
        let frames = 3;
        let foot_x = layout.joints_pos().start + 3 * 10;
        // Real: the foot planted for frames 0-1, then swinging 3 cm/frame (0.9 m/s at 30 fps).
        let mut real = vec![0.0f32; frames * nf];
        real[2 * nf + foot_x] = 0.03;
        let norm = Normalizer::new(vec![0.0; nf], vec![1.0; nf]).unwrap();
        let m = Maker::cpu_training(Precision::F64);
        let loss = |pred: &[f32], weight: f32, velocity_weight: f32| {
            let foot = FootContact { weight, velocity_weight, joints: vec![10], planted_speed: 0.2, fps: 30.0, layout };
            let x = m.tensor(pred, [1, frames, nf]);
            crate::diff::values(foot.term(&m, x, &real, &norm))[0]
        };
        // A prediction equal to the real future costs (almost) nothing.
        assert!(loss(&real, 1.0, 1.0) < 1e-2);
        // Sliding 1 cm/frame through the planted frame: 0.3 m/s over the one planted step (+ the 1e-4 floor).
        let mut slide = real.clone();
        slide[nf + foot_x] = 0.01;
        slide[2 * nf + foot_x] = 0.04;
        let contact = loss(&slide, 1.0, 0.0);
        assert!((contact - 0.3 / 2.0).abs() < 1e-2, "{contact}");
        // A swing that lags (foot still at frame 2): no planted frame moves, so only the velocity term sees it:
        // mean over the two steps of |0 - 0.9| m/s = 0.45.
        let mut lag = real.clone();
        lag[2 * nf + foot_x] = 0.0;
        assert!(loss(&lag, 1.0, 0.0) < 1e-2);
        let velocity = loss(&lag, 0.0, 1.0);
        assert!((velocity - 0.45).abs() < 1e-2, "{velocity}");
    }
}
