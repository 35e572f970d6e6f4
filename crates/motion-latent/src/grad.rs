//! Hand-written reverse mode through one primitive on the plain f32 path: guided DDIM from the start noise, the
//! VAE decode and the world placement of the joints, differentiated with respect to the start noise and the history
//! (the networks' weights and the text are constants, so no weight gradient is ever formed).
//!
//! Per DDIM step (η = 0) the update is affine in `x_t` and the guided prediction,
//! `x_{t−1} = α_t·x̂0 + β_t·x_t` with `α_t = √ᾱ_{t−1} − √(1−ᾱ_{t−1})/√(1/ᾱ_t − 1)` and
//! `β_t = √(1−ᾱ_{t−1})·√(1/ᾱ_t)/√(1/ᾱ_t − 1)`, and `x̂0 = (1−s)·f(x_t, ∅) + s·f(x_t, c)`, so
//! `∂L/∂x_t = β_t·∂L/∂x_{t−1} + J_∅ᵀ((1−s)·α_t·∂L/∂x_{t−1}) + J_cᵀ(s·α_t·∂L/∂x_{t−1})`. Each `Jᵀv` is one backward
//! pass through the denoiser recorded in the forward pass (see [`crate::nn::EncoderLayer::backward`]). The same
//! chain on burn's autodiff is in [`crate::diff`]; this one exists because it is 3-5x faster.
//!
//! The two guidance branches of each step run on two rayon threads, forward and backward (`rayon::join`): a
//! sequence's numbers do not depend on the others in its batch, so the bits are those of one batch of both, and the
//! one join per step replaces a fork per linear layer of work too small to share (the default model's
//! optimisation iteration, `cargo bench -p motion-latent --bench primitive -- "default model"`: 26-29 → 16-20 ms on
//! the 2-vCPU AVX2 VM; one thread 31 ms).

use glam::DVec3;

use crate::diffusion::{Condition, Schedule};
use crate::geometry::Layout;
use crate::model::{DecoderTape, Denoiser, DenoiserTape, VaeDecoder};
use crate::rollout::Normalizer;

/// The two networks and the schedule, for forward-with-tape and backward passes (the backward passes read the
/// same packed weights as the forward ones).
pub struct PrimitiveGrad<'m> {
    pub denoiser: &'m Denoiser,
    pub decoder: &'m VaeDecoder,
    pub schedule: &'m Schedule,
}

/// What a forward pass keeps: one denoiser tape per step with its affine coefficients, and the decoder's tape.
pub struct PrimitiveTape {
    guidance: Vec<f32>,
    /// Per step: the conditional and the unconditional branch's tapes, and the step's affine coefficients.
    steps: Vec<([DenoiserTape; 2], f64, f64)>,
    decoder: DecoderTape,
}

impl<'m> PrimitiveGrad<'m> {
    pub fn new(denoiser: &'m Denoiser, decoder: &'m VaeDecoder, schedule: &'m Schedule) -> Self {
        PrimitiveGrad { denoiser, decoder, schedule }
    }

    /// Guided DDIM from each start noise, then decode: the normalised future features per sample (the same numbers
    /// as [`crate::diffusion::ddim_many`] + [`VaeDecoder::decode_many`]) and the tape for [`Self::backward`].
    pub fn forward(&self, noises: &[Vec<f32>], conds: &[Condition]) -> (Vec<Vec<f32>>, PrimitiveTape) {
        let mut xs: Vec<Vec<f32>> = noises.to_vec();
        let zeros: Vec<Vec<f32>> = conds.iter().map(|c| vec![0.0f32; c.text.len()]).collect();
        let mut steps = Vec::with_capacity(self.schedule.steps());
        for t in (0..self.schedule.steps()).rev() {
            let inputs = crate::diffusion::guided_inputs(&xs, conds, &zeros);
            let (cond, uncond) = inputs.split_at(xs.len());
            // The two guidance branches on two threads (each sequence's numbers do not depend on the others in its
            // batch, so the bits are those of one batch of both).
            let ((mut out, tape_c), (out_u, tape_u)) =
                rayon::join(|| self.denoiser.forward_taped(cond, t), || self.denoiser.forward_taped(uncond, t));
            out.extend(out_u);
            crate::diffusion::ddim_step_many(self.schedule, t, &mut xs, &out, conds);
            let ab = self.schedule.alphas_cumprod[t];
            let ab_prev = self.schedule.alphas_cumprod_prev[t];
            let (r, rm1) = ((1.0 / ab).sqrt(), (1.0 / ab - 1.0).sqrt());
            let alpha = ab_prev.sqrt() - (1.0 - ab_prev).sqrt() / rm1;
            let beta = (1.0 - ab_prev).sqrt() * r / rm1;
            steps.push(([tape_c, tape_u], alpha, beta));
        }
        let inputs: Vec<(&[f32], &[f32])> = xs.iter().zip(conds).map(|(z, c)| (&z[..], c.history)).collect();
        let (features, decoder) = self.decoder.decode_taped(&inputs);
        let guidance = conds.iter().map(|c| c.guidance).collect();
        (features, PrimitiveTape { guidance, steps, decoder })
    }

