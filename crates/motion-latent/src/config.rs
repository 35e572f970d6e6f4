//! DART's checkpoint folders: `args_read.yaml` (the plain-dict dump of the training arguments, block-style YAML
//! with `!!python/tuple` tags) gives the architecture; the state dict must then hold exactly the keys and shapes
//! DART's modules register ([`vae_keys`], [`denoiser_keys`], [`policy_keys`]).

use crate::error::{MotionError, Result};
use std::path::Path;

use crate::model::{DenoiserConfig, VaeConfig};
use crate::nn::Weights;

/// A block-style YAML document (the subset `yaml.dump` writes for these files).
#[derive(Clone, Debug, PartialEq)]
pub enum Yaml {
    Map(Vec<(String, Yaml)>),
    Seq(Vec<Yaml>),
    Scalar(String),
}

impl Yaml {
    pub fn get(&self, key: &str) -> Option<&Yaml> {
        match self {
            Yaml::Map(m) => m.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    /// Follow a path of keys.
    pub fn at(&self, path: &[&str]) -> Option<&Yaml> {
        path.iter().try_fold(self, |y, k| y.get(k))
    }

    pub fn as_usize(&self) -> Option<usize> {
        match self {
            Yaml::Scalar(s) => s.parse().ok(),
            _ => None,
        }
    }

    pub fn as_usizes(&self) -> Option<Vec<usize>> {
        match self {
            Yaml::Seq(items) => items.iter().map(Yaml::as_usize).collect(),
            _ => None,
        }
    }

    pub fn as_str(&self) -> Option<&str> {
        match self {
            Yaml::Scalar(s) => Some(s),
            _ => None,
        }
    }
}

fn scalar(raw: &str) -> Yaml {
    let s = raw.trim();
    let s = s.strip_prefix("!!python/tuple").map(str::trim).unwrap_or(s);
    let unquoted = s
        .strip_prefix('\'')
        .and_then(|v| v.strip_suffix('\''))
        .or_else(|| s.strip_prefix('"').and_then(|v| v.strip_suffix('"')))
        .unwrap_or(s);
    Yaml::Scalar(unquoted.to_string())
}

/// Parse the block-style subset: `key: value`, `key:` followed by a deeper block, `- item` sequences (also at the
/// parent's indentation, as PyYAML writes them), comments and tags ignored.
pub fn parse_yaml(text: &str) -> Result<Yaml> {
    let lines: Vec<(usize, &str, usize)> = text
        .lines()
        .enumerate()
        .filter_map(|(n, l)| {
            let body = l.split(" #").next().unwrap_or("");
            let t = body.trim_end();
            if t.trim().is_empty() || t.trim_start().starts_with('#') || t.trim() == "---" {
                None
            } else {
                Some((t.len() - t.trim_start().len(), t.trim_start(), n + 1))
            }
        })
        .collect();
    let mut pos = 0;
    let doc = block(&lines, &mut pos, 0)?;
    if pos != lines.len() {
        return Err(MotionError::Invalid(format!("line {}: unexpected indentation", lines[pos].2)));
    }
    Ok(doc)
}

fn block(lines: &[(usize, &str, usize)], pos: &mut usize, indent: usize) -> Result<Yaml> {
    let Some(&(ind, first, _)) = lines.get(*pos) else { return Ok(Yaml::Map(Vec::new())) };
    if ind < indent {
        return Ok(Yaml::Map(Vec::new()));
    }
    let indent = ind;
    if first.starts_with("- ") || first == "-" {
        let mut items = Vec::new();
        while let Some(&(i, l, _)) = lines.get(*pos) {
            if i != indent || !(l.starts_with("- ") || l == "-") {
                break;
            }
            items.push(scalar(l.trim_start_matches('-')));
            *pos += 1;
        }
        return Ok(Yaml::Seq(items));
    }
    let mut map = Vec::new();
    while let Some(&(i, l, n)) = lines.get(*pos) {
        if i < indent {
            break;
        }
        if i > indent {
            return Err(MotionError::Invalid(format!("line {n}: unexpected indentation")));
        }
        let (key, rest) = l.split_once(':').ok_or_else(|| MotionError::Invalid(format!("line {n}: expected `key: value`")))?;
        *pos += 1;
        let rest = rest.trim();
        let value = if rest.is_empty() || rest.starts_with("!!") {
            match lines.get(*pos) {
                Some(&(ci, cl, _)) if ci > indent || (ci == indent && cl.starts_with("- ")) => block(lines, pos, ci)?,
                _ => Yaml::Scalar(String::new()),
            }
        } else {
            scalar(rest)
        };
        map.push((key.trim().to_string(), value));
    }
    Ok(Yaml::Map(map))
}

fn need<T>(v: Option<T>, file: &Path, what: &str) -> Result<T> {
    v.ok_or_else(|| MotionError::file(file, format!("`{what}` is missing or not valid")))
}

/// The VAE architecture from `mvae/*/args_read.yaml`.
pub fn vae_config(path: &Path) -> Result<VaeConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| MotionError::file(path, e))?;
    let y = parse_yaml(&text).map_err(|e| e.in_file(path))?;
    let m = |k: &str| need(y.at(&["model_args", k]).and_then(Yaml::as_usize), path, &format!("model_args.{k}"));
    let d = |k: &str| need(y.at(&["data_args", k]).and_then(Yaml::as_usize), path, &format!("data_args.{k}"));
    let latent = need(y.at(&["model_args", "latent_dim"]).and_then(Yaml::as_usizes), path, "model_args.latent_dim")?;
    let [latent_tokens, latent_width] = latent[..] else {
        return Err(MotionError::file(path, "latent_dim must have two entries"));
    };
    for (k, want) in [("arch", "all_encoder"), ("position_embedding", "learned"), ("activation", "gelu"), ("normalize_before", "false")] {
        let got = y.at(&["model_args", k]).and_then(Yaml::as_str).unwrap_or("");
        if !got.eq_ignore_ascii_case(want) {
            return Err(MotionError::file(path, format!("model_args.{k} is `{got}`; only `{want}` (DART's released VAE) is supported")));
        }
    }
    Ok(VaeConfig {
        nfeats: m("nfeats")?,
        latent_tokens,
        latent_width,
        h_dim: m("h_dim")?,
        ff_size: m("ff_size")?,
        num_layers: m("num_layers")?,
        num_heads: m("num_heads")?,
        history: d("history_length")?,
        future: d("future_length")?,
    })
}

