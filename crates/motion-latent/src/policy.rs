//! The locomotion policy: DART's reach-location network (`PolicyReachLocationMLP`, `control/policy/policy.py`;
//! `dart_motion.md` §2.1) plus DIMOS's egocentric walkability grid as a fifth input (§2.2), with its forward pass,
//! its hand-written reverse mode (for PPO) and the Gaussian action distribution.
//!
//! Observation row (in this order; [`PolicyConfig::obs_dim`] values):
//! `goal` 4 (unit xy direction pelvis → goal in the canonical frame, clipped to ±60° around the body's forward,
//! and the distance clipped to 5 m), `text` (the model's text embedding), `motion` (the H un-normalised canonical
//! history frames), `scene` 1 (floor height minus the pelvis height), `grid` N² (the walkability grid,
//! walkable +1 and blocked −1 as DIMOS encodes it; absent for DART's policy).
//!
//! Network (LeakyReLU(0.01) after every Linear except the two heads' outputs): one Linear encoder per input to
//! `h`; their outputs concatenated (motion, text, goal, scene, grid — the order the state dict registers them; the
//! released checkpoint is not here to confirm it) → `embedding_encoder` Linear k·h → h; actor and critic each two
//! residual blocks `x + act(L₂(act(L₁ x)))` and an output Linear; `mean = 4·tanh(actor)`, `std =
//! exp(clamp(actor_logstd, −1, 1))` (state-independent), value = critic. Zero-init trick (`use_zero_init`): the
//! actor's output weights × 0.01 and biases 0, so a fresh policy samples start noises close to N(0, 1).
//!
//! Weights live under DART's key names ([`crate::config::policy_keys`]), so a DART policy state dict loads as is
//! and the project's own policies are written as safetensors with the same names. Products are
//! `matrixmultiply`'s SGEMM (row-major `[rows, features]`, weights `[out, in]`): `y = x Wᵀ + b`,
//! `∂W += ∂yᵀ x`, `∂x = ∂y W`.

use std::collections::BTreeMap;

use crate::config::{Spec, policy_keys};
use crate::error::{MotionError, Result};
use crate::nn::Weights;
use crate::pt::PtTensor;

/// LeakyReLU slope of DART's policy.
pub const LEAKY: f32 = 0.01;
/// `mean = MEAN_SCALE · tanh(actor)` (`use_tanh_scale`).
pub const MEAN_SCALE: f32 = 4.0;
/// `actor_logstd` is clamped to this range.
pub const LOGSTD_RANGE: [f32; 2] = [-1.0, 1.0];
/// The goal direction is clipped to this many degrees around the body's forward, the distance to this many metres.
pub const GOAL_ANGLE_CLIP_DEG: f64 = 60.0;
pub const GOAL_DIST_CLIP_M: f64 = 5.0;

/// Sizes of a policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct PolicyConfig {
    /// History frames and features per frame of the motion model it drives.
    pub history: usize,
    pub nfeats: usize,
    /// Text-embedding width of that model.
    pub text_dim: usize,
    /// Action width: the model's latent (tokens × width).
    pub action: usize,
    /// Hidden width of every encoder and head.
    pub hidden: usize,
    /// Walkability grid side (0: no grid input, DART's policy).
    pub grid: usize,
}

/// The inputs of an observation row, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Input {
    Goal,
    Text,
    Motion,
    Scene,
    Grid,
}

impl Input {
    /// The state-dict prefix of the input's encoder.
    pub fn encoder(self) -> &'static str {
        match self {
            Input::Goal => "goal_encoder",
            Input::Text => "text_encoder",
            Input::Motion => "motion_encoder",
            Input::Scene => "scene_encoder",
            Input::Grid => "grid_encoder",
        }
    }
}

/// The order the encoders' outputs are concatenated in.
const CONCAT: [Input; 5] = [Input::Motion, Input::Text, Input::Goal, Input::Scene, Input::Grid];

impl PolicyConfig {
    /// DART's released policy: H 2 × 276 features, CLIP 512, latent 256, hidden 512, no grid.
    pub const DART: PolicyConfig = PolicyConfig { history: 2, nfeats: 276, text_dim: 512, action: 256, hidden: 512, grid: 0 };

