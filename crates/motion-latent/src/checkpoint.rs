//! The training checkpoint (`aha.train_checkpoint` version 1, the safetensors container): both networks' weights
//! (`vae.*`, `den.*`), their AdamW moments (`m.vae.*`, `v.vae.*`, ...), and in the metadata the stage and step
//! reached, the seed, the AdamW step counts and the loss log. A resumed run continues bit-identically.

use std::path::Path;

use gs_core::{Artifact, ArtifactMeta, ArtifactWriter};

use crate::error::{MotionError, Result};
use crate::nn::Weights;
use crate::pt::PtTensor;
use crate::train::{Adam, StepLoss};

pub const CHECKPOINT_FORMAT: &str = "aha.train_checkpoint";
pub const CHECKPOINT_VERSION: u32 = 1;

/// Where a training run is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Stage 1: the VAE (or its decoder alone).
    Vae,
    /// Stage 2: the latent denoiser.
    Denoiser,
    /// Both stages finished.
    Done,
}

impl Stage {
    /// The number the checkpoint and the loss log store (1, 2, 3).
    pub fn code(self) -> u64 {
        match self {
            Stage::Vae => 1,
            Stage::Denoiser => 2,
            Stage::Done => 3,
        }
    }

    pub fn from_code(code: u64) -> Option<Stage> {
        [Stage::Vae, Stage::Denoiser, Stage::Done].into_iter().find(|s| s.code() == code)
    }
}

impl std::fmt::Display for Stage {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.code())
    }
}

/// One logged training step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LogEntry {
    pub stage: Stage,
    pub step: usize,
    pub loss: StepLoss,
}

/// Everything a run needs to continue: weights, optimiser moments, position, log.
#[derive(Clone, Debug)]
pub struct TrainState {
    pub vae: Weights,
    pub den: Weights,
    pub vae_adam: Adam,
    pub den_adam: Adam,
    pub stage: Stage,
    /// The step within the stage.
    pub step: usize,
    pub log: Vec<LogEntry>,
}

impl TrainState {
    /// Write the state of a run seeded with `seed` to `path` (atomically).
    pub fn save(&self, path: &Path, seed: u64) -> Result<()> {
        let log: Vec<(u64, usize, f64, f64, f64)> =
            self.log.iter().map(|e| (e.stage.code(), e.step, e.loss.total, e.loss.reconstruction, e.loss.other)).collect();
        let log = serde_json::to_string(&log).map_err(|e| MotionError::file(path, format!("cannot serialise the log: {e}")))?;
        let mut meta = ArtifactMeta::new(CHECKPOINT_FORMAT, CHECKPOINT_VERSION);
        meta.set("stage", self.stage.code())
            .set("step", self.step)
            .set("seed", seed)
            .set("vae_adam_t", self.vae_adam.t)
            .set("den_adam_t", self.den_adam.t)
            .set("log", log);
        let mut w = ArtifactWriter::with_meta(meta);
        for (prefix, weights, adam) in [("vae.", &self.vae, &self.vae_adam), ("den.", &self.den, &self.den_adam)] {
            for (k, t) in weights {
                w.f32(&format!("{prefix}{k}"), &t.shape, &t.data);
                if let (Some(m), Some(v)) = (adam.m.get(k), adam.v.get(k)) {
                    w.f32(&format!("m.{prefix}{k}"), &[m.len()], m).f32(&format!("v.{prefix}{k}"), &[v.len()], v);
                }
            }
        }
        Ok(w.write(path)?)
    }

    /// Read a checkpoint written by [`TrainState::save`] for a run seeded with `seed`.
    pub fn load(path: &Path, seed: u64) -> Result<TrainState> {
        let a = Artifact::open_as(path, CHECKPOINT_FORMAT, CHECKPOINT_VERSION)?;
        let get = |k: &str| a.metadata.get(k).cloned().ok_or_else(|| MotionError::file(path, format!("no `{k}` in the metadata")));
        let number = |k: &str| -> Result<u64> {
            let v = get(k)?;
            v.parse().map_err(|_| MotionError::file(path, format!("`{k}` is `{v}`, not a whole number")))
        };
        if number("seed")? != seed {
            return Err(MotionError::file(path, format!("the checkpoint was made with --seed {}, not {seed}", get("seed")?)));
        }
        let stage = Stage::from_code(number("stage")?).ok_or_else(|| MotionError::file(path, "`stage` is not 1, 2 or 3"))?;
        let raw: Vec<(u64, usize, f64, f64, f64)> =
            serde_json::from_str(&get("log")?).map_err(|e| MotionError::file(path, format!("the loss log: {e}")))?;
        let log = raw
            .into_iter()
            .map(|(code, step, total, reconstruction, other)| {
                let stage = Stage::from_code(code).ok_or_else(|| MotionError::file(path, format!("the loss log names stage {code}")))?;
                Ok(LogEntry { stage, step, loss: StepLoss { total, reconstruction, other } })
            })
            .collect::<Result<_>>()?;
        let mut s = TrainState {
            vae: Weights::new(),
            den: Weights::new(),
            vae_adam: Adam { t: number("vae_adam_t")?, ..Adam::default() },
            den_adam: Adam { t: number("den_adam_t")?, ..Adam::default() },
            stage,
            step: number("step")? as usize,
            log,
        };
        for (name, info) in &a.tensors {
            let data = a.read_f32(name)?;
            let (slot, rest) = match name.split_once('.') {
                Some(("m", r)) => (1, r),
                Some(("v", r)) => (2, r),
                _ => (0, name.as_str()),
            };
            let (is_vae, key) = match rest.split_once('.') {
                Some(("vae", k)) => (true, k),
                Some(("den", k)) => (false, k),
                _ => continue,
            };
            let (weights, adam) = if is_vae { (&mut s.vae, &mut s.vae_adam) } else { (&mut s.den, &mut s.den_adam) };
            match slot {
                0 => {
                    weights.insert(key.to_string(), PtTensor { shape: info.shape.clone(), data, dtype: "Float" });
                }
                1 => {
                    adam.m.insert(key.to_string(), data);
                }
                _ => {
                    adam.v.insert(key.to_string(), data);
                }
            }
        }
        Ok(s)
    }
}
