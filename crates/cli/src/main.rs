//! `aha`: animate Gaussian-splat humans in 3DGS scenes. A thin command line over the library crates: each
//! subcommand reads files and writes one file.

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use gs_core::artifact::Artifact;
use gs_core::stats::CloudSummary;
use gs_core::{ReadOptions, Track, read_scene, write_scene};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

mod default_model;
mod demo;
mod motion_cmd;
mod nav_cmd;
mod pose_cmd;
mod render_cmd;
mod train_cmd;

#[derive(Parser)]
#[command(
    name = "aha",
    version,
    about = "Animate Gaussian-splat humans inside 3D Gaussian Splatting scenes",
    long_about = "aha animates Gaussian-splat humans inside 3D Gaussian Splatting (3DGS) scenes and renders them.\n\n\
Each stage is a subcommand that reads files and writes one file, so stages can be run, replaced or skipped one at a \
time (from a shell, a Makefile or Python).\n\n\
Scene formats read (detected from the content, not the extension): INRIA 3DGS PLY (binary or ASCII, SH degree 0-3), \
SuperSplat/PlayCanvas .compressed.ply, antimatter15 .splat, Niantic .spz (versions 2-4). Artifacts (*.bin) use the \
safetensors layout and can be read from Python."
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Summarise a scene file or an artifact
    #[command(long_about = "Print a summary of FILE.\n\n\
For a scene: its format, the number of Gaussians, the SH degree, the bounding box of the centres and a robust 2-98% \
box that ignores floaters, and the spread of opacities and scales (activated values: opacity in [0, 1], σ in scene \
units).\n\n\
For an artifact (*.bin): its format and version, the program and command line that wrote it, the hashes of its \
inputs, all other metadata and the table of tensors. For a Gaussian track, also the frame count and a summary of \
frame 0.")]
    Inspect {
        /// The scene or artifact to inspect
        file: PathBuf,
        /// Print the summary as JSON instead of text
        #[arg(long)]
        json: bool,
        /// Skip Gaussians with non-finite values (and report how many) instead of failing
        #[arg(long)]
        drop_invalid: bool,
    },
    /// Convert a scene between formats
    #[command(long_about = "Read IN (any supported scene format, or a Gaussian track with --frame) and write OUT.\n\n\
The output format follows OUT's extension: .ply writes an INRIA binary little-endian PLY (lossless; any SH degree), \
.splat writes antimatter15's 32-byte records (8-bit colour, opacity and rotation; SH above degree 0 is dropped, with \
a warning). The output is written to a temporary file and renamed into place, so a failed conversion leaves no \
partial file.")]
    Convert {
        /// Input scene file, an avatar.bin (its canonical Gaussians), or a Gaussian track with --frame
        input: PathBuf,
        /// Output file (.ply or .splat)
        output: PathBuf,
        /// Skip Gaussians with non-finite values (and report how many) instead of failing
        #[arg(long)]
        drop_invalid: bool,
        /// For a Gaussian track input: the frame to export
        #[arg(long, value_name = "T")]
        frame: Option<usize>,
        /// Change the SH degree of the output (0-3); higher bands are dropped, missing ones are zero [default: keep]
        #[arg(long, value_name = "D", value_parser = clap::value_parser!(u8).range(0..=3))]
        sh_degree: Option<u8>,
    },
    /// Render a scene and Gaussian tracks along a camera path
    #[command(long_about = "Render the union of a static scene (--scene) and any number of Gaussian tracks (--track, drawn at \