    /// The sizes of a policy of hidden width `hidden` (and a `grid`-side walkability grid, 0 for none) driving
    /// `model`: its history, features, text width and latent.
    pub fn for_model(model: &crate::rollout::MotionModel, hidden: usize, grid: usize) -> PolicyConfig {
        PolicyConfig {
            history: model.vae.cfg.history,
            nfeats: model.vae.cfg.nfeats,
            text_dim: model.denoiser.cfg.clip_dim,
            action: model.vae.cfg.latent_tokens * model.vae.cfg.latent_width,
            hidden,
            grid,
        }
    }

    /// Values of one input.
    pub fn width(&self, i: Input) -> usize {
        match i {
            Input::Goal => 4,
            Input::Text => self.text_dim,
            Input::Motion => self.history * self.nfeats,
            Input::Scene => 1,
            Input::Grid => self.grid * self.grid,
        }
    }

    /// Where an input sits in an observation row.
    pub fn range(&self, i: Input) -> std::ops::Range<usize> {
        let order = [Input::Goal, Input::Text, Input::Motion, Input::Scene, Input::Grid];
        let start: usize = order.iter().take_while(|&&o| o != i).map(|&o| self.width(o)).sum();
        start..start + self.width(i)
    }

    /// Values per observation row.
    pub fn obs_dim(&self) -> usize {
        4 + self.text_dim + self.history * self.nfeats + 1 + self.grid * self.grid
    }

    /// The inputs this policy has, in concatenation order.
    pub fn inputs(&self) -> Vec<Input> {
        CONCAT.iter().copied().filter(|&i| i != Input::Grid || self.grid > 0).collect()
    }

    /// Every tensor name and shape: DART's keys, with a `grid_encoder` and a wider embedding when there is a grid.
    pub fn keys(&self) -> Spec {
        let mut s = policy_keys(self.history, self.nfeats, self.text_dim, self.hidden, self.action);
        if self.grid > 0 {
            let h = self.hidden;
            for (k, shape) in s.iter_mut() {
                if k == "embedding_encoder.layers.0.weight" {
                    *shape = vec![h, 5 * h];
                }
            }
            s.push(("grid_encoder.layers.0.weight".into(), vec![h, self.grid * self.grid]));
            s.push(("grid_encoder.layers.0.bias".into(), vec![h]));
        }
        s
    }

    /// Read the sizes back from a state dict (the grid from `grid_encoder`, the rest from the encoders' shapes).
    pub fn infer(w: &Weights, history: usize) -> Result<PolicyConfig> {
        let shape = |k: &str| w.get(k).map(|t| t.shape.clone()).ok_or_else(|| MotionError::Weights(format!("missing weight `{k}`")));
        let m = shape("motion_encoder.layers.0.weight")?;
        let t = shape("text_encoder.layers.0.weight")?;
        let a = shape("actor.out_fc.weight")?;
        if m.len() != 2 || t.len() != 2 || a.len() != 2 || history == 0 || !m[1].is_multiple_of(history) {
            return Err(MotionError::Weights(format!(
                "the policy's encoder shapes {m:?} / {t:?} / {a:?} do not fit {history} history frames"
            )));
        }
        let grid = match w.get("grid_encoder.layers.0.weight") {
            None => 0,
            Some(g) => {
                let cells = g.shape.get(1).copied().unwrap_or(0);
                let n = (cells as f64).sqrt().round() as usize;
                if n * n != cells || n == 0 {
                    return Err(MotionError::Weights(format!("`grid_encoder` takes {cells} inputs, not a square grid")));
                }
                n
            }
        };
        Ok(PolicyConfig { history, nfeats: m[1] / history, text_dim: t[1], action: a[0], hidden: m[0], grid })
    }
}

/// A policy: sizes and weights under DART's names.
#[derive(Clone, Debug)]
pub struct Policy {
    pub cfg: PolicyConfig,
    pub weights: Weights,
}

/// What a forward pass keeps for [`Policy::backward`].
pub struct Tape {
    rows: usize,
    obs: Vec<f32>,
    /// Concatenated encoder outputs (after the activation), `[rows, k·h]`.
    cat: Vec<f32>,
    /// The embedding (after the activation), `[rows, h]`, the input of both heads.
    emb: Vec<f32>,
    heads: [HeadTape; 2],
    /// The actor's output before the tanh.
    actor_pre: Vec<f32>,
}

