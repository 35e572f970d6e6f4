//! DART's diffusion (`diffusion/gaussian_diffusion.py`, `respace.py`; `dart_motion.md` §1.6-1.7): the cosine
//! schedule `ᾱ(s) = cos²((s + 0.008)/1.008 · π/2)`, `β_i = min(1 − ᾱ((i+1)/T)/ᾱ(i/T), 0.999)`, x0 prediction,
//! the DDIM (η = 0) and DDPM (FIXED_SMALL variance) samplers, and classifier-free guidance
//! `x0 = x0_u + s·(x0_c − x0_u)` with a zero text vector as the unconditional input.

use gs_core::linalg::SplitMix64;

use crate::model::Denoiser;

/// The noise schedule, float64 as DART computes it.
#[derive(Clone, Debug, PartialEq)]
pub struct Schedule {
    pub betas: Vec<f64>,
    pub alphas_cumprod: Vec<f64>,
    pub alphas_cumprod_prev: Vec<f64>,
    pub posterior_variance: Vec<f64>,
    pub posterior_log_variance: Vec<f64>,
    pub posterior_mean_coef1: Vec<f64>,
    pub posterior_mean_coef2: Vec<f64>,
}

impl Schedule {
    pub fn cosine(steps: usize) -> Schedule {
        let abar = |s: f64| ((s + 0.008) / 1.008 * std::f64::consts::FRAC_PI_2).cos().powi(2);
        let betas: Vec<f64> =
            (0..steps).map(|i| (1.0 - abar((i + 1) as f64 / steps as f64) / abar(i as f64 / steps as f64)).min(0.999)).collect();
        let mut alphas_cumprod = Vec::with_capacity(steps);
        let mut acc = 1.0;
        for b in &betas {
            acc *= 1.0 - b;
            alphas_cumprod.push(acc);
        }
        let alphas_cumprod_prev: Vec<f64> = std::iter::once(1.0).chain(alphas_cumprod[..steps - 1].iter().copied()).collect();
        let posterior_variance: Vec<f64> =
            (0..steps).map(|t| betas[t] * (1.0 - alphas_cumprod_prev[t]) / (1.0 - alphas_cumprod[t])).collect();
        let posterior_log_variance: Vec<f64> =
            (0..steps).map(|t| if t == 0 { posterior_variance[1.min(steps - 1)] } else { posterior_variance[t] }.ln()).collect();
        let posterior_mean_coef1 = (0..steps).map(|t| betas[t] * alphas_cumprod_prev[t].sqrt() / (1.0 - alphas_cumprod[t])).collect();
        let posterior_mean_coef2 =
            (0..steps).map(|t| (1.0 - alphas_cumprod_prev[t]) * (1.0 - betas[t]).sqrt() / (1.0 - alphas_cumprod[t])).collect();
        Schedule {
            betas,
            alphas_cumprod,
            alphas_cumprod_prev,
            posterior_variance,
            posterior_log_variance,
            posterior_mean_coef1,
            posterior_mean_coef2,
        }
    }

    pub fn steps(&self) -> usize {
        self.betas.len()
    }
}

/// What the samplers condition on, per sample: normalised history `[H, nfeats]`, text embedding, guidance scale.
pub struct Condition<'a> {
    pub history: &'a [f32],
    pub text: &'a [f32],
    pub guidance: f32,
}

/// One guided x0 prediction: the conditional and unconditional passes (zero text) as one batch, combined.
pub fn guided_x0(model: &Denoiser, x_t: &[f32], t: usize, c: &Condition) -> Vec<f32> {
    let zeros = vec![0.0f32; c.text.len()];
    let mut both = branches(model, &[(x_t, c.history, c.text), (x_t, c.history, &zeros)], t);
    let uncond = both.pop().unwrap_or_default();
    let cond = both.pop().unwrap_or_default();
    uncond.iter().zip(&cond).map(|(u, k)| u + c.guidance * (k - u)).collect()
}

/// The denoiser on guided inputs (the conditional passes, then as many unconditional ones): each half on its own
/// rayon thread. A sequence's numbers do not depend on the others in its batch, so the bits are those of one batch.
fn branches(model: &Denoiser, inputs: &[(&[f32], &[f32], &[f32])], t: usize) -> Vec<Vec<f32>> {
    let (cond, uncond) = inputs.split_at(inputs.len() / 2);
    let (mut out, rest) = rayon::join(|| model.forward_many(cond, t), || model.forward_many(uncond, t));
    out.extend(rest);
    out
}

/// Per DDIM step, from t = T−1 down to 0: the input x_t and the predicted x0.
pub type DdimTrace = Vec<(Vec<f32>, Vec<f32>)>;

