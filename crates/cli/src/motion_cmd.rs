//! `aha motion`: roll out a DART-format latent motion model into `motion.npz`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use glam::{DMat3, DVec3};
use gs_avatar::body::SMPL_JOINTS;
use gs_avatar::makehuman::SMPL_PARENTS;
use gs_core::motion::Motion;
use motion_latent::config::{check_keys, denoiser_config, denoiser_keys, vae_config, vae_keys};
use motion_latent::diffusion::Schedule;
use motion_latent::geometry::{BodyFrame, Layout, features_from_frames};
use motion_latent::model::{Denoiser, VaeDecoder};
use motion_latent::prompts::{PromptTable, expand_script};
use motion_latent::pt;
use motion_latent::rollout::{MotionModel, Normalizer, RolloutRequest, Sampler, frames_to_motion};

#[derive(clap::Args)]
pub struct MotionArgs {
    /// DART VAE folder (`args_read.yaml` and a `checkpoint_*.pt`), e.g. mvae/mvae_fps_clip
    #[arg(long, value_name = "DIR")]
    pub dart_vae: PathBuf,
    /// DART denoiser folder, e.g. mld_denoiser/mld_fps_clip_repeat_euler
    #[arg(long, value_name = "DIR")]
    pub dart_denoiser: PathBuf,
    /// DART's feature normalisation, `mean_std_h2_f8.pkl`
    #[arg(long, value_name = "FILE")]
    pub mean_std: PathBuf,
    /// Prompt table (JSON from tools/make_prompt_table.py)
    #[arg(long, value_name = "FILE")]
    pub prompts: PathBuf,
    /// What to do, one text per primitive in DART's syntax: "walk*3,turn left*2" (8 frames each)
    #[arg(long)]
    pub text: String,
    /// The first 3 frames of this motion.npz (22 SMPL-X body joints with `joints`) seed the history
    #[arg(long, value_name = "FILE")]
    pub seed_motion: PathBuf,
    /// Output motion.npz
    #[arg(long)]
    pub out: PathBuf,
    /// Random seed of the start noises (and of DDPM)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Classifier-free guidance scale
    #[arg(long, default_value_t = 5.0)]
    pub guidance: f32,
    /// ddim (deterministic given the noise) or ddpm
    #[arg(long, default_value = "ddim", value_parser = ["ddim", "ddpm"])]
    pub sampler: String,
    /// Rest-pose pelvis of the body the model was trained on (DART: SMPL-X male, betas 0)
    #[arg(long, default_value = "0.0031,-0.3514,0.012", value_name = "X,Y,Z", allow_hyphen_values = true)]
    pub pelvis_delta: String,
    /// Frame rate of the model
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
}

fn checkpoint_in(dir: &Path) -> Result<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("{}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("checkpoint_") && n.ends_with(".pt")))
        .collect();
    found.sort();
    found.pop().with_context(|| format!("{}: no checkpoint_*.pt", dir.display()))
}

fn seed_frames(path: &Path) -> Result<Vec<BodyFrame>> {
    let m = Motion::read(path, |_| None)?;
    let j = m.joint_count();
    if j != 22 {
        bail!("{}: the seed motion has {j} joints; a DART seed needs the 22 SMPL-X body joints", path.display());
    }
    let joints = m.joints.as_ref().with_context(|| format!("{}: the seed motion has no `joints` array", path.display()))?;
    if m.frame_count() < 3 {
        bail!("{}: the seed motion has {} frames; 3 are needed", path.display(), m.frame_count());
    }
    Ok((0..3)
        .map(|t| {
            let rot = |p: &[f64; 3]| DMat3::from_axis_angle(DVec3::from_array(*p).normalize_or(DVec3::X), DVec3::from_array(*p).length());
            let poses = m.frame_poses(t);
            BodyFrame {
                transl: DVec3::from_array(m.trans[t]),
                global_orient: rot(&poses[0]),
                body_pose: poses[1..].iter().map(rot).collect(),
                joints: joints[t * j..(t + 1) * j].iter().map(|p| DVec3::from_array(*p)).collect(),
            }
        })
        .collect())
}

