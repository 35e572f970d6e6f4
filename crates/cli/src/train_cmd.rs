//! `aha train`: train a small DART-architecture model on BVH motion capture (the shipped CMU clips), VAE first,
//! then the latent denoiser, with checkpoints that a later `--resume` continues from.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use glam::DVec3;
use gs_core::motion::Motion;
use gs_core::{Artifact, ArtifactMeta, ArtifactWriter};
use motion_latent::config::{denoiser_keys, random_weights, vae_keys};
use motion_latent::diffusion::Schedule;
use motion_latent::geometry::Layout;
use motion_latent::model::{DenoiserConfig, VaeConfig};
use motion_latent::nn::Weights;
use motion_latent::pt::PtTensor;
use motion_latent::store::ModelFiles;
use motion_latent::train::{
    Adam, Dataset, DenoiserData, RolloutTraining, VaeTraining, denoiser_step, fit_normalizer, latent_scale, learning_rate, one_hot_table,
    primitives, vae_step,
};

#[derive(clap::Args)]
pub struct TrainArgs {
    /// Folder of the BVH clips the labels file names
    #[arg(long, value_name = "DIR")]
    pub clips: PathBuf,
    /// Labels file (aha.motion_labels JSON), e.g. data/motion/cmu_labels.json
    #[arg(long, value_name = "FILE")]
    pub labels: PathBuf,
    /// Output model folder (model.safetensors, config.json, labels.json, seed.npz, train_log.json)
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    #[arg(long, default_value_t = 3000)]
    pub vae_steps: usize,
    #[arg(long, default_value_t = 3000)]
    pub denoiser_steps: usize,
    #[arg(long, default_value_t = 64)]
    pub batch: usize,
    #[arg(long, default_value_t = 1e-3)]
    pub lr: f32,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Frames between the starts of consecutive training primitives
    #[arg(long, default_value_t = 4)]
    pub stride: usize,
    /// Use only the first N clips of the training split (quick runs, tests)
    #[arg(long)]
    pub max_clips: Option<usize>,
    /// Network size: `small` (the shipped model) or `tiny` (tests)
    #[arg(long, default_value = "small", value_parser = ["small", "tiny"])]
    pub size: String,
    /// Save a checkpoint every N steps (to OUT/checkpoint.safetensors)
    #[arg(long, default_value_t = 250)]
    pub checkpoint_every: usize,
    /// Continue from OUT/checkpoint.safetensors
    #[arg(long)]
    pub resume: bool,
    /// Stop (with a checkpoint) after this many steps of this run; continue later with --resume
    #[arg(long)]
    pub stop_after: Option<usize>,
    /// Standard deviation of the noise added to the normalised history in denoiser training (against drift)
    #[arg(long, default_value_t = 0.05)]
    pub history_noise: f32,
    /// Take the VAE (and its latent scale) from this model folder and train only the denoiser
    #[arg(long, value_name = "DIR", conflicts_with = "resume")]
    pub vae_from: Option<PathBuf>,
    /// With --vae-from: also start the denoiser from that folder's (fine-tuning)
    #[arg(long, requires = "vae_from")]
    pub denoiser_too: bool,
    /// With --vae-from: first fine-tune the VAE's decoder alone for this many steps (the encoder, and so the latent
    /// space a trained denoiser works in, stay as they are), with --foot-contact on the reconstruction too
    #[arg(long, requires = "vae_from")]
    pub decoder_steps: Option<usize>,
    /// Denoiser batches draw each label equally often
    #[arg(long)]
    pub balance_labels: bool,
    /// With --balance-labels: locomotion primitives (walk, run, turn) whose history moves slower than 0.6 m/s and
    /// that speed up (setting off) form one more group of their own, drawn as often as a label
    #[arg(long, requires = "balance_labels")]
    pub boost_starts: bool,
    /// Scheduled rollout training: the final probability that a denoiser sample's history is the model's own
    /// rollout instead of the real one (0 = off)
    #[arg(long, default_value_t = 0.0)]
    pub rollout_prob: f32,
    /// The longest chain of predicted primitives before a trained one
    #[arg(long, default_value_t = 2)]
    pub rollout_chain: usize,
    /// Weight of the foot-contact loss on the denoiser (MDM's: decoded feet must not move where the real ones are
    /// planted; 0 = off)
    #[arg(long, default_value_t = 0.0)]
    pub foot_contact: f32,
    /// Weight of the same foot-contact loss on the VAE's reconstruction (the VAE stage, or the decoder with
    /// --decoder-steps; 0 = off)
    #[arg(long, default_value_t = 0.0)]
    pub vae_foot_contact: f32,
    /// Weight of a foot-velocity loss on the VAE's reconstruction (MDM's velocity loss on ankles and feet, m/s:
    /// the decoded feet move as the real ones on every frame; 0 = off)
    #[arg(long, default_value_t = 0.0)]
    pub vae_foot_velocity: f32,
    /// The fraction of the denoiser steps over which the rollout probability rises from 0
    #[arg(long, default_value_t = 0.5)]
    pub rollout_ramp: f32,
}

