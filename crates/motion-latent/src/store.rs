//! The project's own model folder: `model.safetensors` (the VAE's tensors prefixed `vae.`, the denoiser's `den.`,
//! the normalisation as `norm.mean` / `norm.std`) and `config.json` (architecture, layout, pelvis offset, frame
//! rate). The tensor names are DART's, so a converted DART model and `golden/dart/dart_tiny_golden.safetensors`
//! share a layout.

use crate::error::{MotionError, Result};
use std::path::Path;

use gs_core::{Artifact, ArtifactMeta, ArtifactWriter};
use serde_json::json;

use crate::config::{check_keys, denoiser_keys, vae_keys};
use crate::diffusion::Schedule;
use crate::geometry::Layout;
use crate::model::{Denoiser, DenoiserConfig, VaeConfig, VaeDecoder};
use crate::nn::Weights;
use crate::pt::PtTensor;
use crate::rollout::{MotionModel, Normalizer};

pub const MODEL_FORMAT: &str = "aha.motion_model";
pub const MODEL_VERSION: u32 = 1;

/// DART's sinusoidal position buffers: derived data, not stored in the project's format.
const SINUSOID_BUFFERS: [&str; 2] = ["sequence_pos_encoder.pe", "embed_timestep.sequence_pos_encoder.pe"];

/// Everything a model folder holds, before the networks are built.
pub struct ModelFiles {
    pub vae: Weights,
    pub denoiser: Weights,
    pub vae_cfg: VaeConfig,
    pub den_cfg: DenoiserConfig,
    pub normalizer: Normalizer,
    pub joints: usize,
    pub pelvis_delta: [f64; 3],
    pub fps: f64,
}

impl ModelFiles {
    pub fn build(&self) -> Result<MotionModel> {
        Ok(MotionModel {
            vae: VaeDecoder::load(&self.vae, self.vae_cfg)?,
            denoiser: Denoiser::load(&self.denoiser, self.den_cfg)?,
            schedule: Schedule::cosine(10),
            normalizer: self.normalizer.clone(),
            layout: Layout { joints: self.joints },
            pelvis_delta: glam::DVec3::from_array(self.pelvis_delta),
            fps: self.fps,
            seam: None,
        })
    }

    fn config_json(&self) -> serde_json::Value {
        let v = &self.vae_cfg;
        let d = &self.den_cfg;
        json!({
            "format": MODEL_FORMAT, "format_version": MODEL_VERSION,
            "joints": self.joints, "pelvis_delta": self.pelvis_delta, "fps": self.fps,
            "vae": {"nfeats": v.nfeats, "latent_dim": [v.latent_tokens, v.latent_width], "h_dim": v.h_dim, "ff_size": v.ff_size,
                    "num_layers": v.num_layers, "num_heads": v.num_heads, "history_length": v.history, "future_length": v.future},
            "denoiser": {"h_dim": d.h_dim, "ff_size": d.ff_size, "num_layers": d.num_layers, "num_heads": d.num_heads,
                         "clip_dim": d.clip_dim, "diffusion_steps": 10, "noise_schedule": "cosine"},
        })
    }