each frame) with the standard 3DGS rasteriser (gsplat's classic conventions), along a camera path:\n\n\
  orbit   circles the scene's robust centre (or --target) at --radius and --elevation, --orbit-frames frames\n\
  follow  follows the first track's subject from behind (--follow-*), smoothed so it does not shake\n\
  FILE    cameras from a file: the aha cameras JSON that every render writes, a nerfstudio transforms.json, or a \
COLMAP model folder (cameras/images, text or binary), so a captured video's own viewpoints are re-rendered\n\n\
Frames are written as DIR/frames/NNNNNN.png (frame numbers are positions on the whole path, so --frames ranges \
rendered on different machines merge), optionally .exr with depth, and the cameras as DIR/cameras.json. --video \
encodes the frames with ffmpeg.")]
    Render(Box<render_cmd::RenderArgs>),
    /// Build a Gaussian avatar (canonical Gaussians bound to a body's skeleton) as avatar.bin
    #[command(long_about = "Write an avatar.bin: canonical Gaussians bound to a body's skeleton (up to 4 joints per \
Gaussian, renormalised weights).\n\n\
--default builds the shipped default avatar: --count flat Gaussian discs sampled over the default CC0 body's surface \
(SMPL joint topology, metres, z up, feet on z = 0), coloured by body region (skin, hair, shirt, trousers, shoes).\n\n\
--gaussians binds your own canonical-pose 3DGS scene file (any format aha reads, already in the body's rest frame) \
to --body (an SMPL/SMPL-H/SMPL-X .npz or an aha body .npz; `default` for the shipped body) by --binding: `face` \
interpolates the weights at the nearest point of the nearest triangle, `vertex` copies the nearest vertex's.")]
    #[command(args_conflicts_with_subcommands = true, subcommand_negates_reqs = true)]
    Avatar {
        #[command(subcommand)]
        action: Option<AvatarAction>,
        /// Output avatar.bin
        #[arg(long, value_name = "FILE", required = true)]
        out: Option<PathBuf>,
        /// Build the shipped default avatar
        #[arg(long, conflicts_with = "gaussians")]
        default: bool,
        /// Number of Gaussians of the default avatar
        #[arg(long, default_value_t = 45_000)]
        count: usize,
        /// Seed of the default avatar's surface sampling
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Canonical Gaussians to bind (a 3DGS scene file in the body's rest pose and frame)
        #[arg(long, value_name = "FILE", requires = "body", conflicts_with = "habitat")]
        gaussians: Option<PathBuf>,
        /// Import a Habitat-GS canonical avatar (canonical_gs.npz, with its own weights and inverse bind matrices);
        /// --body gives the skeleton (joint names, parents, rest joints)
        #[arg(long, value_name = "FILE", requires = "body", conflicts_with = "default")]
        habitat: Option<PathBuf>,
        /// Shape coefficients of the body (comma-separated; SMPL-family bodies): the canonical Gaussians are bound
        /// to the shaped body, and posing uses its shaped joints
        #[arg(long, value_name = "B1,B2,...", value_delimiter = ',', allow_hyphen_values = true)]
        betas: Vec<f64>,
        /// Body to bind to: a body .npz, or `default`
        #[arg(long, value_name = "FILE|default")]
        body: Option<String>,
        /// How weights are transferred: `face` (barycentric on the nearest triangle) or `vertex` (nearest vertex)
        #[arg(long, default_value = "face", value_parser = ["face", "vertex"])]
        binding: String,
        /// Skip Gaussians with non-finite values instead of failing
        #[arg(long)]
        drop_invalid: bool,
    },
    /// Find the floor, up axis and walkable space of a scene (navmap.bin)
    #[command(long_about = "Build a navigation map from the scene's Gaussians alone.\n\n\
Alignment: the up axis and floor come from the centres of Gaussians at least --min-opacity opaque (principal axes, \
RANSAC planes scored by size and by having the scene on one side, then a floor-plane fit on the low side; --up fixes \
the axis). The nav frame is z up, metres (--metres-per-unit), floor at z = 0; navmap.bin stores the scene_to_nav \
4x4 matrix.\n\n\
Floaters: dropped by opacity, by an outlier test on the distances to their --outlier-k nearest neighbours, and by \
size (--max-sigma). The counts are printed.\n\n\
Grid (--cell): a cell is an obstacle where a Gaussian's 2σ ellipsoid reaches into --band above the floor, and floor \
where one lies within --floor-band of it (gaps up to --floor-close are closed; --assume-floor for captures without \
a floor). It is walkable when it is floor, no obstacle, and both its clearance to obstacles and its distance to \
the nearest Gaussian centre exceed --radius.\n\n\
--preview draws the map: dark grey no floor, dark red obstacles, tan too close to an obstacle, green to white \
walkable (by clearance), magenta removed floaters.")]
    Navmap(Box<nav_cmd::NavmapArgs>),
    /// Plan a route on a navmap (route.json)
    #[command(long_about = "Plan a walking route from --from to --to (nav metres) with A* on the navmap's walkable \
cells (8-connected, no corner cutting, octile costs plus a penalty for passing within --comfort of the clearance \
limit), shortened to straight segments that stay walkable. A start or goal that is not walkable is an error that \
names the nearest walkable point; a goal in another walkable region is an error too.\n\n\
The route is written as {\"waypoints\": [[x, y], ...], \"length_m\": L, \"min_clearance_m\": c}.")]
    Path(nav_cmd::PathArgs),
    /// Roll out a DART-format latent motion model into motion.npz
    #[command(long_about = "Generate motion with a DART model (Zhao et al., ICLR 2025) from its released files: the VAE \
