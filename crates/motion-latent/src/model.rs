//! DART's two networks, built from state dicts exactly as DART builds them (`model/mld_vae.py`,
//! `model/mld_denoiser.py`; `shared/reference/dart_motion.md` §1.4-1.5).
//!
//! - [`VaeDecoder`]: `z·latent_std` → `decoder_latent_proj` → tokens `[z, skel_embedding(history 2), zeros 8]` →
//!   learned position embedding → U-Net-ordered skip transformer (input blocks, middle block, output blocks each
//!   preceded by `Linear(2d→d)` of `[x, skip]`, final LayerNorm) → last 8 tokens → `final_layer`.
//! - [`Denoiser`]: tokens `[time, text, history 2, x_t]`, each projected to `d` (time: sinusoid row `t` → Linear →
//!   SiLU → Linear), plus the sinusoid table, through post-norm encoder layers; the last token → `output_process`
//!   predicts the scaled clean latent x0.

use crate::nn::{EncoderLayer, LayerNorm, Linear, Weights, silu, sinusoid_row, take};

/// Sizes of the primitive VAE (`mvae/*/args_read.yaml` `model_args`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VaeConfig {
    pub nfeats: usize,
    /// Latent tokens and their width (`latent_dim: (1, 256)`).
    pub latent_tokens: usize,
    pub latent_width: usize,
    pub h_dim: usize,
    pub ff_size: usize,
    pub num_layers: usize,
    pub num_heads: usize,
    pub history: usize,
    pub future: usize,
}

/// Sizes of the latent denoiser (`mld_denoiser/*/args_read.yaml` `denoiser_args.model_args`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DenoiserConfig {
    pub h_dim: usize,
    pub ff_size: usize,
    pub num_layers: usize,
    pub num_heads: usize,
    pub clip_dim: usize,
    pub history: usize,
    pub nfeats: usize,
    pub latent_tokens: usize,
    pub latent_width: usize,
}

impl VaeConfig {
    /// DART's released VAE (`mvae/mvae_fps_clip/args_read.yaml`).
    pub const DART: VaeConfig = VaeConfig {
        nfeats: 276,
        latent_tokens: 1,
        latent_width: 256,
        h_dim: 256,
        ff_size: 1024,
        num_layers: 7,
        num_heads: 4,
        history: 2,
        future: 8,
    };
}

impl DenoiserConfig {
    /// DART's released denoiser (`mld_denoiser/mld_fps_clip_repeat_euler/args.yaml`).
    pub const DART: DenoiserConfig = DenoiserConfig {
        h_dim: 512,
        ff_size: 1024,
        num_layers: 8,
        num_heads: 4,
        clip_dim: 512,
        history: 2,
        nfeats: 276,
        latent_tokens: 1,
        latent_width: 256,
    };
}

/// `SkipTransformerEncoder`.
#[derive(Clone, Debug)]
struct SkipEncoder {
    input_blocks: Vec<EncoderLayer>,
    middle: EncoderLayer,
    output_blocks: Vec<EncoderLayer>,
    linear_blocks: Vec<Linear>,
    norm: LayerNorm,
}

impl SkipEncoder {
    fn load(w: &Weights, prefix: &str, cfg: &VaeConfig) -> Result<Self, String> {
        if cfg.num_layers % 2 != 1 {
            return Err(format!("the skip transformer needs an odd layer count, not {}", cfg.num_layers));
        }
        let blocks = (cfg.num_layers - 1) / 2;
        let (d, ff, h) = (cfg.h_dim, cfg.ff_size, cfg.num_heads);
        let layer = |name: String| EncoderLayer::load(w, &name, d, ff, h);
        Ok(SkipEncoder {
            input_blocks: (0..blocks).map(|i| layer(format!("{prefix}.input_blocks.{i}"))).collect::<Result<_, _>>()?,
            middle: layer(format!("{prefix}.middle_block"))?,
            output_blocks: (0..blocks).map(|i| layer(format!("{prefix}.output_blocks.{i}"))).collect::<Result<_, _>>()?,
            linear_blocks: (0..blocks)
                .map(|i| Linear::load(w, &format!("{prefix}.linear_blocks.{i}"), 2 * d, d, true))
                .collect::<Result<_, _>>()?,
            norm: LayerNorm::load(w, &format!("{prefix}.norm"), d)?,
        })
    }

