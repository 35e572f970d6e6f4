//! The layers DART's networks are made of, in f32 with PyTorch's exact semantics: `nn.Linear` (`y = x Wᵀ + b`,
//! W stored `[out, in]`), `nn.LayerNorm` (biased variance, eps inside the square root), exact erf GELU, and the
//! post-norm transformer encoder layer with packed q/k/v (`nn.MultiheadAttention`, queries scaled by
//! `head_dim^-½` before the product, softmax over keys).
//!
//! Activations are row-major `[tokens, features]` matrices for one sequence.

use crate::error::{MotionError, Result};
use std::collections::BTreeMap;

pub use crate::kernels::PANEL;
use crate::kernels::{PanelOut, SharedOut, back_columns, dot, panel_product};
use crate::pt::PtTensor;

/// Weights by name, as read from a checkpoint or a safetensors file.
pub type Weights = BTreeMap<String, PtTensor>;

/// A weight lookup that names what is missing or mis-shaped.
pub fn take(w: &Weights, name: &str, shape: &[usize]) -> Result<Vec<f32>> {
    let t = w.get(name).ok_or_else(|| MotionError::Weights(format!("missing weight `{name}`")))?;
    if t.shape != shape {
        return Err(MotionError::Weights(format!("weight `{name}` is {:?}, expected {shape:?}", t.shape)));
    }
    Ok(t.data.clone())
}

/// `nn.Linear`, with its weight packed for streaming: panels of [`PANEL`] output rows, each stored input-major
/// (`packed[(p·inputs + k)·PANEL + j] = W[p·PANEL + j, k]`, zero past the last output), so the micro-kernel reads
/// one contiguous run of memory per panel and keeps a block of input rows × one panel of outputs in registers.
#[derive(Clone, Debug)]
pub struct Linear {
    packed: Vec<f32>,
    /// The bias, zero-padded to whole panels (zeros without a bias).
    bias: Vec<[f32; PANEL]>,
    pub inputs: usize,
    pub outputs: usize,
}

impl Linear {
    /// From a row-major `[outputs, inputs]` weight.
    pub fn new(weight: &[f32], bias: Option<Vec<f32>>, inputs: usize, outputs: usize) -> Self {
        let panels = outputs.div_ceil(PANEL);
        let mut packed = vec![0.0f32; panels * inputs * PANEL];
        for o in 0..outputs {
            let (p, j) = (o / PANEL, o % PANEL);
            for k in 0..inputs {
                packed[(p * inputs + k) * PANEL + j] = weight[o * inputs + k];
            }
        }
        let mut padded = vec![[0.0f32; PANEL]; panels];
        for (o, b) in bias.iter().flatten().enumerate() {
            padded[o / PANEL][o % PANEL] = *b;
        }
        Linear { packed, bias: padded, inputs, outputs }
    }

    /// The weight `W[o, k]` back in row-major order.
    pub fn weight(&self) -> Vec<f32> {
        let n = self.inputs;
        let mut w = vec![0.0f32; self.outputs * n];
        for (o, row) in w.chunks_exact_mut(n).enumerate() {
            let (p, j) = (o / PANEL, o % PANEL);
            for (k, v) in row.iter_mut().enumerate() {
                *v = self.packed[(p * n + k) * PANEL + j];
            }
        }
        w
    }

    /// `dx = dy · W` (`dy` `[rows, outputs]` → `[rows, inputs]`): output gradients carried back to the inputs,
    /// reading the same packed weight as the forward pass (no transposed copy, so forward and backward passes share
    /// one working set in cache).
    pub fn backward_input(&self, dy: &[f32]) -> Vec<f32> {
        use rayon::prelude::*;
        let (n, m) = (self.inputs, self.outputs);
        let rows = dy.len() / m;
        let panels = m.div_ceil(PANEL);
        let stride = panels * PANEL;
        let mut padded = vec![0.0f32; rows * stride];
        for (dst, src) in padded.chunks_exact_mut(stride).zip(dy.chunks_exact(m)) {
            dst[..m].copy_from_slice(src);
        }
        let mut dx = vec![0.0f32; rows * n];
        let base = SharedOut(dx.as_mut_ptr());
        let block = 64usize;
        let run = |b: usize| {
            let cols = b * block..((b + 1) * block).min(n);
            // SAFETY: each task writes only its own columns `cols` of `dx`, which has `rows × n` values.
            unsafe { back_columns(&padded, stride, rows, &self.packed, n, cols, base.at(0)) }
        };
        let tasks = n.div_ceil(block);
        if split_panels(n * m * rows) {
            (0..tasks).into_par_iter().for_each(run);
        } else {
            (0..tasks).for_each(run);
        }
        dx
    }

