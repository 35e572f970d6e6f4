//! Step 3 of the rasteriser, per pixel front to back: `σ = ½(a dx² + c dy²) + b dx dy` (skip `σ < 0`),
//! `α = min(0.99, o e^{-σ})` (skip `α < 1/255`), stop before blending once `T(1-α) ≤ 1e-4`, `C += α T c`; the output
//! `C + T·background`, alpha `1 - T` and expected depth. Each tile streams its Gaussians, in batches, through
//! groups of 8 or 16 pixels held in registers, visiting only the groups each Gaussian's exact `α ≥ 1/255` ellipse
//! reaches; kernels are compiled for AVX-512, AVX2 + FMA and portable instructions.

use crate::project::Splat;
use crate::raster::{ALPHA_THRESHOLD, MAX_ALPHA, TILE, TRANSMITTANCE_THRESHOLD};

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
pub(crate) const BATCH: usize = 128;

/// How many of a tile's splats ahead the blend asks the cache for. A tile's splats lie scattered over the projected
/// array (64 bytes each, tens of MB for a room), so without the hint a quarter of the blend's time went to waiting
/// for each splat's cache line (`perf annotate`: the load of `sp.xy`).
const PREFETCH_AHEAD: usize = 8;

/// Ask the cache for splat `id`'s line (a hint: no effect on results).
#[inline(always)]
fn prefetch(splats: &[Splat], id: Option<&u32>) {
    #[cfg(target_arch = "x86_64")]
    if let Some(s) = id.and_then(|&g| splats.get(g as usize)) {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        // SAFETY: a prefetch never faults and changes no state the program can observe; SSE is baseline on x86_64.
        unsafe { _mm_prefetch::<_MM_HINT_T0>((s as *const Splat).cast::<i8>()) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (splats, id);
}

/// One Gaussian's contribution to one pixel group: everything the inner loop needs, packed together.
#[derive(Clone, Copy, Default)]
pub(crate) struct GroupEntry {
    /// `mean.x - centre.x` of the group's first pixel.
    pub(crate) dx0: f32,
    pub(crate) dy: f32,
    pub(crate) conic: [f32; 3],
    pub(crate) opacity: f32,
    pub(crate) colour: [f32; 3],
    pub(crate) depth: f32,
}

/// Blending state of one group of `N` pixels of a row, kept in registers while a list of Gaussians streams through.
#[derive(Clone, Copy)]
pub(crate) struct GroupState<const N: usize> {
    pub(crate) trans: [f32; N],
    pub(crate) r: [f32; N],
    pub(crate) g: [f32; N],
    pub(crate) b: [f32; N],
    pub(crate) depth: [f32; N],
    /// 1.0 while the pixel still blends, 0.0 once it is done (or outside the image).
    pub(crate) live: [f32; N],
}

impl<const N: usize> GroupState<N> {
    pub(crate) const BLANK: Self = GroupState { trans: [1.0; N], r: [0.0; N], g: [0.0; N], b: [0.0; N], depth: [0.0; N], live: [0.0; N] };
}

/// Blend `entries` (front to back) into one pixel group. Returns (blended pairs, pixels that finished).
#[inline(always)]
pub(crate) fn blend_group<const N: usize, const FUSED: bool>(st: &mut GroupState<N>, entries: &[GroupEntry]) -> (u32, u32) {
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
pub(crate) struct TileJob<'a> {
    pub(crate) splats: &'a [Splat],
    pub(crate) ids: &'a [u32],
    pub(crate) x0: usize,
    pub(crate) y0: usize,
    pub(crate) width: usize,
    pub(crate) height: usize,
    pub(crate) bg: [f32; 3],
    pub(crate) rgb: &'a mut [f32],
    pub(crate) alpha: &'a mut [f32],
    pub(crate) depth: &'a mut [f32],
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
    for (bi, batch) in ids.chunks(BATCH).enumerate() {
        for (k, &g) in batch.iter().enumerate() {
            prefetch(p, ids.get(bi * BATCH + k + PREFETCH_AHEAD));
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

/// The instruction sets a blending kernel is compiled for: the workspace's one CPU dispatch.
pub use gs_core::cpu::Isa as Kernel;

/// The kernel this process blends with: [`gs_core::cpu::isa`] (the fastest the CPU runs; `AHA_KERNEL`, or the older
/// `AHA_RENDER_KERNEL`, overrides it for comparisons).
pub fn kernel() -> Kernel {
    gs_core::cpu::isa()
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
pub(crate) const WIDE_SPLATS: f32 = 6.0;

pub(crate) fn blend_tile(kernel: Kernel, wide: bool, job: TileJob<'_>, scratch: &mut [GroupEntry]) -> (u64, u64) {
    match kernel {
        // SAFETY: `gs_core::cpu::isa` reports these levels only when the CPU has AVX-512 F + VL, AVX2 and FMA (Avx512)
        // or AVX2 and FMA (Avx2), the features these variants were compiled for.
        #[cfg(target_arch = "x86_64")]
        Kernel::Avx512 if wide => unsafe { blend_tile_avx512(job, scratch) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above (AVX-512 F + VL, AVX2, FMA).
        Kernel::Avx512 => unsafe { blend_tile_avx512_narrow(job, scratch) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: as above (AVX2, FMA).
        Kernel::Avx2 => unsafe { blend_tile_avx2(job, scratch) },
        _ => blend_tile_impl::<8, false>(job, scratch),
    }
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