/// The DDIM (η = 0) chain from `noise` (x_T); returns the final latent and the trace.
pub fn ddim(model: &Denoiser, sched: &Schedule, noise: &[f32], c: &Condition) -> (Vec<f32>, DdimTrace) {
    let mut x = noise.to_vec();
    let mut trace = Vec::with_capacity(sched.steps());
    for t in (0..sched.steps()).rev() {
        let x0 = guided_x0(model, &x, t, c);
        let ab = sched.alphas_cumprod[t];
        let ab_prev = sched.alphas_cumprod_prev[t];
        let (r, rm1) = ((1.0 / ab).sqrt(), (1.0 / ab - 1.0).sqrt());
        let next: Vec<f32> = x
            .iter()
            .zip(&x0)
            .map(|(&xt, &p)| {
                let eps = (r * xt as f64 - p as f64) / rm1;
                (p as f64 * ab_prev.sqrt() + (1.0 - ab_prev).sqrt() * eps) as f32
            })
            .collect();
        trace.push((x, x0));
        x = next;
    }
    (x, trace)
}

/// DDIM for several samples at once: every step runs all conditional and unconditional passes as one batch.
pub fn ddim_many(model: &Denoiser, sched: &Schedule, noises: &[Vec<f32>], conds: &[Condition]) -> Vec<Vec<f32>> {
    let mut xs: Vec<Vec<f32>> = noises.to_vec();
    let zeros: Vec<Vec<f32>> = conds.iter().map(|c| vec![0.0f32; c.text.len()]).collect();
    for t in (0..sched.steps()).rev() {
        let out = branches(model, &guided_inputs(&xs, conds, &zeros), t);
        ddim_step_many(sched, t, &mut xs, &out, conds);
    }
    xs
}

/// The denoiser inputs of one guided step for several samples: all conditional passes, then all unconditional ones
/// (`zeros` holds a zero text vector per sample).
pub fn guided_inputs<'a>(xs: &'a [Vec<f32>], conds: &[Condition<'a>], zeros: &'a [Vec<f32>]) -> Vec<(&'a [f32], &'a [f32], &'a [f32])> {
    let mut inputs: Vec<(&[f32], &[f32], &[f32])> = Vec::with_capacity(2 * xs.len());
    for (x, c) in xs.iter().zip(conds) {
        inputs.push((x, c.history, c.text));
    }
    for ((x, c), z) in xs.iter().zip(conds).zip(zeros) {
        inputs.push((x, c.history, z));
    }
    inputs
}

/// One DDIM (η = 0) step for every sample from the batched predictions `out` (conditional ones first, as
/// [`guided_inputs`] orders them), in f64 as DART computes it.
pub fn ddim_step_many(sched: &Schedule, t: usize, xs: &mut [Vec<f32>], out: &[Vec<f32>], conds: &[Condition]) {
    let b = xs.len();
    let ab = sched.alphas_cumprod[t];
    let ab_prev = sched.alphas_cumprod_prev[t];
    let (r, rm1) = ((1.0 / ab).sqrt(), (1.0 / ab - 1.0).sqrt());
    for (i, x) in xs.iter_mut().enumerate() {
        let g = conds[i].guidance;
        *x = x
            .iter()
            .zip(out[i].iter().zip(&out[b + i]))
            .map(|(&xt, (&k, &u))| {
                let p = (u + g * (k - u)) as f64;
                let eps = (r * xt as f64 - p) / rm1;
                (p * ab_prev.sqrt() + (1.0 - ab_prev).sqrt() * eps) as f32
            })
            .collect();
    }
}

/// Standard normal draws (Box-Muller on the seeded generator).
pub fn normal(rng: &mut SplitMix64, n: usize) -> Vec<f32> {
    (0..n)
        .map(|_| {
            let (u, v) = (rng.unit().max(1e-300), rng.unit());
            ((-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()) as f32
        })
        .collect()
}

/// The DDPM ancestral sampler (DART's `p_sample_loop`, no clipping), seeded.
pub fn ddpm(model: &Denoiser, sched: &Schedule, noise: &[f32], c: &Condition, rng: &mut SplitMix64) -> Vec<f32> {
    let mut x = noise.to_vec();
    for t in (0..sched.steps()).rev() {
        let x0 = guided_x0(model, &x, t, c);
        let (c1, c2) = (sched.posterior_mean_coef1[t], sched.posterior_mean_coef2[t]);
        let sigma = (0.5 * sched.posterior_log_variance[t]).exp();
        let eps = if t > 0 { normal(rng, x.len()) } else { vec![0.0; x.len()] };
        x = x.iter().zip(&x0).zip(&eps).map(|((&xt, &p), &e)| (c1 * p as f64 + c2 * xt as f64 + sigma * e as f64) as f32).collect();
    }
    x
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_matches_the_reference_table() {
        let s = Schedule::cosine(10);
        // dart_motion.md §1.6 (float64).
        assert!((s.betas[0] - 0.0279072629).abs() < 1e-10);
        assert!((s.betas[9] - 0.999).abs() < 1e-12);
        assert!((s.alphas_cumprod[4] - 0.4938435904).abs() < 1e-10);
        assert!((s.posterior_variance[5] - 0.2379426322).abs() < 1e-10);
        assert!((s.posterior_mean_coef1[3] - 0.4458766740).abs() < 1e-10);
        assert!((s.posterior_mean_coef2[8] - 0.4698529981).abs() < 1e-10);
        assert!((s.posterior_log_variance[0] - s.posterior_variance[1].ln()).abs() < 1e-15);
    }
}
