//! The differentiable path: the same networks as [`crate::model`] built on burn tensors (CPU `flex` backend with
//! reverse-mode autodiff), so the whole chain — guided DDIM over all steps, VAE decode, denormalisation and the
//! world transform — can be differentiated with respect to the start noises, as DART's
//! `ddim_sample_loop_full_chain` is for latent optimisation (`dart_motion.md` §1.6, §3).
//!
//! Weights are constants of the graph (never `require_grad`), so backward computes only activation gradients.
//! Everything is batched: sequences are `[B, T, d]`; the conditional and unconditional passes of guidance run as
//! one batch of 2B. The element type follows the device's default float unless [`Precision::F64`] is chosen
//! (used by the finite-difference check).

use crate::error::{MotionError, Result};
use burn::tensor::{DType, Device, Tensor, TensorData, activation};
use glam::DVec3;

use crate::diffusion::Schedule;
use crate::geometry::Layout;
use crate::model::{DenoiserConfig, VaeConfig};
use crate::nn::{Weights, take};
use crate::rollout::Normalizer;

/// Element type of the differentiable path.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Precision {
    F32,
    F64,
}

/// A trainable weight: its name in the state dict, how many leading values of that tensor it covers (learned
/// position tables are used only up to the sequence length), and the flat leaf tensor whose gradient is read.
pub struct Param {
    pub name: String,
    pub len: usize,
    pub tensor: Tensor<1>,
}

/// Makes constant and input tensors on one device in one precision. A training maker also makes every weight a
/// leaf that records its gradient, and lists them.
#[derive(Clone)]
pub struct Maker {
    pub device: Device,
    pub precision: Precision,
    params: Option<std::rc::Rc<std::cell::RefCell<Vec<Param>>>>,
}

impl Maker {
    /// The CPU device with autodiff.
    pub fn cpu(precision: Precision) -> Self {
        Maker { device: Device::flex().autodiff(), precision, params: None }
    }

    /// The CPU device without autodiff (inference only).
    pub fn cpu_inference(precision: Precision) -> Self {
        Maker { device: Device::flex(), precision, params: None }
    }

    /// The autodiff CPU device, with networks loaded through it trainable (see [`Maker::take_params`]).
    pub fn cpu_training(precision: Precision) -> Self {
        Maker { device: Device::flex().autodiff(), precision, params: Some(Default::default()) }
    }

    /// A weight: trainable (a recorded leaf) on a training maker, a constant otherwise.
    pub fn param<const D: usize>(&self, name: &str, values: &[f32], shape: [usize; D]) -> Tensor<D> {
        match &self.params {
            Some(list) => {
                let leaf = self.tensor(values, [values.len()]).require_grad();
                list.borrow_mut().push(Param { name: name.to_string(), len: values.len(), tensor: leaf.clone() });
                leaf.reshape(shape)
            }
            None => self.tensor(values, shape),
        }
    }

    /// The trainable weights made so far (emptying the list).
    pub fn take_params(&self) -> Vec<Param> {
        self.params.as_ref().map(|l| std::mem::take(&mut *l.borrow_mut())).unwrap_or_default()
    }

    pub fn dtype(&self) -> DType {
        match self.precision {
            Precision::F32 => DType::F32,
            Precision::F64 => DType::F64,
        }
    }

    pub fn tensor<const D: usize>(&self, values: &[f32], shape: [usize; D]) -> Tensor<D> {
        let data = match self.precision {
            Precision::F32 => TensorData::new(values.to_vec(), shape),
            Precision::F64 => TensorData::new(values.iter().map(|&v| v as f64).collect::<Vec<f64>>(), shape),
        };
        Tensor::from_data(data, (&self.device, self.dtype()))
    }

    pub fn tensor_f64<const D: usize>(&self, values: &[f64], shape: [usize; D]) -> Tensor<D> {
        let data = match self.precision {
            Precision::F32 => TensorData::new(values.iter().map(|&v| v as f32).collect::<Vec<f32>>(), shape),
            Precision::F64 => TensorData::new(values.to_vec(), shape),
        };
        Tensor::from_data(data, (&self.device, self.dtype()))
    }
}

/// Values of a tensor as f64.
pub fn values<const D: usize>(t: Tensor<D>) -> Vec<f64> {
    let data = t.into_data();
    if let Ok(v) = data.as_slice::<f32>() {
        return v.iter().map(|&x| x as f64).collect();
    }
    data.as_slice::<f64>().map(|v| v.to_vec()).unwrap_or_default()
}