    /// `∂L/∂noise` per sample from `∂L/∂features` (normalised future features, as [`Self::forward`] returns them).
    pub fn backward(&self, tape: &PrimitiveTape, d_features: &[Vec<f32>]) -> Vec<Vec<f32>> {
        self.backward_inputs(tape, d_features).into_iter().map(|(dz, _)| dz).collect()
    }

    /// `(∂L/∂noise, ∂L/∂history)` per sample from `∂L/∂features`: the history (normalised, as in the sample's
    /// [`Condition`]) enters the decoder and both branches of every denoiser step, and its gradient is the sum over
    /// all of them. [`crate::snippet`] chains primitives through it.
    pub fn backward_inputs(&self, tape: &PrimitiveTape, d_features: &[Vec<f32>]) -> Vec<(Vec<f32>, Vec<f32>)> {
        let (mut dx, mut dh): (Vec<Vec<f32>>, Vec<Vec<f32>>) = self.decoder.backward_inputs(&tape.decoder, d_features).into_iter().unzip();
        for ([tape_c, tape_u], alpha, beta) in tape.steps.iter().rev() {
            let branch = |weight: &dyn Fn(f64) -> f64| -> Vec<Vec<f32>> {
                dx.iter()
                    .enumerate()
                    .map(|(i, g)| {
                        let w = weight(tape.guidance[i] as f64) * alpha;
                        g.iter().map(|v| (w * *v as f64) as f32).collect()
                    })
                    .collect()
            };
            let (d_c, d_u) = (branch(&|s| s), branch(&|s| 1.0 - s));
            let (through_c, through_u) =
                rayon::join(|| self.denoiser.backward_inputs(tape_c, &d_c), || self.denoiser.backward_inputs(tape_u, &d_u));
            for (i, g) in dx.iter_mut().enumerate() {
                for (k, v) in g.iter_mut().enumerate() {
                    *v = (*beta * *v as f64) as f32 + through_c[i].0[k] + through_u[i].0[k];
                }
                for (k, v) in dh[i].iter_mut().enumerate() {
                    *v += through_c[i].1[k] + through_u[i].1[k];
                }
            }
        }
        dx.into_iter().zip(dh).collect()
    }
}

/// World joints `[F·J·3]` of normalised future features: denormalised, the joint slots placed by `rotation`
/// (row-major) and `translation`.
pub fn world_joints(features: &[f32], norm: &Normalizer, layout: Layout, rotation: &[f64; 9], translation: DVec3) -> Vec<f32> {
    let nf = norm.mean.len();
    let range = layout.joints_pos();
    let mut out = Vec::with_capacity(features.len() / nf * 3 * layout.joints);
    for frame in features.chunks_exact(nf) {
        for j in 0..layout.joints {
            let p: [f64; 3] = std::array::from_fn(|a| {
                let i = range.start + 3 * j + a;
                (frame[i] * norm.std[i] + norm.mean[i]) as f64
            });
            for row in 0..3 {
                let v = rotation[3 * row] * p[0] + rotation[3 * row + 1] * p[1] + rotation[3 * row + 2] * p[2] + translation[row];
                out.push(v as f32);
            }
        }
    }
    out
}

/// `∂L/∂features` (normalised) from `∂L/∂(world joints)` for [`world_joints`]: `std ⊙ Rᵀ·g` in the joint slots,
/// zero elsewhere.
pub fn world_joints_backward(d_joints: &[f32], norm: &Normalizer, layout: Layout, rotation: &[f64; 9]) -> Vec<f32> {
    let nf = norm.mean.len();
    let range = layout.joints_pos();
    let frames = d_joints.len() / (3 * layout.joints);
    let mut out = vec![0.0f32; frames * nf];
    for f in 0..frames {
        for j in 0..layout.joints {
            let g = &d_joints[(f * layout.joints + j) * 3..(f * layout.joints + j) * 3 + 3];
            for a in 0..3 {
                let rt = rotation[a] * g[0] as f64 + rotation[3 + a] * g[1] as f64 + rotation[6 + a] * g[2] as f64;
                let i = range.start + 3 * j + a;
                out[f * nf + i] = (rt * norm.std[i] as f64) as f32;
            }
        }
    }
    out
}
