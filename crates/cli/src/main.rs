//! `aha`: animate Gaussian-splat humans in 3DGS scenes. A thin command line over the library crates: each
//! subcommand reads files and writes one file.

use anyhow::Result;
use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

mod args;
mod avatar_cmd;
mod demo;
mod eval_cmd;
mod inspect_cmd;
mod motion_cmd;
mod nav_cmd;
mod policy_cmd;
mod pose_cmd;
mod refine_cmd;
mod render_cmd;
mod run_cmd;
mod scene_cmd;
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
encodes the frames as an MP4 with ffmpeg, or as an animated PNG (`.png`/`.apng`, or when ffmpeg is missing).")]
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
    Avatar(Box<avatar_cmd::AvatarArgs>),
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
    /// Train the locomotion policy (PPO in the motion model's latent space, with the walkability grid)
    #[command(
        name = "train-policy",
        long_about = "Train AHA's RL locomotion controller: a policy whose action is the motion model's DDIM start noise (DART's reach-location network plus an encoder of the 16 x 16 egocentric walkability grid), trained by PPO in batches of agents walking A* routes waypoint by waypoint in procedural furnished rooms and corridors (navmaps built by the navmap pipeline). Rewards: progress, waypoint success, collision, foot-floor contact, foot skating, facing, rotation (weights in `motion_latent::locomotion`). Curriculum: routes from --route-min..--route-max growing to --far and start turns from 60 to 180 degrees over the first half. A progress line per iteration; OUT/curve.csv, OUT/checkpoint.safetensors (the same command resumes it), OUT/policy.safetensors at the end."
    )]
    TrainPolicy(Box<policy_cmd::TrainPolicyArgs>),
    /// Walks on held-out rooms by the policy, side by side with the optimisation controller
    #[command(
        name = "evaluate-policy",
        long_about = "Walk held-out procedural rooms (--layouts, alternately furnished rooms and corridors, seeds from --first; never trained on) and any --navmap, --seeds walks each between walkable points --route-min..--route-max m apart by A*, with the policy (and --also policies, e.g. the one without the grid) and the optimisation controller through the same scene controller (`aha motion --script`; the stop at the goal stays optimisation). Per controller: success (pelvis within 0.3 m of the goal at the end), collision frames (pelvis over a blocked cell or a joint deeper than 2 cm in phi), runs with at most 3 % collision frames, the skating ratio on the walks, time to the goal and frames of motion per second of computation."
    )]
    EvaluatePolicy(Box<policy_cmd::EvaluatePolicyArgs>),
    /// The AHA demo: a human enters a generated room, sits on the sofa, stands, reaches onto the table (an aha run pipeline)
    #[command(
        long_about = "The first thing to run: on the embedded defaults only (no input files, no network), write OUT/pipeline.toml and run it as `aha run` does: a generated furnished room (`aha scene furnished`, layout --room or the next with a sofa), its navmap, a script in which the default avatar enters through the door, walks to the sofa, sits on it, stays 2 s, stands up and reaches onto the nearest table (the default motion model with the scene controller), the default avatar posed with it, contact refinement against the room, a follow-camera and an orbit-camera render (OUT/render_follow/, OUT/render_orbit/ and OUT/follow.mp4, OUT/orbit.mp4 with ffmpeg, else animated PNGs .apng) and `aha eval`'s OUT/metrics.json. Every artifact stays in OUT; `aha run OUT/pipeline.toml` re-runs only what changed."
    )]
    Demo {
        /// Output folder
        #[arg(long, default_value = "aha_demo")]
        out: PathBuf,
        /// Image size WxH
        #[arg(long, default_value = "640x360")]
        size: String,
        /// Random seed of the motion
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// The furnished layout (the first from this one with a sofa)
        #[arg(long, default_value_t = 0)]
        room: u64,
    },
    /// Pose an avatar with a motion and write the Gaussian track (posed_gaussians.bin)
    #[command(long_about = "Drive an avatar with a motion: for every frame, forward kinematics of the avatar's skeleton \
with the motion's joint rotations (axis-angle) and root translation, then linear blend skinning of the Gaussians \
(means, and covariances re-factored into rotations and scales). Joints are matched by name; an avatar joint the \
motion lacks, or a different parent, is an error naming the joints. With --navmap the track is placed in that \
navmap's scene (inverse of scene_to_nav), so `aha render` draws it with the scene.")]
    Pose(pose_cmd::PoseArgs),
    /// Contact refinement: move contact Gaussians so feet, seat and palms touch the scene and nothing penetrates it
    #[command(long_about = "AHA's contact refinement (Sec. 3.3) of a posed track (refined_gaussians.bin, the same track \
