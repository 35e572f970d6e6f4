//! Step 1 of the rasteriser, per Gaussian: camera transform and near/far cull, `Σ = R S Sᵀ Rᵀ`, the EWA
//! projection with gsplat's 1.3·tan(fov/2) clamp and `+0.3` low-pass, the conic, the opacity-aware extent and tile
//! rectangle, and the SH colour toward the camera (see [`crate::raster`] for the constants). [`Prepared`] holds the
//! camera-independent part for a scene rendered from many cameras.

use gs_core::cloud::sigmoid;
use gs_core::cpu::Isa;

use crate::camera::Camera;
use crate::raster::{ALPHA_THRESHOLD, EPS_2D, GAUSSIAN_EXTEND, GaussianView, RenderOptions, TILE};

/// Screen-space data of one visible Gaussian, packed into one cache line: blending reads these in depth order.
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(64))]
pub(crate) struct Splat {
    pub(crate) xy: [f32; 2],
    pub(crate) conic: [f32; 3],
    pub(crate) opacity: f32,
    /// `ln(255 o)`: `α ≥ 1/255` exactly where `σ ≤ bound`.
    pub(crate) bound: f32,
    /// Half-height and half-width of the `σ ≤ bound` ellipse, `√(2·bound·Σ₂[1][1])` and `√(2·bound·Σ₂[0][0])`.
    pub(crate) half_height: f32,
    pub(crate) half_width: f32,
    pub(crate) colour: [f32; 3],
    pub(crate) depth: f32,
}

pub(crate) struct CameraF32 {
    pub(crate) r: [[f32; 3]; 3],
    pub(crate) t: [f32; 3],
    pub(crate) centre: [f64; 3],
    pub(crate) fx: f32,
    pub(crate) fy: f32,
    pub(crate) cx: f32,
    pub(crate) cy: f32,
    pub(crate) width: u32,
    pub(crate) height: u32,
}