#[derive(Default)]
struct HeadTape {
    /// Per block: its input and the two activations.
    blocks: Vec<[Vec<f32>; 3]>,
    /// The trunk output (input of `out_fc`).
    last: Vec<f32>,
}

/// The outputs of a forward pass over `rows` observations.
pub struct Output {
    /// `[rows, action]` action means.
    pub mean: Vec<f32>,
    /// `[rows]` values.
    pub value: Vec<f32>,
}

/// Gradients with respect to a forward pass's outputs.
pub struct OutputGrad {
    pub mean: Vec<f32>,
    pub value: Vec<f32>,
}

fn leaky(v: f32) -> f32 {
    if v > 0.0 { v } else { LEAKY * v }
}

/// `y = x Wᵀ + b` for `x` `[rows, in]`, `W` `[out, in]`.
fn linear(x: &[f32], rows: usize, w: &[f32], b: &[f32], inputs: usize, outputs: usize) -> Vec<f32> {
    let mut y = vec![0.0f32; rows * outputs];
    for r in y.chunks_exact_mut(outputs) {
        r.copy_from_slice(b);
    }
    if rows > 0 {
        // SAFETY: x is rows × inputs, w outputs × inputs (read transposed), y rows × outputs, all row-major and
        // sized by the caller's shapes (checked by `Policy::new`).
        unsafe {
            matrixmultiply::sgemm(
                rows,
                inputs,
                outputs,
                1.0,
                x.as_ptr(),
                inputs as isize,
                1,
                w.as_ptr(),
                1,
                inputs as isize,
                1.0,
                y.as_mut_ptr(),
                outputs as isize,
                1,
            );
        }
    }
    y
}

/// The backward of [`linear`]: adds `∂yᵀ x` to `dw` and the column sums of `∂y` to `db`, returns `∂x = ∂y W`.
#[allow(clippy::too_many_arguments)]
fn linear_backward(
    dy: &[f32],
    x: &[f32],
    rows: usize,
    w: &[f32],
    dw: &mut [f32],
    db: &mut [f32],
    inputs: usize,
    outputs: usize,
    need_dx: bool,
) -> Vec<f32> {
    for r in dy.chunks_exact(outputs) {
        for (d, g) in db.iter_mut().zip(r) {
            *d += g;
        }
    }
    let mut dx = if need_dx { vec![0.0f32; rows * inputs] } else { Vec::new() };
    if rows == 0 {
        return dx;
    }
    // SAFETY: dy is rows × outputs, x rows × inputs, dw outputs × inputs, w outputs × inputs, dx rows × inputs.
    unsafe {
        matrixmultiply::sgemm(
            outputs,
            rows,
            inputs,
            1.0,
            dy.as_ptr(),
            1,
            outputs as isize,
            x.as_ptr(),
            inputs as isize,
            1,
            1.0,
            dw.as_mut_ptr(),
            inputs as isize,
            1,
        );
        if need_dx {
            matrixmultiply::sgemm(
                rows,
                outputs,
                inputs,
                1.0,
                dy.as_ptr(),
                outputs as isize,
                1,
                w.as_ptr(),
                inputs as isize,
                1,
                0.0,
                dx.as_mut_ptr(),
                inputs as isize,
                1,
            );
        }
    }
    dx
}

/// `∂pre` from `∂act` through LeakyReLU, given the activation (its sign is the pre-activation's).
fn leaky_backward(d: &mut [f32], act: &[f32]) {
    for (g, a) in d.iter_mut().zip(act) {
        if *a <= 0.0 {
            *g *= LEAKY;
        }
    }
}

impl Policy {
    /// A policy from a state dict, checked key by key against `cfg` (strict, as `load_state_dict`).
    pub fn new(cfg: PolicyConfig, weights: Weights) -> Result<Policy> {
        crate::config::check_keys(&weights, &cfg.keys(), "policy")?;
        if let Some((k, _)) = weights.iter().find(|(_, t)| t.data.iter().any(|v| !v.is_finite())) {
            return Err(MotionError::NotFinite(format!("the policy weight `{k}` holds a NaN or an infinity")));
        }
        Ok(Policy { cfg, weights })
    }

