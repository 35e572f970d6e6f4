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

use crate::RenderError;
use crate::camera::Camera;
use gs_core::GaussianCloud;
use gs_core::cloud::sigmoid;
use rayon::prelude::*;

pub const TILE: usize = 16;
const ALPHA_THRESHOLD: f32 = 1.0 / 255.0;
const MAX_ALPHA: f32 = 0.99;
const TRANSMITTANCE_THRESHOLD: f32 = 1e-4;
const EPS_2D: f32 = 0.3;
const GAUSSIAN_EXTEND: f32 = 3.33;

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
        }
    }
}

impl GaussianView<'_> {
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
    fn check(&self) -> Result<(), RenderError> {
        let n = self.len();
        let k3 = gs_core::sh::coeff_count(self.sh_degree) * 3;
        if self.rotations.len() != n || self.log_scales.len() != n || self.opacity_logits.len() != n || self.sh.len() != n * k3 {
            return Err(RenderError::InvalidScene("Gaussian arrays of different lengths".into()));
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

/// Screen-space data of one visible Gaussian, packed into one cache line: blending reads these in depth order.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
struct Splat {
    xy: [f32; 2],
    conic: [f32; 3],
    opacity: f32,
    /// `ln(255 o)`: `α ≥ 1/255` exactly where `σ ≤ bound`.
    bound: f32,
    /// Half-height and half-width of the `σ ≤ bound` ellipse, `√(2·bound·Σ₂[1][1])` and `√(2·bound·Σ₂[0][0])`.
    half_height: f32,
    half_width: f32,
    colour: [f32; 3],
    depth: f32,
}

struct CameraF32 {
    r: [[f32; 3]; 3],
    t: [f32; 3],
    centre: [f64; 3],
    fx: f32,
    fy: f32,
    cx: f32,
    cy: f32,
    width: u32,
    height: u32,
}

impl CameraF32 {
    fn new(cam: &Camera) -> Self {
        let r = cam.rotation();
        let t = cam.translation();
        let k = cam.intrinsics;
        CameraF32 {
            r: [0, 1, 2].map(|i| [0, 1, 2].map(|j| r.col(j)[i] as f32)),
            t: t.as_vec3().to_array(),
            centre: cam.position().to_array(),
            fx: k.fx as f32,
            fy: k.fy as f32,
            cx: k.cx as f32,
            cy: k.cy as f32,
            width: k.width,
            height: k.height,
        }
    }
}

fn quat_to_mat(q: [f32; 4]) -> [[f32; 3]; 3] {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let (w, x, y, z) = (q[0] / n, q[1] / n, q[2] / n, q[3] / n);
    [
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ]
}

/// Project one Gaussian; `None` when culled.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn project_one(
    cam: &CameraF32,
    opts: &RenderOptions,
    tiles: (u32, u32),
    p: [f32; 3],
    q: [f32; 4],
    log_scale: [f32; 3],
    opacity_logit: f32,
    sh: &[f32],
    degree: u8,
) -> Option<(Splat, [u16; 4])> {
    let r = &cam.r;
    // Written out element by element: array `map` closures are not always inlined into the AVX2-compiled caller.
    let row = |i: usize| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + cam.t[i];
    let tc = [row(0), row(1), row(2)];
    let [x, y, z] = tc;
    if !(z >= opts.near && z <= opts.far) {
        return None;
    }
    let o = sigmoid(opacity_logit);
    if o < ALPHA_THRESHOLD {
        return None;
    }
    // Σ = M Mᵀ with M = R(q) diag(s), then Σc = W Σ Wᵀ.
    let rq = quat_to_mat(q);
    let s = [log_scale[0].exp(), log_scale[1].exp(), log_scale[2].exp()];
    let m = [
        [rq[0][0] * s[0], rq[0][1] * s[1], rq[0][2] * s[2]],
        [rq[1][0] * s[0], rq[1][1] * s[1], rq[1][2] * s[2]],
        [rq[2][0] * s[0], rq[2][1] * s[1], rq[2][2] * s[2]],
    ];
    // W M, then Σc = (W M)(W M)ᵀ.
    let mut wm = [[0.0f32; 3]; 3];
    for (i, out) in wm.iter_mut().enumerate() {
        for (j, o) in out.iter_mut().enumerate() {
            *o = r[i][0] * m[0][j] + r[i][1] * m[1][j] + r[i][2] * m[2][j];
        }
    }
    let sc = |i: usize, j: usize| wm[i][0] * wm[j][0] + wm[i][1] * wm[j][1] + wm[i][2] * wm[j][2];
    let (c00, c01, c02, c11, c12, c22) = (sc(0, 0), sc(0, 1), sc(0, 2), sc(1, 1), sc(1, 2), sc(2, 2));
    let (w, h) = (cam.width as f32, cam.height as f32);
    let tan_fovx = 0.5 * w / cam.fx;
    let tan_fovy = 0.5 * h / cam.fy;
    let lim_x_pos = (w - cam.cx) / cam.fx + 0.3 * tan_fovx;
    let lim_x_neg = cam.cx / cam.fx + 0.3 * tan_fovx;
    let lim_y_pos = (h - cam.cy) / cam.fy + 0.3 * tan_fovy;
    let lim_y_neg = cam.cy / cam.fy + 0.3 * tan_fovy;
    let rz = 1.0 / z;
    let rz2 = rz * rz;
    let tx = z * (x * rz).clamp(-lim_x_neg, lim_x_pos);
    let ty = z * (y * rz).clamp(-lim_y_neg, lim_y_pos);
    // J = [[fx/z, 0, -fx tx/z²], [0, fy/z, -fy ty/z²]]
    let j00 = cam.fx * rz;
    let j02 = -cam.fx * tx * rz2;
    let j11 = cam.fy * rz;
    let j12 = -cam.fy * ty * rz2;
    // Σ₂ = J Σc Jᵀ
    let a = j00 * (j00 * c00 + j02 * c02) + j02 * (j00 * c02 + j02 * c22) + EPS_2D;
    let b = j00 * (j11 * c01 + j12 * c02) + j02 * (j11 * c12 + j12 * c22);
    let c = j11 * (j11 * c11 + j12 * c12) + j12 * (j11 * c12 + j12 * c22) + EPS_2D;
    let det = a * c - b * b;
    if det.is_nan() || det <= 0.0 {
        return None;
    }
    let inv = 1.0 / det;
    let conic = [c * inv, -b * inv, a * inv];
    let mean = [cam.fx * x * rz + cam.cx, cam.fy * y * rz + cam.cy];
    let bound = (o / ALPHA_THRESHOLD).ln();
    let extend = GAUSSIAN_EXTEND.min((2.0 * bound).sqrt());
    let rx = (extend * a.sqrt()).ceil();
    let ry = (extend * c.sqrt()).ceil();
    if !(rx > 0.0 && ry > 0.0) || mean[0] + rx <= 0.0 || mean[0] - rx >= w || mean[1] + ry <= 0.0 || mean[1] - ry >= h {
        return None;
    }
    let tile = TILE as f32;
    let x0 = ((mean[0] - rx) / tile).floor().clamp(0.0, tiles.0 as f32) as u16;
    let x1 = ((mean[0] + rx) / tile).ceil().clamp(0.0, tiles.0 as f32) as u16;
    let y0 = ((mean[1] - ry) / tile).floor().clamp(0.0, tiles.1 as f32) as u16;
    let y1 = ((mean[1] + ry) / tile).ceil().clamp(0.0, tiles.1 as f32) as u16;
    if x0 >= x1 || y0 >= y1 {
        return None;
    }
    let colour = if degree == 0 {
        // The DC term does not depend on the view direction.
        let c0 = gs_core::sh::C0 as f32;
        [0, 1, 2].map(|ch| (c0 * sh[ch] + 0.5).max(0.0))
    } else {
        let dir = [0, 1, 2].map(|i| (p[i] as f64 - cam.centre[i]) as f32);
        let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
        let dir = if n > 0.0 { dir.map(|v| v / n) } else { [0.0, 0.0, 1.0] };
        gs_core::sh::eval_colour_f32(sh, degree, dir)
    };
    // Exact half-height of the σ ≤ bound ellipse: √(2·bound·Σ₂[1][1]).
    let half_height = (2.0 * bound * c).sqrt();
    let half_width = (2.0 * bound * a).sqrt();
    Some((Splat { xy: mean, conic, opacity: o, bound, half_height, half_width, colour, depth: z }, [x0, y0, x1, y1]))
}

/// Project `slots.len()` Gaussians of `s` from `first` on (culled ones get an empty rectangle).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn project_chunk_impl(
    cam: &CameraF32,
    opts: &RenderOptions,
    tiles: (u32, u32),
    s: &GaussianView<'_>,
    first: usize,
    slots: &mut [Splat],
    rects: &mut [[u16; 4]],
    k3: usize,
) {
    for (j, (slot, rect)) in slots.iter_mut().zip(rects.iter_mut()).enumerate() {
        let i = first + j;
        let sh = &s.sh[i * k3..(i + 1) * k3];
        (*slot, *rect) =
            project_one(cam, opts, tiles, s.positions[i], s.rotations[i], s.log_scales[i], s.opacity_logits[i], sh, s.sh_degree)
                .unwrap_or((Splat::default(), [0; 4]));
    }
}

