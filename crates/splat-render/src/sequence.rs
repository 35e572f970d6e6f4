//! A rendered sequence (`aha render`): a static scene plus Gaussian tracks drawn at each frame, along a camera
//! path, written as `DIR/frames/NNNNNN.png` (frame numbers are positions on the whole path, so ranges rendered on
//! different machines merge), optional EXR with depth, and the cameras as `DIR/cameras.json`.
//!
//! [`CameraPath`] turns a path description (orbit, follow, a camera file) into cameras; [`render_sequence`] renders
//! them.

use std::path::{Path, PathBuf};
use std::time::Instant;

use glam::DVec3;
use gs_core::{GaussianCloud, Track};

use crate::output::{write_exr, write_png};
use crate::paths::{Follow, Orbit, cameras_to_json, follow, load_camera_file, orbit};
use crate::{Camera, Frame, GaussianView, Intrinsics, RenderError, RenderOptions, Renderer};

/// Where the cameras come from.
#[derive(Clone, Debug, PartialEq)]
pub enum CameraPath {
    /// Circle the reference cloud's robust centre (or `target`); `radius` defaults to framing its 2-98% box;
    /// `frames` to the longest track's frame count, else 120.
    Orbit { target: Option<DVec3>, radius: Option<f64>, elevation_deg: f64, turns: f64, frames: Option<usize>, up: DVec3 },
    /// Follow the mean of the tracks' Gaussians from behind (see [`Follow`]; its `fps` is the sequence's).
    Follow { distance: f64, height: f64, side_deg: f64, smoothing_s: f64, up: DVec3 },
    /// A camera file: aha cameras JSON, nerfstudio `transforms.json` or a COLMAP model folder.
    File(PathBuf),
}

/// The cameras of a path and what loading them noted (camera files may report skipped entries).
pub struct Cameras {
    pub cameras: Vec<Camera>,
    pub notes: Vec<String>,
}

/// Centre and a radius that frame the robust (2-98%) box of `cloud` with the vertical field of view `fov_deg`.
pub fn framing(cloud: &GaussianCloud, fov_deg: f64, aspect: f64) -> Option<(DVec3, f64)> {
    let (lo, hi) = cloud.quantile_bounds(0.02, 0.98)?;
    let lo = DVec3::from(lo.map(f64::from));
    let hi = DVec3::from(hi.map(f64::from));
    let half_diag = ((hi - lo).length() * 0.5).max(1e-6);
    let half_fov = 0.5 * fov_deg.to_radians() * aspect.min(1.0);
    Some(((lo + hi) * 0.5, half_diag / half_fov.sin() * 1.05))
}

/// The mean of all tracks' Gaussian centres at each frame (a shorter track holds its last frame).
pub fn track_centres(tracks: &[Track]) -> Result<Vec<DVec3>, RenderError> {
    let n = tracks.iter().map(|t| t.frame_count).max().unwrap_or(0);
    let mut centres = Vec::with_capacity(n);
    for t in 0..n {
        let mut sum = DVec3::ZERO;
        let mut count = 0usize;
        for tr in tracks {
            let f = tr.frame(t.min(tr.frame_count.saturating_sub(1)))?;
            for m in &f.means {
                sum += DVec3::from(m.map(f64::from));
            }
            count += f.means.len();
        }
        centres.push(sum / count.max(1) as f64);
    }
    Ok(centres)
}

impl CameraPath {
    /// The cameras for rendering `scene` and `tracks` at `size` (a camera file keeps its own size unless `size` is
    /// given) with the vertical field of view `fov_deg` (orbit and follow) at `fps`.
    pub fn cameras(
        &self,
        scene: Option<&GaussianCloud>,
        tracks: &[Track],
        size: Option<(u32, u32)>,
        fov_deg: f64,
        fps: f64,
    ) -> Result<Cameras, RenderError> {
        if !(fov_deg > 1.0 && fov_deg < 179.0) {
            return Err(RenderError::InvalidCamera(format!("the field of view {fov_deg} must be between 1 and 179 degrees")));
        }
        let (w, h) = size.unwrap_or((1280, 720));
        let k = Intrinsics::from_fov_y(w, h, fov_deg);
        let track_frames = tracks.iter().map(|t| t.frame_count).max();
        let cameras = match self {
            CameraPath::Orbit { target, radius, elevation_deg, turns, frames, up } => {
                let reference = match (scene, tracks.first()) {
                    (Some(s), _) => s.clone(),
                    (None, Some(t)) => t.frame_cloud(0)?,
                    (None, None) => return Err(RenderError::InvalidScene("nothing to render: no scene and no track".into())),
                };
                let (centre, framed) = framing(&reference, fov_deg, w as f64 / h as f64)
                    .ok_or_else(|| RenderError::InvalidScene("the scene is empty".into()))?;
                let o = Orbit {
                    target: target.unwrap_or(centre),
                    radius: radius.unwrap_or(framed),
                    elevation_deg: *elevation_deg,
                    start_azimuth_deg: 0.0,
                    turns: *turns,
                    frames: frames.or(track_frames).unwrap_or(120),
                    up: *up,
                };
                orbit(&o, k)?
            }
            CameraPath::Follow { distance, height, side_deg, smoothing_s, up } => {
                if tracks.is_empty() {
                    return Err(RenderError::InvalidCamera("a follow camera needs a track to follow".into()));
                }
                let f = Follow { distance: *distance, height: *height, side_deg: *side_deg, smoothing_s: *smoothing_s, fps, up: *up };
                follow(&f, &track_centres(tracks)?, k)?
            }
            CameraPath::File(path) => {
                let loaded = load_camera_file(path)?;
                let cameras = match size {
                    Some((w, h)) => loaded.cameras.iter().map(|c| Camera { intrinsics: c.intrinsics.resized(w, h), ..*c }).collect(),
                    None => loaded.cameras,
                };
                return Ok(Cameras { cameras, notes: loaded.notes });
            }
        };
        Ok(Cameras { cameras, notes: Vec::new() })
    }
}

