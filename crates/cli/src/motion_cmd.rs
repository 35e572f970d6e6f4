//! `aha motion`: roll out a DART-format latent motion model into `motion.npz`.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use glam::DVec3;
use motion_latent::default_model::{DartFiles, Loaded, ModelSource};
use motion_latent::prompts::expand_script;
use motion_latent::rollout::{GenerateOptions, Sampler};
use motion_latent::scene::SceneArgs;
use motion_latent::script::Script;

#[derive(clap::Args)]
pub struct MotionArgs {
    /// A model folder in the project's format (model.safetensors + config.json)
    #[arg(long, value_name = "DIR", conflicts_with_all = ["dart_vae", "dart_denoiser", "mean_std"])]
    pub model: Option<PathBuf>,
    /// DART VAE folder (`args_read.yaml` and a `checkpoint_*.pt`), e.g. mvae/mvae_fps_clip
    #[arg(long, value_name = "DIR", requires_all = ["dart_denoiser", "mean_std"])]
    pub dart_vae: Option<PathBuf>,
    /// DART denoiser folder, e.g. mld_denoiser/mld_fps_clip_repeat_euler
    #[arg(long, value_name = "DIR")]
    pub dart_denoiser: Option<PathBuf>,
    /// DART's feature normalisation, `mean_std_h2_f8.pkl`
    #[arg(long, value_name = "FILE")]
    pub mean_std: Option<PathBuf>,
    /// Also save the loaded model in the project's format (e.g. a converted DART model)
    #[arg(long, value_name = "DIR")]
    pub export_model: Option<PathBuf>,
    /// Prompt table (JSON from tools/make_prompt_table.py); a model folder's own `labels.json` by default
    #[arg(long, value_name = "FILE")]
    pub prompts: Option<PathBuf>,
    /// What to do, one text per primitive in DART's syntax: "walk*3,turn left*2" (8 frames each)
    #[arg(long, conflicts_with = "label")]
    pub text: Option<String>,
    /// One action for the whole motion (any label or prompt of the model), with --seconds
    #[arg(long)]
    pub label: Option<String>,
    /// Length of a --label motion in seconds (rounded up to whole primitives)
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// The first 3 frames of this motion.npz (the model's joints, with `joints`) seed the history; a model folder's
    /// own `seed.npz` (standing) by default
    #[arg(long, value_name = "FILE")]
    pub seed_motion: Option<PathBuf>,
    /// Instead of generating: retarget this CMU-skeleton BVH (plain or .gz) onto the default body
    #[arg(long, value_name = "FILE", conflicts_with_all = ["model", "dart_vae", "prompts", "text", "seed_motion"])]
    pub from_bvh: Option<PathBuf>,
    /// With --from-bvh: drop the first frame (an added T-pose, as in cgspeed's CMU conversions)
    #[arg(long, requires = "from_bvh")]
    pub drop_first_frame: bool,
    /// With --from-bvh: metres per BVH unit (CMU: inches x 1/0.45)
    #[arg(long, default_value_t = gs_avatar::retarget::CMU_METRES_PER_UNIT, requires = "from_bvh")]
    pub bvh_scale: f64,
    /// With --from-bvh: frame rate of the written motion
    #[arg(long, default_value_t = 30.0, requires = "from_bvh")]
    pub out_fps: f64,
    /// Motion in a scene: the navmap.bin the script's points and seats refer to
    #[arg(long, value_name = "FILE", requires = "script", conflicts_with_all = ["text", "label", "from_bvh"])]
    pub navmap: Option<PathBuf>,
    /// Motion in a scene: the script.toml of actions (walk, sit, stay, stand, reach, turn, idle, stop)
    #[arg(long, value_name = "FILE", requires = "navmap")]
    pub script: Option<PathBuf>,
    #[command(flatten)]
    pub scene: SceneArgs,
    /// Motion in a scene: what chooses the walks' start noises — `optimise` (latent optimisation) or `policy` (the
    /// trained locomotion policy, --policy); transitions and the stop at a walk's goal are always optimised
    #[arg(long, value_enum, default_value_t = ControllerChoice::Optimise, requires = "script")]
    pub controller: ControllerChoice,
    /// With --controller policy: the policy file (`aha train-policy`'s policy.safetensors); the shipped default
    /// policy of the default model by default
    #[arg(long, value_name = "FILE")]
    pub policy: Option<PathBuf>,
    /// Output motion.npz
    #[arg(long)]
    pub out: PathBuf,
    /// Random seed of the start noises (and of DDPM)
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Classifier-free guidance scale
    #[arg(long, default_value_t = 5.0)]
    pub guidance: f32,
    /// Place the primitives exactly as the model predicts them, without keeping the lowest joint on the seed's
    /// floor height (floor tracking, see `FloorTracking`; off for ablations and for comparing with DART)
    #[arg(long)]
    pub no_floor_tracking: bool,
    #[command(flatten)]
    pub seam: crate::args::SeamArgs,
    /// ddim (deterministic given the noise) or ddpm
    #[arg(long, value_enum, default_value_t = Sampler::Ddim)]
    pub sampler: Sampler,
    /// Rest-pose pelvis of the body a DART model was trained on (SMPL-X male, betas 0); a model folder has its own
    #[arg(long, default_value = "0.0031,-0.3514,0.012", value_name = "X,Y,Z", allow_hyphen_values = true, value_parser = crate::args::parse_vec3)]
    pub pelvis_delta: DVec3,
    /// Frame rate of a DART model (a model folder has its own); with --from-bvh, the capture's true frame rate
    /// (overrides the header's frame time)
    #[arg(long)]
    pub fps: Option<f64>,
}

/// What chooses a scripted walk's start noises.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerChoice {
    Optimise,
    Policy,
}