/// The denoiser architecture from `mld_denoiser/*/args_read.yaml`, with the VAE's latent shape.
pub fn denoiser_config(path: &Path) -> Result<DenoiserConfig> {
    let text = std::fs::read_to_string(path).map_err(|e| MotionError::file(path, e))?;
    let y = parse_yaml(&text).map_err(|e| e.in_file(path))?;
    let m =
        |k: &str| need(y.at(&["denoiser_args", "model_args", k]).and_then(Yaml::as_usize), path, &format!("denoiser_args.model_args.{k}"));
    let model_type = y.at(&["denoiser_args", "model_type"]).and_then(Yaml::as_str).unwrap_or("");
    if model_type != "transformer" {
        return Err(MotionError::file(path, format!("denoiser_args.model_type is `{model_type}`; only `transformer` is supported")));
    }
    let hist = need(y.at(&["denoiser_args", "model_args", "history_shape"]).and_then(Yaml::as_usizes), path, "history_shape")?;
    let noise = need(y.at(&["denoiser_args", "model_args", "noise_shape"]).and_then(Yaml::as_usizes), path, "noise_shape")?;
    let (&[history, nfeats], &[latent_tokens, latent_width]) = (hist.as_slice(), noise.as_slice()) else {
        return Err(MotionError::file(path, "history_shape and noise_shape must have two entries"));
    };
    let steps = need(y.at(&["denoiser_args", "diffusion_args", "diffusion_steps"]).and_then(Yaml::as_usize), path, "diffusion_steps")?;
    let schedule = y.at(&["denoiser_args", "diffusion_args", "noise_schedule"]).and_then(Yaml::as_str).unwrap_or("");
    if steps != 10 || schedule != "cosine" {
        return Err(MotionError::file(path, format!("{steps} `{schedule}` diffusion steps; DART's models use 10 cosine steps")));
    }
    Ok(DenoiserConfig {
        h_dim: m("h_dim")?,
        ff_size: m("ff_size")?,
        num_layers: m("num_layers")?,
        num_heads: m("num_heads")?,
        clip_dim: m("clip_dim")?,
        history,
        nfeats,
        latent_tokens,
        latent_width,
    })
}

/// Tensor names and shapes of an architecture.
pub type Spec = Vec<(String, Vec<usize>)>;