    /// `x ↦ x W` without bias: the map that carries output gradients back to input gradients.
    pub fn transposed(&self) -> Linear {
        let (n, m) = (self.inputs, self.outputs);
        let w = self.weight();
        let mut wt = vec![0.0f32; n * m];
        for o in 0..m {
            for k in 0..n {
                wt[k * m + o] = w[o * n + k];
            }
        }
        Linear::new(&wt, None, m, n)
    }

    /// `prefix.weight` `[outputs, inputs]` and, when `bias`, `prefix.bias`.
    pub fn load(w: &Weights, prefix: &str, inputs: usize, outputs: usize, bias: bool) -> Result<Self> {
        let weight = take(w, &format!("{prefix}.weight"), &[outputs, inputs])?;
        let bias = if bias { Some(take(w, &format!("{prefix}.bias"), &[outputs])?) } else { None };
        Ok(Linear::new(&weight, bias, inputs, outputs))
    }

    /// `x` is `[rows, inputs]`. Large products begun outside the rayon pool are split over output panels on it
    /// ([`SPLIT_MACS`]); every panel is read from memory once for all rows.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        self.product(x, false)
    }

    /// `gelu(x Wᵀ + b)`, the activation applied as each block of outputs is stored.
    pub fn forward_gelu(&self, x: &[f32]) -> Vec<f32> {
        self.product(x, true)
    }

    fn product(&self, x: &[f32], gelu: bool) -> Vec<f32> {
        use rayon::prelude::*;
        let (n, m) = (self.inputs, self.outputs);
        let rows = x.len() / n;
        let mut y = vec![0.0f32; rows * m];
        let base = SharedOut(y.as_mut_ptr());
        let run = |p: usize| {
            let out = PanelOut { ptr: base.at(p * PANEL), stride: m, cols: PANEL.min(m - p * PANEL), bias: &self.bias[p], gelu };
            panel_product(x, n, rows, &self.packed[p * n * PANEL..(p + 1) * n * PANEL], out)
        };
        let panels = m.div_ceil(PANEL);
        if split_panels(n * m * rows) {
            (0..panels).into_par_iter().for_each(run);
        } else {
            (0..panels).for_each(run);
        }
        y
    }
}

/// The smallest product (multiply-adds) split over panels from outside the pool: handing work to the pool and
/// waiting for it costs tens of microseconds, about the time of 2M multiply-adds on one core of the 2-vCPU VM
/// (256 → 768 outputs: 20 rows 43.6 µs on one thread, 37.8 split over two; 5 rows 13.4 against 18.5).
/// Products begun on a pool thread are never split: there the caller has split its work already (the two
/// guidance branches of a DDIM step, one per thread), and splitting the default model's 5-row products as well
/// only adds wake-ups (the default model's optimisation iteration, both rules interleaved in one process, 300
/// runs: median 12.9 ms against 13.2 ms with the old rule, which split every product of 2^17 or more).
pub const SPLIT_MACS: usize = 1 << 21;

/// Whether a product of `macs` multiply-adds is split over its panels on the rayon pool: only from outside the pool
/// (a caller on a pool thread has already split the work above, as the two guidance branches of a DDIM step are),
/// and only when it is big enough to pay for handing it to the pool.
fn split_panels(macs: usize) -> bool {
    rayon::current_thread_index().is_none() && macs >= SPLIT_MACS
}

/// What a layer norm keeps for its backward pass.
#[derive(Clone, Debug, Default)]
pub struct NormTape {
    pub xhat: Vec<f32>,
    pub inv: Vec<f32>,
}

/// `nn.LayerNorm` over the last dimension.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub eps: f32,
}

impl LayerNorm {
    pub fn load(w: &Weights, prefix: &str, dim: usize) -> Result<Self> {
        Ok(LayerNorm { gamma: take(w, &format!("{prefix}.weight"), &[dim])?, beta: take(w, &format!("{prefix}.bias"), &[dim])?, eps: 1e-5 })
    }