    /// `x` holds sequences of `tokens` tokens.
    fn forward(&self, x: &[f32], tokens: usize) -> Vec<f32> {
        let d = self.norm.gamma.len();
        let mut x = x.to_vec();
        let mut skips = Vec::with_capacity(self.input_blocks.len());
        for b in &self.input_blocks {
            x = b.forward_seqs(&x, tokens);
            skips.push(x.clone());
        }
        x = self.middle.forward_seqs(&x, tokens);
        for (b, lin) in self.output_blocks.iter().zip(&self.linear_blocks) {
            let skip = skips.pop().unwrap_or_default();
            let t = x.len() / d;
            let mut cat = Vec::with_capacity(2 * x.len());
            for r in 0..t {
                cat.extend_from_slice(&x[r * d..(r + 1) * d]);
                cat.extend_from_slice(&skip[r * d..(r + 1) * d]);
            }
            x = b.forward_seqs(&lin.forward(&cat), tokens);
        }
        self.norm.forward_in_place(&mut x);
        x
    }
}

/// The decoding half of DART's primitive VAE (all that inference needs).
#[derive(Clone, Debug)]
pub struct VaeDecoder {
    pub cfg: VaeConfig,
    latent_std: f32,
    latent_proj: Linear,
    skel_embedding: Linear,
    pos: Vec<f32>,
    decoder: SkipEncoder,
    final_layer: Linear,
}

impl VaeDecoder {
    /// From a VAE state dict (keys without a prefix, as in the checkpoint).
    pub fn load(w: &Weights, cfg: VaeConfig) -> Result<Self, String> {
        let d = cfg.h_dim;
        let latent_std = take(w, "latent_std", &[])?.first().copied().ok_or("latent_std is empty")?;
        let pe = w.get("query_pos_decoder.pe").ok_or("missing weight `query_pos_decoder.pe`")?;
        let tokens = cfg.latent_tokens + cfg.history + cfg.future;
        if pe.shape.len() != 3 || pe.shape[1] != 1 || pe.shape[2] != d || pe.shape[0] < tokens {
            return Err(format!("weight `query_pos_decoder.pe` is {:?}, expected [>= {tokens}, 1, {d}]", pe.shape));
        }
        Ok(VaeDecoder {
            cfg,
            latent_std,
            latent_proj: Linear::load(w, "decoder_latent_proj", cfg.latent_width, d, true)?,
            skel_embedding: Linear::load(w, "skel_embedding", cfg.nfeats, d, true)?,
            pos: pe.data[..tokens * d].to_vec(),
            decoder: SkipEncoder::load(w, "decoder", &cfg)?,
            final_layer: Linear::load(w, "final_layer", d, cfg.nfeats, true)?,
        })
    }

    /// Decode one sample: `z` the scaled latent `[latent_tokens, latent_width]`, `history` normalised features
    /// `[history, nfeats]`; returns normalised future features `[future, nfeats]`.
    pub fn decode(&self, z: &[f32], history: &[f32]) -> Vec<f32> {
        self.decode_many(&[(z, history)]).pop().unwrap_or_default()
    }

    /// Decode several samples in one pass.
    pub fn decode_many(&self, inputs: &[(&[f32], &[f32])]) -> Vec<Vec<f32>> {
        let c = &self.cfg;
        let d = c.h_dim;
        let tokens = c.latent_tokens + c.history + c.future;
        let zs: Vec<f32> = inputs.iter().flat_map(|i| i.0.iter().map(|v| v * self.latent_std)).collect();
        let hs: Vec<f32> = inputs.iter().flat_map(|i| i.1.iter().copied()).collect();
        let (lat, hist) = (self.latent_proj.forward(&zs), self.skel_embedding.forward(&hs));
        let mut seq = Vec::with_capacity(inputs.len() * tokens * d);
        for s in 0..inputs.len() {
            let start = seq.len();
            seq.extend_from_slice(&lat[s * c.latent_tokens * d..(s + 1) * c.latent_tokens * d]);
            seq.extend_from_slice(&hist[s * c.history * d..(s + 1) * c.history * d]);
            seq.resize(start + tokens * d, 0.0);
            for (v, p) in seq[start..].iter_mut().zip(&self.pos) {
                *v += p;
            }
        }
        let out = self.decoder.forward(&seq, tokens);
        let skip = (c.latent_tokens + c.history) * d;
        let fut: Vec<f32> = (0..inputs.len()).flat_map(|s| out[s * tokens * d + skip..(s + 1) * tokens * d].iter().copied()).collect();
        self.final_layer.forward(&fut).chunks_exact(c.future * c.nfeats).map(|v| v.to_vec()).collect()
    }
}