const CHECKPOINT_FORMAT: &str = "aha.train_checkpoint";
/// The foot joints the quality figures look at (SMPL left and right foot).
const FEET: [usize; 2] = [10, 11];
/// The labels that move the body across the floor.
const LOCOMOTION: [&str; 3] = ["walk", "run", "turn"];

/// The indices of the locomotion labels among `labels`.
fn locomotion_indices(labels: &[String]) -> Vec<usize> {
    LOCOMOTION.iter().filter_map(|l| labels.iter().position(|x| x == l)).collect()
}
/// The frame rate clips are resampled to and the model runs at.
const MODEL_FPS: f64 = 30.0;

struct ClipSpec {
    file: String,
    label: String,
    fps: f64,
    drop_first_frame: bool,
    segments: Vec<(f64, f64, String)>,
    heldout: bool,
}

fn read_labels(path: &Path) -> Result<(Vec<String>, Vec<ClipSpec>)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("{}", path.display()))?;
    let v: serde_json::Value = serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    if v["format"] != "aha.motion_labels" || v["format_version"].as_u64() != Some(1) {
        bail!("{}: not an aha.motion_labels version 1 file", path.display());
    }
    let labels: Vec<String> =
        v["labels"].as_array().map(|a| a.iter().filter_map(|x| x.as_str().map(String::from)).collect()).unwrap_or_default();
    if labels.is_empty() {
        bail!("{}: `labels` is empty", path.display());
    }
    let mut clips = Vec::new();
    for (i, c) in v["clips"].as_array().map(Vec::as_slice).unwrap_or_default().iter().enumerate() {
        let bad = |what: &str| anyhow::anyhow!("{}: clip {i}: {what}", path.display());
        let label = c["label"].as_str().ok_or_else(|| bad("no `label`"))?.to_string();
        if !labels.contains(&label) {
            bail!("{}: clip {i}: label `{label}` is not one of {labels:?}", path.display());
        }
        let mut segments = Vec::new();
        for s in c["segments"].as_array().map(Vec::as_slice).unwrap_or_default() {
            let (a, b) = (
                s["start_s"].as_f64().ok_or_else(|| bad("segment without start_s"))?,
                s["end_s"].as_f64().ok_or_else(|| bad("segment without end_s"))?,
            );
            let l = s["label"].as_str().ok_or_else(|| bad("segment without label"))?.to_string();
            if !labels.contains(&l) {
                bail!("{}: clip {i}: segment label `{l}` is not one of {labels:?}", path.display());
            }
            segments.push((a, b, l));
        }
        clips.push(ClipSpec {
            file: c["file"].as_str().ok_or_else(|| bad("no `file`"))?.to_string(),
            label,
            fps: c["fps"].as_f64().filter(|f| *f > 0.0).ok_or_else(|| bad("no positive `fps`"))?,
            drop_first_frame: c["drop_first_frame"].as_bool().unwrap_or(false),
            segments,
            heldout: c["split"].as_str() == Some("heldout"),
        });
    }
    Ok((labels, clips))
}

/// Horizontal root speed per frame (m/s), central differences.
fn root_speed(m: &Motion) -> Vec<f64> {
    let n = m.frame_count();
    (0..n)
        .map(|t| {
            let (a, b) = (t.saturating_sub(1), (t + 1).min(n - 1));
            let d = DVec3::from(m.trans[b]) - DVec3::from(m.trans[a]);
            d.truncate().length() * m.fps / (b - a).max(1) as f64
        })
        .collect()
}

/// Per-frame label indices: the clip label, its segments (idle ones only where the root really stands still), and
/// — in locomotion clips — idle where the root stands still for half a second or more (or until the clip ends),
/// together with the slowing-down that leads into it. A stop thus teaches `idle` (come to rest), and the slow
/// frames of a locomotion label are only ever starts, so from a standing history `walk` means "set off".
fn frame_labels(m: &Motion, spec: &ClipSpec, labels: &[String]) -> Vec<usize> {
    let index = |l: &str| labels.iter().position(|x| x == l).unwrap_or(0);
    let n = m.frame_count();
    let mut out = vec![index(&spec.label); n];
    let speed = root_speed(m);
    let still = 0.15;
    for (a, b, l) in &spec.segments {
        let (s, e) = (((a * m.fps).round() as usize).min(n), ((b * m.fps).round() as usize).min(n));
        if s < e && (l != "idle" || speed[s..e].iter().all(|v| *v < still)) {
            out[s..e].fill(index(l));
        }
    }
    let moving = locomotion_indices(labels);
    let relabel = LOCOMOTION.contains(&spec.label.as_str()) || spec.segments.iter().any(|(_, _, l)| LOCOMOTION.contains(&l.as_str()));
    if relabel && labels.iter().any(|l| l == "idle") {
        let idle = index("idle");
        let mut t = 0;
        while t < n {
            if speed[t] < still {
                let s = t;
                while t < n && speed[t] < still {
                    t += 1;
                }
                if ((t - s) as f64 >= 0.5 * m.fps || t == n) && moving.contains(&out[s]) {
                    // Back over the slowing-down: below walking pace and getting slower.
                    let mut b = s;
                    while b > 0 && speed[b - 1] < 0.6 && speed[b - 1] >= speed[b] && moving.contains(&out[b - 1]) {
                        b -= 1;
                    }
                    out[b..t].fill(idle);
                }
            } else {
                t += 1;
            }
        }
    }
    out
}