format, in the scene frame). Contacts of each sole, the seat and each palm come from the motion's `contacts` or are \
detected from its joints (|v_z| < --tau-v, a_z < --tau-a, within --gate of touching). Per frame, small translations \
of the parts' Gaussians minimise the paper's energy: a snap to the nearest scene centre and the soft distance d_β² at \
contact, max(0, r - d_β)² elsewhere, ‖T‖², temporal smoothness, plus a penetration term on the navmap's φ. \
--mode spread (default) solves one translation per part and spreads it to the part's neighbours with a smooth falloff \
(--spread-radius); --mode paper moves each contact Gaussian on its own. --off copies the track unchanged. --report \
writes penetration, contact distance, sliding, tearing and timings of the input and output.")]
    Refine(Box<refine_cmd::RefineArgs>),
    /// Build a procedural scene with known geometry (a furnished room, the test room) as a PLY
    Scene(scene_cmd::SceneArgs),
    /// How a scripted motion went in its scene: per-step goals, seat, stand and reach success, collisions, skating
    #[command(
        long_about = "Judge a motion written by `aha motion --script` in its navmap: per step (motion.npz's step_* arrays) the anchor joint against its target — walk: pelvis within 0.3 m of the goal, and its path against the A* route; sit: at least 1 s within 0.10 m / ±5 cm of the seated pelvis over the sit and the stay after it; stand: within 0.25 m / 8 cm of standing at the approach; reach: the hand (10 cm beyond the wrist joint along the forearm) within 5 cm of its point — success per verb, the deepest joint in the scene by the navmap's φ and the share of frames with a joint deeper than 2 cm, floor penetration, skating on the walks and jerk. With --track, --scene and --avatar also the track's penetration, contact distance and sliding (the figures `aha refine --report` gives). Writes metrics.json; prints a table."
    )]
    Eval(Box<eval_cmd::EvalArgs>),
    /// Run the whole pipeline from one file, skipping stages whose inputs and parameters are unchanged
    #[command(
        long_about = "Run scene -> navmap -> motion -> avatar -> pose -> refine -> render from PIPELINE (TOML), writing every artifact under the output folder with DESIGN.md's names (navmap.bin, motion.npz, avatar.bin, posed_gaussians.bin, refined_gaussians.bin, render_<camera>/ and a video per camera). Each stage is its subcommand, run in this process with the words --dry-run prints; a table of the file sets that subcommand's options by their long names ([navmap] metres_per_unit = 0.5, [refine] off = true, [render] size = \"640x360\", cameras = [\"follow\", \"orbit\"]). A stage is skipped when its record (OUT/.aha/STAGE.json) shows the same words and the same input content (SHA-256) and its outputs are as it wrote them; a stage whose inputs were rewritten with the same bytes is still up to date. A record is written only after its stage finished, so an interrupted run resumes at the stage it was in. Every stage's words are checked before any stage runs."
    )]
    Run(run_cmd::RunArgs),
    /// Body models: build the default body from MakeHuman files, or summarise a body file
    #[command(subcommand)]
    Body(avatar_cmd::BodyCommand),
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

/// Check that command-line words parse as a subcommand (`aha run` checks every stage before running any).
fn parse_words(words: &[String]) -> Result<()> {
    Cli::try_parse_from(std::iter::once("aha".to_string()).chain(words.iter().cloned())).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(())
}

/// Run one subcommand given as command-line words (`aha demo` chains stages this way).
fn run_words(words: &[String]) -> Result<()> {
    let cli = Cli::try_parse_from(std::iter::once("aha".to_string()).chain(words.iter().cloned())).map_err(|e| anyhow::anyhow!("{e}"))?;
    dispatch(cli.command)
}

fn dispatch(command: Command) -> Result<()> {
    match command {
        Command::Inspect { file, json, drop_invalid } => inspect_cmd::inspect(&file, json, drop_invalid),
        Command::Convert { input, output, drop_invalid, frame, sh_degree } => {
            inspect_cmd::convert(&input, &output, drop_invalid, frame, sh_degree)
        }
        Command::Render(args) => render_cmd::run(&args),
        Command::Body(cmd) => avatar_cmd::body(cmd),
        Command::Pose(args) => pose_cmd::run(&args),
        Command::Refine(args) => refine_cmd::run(&args),
        Command::Navmap(args) => nav_cmd::navmap(&args),
        Command::Motion(args) => motion_cmd::run(&args),
        Command::Train(args) => train_cmd::run(&args),
        Command::Evaluate(args) => train_cmd::evaluate(&args),
        Command::TrainPolicy(args) => policy_cmd::train_policy(&args),
        Command::EvaluatePolicy(args) => policy_cmd::evaluate_policy(&args),
        Command::Path(args) => nav_cmd::path(&args),
        Command::Scene(args) => scene_cmd::run(&args),
        Command::Eval(args) => eval_cmd::run(&args),
        Command::Run(args) => run_cmd::run(&args, parse_words, run_words),
        Command::Avatar(args) => avatar_cmd::run(&args),
        Command::Demo { out, size, seed, room } => demo::run(&out, &size, seed, room, |file| {
            let args = run_cmd::RunArgs { pipeline: file.to_path_buf(), out: None, force: Vec::new(), until: None, dry_run: false };
            run_cmd::run(&args, parse_words, run_words)
        }),
    }
}
