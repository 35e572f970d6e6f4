//! A whole training run (`aha train`): from labelled clips to a model folder, VAE stage then denoiser stage, with
//! progress events, checkpoints every few steps, `stop_after` and exact resumption ([`crate::checkpoint`]).
//!
//! The pieces a run is made of are public for tests and other programs: the model sizes ([`ModelSize`]), the
//! standing seed the rollouts start from ([`standing_seed`]), the locomotion starts that `boost_starts` samples
//! ([`locomotion_starts`]), and the stage steps of [`crate::train`].

use std::path::{Path, PathBuf};
use std::time::Instant;

use gs_core::motion::Motion;

use crate::checkpoint::{LogEntry, Stage, TrainState};
use crate::config::{denoiser_keys, random_weights, vae_keys};
use crate::diffusion::Schedule;
use crate::error::{MotionError, Result};
use crate::geometry::Layout;
use crate::labels::{locomotion_indices, root_speed};
use crate::model::{DenoiserConfig, VaeConfig, VaeDecoder, VaeEncoder};
use crate::nn::Weights;
use crate::pt::PtTensor;
use crate::store::ModelFiles;
use crate::train::{
    Adam, Dataset, DenoiserData, DenoiserStage, FootContact, RolloutTraining, StepLoss, VaeStage, VaeTraining, fit_normalizer,
    latent_scale, learning_rate, one_hot_table, primitives,
};

/// The frame rate clips are resampled to and the model runs at.
pub const MODEL_FPS: f64 = 30.0;
/// History and future frames of a primitive.
pub const HISTORY: usize = 2;
pub const FUTURE: usize = 8;
/// The joints the foot losses look at (SMPL ankles 7, 8 and feet 10, 11).
pub const FOOT_LOSS_JOINTS: [usize; 4] = [7, 8, 10, 11];
/// Guidance of the model's own rollouts in scheduled rollout training (as `aha motion` samples).
const ROLLOUT_GUIDANCE: f32 = 5.0;

/// Network sizes of a trained model.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum ModelSize {
    /// The shipped default model (VAE width 128, denoiser width 256, 4 denoiser layers, latent 64).
    Small,
    /// Tests and quick runs (widths 32, latent 16).
    Tiny,
}

impl ModelSize {
    /// The VAE and denoiser architectures for `labels` one-hot labels.
    pub fn configs(self, labels: usize) -> (VaeConfig, DenoiserConfig) {
        let (vh, vff, vl, dh, dff, dl, lw) = match self {
            ModelSize::Tiny => (32, 64, 3, 32, 64, 2, 16),
            ModelSize::Small => (128, 256, 3, 256, 512, 4, 64),
        };
        let nfeats = Layout::DART.width();
        let vae = VaeConfig {
            nfeats,
            latent_tokens: 1,
            latent_width: lw,
            h_dim: vh,
            ff_size: vff,
            num_layers: vl,
            num_heads: 4,
            history: HISTORY,
            future: FUTURE,
        };
        let den = DenoiserConfig {
            h_dim: dh,
            ff_size: dff,
            num_layers: dl,
            num_heads: 4,
            clip_dim: labels,
            history: HISTORY,
            nfeats,
            latent_tokens: 1,
            latent_width: lw,
        };
        (vae, den)
    }
}

/// How a run trains (the `aha train` options).
#[derive(Clone, Debug, PartialEq)]
pub struct TrainOptions {
    pub vae_steps: usize,
    pub denoiser_steps: usize,
    pub batch: usize,
    pub lr: f32,
    pub seed: u64,
    /// Frames between the starts of consecutive training primitives.
    pub stride: usize,
    pub size: ModelSize,
    pub checkpoint_every: usize,
    /// Continue from the output folder's checkpoint.
    pub resume: bool,
    /// Stop (with a checkpoint) after this many steps of this run.
    pub stop_after: Option<usize>,
    /// Standard deviation of the noise on the normalised history in denoiser training.
    pub history_noise: f32,
    /// Take the VAE (and its latent scale) from this model folder and train only the denoiser.
    pub vae_from: Option<PathBuf>,
    /// With `vae_from`: start the denoiser from that folder's too.
    pub denoiser_too: bool,
    /// With `vae_from`: first fine-tune the decoder alone for this many steps.
    pub decoder_steps: Option<usize>,
    /// Denoiser batches draw each label equally often.
    pub balance_labels: bool,
    /// With `balance_labels`: locomotion starts form one more group.
    pub boost_starts: bool,
    /// Scheduled rollout training: final probability, longest chain, ramp fraction.
    pub rollout_prob: f32,
    pub rollout_chain: usize,
    pub rollout_ramp: f32,
    /// Weights of MDM's foot-contact loss on the denoiser, and of the foot-contact and foot-velocity losses on the
    /// VAE's reconstruction (0 = off).
    pub foot_contact: f32,
    pub vae_foot_contact: f32,
    pub vae_foot_velocity: f32,
    /// Weight of the seam loss on the VAE's reconstruction ([`crate::train::seam_loss`]; 0 = off).
    pub vae_seam: f32,
    /// Weight of the continuation loss on the VAE's decoding of mismatched latents ([`crate::train::VaeTraining`]).
    pub vae_continuation: f32,
    /// Weight of the continuation loss on the denoiser's decoded prediction ([`crate::train::continuation_loss`];
    /// 0 = off).
    pub continuation: f32,
}