and denoiser folders (args_read.yaml + checkpoint_*.pt, read without Python), the feature normalisation pickle, and \
a prompt table of CLIP text embeddings (tools/make_prompt_table.py). --text gives one prompt per primitive in DART's \
syntax (\"walk*3,turn left*2\"; 8 frames each at --fps); each primitive is sampled with classifier-free guidance \
(10 DDIM steps, or DDPM), decoded, placed in the world and used as the next history. The history is seeded from the \
first 3 frames of --seed-motion (22 SMPL-X body joints with world `joints`). Output: motion.npz with AMASS-style \
keys (SMPL-X `trans`, axis-angle `poses` of the 22 body joints) plus world `joints`.")]
    Motion(Box<motion_cmd::MotionArgs>),
    /// Train a small DART-architecture motion model on BVH motion capture (VAE, then latent denoiser)
    #[command(
        long_about = "Train a motion model of DART's architecture, scaled down, on BVH clips named by a labels file (data/motion/cmu_labels.json for the CMU clips): every clip is retargeted onto the default body, cut into 10-frame primitives (2 history + 8 future frames at 30 fps, canonicalised per primitive) labelled by action, and normalised; the VAE is trained first (Huber reconstruction, KL, delta consistency), then the latent denoiser (10-step cosine diffusion, x0 prediction, label dropped 10% of the time for classifier-free guidance; optionally with DART's scheduled rollout training, --rollout-prob, and MDM's foot-contact loss, --foot-contact). The text input is the action label through a fixed one-hot table shipped with the model. Progress is printed; a checkpoint is saved every --checkpoint-every steps and --resume continues from it. Output: a model folder for `aha motion --model`."
    )]
    Train(Box<train_cmd::TrainArgs>),
    /// Quality figures of a motion model against held-out real clips (skating, penetration, jerk, speed)
    #[command(
        long_about = "Roll out every label of a model for --seconds from its standing seed (--seeds rollouts each) and retarget the held-out clips of the labels file; print, per label, the foot-skating ratio (GMD/OmniControl definition, 5 cm contact height above the foot joint's rest height, 0.5 m/s), DART's weighted skate, floor penetration of the lowest joint (mean and max), DART's jerk and the mean horizontal pelvis speed, generated against real. (`aha eval`, in the design, is for one motion in a scene.)",
        name = "evaluate-model"
    )]
    Evaluate(Box<train_cmd::EvaluateArgs>),
    /// Run the whole pipeline on the embedded defaults: floor scene, default avatar, a walk, a follow-camera video
    #[command(
        long_about = "The first thing to run: on the embedded defaults only (no input files, no network), build a floor scene of flat Gaussians with a checkerboard texture (so foot contact and sliding are easy to see), build the default avatar, roll out --seconds of walking with the default motion model, pose the avatar with it, and render the result with a follow camera to OUT/frames/*.png and, when ffmpeg is installed, OUT/demo.mp4. Every intermediate file (floor.ply, avatar.bin, motion.npz, posed_gaussians.bin) stays in OUT for the other subcommands."
    )]
    Demo {
        /// Output folder
        #[arg(long, default_value = "aha_demo")]
        out: PathBuf,
        /// Image size WxH
        #[arg(long, default_value = "640x360")]
        size: String,
        /// Seconds of walking
        #[arg(long, default_value_t = 6.0)]
        seconds: f64,
        /// Random seed of the motion
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Pose an avatar with a motion and write the Gaussian track (posed_gaussians.bin)
    #[command(long_about = "Drive an avatar with a motion: for every frame, forward kinematics of the avatar's skeleton \
with the motion's joint rotations (axis-angle) and root translation, then linear blend skinning of the Gaussians \
(means, and covariances re-factored into rotations and scales). Joints are matched by name; an avatar joint the \
motion lacks, or a different parent, is an error naming the joints. With --navmap the track is placed in that \
navmap's scene (inverse of scene_to_nav), so `aha render` draws it with the scene.")]
    Pose(pose_cmd::PoseArgs),
    /// Body models: build the default body from MakeHuman files, or summarise a body file
    #[command(subcommand)]
    Body(BodyCommand),
}