    /// Write `dir/model.safetensors` and `dir/config.json` (atomically each).
    pub fn write(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| MotionError::file(dir, e))?;
        let mut w = ArtifactWriter::with_meta(ArtifactMeta::new(MODEL_FORMAT, MODEL_VERSION));
        for (prefix, weights) in [("vae.", &self.vae), ("den.", &self.denoiser)] {
            for (k, t) in weights {
                // The denoiser's sinusoid tables are fixed buffers (5000 rows each); they are rebuilt on reading.
                if prefix == "den." && SINUSOID_BUFFERS.contains(&k.as_str()) {
                    continue;
                }
                w.f32(&format!("{prefix}{k}"), &t.shape, &t.data);
            }
        }
        let f = self.normalizer.mean.len();
        w.f32("norm.mean", &[f], &self.normalizer.mean).f32("norm.std", &[f], &self.normalizer.std);
        w.write(&dir.join("model.safetensors"))?;
        let path = dir.join("config.json");
        let text = serde_json::to_string_pretty(&self.config_json()).map_err(|e| MotionError::file(&path, e))?;
        Ok(gs_core::write_text_atomically(&path, &text)?)
    }

    /// Read a model folder; every key is checked against the architecture of `config.json`.
    pub fn read(dir: &Path) -> Result<ModelFiles> {
        let cfg_path = dir.join("config.json");
        let fail = |why: String| MotionError::file(&cfg_path, why);
        let text = std::fs::read_to_string(&cfg_path).map_err(|e| fail(e.to_string()))?;
        let c: serde_json::Value = serde_json::from_str(&text).map_err(|e| fail(format!("not JSON: {e}")))?;
        if c["format"] != MODEL_FORMAT || c["format_version"].as_u64() != Some(MODEL_VERSION as u64) {
            return Err(fail(format!("not an {MODEL_FORMAT} version {MODEL_VERSION} config")));
        }
        let n = |v: &serde_json::Value, k: &str| v[k].as_u64().map(|x| x as usize).ok_or_else(|| fail(format!("`{k}` is missing")));
        let (v, d) = (&c["vae"], &c["denoiser"]);
        let latent: Vec<usize> =
            v["latent_dim"].as_array().map(|a| a.iter().filter_map(|x| x.as_u64().map(|x| x as usize)).collect()).unwrap_or_default();
        let [latent_tokens, latent_width] = latent[..] else { return Err(fail("`vae.latent_dim` needs two numbers".into())) };
        let vae_cfg = VaeConfig {
            nfeats: n(v, "nfeats")?,
            latent_tokens,
            latent_width,
            h_dim: n(v, "h_dim")?,
            ff_size: n(v, "ff_size")?,
            num_layers: n(v, "num_layers")?,
            num_heads: n(v, "num_heads")?,
            history: n(v, "history_length")?,
            future: n(v, "future_length")?,
        };
        let den_cfg = DenoiserConfig {
            h_dim: n(d, "h_dim")?,
            ff_size: n(d, "ff_size")?,
            num_layers: n(d, "num_layers")?,
            num_heads: n(d, "num_heads")?,
            clip_dim: n(d, "clip_dim")?,
            history: vae_cfg.history,
            nfeats: vae_cfg.nfeats,
            latent_tokens,
            latent_width,
        };
        let joints = n(&c, "joints")?;
        if 12 + 12 * joints != vae_cfg.nfeats {
            return Err(fail(format!("{joints} joints need {} features, the VAE has {}", 12 + 12 * joints, vae_cfg.nfeats)));
        }
        let pd: Vec<f64> = c["pelvis_delta"].as_array().map(|a| a.iter().filter_map(|x| x.as_f64()).collect()).unwrap_or_default();
        let [px, py, pz] = pd[..] else { return Err(fail("`pelvis_delta` needs three numbers".into())) };
        let fps = c["fps"].as_f64().filter(|f| f.is_finite() && *f > 0.0).ok_or_else(|| fail("`fps` is missing".into()))?;
        let st = dir.join("model.safetensors");
        let a = Artifact::open_as(&st, MODEL_FORMAT, MODEL_VERSION)?;
        let mut vae = Weights::new();
        let mut den = Weights::new();
        for (name, info) in &a.tensors {
            let t = PtTensor { shape: info.shape.clone(), data: a.read_f32(name)?, dtype: "Float" };
            if let Some(k) = name.strip_prefix("vae.") {
                vae.insert(k.to_string(), t);
            } else if let Some(k) = name.strip_prefix("den.") {
                den.insert(k.to_string(), t);
            }
        }
        for k in SINUSOID_BUFFERS {
            if !den.contains_key(k) {
                let d = den_cfg.h_dim;
                let data: Vec<f32> = (0..5000).flat_map(|p| crate::nn::sinusoid_row(p, d)).collect();
                den.insert(k.to_string(), PtTensor { shape: vec![5000, 1, d], data, dtype: "Float" });
            }
        }
        check_keys(&vae, &vae_keys(&vae_cfg), &format!("{} (vae)", st.display()))?;
        check_keys(&den, &denoiser_keys(&den_cfg), &format!("{} (denoiser)", st.display()))?;
        let normalizer = Normalizer::new(a.read_f32("norm.mean")?, a.read_f32("norm.std")?).map_err(|e| e.in_file(&st))?;
        Ok(ModelFiles { vae, denoiser: den, vae_cfg, den_cfg, normalizer, joints, pelvis_delta: [px, py, pz], fps })
    }
}

