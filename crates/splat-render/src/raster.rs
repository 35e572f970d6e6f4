//! The 3DGS forward rasteriser (Kerbl et al. 2023), in gsplat's "classic" conventions (nerfstudio gsplat v1.6
//! `ProjectionEWA3DGSFused.cu`, `RasterizeToPixels3DGSFwd.cu`; see `shared/reference/formats_and_rasterizer.md` §2):
//!
//! 1. Projection, per Gaussian: `t = W μ + w`; cull `t.z` outside `[near, far]`; `Σ = R S Sᵀ Rᵀ`; EWA
//!    `Σ₂ = J W Σ Wᵀ Jᵀ` with `t.x/t.z`, `t.y/t.z` clamped to `1.3·tan(fov/2)` (per side, for off-centre principal
//!    points) inside `J`; `Σ₂ += 0.3 I`; conic `Σ₂⁻¹`; opacity-aware extent `min(3.33, √(2 ln(255 o)))·√diag(Σ₂)`;
//!    colour from SH at `normalize(μ - camera centre)`, `+0.5`, clamped at 0.
//! 2. Binning: 16x16 tiles; Gaussians sorted by view depth once (stable, so ties keep input order), then scattered
//!    into per-tile lists, which are therefore front to back.
//! 3. Blending, per pixel (centre `+0.5`), front to back: `σ = ½(a dx² + c dy²) + b dx dy`, skip `σ < 0`;
//!    `α = min(0.99, o e^{-σ})`, skip `α < 1/255`; `T' = T(1-α)`; stop without blending once `T' ≤ 1e-4`;
//!    `C += α T c`. Output `C + T·background`, alpha `1 - T`, and expected depth `Σ α T z / Σ α T`.
//!
//! For speed each Gaussian only visits the pixel groups of a tile where `α ≥ 1/255` is possible: the rows within its
//! exact `σ ≤ ln(255 o)` ellipse and, per row, the span solving that quadratic (widened by a pixel; every pixel of a
//! visited group is still tested exactly), so the result is the same as testing every pixel of every tile.

//!
//! The steps live in [`crate::project`], [`crate::binning`] and [`crate::blend`]; this module holds the constants
//! they share, the public types and the [`Renderer`] that runs them.

use crate::RenderError;
use crate::binning::{bin_by_tile, radix_sort_by_high};
use crate::blend::{BATCH, GroupEntry, TileJob, WIDE_SPLATS, blend_tile};
use crate::camera::Camera;
pub use crate::project::Prepared;
use crate::project::{CameraF32, Projection, Splat};
use gs_core::GaussianCloud;
use rayon::prelude::*;

pub use crate::blend::{Kernel, kernel, kernel_ns_per_entry};

/// Tile side (pixels), gsplat's `tile_size`.
pub const TILE: usize = 16;
/// Pairs with `α` below this are skipped (gsplat `ALPHA_THRESHOLD`).
pub(crate) const ALPHA_THRESHOLD: f32 = 1.0 / 255.0;
/// `α` is clamped to at most this.
pub(crate) const MAX_ALPHA: f32 = 0.99;
/// A pixel stops blending once its transmittance would fall to this.
pub(crate) const TRANSMITTANCE_THRESHOLD: f32 = 1e-4;
/// Added to the 2D covariance's diagonal (gsplat `eps2d`, the low-pass filter).
pub(crate) const EPS_2D: f32 = 0.3;
/// Largest extent of a splat, in standard deviations (3.33, opacity-aware below it).
pub(crate) const GAUSSIAN_EXTEND: f32 = 3.33;

/// Rendering parameters (defaults are gsplat's).
#[derive(Clone, Copy, Debug)]
pub struct RenderOptions {
    pub background: [f32; 3],
    pub near: f32,
    pub far: f32,
}

impl Default for RenderOptions {
    fn default() -> Self {
        Self { background: [0.0; 3], near: 0.01, far: 1e10 }
    }
}