/// The projection compiled for AVX2 + FMA (inline rounding instructions; no contraction, so identical results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[allow(clippy::too_many_arguments)]
fn project_chunk_avx2(
    cam: &CameraF32,
    opts: &RenderOptions,
    tiles: (u32, u32),
    s: &GaussianView<'_>,
    first: usize,
    slots: &mut [Splat],
    rects: &mut [[u16; 4]],
    k3: usize,
) {
    project_chunk_impl(cam, opts, tiles, s, first, slots, rects, k3)
}

#[allow(clippy::too_many_arguments)]
fn project_chunk(
    kern: Kernel,
    cam: &CameraF32,
    opts: &RenderOptions,
    tiles: (u32, u32),
    s: &GaussianView<'_>,
    first: usize,
    slots: &mut [Splat],
    rects: &mut [[u16; 4]],
    k3: usize,
) {
    match kern {
        // SAFETY: `kernel()` picks these only on CPUs with AVX2 and FMA.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 | Kernel::Avx512 => unsafe { project_chunk_avx2(cam, opts, tiles, s, first, slots, rects, k3) },
        _ => project_chunk_impl(cam, opts, tiles, s, first, slots, rects, k3),
    }
}

/// Stable LSD radix sort of `(key << 32 | value)` words by their high 32 bits.
fn radix_sort_by_high(words: &mut Vec<u64>, scratch: &mut Vec<u64>) {
    scratch.clear();
    scratch.resize(words.len(), 0);
    for pass in 0..4 {
        let shift = 32 + pass * 8;
        let mut counts = [0usize; 256];
        for w in words.iter() {
            counts[((w >> shift) & 0xff) as usize] += 1;
        }
        if counts.contains(&words.len()) {
            continue;
        }
        let mut sum = 0;
        for c in counts.iter_mut() {
            let n = *c;
            *c = sum;
            sum += n;
        }
        for &w in words.iter() {
            let d = ((w >> shift) & 0xff) as usize;
            scratch[counts[d]] = w;
            counts[d] += 1;
        }
        std::mem::swap(words, scratch);
    }
}

