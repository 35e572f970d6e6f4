//! `aha pose`: an avatar driven by a motion, written as a Gaussian track in the scene's frame.

use anyhow::{Context, Result, bail};
use glam::DVec3;
use gs_avatar::avatar::Avatar;
use gs_avatar::body::joint_names;
use gs_avatar::{BodyKind, axis_angle_to_matrix};
use gs_core::artifact::{Artifact, ArtifactMeta};
use gs_core::motion::Motion;
use gs_core::track::{TRACK_FORMAT, TRACK_VERSION, TrackWriter};
use gs_core::{GaussianCloud, Similarity};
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

fn names_by_count(j: usize) -> Option<Vec<String>> {
    match j {
        24 => Some(joint_names(BodyKind::Smpl, j)),
        52 => Some(joint_names(BodyKind::SmplH, j)),
        55 => Some(joint_names(BodyKind::SmplX, j)),
        _ => None,
    }
}

/// The nav-to-scene similarity of a navmap (the inverse of its `scene_to_nav`).
fn nav_to_scene(path: &Path) -> Result<Similarity> {
    let a = Artifact::open_as(path, "aha.navmap", 1)?;
    let m = a.read_f64("scene_to_nav")?;
    let m: [f64; 16] = m.try_into().map_err(|_| anyhow::anyhow!("{}: scene_to_nav must be a 4x4 matrix", path.display()))?;
    let s = Similarity::from_row_major(&m).with_context(|| format!("{}: scene_to_nav", path.display()))?;
    Ok(s.inverse())
}

/// The `.ply` files of a folder, in file-name order (a frame sequence).
fn ply_files(dir: &Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .with_context(|| format!("cannot read the folder {}", dir.display()))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("ply")))
        .collect();
    files.sort();
    Ok(files)
}

/// Import per-frame posed PLYs as a track: per-frame means, rotations and scales; colour and opacity from the first
/// frame (the track format keeps them constant; a sequence whose colours change is reported).
fn import_ply_sequence(dir: &Path, fps: f64, placement: Option<&Similarity>, out: &Path) -> Result<()> {
    let files = ply_files(dir)?;
    if files.is_empty() {
        bail!("{} holds no .ply files", dir.display());
    }
    let first = gs_core::read_scene(&files[0], &Default::default())?.cloud;
    let mut meta = ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION);
    meta.set("source", format!("PLY sequence of {} frames", files.len()));
    let mut writer = TrackWriter::create(out, meta, &first.sh, first.sh_degree, &first.opacity_logits, files.len(), fps)?;
    let mut colour_changes = 0usize;
    for (t, f) in files.iter().enumerate() {
        let mut c = if t == 0 { first.clone() } else { gs_core::read_scene(f, &Default::default())?.cloud };
        if c.len() != first.len() || c.sh_degree != first.sh_degree {
            bail!(
                "{}: {} Gaussians of SH degree {}, but the first frame has {} of degree {}",
                f.display(),
                c.len(),
                c.sh_degree,
                first.len(),
                first.sh_degree
            );
        }
        if c.sh != first.sh || c.opacity_logits != first.opacity_logits {
            colour_changes += 1;
        }
        if let Some(s) = placement {
            s.apply_to_cloud(&mut c);
        }
        writer
            .write_frame(&gs_core::TrackFrame { means: c.positions, rotations: c.rotations, log_scales: c.log_scales })
            .with_context(|| format!("{}", f.display()))?;
    }
    writer.finish()?;
    if colour_changes > 0 {
        eprintln!(
            "aha: {colour_changes} frames have colours or opacities that differ from the first frame's; the track keeps the first frame's"
        );
    }
    eprintln!("aha: wrote {} ({} frames of {} Gaussians)", out.display(), files.len(), first.len());
    Ok(())
}