pub fn run(args: &MotionArgs) -> Result<()> {
    let delta: Vec<f64> =
        args.pelvis_delta.split(',').map(|s| s.trim().parse::<f64>()).collect::<Result<_, _>>().context("--pelvis-delta")?;
    let [dx, dy, dz] = delta[..] else { bail!("--pelvis-delta needs three numbers") };
    if !(args.guidance.is_finite() && args.fps.is_finite() && args.fps > 0.0) {
        bail!("--guidance and --fps must be finite numbers");
    }
    let vae_cfg = vae_config(&args.dart_vae.join("args_read.yaml")).map_err(anyhow::Error::msg)?;
    let den_cfg = denoiser_config(&args.dart_denoiser.join("args_read.yaml")).map_err(anyhow::Error::msg)?;
    let vae_pt = checkpoint_in(&args.dart_vae)?;
    let den_pt = checkpoint_in(&args.dart_denoiser)?;
    let vae_w = pt::state_dict(&pt::read_pt(&vae_pt)?).map_err(|e| anyhow::anyhow!("{}: {e}", vae_pt.display()))?;
    let den_w = pt::state_dict(&pt::read_pt(&den_pt)?).map_err(|e| anyhow::anyhow!("{}: {e}", den_pt.display()))?;
    check_keys(&vae_w, &vae_keys(&vae_cfg), &vae_pt.display().to_string()).map_err(anyhow::Error::msg)?;
    check_keys(&den_w, &denoiser_keys(&den_cfg), &den_pt.display().to_string()).map_err(anyhow::Error::msg)?;
    let pt::Value::Tuple(ms) = pt::read_pickle(&args.mean_std)? else { bail!("{}: not a (mean, std) pair", args.mean_std.display()) };
    let (Some(pt::Value::Tensor(mean)), Some(pt::Value::Tensor(std))) = (ms.first(), ms.get(1)) else {
        bail!("{}: not a (mean, std) pair of tensors", args.mean_std.display())
    };
    let layout = Layout::DART;
    if vae_cfg.nfeats != layout.width() || mean.data.len() != layout.width() {
        bail!("the model has {} features and the normalisation {}; DART's layout has {}", vae_cfg.nfeats, mean.data.len(), layout.width());
    }
    let model = MotionModel {
        vae: VaeDecoder::load(&vae_w, vae_cfg).map_err(|e| anyhow::anyhow!("{}: {e}", vae_pt.display()))?,
        denoiser: Denoiser::load(&den_w, den_cfg).map_err(|e| anyhow::anyhow!("{}: {e}", den_pt.display()))?,
        schedule: Schedule::cosine(10),
        normalizer: Normalizer::new(mean.data.clone(), std.data.clone())
            .map_err(|e| anyhow::anyhow!("{}: {e}", args.mean_std.display()))?,
        layout,
        pelvis_delta: DVec3::new(dx, dy, dz),
        fps: args.fps,
    };
    let table = PromptTable::read(&args.prompts).map_err(anyhow::Error::msg)?;
    if table.dim != den_cfg.clip_dim {
        bail!("{}: embeddings have {} values; the denoiser expects {}", args.prompts.display(), table.dim, den_cfg.clip_dim);
    }
    let texts: Vec<Vec<f32>> = expand_script(&args.text)
        .map_err(anyhow::Error::msg)?
        .iter()
        .map(|t| table.embedding(t))
        .collect::<Result<_, _>>()
        .map_err(anyhow::Error::msg)?;
    let frames = seed_frames(&args.seed_motion)?;
    let (seed_features, start) = features_from_frames(&frames, layout, model.pelvis_delta).map_err(anyhow::Error::msg)?;
    let sampler = if args.sampler == "ddpm" { Sampler::Ddpm } else { Sampler::Ddim };
    let req = RolloutRequest { texts: &texts, guidance: args.guidance, sampler, seed: args.seed, noises: None };
    let result = model.rollout(&seed_features, start, &req).map_err(anyhow::Error::msg)?;
    let names: Vec<String> = SMPL_JOINTS[..22].iter().map(|s| s.to_string()).collect();
    let motion = frames_to_motion(&result.frames, names, SMPL_PARENTS[..22].to_vec(), args.fps, "male");
    gs_core::write_atomically(&args.out, |w| motion.write(w)).with_context(|| format!("{}", args.out.display()))?;
    eprintln!(
        "aha: {} primitives, {} frames ({:.2} s at {} fps); wrote {}",
        texts.len(),
        motion.frame_count(),
        motion.frame_count() as f64 / args.fps,
        args.fps,
        args.out.display()
    );
    Ok(())
}