#[derive(Subcommand)]
enum AvatarAction {
    /// Fit a linear pose-dependent correction from training frames and store it in the avatar
    #[command(long_about = "Fit the pose-dependent correction: PCA of the training poses' features vec(R_j - I) to \
--components components (10-20), coefficients clipped to ±2σ at test time, and a ridge-regularised linear map from \
the coefficients to canonical per-Gaussian centre offsets, fitted to the offsets that bring each training frame's \
posed Gaussians back through the inverse of their blended LBS map. --frames holds the posed Gaussians of each frame \
of --motion, in the avatar's Gaussian order: a Gaussian track, or a folder of per-frame PLYs. `aha pose` applies the \
correction before skinning.")]
    FitPoseCorrection(pose_cmd::FitArgs),
}

#[derive(Subcommand)]
enum BodyCommand {
    /// Convert a MakeHuman base mesh with its CMU-MotionBuilder rig into an SMPL-topology body (.npz)
    #[command(long_about = "Convert the MakeHuman base mesh (base.obj, Y-up decimetres) with its CMU-MotionBuilder rig \
(rig.cmu_mb.json) and skin weights (weights.cmu_mb.json) into a body with SMPL's 24 joints, in metres, z up, feet on \
z = 0, written as an .npz (v_template, f, weights, kintree_table, J, joint_names). This is how the default body in \
data/body/ is made; the joint mapping is documented in gs-avatar's makehuman module.")]
    ImportMakehuman {
        #[arg(long, value_name = "FILE")]
        obj: PathBuf,
        #[arg(long, value_name = "FILE")]
        rig: PathBuf,
        #[arg(long, value_name = "FILE")]
        weights: PathBuf,
        /// Output .npz
        #[arg(long, value_name = "FILE")]
        out: PathBuf,
    },
    /// Summarise a body model file (SMPL/SMPL-H/SMPL-X .npz or an aha body .npz)
    Inspect {
        /// The body file
        file: PathBuf,
    },
}

/// A `--body` argument: `default` for the shipped body, else a body `.npz`.
fn load_body(arg: &str) -> Result<gs_avatar::BodyModel> {
    Ok(if arg == "default" { gs_avatar::BodyModel::default_body() } else { gs_avatar::BodyModel::load_npz(Path::new(arg))? })
}

fn import_habitat(out: &Path, file: &Path, body: &str) -> Result<()> {
    let body_model =
        if body == "default" { gs_avatar::BodyModel::default_body() } else { gs_avatar::BodyModel::load_npz(Path::new(body))? };
    let a = gs_avatar::avatar::import_habitat_npz(file, &body_model)?;
    let mut inputs = vec![file];
    if body != "default" {
        inputs.push(Path::new(body));
    }
    a.write(out, &inputs)?;
    eprintln!("aha: wrote {} ({} Gaussians from {}, {} joints)", out.display(), a.len(), file.display(), a.parents.len());
    Ok(())
}

#[allow(clippy::too_many_arguments)]
fn avatar(
    out: &Path,
    default: bool,
    count: usize,
    seed: u64,
    gaussians: Option<&Path>,
    body: Option<&str>,
    binding: &str,
    drop_invalid: bool,
    betas: &[f64],
) -> Result<()> {
    let mut inputs: Vec<&Path> = Vec::new();
    let avatar = if default {
        if count == 0 || count > 10_000_000 {
            bail!("--count {count} must be between 1 and 10,000,000");
        }
        gs_avatar::avatar::default_avatar(&gs_avatar::BodyModel::default_body(), count, seed)?
    } else if let Some(g) = gaussians {
        let b = body.context("--gaussians needs --body")?;
        let mut body_model = load_body(b)?;
        if !betas.is_empty() {
            // Bind to the shaped body: its vertices for the weights, its joints for posing.
            let shaped = body_model.shaped_vertices(betas)?;
            body_model.rest_joints = body_model.shaped_joints(betas)?;
            body_model.v_template = shaped;
        }
        let scene = read_scene(g, &ReadOptions { drop_invalid })?;
        if scene.dropped > 0 {
            eprintln!("aha: dropped {} Gaussians with invalid values from {}", scene.dropped, g.display());
        }
        if scene.cloud.is_empty() {
            bail!("{} holds no Gaussians", g.display());
        }
        inputs.push(g);
        if b != "default" {
            inputs.push(Path::new(b));
        }
        let rule =
            if binding == "vertex" { gs_avatar::avatar::BindingRule::NearestVertex } else { gs_avatar::avatar::BindingRule::NearestFace };
        gs_avatar::avatar::Avatar::bind(scene.cloud, &body_model, rule)?
    } else {
        bail!("give --default, or --gaussians FILE --body BODY");
    };
    avatar.write(out, &inputs)?;
    eprintln!("aha: wrote {} ({} Gaussians, {} joints)", out.display(), avatar.len(), avatar.parents.len());
    Ok(())
}