struct Lin {
    /// `[in, out]`, transposed once at load.
    w: Tensor<2>,
    b: Tensor<2>,
    outputs: usize,
}

impl Lin {
    fn load(m: &Maker, w: &Weights, prefix: &str, inputs: usize, outputs: usize) -> Result<Self> {
        let (wn, bn) = (format!("{prefix}.weight"), format!("{prefix}.bias"));
        let weight = take(w, &wn, &[outputs, inputs])?;
        let bias = take(w, &bn, &[outputs])?;
        Ok(Lin { w: m.param(&wn, &weight, [outputs, inputs]).transpose(), b: m.param(&bn, &bias, [1, outputs]), outputs })
    }

    fn packed(m: &Maker, w: &Weights, prefix: &str, dim: usize) -> Result<Self> {
        let (wn, bn) = (format!("{prefix}.in_proj_weight"), format!("{prefix}.in_proj_bias"));
        let weight = take(w, &wn, &[3 * dim, dim])?;
        let bias = take(w, &bn, &[3 * dim])?;
        Ok(Lin { w: m.param(&wn, &weight, [3 * dim, dim]).transpose(), b: m.param(&bn, &bias, [1, 3 * dim]), outputs: 3 * dim })
    }

    /// `x` `[B, T, in]` → `[B, T, out]`.
    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, i] = x.dims();
        x.reshape([b * t, i]).matmul(self.w.clone()).add(self.b.clone()).reshape([b, t, self.outputs])
    }
}

struct Norm {
    g: Tensor<3>,
    b: Tensor<3>,
}

impl Norm {
    fn load(m: &Maker, w: &Weights, prefix: &str, dim: usize) -> Result<Self> {
        let (gn, bn) = (format!("{prefix}.weight"), format!("{prefix}.bias"));
        Ok(Norm { g: m.param(&gn, &take(w, &gn, &[dim])?, [1, 1, dim]), b: m.param(&bn, &take(w, &bn, &[dim])?, [1, 1, dim]) })
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let mean = x.clone().mean_dim(2);
        let centred = x.sub(mean);
        let var = centred.clone().powi_scalar(2).mean_dim(2);
        centred.div(var.add_scalar(1e-5).sqrt()).mul(self.g.clone()).add(self.b.clone())
    }
}

struct Layer {
    qkv: Lin,
    out: Lin,
    l1: Lin,
    l2: Lin,
    n1: Norm,
    n2: Norm,
    heads: usize,
}

impl Layer {
    fn load(m: &Maker, w: &Weights, p: &str, d: usize, ff: usize, heads: usize) -> Result<Self> {
        Ok(Layer {
            qkv: Lin::packed(m, w, &format!("{p}.self_attn"), d)?,
            out: Lin::load(m, w, &format!("{p}.self_attn.out_proj"), d, d)?,
            l1: Lin::load(m, w, &format!("{p}.linear1"), d, ff)?,
            l2: Lin::load(m, w, &format!("{p}.linear2"), ff, d)?,
            n1: Norm::load(m, w, &format!("{p}.norm1"), d)?,
            n2: Norm::load(m, w, &format!("{p}.norm2"), d)?,
            heads,
        })
    }

    fn forward(&self, x: Tensor<3>) -> Tensor<3> {
        let [b, t, d] = x.dims();
        let (h, hd) = (self.heads, d / self.heads);
        let qkv = self.qkv.forward(x.clone());
        let split = |k: usize| qkv.clone().narrow(2, k * d, d).reshape([b, t, h, hd]).swap_dims(1, 2);
        let (q, k, v) = (split(0).mul_scalar(1.0 / (hd as f64).sqrt()), split(1), split(2));
        let p = activation::softmax(q.matmul(k.swap_dims(2, 3)), 3);
        let a = p.matmul(v).swap_dims(1, 2).reshape([b, t, d]);
        let y = self.n1.forward(x.add(self.out.forward(a)));
        let f = self.l2.forward(activation::gelu(self.l1.forward(y.clone())));
        self.n2.forward(y.add(f))
    }
}