    /// A fresh policy: PyTorch's default Linear initialisation (uniform ±1/√fan_in for weights and biases), the
    /// actor's output weights × 0.01 and biases 0, log-std 0; seeded.
    pub fn init(cfg: PolicyConfig, seed: u64) -> Policy {
        let mut rng = gs_core::linalg::SplitMix64::new(seed);
        let mut w = Weights::new();
        let spec = cfg.keys();
        for (k, shape) in &spec {
            let n: usize = shape.iter().product();
            let fan_in = if k.ends_with(".weight") {
                shape[1]
            } else {
                spec.iter().find(|(kw, _)| *kw == k.replace(".bias", ".weight")).map_or(1, |(_, s)| s[1])
            };
            let bound = 1.0 / (fan_in as f64).sqrt();
            let mut data: Vec<f32> = (0..n).map(|_| ((2.0 * rng.unit() - 1.0) * bound) as f32).collect();
            if k == "actor_logstd" || k == "actor.out_fc.bias" {
                data.fill(0.0);
            } else if k == "actor.out_fc.weight" {
                data.iter_mut().for_each(|v| *v *= 0.01);
            }
            w.insert(k.clone(), PtTensor { shape: shape.clone(), data, dtype: "Float" });
        }
        Policy { cfg, weights: w }
    }

    fn get(&self, k: &str) -> &[f32] {
        self.weights.get(k).map_or(&[][..], |t| &t.data[..])
    }

    /// The action standard deviations `exp(clamp(actor_logstd))`.
    pub fn std(&self) -> Vec<f32> {
        self.get("actor_logstd").iter().map(|v| v.clamp(LOGSTD_RANGE[0], LOGSTD_RANGE[1]).exp()).collect()
    }

    /// Forward over `rows` observations (`obs` `[rows, obs_dim]`).
    pub fn forward(&self, obs: &[f32]) -> Result<(Output, Tape)> {
        let c = self.cfg;
        let (dim, h) = (c.obs_dim(), c.hidden);
        if !obs.len().is_multiple_of(dim) {
            return Err(MotionError::Shape(format!("{} observation values are not rows of {dim}", obs.len())));
        }
        let rows = obs.len() / dim;
        let inputs = c.inputs();
        let k = inputs.len();
        let mut cat = vec![0.0f32; rows * k * h];
        for (slot, &inp) in inputs.iter().enumerate() {
            let r = c.range(inp);
            let x: Vec<f32> = obs.chunks_exact(dim).flat_map(|row| row[r.clone()].iter().copied()).collect();
            let name = inp.encoder();
            let y = linear(&x, rows, self.get(&format!("{name}.layers.0.weight")), self.get(&format!("{name}.layers.0.bias")), r.len(), h);
            for (dst, src) in cat.chunks_exact_mut(k * h).zip(y.chunks_exact(h)) {
                for (d, s) in dst[slot * h..(slot + 1) * h].iter_mut().zip(src) {
                    *d = leaky(*s);
                }
            }
        }
        let mut emb =
            linear(&cat, rows, self.get("embedding_encoder.layers.0.weight"), self.get("embedding_encoder.layers.0.bias"), k * h, h);
        emb.iter_mut().for_each(|v| *v = leaky(*v));
        let mut heads: [HeadTape; 2] = Default::default();
        let mut outs: Vec<Vec<f32>> = Vec::with_capacity(2);
        for (hi, (head, out)) in [("actor", c.action), ("critic", 1)].into_iter().enumerate() {
            let mut x = emb.clone();
            for b in 0..2 {
                let l = |i: usize, p: &str| self.get(&format!("{head}.layers.{b}.layers.{i}.{p}"));
                let mut a1 = linear(&x, rows, l(0, "weight"), l(0, "bias"), h, h);
                a1.iter_mut().for_each(|v| *v = leaky(*v));
                let mut a2 = linear(&a1, rows, l(1, "weight"), l(1, "bias"), h, h);
                a2.iter_mut().for_each(|v| *v = leaky(*v));
                let next: Vec<f32> = x.iter().zip(&a2).map(|(a, b)| a + b).collect();
                heads[hi].blocks.push([std::mem::replace(&mut x, next), a1, a2]);
            }
            let y = linear(&x, rows, self.get(&format!("{head}.out_fc.weight")), self.get(&format!("{head}.out_fc.bias")), h, out);
            heads[hi].last = x;
            outs.push(y);
        }
        let value = outs.pop().unwrap_or_default();
        let actor_pre = outs.pop().unwrap_or_default();
        let mean = actor_pre.iter().map(|v| MEAN_SCALE * v.tanh()).collect();
        Ok((Output { mean, value }, Tape { rows, obs: obs.to_vec(), cat, emb, heads, actor_pre }))
    }