fn layer_keys(spec: &mut Spec, p: &str, d: usize, ff: usize) {
    let mut add = |k: &str, s: &[usize]| spec.push((format!("{p}.{k}"), s.to_vec()));
    add("self_attn.in_proj_weight", &[3 * d, d]);
    add("self_attn.in_proj_bias", &[3 * d]);
    add("self_attn.out_proj.weight", &[d, d]);
    add("self_attn.out_proj.bias", &[d]);
    add("linear1.weight", &[ff, d]);
    add("linear1.bias", &[ff]);
    add("linear2.weight", &[d, ff]);
    add("linear2.bias", &[d]);
    add("norm1.weight", &[d]);
    add("norm1.bias", &[d]);
    add("norm2.weight", &[d]);
    add("norm2.bias", &[d]);
}

/// Every tensor DART's `AutoMldVae` registers (encoder included), with shapes.
pub fn vae_keys(c: &VaeConfig) -> Spec {
    let d = c.h_dim;
    let mut s: Spec = vec![
        ("global_motion_token".into(), vec![c.latent_tokens * 2, d]),
        ("latent_mean".into(), vec![]),
        ("latent_std".into(), vec![]),
        ("query_pos_encoder.pe".into(), vec![500, 1, d]),
        ("query_pos_decoder.pe".into(), vec![500, 1, d]),
    ];
    let blocks = (c.num_layers.max(1) - 1) / 2;
    for part in ["encoder", "decoder"] {
        s.push((format!("{part}.norm.weight"), vec![d]));
        s.push((format!("{part}.norm.bias"), vec![d]));
        for i in 0..blocks {
            layer_keys(&mut s, &format!("{part}.input_blocks.{i}"), d, c.ff_size);
        }
        layer_keys(&mut s, &format!("{part}.middle_block"), d, c.ff_size);
        for i in 0..blocks {
            layer_keys(&mut s, &format!("{part}.output_blocks.{i}"), d, c.ff_size);
        }
        for i in 0..blocks {
            s.push((format!("{part}.linear_blocks.{i}.weight"), vec![d, 2 * d]));
            s.push((format!("{part}.linear_blocks.{i}.bias"), vec![d]));
        }
    }
    s.push(("encoder_latent_proj.weight".into(), vec![c.latent_width, d]));
    s.push(("encoder_latent_proj.bias".into(), vec![c.latent_width]));
    s.push(("decoder_latent_proj.weight".into(), vec![d, c.latent_width]));
    s.push(("decoder_latent_proj.bias".into(), vec![d]));
    s.push(("skel_embedding.weight".into(), vec![d, c.nfeats]));
    s.push(("skel_embedding.bias".into(), vec![d]));
    s.push(("final_layer.weight".into(), vec![c.nfeats, d]));
    s.push(("final_layer.bias".into(), vec![c.nfeats]));
    s
}

/// Every tensor DART's `DenoiserTransformer` registers, with shapes (both copies of the sinusoid table).
pub fn denoiser_keys(c: &DenoiserConfig) -> Spec {
    let d = c.h_dim;
    let mut s: Spec = vec![
        ("sequence_pos_encoder.pe".into(), vec![5000, 1, d]),
        ("embed_timestep.sequence_pos_encoder.pe".into(), vec![5000, 1, d]),
        ("embed_timestep.time_embed.0.weight".into(), vec![d, d]),
        ("embed_timestep.time_embed.0.bias".into(), vec![d]),
        ("embed_timestep.time_embed.2.weight".into(), vec![d, d]),
        ("embed_timestep.time_embed.2.bias".into(), vec![d]),
        ("embed_text.weight".into(), vec![d, c.clip_dim]),
        ("embed_text.bias".into(), vec![d]),
        ("embed_history.weight".into(), vec![d, c.nfeats]),
        ("embed_history.bias".into(), vec![d]),
        ("embed_noise.weight".into(), vec![d, c.latent_width]),
        ("embed_noise.bias".into(), vec![d]),
    ];
    for i in 0..c.num_layers {
        layer_keys(&mut s, &format!("seqTransEncoder.layers.{i}"), d, c.ff_size);
    }
    s.push(("output_process.weight".into(), vec![c.latent_width, d]));
    s.push(("output_process.bias".into(), vec![c.latent_width]));
    s
}

