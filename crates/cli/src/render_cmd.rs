//! `aha render`: a scene plus Gaussian tracks along a camera path, to PNG/EXR frames and optionally a video.

use anyhow::{Context, Result, bail};
use glam::DVec3;
use gs_core::{GaussianCloud, ReadOptions, Track, read_scene};
use splat_render::output::{encode_video, write_exr, write_png};
use splat_render::paths::{Follow, Orbit, cameras_to_json, follow, load_camera_file, orbit};
use splat_render::{Camera, GaussianView, Intrinsics, RenderOptions, Renderer};
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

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
    /// Encode the rendered frames into this MP4 with ffmpeg (must be installed)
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
    #[arg(long, default_value = "-y", value_parser = parse_axis)]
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

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or("expected WxH, e.g. 1280x720")?;
    let w: u32 = w.trim().parse().map_err(|_| format!("bad width `{w}`"))?;
    let h: u32 = h.trim().parse().map_err(|_| format!("bad height `{h}`"))?;
    if w == 0 || h == 0 || w > splat_render::camera::MAX_SIDE || h > splat_render::camera::MAX_SIDE {
        return Err(format!("{w}x{h}: each side must be 1..={}", splat_render::camera::MAX_SIDE));
    }
    Ok((w, h))
}

fn parse_range(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s.split_once("..").ok_or("expected A..B")?;
    let a: usize = a.parse().map_err(|_| format!("bad start `{a}`"))?;
    let b: usize = b.parse().map_err(|_| format!("bad end `{b}`"))?;
    if b <= a {
        return Err(format!("empty range {a}..{b}"));
    }
    Ok((a, b))
}

/// `N` finite numbers separated by commas, e.g. `1.5,-2,0`.
pub fn parse_numbers<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected {N} numbers separated by commas, got `{s}`"))?;
    let arr: [f64; N] = v.try_into().map_err(|_| format!("expected {N} numbers separated by commas, got `{s}`"))?;
    if !arr.iter().all(|x| x.is_finite()) {
        return Err(format!("expected {N} finite numbers, got `{s}`"));
    }
    Ok(arr)
}

pub fn parse_vec3(s: &str) -> Result<DVec3, String> {
    parse_numbers::<3>(s).map(DVec3::from_array)
}

pub fn parse_axis(s: &str) -> Result<DVec3, String> {
    gs_core::transform::parse_signed_axis(s).ok_or_else(|| format!("`{s}` is not one of x, -x, y, -y, z, -z"))
}

/// Centre and a radius that frames the robust box of `cloud` with the given vertical field of view.
fn framing(cloud: &GaussianCloud, fov_deg: f64, aspect: f64) -> Option<(DVec3, f64)> {
    let (lo, hi) = cloud.quantile_bounds(0.02, 0.98)?;
    let lo = DVec3::from(lo.map(f64::from));
    let hi = DVec3::from(hi.map(f64::from));
    let half_diag = ((hi - lo).length() * 0.5).max(1e-6);
    let half_fov = 0.5 * fov_deg.to_radians() * aspect.min(1.0);
    Some(((lo + hi) * 0.5, half_diag / half_fov.sin() * 1.05))
}