fn sizes(size: &str, labels: usize) -> (VaeConfig, DenoiserConfig) {
    let (vh, vff, vl, dh, dff, dl, lw) = match size {
        "tiny" => (32, 64, 3, 32, 64, 2, 16),
        _ => (128, 256, 3, 256, 512, 4, 64),
    };
    let vae = VaeConfig {
        nfeats: 276,
        latent_tokens: 1,
        latent_width: lw,
        h_dim: vh,
        ff_size: vff,
        num_layers: vl,
        num_heads: 4,
        history: 2,
        future: 8,
    };
    let den = DenoiserConfig {
        h_dim: dh,
        ff_size: dff,
        num_layers: dl,
        num_heads: 4,
        clip_dim: labels,
        history: 2,
        nfeats: 276,
        latent_tokens: 1,
        latent_width: lw,
    };
    (vae, den)
}

struct State {
    vae: Weights,
    den: Weights,
    vae_adam: Adam,
    den_adam: Adam,
    /// 1 = VAE, 2 = denoiser, 3 = done; `step` within the stage.
    stage: u64,
    step: usize,
    log: Vec<(u64, usize, f64, f64, f64)>,
}

fn save_checkpoint(path: &Path, s: &State, seed: u64) -> Result<()> {
    let mut meta = ArtifactMeta::new(CHECKPOINT_FORMAT, 1);
    meta.set("stage", s.stage)
        .set("step", s.step)
        .set("seed", seed)
        .set("vae_adam_t", s.vae_adam.t)
        .set("den_adam_t", s.den_adam.t)
        .set("log", serde_json::to_string(&s.log)?);
    let mut w = ArtifactWriter::with_meta(meta);
    for (prefix, weights, adam) in [("vae.", &s.vae, &s.vae_adam), ("den.", &s.den, &s.den_adam)] {
        for (k, t) in weights {
            w.f32(&format!("{prefix}{k}"), &t.shape, &t.data);
            if let (Some(m), Some(v)) = (adam.m.get(k), adam.v.get(k)) {
                w.f32(&format!("m.{prefix}{k}"), &[m.len()], m).f32(&format!("v.{prefix}{k}"), &[v.len()], v);
            }
        }
    }
    w.write(path).map_err(|e| anyhow::anyhow!("{e}"))
}