/// The denoiser on burn tensors.
pub struct DiffDenoiser {
    cfg: DenoiserConfig,
    time1: Lin,
    time2: Lin,
    text: Lin,
    history: Lin,
    noise: Lin,
    layers: Vec<Layer>,
    output: Lin,
    /// Sinusoid rows for positions 0..tokens, `[1, tokens, d]`.
    pos: Tensor<3>,
    maker: Maker,
}

impl DiffDenoiser {
    pub fn load(m: &Maker, w: &Weights, cfg: DenoiserConfig) -> Result<Self> {
        let d = cfg.h_dim;
        let tokens = 2 + cfg.history + cfg.latent_tokens;
        let pos: Vec<f32> = (0..tokens).flat_map(|p| crate::nn::sinusoid_row(p, d)).collect();
        Ok(DiffDenoiser {
            cfg,
            time1: Lin::load(m, w, "embed_timestep.time_embed.0", d, d)?,
            time2: Lin::load(m, w, "embed_timestep.time_embed.2", d, d)?,
            text: Lin::load(m, w, "embed_text", cfg.clip_dim, d)?,
            history: Lin::load(m, w, "embed_history", cfg.nfeats, d)?,
            noise: Lin::load(m, w, "embed_noise", cfg.latent_width, d)?,
            layers: (0..cfg.num_layers)
                .map(|i| Layer::load(m, w, &format!("seqTransEncoder.layers.{i}"), d, cfg.ff_size, cfg.num_heads))
                .collect::<Result<_, _>>()?,
            output: Lin::load(m, w, "output_process", d, cfg.latent_width)?,
            pos: m.tensor(&pos, [1, tokens, d]),
            maker: m.clone(),
        })
    }

    /// x0 for `x_t` `[B, L, W]`, `history` `[B, H, F]`, `text` `[B, 1, clip]`, at step `t`.
    pub fn forward(&self, x_t: Tensor<3>, t: usize, history: Tensor<3>, text: Tensor<3>) -> Tensor<3> {
        let d = self.cfg.h_dim;
        let b = x_t.dims()[0];
        let time_row = self.maker.tensor(&crate::nn::sinusoid_row(t, d), [1, 1, d]);
        let time = self.time2.forward(activation::silu(self.time1.forward(time_row))).repeat_dim(0, b);
        self.forward_with_time(x_t, time, history, text)
    }

    /// As [`Self::forward`] with one diffusion step per sample (training).
    pub fn forward_steps(&self, x_t: Tensor<3>, steps: &[usize], history: Tensor<3>, text: Tensor<3>) -> Tensor<3> {
        let d = self.cfg.h_dim;
        let rows: Vec<f32> = steps.iter().flat_map(|&t| crate::nn::sinusoid_row(t, d)).collect();
        let time_rows = self.maker.tensor(&rows, [steps.len(), 1, d]);
        let time = self.time2.forward(activation::silu(self.time1.forward(time_rows)));
        self.forward_with_time(x_t, time, history, text)
    }

    fn forward_with_time(&self, x_t: Tensor<3>, time: Tensor<3>, history: Tensor<3>, text: Tensor<3>) -> Tensor<3> {
        let seq = Tensor::cat(vec![time, self.text.forward(text), self.history.forward(history), self.noise.forward(x_t)], 1);
        let mut x = seq.add(self.pos.clone());
        for l in &self.layers {
            x = l.forward(x);
        }
        let tokens = x.dims()[1];
        let lt = self.cfg.latent_tokens;
        self.output.forward(x.narrow(1, tokens - lt, lt))
    }
}

/// `SkipTransformerEncoder` on burn tensors.
struct Skip {
    inputs: Vec<Layer>,
    middle: Layer,
    outputs: Vec<Layer>,
    links: Vec<Lin>,
    norm: Norm,
}

impl Skip {
    fn load(m: &Maker, w: &Weights, prefix: &str, cfg: &VaeConfig) -> Result<Self> {
        let d = cfg.h_dim;
        let blocks = (cfg.num_layers.max(1) - 1) / 2;
        let layer = |name: String| Layer::load(m, w, &name, d, cfg.ff_size, cfg.num_heads);
        Ok(Skip {
            inputs: (0..blocks).map(|i| layer(format!("{prefix}.input_blocks.{i}"))).collect::<Result<_, _>>()?,
            middle: layer(format!("{prefix}.middle_block"))?,
            outputs: (0..blocks).map(|i| layer(format!("{prefix}.output_blocks.{i}"))).collect::<Result<_, _>>()?,
            links: (0..blocks).map(|i| Lin::load(m, w, &format!("{prefix}.linear_blocks.{i}"), 2 * d, d)).collect::<Result<_, _>>()?,
            norm: Norm::load(m, w, &format!("{prefix}.norm"), d)?,
        })
    }