    pub fn forward_in_place(&self, x: &mut [f32]) {
        self.forward_taped(x, None);
    }

    /// As [`Self::forward_in_place`], keeping the normalised values `x̂` and `1/σ` per row for the backward pass.
    pub fn forward_taped(&self, x: &mut [f32], mut tape: Option<&mut NormTape>) {
        let d = self.gamma.len();
        if tape.is_none() && x.len() >= 64 * d {
            use rayon::prelude::*;
            x.par_chunks_mut(16 * d).for_each(|rows| self.forward_taped(rows, None));
            return;
        }
        if let Some(t) = tape.as_deref_mut() {
            t.xhat.clear();
            t.inv.clear();
        }
        for row in x.chunks_mut(d) {
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / d as f64;
            let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
            let inv = 1.0 / (var + self.eps as f64).sqrt();
            for (k, v) in row.iter_mut().enumerate() {
                let xhat = ((*v as f64 - mean) * inv) as f32;
                if let Some(t) = tape.as_deref_mut() {
                    t.xhat.push(xhat);
                }
                *v = xhat * self.gamma[k] + self.beta[k];
            }
            if let Some(t) = tape.as_deref_mut() {
                t.inv.push(inv as f32);
            }
        }
    }

    /// `∂L/∂x` from `∂L/∂y`: `(1/σ)·(ĝ − mean(ĝ) − x̂·mean(ĝ ⊙ x̂))` with `ĝ = γ ⊙ ∂L/∂y`.
    pub fn backward(&self, tape: &NormTape, dy: &[f32]) -> Vec<f32> {
        let d = self.gamma.len();
        let mut dx = vec![0.0f32; dy.len()];
        for (r, (out, g)) in dx.chunks_exact_mut(d).zip(dy.chunks_exact(d)).enumerate() {
            let xhat = &tape.xhat[r * d..(r + 1) * d];
            let (mut m1, mut m2) = (0.0f64, 0.0f64);
            for k in 0..d {
                let gh = (g[k] * self.gamma[k]) as f64;
                m1 += gh;
                m2 += gh * xhat[k] as f64;
            }
            let (m1, m2) = (m1 / d as f64, m2 / d as f64);
            let inv = tape.inv[r] as f64;
            for k in 0..d {
                out[k] = (inv * ((g[k] * self.gamma[k]) as f64 - m1 - xhat[k] as f64 * m2)) as f32;
            }
        }
        dx
    }
}

/// Exact GELU, `x·Φ(x)` (`F.gelu` without the tanh approximation), in f64 as the reference
/// (`Φ(x) = ½·erfc(−x/√2)`, which keeps its relative accuracy in the negative tail where `1 + erf` cancels).
pub fn gelu(x: f32) -> f32 {
    (0.5 * x as f64 * libm::erfc(-x as f64 / std::f64::consts::SQRT_2)) as f32
}

/// `e^x` in f32 from operations the compiler vectorises: `x = n·ln2 + r` with `|r| ≤ ln2/2` (ln 2 split in two
/// parts so `r` is exact), a degree-7 Taylor polynomial for `e^r` (truncation ≤ 6e-9 relative), `2^n` from the
/// exponent bits.
#[inline(always)]
fn exp_f32(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Round to nearest by adding and removing 1.5·2²³ (exact in f32 for |v| < 2²²), which needs no `floor`: that
    // is a library call on x86-64 without SSE4.1 and would stop the loop from vectorising.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let n = (x * std::f32::consts::LOG2_E + ROUND) - ROUND;
    let r = x - n * LN2_HI - n * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    p * f32::from_bits(((n as i32 + 127) << 23) as u32)
}