/// DART's `DenoiserTransformer`.
#[derive(Clone, Debug)]
pub struct Denoiser {
    pub cfg: DenoiserConfig,
    time1: Linear,
    time2: Linear,
    embed_text: Linear,
    embed_history: Linear,
    embed_noise: Linear,
    layers: Vec<EncoderLayer>,
    output: Linear,
    /// Sinusoid rows 0..tokens (position embedding) and 0..10 are computed on demand.
    dim: usize,
}

impl Denoiser {
    pub fn load(w: &Weights, cfg: DenoiserConfig) -> Result<Self, String> {
        let d = cfg.h_dim;
        Ok(Denoiser {
            cfg,
            time1: Linear::load(w, "embed_timestep.time_embed.0", d, d, true)?,
            time2: Linear::load(w, "embed_timestep.time_embed.2", d, d, true)?,
            embed_text: Linear::load(w, "embed_text", cfg.clip_dim, d, true)?,
            embed_history: Linear::load(w, "embed_history", cfg.nfeats, d, true)?,
            embed_noise: Linear::load(w, "embed_noise", cfg.latent_width, d, true)?,
            layers: (0..cfg.num_layers)
                .map(|i| EncoderLayer::load(w, &format!("seqTransEncoder.layers.{i}"), d, cfg.ff_size, cfg.num_heads))
                .collect::<Result<_, _>>()?,
            output: Linear::load(w, "output_process", d, cfg.latent_width, true)?,
            dim: d,
        })
    }

    /// Predicted scaled x0 `[latent_tokens, latent_width]` for one sample at step `t`; `text` is the 512-D
    /// embedding (zeros for the unconditional branch).
    pub fn forward(&self, x_t: &[f32], t: usize, history: &[f32], text: &[f32]) -> Vec<f32> {
        self.forward_many(&[(x_t, history, text)], t).pop().unwrap_or_default()
    }

    /// Several samples `(x_t, history, text)` at step `t` in one pass (the weights are read once for all).
    pub fn forward_many(&self, inputs: &[(&[f32], &[f32], &[f32])], t: usize) -> Vec<Vec<f32>> {
        let d = self.dim;
        let mut time = self.time1.forward(&sinusoid_row(t, d));
        for v in time.iter_mut() {
            *v = silu(*v);
        }
        let time = self.time2.forward(&time);
        let texts = self.embed_text.forward(&inputs.iter().flat_map(|i| i.2.iter().copied()).collect::<Vec<f32>>());
        let hists = self.embed_history.forward(&inputs.iter().flat_map(|i| i.1.iter().copied()).collect::<Vec<f32>>());
        let noises = self.embed_noise.forward(&inputs.iter().flat_map(|i| i.0.iter().copied()).collect::<Vec<f32>>());
        let (h, l) = (self.cfg.history, self.cfg.latent_tokens);
        let tokens = 2 + h + l;
        let pos: Vec<Vec<f32>> = (0..tokens).map(|p| sinusoid_row(p, d)).collect();
        let mut seq = Vec::with_capacity(inputs.len() * tokens * d);
        for s in 0..inputs.len() {
            let start = seq.len();
            seq.extend_from_slice(&time);
            seq.extend_from_slice(&texts[s * d..(s + 1) * d]);
            seq.extend_from_slice(&hists[s * h * d..(s + 1) * h * d]);
            seq.extend_from_slice(&noises[s * l * d..(s + 1) * l * d]);
            for (p, row) in pos.iter().enumerate() {
                for (v, e) in seq[start + p * d..start + (p + 1) * d].iter_mut().zip(row) {
                    *v += e;
                }
            }
        }
        for layer in &self.layers {
            seq = layer.forward_seqs(&seq, tokens);
        }
        let lasts: Vec<f32> =
            (0..inputs.len()).flat_map(|s| seq[(s * tokens + tokens - l) * d..(s + 1) * tokens * d].iter().copied()).collect();
        let out = self.output.forward(&lasts);
        let w = l * self.cfg.latent_width;
        out.chunks_exact(w).map(|c| c.to_vec()).collect()
    }
}