pub fn run(args: &RenderArgs) -> Result<()> {
    if args.scene.is_none() && args.tracks.is_empty() {
        bail!("nothing to render: give --scene and/or --track");
    }
    if !(args.fov > 1.0 && args.fov < 179.0) {
        bail!("--fov {} must be between 1 and 179 degrees", args.fov);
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
    let track_frames = tracks.iter().map(|t| t.frame_count).max();
    let fps = args.fps.or(tracks.first().map(|t| t.fps)).unwrap_or(30.0);
    if !(fps.is_finite() && fps > 0.0) {
        bail!("--fps {fps} must be positive");
    }
    let (w, h) = args.size.unwrap_or((1280, 720));
    let k = Intrinsics::from_fov_y(w, h, args.fov);
    let reference_cloud = match (&scene, tracks.first()) {
        (Some(s), _) => s.clone(),
        (None, Some(t)) => t.frame_cloud(0)?,
        (None, None) => unreachable!("checked above"),
    };
    let cameras: Vec<Camera> = match args.camera.as_str() {
        "orbit" => {
            let (centre, radius) = framing(&reference_cloud, args.fov, w as f64 / h as f64).context("the scene is empty")?;
            let frames = args.orbit_frames.or(track_frames).unwrap_or(120);
            let o = Orbit {
                target: args.target.unwrap_or(centre),
                radius: args.radius.unwrap_or(radius),
                elevation_deg: args.elevation,
                start_azimuth_deg: 0.0,
                turns: args.turns,
                frames,
                up: args.up,
            };
            orbit(&o, k)?
        }
        "follow" => {
            if tracks.is_empty() {
                bail!("--camera follow needs a --track to follow");
            }
            let n = track_frames.unwrap_or(0);
            let mut centres = Vec::with_capacity(n);
            for t in 0..n {
                let mut sum = DVec3::ZERO;
                let mut count = 0usize;
                for tr in &tracks {
                    let f = tr.frame(t.min(tr.frame_count.saturating_sub(1)))?;
                    for m in &f.means {
                        sum += DVec3::from(m.map(f64::from));
                    }
                    count += f.means.len();
                }
                centres.push(sum / count.max(1) as f64);
            }
            let f = Follow {
                distance: args.follow_distance,
                height: args.follow_height,
                side_deg: args.follow_side,
                smoothing_s: args.follow_smoothing,
                fps,
                up: args.up,
            };
            follow(&f, &centres, k)?
        }
        file => {
            let loaded = load_camera_file(Path::new(file))?;
            for n in &loaded.notes {
                eprintln!("aha: {file}: {n}");
            }
            match args.size {
                Some((w, h)) => loaded.cameras.iter().map(|c| Camera { intrinsics: c.intrinsics.resized(w, h), ..*c }).collect(),
                None => loaded.cameras,
            }
        }
    };
    let (first, last) = match args.frames {
        Some((a, b)) => {
            if a >= cameras.len() {
                bail!("--frames {a}..{b} starts past the path's {} frames", cameras.len());
            }
            (a, b.min(cameras.len()))
        }
        None => (0, cameras.len()),
    };
    let frames_dir = args.out.join("frames");
    std::fs::create_dir_all(&frames_dir).with_context(|| format!("cannot create {}", frames_dir.display()))?;
    let cams_json = args.out.join("cameras.json");
    gs_core::write_atomically(&cams_json, |w| serde_json::to_writer_pretty(w, &cameras_to_json(&cameras)).map_err(std::io::Error::other))
        .with_context(|| format!("cannot write {}", cams_json.display()))?;

    let opts = RenderOptions { background: args.background.as_vec3().to_array(), ..Default::default() };
    let mut renderer = Renderer::new();
    let mut frame = splat_render::Frame { width: 0, height: 0, rgb: Vec::new(), alpha: Vec::new(), depth: Vec::new() };
    let tty = std::io::stderr().is_terminal();
    let start = Instant::now();
    for (i, t) in (first..last).enumerate() {
        let frames: Vec<GaussianCloud> =
            tracks.iter().map(|tr| tr.frame_cloud(t.min(tr.frame_count.saturating_sub(1)))).collect::<Result<_, _>>()?;
        let mut views: Vec<GaussianView> = Vec::with_capacity(1 + frames.len());
        if let Some(s) = &scene {
            views.push(GaussianView::from(s));
        }
        views.extend(frames.iter().map(GaussianView::from));
        renderer.render_into(&cameras[t], &views, &opts, &mut frame)?;
        write_png(&frame, &frames_dir.join(format!("{t:06}.png")), args.png_alpha)?;
        if args.exr {
            write_exr(&frame, &frames_dir.join(format!("{t:06}.exr")))?;
        }
        if tty {
            let done = i + 1;
            let per = start.elapsed().as_secs_f64() / done as f64;
            let left = per * (last - first - done) as f64;
            eprint!("\raha: rendered {done}/{} frames ({:.0} ms/frame, {left:.0} s left)   ", last - first, per * 1e3);
        }
    }
    if tty {
        eprintln!();
    }
    eprintln!(
        "aha: wrote {} frames ({}x{}) to {} in {:.1} s",
        last - first,
        cameras[first].intrinsics.width,
        cameras[first].intrinsics.height,
        frames_dir.display(),
        start.elapsed().as_secs_f64()
    );
    if let Some(video) = &args.video {
        encode_video(&frames_dir, first, fps, video)?;
        eprintln!("aha: wrote {}", video.display());
    }
    Ok(())
}
