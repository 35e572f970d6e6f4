//! `aha render`: a scene plus Gaussian tracks along a camera path, to PNG/EXR frames and optionally a video.

use crate::args::{parse_axis, parse_range, parse_size, parse_vec3};
use anyhow::{Result, bail};
use glam::DVec3;
use gs_core::{ReadOptions, Track, read_scene};
use splat_render::RenderOptions;
use splat_render::output::write_video;
use splat_render::sequence::{CameraPath, Sequence, render_sequence};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(clap::Args, Debug)]
pub struct RenderArgs {
    /// The static scene (any scene format)
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// A Gaussian track (posed_gaussians.bin / refined_gaussians.bin) drawn at each frame; repeat for several
    #[arg(long = "track", value_name = "FILE")]
    pub tracks: Vec<PathBuf>,
    /// `orbit`, `follow` (needs --track), or a camera file: aha cameras JSON, nerfstudio transforms.json, or a
    /// COLMAP model folder (text or binary)
    #[arg(long, value_name = "orbit|follow|FILE")]
    pub camera: String,
    /// Output folder: frames go to DIR/frames/NNNNNN.png, the cameras used to DIR/cameras.json
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// Image size [default: 1280x720 for orbit/follow; a camera file's own size, which --size rescales]
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Vertical field of view of orbit/follow cameras, degrees
    #[arg(long, default_value_t = 50.0)]
    pub fov: f64,
    /// Also write DIR/frames/NNNNNN.exr (RGBA f32 plus a Z depth channel)
    #[arg(long)]
    pub exr: bool,
    /// Write RGBA PNGs (alpha = coverage) instead of RGB
    #[arg(long)]
    pub png_alpha: bool,
    /// Encode the rendered frames into this video: `.mp4` with ffmpeg (when ffmpeg is not installed, an animated
    /// PNG beside it, named `.apng`), `.png` / `.apng` as an animated PNG (no ffmpeg needed)
    #[arg(long, value_name = "FILE")]
    pub video: Option<PathBuf>,
    /// Frame rate of the video [default: the first track's, else 30]
    #[arg(long)]
    pub fps: Option<f64>,
    /// Render only frames A..B (half-open, 0-based) of the path, to split a long render across machines
    #[arg(long, value_name = "A..B", value_parser = parse_range)]
    pub frames: Option<(usize, usize)>,
    /// Background colour, r,g,b in [0, 1]
    #[arg(long, value_name = "R,G,B", default_value = "0,0,0", value_parser = parse_vec3)]
    pub background: DVec3,
    /// The scene's up axis for orbit/follow cameras: x, -x, y, -y, z or -z (INRIA/COLMAP captures are usually -y)
    #[arg(long, default_value = "-y", allow_hyphen_values = true, value_parser = parse_axis)]
    pub up: DVec3,
    /// Orbit centre [default: centre of the scene's 2-98% box]
    #[arg(long, value_name = "X,Y,Z", value_parser = parse_vec3)]
    pub target: Option<DVec3>,
    /// Orbit radius [default: far enough to frame the scene's 2-98% box]
    #[arg(long)]
    pub radius: Option<f64>,
    /// Orbit elevation above the horizontal plane, degrees
    #[arg(long, default_value_t = 20.0)]
    pub elevation: f64,
    /// Number of orbit frames [default: the first track's frame count, else 120]
    #[arg(long, value_name = "N")]
    pub orbit_frames: Option<usize>,
    /// Turns of the orbit over the path
    #[arg(long, default_value_t = 1.0)]
    pub turns: f64,
    /// Follow camera: horizontal distance to the subject, scene units
    #[arg(long, default_value_t = 3.0)]
    pub follow_distance: f64,
    /// Follow camera: height above the subject's centre, scene units
    #[arg(long, default_value_t = 1.0)]
    pub follow_height: f64,
    /// Follow camera: 0 = from behind, 90 = from the left side, degrees
    #[arg(long, default_value_t = 0.0)]
    pub follow_side: f64,
    /// Follow camera: smoothing time constant, seconds (0 = none)
    #[arg(long, default_value_t = 0.5)]
    pub follow_smoothing: f64,
    /// Skip scene Gaussians with non-finite values instead of failing
    #[arg(long)]
    pub drop_invalid: bool,
}

pub fn run(args: &RenderArgs) -> Result<()> {
    if args.scene.is_none() && args.tracks.is_empty() {
        bail!("nothing to render: give --scene and/or --track");
    }
    let scene = match &args.scene {
        Some(p) => {
            let s = read_scene(p, &ReadOptions { drop_invalid: args.drop_invalid })?;
            if s.dropped > 0 {
                eprintln!("aha: dropped {} Gaussians with invalid values from {}", s.dropped, p.display());
            }
            Some(s.cloud)
        }
        None => None,
    };
    let tracks: Vec<Track> = args.tracks.iter().map(|p| Track::open(p)).collect::<Result<_, _>>()?;
    let fps = args.fps.or(tracks.first().map(|t| t.fps)).unwrap_or(30.0);
    if !(fps.is_finite() && fps > 0.0) {
        bail!("--fps {fps} must be positive");
    }
    let path = match args.camera.as_str() {
        "orbit" => CameraPath::Orbit {
            target: args.target,
            radius: args.radius,
            elevation_deg: args.elevation,
            turns: args.turns,
            frames: args.orbit_frames,
            up: args.up,
        },
        "follow" => CameraPath::Follow {
            distance: args.follow_distance,
            height: args.follow_height,
            side_deg: args.follow_side,
            smoothing_s: args.follow_smoothing,
            up: args.up,
        },
        file => CameraPath::File(PathBuf::from(file)),
    };
    let cameras = path.cameras(scene.as_ref(), &tracks, args.size, args.fov, fps)?;
    for n in &cameras.notes {
        eprintln!("aha: {}: {n}", args.camera);
    }
    let seq = Sequence {
        scene: scene.as_ref(),
        tracks: &tracks,
        cameras: &cameras.cameras,
        frames: args.frames,
        opts: RenderOptions { background: args.background.as_vec3().to_array(), ..Default::default() },
        out: &args.out,
        png_alpha: args.png_alpha,
        exr: args.exr,
    };
    let tty = std::io::stderr().is_terminal();
    let done = render_sequence(&seq, &mut |done, total, seconds| {
        if tty {
            let per = seconds / done as f64;
            eprint!("\raha: rendered {done}/{total} frames ({:.0} ms/frame, {:.0} s left)   ", per * 1e3, per * (total - done) as f64);
        }
    })?;
    if tty {
        eprintln!();
    }
    eprintln!(
        "aha: wrote {} frames ({}x{}) to {} in {:.1} s",
        done.last - done.first,
        done.width,
        done.height,
        done.frames_dir.display(),
        done.seconds
    );
    if let Some(video) = &args.video {
        let written = write_video(&done.frames_dir, done.first, fps, video)?;
        if written != *video {
            eprintln!("aha: ffmpeg is not installed, so the video is an animated PNG");
        }
        eprintln!("aha: wrote {}", written.display());
    }
    Ok(())
}