/// A raw pointer that may be shared across rayon tasks which write provably disjoint elements.
#[derive(Clone, Copy)]
struct DisjointWrites(*mut u32);
// SAFETY: only used by `bin_by_tile`, whose tasks write disjoint index ranges.
unsafe impl Send for DisjointWrites {}
unsafe impl Sync for DisjointWrites {}

impl DisjointWrites {
    /// # Safety
    /// `i` must be in bounds of the buffer and written by one task only.
    unsafe fn at(self, i: usize) -> *mut u32 {
        // SAFETY: guaranteed by the caller.
        unsafe { self.0.add(i) }
    }
}

/// Per-tile lists (CSR: `offsets[t]..offsets[t+1]` of `entries`) of the splats whose rectangles cover each tile, in
/// splat order. Counting and filling run in parallel over contiguous chunks of splats; chunk `c`'s entries of tile
/// `t` go after those of chunks `< c`, so every list keeps the splats' (depth) order.
fn bin_by_tile(rects: &[[u16; 4]], tiles: (u32, u32), offsets: &mut Vec<u32>, entries: &mut Vec<u32>) -> usize {
    let n_tiles = tiles.0 as usize * tiles.1 as usize;
    let chunk_len = rects.len().div_ceil(4 * rayon::current_num_threads()).max(4096);
    let chunks: Vec<&[[u16; 4]]> = rects.chunks(chunk_len).collect();
    let each_tile = |r: &[u16; 4], f: &mut dyn FnMut(usize)| {
        for ty in r[1]..r[3] {
            let row = ty as usize * tiles.0 as usize;
            for tx in r[0]..r[2] {
                f(row + tx as usize);
            }
        }
    };
    let mut counts: Vec<Vec<u32>> = chunks
        .par_iter()
        .map(|chunk| {
            let mut c = vec![0u32; n_tiles];
            for r in chunk.iter() {
                each_tile(r, &mut |t| c[t] += 1);
            }
            c
        })
        .collect();
    offsets.clear();
    offsets.resize(n_tiles + 1, 0);
    let mut total = 0u32;
    for t in 0..n_tiles {
        offsets[t] = total;
        for c in counts.iter_mut() {
            let n = c[t];
            c[t] = total; // becomes this chunk's write cursor for tile t
            total += n;
        }
    }
    offsets[n_tiles] = total;
    entries.clear();
    entries.resize(total as usize, 0);
    let out = DisjointWrites(entries.as_mut_ptr());
    chunks.par_iter().zip(counts.par_iter_mut()).enumerate().for_each(|(ci, (chunk, cursor))| {
        for (j, r) in chunk.iter().enumerate() {
            let g = (ci * chunk_len + j) as u32;
            each_tile(r, &mut |t| {
                // SAFETY: cursor[t] walks this chunk's own range of tile t's list, which no other chunk writes, and
                // stays below `total` (the length of `entries`).
                unsafe { *out.at(cursor[t] as usize) = g };
                cursor[t] += 1;
            });
        }
    });
    total as usize
}

