//! The layers DART's networks are made of, in f32 with PyTorch's exact semantics: `nn.Linear` (`y = x Wᵀ + b`,
//! W stored `[out, in]`), `nn.LayerNorm` (biased variance, eps inside the square root), exact erf GELU, and the
//! post-norm transformer encoder layer with packed q/k/v (`nn.MultiheadAttention`, queries scaled by
//! `head_dim^-½` before the product, softmax over keys).
//!
//! Activations are row-major `[tokens, features]` matrices for one sequence.

use std::collections::BTreeMap;

use crate::pt::PtTensor;

/// Weights by name, as read from a checkpoint or a safetensors file.
pub type Weights = BTreeMap<String, PtTensor>;

/// A weight lookup that names what is missing or mis-shaped.
pub fn take(w: &Weights, name: &str, shape: &[usize]) -> Result<Vec<f32>, String> {
    let t = w.get(name).ok_or_else(|| format!("missing weight `{name}`"))?;
    if t.shape != shape {
        return Err(format!("weight `{name}` is {:?}, expected {shape:?}", t.shape));
    }
    Ok(t.data.clone())
}

/// `nn.Linear`.
#[derive(Clone, Debug)]
pub struct Linear {
    pub weight: Vec<f32>,
    pub bias: Option<Vec<f32>>,
    pub inputs: usize,
    pub outputs: usize,
}