    fn forward(&self, mut x: Tensor<3>) -> Tensor<3> {
        let mut skips = Vec::new();
        for l in &self.inputs {
            x = l.forward(x);
            skips.push(x.clone());
        }
        x = self.middle.forward(x);
        for (l, link) in self.outputs.iter().zip(&self.links) {
            let skip = skips.pop().unwrap_or_else(|| x.clone());
            x = l.forward(link.forward(Tensor::cat(vec![x, skip], 2)));
        }
        self.norm.forward(x)
    }
}

/// A learned position table `prefix.pe` `[>= tokens, 1, d]` as `[1, tokens, d]`.
fn learned_pos(m: &Maker, w: &Weights, name: &str, tokens: usize, d: usize) -> Result<Tensor<3>> {
    let pe = w.get(name).ok_or_else(|| MotionError::Weights(format!("missing weight `{name}`")))?;
    if pe.shape.len() != 3 || pe.shape[1] != 1 || pe.shape[2] != d || pe.shape[0] < tokens {
        return Err(MotionError::Weights(format!("weight `{name}` is {:?}, expected [>= {tokens}, 1, {d}]", pe.shape)));
    }
    Ok(m.param(name, &pe.data[..tokens * d], [1, tokens, d]))
}

/// The VAE decoder on burn tensors.
pub struct DiffDecoder {
    cfg: VaeConfig,
    latent_std: f64,
    latent_proj: Lin,
    skel: Lin,
    pos: Tensor<3>,
    decoder: Skip,
    final_layer: Lin,
    maker: Maker,
}

impl DiffDecoder {
    pub fn load(m: &Maker, w: &Weights, cfg: VaeConfig) -> Result<Self> {
        let d = cfg.h_dim;
        let tokens = cfg.latent_tokens + cfg.history + cfg.future;
        Ok(DiffDecoder {
            cfg,
            latent_std: take(w, "latent_std", &[])?.first().copied().ok_or_else(|| MotionError::Weights("latent_std is empty".into()))?
                as f64,
            latent_proj: Lin::load(m, w, "decoder_latent_proj", cfg.latent_width, d)?,
            skel: Lin::load(m, w, "skel_embedding", cfg.nfeats, d)?,
            pos: learned_pos(m, w, "query_pos_decoder.pe", tokens, d)?,
            decoder: Skip::load(m, w, "decoder", &cfg)?,
            final_layer: Lin::load(m, w, "final_layer", d, cfg.nfeats)?,
            maker: m.clone(),
        })
    }

    /// Normalised future features `[B, F, nfeats]` from the scaled latent `z` `[B, L, W]` and normalised history.
    pub fn decode(&self, z: Tensor<3>, history: Tensor<3>) -> Tensor<3> {
        let c = &self.cfg;
        let b = z.dims()[0];
        let zeros = Tensor::<3>::zeros([b, c.future, c.h_dim], (&self.maker.device, z.dtype()));
        let seq = Tensor::cat(vec![self.latent_proj.forward(z.mul_scalar(self.latent_std)), self.skel.forward(history), zeros], 1);
        let x = self.decoder.forward(seq.add(self.pos.clone()));
        let start = c.latent_tokens + c.history;
        self.final_layer.forward(x.narrow(1, start, c.future))
    }
}

/// The VAE encoder on burn tensors (the same computation as [`crate::model::VaeEncoder`]).
pub struct DiffEncoder {
    cfg: VaeConfig,
    global_tokens: Tensor<3>,
    skel: Lin,
    pos: Tensor<3>,
    encoder: Skip,
    latent_proj: Lin,
}

impl DiffEncoder {
    pub fn load(m: &Maker, w: &Weights, cfg: VaeConfig) -> Result<Self> {
        let d = cfg.h_dim;
        let lt = cfg.latent_tokens;
        Ok(DiffEncoder {
            cfg,
            global_tokens: m.param("global_motion_token", &take(w, "global_motion_token", &[2 * lt, d])?, [1, 2 * lt, d]),
            skel: Lin::load(m, w, "skel_embedding", cfg.nfeats, d)?,
            pos: learned_pos(m, w, "query_pos_encoder.pe", 2 * lt + cfg.history + cfg.future, d)?,
            encoder: Skip::load(m, w, "encoder", &cfg)?,
            latent_proj: Lin::load(m, w, "encoder_latent_proj", d, cfg.latent_width)?,
        })
    }