/// Reusable buffers, so rendering a sequence allocates once.
#[derive(Default)]
pub struct Renderer {
    /// One slot per input Gaussian; culled ones keep an empty rectangle.
    projected: Vec<Splat>,
    projected_rects: Vec<[u16; 4]>,
    splats: Vec<Splat>,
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
        for s in sources {
            let k3 = gs_core::sh::coeff_count(s.sh_degree) * 3;
            let kern = kernel();
            let end = start + s.len();
            self.projected[start..end]
                .par_chunks_mut(4096)
                .zip(self.projected_rects[start..end].par_chunks_mut(4096))
                .enumerate()
                .for_each(|(c, (slots, rects))| project_chunk(kern, &cam, opts, tiles, s, c * 4096, slots, rects, k3));
            start = end;
        }
        phase("projection");

        // 2. Depth order of the visible ones (positive floats sort as their bits; the sort is stable, so ties keep
        //    input order), then per-tile lists in that order.
        self.order.clear();
        self.order.extend(
            self.projected_rects
                .iter()
                .zip(&self.projected)
                .enumerate()
                .filter(|(_, (r, _))| r[0] < r[2])
                .map(|(i, (_, sp))| ((sp.depth.to_bits() as u64) << 32) | i as u64),
        );
        let visible = self.order.len();
        radix_sort_by_high(&mut self.order, &mut self.scratch);
        let (projected, projected_rects) = (&self.projected, &self.projected_rects);
        self.order.par_iter().map(|w| projected[(*w & 0xffff_ffff) as usize]).collect_into_vec(&mut self.splats);
        self.order.par_iter().map(|w| projected_rects[(*w & 0xffff_ffff) as usize]).collect_into_vec(&mut self.rects);
        let entries = bin_by_tile(&self.rects, tiles, &mut self.tile_offsets, &mut self.tile_entries);