/// Every tensor of DART's reach-location policy (`PolicyReachLocationMLP`, `control/policy/policy.py`): motion
/// `history·nfeats`, text `clip_dim`, goal 4, scene 1 encoders to `h`, a 4h → h embedding, actor and critic of two
/// residual blocks each, the actor's state-independent log-std.
pub fn policy_keys(history: usize, nfeats: usize, clip_dim: usize, h: usize, action: usize) -> Spec {
    let mut s: Spec = vec![("actor_logstd".into(), vec![1, action])];
    for (name, inputs) in [("motion_encoder", history * nfeats), ("text_encoder", clip_dim), ("goal_encoder", 4), ("scene_encoder", 1)] {
        s.push((format!("{name}.layers.0.weight"), vec![h, inputs]));
        s.push((format!("{name}.layers.0.bias"), vec![h]));
    }
    s.push(("embedding_encoder.layers.0.weight".into(), vec![h, 4 * h]));
    s.push(("embedding_encoder.layers.0.bias".into(), vec![h]));
    for (head, out) in [("actor", action), ("critic", 1)] {
        for b in 0..2 {
            for l in 0..2 {
                s.push((format!("{head}.layers.{b}.layers.{l}.weight"), vec![h, h]));
                s.push((format!("{head}.layers.{b}.layers.{l}.bias"), vec![h]));
            }
        }
        s.push((format!("{head}.out_fc.weight"), vec![out, h]));
        s.push((format!("{head}.out_fc.bias"), vec![out]));
    }
    s
}

/// Check a state dict against a spec like `load_state_dict(strict=True)`: every key present with its shape and
/// nothing else. The error names the keys.
pub fn check_keys(w: &Weights, spec: &Spec, what: &str) -> Result<()> {
    let mut problems = Vec::new();
    for (k, shape) in spec {
        match w.get(k) {
            None => problems.push(format!("missing `{k}`")),
            Some(t) if &t.shape != shape => problems.push(format!("`{k}` is {:?}, expected {shape:?}", t.shape)),
            _ => {}
        }
    }
    for k in w.keys() {
        if !spec.iter().any(|(s, _)| s == k) {
            problems.push(format!("unexpected `{k}`"));
        }
    }
    if problems.is_empty() {
        Ok(())
    } else {
        let shown: Vec<&str> = problems.iter().take(8).map(String::as_str).collect();
        Err(MotionError::Weights(format!(
            "{what}: {}{}",
            shown.join(", "),
            if problems.len() > 8 { format!(" and {} more", problems.len() - 8) } else { String::new() }
        )))
    }
}

/// Random weights for a spec (benchmarks and tests of the full-size architecture without DART's files): normal
/// with standard deviation `1/sqrt(fan_in)` for matrices, 0.02 for embeddings and vectors, LayerNorm scales 1,
/// `latent_std` 1.
pub fn random_weights(spec: &Spec, seed: u64) -> Weights {
    let mut rng = gs_core::linalg::SplitMix64::new(seed);
    let mut out = Weights::new();
    for (k, shape) in spec {
        let n: usize = shape.iter().product();
        let scale = if shape.len() == 2 && !k.contains("token") { 1.0 / (shape[1] as f64).sqrt() } else { 0.02 };
        let data: Vec<f32> = if (k.contains("norm") && k.ends_with(".weight")) || k == "latent_std" {
            vec![1.0; n.max(1)]
        } else if k == "latent_mean" {
            vec![0.0]
        } else {
            crate::diffusion::normal(&mut rng, n).into_iter().map(|v| (v as f64 * scale) as f32).collect()
        };
        out.insert(k.clone(), crate::pt::PtTensor { shape: shape.clone(), data, dtype: "Float" });
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_pyyaml_block_style() {
        let y = parse_yaml("a:\n  b: 3\n  t: !!python/tuple\n  - 2\n  - 276\n  s: gelu\nc: 'x'\nlist:\n- 1\n- 2\n").unwrap();
        assert_eq!(y.at(&["a", "b"]).and_then(Yaml::as_usize), Some(3));
        assert_eq!(y.at(&["a", "t"]).and_then(Yaml::as_usizes), Some(vec![2, 276]));
        assert_eq!(y.at(&["a", "s"]).and_then(Yaml::as_str), Some("gelu"));
        assert_eq!(y.get("c").and_then(Yaml::as_str), Some("x"));
        assert_eq!(y.get("list").and_then(Yaml::as_usizes), Some(vec![1, 2]));
        assert!(parse_yaml("a: 1\n   b: 2\n").is_err());
    }
}
