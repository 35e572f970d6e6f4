//! Side-by-side stills: one frame of two Gaussian tracks (e.g. the posed body before and after contact refinement)
//! over the same scene, from the same camera, written as one PNG, left | right, with a 4-pixel dark divider.
//!
//! [`close_up`] is the camera such a still wants: it looks at a body's centre from in front of it (the way it
//! faces) and a little to the side and above, close enough that contact with a seat or the floor is visible;
//! [`off_on_still`] is the two together for a refinement off | on comparison (`aha demo`'s still).

use std::path::Path;

use glam::DVec3;
use gs_core::{GaussianCloud, Track};

use crate::output::write_png;
use crate::raster::{Frame, GaussianView, RenderOptions, Renderer};
use crate::{Camera, Intrinsics, RenderError};

/// Divider width between the two halves (pixels).
pub const DIVIDER_PX: u32 = 4;

/// A camera `distance` metres from `centre` along `facing` (turned `side_deg` about `up`), `height` metres above
/// it, looking at it; image `size`, vertical field of view `fov_deg`.
pub fn close_up(centre: DVec3, facing: DVec3, up: DVec3, view: CloseUp, size: (u32, u32)) -> Result<Camera, RenderError> {
    let up = up.normalize_or_zero();
    let f = (facing - up * facing.dot(up)).normalize_or_zero();
    if up == DVec3::ZERO || f == DVec3::ZERO {
        return Err(RenderError::InvalidCamera("a close-up needs a facing that is not along up".into()));
    }
    let turned = glam::DQuat::from_axis_angle(up, view.side_deg.to_radians()) * f;
    let eye = centre + turned * view.distance + up * view.height;
    Camera::look_at(eye, centre, up, Intrinsics::from_fov_y(size.0, size.1, view.fov_deg))
}

/// Where a [`close_up`] camera stands.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CloseUp {
    pub distance: f64,
    pub height: f64,
    pub side_deg: f64,
    pub fov_deg: f64,
}

impl Default for CloseUp {
    fn default() -> Self {
        CloseUp { distance: 2.2, height: 0.5, side_deg: 35.0, fov_deg: 45.0 }
    }
}

/// Where an [`off_on_still`] looks from: the way the body faces (e.g. its seat's facing), the scene's up, the size
/// of each half in pixels and the close-up's placement.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StillView {
    pub facing: DVec3,
    pub up: DVec3,
    pub size: (u32, u32),
    pub close_up: CloseUp,
}

/// The refinement off | on still: frame `t` of the `posed` and the `refined` track over `scene`, from a
/// [`close_up`] of the refined body (its mean position).
pub fn off_on_still(
    scene: &GaussianCloud,
    [posed, refined]: [&Track; 2],
    t: usize,
    view: &StillView,
    opts: &RenderOptions,
    out: &Path,
) -> Result<(), RenderError> {
    let body = refined.frame_cloud(t)?;
    let n = body.len().max(1) as f64;
    let centre = body.positions.iter().fold(DVec3::ZERO, |a, p| a + DVec3::from(p.map(f64::from))) / n;
    let camera = close_up(centre, view.facing, view.up, view.close_up, view.size)?;
    side_by_side(Some(scene), [posed, refined], t, &camera, opts, out)
}

/// Render frame `t` of `left` and of `right` over `scene` with `camera` and write them side by side to `out`.
pub fn side_by_side(
    scene: Option<&GaussianCloud>,
    tracks: [&Track; 2],
    t: usize,
    camera: &Camera,
    opts: &RenderOptions,
    out: &Path,
) -> Result<(), RenderError> {
    let mut renderer = Renderer::new();
    let mut halves: Vec<Frame> = Vec::with_capacity(2);
    for track in tracks {
        let body = track.frame_cloud(t)?;
        let mut views: Vec<GaussianView> = scene.map(GaussianView::from).into_iter().collect();
        views.push(GaussianView::from(&body));
        halves.push(renderer.render(camera, &views, opts)?.0);
    }
    let (w, h) = (halves[0].width, halves[0].height);
    let total = 2 * w + DIVIDER_PX;
    let mut both = Frame {
        width: total,
        height: h,
        rgb: vec![0.15; (total * h * 3) as usize],
        alpha: vec![1.0; (total * h) as usize],
        depth: vec![0.0; (total * h) as usize],
    };
    for (k, half) in halves.iter().enumerate() {
        let x0 = k as u32 * (w + DIVIDER_PX);
        for y in 0..h {
            let src = (y * w * 3) as usize;
            let dst = ((y * total + x0) * 3) as usize;
            both.rgb[dst..dst + (w * 3) as usize].copy_from_slice(&half.rgb[src..src + (w * 3) as usize]);
        }
    }
    write_png(&both, out, false)
}