/// For each avatar joint, the motion joint of the same name. Leaf joints the motion lacks keep their rest pose,
/// with a note, when every joint of the motion is one of the avatar's (a subset skeleton, such as the 22 body joints
/// of DART's motions); any other missing joint — a motion with joints the avatar does not know is more likely named
/// differently — or a different parent is an error naming them.
fn match_joints(avatar: &Avatar, motion: &Motion, avatar_path: &Path, motion_path: &Path) -> Result<Vec<Option<usize>>> {
    let index: Vec<Option<usize>> = avatar.joint_names.iter().map(|n| motion.joint_names.iter().position(|m| m == n)).collect();
    let is_leaf = |j: usize| !avatar.parents.contains(&(j as i32));
    let missing: Vec<&str> = avatar.joint_names.iter().zip(&index).filter(|(_, i)| i.is_none()).map(|(n, _)| n.as_str()).collect();
    let all_leaves = (0..index.len()).filter(|&j| index[j].is_none()).all(is_leaf);
    let subset = motion.joint_names.iter().all(|m| avatar.joint_names.contains(m));
    if !missing.is_empty() && all_leaves && subset && index.iter().any(Option::is_some) {
        eprintln!(
            "aha: {} has no rotations for the leaf joint{} {}; {} the rest pose",
            motion_path.display(),
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            if missing.len() > 1 { "they keep" } else { "it keeps" }
        );
    } else if !missing.is_empty() {
        bail!(
            "the skeletons differ: {} has no joint{} {} of {} (its joints: {})",
            motion_path.display(),
            if missing.len() > 1 { "s" } else { "" },
            missing.join(", "),
            avatar_path.display(),
            motion.joint_names.join(", ")
        );
    }
    if let Some(mp) = &motion.parents {
        let wrong: Vec<String> = avatar
            .parents
            .iter()
            .enumerate()
            .filter(|(i, p)| {
                let Some(k) = index[*i] else { return false };
                let mine = if **p < 0 { None } else { Some(avatar.joint_names[**p as usize].as_str()) };
                let theirs = usize::try_from(mp[k]).ok().and_then(|q| motion.joint_names.get(q)).map(String::as_str);
                mine != theirs
            })
            .map(|(i, _)| avatar.joint_names[i].clone())
            .collect();
        if !wrong.is_empty() {
            bail!(
                "the skeletons differ: joints {} have different parents in {} and {}",
                wrong.join(", "),
                motion_path.display(),
                avatar_path.display()
            );
        }
    }
    Ok(index)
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
    let mut avatar = Avatar::read(&args.avatar)?;
    let motion = Motion::read(&args.motion, names_by_count)?;
    let index = match_joints(&avatar, &motion, &args.avatar, &args.motion)?;
    let posed: Vec<Vec<[f32; 3]>> = if args.frames.is_dir() {
        ply_files(&args.frames)?
            .iter()
            .map(|f| gs_core::read_scene(f, &Default::default()).map(|s| s.cloud.positions))
            .collect::<Result<_, _>>()?
    } else {
        let t = gs_core::Track::open(&args.frames)?;
        (0..t.frame_count).map(|i| t.frame(i).map(|f| f.means)).collect::<Result<_, _>>()?
    };
    if posed.len() != motion.frame_count() {
        bail!("{} has {} frames but {} has {}", args.frames.display(), posed.len(), args.motion.display(), motion.frame_count());
    }
    let canonical: Vec<DVec3> = avatar.gaussians.positions.iter().map(|p| DVec3::from(p.map(f64::from))).collect();
    let mut frames = Vec::with_capacity(posed.len());
    for (t, means) in posed.into_iter().enumerate() {
        if means.len() != avatar.len() {
            bail!("training frame {t} has {} Gaussians, the avatar {}", means.len(), avatar.len());
        }
        let poses = motion.frame_poses(t);
        let rotations: Vec<_> =
            index.iter().map(|i| i.map_or(glam::DMat3::IDENTITY, |i| axis_angle_to_matrix(DVec3::from(poses[i])))).collect();
        let transforms =
            gs_avatar::body::skinning_transforms(&avatar.parents, &avatar.rest_joints, &rotations, DVec3::from(motion.trans[t]));
        let blended = avatar.blended_maps(&transforms);
        frames.push(gs_avatar::correction::TrainingFrame {
            rotations,
            posed_means: means.iter().map(|m| DVec3::from(m.map(f64::from))).collect(),
            blended,
        });
    }
    let c = gs_avatar::correction::PoseCorrection::fit(&canonical, &frames, args.components as usize, args.ridge)
        .map_err(|e| anyhow::anyhow!("{e}"))?;
    eprintln!("aha: fitted {} components on {} frames", c.components(), frames.len());
    avatar.correction = Some(c);
    let inputs: Vec<&Path> =
        [args.avatar.as_path(), args.frames.as_path(), args.motion.as_path()].into_iter().filter(|p| p.is_file()).collect();
    avatar.write(&args.out, &inputs)?;
    eprintln!("aha: wrote {}", args.out.display());
    Ok(())
}