impl Default for TrainOptions {
    fn default() -> Self {
        TrainOptions {
            vae_steps: 3000,
            denoiser_steps: 3000,
            batch: 64,
            lr: 1e-3,
            seed: 0,
            stride: 4,
            size: ModelSize::Small,
            checkpoint_every: 250,
            resume: false,
            stop_after: None,
            history_noise: 0.05,
            vae_from: None,
            denoiser_too: false,
            decoder_steps: None,
            balance_labels: false,
            boost_starts: false,
            rollout_prob: 0.0,
            rollout_chain: 2,
            rollout_ramp: 0.5,
            foot_contact: 0.0,
            vae_foot_contact: 0.0,
            vae_foot_velocity: 0.0,
            vae_seam: 0.0,
            continuation: 0.0,
            vae_continuation: 0.0,
        }
    }
}

impl TrainOptions {
    /// Refuse options that cannot train, naming the option.
    pub fn validate(&self) -> Result<()> {
        let bad = |why: String| Err(MotionError::Invalid(why));
        if self.batch == 0 || self.checkpoint_every == 0 || !(self.lr.is_finite() && self.lr > 0.0) {
            return bad("--batch and --checkpoint-every must be positive and --lr a positive number".into());
        }
        for (name, v) in [
            ("--history-noise", self.history_noise),
            ("--foot-contact", self.foot_contact),
            ("--vae-foot-contact", self.vae_foot_contact),
            ("--vae-foot-velocity", self.vae_foot_velocity),
            ("--vae-seam", self.vae_seam),
            ("--continuation", self.continuation),
            ("--vae-continuation", self.vae_continuation),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(format!("{name} must be a non-negative number, not {v}"));
            }
        }
        if !((0.0..=1.0).contains(&self.rollout_prob) && (0.0..=1.0).contains(&self.rollout_ramp)) {
            return bad("--rollout-prob and --rollout-ramp must lie in [0, 1]".into());
        }
        if self.vae_from.is_none() && (self.denoiser_too || self.decoder_steps.is_some()) {
            return bad("--denoiser-too and --decoder-steps need --vae-from".into());
        }
        if self.boost_starts && !self.balance_labels {
            return bad("--boost-starts needs --balance-labels".into());
        }
        Ok(())
    }

    fn foot_loss(&self, weight: f32, velocity_weight: f32) -> Option<FootContact> {
        (weight > 0.0 || velocity_weight > 0.0).then(|| FootContact {
            weight,
            velocity_weight,
            joints: FOOT_LOSS_JOINTS.to_vec(),
            planted_speed: crate::quality::PLANTED_SPEED as f32,
            fps: MODEL_FPS as f32,
            layout: Layout::DART,
        })
    }
}

/// The clips a run trains on: each retargeted to the model's skeleton (22 joints with world `joints`, at
/// [`MODEL_FPS`]) with one label index per frame ([`crate::labels::frame_labels`]).
pub struct TrainingSet {
    pub labels: Vec<String>,
    pub clips: Vec<(Motion, Vec<usize>)>,
    /// The rest pelvis of the body the clips are retargeted to (the model's `pelvis_delta`).
    pub pelvis_delta: glam::DVec3,
    /// How many clips of the labels file were held out (recorded in the training log).
    pub heldout_clips: usize,
}