/// Borrowed Gaussians in gs-core's parametrisation (a whole cloud, or one frame of a track).
#[derive(Clone, Copy, Debug)]
pub struct GaussianView<'a> {
    pub positions: &'a [[f32; 3]],
    pub rotations: &'a [[f32; 4]],
    pub log_scales: &'a [[f32; 3]],
    pub opacity_logits: &'a [f32],
    /// `[N, (degree+1)², 3]`.
    pub sh: &'a [f32],
    pub sh_degree: u8,
    /// The camera-independent part of the projection, computed once ([`GaussianView::with_prepared`]).
    pub prepared: Option<&'a Prepared>,
}

impl<'a> From<&'a GaussianCloud> for GaussianView<'a> {
    fn from(c: &'a GaussianCloud) -> Self {
        GaussianView {
            positions: &c.positions,
            rotations: &c.rotations,
            log_scales: &c.log_scales,
            opacity_logits: &c.opacity_logits,
            sh: &c.sh,
            sh_degree: c.sh_degree,
            prepared: None,
        }
    }
}

impl<'a> GaussianView<'a> {
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    /// The same Gaussians with their camera-independent projection data, `prepared` from this view by
    /// [`Prepared::of`] (a static scene rendered along a path prepares once). Checked by length when rendered.
    pub fn with_prepared(self, prepared: &'a Prepared) -> Self {
        GaussianView { prepared: Some(prepared), ..self }
    }

    fn check(&self) -> Result<(), RenderError> {
        let n = self.len();
        let k3 = gs_core::sh::coeff_count(self.sh_degree) * 3;
        if self.rotations.len() != n || self.log_scales.len() != n || self.opacity_logits.len() != n || self.sh.len() != n * k3 {
            return Err(RenderError::InvalidScene("Gaussian arrays of different lengths".into()));
        }
        if self.prepared.is_some_and(|p| p.len() != n) {
            return Err(RenderError::InvalidScene("prepared projection data for another number of Gaussians".into()));
        }
        Ok(())
    }
}

/// One rendered image: row-major, top row first.
#[derive(Clone, Debug, PartialEq)]
pub struct Frame {
    pub width: u32,
    pub height: u32,
    /// `[H, W, 3]`, background composited.
    pub rgb: Vec<f32>,
    /// `[H, W]`, `1 - T`.
    pub alpha: Vec<f32>,
    /// `[H, W]`, expected view depth of the blended Gaussians (0 where nothing was blended).
    pub depth: Vec<f32>,
}

/// Work counters of one render.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct RenderStats {
    pub gaussians: usize,
    /// Gaussians that survived culling.
    pub visible: usize,
    /// (Gaussian, tile) pairs.
    pub tile_entries: usize,
    /// (pixel, Gaussian) pairs whose `σ` was evaluated.
    pub evaluated: u64,
    /// (pixel, Gaussian) pairs actually blended.
    pub blended: u64,
}

/// Reusable buffers, so rendering a sequence allocates once.
#[derive(Default)]
pub struct Renderer {
    /// One slot per input Gaussian; culled ones keep an empty rectangle.
    projected: Vec<Splat>,
    projected_rects: Vec<[u16; 4]>,
    rects: Vec<[u16; 4]>,
    order: Vec<u64>,
    scratch: Vec<u64>,
    tile_offsets: Vec<u32>,
    tile_entries: Vec<u32>,
}

impl Renderer {
    pub fn new() -> Self {
        Self::default()
    }