/// GELU in f32 for the hot path: `Φ(x) = ½·erfc(−x/√2)` with the Chebyshev-fitted `erfc` of Numerical Recipes
/// (§6.2, `erfcc`; fractional error below 1.2e-7 everywhere), so the negative tail keeps its relative accuracy.
/// Branch-free, so a loop over it vectorises.
#[inline(always)]
pub fn gelu_fast(x: f32) -> f32 {
    let z = x.abs() * std::f32::consts::FRAC_1_SQRT_2;
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_2
        + t * (1.000_023_7
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07 + t * (-1.135_204 + t * (1.488_515_9 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let erfc = t * exp_f32(poly);
    let phi = if x >= 0.0 { 1.0 - 0.5 * erfc } else { 0.5 * erfc };
    x * phi
}

/// [`gelu_fast`] of every value, on the widest vectors this CPU has ([`gs_core::cpu::isa`]). Each build computes
/// the same IEEE operations (Rust never fuses a multiply and an add on its own), so every CPU gives the same bits;
/// the baseline x86-64 build ran this map on 4-lane SSE with a scalar float-to-integer conversion per value.
pub fn gelu_slice(u: &[f32]) -> Vec<f32> {
    let mut out = vec![0.0f32; u.len()];
    let run = |u: &[f32], out: &mut [f32]| {
        for (o, &x) in out.iter_mut().zip(u) {
            *o = gelu_fast(x);
        }
    };
    widest(u, &mut out, run);
    out
}

/// `g ← g · gelu'(u)` elementwise ([`gelu_fast_derivative`]), on the widest vectors this CPU has (as
/// [`gelu_slice`]).
pub fn mul_gelu_derivative(g: &mut [f32], u: &[f32]) {
    let run = |u: &[f32], g: &mut [f32]| {
        for (g, &x) in g.iter_mut().zip(u) {
            *g *= gelu_fast_derivative(x);
        }
    };
    widest(u, g, run);
}

/// Run an elementwise loop `f(input, output)` compiled for the widest vector instruction set this CPU has.
#[inline(always)]
fn widest(u: &[f32], out: &mut [f32], f: impl Fn(&[f32], &mut [f32])) {
    #[cfg(target_arch = "x86_64")]
    {
        #[target_feature(enable = "avx512f,avx512vl,avx2,fma")]
        fn avx512(u: &[f32], out: &mut [f32], f: &impl Fn(&[f32], &mut [f32])) {
            f(u, out)
        }
        #[target_feature(enable = "avx2,fma")]
        fn avx2(u: &[f32], out: &mut [f32], f: &impl Fn(&[f32], &mut [f32])) {
            f(u, out)
        }
        match gs_core::cpu::isa() {
            // SAFETY: `isa` found AVX-512F and VL (with AVX2 and FMA).
            gs_core::cpu::Isa::Avx512 => return unsafe { avx512(u, out, &f) },
            // SAFETY: `isa` found AVX2 and FMA.
            gs_core::cpu::Isa::Avx2 => return unsafe { avx2(u, out, &f) },
            _ => {}
        }
    }
    f(u, out)
}

/// `d gelu/dx = Φ(x) + x·φ(x)`, from the same f32 approximations as [`gelu_fast`].
#[inline(always)]
pub fn gelu_fast_derivative(x: f32) -> f32 {
    let cdf = if x == 0.0 { 0.5 } else { gelu_fast(x) / x };
    let pdf = exp_f32(-0.5 * x * x) * (0.5 * std::f32::consts::FRAC_2_SQRT_PI * std::f32::consts::FRAC_1_SQRT_2);
    cdf + x * pdf
}

pub fn silu(x: f32) -> f32 {
    x / (1.0 + (-x).exp())
}

/// A post-norm transformer encoder layer (`nn.TransformerEncoderLayer(norm_first=False, activation=gelu)`, or the
/// DETR-style layer MLD uses, which computes the same without positional inputs).
#[derive(Clone, Debug)]
pub struct EncoderLayer {
    pub in_proj: Linear,
    pub out_proj: Linear,
    pub linear1: Linear,
    pub linear2: Linear,
    pub norm1: LayerNorm,
    pub norm2: LayerNorm,
    pub heads: usize,
}

impl EncoderLayer {
    pub fn load(w: &Weights, prefix: &str, dim: usize, ff: usize, heads: usize) -> Result<Self> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(MotionError::Weights(format!("{dim} features cannot be split into {heads} heads")));
        }
        let in_proj = Linear::new(
            &take(w, &format!("{prefix}.self_attn.in_proj_weight"), &[3 * dim, dim])?,
            Some(take(w, &format!("{prefix}.self_attn.in_proj_bias"), &[3 * dim])?),
            dim,
            3 * dim,
        );
        Ok(EncoderLayer {
            in_proj,
            out_proj: Linear::load(w, &format!("{prefix}.self_attn.out_proj"), dim, dim, true)?,
            linear1: Linear::load(w, &format!("{prefix}.linear1"), dim, ff, true)?,
            linear2: Linear::load(w, &format!("{prefix}.linear2"), ff, dim, true)?,
            norm1: LayerNorm::load(w, &format!("{prefix}.norm1"), dim)?,
            norm2: LayerNorm::load(w, &format!("{prefix}.norm2"), dim)?,
            heads,
        })
    }

    /// `x` is `[tokens, dim]` for one sequence.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        self.forward_seqs(x, x.len() / self.out_proj.inputs)
    }

    /// `x` holds several sequences of `tokens` tokens each, `[sequences · tokens, dim]`; attention stays within
    /// each sequence, and the linear layers run over all rows at once (each weight read once).
    pub fn forward_seqs(&self, x: &[f32], tokens: usize) -> Vec<f32> {
        self.forward_taped(x, tokens, None)
    }

    /// The outputs of only the last `keep` tokens of each sequence, `[sequences · keep, dim]`: every token still
    /// serves as key and value, but the output projection and the feed-forward block run on the kept rows only
    /// (a network's last layer, when only its last token is read).
    pub fn forward_seqs_last(&self, x: &[f32], tokens: usize, keep: usize) -> Vec<f32> {
        let dim = self.out_proj.inputs;
        let attn = self.attention(x, tokens, None);
        let keep = keep.min(tokens);
        let gather =
            |m: &[f32]| -> Vec<f32> { m.chunks_exact(tokens * dim).flat_map(|s| s[(tokens - keep) * dim..].iter().copied()).collect() };
        self.finish(&gather(x), &gather(&attn), None)
    }

    /// As [`Self::forward_seqs`], filling `tape` with what [`Self::backward`] needs.
    pub fn forward_taped(&self, x: &[f32], tokens: usize, mut tape: Option<&mut LayerTape>) -> Vec<f32> {
        let attn = self.attention(x, tokens, tape.as_deref_mut());
        self.finish(x, &attn, tape)
    }

    /// Multi-head self-attention within each sequence, before the output projection.
    fn attention(&self, x: &[f32], tokens: usize, tape: Option<&mut LayerTape>) -> Vec<f32> {
        let dim = self.out_proj.inputs;
        let t = tokens;
        let hd = dim / self.heads;
        let qkv = self.in_proj.forward(x);
        let scale = 1.0 / (hd as f32).sqrt();
        let seqs = x.len() / (t * dim);
        let mut attn = vec![0.0f32; x.len()];
        let mut scores = vec![0.0f32; t];
        let mut probs = if tape.is_some() { vec![0.0f32; seqs * self.heads * t * t] } else { Vec::new() };
        if probs.is_empty() && seqs >= 8 {
            use rayon::prelude::*;
            attn.par_chunks_mut(t * dim).zip(qkv.par_chunks(t * 3 * dim)).for_each(|(attn, qkv)| {
                self.attend(qkv, attn, &mut vec![0.0f32; t], None, t, dim, hd, scale);
            });
        } else {
            for seq in 0..seqs {
                let qkv = &qkv[seq * t * 3 * dim..(seq + 1) * t * 3 * dim];
                let attn = &mut attn[seq * t * dim..(seq + 1) * t * dim];
                let probs =
                    if probs.is_empty() { None } else { Some(&mut probs[seq * self.heads * t * t..(seq + 1) * self.heads * t * t]) };
                self.attend(qkv, attn, &mut scores, probs, t, dim, hd, scale);
            }
        }
        if let Some(tp) = tape {
            tp.qkv = qkv;
            tp.probs = probs;
            tp.tokens = t;
        }
        attn
    }

    /// Output projection, residual, norm, feed-forward, residual, norm.
    fn finish(&self, x: &[f32], attn: &[f32], mut tape: Option<&mut LayerTape>) -> Vec<f32> {
        let sa = self.out_proj.forward(attn);
        let mut y: Vec<f32> = x.iter().zip(&sa).map(|(a, b)| a + b).collect();
        self.norm1.forward_taped(&mut y, tape.as_deref_mut().map(|t| &mut t.norm1));
        let hidden = match tape.as_deref_mut() {
            Some(tp) => {
                tp.pre_gelu = self.linear1.forward(&y);
                gelu_slice(&tp.pre_gelu)
            }
            None => self.linear1.forward_gelu(&y),
        };
        let ff = self.linear2.forward(&hidden);
        for (a, b) in y.iter_mut().zip(&ff) {
            *a += b;
        }
        self.norm2.forward_taped(&mut y, tape.map(|t| &mut t.norm2));
        y
    }

    /// `∂L/∂x` from `∂L/∂y` for a pass recorded in `tape`.
    pub fn backward(&self, tape: &LayerTape, dy: &[f32]) -> Vec<f32> {
        let dim = self.out_proj.inputs;
        let (t, hd) = (tape.tokens, dim / self.heads);
        let scale = 1.0 / (hd as f32).sqrt();
        let dz2 = self.norm2.backward(&tape.norm2, dy);
        let mut du = self.linear2.backward_input(&dz2);
        mul_gelu_derivative(&mut du, &tape.pre_gelu);
        let mut dy1 = self.linear1.backward_input(&du);
        for (a, b) in dy1.iter_mut().zip(&dz2) {
            *a += b;
        }
        let dz1 = self.norm1.backward(&tape.norm1, &dy1);
        let dattn = self.out_proj.backward_input(&dz1);
        let mut dqkv = vec![0.0f32; tape.qkv.len()];
        let mut dp = vec![0.0f32; t];
        for seq in 0..dy.len() / (t * dim) {
            let qkv = &tape.qkv[seq * t * 3 * dim..(seq + 1) * t * 3 * dim];
            let dq = &mut dqkv[seq * t * 3 * dim..(seq + 1) * t * 3 * dim];
            let da = &dattn[seq * t * dim..(seq + 1) * t * dim];
            for h in 0..self.heads {
                let probs = &tape.probs[((seq * self.heads + h) * t) * t..((seq * self.heads + h) * t + t) * t];
                let (qo, ko, vo) = (h * hd, dim + h * hd, 2 * dim + h * hd);
                for i in 0..t {
                    let p = &probs[i * t..(i + 1) * t];
                    let dai = &da[i * dim + h * hd..i * dim + (h + 1) * hd];
                    // dP_ij = dA_i · V_j; dS = P ⊙ (dP − Σ P dP).
                    let mut pdp = 0.0f32;
                    for j in 0..t {
                        dp[j] = dot(dai, &qkv[j * 3 * dim + vo..j * 3 * dim + vo + hd]);
                        pdp += p[j] * dp[j];
                    }
                    for j in 0..t {
                        let ds = p[j] * (dp[j] - pdp) * scale;
                        // dV_j += P_ij dA_i; dq_i += dS_ij K_j; dk_j += dS_ij q_i (scale folded into dS). Three
                        // loops over disjoint parts of `dq`, each element updated in the same (i, j) order as one
                        // loop would, so they vectorise without the aliasing checks of one loop over all three.
                        let add = |dst: &mut [f32], w: f32, src: &[f32]| {
                            for (d, s) in dst.iter_mut().zip(src) {
                                *d += w * s;
                            }
                        };
                        add(&mut dq[j * 3 * dim + vo..j * 3 * dim + vo + hd], p[j], dai);
                        add(&mut dq[i * 3 * dim + qo..i * 3 * dim + qo + hd], ds, &qkv[j * 3 * dim + ko..j * 3 * dim + ko + hd]);
                        add(&mut dq[j * 3 * dim + ko..j * 3 * dim + ko + hd], ds, &qkv[i * 3 * dim + qo..i * 3 * dim + qo + hd]);
                    }
                }
            }
        }
        let mut dx = self.in_proj.backward_input(&dqkv);
        for (a, b) in dx.iter_mut().zip(&dz1) {
            *a += b;
        }
        dx
    }

    #[allow(clippy::too_many_arguments)]
    fn attend(
        &self,
        qkv: &[f32],
        attn: &mut [f32],
        scores: &mut [f32],
        mut probs: Option<&mut [f32]>,
        t: usize,
        dim: usize,
        hd: usize,
        scale: f32,
    ) {
        let mut q = vec![0.0f32; hd];
        for h in 0..self.heads {
            for i in 0..t {
                for (a, v) in q.iter_mut().zip(&qkv[i * 3 * dim + h * hd..i * 3 * dim + (h + 1) * hd]) {
                    *a = v * scale;
                }
                for (j, s) in scores.iter_mut().enumerate() {
                    *s = dot(&q, &qkv[j * 3 * dim + dim + h * hd..j * 3 * dim + dim + (h + 1) * hd]);
                }
                let m = scores.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let mut sum = 0.0f32;
                for s in scores.iter_mut() {
                    *s = (*s - m).exp();
                    sum += *s;
                }
                for (j, s) in scores.iter().enumerate() {
                    let p = s / sum;
                    if let Some(pr) = probs.as_deref_mut() {
                        pr[(h * t + i) * t + j] = p;
                    }
                    let v = &qkv[j * 3 * dim + 2 * dim + h * hd..j * 3 * dim + 2 * dim + (h + 1) * hd];
                    for (o, vv) in attn[i * dim + h * hd..i * dim + (h + 1) * hd].iter_mut().zip(v) {
                        *o += p * vv;
                    }
                }
            }
        }
    }
}