fn load_checkpoint(path: &Path, seed: u64) -> Result<State> {
    let a = Artifact::open_as(path, CHECKPOINT_FORMAT, 1).map_err(|e| anyhow::anyhow!("{e}"))?;
    let get = |k: &str| a.metadata.get(k).cloned().with_context(|| format!("{}: no `{k}` in the metadata", path.display()));
    if get("seed")?.parse::<u64>().ok() != Some(seed) {
        bail!("{}: the checkpoint was made with --seed {}, not {seed}", path.display(), get("seed")?);
    }
    let mut s = State {
        vae: Weights::new(),
        den: Weights::new(),
        vae_adam: Adam { t: get("vae_adam_t")?.parse()?, ..Adam::default() },
        den_adam: Adam { t: get("den_adam_t")?.parse()?, ..Adam::default() },
        stage: get("stage")?.parse()?,
        step: get("step")?.parse()?,
        log: serde_json::from_str(&get("log")?)?,
    };
    for (name, info) in &a.tensors {
        let data = a.read_f32(name).map_err(|e| anyhow::anyhow!("{e}"))?;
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

/// Run the steps of the current stage from `s.step` to `steps`, with progress, log and checkpoints; `false` when the
/// step budget of this run ran out first.
fn run_stage(
    s: &mut State,
    name: &str,
    steps: usize,
    args: &TrainArgs,
    budget: &mut usize,
    ckpt: &Path,
    mut step: impl FnMut(&mut State, f32) -> Result<motion_latent::train::StepLoss, String>,
) -> Result<bool> {
    let (started, first) = (Instant::now(), s.step);
    while s.step < steps {
        if *budget == 0 {
            return Ok(false);
        }
        *budget -= 1;
        let l = step(s, learning_rate(args.lr, s.step, steps)).map_err(anyhow::Error::msg)?;
        progress(name, s.step, steps, &l, started, first);
        s.log.push((s.stage, s.step, l.total, l.reconstruction, l.other));
        s.step += 1;
        if s.step.is_multiple_of(args.checkpoint_every) || s.step == steps {
            save_checkpoint(ckpt, s, args.seed)?;
        }
    }
    eprintln!();
    Ok(true)
}

fn progress(stage: &str, step: usize, steps: usize, loss: &motion_latent::train::StepLoss, started: Instant, done_before: usize) {
    let rate = (step + 1 - done_before) as f64 / started.elapsed().as_secs_f64().max(1e-9);
    let eta = (steps - step - 1) as f64 / rate.max(1e-9);
    eprint!(
        "\raha: {stage} {:>5}/{steps} loss {:.4} (rec {:.4}, other {:.4})  {:.2} steps/s  ETA {:.0}:{:02.0}   ",
        step + 1,
        loss.total,
        loss.reconstruction,
        loss.other,
        rate,
        (eta / 60.0).floor(),
        eta % 60.0
    );
}

pub fn run(args: &TrainArgs) -> Result<()> {
    if args.batch == 0 || args.checkpoint_every == 0 || !(args.lr.is_finite() && args.lr > 0.0) {
        bail!("--batch and --checkpoint-every must be positive and --lr a positive number");
    }
    if !(args.history_noise.is_finite() && args.history_noise >= 0.0) {
        bail!("--history-noise must be a non-negative number, not {}", args.history_noise);
    }
    if !(args.foot_contact.is_finite() && args.foot_contact >= 0.0) {
        bail!("--foot-contact must be a non-negative number, not {}", args.foot_contact);
    }
    if !(args.vae_foot_contact.is_finite() && args.vae_foot_contact >= 0.0) {
        bail!("--vae-foot-contact must be a non-negative number, not {}", args.vae_foot_contact);
    }
    if !(args.vae_foot_velocity.is_finite() && args.vae_foot_velocity >= 0.0) {
        bail!("--vae-foot-velocity must be a non-negative number, not {}", args.vae_foot_velocity);
    }
    if !((0.0..=1.0).contains(&args.rollout_prob) && (0.0..=1.0).contains(&args.rollout_ramp)) {
        bail!("--rollout-prob and --rollout-ramp must lie in [0, 1]");
    }
    let (labels, specs) = read_labels(&args.labels)?;
    let body = gs_avatar::BodyModel::default_body();
    let layout = Layout::DART;
    let pelvis_delta = body.rest_joints[0];
    let opts = |fps| gs_avatar::retarget::RetargetOptions { source_fps: Some(fps), ..Default::default() };
    let mut train_clips = Vec::new();
    let heldout = specs.iter().filter(|s| s.heldout).count();
    let mut seed_motion: Option<(f64, Motion)> = None;
    let train_specs: Vec<&ClipSpec> = specs.iter().filter(|s| !s.heldout).take(args.max_clips.unwrap_or(usize::MAX)).collect();
    eprintln!("aha: retargeting {} training clips ({heldout} held out) onto the default body", train_specs.len());
    for spec in &train_specs {
        let path = args.clips.join(&spec.file);
        let mut bvh = gs_core::bvh::Bvh::read(&path)?;
        if spec.drop_first_frame {
            bvh.drop_frames(1);
        }
        let m = gs_avatar::retarget::retarget_cmu(&bvh, &body, &opts(spec.fps)).with_context(|| format!("{}", path.display()))?;
        let fl = frame_labels(&m, spec, &labels);
        // The standing seed: three frames of the stillest idle stretch that a locomotion label follows within a
        // second (standing, about to set off: a neutral stance from which every label can start), else of the
        // stillest idle stretch, else of any.
        let idle = labels.iter().position(|l| l == "idle");
        let moving = locomotion_indices(&labels);
        let speed = root_speed(&m);
        let second = MODEL_FPS as usize;
        for t in 0..fl.len().saturating_sub(3) {
            let is_idle = idle.is_some_and(|i| fl[t..t + 3].iter().all(|&l| l == i));
            let ready = is_idle && fl[t + 3..(t + 3 + second).min(fl.len())].iter().any(|l| moving.contains(l));
            let rank = [ready, is_idle, true].iter().position(|&c| c).unwrap_or(2) as f64;
            let score = 1e3 * rank + speed[t..t + 3].iter().sum::<f64>();
            if seed_motion.as_ref().is_none_or(|(best, _)| score < *best) {
                seed_motion = Some((score, slice_motion(&m, t, 3)));
            }
        }
        train_clips.push((m, fl));
    }
    let ds: Dataset = primitives(&train_clips, layout, pelvis_delta, 2, 8, args.stride).map_err(anyhow::Error::msg)?;
    if ds.len() < args.batch {
        bail!("only {} training primitives; need at least one batch ({})", ds.len(), args.batch);
    }
    let mut per_label = vec![0usize; labels.len()];
    for &l in &ds.labels {
        per_label[l] += 1;
    }
    eprintln!(
        "aha: {} primitives ({})",
        ds.len(),
        labels.iter().zip(&per_label).map(|(l, n)| format!("{l} {n}")).collect::<Vec<_>>().join(", ")
    );
    let norm = fit_normalizer(&ds).map_err(anyhow::Error::msg)?;
    let (vae_cfg, den_cfg) = sizes(&args.size, labels.len());
    std::fs::create_dir_all(&args.out).with_context(|| format!("{}", args.out.display()))?;
    let ckpt = args.out.join("checkpoint.safetensors");
    let mut s = if args.resume && ckpt.exists() {
        let s = load_checkpoint(&ckpt, args.seed)?;
        eprintln!("aha: resuming from {} (stage {}, step {})", ckpt.display(), s.stage, s.step);
        s
    } else {
        let den = random_weights(&denoiser_keys(&den_cfg), args.seed ^ 2);
        match &args.vae_from {
            Some(dir) => {
                let from = ModelFiles::read(dir).map_err(anyhow::Error::msg)?;
                if from.vae_cfg != vae_cfg || from.normalizer != norm {
                    bail!("{}: its VAE or normalisation differs from this run's (other --size, clips or labels?)", dir.display());
                }
                eprintln!("aha: using the VAE{} of {}", if args.denoiser_too { " and the denoiser" } else { "" }, dir.display());
                if args.denoiser_too && from.den_cfg != den_cfg {
                    bail!("{}: its denoiser differs in size from this run's", dir.display());
                }
                let den = if args.denoiser_too { from.denoiser } else { den };
                let stage = if args.decoder_steps.is_some() { 1 } else { 2 };
                State { vae: from.vae, den, vae_adam: Adam::default(), den_adam: Adam::default(), stage, step: 0, log: Vec::new() }
            }
            None => {
                let mut vae = random_weights(&vae_keys(&vae_cfg), args.seed ^ 1);
                vae.insert("latent_std".into(), PtTensor { shape: vec![], data: vec![1.0], dtype: "Float" });
                State { vae, den, vae_adam: Adam::default(), den_adam: Adam::default(), stage: 1, step: 0, log: Vec::new() }
            }
        }
    };
    let schedule = Schedule::cosine(10);
    let mut budget = args.stop_after.unwrap_or(usize::MAX);
    let stop = |s: &State| -> Result<()> {
        save_checkpoint(&ckpt, s, args.seed)?;
        eprintln!("\naha: stopped at stage {} step {}; continue with --resume", s.stage, s.step);
        Ok(())
    };
    let foot_loss = |weight: f32, velocity_weight: f32| {
        (weight > 0.0 || velocity_weight > 0.0).then(|| motion_latent::train::FootContact {
            weight,
            velocity_weight,
            joints: vec![7, 8, 10, 11],
            planted_speed: motion_latent::quality::PLANTED_SPEED as f32,
            fps: MODEL_FPS as f32,
            layout,
        })
    };
    let foot_contact = foot_loss(args.foot_contact, 0.0);
    if s.stage == 1 {
        let (name, steps) = match args.decoder_steps {
            Some(n) => ("decoder", n),
            None => ("VAE", args.vae_steps),
        };
        let how = VaeTraining {
            decoder_only: args.decoder_steps.is_some(),
            foot_contact: foot_loss(args.vae_foot_contact, args.vae_foot_velocity),
        };
        let finished = run_stage(&mut s, name, steps, args, &mut budget, &ckpt, |s, lr| {
            vae_step(&mut s.vae, &mut s.vae_adam, vae_cfg, &ds, &norm, layout, args.seed, s.step, args.batch, lr, &how)
        })?;
        if !finished {
            return stop(&s);
        }
        s.stage = 2;
        s.step = 0;
    }
    // The latent scale is measured on the training latents (deterministic, so a resumed run gets the same value);
    // a reused VAE keeps its own.
    let (measured, mus) = latent_scale(&s.vae, vae_cfg, &ds, &norm).map_err(anyhow::Error::msg)?;
    let latent_std = match &args.vae_from {
        Some(_) => s.vae.get("latent_std").and_then(|t| t.data.first().copied()).unwrap_or(measured),
        None => measured,
    };
    s.vae.insert("latent_std".into(), PtTensor { shape: vec![], data: vec![latent_std], dtype: "Float" });
    let latents: Vec<Vec<f32>> = mus.iter().map(|m| m.iter().map(|v| v / latent_std).collect()).collect();
    let table = one_hot_table(&labels);
    let embeddings: Vec<Vec<f32>> = labels.iter().map(|l| table.prompts[l].clone()).collect();
    let by_label = args.balance_labels.then(|| {
        let mut g = vec![Vec::new(); labels.len()];
        for (i, &l) in ds.labels.iter().enumerate() {
            g[l].push(i);
        }
        if args.boost_starts {
            let starts = locomotion_starts(&ds, &labels, layout, MODEL_FPS);
            eprintln!("aha: {} locomotion primitives set off (history slower than 0.6 m/s, speeding up)", starts.len());
            g.push(starts);
        }
        g
    });
    let decoder = motion_latent::model::VaeDecoder::load(&s.vae, vae_cfg).map_err(anyhow::Error::msg)?;
    let encoder = motion_latent::model::VaeEncoder::load(&s.vae, vae_cfg).map_err(anyhow::Error::msg)?;
    let rollout = (args.rollout_prob > 0.0).then_some(RolloutTraining {
        decoder: &decoder,
        encoder: &encoder,
        latent_std,
        layout,
        guidance: 5.0,
        max_chain: args.rollout_chain,
        probability: args.rollout_prob,
        ramp: args.rollout_ramp,
    });
    let data = DenoiserData {
        ds: &ds,
        norm: &norm,
        latents: &latents,
        label_embeddings: &embeddings,
        history_noise: args.history_noise,
        by_label,
        rollout,
        foot_contact,
    };
    if s.stage == 2 {
        let vae = s.vae.clone();
        let steps = args.denoiser_steps;
        let finished = run_stage(&mut s, "denoiser", steps, args, &mut budget, &ckpt, |s, lr| {
            let at = (s.step, steps);
            denoiser_step(&mut s.den, &mut s.den_adam, den_cfg, &vae, vae_cfg, &data, &schedule, args.seed, at, args.batch, lr)
        })?;
        if !finished {
            return stop(&s);
        }
        s.stage = 3;
        save_checkpoint(&ckpt, &s, args.seed)?;
    }
    // The model folder.
    let files = ModelFiles {
        vae: s.vae.clone(),
        denoiser: s.den.clone(),
        vae_cfg,
        den_cfg,
        normalizer: norm.clone(),
        joints: layout.joints,
        pelvis_delta: pelvis_delta.to_array(),
        fps: MODEL_FPS,
    };
    files.write(&args.out).map_err(anyhow::Error::msg)?;
    table.write(&args.out.join("labels.json")).map_err(anyhow::Error::msg)?;
    if let Some((_, seed)) = &seed_motion {
        let p = args.out.join("seed.npz");
        gs_core::write_atomically(&p, |w| seed.write(w)).with_context(|| format!("{}", p.display()))?;
    }
    let mut last: BTreeMap<&str, f64> = BTreeMap::new();
    for (name, stage) in [("vae", 1u64), ("denoiser", 2)] {
        let tail: Vec<f64> = s.log.iter().filter(|e| e.0 == stage).rev().take(50).map(|e| e.2).collect();
        if !tail.is_empty() {
            last.insert(name, tail.iter().sum::<f64>() / tail.len() as f64);
        }
    }
    let log = serde_json::json!({
        "labels": labels, "primitives": ds.len(), "primitives_per_label": per_label, "train_clips": train_specs.len(),
        "heldout_clips": heldout, "vae_steps": args.vae_steps, "denoiser_steps": args.denoiser_steps, "batch": args.batch,
        "lr": args.lr, "seed": args.seed, "latent_std": latent_std, "final_loss_mean_of_last_50": last,
        "losses": s.log.iter().map(|e| [e.0 as f64, e.1 as f64, e.2, e.3, e.4]).collect::<Vec<_>>(),
    });
    let p = args.out.join("train_log.json");
    gs_core::write_atomically(&p, |w| std::io::Write::write_all(w, serde_json::to_string(&log).unwrap_or_default().as_bytes()))
        .with_context(|| format!("{}", p.display()))?;
    eprintln!("aha: wrote the model to {} (latent_std {latent_std:.4})", args.out.display());
    Ok(())
}

/// Primitives labelled walk, run or turn whose last history frame moves horizontally slower than 0.6 m/s and whose
/// last frame moves faster: the starts of locomotion, rare in the data but what a rollout from a standing seed
/// needs first.
fn locomotion_starts(ds: &Dataset, labels: &[String], layout: Layout, fps: f64) -> Vec<usize> {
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

/// Frames `start..start+n` of a motion.
fn slice_motion(m: &Motion, start: usize, n: usize) -> Motion {
    let j = m.joint_count();
    Motion {
        fps: m.fps,
        joint_names: m.joint_names.clone(),
        parents: m.parents.clone(),
        poses: m.poses[start * j..(start + n) * j].to_vec(),
        trans: m.trans[start..start + n].to_vec(),
        betas: m.betas.clone(),
        gender: m.gender.clone(),
        joints: m.joints.as_ref().map(|v| v[start * j..(start + n) * j].to_vec()),
        contacts: None,
    }
}

#[derive(clap::Args)]
pub struct EvaluateArgs {
    /// Model folder (the embedded default model when absent)
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Folder of the BVH clips the labels file names
    #[arg(long, value_name = "DIR")]
    pub clips: PathBuf,
    /// Labels file whose held-out clips are the real reference
    #[arg(long, value_name = "FILE")]
    pub labels: PathBuf,
    /// Rollouts per label
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    #[arg(long, default_value_t = 5.0)]
    pub guidance: f32,
    /// Roll out without floor tracking (the raw model)
    #[arg(long)]
    pub no_floor_tracking: bool,
    /// Also write the figures as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

fn figures(m: &Motion, body: &gs_avatar::BodyModel) -> motion_latent::quality::Quality {
    let rest: Vec<f64> = FEET.iter().map(|&f| body.rest_joints[f].z).collect();
    let joints = m.joints.as_deref().unwrap_or_default();
    motion_latent::quality::quality(joints, m.joint_count(), m.fps, &FEET, &rest, 0)
}

/// Roll out every label of a model (several seeds) and compare with the held-out real clips of the same label.
pub fn evaluate(args: &EvaluateArgs) -> Result<()> {
    use motion_latent::quality::{Quality, mean};
    let (labels, specs) = read_labels(&args.labels)?;
    let body = gs_avatar::BodyModel::default_body();
    let mut real: BTreeMap<String, Vec<Quality>> = BTreeMap::new();
    let mut heldout_clips = Vec::new();
    for spec in specs.iter().filter(|s| s.heldout) {
        let path = args.clips.join(&spec.file);
        let mut bvh = gs_core::bvh::Bvh::read(&path)?;
        if spec.drop_first_frame {
            bvh.drop_frames(1);
        }
        let opts = gs_avatar::retarget::RetargetOptions { source_fps: Some(spec.fps), ..Default::default() };
        let m = gs_avatar::retarget::retarget_cmu(&bvh, &body, &opts).with_context(|| format!("{}", path.display()))?;
        let q = figures(&m, &body);
        real.entry(spec.label.clone()).or_default().push(q);
        real.entry("all".into()).or_default().push(q);
        let fl = frame_labels(&m, spec, &labels);
        heldout_clips.push((m, fl));
    }
    let default_dir;
    let dir = match &args.model {
        Some(d) => d.as_path(),
        None => {
            default_dir = crate::default_model::dir()?;
            &default_dir
        }
    };
    let files = ModelFiles::read(dir).map_err(anyhow::Error::msg)?;
    let model = files.build().map_err(anyhow::Error::msg)?;
    let table = motion_latent::prompts::PromptTable::read(&dir.join("labels.json")).map_err(anyhow::Error::msg)?;
    let seed = crate::motion_cmd::seed_frames(&dir.join("seed.npz"))?;
    let prims = ((args.seconds * model.fps).ceil() as usize).saturating_sub(2).div_ceil(8).max(1);
    let mut generated: BTreeMap<String, Vec<Quality>> = BTreeMap::new();
    for label in table.prompts.keys() {
        let e = table.embedding(label).map_err(anyhow::Error::msg)?;
        let texts = vec![e; prims];
        for s in 0..args.seeds {
            let sampler = motion_latent::rollout::Sampler::Ddim;
            let m = crate::motion_cmd::generate(&model, &texts, &seed, s, args.guidance, sampler, !args.no_floor_tracking)?;
            let q = figures(&m, &body);
            generated.entry(label.clone()).or_default().push(q);
            generated.entry("all".into()).or_default().push(q);
        }
    }
    println!(
        "| label | skating ratio gen / real | DART skate gen / real (m/s) | penetration mean gen / real (m) | max gen / real (m) | lowest joint gen / real (m) | jerk gen / real (m/s³) | speed gen / real (m/s) |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    let mut json = serde_json::Map::new();
    for label in labels.iter().map(String::as_str).chain(["all"]) {
        let g = mean(generated.get(label).map(Vec::as_slice).unwrap_or_default());
        let r = mean(real.get(label).map(Vec::as_slice).unwrap_or_default());
        let has_real = real.contains_key(label);
        let rr = |v: f64, d: usize| if has_real { format!("{v:.d$}") } else { "–".into() };
        println!(
            "| {label} | {:.3} / {} | {:.3} / {} | {:.4} / {} | {:.3} / {} | {:.3} / {} | {:.1} / {} | {:.2} / {} |",
            g.skating_ratio,
            rr(r.skating_ratio, 3),
            g.dart_skate,
            rr(r.dart_skate, 3),
            g.penetration_mean,
            rr(r.penetration_mean, 4),
            g.penetration_max,
            rr(r.penetration_max, 3),
            g.lowest_mean,
            rr(r.lowest_mean, 3),
            g.jerk,
            rr(r.jerk, 1),
            g.speed,
            rr(r.speed, 2)
        );
        let to_json = |q: &Quality| {
            serde_json::json!({"skating_ratio": q.skating_ratio, "dart_skate": q.dart_skate, "penetration_mean": q.penetration_mean,
                "penetration_max": q.penetration_max, "lowest_mean": q.lowest_mean, "jerk": q.jerk, "speed": q.speed, "frames": q.frames})
        };
        json.insert(
            label.into(),
            serde_json::json!({"generated": to_json(&g), "real": if has_real { to_json(&r) } else { serde_json::Value::Null }}),
        );
    }
    let feet = primitive_table(&files, &model, &table, &labels, &heldout_clips, args.guidance)?;
    json.insert("primitives".into(), feet);
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&serde_json::Value::Object(json))?;
        gs_core::write_atomically(p, |w| std::io::Write::write_all(w, text.as_bytes())).with_context(|| format!("{}", p.display()))?;
    }
    Ok(())
}

/// The feet of single primitives from the held-out clips' real histories, per label: the real future, the VAE's
/// reconstruction of it and one guided DDIM sample of the denoiser (seeded by the primitive's index). This separates
/// what the VAE cannot represent from what the denoiser gets wrong, without the drift of a rollout. Printed as a
/// table; returned as JSON.
fn primitive_table(
    files: &ModelFiles,
    model: &motion_latent::rollout::MotionModel,
    table: &motion_latent::prompts::PromptTable,
    labels: &[String],
    clips: &[(Motion, Vec<usize>)],
    guidance: f32,
) -> Result<serde_json::Value> {
    use motion_latent::quality::{PLANTED_SPEED, PrimitiveFeet, mean_feet, primitive_feet};
    let layout = model.layout;
    let (h, f) = (model.vae.cfg.history, model.vae.cfg.future);
    let ds = primitives(clips, layout, model.pelvis_delta, h, f, 4).map_err(anyhow::Error::msg)?;
    let encoder = motion_latent::model::VaeEncoder::load(&files.vae, files.vae_cfg).map_err(anyhow::Error::msg)?;
    let latent_std = files.vae.get("latent_std").and_then(|t| t.data.first().copied()).unwrap_or(1.0);
    let embeddings: Vec<Vec<f32>> = labels.iter().map(|l| table.embedding(l).unwrap_or_default()).collect();
    let w = layout.width();
    // Per label: the figures of the real futures, the reconstructions and the samples.
    let mut figures: BTreeMap<String, [Vec<PrimitiveFeet>; 3]> = BTreeMap::new();
    let mut rng = gs_core::linalg::SplitMix64::new(0);
    let latent = model.vae.cfg.latent_tokens * model.vae.cfg.latent_width;
    let idx: Vec<usize> = (0..ds.len()).filter(|&i| embeddings[ds.labels[i]].len() == model.denoiser.cfg.clip_dim).collect();
    for chunk in idx.chunks(64) {
        let norm: Vec<Vec<f32>> = chunk
            .iter()
            .map(|&i| {
                let x: Vec<f64> = ds.features[i * (h + f) * w..(i + 1) * (h + f) * w].iter().map(|&v| v as f64).collect();
                model.normalizer.normalize(&x)
            })
            .collect();
        let pairs: Vec<(&[f32], &[f32])> = norm.iter().map(|x| x.split_at(h * w)).collect();
        let mus: Vec<Vec<f32>> =
            encoder.encode_many(&pairs).into_iter().map(|(mu, _)| mu.iter().map(|v| v / latent_std).collect()).collect();
        let noises: Vec<Vec<f32>> = chunk.iter().map(|_| motion_latent::diffusion::normal(&mut rng, latent)).collect();
        let conds: Vec<motion_latent::diffusion::Condition> = chunk
            .iter()
            .zip(&pairs)
            .map(|(&i, (hist, _))| motion_latent::diffusion::Condition { history: hist, text: &embeddings[ds.labels[i]], guidance })
            .collect();
        let sampled = motion_latent::diffusion::ddim_many(&model.denoiser, &model.schedule, &noises, &conds);
        let decode = |zs: &[Vec<f32>]| {
            let inputs: Vec<(&[f32], &[f32])> = zs.iter().zip(&pairs).map(|(z, (hist, _))| (&z[..], *hist)).collect();
            model.vae.decode_many(&inputs)
        };
        let (recs, samples) = (decode(&mus), decode(&sampled));
        for (k, &i) in chunk.iter().enumerate() {
            let real: Vec<f64> = ds.features[(i * (h + f) + h) * w..(i + 1) * (h + f) * w].iter().map(|&v| v as f64).collect();
            let figs = [
                primitive_feet(&real, layout, &FEET, model.fps),
                primitive_feet(&model.normalizer.denormalize(&recs[k]), layout, &FEET, model.fps),
                primitive_feet(&model.normalizer.denormalize(&samples[k]), layout, &FEET, model.fps),
            ];
            for label in [labels[ds.labels[i]].as_str(), "all"] {
                let e = figures.entry(label.into()).or_default();
                for (list, fig) in e.iter_mut().zip(figs) {
                    list.push(fig);
                }
            }
        }
    }
    println!();
    println!(
        "One primitive from the held-out clips' real histories (feet {}, {}; planted = slower than {PLANTED_SPEED} m/s):",
        FEET[0], FEET[1]
    );
    println!();
    println!(
        "| label | primitives | feet planted real / VAE / denoiser | foot speed real / VAE / denoiser (m/s) | pelvis speed real / VAE / denoiser (m/s) |"
    );
    println!("|---|---|---|---|---|");
    let mut json = serde_json::Map::new();
    for label in labels.iter().map(String::as_str).chain(["all"]) {
        let Some(lists) = figures.get(label) else { continue };
        let n = lists[0].len();
        let [r, v, d] = [mean_feet(&lists[0]), mean_feet(&lists[1]), mean_feet(&lists[2])];
        println!(
            "| {label} | {n} | {:.3} / {:.3} / {:.3} | {:.2} / {:.2} / {:.2} | {:.2} / {:.2} / {:.2} |",
            r.planted, v.planted, d.planted, r.foot_speed, v.foot_speed, d.foot_speed, r.pelvis_speed, v.pelvis_speed, d.pelvis_speed
        );
        let j = |p: &PrimitiveFeet| serde_json::json!({"planted": p.planted, "foot_speed": p.foot_speed, "pelvis_speed": p.pelvis_speed});
        json.insert(label.into(), serde_json::json!({"primitives": n, "real": j(&r), "vae": j(&v), "denoiser": j(&d)}));
    }
    Ok(serde_json::Value::Object(json))
}
