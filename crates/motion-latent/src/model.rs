//! DART's two networks, built from state dicts exactly as DART builds them (`model/mld_vae.py`,
//! `model/mld_denoiser.py`; `shared/reference/dart_motion.md` §1.4-1.5).
//!
//! - [`VaeDecoder`]: `z·latent_std` → `decoder_latent_proj` → tokens `[z, skel_embedding(history 2), zeros 8]` →
//!   learned position embedding → U-Net-ordered skip transformer (input blocks, middle block, output blocks each
//!   preceded by `Linear(2d→d)` of `[x, skip]`, final LayerNorm) → last 8 tokens → `final_layer`.
//! - [`Denoiser`]: tokens `[time, text, history 2, x_t]`, each projected to `d` (time: sinusoid row `t` → Linear →
//!   SiLU → Linear), plus the sinusoid table, through post-norm encoder layers; the last token → `output_process`
//!   predicts the scaled clean latent x0.

use crate::error::{MotionError, Result};
use crate::nn::{EncoderLayer, LayerNorm, LayerTape, Linear, NormTape, Weights, silu, sinusoid_row, take};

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
    fn load(w: &Weights, prefix: &str, cfg: &VaeConfig) -> Result<Self> {
        if cfg.num_layers % 2 != 1 {
            return Err(MotionError::Weights(format!("the skip transformer needs an odd layer count, not {}", cfg.num_layers)));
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

    /// `x` holds sequences of `tokens` tokens; `tape` gets one layer tape per block in execution order.
    fn forward(&self, x: &[f32], tokens: usize, mut tape: Option<&mut SkipTape>) -> Vec<f32> {
        let d = self.norm.gamma.len();
        let mut x = x.to_vec();
        let mut skips = Vec::with_capacity(self.input_blocks.len());
        let layer = |b: &EncoderLayer, x: &[f32], tape: &mut Option<&mut SkipTape>| match tape.as_deref_mut() {
            Some(tp) => {
                let mut lt = LayerTape::default();
                let y = b.forward_taped(x, tokens, Some(&mut lt));
                tp.layers.push(lt);
                y
            }
            None => b.forward_seqs(x, tokens),
        };
        for b in &self.input_blocks {
            x = layer(b, &x, &mut tape);
            skips.push(x.clone());
        }
        x = layer(&self.middle, &x, &mut tape);
        for (b, lin) in self.output_blocks.iter().zip(&self.linear_blocks) {
            let skip = skips.pop().unwrap_or_default();
            let t = x.len() / d;
            let mut cat = Vec::with_capacity(2 * x.len());
            for r in 0..t {
                cat.extend_from_slice(&x[r * d..(r + 1) * d]);
                cat.extend_from_slice(&skip[r * d..(r + 1) * d]);
            }
            x = layer(b, &lin.forward(&cat), &mut tape);
        }
        self.norm.forward_taped(&mut x, tape.map(|t| &mut t.norm));
        x
    }

    /// `∂L/∂x` from `∂L/∂y` for a taped pass.
    fn backward(&self, tape: &SkipTape, dy: &[f32]) -> Vec<f32> {
        let d = self.norm.gamma.len();
        let blocks = self.input_blocks.len();
        let mut g = self.norm.backward(&tape.norm, dy);
        // Gradients reaching each input block's output through the skip links, filled by the output blocks.
        let mut skip_grads: Vec<Vec<f32>> = vec![Vec::new(); blocks];
        for i in (0..blocks).rev() {
            let layer = blocks + 1 + i;
            g = self.output_blocks[i].backward(&tape.layers[layer], &g);
            let dcat = self.linear_blocks[i].backward_input(&g);
            let rows = dcat.len() / (2 * d);
            let (mut dx, mut ds) = (Vec::with_capacity(rows * d), Vec::with_capacity(rows * d));
            for r in 0..rows {
                dx.extend_from_slice(&dcat[r * 2 * d..r * 2 * d + d]);
                ds.extend_from_slice(&dcat[r * 2 * d + d..(r + 1) * 2 * d]);
            }
            // Output block i pops the skip of input block `blocks - 1 - i`.
            skip_grads[blocks - 1 - i] = ds;
            g = dx;
        }
        g = self.middle.backward(&tape.layers[blocks], &g);
        for i in (0..blocks).rev() {
            for (a, b) in g.iter_mut().zip(&skip_grads[i]) {
                *a += b;
            }
            g = self.input_blocks[i].backward(&tape.layers[i], &g);
        }
        g
    }
}

#[derive(Debug, Default)]
struct SkipTape {
    layers: Vec<LayerTape>,
    norm: NormTape,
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
    pub fn load(w: &Weights, cfg: VaeConfig) -> Result<Self> {
        let d = cfg.h_dim;
        let latent_std = take(w, "latent_std", &[])?.first().copied().ok_or_else(|| MotionError::Weights("latent_std is empty".into()))?;
        let pe = w.get("query_pos_decoder.pe").ok_or_else(|| MotionError::Weights("missing weight `query_pos_decoder.pe`".into()))?;
        let tokens = cfg.latent_tokens + cfg.history + cfg.future;
        if pe.shape.len() != 3 || pe.shape[1] != 1 || pe.shape[2] != d || pe.shape[0] < tokens {
            return Err(MotionError::Weights(format!("weight `query_pos_decoder.pe` is {:?}, expected [>= {tokens}, 1, {d}]", pe.shape)));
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
        self.decode_impl(inputs, None)
    }

    /// [`Self::decode_many`], keeping what [`Self::backward_latent`] needs.
    pub fn decode_taped(&self, inputs: &[(&[f32], &[f32])]) -> (Vec<Vec<f32>>, DecoderTape) {
        let mut tape = DecoderTape { samples: inputs.len(), ..DecoderTape::default() };
        let out = self.decode_impl(inputs, Some(&mut tape.skip));
        (out, tape)
    }

    /// `∂L/∂z` per sample (the latent as passed to the decoder, before the `latent_std` scaling) from `∂L/∂(decoded
    /// normalised features)` per sample.
    pub fn backward_latent(&self, tape: &DecoderTape, d_features: &[Vec<f32>]) -> Vec<Vec<f32>> {
        self.backward_inputs(tape, d_features).into_iter().map(|(dz, _)| dz).collect()
    }

    /// `(∂L/∂z, ∂L/∂history)` per sample (the latent as for [`Self::backward_latent`], the normalised history
    /// `[history, nfeats]`) from `∂L/∂(decoded normalised features)` per sample.
    pub fn backward_inputs(&self, tape: &DecoderTape, d_features: &[Vec<f32>]) -> Vec<(Vec<f32>, Vec<f32>)> {
        let c = &self.cfg;
        let d = c.h_dim;
        let tokens = c.latent_tokens + c.history + c.future;
        let flat: Vec<f32> = d_features.iter().flatten().copied().collect();
        let d_fut = self.final_layer.backward_input(&flat);
        let mut dseq = vec![0.0f32; tape.samples * tokens * d];
        let skip = (c.latent_tokens + c.history) * d;
        for s in 0..tape.samples {
            dseq[s * tokens * d + skip..(s + 1) * tokens * d].copy_from_slice(&d_fut[s * c.future * d..(s + 1) * c.future * d]);
        }
        let dx = self.decoder.backward(&tape.skip, &dseq);
        let token_rows = |from: usize, n: usize| -> Vec<f32> {
            (0..tape.samples).flat_map(|s| dx[(s * tokens + from) * d..(s * tokens + from + n) * d].iter().copied()).collect()
        };
        let dz = self.latent_proj.backward_input(&token_rows(0, c.latent_tokens));
        let dh = self.skel_embedding.backward_input(&token_rows(c.latent_tokens, c.history));
        dz.chunks_exact(c.latent_tokens * c.latent_width)
            .zip(dh.chunks_exact(c.history * c.nfeats))
            .map(|(gz, gh)| (gz.iter().map(|v| v * self.latent_std).collect(), gh.to_vec()))
            .collect()
    }

    fn decode_impl(&self, inputs: &[(&[f32], &[f32])], tape: Option<&mut SkipTape>) -> Vec<Vec<f32>> {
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
        let out = self.decoder.forward(&seq, tokens, tape);
        let skip = (c.latent_tokens + c.history) * d;
        let fut: Vec<f32> = (0..inputs.len()).flat_map(|s| out[s * tokens * d + skip..(s + 1) * tokens * d].iter().copied()).collect();
        self.final_layer.forward(&fut).chunks_exact(c.future * c.nfeats).map(|v| v.to_vec()).collect()
    }
}

/// The encoding half of DART's primitive VAE (training and analysis): tokens `[global_motion_token (2L),
/// skel_embedding(history H), skel_embedding(future F)]` + the learned encoder position embedding → the encoder
/// skip transformer → the first 2L outputs → `encoder_latent_proj` → `μ` (first L tokens) and
/// `log σ² = clamp(·, −10, 10)` (next L) (`mld_vae.py` encode, `dart_motion.md` §1.4).
#[derive(Clone, Debug)]
pub struct VaeEncoder {
    pub cfg: VaeConfig,
    global_tokens: Vec<f32>,
    skel_embedding: Linear,
    pos: Vec<f32>,
    encoder: SkipEncoder,
    latent_proj: Linear,
}

impl VaeEncoder {
    /// From a VAE state dict (keys without a prefix, as in the checkpoint).
    pub fn load(w: &Weights, cfg: VaeConfig) -> Result<Self> {
        let d = cfg.h_dim;
        let tokens = 2 * cfg.latent_tokens + cfg.history + cfg.future;
        let pe = w.get("query_pos_encoder.pe").ok_or_else(|| MotionError::Weights("missing weight `query_pos_encoder.pe`".into()))?;
        if pe.shape.len() != 3 || pe.shape[1] != 1 || pe.shape[2] != d || pe.shape[0] < tokens {
            return Err(MotionError::Weights(format!("weight `query_pos_encoder.pe` is {:?}, expected [>= {tokens}, 1, {d}]", pe.shape)));
        }
        Ok(VaeEncoder {
            cfg,
            global_tokens: take(w, "global_motion_token", &[2 * cfg.latent_tokens, d])?,
            skel_embedding: Linear::load(w, "skel_embedding", cfg.nfeats, d, true)?,
            pos: pe.data[..tokens * d].to_vec(),
            encoder: SkipEncoder::load(w, "encoder", &cfg)?,
            latent_proj: Linear::load(w, "encoder_latent_proj", d, cfg.latent_width, true)?,
        })
    }

    /// `(μ, log σ²)`, each `[latent_tokens, latent_width]`, per sample of normalised `(history [H, nfeats],
    /// future [F, nfeats])`.
    pub fn encode_many(&self, inputs: &[(&[f32], &[f32])]) -> Vec<(Vec<f32>, Vec<f32>)> {
        let c = &self.cfg;
        let d = c.h_dim;
        let lt = c.latent_tokens;
        let tokens = 2 * lt + c.history + c.future;
        let frames: Vec<f32> = inputs.iter().flat_map(|(h, f)| h.iter().chain(f.iter()).copied()).collect();
        let emb = self.skel_embedding.forward(&frames);
        let per = (c.history + c.future) * d;
        let mut seq = Vec::with_capacity(inputs.len() * tokens * d);
        for s in 0..inputs.len() {
            let start = seq.len();
            seq.extend_from_slice(&self.global_tokens);
            seq.extend_from_slice(&emb[s * per..(s + 1) * per]);
            for (v, p) in seq[start..].iter_mut().zip(&self.pos) {
                *v += p;
            }
        }
        let out = self.encoder.forward(&seq, tokens, None);
        let heads: Vec<f32> = (0..inputs.len()).flat_map(|s| out[s * tokens * d..(s * tokens + 2 * lt) * d].iter().copied()).collect();
        let lat = self.latent_proj.forward(&heads);
        let w = lt * c.latent_width;
        lat.chunks_exact(2 * w).map(|v| (v[..w].to_vec(), v[w..].iter().map(|x| x.clamp(-10.0, 10.0)).collect())).collect()
    }
}

/// What a taped decode keeps.
#[derive(Debug, Default)]
pub struct DecoderTape {
    samples: usize,
    skip: SkipTape,
}

/// What a taped denoiser pass keeps.
#[derive(Debug, Default)]
pub struct DenoiserTape {
    samples: usize,
    layers: Vec<LayerTape>,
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
    pub fn load(w: &Weights, cfg: DenoiserConfig) -> Result<Self> {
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
        self.forward_impl(inputs, t, None)
    }

    /// [`Self::forward_many`], keeping what [`Self::backward_noise`] needs.
    pub fn forward_taped(&self, inputs: &[(&[f32], &[f32], &[f32])], t: usize) -> (Vec<Vec<f32>>, DenoiserTape) {
        let mut tape = DenoiserTape { samples: inputs.len(), layers: Vec::new() };
        let out = self.forward_impl(inputs, t, Some(&mut tape.layers));
        (out, tape)
    }

    /// `∂L/∂x_t` per sample from `∂L/∂(predicted x0)` per sample, for a taped pass (history and text are constants).
    pub fn backward_noise(&self, tape: &DenoiserTape, d_out: &[Vec<f32>]) -> Vec<Vec<f32>> {
        self.backward_inputs(tape, d_out).into_iter().map(|(dx, _)| dx).collect()
    }

    /// `(∂L/∂x_t, ∂L/∂history)` per sample (the normalised history `[history, nfeats]`) from `∂L/∂(predicted x0)`
    /// per sample, for a taped pass (the text is a constant).
    pub fn backward_inputs(&self, tape: &DenoiserTape, d_out: &[Vec<f32>]) -> Vec<(Vec<f32>, Vec<f32>)> {
        let d = self.dim;
        let (h, l) = (self.cfg.history, self.cfg.latent_tokens);
        let tokens = 2 + h + l;
        let flat: Vec<f32> = d_out.iter().flatten().copied().collect();
        let d_last = self.output.backward_input(&flat);
        let mut g = vec![0.0f32; tape.samples * tokens * d];
        for s in 0..tape.samples {
            g[(s * tokens + tokens - l) * d..(s + 1) * tokens * d].copy_from_slice(&d_last[s * l * d..(s + 1) * l * d]);
        }
        for (i, layer) in self.layers.iter().enumerate().rev() {
            g = layer.backward(&tape.layers[i], &g);
        }
        let token_rows = |from: usize, n: usize| -> Vec<f32> {
            (0..tape.samples).flat_map(|s| g[(s * tokens + from) * d..(s * tokens + from + n) * d].iter().copied()).collect()
        };
        let dn = self.embed_noise.backward_input(&token_rows(tokens - l, l));
        let dh = self.embed_history.backward_input(&token_rows(2, h));
        dn.chunks_exact(l * self.cfg.latent_width)
            .zip(dh.chunks_exact(h * self.cfg.nfeats))
            .map(|(a, b)| (a.to_vec(), b.to_vec()))
            .collect()
    }

    fn forward_impl(&self, inputs: &[(&[f32], &[f32], &[f32])], t: usize, mut tape: Option<&mut Vec<LayerTape>>) -> Vec<Vec<f32>> {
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
        let last_layer = self.layers.len().saturating_sub(1);
        let mut lasts = Vec::new();
        for (i, layer) in self.layers.iter().enumerate() {
            match tape.as_deref_mut() {
                Some(tp) => {
                    let mut lt = LayerTape::default();
                    seq = layer.forward_taped(&seq, tokens, Some(&mut lt));
                    tp.push(lt);
                }
                // Only the last token is read after the last layer.
                None if i == last_layer => lasts = layer.forward_seqs_last(&seq, tokens, l),
                None => seq = layer.forward_seqs(&seq, tokens),
            }
        }
        if lasts.is_empty() {
            lasts = (0..inputs.len()).flat_map(|s| seq[(s * tokens + tokens - l) * d..(s + 1) * tokens * d].iter().copied()).collect();
        }
        let out = self.output.forward(&lasts);
        let w = l * self.cfg.latent_width;
        out.chunks_exact(w).map(|c| c.to_vec()).collect()
    }
}