    /// Gradients of every weight (by name) from the gradients of the outputs of the pass `tape` recorded, plus
    /// `d_logstd` for `actor_logstd` (already through the clamp).
    pub fn backward(&self, tape: &Tape, d: &OutputGrad, d_logstd: &[f32]) -> BTreeMap<String, Vec<f32>> {
        let c = self.cfg;
        let (dim, h, rows) = (c.obs_dim(), c.hidden, tape.rows);
        let mut g: BTreeMap<String, Vec<f32>> = self.weights.iter().map(|(k, t)| (k.clone(), vec![0.0f32; t.data.len()])).collect();
        let mut grad_of = |k: &str| g.remove(k).unwrap_or_default();
        let mut put = Vec::new();
        let mut d_emb = vec![0.0f32; rows * h];
        for (hi, (head, out)) in [("actor", c.action), ("critic", 1)].into_iter().enumerate() {
            let d_out: Vec<f32> = if hi == 0 {
                d.mean.iter().zip(&tape.actor_pre).map(|(g, u)| g * MEAN_SCALE * (1.0 - u.tanh().powi(2))).collect()
            } else {
                d.value.clone()
            };
            let ht = &tape.heads[hi];
            let (wk, bk) = (format!("{head}.out_fc.weight"), format!("{head}.out_fc.bias"));
            let (mut dw, mut db) = (grad_of(&wk), grad_of(&bk));
            let mut dx = linear_backward(&d_out, &ht.last, rows, self.get(&wk), &mut dw, &mut db, h, out, true);
            put.push((wk, dw));
            put.push((bk, db));
            for b in (0..2).rev() {
                let [x, a1, a2] = &ht.blocks[b];
                // out = x + a2: the skip carries dx through; the branch gets it too.
                let mut d2 = dx.clone();
                leaky_backward(&mut d2, a2);
                let (w1, b1) = (format!("{head}.layers.{b}.layers.1.weight"), format!("{head}.layers.{b}.layers.1.bias"));
                let (mut dw1, mut db1) = (grad_of(&w1), grad_of(&b1));
                let mut d1 = linear_backward(&d2, a1, rows, self.get(&w1), &mut dw1, &mut db1, h, h, true);
                leaky_backward(&mut d1, a1);
                let (w0, b0) = (format!("{head}.layers.{b}.layers.0.weight"), format!("{head}.layers.{b}.layers.0.bias"));
                let (mut dw0, mut db0) = (grad_of(&w0), grad_of(&b0));
                let dxb = linear_backward(&d1, x, rows, self.get(&w0), &mut dw0, &mut db0, h, h, true);
                for (a, v) in dx.iter_mut().zip(&dxb) {
                    *a += v;
                }
                put.extend([(w1, dw1), (b1, db1), (w0, dw0), (b0, db0)]);
            }
            for (a, v) in d_emb.iter_mut().zip(&dx) {
                *a += v;
            }
        }
        leaky_backward(&mut d_emb, &tape.emb);
        let inputs = c.inputs();
        let k = inputs.len();
        let (we, be) = ("embedding_encoder.layers.0.weight".to_string(), "embedding_encoder.layers.0.bias".to_string());
        let (mut dwe, mut dbe) = (grad_of(&we), grad_of(&be));
        let mut d_cat = linear_backward(&d_emb, &tape.cat, rows, self.get(&we), &mut dwe, &mut dbe, k * h, h, true);
        put.extend([(we, dwe), (be, dbe)]);
        leaky_backward(&mut d_cat, &tape.cat);
        for (slot, &inp) in inputs.iter().enumerate() {
            let r = c.range(inp);
            let x: Vec<f32> = tape.obs.chunks_exact(dim).flat_map(|row| row[r.clone()].iter().copied()).collect();
            let dy: Vec<f32> = d_cat.chunks_exact(k * h).flat_map(|row| row[slot * h..(slot + 1) * h].iter().copied()).collect();
            let name = inp.encoder();
            let (wk, bk) = (format!("{name}.layers.0.weight"), format!("{name}.layers.0.bias"));
            let (mut dw, mut db) = (grad_of(&wk), grad_of(&bk));
            linear_backward(&dy, &x, rows, self.get(&wk), &mut dw, &mut db, r.len(), h, false);
            put.extend([(wk, dw), (bk, db)]);
        }
        let ls = self.get("actor_logstd");
        let dls: Vec<f32> =
            ls.iter().zip(d_logstd).map(|(v, g)| if *v > LOGSTD_RANGE[0] && *v < LOGSTD_RANGE[1] { *g } else { 0.0 }).collect();
        put.push(("actor_logstd".into(), dls));
        put.into_iter().collect()
    }