/// The newest `checkpoint_*.pt` in a DART checkpoint folder.
pub fn dart_checkpoint(dir: &Path) -> Result<std::path::PathBuf> {
    let mut found: Vec<std::path::PathBuf> = std::fs::read_dir(dir)
        .map_err(|e| MotionError::file(dir, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("checkpoint_") && n.ends_with(".pt")))
        .collect();
    found.sort();
    found.pop().ok_or_else(|| MotionError::file(dir, "no checkpoint_*.pt"))
}

impl ModelFiles {
    /// DART's released folders: the VAE and denoiser checkpoint folders (`args_read.yaml` + `checkpoint_*.pt`) and
    /// the `mean_std_h2_f8.pkl` normalisation; `pelvis_delta` is the rest pelvis of the training body.
    pub fn from_dart(vae_dir: &Path, den_dir: &Path, mean_std: &Path, pelvis_delta: [f64; 3], fps: f64) -> Result<ModelFiles> {
        let vae_cfg = crate::config::vae_config(&vae_dir.join("args_read.yaml"))?;
        let den_cfg = crate::config::denoiser_config(&den_dir.join("args_read.yaml"))?;
        if (den_cfg.latent_tokens, den_cfg.latent_width, den_cfg.history, den_cfg.nfeats)
            != (vae_cfg.latent_tokens, vae_cfg.latent_width, vae_cfg.history, vae_cfg.nfeats)
        {
            return Err(MotionError::Shape(format!(
                "{} and {} disagree on the latent or history shape",
                vae_dir.display(),
                den_dir.display()
            )));
        }
        let (vae_pt, den_pt) = (dart_checkpoint(vae_dir)?, dart_checkpoint(den_dir)?);
        let read = |p: &Path| crate::pt::state_dict(&crate::pt::read_pt(p)?).map_err(|e| e.in_file(p));
        let (vae, denoiser) = (read(&vae_pt)?, read(&den_pt)?);
        check_keys(&vae, &vae_keys(&vae_cfg), &vae_pt.display().to_string())?;
        check_keys(&denoiser, &denoiser_keys(&den_cfg), &den_pt.display().to_string())?;
        let crate::pt::Value::Tuple(ms) = crate::pt::read_pickle(mean_std)? else {
            return Err(MotionError::file(mean_std, "not a (mean, std) pair"));
        };
        let (Some(crate::pt::Value::Tensor(mean)), Some(crate::pt::Value::Tensor(std))) = (ms.first(), ms.get(1)) else {
            return Err(MotionError::file(mean_std, "not a (mean, std) pair of tensors"));
        };
        if mean.data.len() != vae_cfg.nfeats || (vae_cfg.nfeats < 12 || (vae_cfg.nfeats - 12) % 12 != 0) {
            return Err(MotionError::file(mean_std, format!("{} values for a model of {} features", mean.data.len(), vae_cfg.nfeats)));
        }
        let normalizer = Normalizer::new(mean.data.clone(), std.data.clone()).map_err(|e| e.in_file(mean_std))?;
        Ok(ModelFiles { vae, denoiser, vae_cfg, den_cfg, normalizer, joints: (vae_cfg.nfeats - 12) / 12, pelvis_delta, fps })
    }
}