fn body(cmd: BodyCommand) -> Result<()> {
    match cmd {
        BodyCommand::ImportMakehuman { obj, rig, weights, out } => {
            let b = gs_avatar::makehuman::body_from_makehuman(&obj, &rig, &weights)?;
            gs_core::write_atomically(&out, |w| b.write_npz(w)).with_context(|| format!("cannot write {}", out.display()))?;
            eprintln!("aha: wrote {} ({} vertices, {} faces, {} joints)", out.display(), b.vertex_count(), b.faces.len(), b.joint_count());
            Ok(())
        }
        BodyCommand::Inspect { file } => {
            let b = gs_avatar::BodyModel::load_npz(&file)?;
            let (lo, hi) = b
                .v_template
                .iter()
                .fold((glam::DVec3::splat(f64::INFINITY), glam::DVec3::splat(f64::NEG_INFINITY)), |(l, h), p| (l.min(*p), h.max(*p)));
            println!("file:          {}", file.display());
            println!("kind:          {:?}", b.kind);
            println!("vertices:      {}   faces: {}", b.vertex_count(), b.faces.len());
            println!("bounds:        {lo:.4} .. {hi:.4}");
            println!("shape dirs:    {}", b.shapedirs.as_ref().map_or(0, |s| s.1));
            println!("pose dirs:     {}", if b.posedirs.is_some() { "yes" } else { "no" });
            println!("joints:        {}", b.joint_count());
            for (i, n) in b.joint_names.iter().enumerate() {
                let p = b.rest_joints[i];
                println!("  {i:>2} {n:<20} parent {:>3}  rest ({:.4}, {:.4}, {:.4})", b.parents[i], p.x, p.y, p.z);
            }
            Ok(())
        }
    }
}

fn is_artifact(path: &Path) -> Result<bool> {
    use std::io::Read;
    let mut head = [0u8; 16];
    let mut f = std::fs::File::open(path).with_context(|| format!("cannot open {}", path.display()))?;
    let n = f.read(&mut head).with_context(|| format!("cannot read {}", path.display()))?;
    Ok(gs_core::artifact::looks_like_safetensors(&head[..n]))
}

fn inspect(file: &Path, json: bool, drop_invalid: bool) -> Result<()> {
    if is_artifact(file)? {
        let a = Artifact::open(file)?;
        let track = if a.format() == Some(gs_core::track::TRACK_FORMAT) { Some(Track::open(file)?) } else { None };
        let frame0 = match &track {
            Some(t) if t.frame_count > 0 => Some(CloudSummary::of(&t.frame_cloud(0)?)),
            _ => None,
        };
        if json {
            let tensors: serde_json::Map<String, serde_json::Value> = a
                .order
                .iter()
                .map(|n| {
                    let t = &a.tensors[n];
                    (n.clone(), serde_json::json!({"dtype": t.dtype.name(), "shape": t.shape}))
                })
                .collect();
            let v = serde_json::json!({"file": file, "kind": "artifact", "metadata": a.metadata, "tensors": tensors, "frame0": frame0});
            println!("{}", serde_json::to_string_pretty(&v)?);
            return Ok(());
        }
        println!("file:          {}", file.display());
        println!(
            "format:        {} (version {})",
            a.format().unwrap_or("(none: plain safetensors)"),
            a.metadata.get("format_version").map_or("?", String::as_str)
        );
        for (k, v) in &a.metadata {
            if k != "format" && k != "format_version" {
                println!("{:<14} {v}", format!("{k}:"));
            }
        }
        println!("tensors:");
        for n in &a.order {
            let t = &a.tensors[n];
            println!("  {n:<24} {} {:?}", t.dtype.name(), t.shape);
        }
        if let Some(s) = frame0 {
            println!("frame 0:");
            for line in s.to_string().lines() {
                println!("  {line}");
            }
        }
        return Ok(());
    }
    let scene = read_scene(file, &ReadOptions { drop_invalid })?;
    let summary = CloudSummary::of(&scene.cloud);
    if json {
        let v = serde_json::json!({"file": file, "kind": "scene", "format": scene.format.to_string(), "dropped_invalid": scene.dropped, "summary": summary});
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("file:          {}", file.display());
        println!("format:        {}", scene.format);
        if scene.dropped > 0 {
            println!("dropped:       {} Gaussians with invalid values", scene.dropped);
        }
        print!("{summary}");
    }
    Ok(())
}