    /// Render the union of `sources` (e.g. a scene and any number of track frames) from `camera`.
    pub fn render(
        &mut self,
        camera: &Camera,
        sources: &[GaussianView<'_>],
        opts: &RenderOptions,
    ) -> Result<(Frame, RenderStats), RenderError> {
        let mut frame = Frame { width: 0, height: 0, rgb: Vec::new(), alpha: Vec::new(), depth: Vec::new() };
        let stats = self.render_into(camera, sources, opts, &mut frame)?;
        Ok((frame, stats))
    }

    /// [`Renderer::render`] into an existing frame, whose buffers are reused (no allocation when the size is
    /// unchanged, which matters for long sequences).
    pub fn render_into(
        &mut self,
        camera: &Camera,
        sources: &[GaussianView<'_>],
        opts: &RenderOptions,
        frame: &mut Frame,
    ) -> Result<RenderStats, RenderError> {
        camera.intrinsics.validate()?;
        let total: usize = sources.iter().map(GaussianView::len).sum();
        if total == 0 {
            return Err(RenderError::InvalidScene("there are no Gaussians to render (empty scene and tracks)".into()));
        }
        if total >= u32::MAX as usize {
            return Err(RenderError::InvalidScene(format!("{total} Gaussians is more than one render can index")));
        }
        for s in sources {
            s.check()?;
        }
        if !(opts.near > 0.0 && opts.far > opts.near && opts.background.iter().all(|v| v.is_finite())) {
            return Err(RenderError::InvalidCamera(format!("near {} / far {} / background {:?}", opts.near, opts.far, opts.background)));
        }
        let cam = CameraF32::new(camera);
        let (width, height) = (cam.width as usize, cam.height as usize);
        let tiles = (width.div_ceil(TILE) as u32, height.div_ceil(TILE) as u32);

        let clock = std::time::Instant::now();
        let profile = std::env::var_os("AHA_RENDER_PROFILE").is_some();
        let phase = |name: &str| {
            if profile {
                eprintln!("render: {name} done at {:.1} ms", clock.elapsed().as_secs_f64() * 1e3);
            }
        };
        // 1. Project every Gaussian of every source in parallel, into one slot each (culled: empty rectangle).
        self.projected.resize(total, Splat::default());
        self.projected_rects.resize(total, [0; 4]);
        let mut start = 0;
        let kern = kernel();
        for s in sources {
            let job = Projection { cam: &cam, opts, tiles, source: s };
            let end = start + s.len();
            self.projected[start..end]
                .par_chunks_mut(4096)
                .zip(self.projected_rects[start..end].par_chunks_mut(4096))
                .enumerate()
                .for_each(|(c, (slots, rects))| job.chunk(kern, c * 4096, slots, rects));
            start = end;
        }
        phase("projection");

        // 2. Depth order of the visible ones (positive floats sort as their bits; the sort is stable, so ties keep
        //    input order), then per-tile lists in that order.
        self.order.clear();
        self.order.par_extend(
            self.projected_rects
                .par_iter()
                .zip(&self.projected)
                .enumerate()
                .filter(|(_, (r, _))| r[0] < r[2])
                .map(|(i, (_, sp))| ((sp.depth.to_bits() as u64) << 32) | i as u64),
        );
        let visible = self.order.len();
        radix_sort_by_high(&mut self.order, &mut self.scratch);
        let projected_rects = &self.projected_rects;
        self.order.par_iter().map(|w| projected_rects[(*w & 0xffff_ffff) as usize]).collect_into_vec(&mut self.rects);
        let entries = bin_by_tile(&self.rects, &self.order, tiles, &mut self.tile_offsets, &mut self.tile_entries);

        phase("sort and binning");
        if profile {
            eprintln!("render: {visible} of {total} Gaussians visible, {entries} (Gaussian, tile) pairs");
        }
        // 3. Blend, one band of tile rows per task.
        frame.width = cam.width;
        frame.height = cam.height;
        // Every pixel is written by the blend, so stale values need no clearing.
        frame.rgb.resize(width * height * 3, 0.0);
        frame.alpha.resize(width * height, 0.0);
        frame.depth.resize(width * height, 0.0);
        let bg = opts.background;
        let p = &self.projected;
        let kern = kernel();
        // Over the visible splats, in input order (only the kernel's speed depends on it).
        let half_widths = p.iter().zip(&self.projected_rects).filter(|(_, r)| r[0] < r[2]).map(|(sp, _)| sp.half_width as f64);
        let mean_half_width = half_widths.sum::<f64>() / visible.max(1) as f64;
        let wide = mean_half_width as f32 >= WIDE_SPLATS;
        if profile {
            eprintln!("render: mean splat half-width {mean_half_width:.1} px, {} kernel", if wide { "wide" } else { "narrow" });
        }
        let offsets = &self.tile_offsets;
        let list = &self.tile_entries;
        let counters: Vec<(u64, u64)> = frame
            .rgb
            .par_chunks_mut(TILE * width * 3)
            .zip(frame.alpha.par_chunks_mut(TILE * width))
            .zip(frame.depth.par_chunks_mut(TILE * width))
            .enumerate()
            .map(|(ty, ((rgb, alpha), depth))| {
                thread_local! {
                    static SCRATCH: std::cell::RefCell<Vec<GroupEntry>> = const { std::cell::RefCell::new(Vec::new()) };
                }
                SCRATCH.with_borrow_mut(|scratch| {
                    scratch.resize(2 * TILE * BATCH, GroupEntry::default());
                    let mut tile_counts = (0u64, 0u64);
                    for tx in 0..tiles.0 as usize {
                        let t = ty * tiles.0 as usize + tx;
                        let ids = &list[offsets[t] as usize..offsets[t + 1] as usize];
                        let job = TileJob {
                            splats: p,
                            ids,
                            x0: tx * TILE,
                            y0: ty * TILE,
                            width,
                            height,
                            bg,
                            rgb: &mut *rgb,
                            alpha: &mut *alpha,
                            depth: &mut *depth,
                        };
                        let c = blend_tile(kern, wide, job, scratch);
                        tile_counts.0 += c.0;
                        tile_counts.1 += c.1;
                    }
                    tile_counts
                })
            })
            .collect();
        phase("blending");
        let stats = RenderStats {
            gaussians: total,
            visible,
            tile_entries: entries,
            evaluated: counters.iter().map(|c| c.0).sum(),
            blended: counters.iter().map(|c| c.1).sum(),
        };
        Ok(stats)
    }
}

/// Render a single cloud (convenience for one-off renders).
pub fn render_cloud(camera: &Camera, cloud: &GaussianCloud, opts: &RenderOptions) -> Result<Frame, RenderError> {
    Renderer::new().render(camera, &[GaussianView::from(cloud)], opts).map(|(f, _)| f)
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DVec3;

    /// Every pixel against every visible Gaussian in depth order, scalar, with libm's `exp`: the definition the tiled,
    /// pruned, vectorised path must reproduce.
    fn reference(cam: &Camera, cloud: &GaussianCloud, opts: &RenderOptions) -> Frame {
        let c = CameraF32::new(cam);
        let tiles = ((c.width as usize).div_ceil(TILE) as u32, (c.height as usize).div_ceil(TILE) as u32);
        let k3 = cloud.sh_coeffs() * 3;
        let view = GaussianView::from(cloud);
        let job = Projection { cam: &c, opts, tiles, source: &view };
        let mut splats: Vec<Splat> = (0..cloud.len()).filter_map(|i| crate::project::project_one(&job, i, k3)).map(|(s, _)| s).collect();
        splats.sort_by(|a, b| a.depth.total_cmp(&b.depth));
        let (w, h) = (c.width as usize, c.height as usize);
        let mut f = Frame { width: c.width, height: c.height, rgb: vec![0.0; w * h * 3], alpha: vec![0.0; w * h], depth: vec![0.0; w * h] };
        for y in 0..h {
            for x in 0..w {
                let (px, py) = (x as f32 + 0.5, y as f32 + 0.5);
                let (mut t, mut col, mut d) = (1.0f32, [0.0f32; 3], 0.0f32);
                for s in &splats {
                    let (dx, dy) = (s.xy[0] - px, s.xy[1] - py);
                    let [a, b, cc] = s.conic;
                    let sigma = 0.5 * (a * dx * dx + cc * dy * dy) + b * dx * dy;
                    if sigma < 0.0 {
                        continue;
                    }
                    let alpha = MAX_ALPHA.min(s.opacity * (-sigma).exp());
                    if alpha < ALPHA_THRESHOLD {
                        continue;
                    }
                    let next = t * (1.0 - alpha);
                    if next <= TRANSMITTANCE_THRESHOLD {
                        break;
                    }
                    for (c, sc) in col.iter_mut().zip(s.colour) {
                        *c += sc * alpha * t;
                    }
                    d += s.depth * alpha * t;
                    t = next;
                }
                let i = y * w + x;
                for (ch, c) in col.iter().enumerate() {
                    f.rgb[i * 3 + ch] = c + t * opts.background[ch];
                }
                f.alpha[i] = 1.0 - t;
                f.depth[i] = if t < 1.0 { d / (1.0 - t) } else { 0.0 };
            }
        }
        f
    }

    #[test]
    fn tiled_pruned_vectorised_blending_equals_the_per_pixel_definition() {
        let mut seed = 0x1234_5678_9abc_def0u64;
        let mut rnd = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut cloud = GaussianCloud::with_capacity(3000, 1);
        for _ in 0..3000 {
            let p = [rnd() * 4.0 - 2.0, rnd() * 3.0 - 1.5, rnd() * 4.0 + 1.0];
            let q = [rnd() - 0.5, rnd() - 0.5, rnd() - 0.5, rnd() - 0.5];
            // From sub-pixel dots to splats spanning several tiles, elongated in any direction.
            let base = -5.0 + rnd() * 4.0;
            let s = [base + rnd() * 2.0, base + rnd() * 2.0, base];
            let sh: Vec<f32> = (0..12).map(|_| rnd() - 0.5).collect();
            cloud.push(p, q, s, rnd() * 8.0 - 5.0, &sh);
        }
        cloud.normalise_rotations();
        let k = crate::Intrinsics::from_fov_y(77, 45, 60.0);
        let cam = Camera::look_at(DVec3::new(0.1, -0.2, -1.0), DVec3::new(0.0, 0.0, 3.0), DVec3::new(0.0, -1.0, 0.0), k).unwrap();
        let opts = RenderOptions { background: [0.3, 0.5, 0.7], ..Default::default() };
        let want = reference(&cam, &cloud, &opts);
        let got = render_cloud(&cam, &cloud, &opts).unwrap();
        let err = |a: &[f32], b: &[f32]| a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        let (e_rgb, e_a) = (err(&got.rgb, &want.rgb), err(&got.alpha, &want.alpha));
        assert!(e_rgb < 2e-5 && e_a < 2e-5, "rgb {e_rgb}, alpha {e_a}");
        let covered: Vec<usize> = (0..want.alpha.len()).filter(|&i| want.alpha[i] > 0.5).collect();
        assert!(covered.len() > 1000, "the scene covers most of the image");
        let e_d = covered.iter().map(|&i| (got.depth[i] - want.depth[i]).abs()).fold(0.0f32, f32::max);
        assert!(e_d < 1e-3, "depth {e_d}");
        // Rendering is deterministic.
        assert_eq!(render_cloud(&cam, &cloud, &opts).unwrap(), got);
        // The prepared scene (a path's static scene) gives the same bits.
        let prepared = Prepared::of(&GaussianView::from(&cloud));
        let view = GaussianView::from(&cloud).with_prepared(&prepared);
        assert_eq!(Renderer::new().render(&cam, &[view], &opts).unwrap().0, got);
        let other = Prepared::of(&GaussianView::from(&GaussianCloud::with_capacity(0, 1)));
        let wrong = GaussianView::from(&cloud).with_prepared(&other);
        assert!(Renderer::new().render(&cam, &[wrong], &opts).is_err(), "prepared for another cloud is refused");
    }
}