/// What a run reports while it works.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainEvent {
    /// A sentence about the data or the set-up.
    Note(String),
    /// A step finished.
    Step { stage: Stage, name: &'static str, step: usize, steps: usize, loss: StepLoss, steps_per_s: f64, eta_s: f64 },
    /// A stage finished.
    StageDone { stage: Stage },
}

/// How a run ended.
#[derive(Clone, Debug, PartialEq)]
pub enum TrainOutcome {
    /// The model folder is written.
    Finished { latent_std: f32 },
    /// `stop_after` ran out; the checkpoint continues with `resume`.
    Stopped { stage: Stage, step: usize },
}

/// The standing seed: three frames of the stillest idle stretch that a locomotion label follows within a second
/// (standing, about to set off: a neutral stance from which every label can start), else of the stillest idle
/// stretch, else of any three frames.
pub fn standing_seed(clips: &[(Motion, Vec<usize>)], labels: &[String]) -> Option<Motion> {
    let idle = labels.iter().position(|l| l == "idle");
    let moving = locomotion_indices(labels);
    let second = MODEL_FPS as usize;
    let mut best: Option<(f64, Motion)> = None;
    for (m, fl) in clips {
        let speed = root_speed(m);
        for t in 0..fl.len().saturating_sub(3) {
            let is_idle = idle.is_some_and(|i| fl[t..t + 3].iter().all(|&l| l == i));
            let ready = is_idle && fl[t + 3..(t + 3 + second).min(fl.len())].iter().any(|l| moving.contains(l));
            let rank = [ready, is_idle, true].iter().position(|&c| c).unwrap_or(2) as f64;
            let score = 1e3 * rank + speed[t..t + 3].iter().sum::<f64>();
            if best.as_ref().is_none_or(|(s, _)| score < *s) {
                best = Some((score, m.slice(t, 3)));
            }
        }
    }
    best.map(|(_, m)| m)
}

/// Primitives labelled walk, run or turn whose last history frame moves horizontally slower than 0.6 m/s and whose
/// last frame moves faster: the starts of locomotion, rare in the data but what a rollout from a standing seed
/// needs first.
pub fn locomotion_starts(ds: &Dataset, labels: &[String], layout: Layout, fps: f64) -> Vec<usize> {
    let moving = locomotion_indices(labels);
    let w = ds.nfeats;
    let speed = |i: usize, frame: usize| {
        let row = &ds.features[(i * ds.frames + frame) * w..(i * ds.frames + frame + 1) * w];
        let d = &row[layout.transl_delta()];
        (d[0] as f64).hypot(d[1] as f64) * fps
    };
    (0..ds.len())
        .filter(|&i| {
            let (from, to) = (speed(i, 1), speed(i, ds.frames - 1));
            moving.contains(&ds.labels[i]) && from < 0.6 && to > from + 0.1
        })
        .collect()
}

/// A run in progress: its options, its state and where it writes.
struct Run<'a> {
    opts: &'a TrainOptions,
    state: TrainState,
    checkpoint: PathBuf,
    /// Steps this run may still take (`stop_after`).
    budget: usize,
    report: &'a mut dyn FnMut(TrainEvent),
}

impl Run<'_> {
    /// Run the steps of the current stage from `state.step` to `steps`, with progress, log and checkpoints; `false`
    /// when the step budget of this run ran out first.
    fn stage(&mut self, name: &'static str, steps: usize, mut step: impl FnMut(&mut TrainState, f32) -> Result<StepLoss>) -> Result<bool> {
        let (started, first) = (Instant::now(), self.state.step);
        while self.state.step < steps {
            if self.budget == 0 {
                return Ok(false);
            }
            self.budget -= 1;
            let k = self.state.step;
            let loss = step(&mut self.state, learning_rate(self.opts.lr, k, steps))?;
            let rate = (k + 1 - first) as f64 / started.elapsed().as_secs_f64().max(1e-9);
            let eta_s = (steps - k - 1) as f64 / rate.max(1e-9);
            (self.report)(TrainEvent::Step { stage: self.state.stage, name, step: k, steps, loss, steps_per_s: rate, eta_s });
            self.state.log.push(LogEntry { stage: self.state.stage, step: k, loss });
            self.state.step += 1;
            if self.state.step.is_multiple_of(self.opts.checkpoint_every) || self.state.step == steps {
                self.state.save(&self.checkpoint, self.opts.seed)?;
            }
        }
        (self.report)(TrainEvent::StageDone { stage: self.state.stage });
        Ok(true)
    }

    fn stop(&self) -> Result<TrainOutcome> {
        self.state.save(&self.checkpoint, self.opts.seed)?;
        Ok(TrainOutcome::Stopped { stage: self.state.stage, step: self.state.step })
    }
}