        phase("sort and binning");
        // 3. Blend, one band of tile rows per task.
        frame.width = cam.width;
        frame.height = cam.height;
        // Every pixel is written by the blend, so stale values need no clearing.
        frame.rgb.resize(width * height * 3, 0.0);
        frame.alpha.resize(width * height, 0.0);
        frame.depth.resize(width * height, 0.0);
        let bg = opts.background;
        let p = &self.splats;
        let kern = kernel();
        let mean_half_width = p.iter().map(|sp| sp.half_width as f64).sum::<f64>() / p.len().max(1) as f64;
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

/// `a·b + c`, fused (one rounding) in the kernels compiled for CPUs with FMA, plain elsewhere.
#[inline(always)]
fn madd<const FUSED: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FUSED { a.mul_add(b, c) } else { a * b + c }
}

/// `e^x` for `x ≤ 0` (Cephes `expf`: range reduction by ln 2, degree-6 polynomial, exponent bits), branch-free so
/// it vectorises; within about 1 ulp of libm over the range blending uses. Below -87 it returns 0-ish (α is then far
/// under 1/255 and the pair is skipped anyway).
#[inline(always)]
fn exp_neg<const FUSED: bool>(x: f32) -> f32 {
    const LOG2E: f32 = std::f32::consts::LOG2_E;
    const C1: f32 = 0.693_359_4;
    const C2: f32 = -2.121_944_4e-4;
    const ROUND: f32 = 12_582_912.0; // 1.5 · 2²³: adding and subtracting it rounds to an integer
    let x = x.max(-87.0);
    // `t = 1.5·2²³ + n` holds the integer `n = round(x·log₂e)` in its low mantissa bits, so 2ⁿ is built with integer
    // arithmetic only (a float-to-int `as` cast would saturate lane by lane and stop vectorisation).
    let t = x * LOG2E + ROUND;
    let n = t - ROUND;
    let r = madd::<FUSED>(-n, C2, madd::<FUSED>(-n, C1, x));
    let mut p = 1.987_569_1e-4f32;
    p = madd::<FUSED>(p, r, 1.398_199_9e-3);
    p = madd::<FUSED>(p, r, 8.333_452e-3);
    p = madd::<FUSED>(p, r, 4.166_579_6e-2);
    p = madd::<FUSED>(p, r, 1.666_666_5e-1);
    p = madd::<FUSED>(p, r, 0.5);
    let poly = madd::<FUSED>(p * r, r, r) + 1.0;
    poly * f32::from_bits(t.to_bits().wrapping_sub(0x4b40_0000).wrapping_add(127) << 23)
}

/// How far (pixels) row and span bounds are widened against rounding; pixels inside are still tested exactly.
const SLACK: f32 = 0.05;

/// Gaussians whose per-group work is gathered before blending (bounds the work done past full coverage).
const BATCH: usize = 128;

/// One Gaussian's contribution to one pixel group: everything the inner loop needs, packed together.
#[derive(Clone, Copy, Default)]
struct GroupEntry {
    /// `mean.x - centre.x` of the group's first pixel.
    dx0: f32,
    dy: f32,
    conic: [f32; 3],
    opacity: f32,
    colour: [f32; 3],
    depth: f32,
}

/// Blending state of one group of `N` pixels of a row, kept in registers while a list of Gaussians streams through.
#[derive(Clone, Copy)]
struct GroupState<const N: usize> {
    trans: [f32; N],
    r: [f32; N],
    g: [f32; N],
    b: [f32; N],
    depth: [f32; N],
    /// 1.0 while the pixel still blends, 0.0 once it is done (or outside the image).
    live: [f32; N],
}

impl<const N: usize> GroupState<N> {
    const BLANK: Self = GroupState { trans: [1.0; N], r: [0.0; N], g: [0.0; N], b: [0.0; N], depth: [0.0; N], live: [0.0; N] };
}

