//! `aha pose`: an avatar driven by a motion, written as a Gaussian track in the scene's frame.

use anyhow::{Context, Result, bail};
use gs_avatar::avatar::Avatar;
use gs_avatar::import::{import_ply_sequence, ply_files};
use gs_avatar::pose::{JointMap, names_by_count, pose_motion};
use gs_core::motion::Motion;
use navmap::NavMap;
use std::path::{Path, PathBuf};

#[derive(clap::Args, Debug)]
pub struct PoseArgs {
    /// The avatar (avatar.bin from `aha avatar`)
    #[arg(long, value_name = "FILE", required_unless_present = "ply_sequence", requires = "motion")]
    pub avatar: Option<PathBuf>,
    /// The motion (motion.npz: AMASS-style poses/trans plus joint_names), in the nav frame (z up, metres)
    #[arg(long, value_name = "FILE")]
    pub motion: Option<PathBuf>,
    /// Instead of an avatar and a motion: import a folder of per-frame posed PLYs (e.g. Animatable Gaussians'
    /// `posed_gaussians/%08d.ply`), taken in file-name order, as the track
    #[arg(long, value_name = "DIR", conflicts_with_all = ["avatar", "motion"])]
    pub ply_sequence: Option<PathBuf>,
    /// Frame rate of an imported PLY sequence
    #[arg(long, default_value_t = 30.0)]
    pub fps: f64,
    /// Place the result in a scene: the inverse of this navmap's scene_to_nav transform is applied after posing
    /// [default: none, the track stays in the motion's frame]
    #[arg(long, value_name = "FILE")]
    pub navmap: Option<PathBuf>,
    /// Output Gaussian track (posed_gaussians.bin)
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

/// Read an avatar and a motion and match their skeletons, with the notes a user should see.
fn matched(avatar_path: &Path, motion_path: &Path) -> Result<(Avatar, Motion, JointMap)> {
    let avatar = Avatar::read(avatar_path)?;
    let motion = Motion::read(motion_path, names_by_count)?;
    let map = JointMap::new(&avatar, &motion).with_context(|| format!("{} and {}", motion_path.display(), avatar_path.display()))?;
    if !map.resting_leaves.is_empty() {
        let n = map.resting_leaves.len();
        eprintln!(
            "aha: {} has no rotations for the leaf joint{} {}; {} the rest pose",
            motion_path.display(),
            if n > 1 { "s" } else { "" },
            map.resting_leaves.join(", "),
            if n > 1 { "they keep" } else { "it keeps" }
        );
    }
    Ok((avatar, motion, map))
}

#[derive(clap::Args, Debug)]
pub struct FitArgs {
    /// The avatar to correct
    #[arg(long, value_name = "FILE")]
    pub avatar: PathBuf,
    /// Posed Gaussians of the training frames: a Gaussian track, or a folder of per-frame PLYs
    #[arg(long, value_name = "DIR_OR_TRACK")]
    pub frames: PathBuf,
    /// The training poses (motion.npz), one per frame
    #[arg(long, value_name = "FILE")]
    pub motion: PathBuf,
    /// Output avatar with the correction
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// Number of PCA components (10-20)
    #[arg(long, default_value_t = 15, value_parser = clap::value_parser!(u32).range(10..=20))]
    pub components: u32,
    /// Ridge weight on the offset map
    #[arg(long, default_value_t = 1e-3)]
    pub ridge: f64,
}

pub fn fit(args: &FitArgs) -> Result<()> {
    let (mut avatar, motion, map) = matched(&args.avatar, &args.motion)?;
    let posed: Vec<Vec<[f32; 3]>> = if args.frames.is_dir() {
        ply_files(&args.frames)?
            .iter()
            .map(|f| gs_core::read_scene(f, &Default::default()).map(|s| s.cloud.positions))
            .collect::<Result<_, _>>()?
    } else {
        let t = gs_core::Track::open(&args.frames)?;
        (0..t.frame_count).map(|i| t.frame(i).map(|f| f.means)).collect::<Result<_, _>>()?
    };
    let frames = posed.len();
    avatar
        .fit_correction(&motion, &map, posed, args.components as usize, args.ridge)
        .with_context(|| format!("{} and {}", args.frames.display(), args.motion.display()))?;
    eprintln!("aha: fitted {} components on {frames} frames", args.components);
    let inputs: Vec<&Path> =
        [args.avatar.as_path(), args.frames.as_path(), args.motion.as_path()].into_iter().filter(|p| p.is_file()).collect();
    avatar.write(&args.out, &inputs)?;
    eprintln!("aha: wrote {}", args.out.display());
    Ok(())
}

pub fn run(args: &PoseArgs) -> Result<()> {
    let placement = args.navmap.as_deref().map(NavMap::read_nav_to_scene).transpose()?;
    if let Some(dir) = &args.ply_sequence {
        let done = import_ply_sequence(dir, args.fps, placement.as_ref(), &args.out)?;
        if done.colour_changes > 0 {
            eprintln!(
                "aha: {} frames have colours or opacities that differ from the first frame's; the track keeps the first frame's",
                done.colour_changes
            );
        }
        eprintln!("aha: wrote {} ({} frames of {} Gaussians)", args.out.display(), done.frames, done.gaussians);
        return Ok(());
    }
    let (Some(avatar_path), Some(motion_path)) = (&args.avatar, &args.motion) else {
        bail!("give --avatar and --motion, or --ply-sequence");
    };
    let (avatar, motion, map) = matched(avatar_path, motion_path)?;
    if map.ignored > 0 {
        eprintln!("aha: {} of the motion's joints are not in the avatar and are ignored", map.ignored);
    }
    if motion.betas.iter().any(|&b| b != 0.0) {
        eprintln!("aha: the motion's betas are ignored (the avatar's body shape is fixed)");
    }
    let mut inputs = vec![avatar_path.as_path(), motion_path.as_path()];
    inputs.extend(args.navmap.as_deref());
    pose_motion(&avatar, &motion, &map, placement.as_ref(), &inputs, &args.out).with_context(|| format!("{}", motion_path.display()))?;
    eprintln!("aha: wrote {} ({} frames of {} Gaussians at {} fps)", args.out.display(), motion.frame_count(), avatar.len(), motion.fps);
    Ok(())
}