#[inline(always)]
fn dot(a: &[f32], b: &[f32]) -> f32 {
    // 32 independent partial sums: four 8-wide vectors, so the loop is not bound by one add chain.
    let mut acc = [0.0f32; 32];
    let (ca, cb) = (a.chunks_exact(32), b.chunks_exact(32));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..32 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Dot products of one weight row with `R` input rows at once: one pass over the weight row, `R` 8-lane
/// accumulators (kept in vector registers), so the loop is bound by multiply-adds rather than by loads or by one
/// addition chain.
#[inline(always)]
fn multi_dot<const R: usize, const FUSED: bool>(w: &[f32], xs: &[&[f32]; R]) -> [f32; R] {
    let n = w.len();
    let mut acc = [[0.0f32; 8]; R];
    let full = n / 8 * 8;
    let mut k = 0;
    while k < full {
        let wc: &[f32; 8] = w[k..k + 8].try_into().unwrap_or(&[0.0; 8]);
        for r in 0..R {
            let xc: &[f32; 8] = xs[r][k..k + 8].try_into().unwrap_or(&[0.0; 8]);
            for l in 0..8 {
                // Fused multiply-add only where the CPU has it (the call is a slow software routine otherwise).
                acc[r][l] = if FUSED { wc[l].mul_add(xc[l], acc[r][l]) } else { acc[r][l] + wc[l] * xc[l] };
            }
        }
        k += 8;
    }
    let mut out = [0.0f32; R];
    for r in 0..R {
        let a = &acc[r];
        let mut s = ((a[0] + a[4]) + (a[1] + a[5])) + ((a[2] + a[6]) + (a[3] + a[7]));
        for j in full..n {
            s += w[j] * xs[r][j];
        }
        out[r] = s;
    }
    out
}

/// `out[o - first][r] = w[o] · x[r]` for a block of output rows `first..` (weights `[outputs, n]`, inputs
/// `[rows, n]`): each weight row is read from memory once and used for up to 8 input rows per pass.
#[inline(always)]
fn block_dots<const FUSED: bool>(w: &[f32], x: &[f32], n: usize, rows: usize, first: usize, out: &mut [f32]) {
    let xrow = |r: usize| &x[r * n..(r + 1) * n];
    for (k, col) in out.chunks_mut(rows).enumerate() {
        let wr = &w[(first + k) * n..(first + k + 1) * n];
        let mut r = 0;
        while r < rows {
            let left = rows - r;
            if (10..16).contains(&left) {
                let d = multi_dot::<10, FUSED>(wr, &std::array::from_fn(|i| xrow(r + i)));
                col[r..r + 10].copy_from_slice(&d);
                r += 10;
            } else if left >= 8 {
                let d = multi_dot::<8, FUSED>(wr, &std::array::from_fn(|i| xrow(r + i)));
                col[r..r + 8].copy_from_slice(&d);
                r += 8;
            } else if left >= 4 {
                let d = multi_dot::<4, FUSED>(wr, &std::array::from_fn(|i| xrow(r + i)));
                col[r..r + 4].copy_from_slice(&d);
                r += 4;
            } else if left >= 2 {
                let d = multi_dot::<2, FUSED>(wr, &std::array::from_fn(|i| xrow(r + i)));
                col[r..r + 2].copy_from_slice(&d);
                r += 2;
            } else {
                col[r] = multi_dot::<1, FUSED>(wr, &[xrow(r)])[0];
                r += 1;
            }
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn block_dots_avx2(w: &[f32], x: &[f32], n: usize, rows: usize, first: usize, out: &mut [f32]) {
    block_dots::<true>(w, x, n, rows, first, out)
}

fn has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        static AVX2: std::sync::OnceLock<bool> = std::sync::OnceLock::new();
        *AVX2.get_or_init(|| std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"))
    }
    #[cfg(not(target_arch = "x86_64"))]
    false
}

impl Linear {
    /// `prefix.weight` `[outputs, inputs]` and, when `bias`, `prefix.bias`.
    pub fn load(w: &Weights, prefix: &str, inputs: usize, outputs: usize, bias: bool) -> Result<Self, String> {
        Ok(Linear {
            weight: take(w, &format!("{prefix}.weight"), &[outputs, inputs])?,
            bias: if bias { Some(take(w, &format!("{prefix}.bias"), &[outputs])?) } else { None },
            inputs,
            outputs,
        })
    }

    /// `x` is `[rows, inputs]`. Large layers are split over output blocks on the rayon pool.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        use rayon::prelude::*;
        let (n, m) = (self.inputs, self.outputs);
        let rows = x.len() / n;
        let mut yt = vec![0.0f32; rows * m];
        let block = 32usize;
        let avx2 = has_avx2();
        let run = |first: usize, out: &mut [f32]| {
            #[cfg(target_arch = "x86_64")]
            if avx2 {
                // SAFETY: the CPU supports AVX2 and FMA (checked by `has_avx2`).
                unsafe { block_dots_avx2(&self.weight, x, n, rows, first, out) };
                return;
            }
            let _ = avx2;
            block_dots::<false>(&self.weight, x, n, rows, first, out)
        };
        if n * m >= 1 << 16 {
            yt.par_chunks_mut(block * rows).enumerate().for_each(|(b, out)| run(b * block, out));
        } else {
            run(0, &mut yt);
        }
        let mut y = vec![0.0f32; rows * m];
        for o in 0..m {
            let b = self.bias.as_ref().map_or(0.0, |b| b[o]);
            for r in 0..rows {
                y[r * m + o] = yt[o * rows + r] + b;
            }
        }
        y
    }
}

/// `nn.LayerNorm` over the last dimension.
#[derive(Clone, Debug)]
pub struct LayerNorm {
    pub gamma: Vec<f32>,
    pub beta: Vec<f32>,
    pub eps: f32,
}

impl LayerNorm {
    pub fn load(w: &Weights, prefix: &str, dim: usize) -> Result<Self, String> {
        Ok(LayerNorm { gamma: take(w, &format!("{prefix}.weight"), &[dim])?, beta: take(w, &format!("{prefix}.bias"), &[dim])?, eps: 1e-5 })
    }

    pub fn forward_in_place(&self, x: &mut [f32]) {
        let d = self.gamma.len();
        for row in x.chunks_mut(d) {
            let mean = row.iter().map(|&v| v as f64).sum::<f64>() / d as f64;
            let var = row.iter().map(|&v| (v as f64 - mean).powi(2)).sum::<f64>() / d as f64;
            let inv = 1.0 / (var + self.eps as f64).sqrt();
            for (k, v) in row.iter_mut().enumerate() {
                *v = ((*v as f64 - mean) * inv) as f32 * self.gamma[k] + self.beta[k];
            }
        }
    }
}

/// Exact GELU, `x·Φ(x)` (`F.gelu` without the tanh approximation).
pub fn gelu(x: f32) -> f32 {
    (0.5 * x as f64 * (1.0 + libm::erf(x as f64 / std::f64::consts::SQRT_2))) as f32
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
    pub fn load(w: &Weights, prefix: &str, dim: usize, ff: usize, heads: usize) -> Result<Self, String> {
        if heads == 0 || !dim.is_multiple_of(heads) {
            return Err(format!("{dim} features cannot be split into {heads} heads"));
        }
        let in_proj = Linear {
            weight: take(w, &format!("{prefix}.self_attn.in_proj_weight"), &[3 * dim, dim])?,
            bias: Some(take(w, &format!("{prefix}.self_attn.in_proj_bias"), &[3 * dim])?),
            inputs: dim,
            outputs: 3 * dim,
        };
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
        let dim = self.out_proj.inputs;
        let t = tokens;
        let hd = dim / self.heads;
        let qkv = self.in_proj.forward(x);
        let scale = 1.0 / (hd as f32).sqrt();
        let mut attn = vec![0.0f32; x.len()];
        let mut scores = vec![0.0f32; t];
        for seq in 0..x.len() / (t * dim) {
            let qkv = &qkv[seq * t * 3 * dim..(seq + 1) * t * 3 * dim];
            let attn = &mut attn[seq * t * dim..(seq + 1) * t * dim];
            self.attend(qkv, attn, &mut scores, t, dim, hd, scale);
        }
        self.finish(x, &attn)
    }

    #[allow(clippy::too_many_arguments)]
    fn attend(&self, qkv: &[f32], attn: &mut [f32], scores: &mut [f32], t: usize, dim: usize, hd: usize, scale: f32) {
        for h in 0..self.heads {
            for i in 0..t {
                let q: Vec<f32> = qkv[i * 3 * dim + h * hd..i * 3 * dim + (h + 1) * hd].iter().map(|v| v * scale).collect();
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
                    let v = &qkv[j * 3 * dim + 2 * dim + h * hd..j * 3 * dim + 2 * dim + (h + 1) * hd];
                    for (o, vv) in attn[i * dim + h * hd..i * dim + (h + 1) * hd].iter_mut().zip(v) {
                        *o += p * vv;
                    }
                }
            }
        }
    }

    fn finish(&self, x: &[f32], attn: &[f32]) -> Vec<f32> {
        let sa = self.out_proj.forward(attn);
        let mut y: Vec<f32> = x.iter().zip(&sa).map(|(a, b)| a + b).collect();
        self.norm1.forward_in_place(&mut y);
        let mut hidden = self.linear1.forward(&y);
        for v in hidden.iter_mut() {
            *v = gelu(*v);
        }
        let ff = self.linear2.forward(&hidden);
        for (a, b) in y.iter_mut().zip(&ff) {
            *a += b;
        }
        self.norm2.forward_in_place(&mut y);
        y
    }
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