/// Blend `entries` (front to back) into one pixel group. Returns (blended pairs, pixels that finished).
#[inline(always)]
fn blend_group<const N: usize, const FUSED: bool>(st: &mut GroupState<N>, entries: &[GroupEntry]) -> (u32, u32) {
    let mut s = *st;
    let mut blended = [0u32; N];
    let mut finished = [0u32; N];
    for e in entries {
        let [a, b, c] = e.conic;
        let cdy2 = c * e.dy * e.dy;
        let bdy = b * e.dy;
        for l in 0..N {
            let dx = e.dx0 - l as f32;
            let sigma = madd::<FUSED>(bdy, dx, 0.5 * madd::<FUSED>(a * dx, dx, cdy2));
            let alpha = MAX_ALPHA.min(e.opacity * exp_neg::<FUSED>(-sigma));
            let t = s.trans[l];
            let valid = sigma >= 0.0 && alpha >= ALPHA_THRESHOLD && s.live[l] > 0.0;
            let next = t * (1.0 - alpha);
            let stop = valid && next <= TRANSMITTANCE_THRESHOLD;
            let blend = valid && !stop;
            let w = if blend { alpha * t } else { 0.0 };
            s.r[l] = madd::<FUSED>(e.colour[0], w, s.r[l]);
            s.g[l] = madd::<FUSED>(e.colour[1], w, s.g[l]);
            s.b[l] = madd::<FUSED>(e.colour[2], w, s.b[l]);
            s.depth[l] = madd::<FUSED>(e.depth, w, s.depth[l]);
            s.trans[l] = if blend { next } else { t };
            s.live[l] = if stop { 0.0 } else { s.live[l] };
            blended[l] += blend as u32;
            finished[l] += stop as u32;
        }
    }
    *st = s;
    (blended.iter().sum(), finished.iter().sum())
}

/// One tile's work: its depth-ordered splat ids, where it lies in the image, and the band of `TILE` output rows
/// (full image width) it writes into.
struct TileJob<'a> {
    splats: &'a [Splat],
    ids: &'a [u32],
    x0: usize,
    y0: usize,
    width: usize,
    height: usize,
    bg: [f32; 3],
    rgb: &'a mut [f32],
    alpha: &'a mut [f32],
    depth: &'a mut [f32],
}