fn convert(input: &Path, output: &Path, drop_invalid: bool, frame: Option<usize>, sh_degree: Option<u8>) -> Result<()> {
    let mut cloud = if is_artifact(input)? {
        let format = Artifact::open(input)?.format().map(str::to_string);
        if format.as_deref() == Some(gs_avatar::avatar::AVATAR_FORMAT) {
            if frame.is_some() {
                bail!("{} is an avatar (canonical Gaussians); --frame applies to Gaussian tracks", input.display());
            }
            gs_avatar::avatar::Avatar::read(input)?.gaussians
        } else {
            let Some(t) = frame else {
                bail!("{} is an artifact; give --frame T to export one frame of a Gaussian track", input.display());
            };
            Track::open(input)?.frame_cloud(t)?
        }
    } else {
        if frame.is_some() {
            bail!("--frame applies to Gaussian tracks, and {} is a scene file", input.display());
        }
        let scene = read_scene(input, &ReadOptions { drop_invalid })?;
        if scene.dropped > 0 {
            eprintln!("aha: dropped {} Gaussians with invalid values from {}", scene.dropped, input.display());
        }
        scene.cloud
    };
    if let Some(d) = sh_degree {
        cloud.set_sh_degree(d);
    }
    let format = gs_core::WriteFormat::from_path(output)?;
    if format == gs_core::WriteFormat::Splat && cloud.sh_degree > 0 {
        eprintln!("aha: .splat keeps only the base colour; SH degree {} bands are dropped", cloud.sh_degree);
    }
    write_scene(output, &cloud)?;
    eprintln!("aha: wrote {} Gaussians to {}", cloud.len(), output.display());
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    match dispatch(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("aha: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}

/// Run one subcommand given as command-line words (`aha demo` chains stages this way).
fn run_words(words: &[String]) -> Result<()> {
    let cli = Cli::try_parse_from(std::iter::once("aha".to_string()).chain(words.iter().cloned())).map_err(|e| anyhow::anyhow!("{e}"))?;
    dispatch(cli.command)
}

fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Inspect { file, json, drop_invalid } => inspect(&file, json, drop_invalid),
        Command::Convert { input, output, drop_invalid, frame, sh_degree } => convert(&input, &output, drop_invalid, frame, sh_degree),
        Command::Render(args) => render_cmd::run(&args),
        Command::Body(cmd) => body(cmd),
        Command::Pose(args) => pose_cmd::run(&args),
        Command::Navmap(args) => nav_cmd::navmap(&args),
        Command::Motion(args) => motion_cmd::run(&args),
        Command::Train(args) => train_cmd::run(&args),
        Command::Evaluate(args) => train_cmd::evaluate(&args),
        Command::Path(args) => nav_cmd::path(&args),
        Command::Avatar { action: Some(AvatarAction::FitPoseCorrection(args)), .. } => pose_cmd::fit(&args),
        Command::Avatar { action: None, out, default, count, seed, gaussians, habitat, body, binding, drop_invalid, betas } => match out {
            Some(out) => match habitat {
                Some(h) => import_habitat(&out, &h, body.as_deref().unwrap_or("default")),
                None => avatar(&out, default, count, seed, gaussians.as_deref(), body.as_deref(), &binding, drop_invalid, &betas),
            },
            None => Err(anyhow::anyhow!("--out is required")),
        },
        Command::Demo { out, size, seconds, seed } => demo::run(&out, size, seconds, seed, run_words),
    }
}
