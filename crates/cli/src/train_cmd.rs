//! `aha train` and `aha evaluate-model`: the command lines of `motion_latent::trainer` and
//! `motion_latent::evaluate`. Clips named by the labels file are read and retargeted onto the default body here
//! (BVH reading and retargeting are other crates' library calls); progress and tables are printed.

use std::path::{Path, PathBuf};

use anyhow::Result;
use gs_core::motion::Motion;
use motion_latent::evaluate::{EvaluationOptions, FEET, ReferenceClip, evaluate_model};
use motion_latent::labels::{ClipSpec, LabelsFile, frame_labels};
use motion_latent::trainer::{ModelSize, TrainEvent, TrainOptions, TrainOutcome, TrainingSet, train};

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
    #[arg(long, value_enum, default_value_t = ModelSize::Small)]
    pub size: ModelSize,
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
    /// Weight of the seam loss on the VAE's reconstruction: the first future frame's joints and transl, and the
    /// joints' first step, against the real ones, in metres (what makes a rollout's primitives join without a jump)
    #[arg(long, default_value_t = 0.0)]
    pub vae_seam: f32,
    /// Weight of the continuation loss on the denoiser's decoded prediction: the first future frame's joints against
    /// the history's last frame carried on at its last velocity, in metres; it holds for the model's own rollout
    /// histories too, where the real target future does not join them (0 = off)
    #[arg(long, default_value_t = 0.0)]
    pub continuation: f32,
    /// Weight of the same continuation loss on the VAE's decoding of each history with another sample's latent
    /// (whatever the latent, the first decoded frame carries the history on; 0 = off)
    #[arg(long, default_value_t = 0.0)]
    pub vae_continuation: f32,
    /// The fraction of the denoiser steps over which the rollout probability rises from 0
    #[arg(long, default_value_t = 0.5)]
    pub rollout_ramp: f32,
}

impl TrainArgs {
    fn options(&self) -> TrainOptions {
        TrainOptions {
            vae_steps: self.vae_steps,
            denoiser_steps: self.denoiser_steps,
            batch: self.batch,
            lr: self.lr,
            seed: self.seed,
            stride: self.stride,
            size: self.size,
            checkpoint_every: self.checkpoint_every,
            resume: self.resume,
            stop_after: self.stop_after,
            history_noise: self.history_noise,
            vae_from: self.vae_from.clone(),
            denoiser_too: self.denoiser_too,
            decoder_steps: self.decoder_steps,
            balance_labels: self.balance_labels,
            boost_starts: self.boost_starts,
            rollout_prob: self.rollout_prob,
            rollout_chain: self.rollout_chain,
            rollout_ramp: self.rollout_ramp,
            foot_contact: self.foot_contact,
            vae_foot_contact: self.vae_foot_contact,
            vae_foot_velocity: self.vae_foot_velocity,
            vae_seam: self.vae_seam,
            continuation: self.continuation,
            vae_continuation: self.vae_continuation,
        }
    }
}

/// Read and retarget the clips of `specs` from the folder `dir` onto `body`, with their frame labels.
fn retargeted(dir: &Path, specs: &[&ClipSpec], labels: &[String], body: &gs_avatar::BodyModel) -> Result<Vec<(Motion, Vec<usize>)>> {
    specs
        .iter()
        .map(|spec| {
            let opts = gs_avatar::retarget::RetargetOptions { source_fps: Some(spec.fps), ..Default::default() };
            let (_, m) = gs_avatar::retarget::retarget_cmu_file(&dir.join(&spec.file), spec.drop_first_frame, body, &opts)?;
            let fl = frame_labels(&m, spec, labels);
            Ok((m, fl))
        })
        .collect()
}

/// The progress line of a training step and the notes of a run.
fn print_event(e: TrainEvent) {
    match e {
        TrainEvent::Note(n) => eprintln!("aha: {n}"),
        TrainEvent::Step { name, step, steps, loss, steps_per_s, eta_s, .. } => eprint!(
            "\raha: {name} {:>5}/{steps} loss {:.4} (rec {:.4}, other {:.4})  {:.2} steps/s  ETA {:.0}:{:02.0}   ",
            step + 1,
            loss.total,
            loss.reconstruction,
            loss.other,
            steps_per_s,
            (eta_s / 60.0).floor(),
            eta_s % 60.0
        ),
        TrainEvent::StageDone { .. } => eprintln!(),
    }
}

pub fn run(args: &TrainArgs) -> Result<()> {
    let opts = args.options();
    opts.validate()?;
    let file = LabelsFile::read(&args.labels)?;
    let body = gs_avatar::BodyModel::default_body();
    let heldout = file.clips.iter().filter(|s| s.heldout).count();
    let specs: Vec<&ClipSpec> = file.clips.iter().filter(|s| !s.heldout).take(args.max_clips.unwrap_or(usize::MAX)).collect();
    eprintln!("aha: retargeting {} training clips ({heldout} held out) onto the default body", specs.len());
    let clips = retargeted(&args.clips, &specs, &file.labels, &body)?;
    let set = TrainingSet { labels: file.labels.clone(), clips, pelvis_delta: body.rest_joints[0], heldout_clips: heldout };
    match train(&set, &opts, &args.out, &mut print_event)? {
        TrainOutcome::Finished { latent_std } => {
            eprintln!("aha: wrote the model to {} (latent_std {latent_std:.4})", args.out.display())
        }
        TrainOutcome::Stopped { stage, step } => eprintln!("\naha: stopped at stage {stage} step {step}; continue with --resume"),
    }
    Ok(())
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
    #[command(flatten)]
    pub seam: crate::args::SeamArgs,
    /// Also write the figures as JSON
    #[arg(long, value_name = "FILE")]
    pub json: Option<PathBuf>,
}

/// Roll out every label of a model (several seeds) and compare with the held-out real clips of the same label.
pub fn evaluate(args: &EvaluateArgs) -> Result<()> {
    let file = LabelsFile::read(&args.labels)?;
    let body = gs_avatar::BodyModel::default_body();
    let specs: Vec<&ClipSpec> = file.clips.iter().filter(|s| s.heldout).collect();
    let clips: Vec<ReferenceClip> = retargeted(&args.clips, &specs, &file.labels, &body)?
        .into_iter()
        .zip(&specs)
        .map(|((motion, frame_labels), spec)| ReferenceClip { motion, label: spec.label.clone(), frame_labels })
        .collect();
    let motion_latent::default_model::Loaded { files, mut model, prompts: table, seed, .. } =
        motion_latent::default_model::load(args.model.as_deref())?;
    model.seam = args.seam.blend(model.fps);
    let opts = EvaluationOptions {
        seeds: args.seeds,
        seconds: args.seconds,
        guidance: args.guidance,
        floor_tracking: !args.no_floor_tracking,
        feet_rest_heights: FEET.map(|f| body.rest_joints[f].z),
    };
    let figures = evaluate_model(&files, &model, &table, &seed, &file.labels, &clips, &opts)?;
    print!("{}", figures.markdown());
    if let Some(p) = &args.json {
        let text = serde_json::to_string_pretty(&figures.to_json())?;
        gs_core::write_text_atomically(p, &text)?;
    }
    Ok(())
}