/// Train a model on `set` into the folder `out` (model.safetensors, config.json, labels.json, seed.npz,
/// train_log.json; the checkpoint `checkpoint.safetensors` beside them).
pub fn train(set: &TrainingSet, opts: &TrainOptions, out: &Path, report: &mut dyn FnMut(TrainEvent)) -> Result<TrainOutcome> {
    opts.validate()?;
    let labels = &set.labels;
    let layout = Layout::DART;
    let ds: Dataset = primitives(&set.clips, layout, set.pelvis_delta, HISTORY, FUTURE, opts.stride)?;
    if ds.len() < opts.batch {
        return Err(MotionError::Data(format!("only {} training primitives; need at least one batch ({})", ds.len(), opts.batch)));
    }
    let mut per_label = vec![0usize; labels.len()];
    for &l in &ds.labels {
        per_label[l] += 1;
    }
    report(TrainEvent::Note(format!(
        "{} primitives ({})",
        ds.len(),
        labels.iter().zip(&per_label).map(|(l, n)| format!("{l} {n}")).collect::<Vec<_>>().join(", ")
    )));
    let norm = fit_normalizer(&ds)?;
    let (vae_cfg, den_cfg) = opts.size.configs(labels.len());
    std::fs::create_dir_all(out).map_err(|e| MotionError::file(out, e))?;
    let checkpoint = out.join("checkpoint.safetensors");
    let state = if opts.resume && checkpoint.exists() {
        let s = TrainState::load(&checkpoint, opts.seed)?;
        report(TrainEvent::Note(format!("resuming from {} (stage {}, step {})", checkpoint.display(), s.stage, s.step)));
        s
    } else {
        initial_state(opts, vae_cfg, den_cfg, &norm, labels, report)?
    };
    let mut run = Run { opts, state, checkpoint, budget: opts.stop_after.unwrap_or(usize::MAX), report };
    if run.state.stage == Stage::Vae {
        let (name, steps) = match opts.decoder_steps {
            Some(n) => ("decoder", n),
            None => ("VAE", opts.vae_steps),
        };
        let how = VaeTraining {
            decoder_only: opts.decoder_steps.is_some(),
            foot_contact: opts.foot_loss(opts.vae_foot_contact, opts.vae_foot_velocity),
            seam: opts.vae_seam,
            continuation: opts.vae_continuation,
        };
        let stage = VaeStage { cfg: vae_cfg, ds: &ds, norm: &norm, layout, seed: opts.seed, batch: opts.batch, how };
        if !run.stage(name, steps, |s, lr| stage.step(&mut s.vae, &mut s.vae_adam, s.step, lr))? {
            return run.stop();
        }
        run.state.stage = Stage::Denoiser;
        run.state.step = 0;
    }
    // The latent scale is measured on the training latents (deterministic, so a resumed run gets the same value);
    // a reused VAE keeps its own.
    let (measured, mus) = latent_scale(&run.state.vae, vae_cfg, &ds, &norm)?;
    let latent_std = match &opts.vae_from {
        Some(_) => run.state.vae.get("latent_std").and_then(|t| t.data.first().copied()).unwrap_or(measured),
        None => measured,
    };
    run.state.vae.insert("latent_std".into(), PtTensor { shape: vec![], data: vec![latent_std], dtype: "Float" });
    let latents: Vec<Vec<f32>> = mus.iter().map(|m| m.iter().map(|v| v / latent_std).collect()).collect();
    let table = one_hot_table(labels);
    let embeddings: Vec<Vec<f32>> = labels.iter().map(|l| table.prompts[l].clone()).collect();
    let by_label = opts.balance_labels.then(|| {
        let mut g = vec![Vec::new(); labels.len()];
        for (i, &l) in ds.labels.iter().enumerate() {
            g[l].push(i);
        }
        if opts.boost_starts {
            let starts = locomotion_starts(&ds, labels, layout, MODEL_FPS);
            (run.report)(TrainEvent::Note(format!(
                "{} locomotion primitives set off (history slower than 0.6 m/s, speeding up)",
                starts.len()
            )));
            g.push(starts);
        }
        g
    });
    let decoder = VaeDecoder::load(&run.state.vae, vae_cfg)?;
    let encoder = VaeEncoder::load(&run.state.vae, vae_cfg)?;
    let rollout = (opts.rollout_prob > 0.0).then_some(RolloutTraining {
        decoder: &decoder,
        encoder: &encoder,
        latent_std,
        layout,
        guidance: ROLLOUT_GUIDANCE,
        max_chain: opts.rollout_chain,
        probability: opts.rollout_prob,
        ramp: opts.rollout_ramp,
    });
    let data = DenoiserData {
        ds: &ds,
        norm: &norm,
        latents: &latents,
        label_embeddings: &embeddings,
        history_noise: opts.history_noise,
        by_label,
        rollout,
        foot_contact: opts.foot_loss(opts.foot_contact, 0.0),
        continuation: opts.continuation,
        layout,
    };
    if run.state.stage == Stage::Denoiser {
        let vae = run.state.vae.clone();
        let schedule = Schedule::cosine(10);
        let steps = opts.denoiser_steps;
        let stage =
            DenoiserStage { cfg: den_cfg, vae: &vae, vae_cfg, data, schedule: &schedule, seed: opts.seed, steps, batch: opts.batch };
        if !run.stage("denoiser", steps, |s, lr| stage.step(&mut s.den, &mut s.den_adam, s.step, lr))? {
            return run.stop();
        }
        run.state.stage = Stage::Done;
        run.state.save(&run.checkpoint, opts.seed)?;
    }
    let files = ModelFiles {
        vae: run.state.vae.clone(),
        denoiser: run.state.den.clone(),
        vae_cfg,
        den_cfg,
        normalizer: norm.clone(),
        joints: layout.joints,
        pelvis_delta: set.pelvis_delta.to_array(),
        fps: MODEL_FPS,
    };
    files.write(out)?;
    table.write(&out.join("labels.json"))?;
    if let Some(seed) = standing_seed(&set.clips, labels) {
        let p = out.join("seed.npz");
        gs_core::write_atomically(&p, |w| seed.write(w))?;
    }
    write_log(&run.state, set, &ds, &per_label, opts, latent_std, &out.join("train_log.json"))?;
    Ok(TrainOutcome::Finished { latent_std })
}