    /// Read a policy: a safetensors file written by [`Policy::write`], or a DART `.pt` / `.pth` checkpoint (its
    /// state dict at the top or under `model_state_dict`) for a model with `history` history frames. Errors name
    /// the file.
    pub fn read(path: &std::path::Path, history: usize) -> Result<Policy> {
        let torch = path.extension().and_then(|e| e.to_str()).is_some_and(|e| e == "pt" || e == "pth");
        let weights = if torch {
            crate::pt::state_dict(&crate::pt::read_pt(path)?).map_err(|e| e.in_file(path))?
        } else {
            let a = gs_core::Artifact::open_as(path, POLICY_FORMAT, POLICY_VERSION)?;
            let mut w = Weights::new();
            for (name, info) in &a.tensors {
                w.insert(name.clone(), PtTensor { shape: info.shape.clone(), data: a.read_f32(name)?, dtype: "Float" });
            }
            w
        };
        let cfg = PolicyConfig::infer(&weights, history).map_err(|e| e.in_file(path))?;
        Policy::new(cfg, weights).map_err(|e| e.in_file(path))
    }

    /// Write the weights as safetensors (atomically), with the sizes in the metadata.
    pub fn write(&self, path: &std::path::Path) -> Result<()> {
        let mut meta = gs_core::ArtifactMeta::new(POLICY_FORMAT, POLICY_VERSION);
        meta.set("history", self.cfg.history).set("grid", self.cfg.grid).set("hidden", self.cfg.hidden);
        let mut w = gs_core::ArtifactWriter::with_meta(meta);
        for (k, t) in &self.weights {
            w.f32(k, &t.shape, &t.data);
        }
        Ok(w.write(path)?)
    }
}

/// The artifact format and version of a policy file.
pub const POLICY_FORMAT: &str = "aha.policy";
pub const POLICY_VERSION: u32 = 1;