/// Blend one tile; the output slices are the tile's band of rows (`TILE` rows of the full width).
///
/// Gaussians are taken in batches (in depth order); each is split into the `N`-pixel groups its exact ellipse
/// touches, then every group streams its list through registers. Per pixel the order of Gaussians is unchanged, so
/// this is exactly the sequential front-to-back blend.
#[inline(always)]
fn blend_tile_impl<const N: usize, const FUSED: bool>(job: TileJob<'_>, scratch: &mut [GroupEntry]) -> (u64, u64) {
    let TileJob { splats: p, ids, x0, y0, width, height, bg, rgb, alpha: alpha_out, depth: depth_out } = job;
    let per_row = TILE / N;
    let tw = TILE.min(width - x0);
    let th = TILE.min(height - y0);
    let mut groups = [GroupState::<N>::BLANK; TILE * 2];
    let n_groups = TILE * per_row;
    let mut group_live = [0u32; TILE * 2];
    for (gi, st) in groups.iter_mut().enumerate().take(n_groups) {
        let (row, lane0) = (gi / per_row, (gi % per_row) * N);
        if row < th {
            for l in 0..N {
                if lane0 + l < tw {
                    st.live[l] = 1.0;
                    group_live[gi] += 1;
                }
            }
        }
    }
    let mut remaining: u32 = group_live.iter().sum();
    // Each Gaussian of a batch adds at most one entry per group, so `BATCH` slots per group suffice.
    let mut counts = [0usize; TILE * 2];
    let (mut evaluated, mut blended) = (0u64, 0u64);
    let (fx0, fy0) = (x0 as f32 + 0.5, y0 as f32 + 0.5);
    for batch in ids.chunks(BATCH) {
        for &g in batch {
            let sp = &p[g as usize];
            let [mx, my] = sp.xy;
            let [a, b, c] = sp.conic;
            let bound = sp.bound;
            // Rows whose centre lies within the ellipse's height (plus `SLACK` pixels for rounding).
            let r_lo = (my - sp.half_height - SLACK - fy0).ceil().clamp(0.0, th as f32) as usize;
            let r_hi = ((my + sp.half_height + SLACK - fy0).floor() + 1.0).clamp(0.0, th as f32) as usize;
            let x_lo = mx - sp.half_width - fx0;
            let x_hi = mx + sp.half_width - fx0;
            if x_hi < -2.0 || x_lo > tw as f32 + 1.0 {
                continue;
            }
            for r in r_lo..r_hi {
                let dy = my - (fy0 + r as f32);
                // Solve ½a dx² + b dy dx + (½c dy² - bound) ≤ 0 for dx: the row's span (dx = mx - px, px = fx0 + i),
                // widened by `SLACK` each side.
                let disc = b * b * dy * dy - a * (c * dy * dy - 2.0 * bound);
                if disc < -1e-3 * (2.0 * a * bound) {
                    continue;
                }
                // With one group per row the span only decides whether the row is visited at all.
                let (g_lo, g_hi) = if N == TILE {
                    (0, 0)
                } else {
                    let root = disc.max(0.0).sqrt();
                    let inv_a = 1.0 / a;
                    let i_lo = (mx - (root - b * dy) * inv_a - SLACK - fx0).ceil().clamp(0.0, tw as f32) as usize;
                    let i_hi = ((mx + (root + b * dy) * inv_a + SLACK - fx0).floor() + 1.0).clamp(0.0, tw as f32) as usize;
                    if i_lo >= i_hi {
                        continue;
                    }
                    (i_lo / N, (i_hi - 1) / N)
                };
                for gc in g_lo..=g_hi {
                    let gi = r * per_row + gc;
                    if group_live[gi] > 0 {
                        scratch[gi * BATCH + counts[gi]] = GroupEntry {
                            dx0: mx - (fx0 + (gc * N) as f32),
                            dy,
                            conic: sp.conic,
                            opacity: sp.opacity,
                            colour: sp.colour,
                            depth: sp.depth,
                        };
                        counts[gi] += 1;
                    }
                }
            }
        }
        for gi in 0..n_groups {
            if counts[gi] == 0 {
                continue;
            }
            let list = &scratch[gi * BATCH..gi * BATCH + counts[gi]];
            let (bl, fin) = blend_group::<N, FUSED>(&mut groups[gi], list);
            evaluated += (list.len() * N) as u64;
            blended += bl as u64;
            group_live[gi] -= fin;
            remaining -= fin;
            counts[gi] = 0;
        }
        if remaining == 0 {
            break;
        }
    }
    for (gi, st) in groups.iter().enumerate().take(n_groups) {
        let (row, lane0) = (gi / per_row, (gi % per_row) * N);
        if row >= th {
            continue;
        }
        for l in 0..N.min(tw.saturating_sub(lane0)) {
            let px = row * width + x0 + lane0 + l;
            let t = st.trans[l];
            rgb[px * 3] = st.r[l] + t * bg[0];
            rgb[px * 3 + 1] = st.g[l] + t * bg[1];
            rgb[px * 3 + 2] = st.b[l] + t * bg[2];
            let a = 1.0 - t;
            alpha_out[px] = a;
            depth_out[px] = if a > 0.0 { st.depth[l] / a } else { 0.0 };
        }
    }
    (evaluated, blended)
}

/// The instruction sets a blending kernel is compiled for, chosen once per process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// 16-pixel groups (a whole tile row) in 512-bit registers, with FMA.
    Avx512,
    /// 8-pixel groups in 256-bit registers, with FMA.
    Avx2,
    /// 8-pixel groups, baseline instructions, no fused multiply-add.
    Portable,
}