/// `--from-bvh`: read, retarget onto the default body, write.
fn run_from_bvh(args: &MotionArgs, path: &Path) -> Result<()> {
    use gs_avatar::retarget::{RetargetOptions, retarget_cmu_file};
    let opts = RetargetOptions { source_fps: args.fps, target_fps: args.out_fps, metres_per_unit: args.bvh_scale, joints: 22 };
    let body = gs_avatar::BodyModel::default_body();
    let (bvh, motion) = retarget_cmu_file(path, args.drop_first_frame, &body, &opts)?;
    gs_core::write_atomically(&args.out, |w| motion.write(w))?;
    eprintln!(
        "aha: retargeted {} frames at {:.4} fps to {} frames at {} fps on the default body; wrote {}",
        bvh.frame_count(),
        opts.source_fps.unwrap_or(1.0 / bvh.frame_time),
        motion.frame_count(),
        opts.target_fps,
        args.out.display()
    );
    Ok(())
}

pub fn run(args: &MotionArgs) -> Result<()> {
    if let Some(fps) = args.fps
        && !(fps.is_finite() && fps > 0.0)
    {
        bail!("--fps must be a positive number, not {fps}");
    }
    if let Some(path) = &args.from_bvh {
        return run_from_bvh(args, path);
    }
    if !args.guidance.is_finite() {
        bail!("--guidance must be a finite number");
    }
    if args.script.is_none() && args.scene != SceneArgs::default() {
        bail!("--iterations, --snippet, --no-push-out and the other scene options are for motion in a scene (--navmap and --script)");
    }
    // A script is resolved against its navmap before any model is loaded, so its errors come first.
    let scene = match (&args.navmap, &args.script) {
        (Some(nav), Some(script)) => {
            let map = navmap::NavMap::read(nav)?;
            let plan =
                Script::read(script)?.plan(&map, &navmap::RouteOptions::default()).with_context(|| format!("{}", script.display()))?;
            Some((map, plan))
        }
        _ => None,
    };
    let dart = match (&args.dart_vae, &args.dart_denoiser, &args.mean_std) {
        (None, ..) => None,
        (Some(vae), Some(denoiser), Some(mean_std)) => {
            Some(DartFiles { vae, denoiser, mean_std, pelvis_delta: args.pelvis_delta.to_array(), fps: args.fps.unwrap_or(30.0) })
        }
        _ => bail!("give --model DIR, or --dart-vae, --dart-denoiser and --mean-std"),
    };
    let source = ModelSource { folder: args.model.as_deref(), dart, prompts: args.prompts.as_deref(), seed: args.seed_motion.as_deref() };
    let Loaded { files, mut model, prompts: table, seed } = source.load()?;
    if let Some(dir) = &args.export_model {
        files.write(dir)?;
        eprintln!("aha: saved the model to {}", dir.display());
    }
    model.seam = args.seam.blend(model.fps);
    let layout = model.layout;
    if layout.joints != 22 {
        bail!("the model has {} joints; motion.npz output is written for the 22 SMPL-X body joints", layout.joints);
    }
    if args.policy.is_some() && args.controller != ControllerChoice::Policy {
        bail!("--policy is for --controller policy");
    }
    let policy = match args.controller {
        ControllerChoice::Optimise => None,
        ControllerChoice::Policy => {
            let default_model = args.model.is_none() && args.dart_vae.is_none();
            Some(motion_latent::default_model::policy(args.policy.as_deref(), default_model, model.vae.cfg.history)?)
        }
    };
    if let Some((map, plan)) = &scene {
        let o = args.scene.options(args.seed, args.guidance).context("--snippet / --snippet-commit")?;
        let clock = std::time::Instant::now();
        let controller = match &policy {
            Some(p) => motion_latent::scene::Controller::Policy(p),
            None => motion_latent::scene::Controller::Optimise,
        };
        let m = motion_latent::scene::synthesise_with(&model, &table, &seed, plan, map, &o, controller)?;
        let motion = m.to_motion(model.fps);
        gs_core::write_atomically(&args.out, |w| motion.write(w))?;
        for line in m.summary().lines() {
            eprintln!("aha: {line}");
        }
        eprintln!(
            "aha: {} frames ({:.2} s at {} fps) in {:.1} s; wrote {}",
            motion.frame_count(),
            motion.frame_count() as f64 / model.fps,
            model.fps,
            clock.elapsed().as_secs_f64(),
            args.out.display()
        );
        return Ok(());
    }
    let script = match (&args.text, &args.label) {
        (Some(t), _) => t.clone(),
        (None, Some(label)) => {
            if !(args.seconds.is_finite() && args.seconds > 0.0 && args.seconds <= 3600.0) {
                bail!("--seconds must be between 0 and 3600, not {}", args.seconds);
            }
            let frames = (args.seconds * model.fps).ceil() as usize;
            let primitives = frames.saturating_sub(model.vae.cfg.history).div_ceil(model.vae.cfg.future).max(1);
            format!("{label}*{primitives}")
        }
        (None, None) => bail!("give --label (with --seconds) or --text"),
    };
    let texts: Vec<Vec<f32>> = expand_script(&script)?.iter().map(|t| table.embedding(t)).collect::<Result<_, _>>()?;
    let how = GenerateOptions { seed: args.seed, guidance: args.guidance, sampler: args.sampler, floor_tracking: !args.no_floor_tracking };
    let motion = model.generate(&texts, &seed, &how)?;
    gs_core::write_atomically(&args.out, |w| motion.write(w))?;
    eprintln!(
        "aha: {} primitives, {} frames ({:.2} s at {} fps); wrote {}",
        texts.len(),
        motion.frame_count(),
        motion.frame_count() as f64 / model.fps,
        model.fps,
        args.out.display()
    );
    Ok(())
}