/// A fresh run's state: random networks, or the VAE (and maybe the denoiser) of `opts.vae_from`. A denoiser taken
/// from a model with fewer labels is widened to `labels` ([`widen_text`]).
fn initial_state(
    opts: &TrainOptions,
    vae_cfg: VaeConfig,
    den_cfg: DenoiserConfig,
    norm: &crate::rollout::Normalizer,
    labels: &[String],
    report: &mut dyn FnMut(TrainEvent),
) -> Result<TrainState> {
    let den = random_weights(&denoiser_keys(&den_cfg), opts.seed ^ 2);
    let fresh =
        |vae, den, stage| TrainState { vae, den, vae_adam: Adam::default(), den_adam: Adam::default(), stage, step: 0, log: Vec::new() };
    match &opts.vae_from {
        Some(dir) => {
            let from = ModelFiles::read(dir)?;
            if from.vae_cfg != vae_cfg || from.normalizer != *norm {
                return Err(MotionError::file(dir, "its VAE or normalisation differs from this run's (other --size, clips or labels?)"));
            }
            report(TrainEvent::Note(format!(
                "using the VAE{} of {}",
                if opts.denoiser_too { " and the denoiser" } else { "" },
                dir.display()
            )));
            let mut from_den = from.denoiser;
            if opts.denoiser_too && from.den_cfg != den_cfg {
                let only_labels = DenoiserConfig { clip_dim: den_cfg.clip_dim, ..from.den_cfg } == den_cfg;
                if !only_labels || from.den_cfg.clip_dim > den_cfg.clip_dim {
                    return Err(MotionError::file(dir, "its denoiser differs in size from this run's"));
                }
                let old = crate::prompts::PromptTable::read(&dir.join("labels.json"))?;
                let widened = widen_text(&mut from_den, &old, labels, den_cfg.h_dim).map_err(|why| MotionError::file(dir, why))?;
                report(TrainEvent::Note(format!(
                    "widened its denoiser's text input from {} to {} labels: {widened}",
                    old.dim,
                    labels.len()
                )));
            }
            let den = if opts.denoiser_too { from_den } else { den };
            Ok(fresh(from.vae, den, if opts.decoder_steps.is_some() { Stage::Vae } else { Stage::Denoiser }))
        }
        None => {
            let mut vae = random_weights(&vae_keys(&vae_cfg), opts.seed ^ 1);
            vae.insert("latent_std".into(), PtTensor { shape: vec![], data: vec![1.0], dtype: "Float" });
            Ok(fresh(vae, den, Stage::Vae))
        }
    }
}