/// The fastest kernel this CPU runs (`AHA_RENDER_KERNEL=portable|avx2|avx512` overrides, for comparisons).
pub fn kernel() -> Kernel {
    static CHOICE: std::sync::OnceLock<Kernel> = std::sync::OnceLock::new();
    *CHOICE.get_or_init(|| {
        #[cfg(target_arch = "x86_64")]
        let (avx512, avx2) = (
            std::arch::is_x86_feature_detected!("avx512f") && std::arch::is_x86_feature_detected!("fma"),
            std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma"),
        );
        #[cfg(not(target_arch = "x86_64"))]
        let (avx512, avx2) = (false, false);
        let best = if avx512 {
            Kernel::Avx512
        } else if avx2 {
            Kernel::Avx2
        } else {
            Kernel::Portable
        };
        match std::env::var("AHA_RENDER_KERNEL").as_deref() {
            Ok("portable") => Kernel::Portable,
            Ok("avx2") if avx2 => Kernel::Avx2,
            Ok("avx512") if avx512 => Kernel::Avx512,
            _ => best,
        }
    })
}

macro_rules! kernel_variant {
    ($name:ident, $features:literal, $n:literal) => {
        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = $features)]
        fn $name(job: TileJob<'_>, scratch: &mut [GroupEntry]) -> (u64, u64) {
            blend_tile_impl::<$n, true>(job, scratch)
        }
    };
}
kernel_variant!(blend_tile_avx2, "avx2,fma", 8);
kernel_variant!(blend_tile_avx512, "avx512f,avx2,fma", 16);
kernel_variant!(blend_tile_avx512_narrow, "avx512f,avx512vl,avx2,fma", 8);

/// Mean splat half-width (pixels) above which whole 16-pixel rows are blended at once on AVX-512; below it most
/// spans are short and 8-pixel groups waste fewer lanes (measured on the render benchmark's scenes).
const WIDE_SPLATS: f32 = 6.0;

fn blend_tile(kernel: Kernel, wide: bool, job: TileJob<'_>, scratch: &mut [GroupEntry]) -> (u64, u64) {
    match kernel {
        // SAFETY: `kernel()` only picks these when the CPU supports the features they were compiled for.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 if wide => unsafe { blend_tile_avx512(job, scratch) },
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 => unsafe { blend_tile_avx512_narrow(job, scratch) },
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx2 => unsafe { blend_tile_avx2(job, scratch) },
        _ => blend_tile_impl::<8, false>(job, scratch),
    }
}

/// Render a single cloud (convenience for one-off renders).
pub fn render_cloud(camera: &Camera, cloud: &GaussianCloud, opts: &RenderOptions) -> Result<Frame, RenderError> {
    Renderer::new().render(camera, &[GaussianView::from(cloud)], opts).map(|(f, _)| f)
}

/// Time the blending inner loop alone: `entries` Gaussians streamed through one 8-pixel group, `repeats` times,
/// with the portable instructions. Returns nanoseconds per (Gaussian, group) pair. For the benchmark only.
#[doc(hidden)]
pub fn kernel_ns_per_entry(entries: usize, repeats: usize) -> f64 {
    let list: Vec<GroupEntry> = (0..entries)
        .map(|i| GroupEntry { dx0: (i % 7) as f32 - 3.0, dy: 0.5, conic: [0.2, 0.01, 0.2], opacity: 0.02, colour: [0.5; 3], depth: 1.0 })
        .collect();
    let t = std::time::Instant::now();
    let mut sink = 0u32;
    for _ in 0..repeats {
        let mut st = GroupState::<8> { live: [1.0; 8], ..GroupState::BLANK };
        sink += blend_group::<8, false>(&mut st, &list).0;
    }
    std::hint::black_box(sink);
    t.elapsed().as_secs_f64() * 1e9 / (entries * repeats) as f64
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
        let mut splats: Vec<Splat> = (0..cloud.len())
            .filter_map(|i| {
                let sh = &cloud.sh[i * k3..(i + 1) * k3];
                project_one(
                    &c,
                    opts,
                    tiles,
                    cloud.positions[i],
                    cloud.rotations[i],
                    cloud.log_scales[i],
                    cloud.opacity_logits[i],
                    sh,
                    cloud.sh_degree,
                )
            })
            .map(|(s, _)| s)
            .collect();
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
    }
}