    /// `(μ, log σ²)`, each `[B, L, W]`, from normalised `history` `[B, H, nfeats]` and `future` `[B, F, nfeats]`.
    pub fn encode(&self, history: Tensor<3>, future: Tensor<3>) -> (Tensor<3>, Tensor<3>) {
        let b = history.dims()[0];
        let lt = self.cfg.latent_tokens;
        let seq =
            Tensor::cat(vec![self.global_tokens.clone().repeat_dim(0, b), self.skel.forward(Tensor::cat(vec![history, future], 1))], 1);
        let x = self.encoder.forward(seq.add(self.pos.clone()));
        let lat = self.latent_proj.forward(x.narrow(1, 0, 2 * lt));
        (lat.clone().narrow(1, 0, lt), lat.narrow(1, lt, lt).clamp(-10.0, 10.0))
    }
}

/// One differentiable primitive: guided DDIM from `noise` through decode to world joints, for a batch with a
/// common history, text and placement.
pub struct DiffPrimitive {
    pub denoiser: DiffDenoiser,
    pub decoder: DiffDecoder,
    pub schedule: Schedule,
    mean: Tensor<3>,
    std: Tensor<3>,
    layout: Layout,
    maker: Maker,
}

impl DiffPrimitive {
    pub fn new(maker: &Maker, denoiser: DiffDenoiser, decoder: DiffDecoder, schedule: Schedule, norm: &Normalizer, layout: Layout) -> Self {
        let f = norm.mean.len();
        DiffPrimitive {
            denoiser,
            decoder,
            schedule,
            mean: maker.tensor(&norm.mean, [1, 1, f]),
            std: maker.tensor(&norm.std, [1, 1, f]),
            layout,
            maker: maker.clone(),
        }
    }

    /// The guided DDIM latent for `noise` `[B, L, W]`; `history` `[B, H, F]` normalised, `text` `[B, 1, clip]`.
    pub fn sample(&self, noise: Tensor<3>, history: Tensor<3>, text: Tensor<3>, guidance: f64) -> Tensor<3> {
        let b = noise.dims()[0];
        let hist2 = Tensor::cat(vec![history.clone(), history], 0);
        let text2 = Tensor::cat(vec![text.clone(), text.zeros_like()], 0);
        let mut x = noise;
        for t in (0..self.schedule.steps()).rev() {
            let both = self.denoiser.forward(Tensor::cat(vec![x.clone(), x.clone()], 0), t, hist2.clone(), text2.clone());
            let cond = both.clone().narrow(0, 0, b);
            let uncond = both.narrow(0, b, b);
            let x0 = uncond.clone().add(cond.sub(uncond).mul_scalar(guidance));
            let ab = self.schedule.alphas_cumprod[t];
            let ab_prev = self.schedule.alphas_cumprod_prev[t];
            let eps = x.mul_scalar((1.0 / ab).sqrt()).sub(x0.clone()).div_scalar((1.0 / ab - 1.0).sqrt());
            x = x0.mul_scalar(ab_prev.sqrt()).add(eps.mul_scalar((1.0 - ab_prev).sqrt()));
        }
        x
    }

    /// World joints `[B, F, J, 3]` of the sampled primitive's future frames, placed by `rotation` (row-major) and
    /// `translation`.
    pub fn world_joints(
        &self,
        noise: Tensor<3>,
        history: Tensor<3>,
        text: Tensor<3>,
        guidance: f64,
        rotation: &[f64; 9],
        translation: DVec3,
    ) -> Tensor<4> {
        let z = self.sample(noise, history.clone(), text, guidance);
        let feats = self.decoder.decode(z, history).mul(self.std.clone()).add(self.mean.clone());
        let [b, f, _] = feats.dims();
        let j = self.layout.joints;
        let joints = feats.narrow(2, self.layout.joints_pos().start, 3 * j).reshape([b * f * j, 3]);
        let rt = self.maker.tensor_f64(rotation, [3, 3]).transpose();
        let t = self.maker.tensor_f64(&translation.to_array(), [1, 3]);
        joints.matmul(rt).add(t).reshape([b, f, j, 3])
    }
}