/// What one encoder-layer pass keeps for its backward pass.
#[derive(Clone, Debug, Default)]
pub struct LayerTape {
    tokens: usize,
    qkv: Vec<f32>,
    /// Attention probabilities `[sequences, heads, tokens, tokens]`.
    probs: Vec<f32>,
    norm1: NormTape,
    pre_gelu: Vec<f32>,
    norm2: NormTape,
}

/// The sinusoidal table of MDM/DART's `PositionalEncoding`: `pe[p, 2i] = sin(p·e^{-2i·ln(10000)/d})`,
/// `pe[p, 2i+1] = cos(...)`, computed as PyTorch does (f32 `div_term`, f32 products).
pub fn sinusoid_row(position: usize, dim: usize) -> Vec<f32> {
    let mut row = vec![0.0f32; dim];
    for i in 0..dim / 2 {
        let div = ((2 * i) as f32 * (-(10000f32.ln()) / dim as f32)).exp();
        let arg = position as f32 * div;
        row[2 * i] = arg.sin();
        row[2 * i + 1] = arg.cos();
    }
    row
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kernels::panel_portable;

    /// The vectorised maps give the scalar functions' bits on every value: both tails, zero, the clamp of the
    /// exponent and subnormal inputs, on slices of lengths that leave every remainder of the vector width.
    #[test]
    fn the_vectorised_gelu_maps_give_the_scalar_bits() {
        let mut xs: Vec<f32> = (-4000..=4000).map(|i| i as f32 * 0.0037).collect();
        xs.extend([0.0, -0.0, 1e-40, -1e-40, 20.0, -20.0, 90.0, -90.0, 1e30, -1e30, f32::MIN_POSITIVE]);
        for len in [xs.len(), 1, 7, 15, 17, 33] {
            let u = &xs[xs.len() - len..];
            let fast = gelu_slice(u);
            let mut g: Vec<f32> = u.iter().map(|x| 1.0 + x * 0.25).collect();
            let g0 = g.clone();
            mul_gelu_derivative(&mut g, u);
            for (k, &x) in u.iter().enumerate() {
                assert_eq!(fast[k].to_bits(), gelu_fast(x).to_bits(), "gelu({x})");
                assert_eq!(g[k].to_bits(), (g0[k] * gelu_fast_derivative(x)).to_bits(), "gelu'({x})");
            }
        }
    }

    #[test]
    fn packed_linear_matches_the_definition() {
        let mut rng = gs_core::linalg::SplitMix64::new(9);
        for (inputs, outputs) in [(1usize, 1usize), (7, 33), (64, 276), (300, 65)] {
            let weight: Vec<f32> = (0..inputs * outputs).map(|_| rng.unit() as f32 - 0.5).collect();
            let bias: Vec<f32> = (0..outputs).map(|_| rng.unit() as f32).collect();
            let lin = Linear::new(&weight, Some(bias.clone()), inputs, outputs);
            for rows in [1usize, 2, 5, 12, 13, 30] {
                let x: Vec<f32> = (0..rows * inputs).map(|_| rng.unit() as f32 - 0.5).collect();
                let y = lin.forward(&x);
                for (r, yr) in y.chunks(outputs).enumerate() {
                    for (o, v) in yr.iter().enumerate() {
                        let want: f64 =
                            bias[o] as f64 + (0..inputs).map(|k| weight[o * inputs + k] as f64 * x[r * inputs + k] as f64).sum::<f64>();
                        assert!((*v as f64 - want).abs() < 1e-5 * (1.0 + inputs as f64).sqrt(), "{inputs}x{outputs} r{r} o{o}");
                    }
                }
                // The portable kernel gives the same numbers up to rounding.
                // The portable kernel gives the same numbers up to rounding.
                let mut first = vec![0.0f32; rows * PANEL];
                let out = PanelOut { ptr: first.as_mut_ptr(), stride: PANEL, cols: PANEL.min(outputs), bias: &lin.bias[0], gelu: false };
                panel_portable::<false>(&x, inputs, rows, &lin.packed[..inputs * PANEL], out);
                for r in 0..rows {
                    for j in 0..PANEL.min(outputs) {
                        assert!((first[r * PANEL + j] - y[r * outputs + j]).abs() < 1e-4);
                    }
                }
            }
        }
    }

    #[test]
    fn backward_input_is_the_transposed_product() {
        let mut rng = gs_core::linalg::SplitMix64::new(4);
        for (inputs, outputs) in [(1usize, 1usize), (7, 33), (64, 276), (301, 65), (512, 1536)] {
            let weight: Vec<f32> = (0..inputs * outputs).map(|_| rng.unit() as f32 - 0.5).collect();
            let lin = Linear::new(&weight, None, inputs, outputs);
            let back = lin.transposed();
            for rows in [1usize, 3, 10, 11, 23] {
                let dy: Vec<f32> = (0..rows * outputs).map(|_| rng.unit() as f32 - 0.5).collect();
                let (got, want) = (lin.backward_input(&dy), back.forward(&dy));
                let worst = got.iter().zip(&want).map(|(a, b)| (a - b).abs()).fold(0.0f32, f32::max);
                assert!(worst < 1e-5 * (outputs as f32).sqrt(), "{inputs}x{outputs} rows {rows}: {worst}");
            }
        }
    }

    #[test]
    fn fast_gelu_matches_the_exact_one() {
        let mut worst_abs = 0.0f64;
        let mut worst_rel = 0.0f64;
        for i in -20000..=20000 {
            let x = i as f32 * 1e-3;
            let (exact, fast) = (gelu(x) as f64, gelu_fast(x) as f64);
            worst_abs = worst_abs.max((fast - exact).abs());
            if exact.abs() > 1e-30 {
                worst_rel = worst_rel.max(((fast - exact) / exact).abs());
            }
        }
        // Absolute error below one f32 ulp of the largest value; relative error in the far negative tail is set by
        // the f32 rounding of z² inside the exponential (ulp(50) ≈ 4e-6), where `1 + erf` in f32 would give 0.
        assert!(worst_abs < 5e-7 && worst_rel < 5e-5, "abs {worst_abs:e} rel {worst_rel:e}");
        for x in [1e30f32, -1e30] {
            let g = gelu_fast(x);
            assert!(if x > 0.0 { g == x } else { g == 0.0 || g == -0.0 }, "{x} -> {g}");
        }
    }

    #[test]
    fn gelu_is_exact() {
        // Φ(1) = 0.841344746...
        assert!((gelu(1.0) - 0.841_344_7).abs() < 1e-7);
        assert!((gelu(-2.0) - -0.045_500_26).abs() < 1e-7);
    }

    #[test]
    fn layer_norm_normalises() {
        let ln = LayerNorm { gamma: vec![1.0; 4], beta: vec![0.0; 4], eps: 1e-5 };
        let mut x = vec![1.0, 2.0, 3.0, 4.0];
        ln.forward_in_place(&mut x);
        let mean: f32 = x.iter().sum::<f32>() / 4.0;
        let var: f32 = x.iter().map(|v| v * v).sum::<f32>() / 4.0;
        assert!(mean.abs() < 1e-6 && (var - 1.0 / (1.0 + 1e-5 / 1.25)).abs() < 1e-5, "{mean} {var}");
    }
}