/// `log N(a; mean, std)` summed over the action, per row.
pub fn log_prob(action: &[f32], mean: &[f32], std: &[f32]) -> Vec<f64> {
    let n = std.len();
    let half_log_2pi = 0.5 * (2.0 * std::f64::consts::PI).ln();
    let log_std: f64 = std.iter().map(|s| (*s as f64).ln()).sum();
    action
        .chunks_exact(n)
        .zip(mean.chunks_exact(n))
        .map(|(a, m)| {
            let q: f64 = a.iter().zip(m).zip(std).map(|((a, m), s)| ((*a - *m) as f64 / *s as f64).powi(2)).sum();
            -0.5 * q - log_std - n as f64 * half_log_2pi
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn small() -> PolicyConfig {
        PolicyConfig { history: 2, nfeats: 5, text_dim: 3, action: 4, hidden: 6, grid: 2 }
    }

    fn obs(cfg: &PolicyConfig, rows: usize, seed: u64) -> Vec<f32> {
        let mut rng = gs_core::linalg::SplitMix64::new(seed);
        crate::diffusion::normal(&mut rng, rows * cfg.obs_dim())
    }

    #[test]
    fn dart_keys_match_the_released_listing_shapes() {
        let p = Policy::init(PolicyConfig::DART, 1);
        let n: usize = p.weights.values().map(|t| t.data.len()).sum();
        // `dart_policy_state_dict.txt`: params 3831809.
        assert_eq!(n, 3_831_809);
        assert_eq!(PolicyConfig::DART.obs_dim(), 1069);
        assert_eq!(PolicyConfig::infer(&p.weights, 2).unwrap(), PolicyConfig::DART);
    }

    #[test]
    fn fresh_policy_samples_near_the_prior() {
        let cfg = PolicyConfig { hidden: 32, ..small() };
        let p = Policy::init(cfg, 3);
        let (out, _) = p.forward(&obs(&cfg, 8, 4)).unwrap();
        assert!(out.mean.iter().all(|m| m.abs() < 0.2), "{:?}", out.mean);
        assert!(p.std().iter().all(|s| (*s - 1.0).abs() < 1e-6));
    }

    /// Every weight's gradient against central finite differences (f32 forward, so a loose tolerance on a
    /// quadratic read-out of both heads).
    #[test]
    fn backward_matches_finite_differences() {
        let cfg = small();
        let mut p = Policy::init(cfg, 7);
        // Make the actor's output matter (the zero-init would leave it nearly flat).
        for v in &mut p.weights.get_mut("actor.out_fc.weight").unwrap().data {
            *v *= 50.0;
        }
        let o = obs(&cfg, 3, 9);
        let mut rng = gs_core::linalg::SplitMix64::new(11);
        let (cm, cv) = (crate::diffusion::normal(&mut rng, 3 * cfg.action), crate::diffusion::normal(&mut rng, 3));
        let loss = |p: &Policy| -> f64 {
            let (out, _) = p.forward(&o).unwrap();
            out.mean.iter().zip(&cm).map(|(a, b)| (a * b) as f64).sum::<f64>()
                + out.value.iter().zip(&cv).map(|(a, b)| (a * b) as f64 * (*a as f64)).sum::<f64>()
        };
        let (out, tape) = p.forward(&o).unwrap();
        let d = OutputGrad { mean: cm.clone(), value: out.value.iter().zip(&cv).map(|(v, c)| 2.0 * v * c).collect() };
        let g = p.backward(&tape, &d, &vec![0.0; cfg.action]);
        let mut worst = 0.0f64;
        for (k, t) in p.weights.clone() {
            if k == "actor_logstd" {
                continue;
            }
            for i in (0..t.data.len()).step_by(3) {
                let eps = 1e-2f32;
                let mut q = p.clone();
                q.weights.get_mut(&k).unwrap().data[i] = t.data[i] + eps;
                let lp = loss(&q);
                q.weights.get_mut(&k).unwrap().data[i] = t.data[i] - eps;
                let lm = loss(&q);
                let fd = (lp - lm) / (2.0 * eps as f64);
                let an = g[&k][i] as f64;
                let err = (fd - an).abs() / (1.0 + fd.abs());
                worst = worst.max(err);
                assert!(err < 2e-2, "{k}[{i}]: finite difference {fd}, backward {an}");
            }
        }
        assert!(worst < 2e-2);
    }

    #[test]
    fn log_prob_is_the_normal_density() {
        let lp = log_prob(&[1.0, 0.0], &[0.0, 0.0], &[1.0, 2.0]);
        let want = -0.5 - (2.0f64).ln() - (2.0 * std::f64::consts::PI).ln();
        assert!((lp[0] - want).abs() < 1e-9);
    }

    #[test]
    fn wrong_shapes_are_errors() {
        let cfg = small();
        let p = Policy::init(cfg, 1);
        assert!(p.forward(&[0.0; 5]).is_err());
        let mut w = p.weights.clone();
        w.remove("grid_encoder.layers.0.bias");
        assert!(Policy::new(cfg, w).is_err());
        let mut w = p.weights.clone();
        w.get_mut("critic.out_fc.bias").unwrap().data[0] = f32::NAN;
        assert!(Policy::new(cfg, w).is_err());
    }
}