/// Widen the denoiser's one-hot label input (`embed_text.weight`, `[h, old]`) to `labels`: a label the old table
/// has keeps its column; a [`crate::labels::SIT_SPLIT`] label starts as a copy of the `sit-stand` column it is
/// split from; any other new label starts at zero (the unconditional input). Returns what was done, in words.
pub fn widen_text(
    den: &mut Weights,
    old: &crate::prompts::PromptTable,
    labels: &[String],
    h: usize,
) -> std::result::Result<String, String> {
    let w = den.get("embed_text.weight").ok_or("no embed_text.weight")?;
    if w.shape != [h, old.dim] {
        return Err(format!("embed_text.weight is {:?}, not [{h}, {}]", w.shape, old.dim));
    }
    // The old column of each old label (its one-hot position).
    let column = |label: &str| old.prompts.get(label).and_then(|e| e.iter().position(|&v| v == 1.0));
    let mut data = vec![0.0f32; h * labels.len()];
    let mut said = Vec::new();
    for (j, l) in labels.iter().enumerate() {
        let src = column(l).map(|c| (c, None)).or_else(|| {
            crate::labels::SIT_SPLIT
                .contains(&l.as_str())
                .then(|| column(crate::labels::SIT_PARENT).map(|c| (c, Some(crate::labels::SIT_PARENT))))
                .flatten()
        });
        match src {
            Some((c, parent)) => {
                for r in 0..h {
                    data[r * labels.len() + j] = w.data[r * old.dim + c];
                }
                if let Some(p) = parent {
                    said.push(format!("`{l}` from `{p}`"));
                }
            }
            None => said.push(format!("`{l}` from zero")),
        }
    }
    den.insert("embed_text.weight".into(), PtTensor { shape: vec![h, labels.len()], data, dtype: "Float" });
    Ok(said.join(", "))
}