impl CameraF32 {
    pub(crate) fn new(cam: &Camera) -> Self {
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

/// `e^{log s}` per axis: a Gaussian's scales.
#[inline(always)]
fn scales_of(log_scale: [f32; 3]) -> [f32; 3] {
    [log_scale[0].exp(), log_scale[1].exp(), log_scale[2].exp()]
}

/// `ln(255 o)` and the extent in standard deviations it allows, `min(3.33, √(2 ln(255 o)))`.
#[inline(always)]
fn bound_of(o: f32) -> (f32, f32) {
    let bound = (o / ALPHA_THRESHOLD).ln();
    (bound, GAUSSIAN_EXTEND.min((2.0 * bound).sqrt()))
}

/// The largest scale, squared.
#[inline(always)]
fn max_scale_sq(s: [f32; 3]) -> f32 {
    s[0].max(s[1]).max(s[2]).powi(2)
}

/// `M = R(q) diag(s)`, so `Σ = M Mᵀ`.
#[inline(always)]
fn factor_of(q: [f32; 4], s: [f32; 3]) -> [[f32; 3]; 3] {
    let rq = quat_to_mat(q);
    [
        [rq[0][0] * s[0], rq[0][1] * s[1], rq[0][2] * s[2]],
        [rq[1][0] * s[0], rq[1][1] * s[1], rq[1][2] * s[2]],
        [rq[2][0] * s[0], rq[2][1] * s[1], rq[2][2] * s[2]],
    ]
}

/// What projection derives from a Gaussian alone, whatever the camera: its opacity `sigmoid(logit)`, with the
/// `ln(255 o)` bound and extent it implies, its largest scale squared and the covariance factor `M = R(q) diag(s)`.
/// A static scene rendered along a camera path is prepared once ([`Prepared::of`]) instead of once a frame; the
/// values are computed by the same operations as the unprepared path, so frames are bit-identical either way.
#[derive(Clone, Debug, Default)]
pub struct Prepared {
    opacity: Vec<f32>,
    /// `(ln(255 o), extent)`, see [`bound_of`].
    bound: Vec<(f32, f32)>,
    max_scale_sq: Vec<f32>,
    factor: Vec<[[f32; 3]; 3]>,
}

impl Prepared {
    /// Prepare every Gaussian of `view` (in parallel).
    pub fn of(view: &GaussianView<'_>) -> Prepared {
        use rayon::prelude::*;
        let n = view.len();
        let mut p =
            Prepared { opacity: vec![0.0; n], bound: vec![(0.0, 0.0); n], max_scale_sq: vec![0.0; n], factor: vec![[[0.0; 3]; 3]; n] };
        p.opacity.par_iter_mut().zip(p.bound.par_iter_mut()).zip(view.opacity_logits).for_each(|((o, b), l)| {
            *o = sigmoid(*l);
            *b = bound_of(*o);
        });
        p.max_scale_sq.par_iter_mut().zip(p.factor.par_iter_mut()).enumerate().for_each(|(i, (m2, f))| {
            let s = scales_of(view.log_scales[i]);
            *m2 = max_scale_sq(s);
            *f = factor_of(view.rotations[i], s);
        });
        p
    }

    /// How many Gaussians it was prepared for.
    pub fn len(&self) -> usize {
        self.opacity.len()
    }

    pub fn is_empty(&self) -> bool {
        self.opacity.is_empty()
    }
}

/// What projecting one source's Gaussians needs: the camera, the options, the tile grid and the source.
#[derive(Clone, Copy)]
pub(crate) struct Projection<'a> {
    pub(crate) cam: &'a CameraF32,
    pub(crate) opts: &'a RenderOptions,
    pub(crate) tiles: (u32, u32),
    pub(crate) source: &'a GaussianView<'a>,
}

/// Project Gaussian `i` of the source; `None` when culled.
#[inline(always)]
pub(crate) fn project_one(job: &Projection<'_>, i: usize, k3: usize) -> Option<(Splat, [u16; 4])> {
    let Projection { cam, opts, tiles, source: s } = *job;
    let (p, q, log_scale, opacity_logit) = (s.positions[i], s.rotations[i], s.log_scales[i], s.opacity_logits[i]);
    let (sh, degree) = (&s.sh[i * k3..(i + 1) * k3], s.sh_degree);
    let r = &cam.r;
    // Written out element by element: array `map` closures are not always inlined into the AVX2-compiled caller.
    let row = |i: usize| r[i][0] * p[0] + r[i][1] * p[1] + r[i][2] * p[2] + cam.t[i];
    let tc = [row(0), row(1), row(2)];
    let [x, y, z] = tc;
    if !(z >= opts.near && z <= opts.far) {
        return None;
    }
    let prepared = s.prepared;
    let o = match prepared {
        Some(pr) => pr.opacity[i],
        None => sigmoid(opacity_logit),
    };
    if o < ALPHA_THRESHOLD {
        return None;
    }
    let (scales, s2) = match prepared {
        Some(pr) => ([0.0; 3], pr.max_scale_sq[i]),
        None => {
            let s = scales_of(log_scale);
            (s, max_scale_sq(s))
        }
    };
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
    let mean = [cam.fx * x * rz + cam.cx, cam.fy * y * rz + cam.cy];
    // Off screen whatever its shape: Σc's largest eigenvalue is the largest scale squared, so Σ₂[0][0] ≤ (j00² +
    // j02²)·s²max + 0.3 (and Σ₂[1][1] likewise), and the extent below is at most 3.33 of its square root. A Gaussian
    // whose centre lies farther off screen than that bound (plus a pixel against rounding) is culled by the exact test
    // below as well, so culling it here, before its covariance, changes nothing.
    let rx_max = (GAUSSIAN_EXTEND * ((j00 * j00 + j02 * j02) * s2 + EPS_2D).sqrt()).ceil() + 1.0;
    let ry_max = (GAUSSIAN_EXTEND * ((j11 * j11 + j12 * j12) * s2 + EPS_2D).sqrt()).ceil() + 1.0;
    if mean[0] + rx_max <= 0.0 || mean[0] - rx_max >= w || mean[1] + ry_max <= 0.0 || mean[1] - ry_max >= h {
        return None;
    }
    // Σ = M Mᵀ with M = R(q) diag(s), then Σc = W Σ Wᵀ.
    let m = match prepared {
        Some(pr) => pr.factor[i],
        None => factor_of(q, scales),
    };
    // W M, then Σc = (W M)(W M)ᵀ.
    let mut wm = [[0.0f32; 3]; 3];
    for (i, out) in wm.iter_mut().enumerate() {
        for (j, o) in out.iter_mut().enumerate() {
            *o = r[i][0] * m[0][j] + r[i][1] * m[1][j] + r[i][2] * m[2][j];
        }
    }
    let sc = |i: usize, j: usize| wm[i][0] * wm[j][0] + wm[i][1] * wm[j][1] + wm[i][2] * wm[j][2];
    let (c00, c01, c02, c11, c12, c22) = (sc(0, 0), sc(0, 1), sc(0, 2), sc(1, 1), sc(1, 2), sc(2, 2));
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
    let (bound, extend) = match prepared {
        Some(pr) => pr.bound[i],
        None => bound_of(o),
    };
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

/// Project `slots.len()` Gaussians of the source from `first` on (culled ones get an empty rectangle).
#[inline(always)]
fn project_chunk_impl(job: &Projection<'_>, first: usize, slots: &mut [Splat], rects: &mut [[u16; 4]]) {
    let k3 = gs_core::sh::coeff_count(job.source.sh_degree) * 3;
    for (j, (slot, rect)) in slots.iter_mut().zip(rects.iter_mut()).enumerate() {
        (*slot, *rect) = project_one(job, first + j, k3).unwrap_or((Splat::default(), [0; 4]));
    }
}

/// The projection compiled for AVX2 + FMA (inline rounding instructions; no contraction, so identical results).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
fn project_chunk_avx2(job: &Projection<'_>, first: usize, slots: &mut [Splat], rects: &mut [[u16; 4]]) {
    project_chunk_impl(job, first, slots, rects)
}

impl Projection<'_> {
    /// Project the source's Gaussians `first..first + slots.len()` into `slots` and `rects`, with the instructions
    /// `isa` allows.
    pub(crate) fn chunk(&self, isa: Isa, first: usize, slots: &mut [Splat], rects: &mut [[u16; 4]]) {
        match isa {
            // SAFETY: `gs_core::cpu::isa` reports these levels only on CPUs with AVX2 and FMA.
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 | Isa::Avx512 => unsafe { project_chunk_avx2(self, first, slots, rects) },
            _ => project_chunk_impl(self, first, slots, rects),
        }
    }
}