pub fn run(args: &PoseArgs) -> Result<()> {
    let placement = args.navmap.as_deref().map(nav_to_scene).transpose()?;
    if let Some(dir) = &args.ply_sequence {
        if !(args.fps.is_finite() && args.fps > 0.0) {
            bail!("--fps {} must be positive", args.fps);
        }
        return import_ply_sequence(dir, args.fps, placement.as_ref(), &args.out);
    }
    let (Some(avatar_path), Some(motion_path)) = (&args.avatar, &args.motion) else {
        bail!("give --avatar and --motion, or --ply-sequence");
    };
    let avatar = Avatar::read(avatar_path)?;
    let motion = Motion::read(motion_path, names_by_count)?;
    if motion.frame_count() == 0 {
        bail!("{} has no frames", motion_path.display());
    }
    let index = match_joints(&avatar, &motion, avatar_path, motion_path)?;
    let extra = motion.joint_count() - index.iter().flatten().count();
    if extra > 0 {
        eprintln!("aha: {} of the motion's joints are not in the avatar and are ignored", extra);
    }
    if motion.betas.iter().any(|&b| b != 0.0) {
        eprintln!("aha: the motion's betas are ignored (the avatar's body shape is fixed)");
    }
    // The constant attributes; a placement rotation turns the SH bands once for all frames.
    let mut constant = GaussianCloud { positions: Vec::new(), rotations: Vec::new(), log_scales: Vec::new(), ..avatar.gaussians.clone() };
    if let Some(s) = &placement {
        s.rotate_sh(&mut constant.sh, constant.sh_degree);
    }
    let mut meta = ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION);
    meta.input(avatar_path)?.input(motion_path)?;
    if let Some(n) = &args.navmap {
        meta.input(n)?;
    }
    let frames = motion.frame_count();
    // View-dependent colour turns with each Gaussian: record the (placed) canonical rotations its SH refer to.
    let sh_frame: Option<Vec<[f32; 4]>> = (constant.sh_degree > 0).then(|| {
        let mut rotations = avatar.gaussians.rotations.clone();
        if let Some(s) = &placement {
            s.apply_to_geometry(&mut [], &mut rotations, &mut []);
        }
        rotations
    });
    let mut writer = TrackWriter::create_with_sh_frame(
        &args.out,
        meta,
        &constant.sh,
        constant.sh_degree,
        &constant.opacity_logits,
        sh_frame.as_deref(),
        frames,
        motion.fps,
    )?;
    for t in 0..frames {
        let poses = motion.frame_poses(t);
        let rotations: Vec<_> =
            index.iter().map(|i| i.map_or(glam::DMat3::IDENTITY, |i| axis_angle_to_matrix(DVec3::from(poses[i])))).collect();
        let mut frame = avatar.pose_with(&rotations, DVec3::from(motion.trans[t]));
        if let Some(s) = &placement {
            s.apply_to_geometry(&mut frame.means, &mut frame.rotations, &mut frame.log_scales);
        }
        writer.write_frame(&frame).with_context(|| format!("frame {t}"))?;
    }
    writer.finish()?;
    eprintln!("aha: wrote {} ({} frames of {} Gaussians at {} fps)", args.out.display(), frames, avatar.len(), motion.fps);
    Ok(())
}