/// `train_log.json`: the data, the options, the final losses (mean of the last 50 steps per stage) and every step.
fn write_log(
    state: &TrainState,
    set: &TrainingSet,
    ds: &Dataset,
    per_label: &[usize],
    opts: &TrainOptions,
    latent_std: f32,
    path: &Path,
) -> Result<()> {
    let mut last = serde_json::Map::new();
    for (name, stage) in [("denoiser", Stage::Denoiser), ("vae", Stage::Vae)] {
        let tail: Vec<f64> = state.log.iter().filter(|e| e.stage == stage).rev().take(50).map(|e| e.loss.total).collect();
        if !tail.is_empty() {
            last.insert(name.into(), serde_json::json!(tail.iter().sum::<f64>() / tail.len() as f64));
        }
    }
    let log = serde_json::json!({
        "labels": set.labels, "primitives": ds.len(), "primitives_per_label": per_label, "train_clips": set.clips.len(),
        "heldout_clips": set.heldout_clips, "vae_steps": opts.vae_steps, "denoiser_steps": opts.denoiser_steps, "batch": opts.batch,
        "lr": opts.lr, "seed": opts.seed, "latent_std": latent_std, "final_loss_mean_of_last_50": last,
        "losses": state.log.iter().map(|e| [e.stage.code() as f64, e.step as f64, e.loss.total, e.loss.reconstruction, e.loss.other]).collect::<Vec<_>>(),
    });
    let text = serde_json::to_string(&log).map_err(|e| MotionError::file(path, format!("cannot serialise the log: {e}")))?;
    Ok(gs_core::write_text_atomically(path, &text)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn options_that_cannot_train_are_refused_by_name() {
        assert!(TrainOptions::default().validate().is_ok());
        let e = TrainOptions { batch: 0, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("--batch"), "{e}");
        let e = TrainOptions { foot_contact: f32::NAN, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("--foot-contact"), "{e}");
        let e = TrainOptions { rollout_prob: 1.5, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("--rollout-prob"), "{e}");
        let e = TrainOptions { denoiser_too: true, ..Default::default() }.validate().unwrap_err().to_string();
        assert!(e.contains("--vae-from"), "{e}");
    }

    #[test]
    fn a_stopped_and_resumed_run_ends_as_an_uninterrupted_one() {
        let labels: Vec<String> = ["walk", "idle"].iter().map(|s| s.to_string()).collect();
        let clips = (0..3)
            .map(|k| {
                let m = crate::train::tests::toy_clip(60 + 12 * k);
                let fl = vec![k % 2; m.frame_count()];
                (m, fl)
            })
            .collect();
        let set = TrainingSet { labels, clips, pelvis_delta: glam::DVec3::new(0.0, -0.2, 0.0), heldout_clips: 0 };
        let opts = TrainOptions {
            vae_steps: 6,
            denoiser_steps: 6,
            batch: 8,
            size: ModelSize::Tiny,
            checkpoint_every: 2,
            rollout_prob: 0.5,
            rollout_ramp: 0.5,
            balance_labels: true,
            boost_starts: true,
            ..TrainOptions::default()
        };
        let root = std::env::temp_dir().join(format!("aha-trainer-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let mut events = Vec::new();
        let whole = root.join("whole");
        let done = train(&set, &opts, &whole, &mut |e| events.push(e)).unwrap();
        assert!(matches!(done, TrainOutcome::Finished { .. }), "{done:?}");
        let steps = events.iter().filter(|e| matches!(e, TrainEvent::Step { .. })).count();
        assert_eq!(steps, 12);
        let parts = root.join("parts");
        let stopped = train(&set, &TrainOptions { stop_after: Some(9), ..opts.clone() }, &parts, &mut |_| {}).unwrap();
        assert_eq!(stopped, TrainOutcome::Stopped { stage: Stage::Denoiser, step: 3 });
        assert!(!parts.join("model.safetensors").exists());
        let resumed = train(&set, &TrainOptions { resume: true, ..opts.clone() }, &parts, &mut |_| {}).unwrap();
        assert!(matches!(resumed, TrainOutcome::Finished { .. }));
        let tensors = |dir: &Path| {
            let a = gs_core::Artifact::open(&dir.join("model.safetensors")).unwrap();
            a.order.iter().map(|n| (n.clone(), a.read_f32(n).unwrap())).collect::<Vec<_>>()
        };
        assert!(tensors(&whole) == tensors(&parts), "the resumed run differs");
        for f in ["config.json", "labels.json", "seed.npz", "train_log.json"] {
            assert!(whole.join(f).is_file(), "{f}");
        }
        // A checkpoint of another seed is refused by name.
        let e = train(&set, &TrainOptions { resume: true, seed: 5, ..opts }, &parts, &mut |_| {}).unwrap_err().to_string();
        assert!(e.contains("checkpoint.safetensors") && e.contains("--seed 0"), "{e}");
        let _ = std::fs::remove_dir_all(&root);
    }

    #[test]
    fn the_standing_seed_is_the_stillest_stance_before_setting_off() {
        let labels: Vec<String> = ["walk", "idle"].iter().map(|s| s.to_string()).collect();
        let frames = 60;
        // Stands (moving 1 mm/frame) for 20 frames, then walks; a second clip stands perfectly still but never
        // sets off.
        let clip = |still: bool| {
            let trans: Vec<[f64; 3]> = (0..frames)
                .map(|t| {
                    let x = if still {
                        0.0
                    } else if t < 20 {
                        0.001 * t as f64
                    } else {
                        0.02 + 0.03 * (t - 20) as f64
                    };
                    [x, 0.0, 0.9]
                })
                .collect();
            let labels = (0..frames).map(|t| if still || t < 20 { 1 } else { 0 }).collect::<Vec<usize>>();
            let m = Motion {
                fps: 30.0,
                joint_names: vec!["pelvis".into()],
                parents: None,
                poses: vec![[0.0; 3]; frames],
                trans,
                betas: vec![],
                gender: "neutral".into(),
                joints: None,
                contacts: None,
                actions: None,
                steps: None,
            };
            (m, labels)
        };
        let seed = standing_seed(&[clip(true), clip(false)], &labels).unwrap();
        assert_eq!(seed.frame_count(), 3);
        // From the clip that sets off within a second of the seed (x > 0 there), not the stiller one.
        assert!(seed.trans[0][0] > 0.0 && seed.trans[2][0] < 0.02, "{:?}", seed.trans);
    }
}