/// What to render and where.
pub struct Sequence<'a> {
    pub scene: Option<&'a GaussianCloud>,
    pub tracks: &'a [Track],
    pub cameras: &'a [Camera],
    /// Frames `a..b` of the path (half-open); `None` renders all.
    pub frames: Option<(usize, usize)>,
    pub opts: RenderOptions,
    /// The output folder: frames go to `out/frames/`, the cameras to `out/cameras.json`.
    pub out: &'a Path,
    /// RGBA PNGs (alpha = coverage) instead of RGB.
    pub png_alpha: bool,
    /// Also write `NNNNNN.exr` (RGBA f32 plus depth).
    pub exr: bool,
}

/// What [`render_sequence`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct Rendered {
    /// The path frames rendered, `first..last`.
    pub first: usize,
    pub last: usize,
    pub frames_dir: PathBuf,
    pub width: u32,
    pub height: u32,
    pub seconds: f64,
}

/// Render `seq`, calling `progress(done, total, seconds so far)` after each frame.
pub fn render_sequence(seq: &Sequence, progress: &mut dyn FnMut(usize, usize, f64)) -> Result<Rendered, RenderError> {
    if seq.scene.is_none() && seq.tracks.is_empty() {
        return Err(RenderError::InvalidScene("nothing to render: give a scene and/or a track".into()));
    }
    let cameras = seq.cameras;
    if cameras.is_empty() {
        return Err(RenderError::InvalidCamera("the camera path has no cameras".into()));
    }
    let (first, last) = match seq.frames {
        Some((a, b)) => {
            if a >= cameras.len() {
                return Err(RenderError::InvalidCamera(format!("frames {a}..{b} start past the path's {} frames", cameras.len())));
            }
            (a, b.min(cameras.len()))
        }
        None => (0, cameras.len()),
    };
    let frames_dir = seq.out.join("frames");
    std::fs::create_dir_all(&frames_dir).map_err(|e| RenderError::Io { path: frames_dir.clone(), source: e })?;
    let cams_json = seq.out.join("cameras.json");
    gs_core::write_atomically(&cams_json, |w| serde_json::to_writer_pretty(w, &cameras_to_json(cameras)).map_err(std::io::Error::other))
        .map_err(RenderError::Write)?;
    // The scene does not move: its camera-independent projection data once, not once a frame.
    let prepared = seq.scene.map(|s| crate::Prepared::of(&GaussianView::from(s)));
    let mut renderer = Renderer::new();
    let mut frame = Frame { width: 0, height: 0, rgb: Vec::new(), alpha: Vec::new(), depth: Vec::new() };
    let start = Instant::now();
    for (i, t) in (first..last).enumerate() {
        let frames: Vec<GaussianCloud> =
            seq.tracks.iter().map(|tr| tr.frame_cloud(t.min(tr.frame_count.saturating_sub(1)))).collect::<Result<_, _>>()?;
        let mut views: Vec<GaussianView> = Vec::with_capacity(1 + frames.len());
        if let (Some(s), Some(p)) = (seq.scene, &prepared) {
            views.push(GaussianView::from(s).with_prepared(p));
        }
        views.extend(frames.iter().map(GaussianView::from));
        renderer.render_into(&cameras[t], &views, &seq.opts, &mut frame)?;
        write_png(&frame, &frames_dir.join(format!("{t:06}.png")), seq.png_alpha)?;
        if seq.exr {
            write_exr(&frame, &frames_dir.join(format!("{t:06}.exr")))?;
        }
        progress(i + 1, last - first, start.elapsed().as_secs_f64());
    }
    let k = cameras[first].intrinsics;
    Ok(Rendered { first, last, frames_dir, width: k.width, height: k.height, seconds: start.elapsed().as_secs_f64() })
}
