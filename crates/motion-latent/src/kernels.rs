//! The SIMD kernels of [`crate::nn::Linear`]: products of activation rows with weights packed in panels of
//! [`PANEL`] output columns (forward, with bias and an optional fused GELU) and the products that carry gradients
//! back to the inputs. The forward product runs in an AVX-512 micro-kernel (12 rows × 2 vectors of accumulators), an
//! AVX2 one (6 rows × 2 vectors per half panel), or the portable kernel (no FMA); the backward product in an AVX-512
//! kernel (6 rows × 4 input columns, two columns per register), the AVX2 kernel (6 rows × 2 input columns) or the
//! portable one; chosen once per process by [`gs_core::cpu::isa`].
//! Every variant computes the same sums in the same order per output, so an AVX2 and an AVX-512 machine give the same
//! bits and the portable kernel differs only by FMA rounding (a test holds the AVX2 kernels to the portable kernel's
//! FMA build bit for bit). The AVX2 kernels are written in intrinsics: the compiler's build of the portable kernel
//! spilled accumulators and ran the backward sums on 128-bit halves, 1.5-1.7x slower at the default model's sizes
//! (10 rows × 256 → 256-768, one thread; `cargo bench -p motion-latent --bench primitive -- "default model"`).

use gs_core::cpu::Isa;

use crate::nn::gelu_fast;

/// Output columns per packed panel: two 16-lane vectors.
pub const PANEL: usize = 32;

/// Input rows per register block of the AVX-512 kernel: 12 rows × 2 vectors = 24 accumulators of the 32 registers.
const ROWS_AVX512: usize = 12;
/// The portable kernel's row block.
const ROWS_PORTABLE: usize = 4;
/// The AVX2 kernel's row block: 6 rows × 2 vectors of accumulators for each half of a panel.
const ROWS_AVX2: usize = 6;

#[inline(always)]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    // 32 independent partial sums: four 8-wide vectors, so the loop is not bound by one add chain.
    let mut acc = [0.0f32; 32];
    let (ca, cb) = (a.chunks_exact(32), b.chunks_exact(32));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for k in 0..32 {
            acc[k] += x[k] * y[k];
        }
    }
    let mut s: f32 = acc.iter().sum();
    for (x, y) in ra.iter().zip(rb) {
        s += x * y;
    }
    s
}

/// Where a panel's results go: row `r`, column `j` at `ptr + r·stride + j` for `j < cols`, plus `bias[j]`.
#[derive(Clone, Copy)]
pub(crate) struct PanelOut<'a> {
    pub(crate) ptr: *mut f32,
    pub(crate) stride: usize,
    pub(crate) cols: usize,
    pub(crate) bias: &'a [f32; PANEL],
    /// Apply [`gelu_fast`] after the bias.
    pub(crate) gelu: bool,
}

impl PanelOut<'_> {
    /// # Safety
    /// `ptr + r·stride + j` must be writable for the rows and columns this panel owns.
    #[inline(always)]
    unsafe fn store(&self, r: usize, acc: &[f32; PANEL]) {
        let mut v = [0.0f32; PANEL];
        for j in 0..PANEL {
            v[j] = acc[j] + self.bias[j];
            if self.gelu {
                v[j] = gelu_fast(v[j]);
            }
        }
        for (j, v) in v.iter().enumerate().take(self.cols) {
            // SAFETY: caller's contract.
            unsafe { *self.ptr.add(r * self.stride + j) = *v };
        }
    }

    fn rows_from(&self, r: usize) -> Self {
        // SAFETY-free: wrapping arithmetic only; dereferenced under `store`'s contract.
        PanelOut { ptr: self.ptr.wrapping_add(r * self.stride), ..*self }
    }
}

/// `out[r][j] = Σ_k x[r, k] · panel[k][j]` for `R` rows, portable (vectorised by the compiler over the 32 lanes).
#[inline(always)]
fn panel_rows_portable<const R: usize, const FUSED: bool>(x: &[f32], n: usize, panel: &[f32], out: PanelOut) {
    let mut acc = [[0.0f32; PANEL]; R];
    for (k, w) in panel.chunks_exact(PANEL).enumerate() {
        for r in 0..R {
            let a = x[r * n + k];
            for j in 0..PANEL {
                acc[r][j] = if FUSED { a.mul_add(w[j], acc[r][j]) } else { acc[r][j] + a * w[j] };
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        // SAFETY: the panel owns these R rows (see `Linear::forward`).
        unsafe { out.store(r, a) };
    }
}

/// One panel for all `rows` rows of `x` (`[rows, n]`), into `out` `[rows, PANEL]`, in row blocks.
#[inline(always)]
pub(crate) fn panel_portable<const FUSED: bool>(x: &[f32], n: usize, rows: usize, panel: &[f32], out: PanelOut) {
    let mut r = 0;
    while r < rows {
        let (xs, o) = (&x[r * n..], out.rows_from(r));
        match rows - r {
            1 => panel_rows_portable::<1, FUSED>(xs, n, panel, o),
            2 => panel_rows_portable::<2, FUSED>(xs, n, panel, o),
            3 => panel_rows_portable::<3, FUSED>(xs, n, panel, o),
            _ => panel_rows_portable::<ROWS_PORTABLE, FUSED>(xs, n, panel, o),
        }
        r += ROWS_PORTABLE.min(rows - r);
    }
}

/// The AVX2 micro-kernel: `R` rows × one half of the panel (16 outputs) in 2R registers, the half panel row's two
/// vectors loaded once per input and reused for the `R` rows (`R ≤ 6`: 12 accumulators, 2 weights and a broadcast
/// of AVX2's 16 registers; ten or more independent sums keep both FMA units busy). The compiler's build of the
/// portable kernel spilled accumulators; this one computes the same fused sums in the same order (so its bits are
/// the portable FMA kernel's and the AVX-512 kernel's).
///
/// # Safety
/// The CPU must have AVX2 and FMA; `x` must hold `R` rows of `n`, `panel` `n · PANEL` values, `half` is 0 or 1, and
/// `lanes` receives row r's 16 sums at `lanes[r][16·half..]`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn panel_half_avx2<const R: usize>(x: &[f32], n: usize, panel: &[f32], half: usize, lanes: &mut [[f32; PANEL]; ROWS_AVX2]) {
    use std::arch::x86_64::*;
    debug_assert!(x.len() >= (R - 1) * n + n && panel.len() >= n * PANEL && R <= ROWS_AVX2 && half < 2);
    let mut acc = [[_mm256_setzero_ps(); 2]; R];
    let (xp, wp) = (x.as_ptr(), panel.as_ptr().wrapping_add(16 * half));
    for k in 0..n {
        // SAFETY: k < n, so every read is inside `panel` and inside row r of `x` (lengths checked above).
        unsafe {
            let w = wp.add(k * PANEL);
            let w = [_mm256_loadu_ps(w), _mm256_loadu_ps(w.add(8))];
            for (r, a) in acc.iter_mut().enumerate() {
                let v = _mm256_set1_ps(*xp.add(r * n + k));
                a[0] = _mm256_fmadd_ps(v, w[0], a[0]);
                a[1] = _mm256_fmadd_ps(v, w[1], a[1]);
            }
        }
    }
    for (a, l) in acc.iter().zip(lanes.iter_mut()) {
        // SAFETY: each row of `lanes` holds PANEL = 32 values; 16·half + 16 ≤ 32.
        unsafe {
            _mm256_storeu_ps(l.as_mut_ptr().add(16 * half), a[0]);
            _mm256_storeu_ps(l.as_mut_ptr().add(16 * half + 8), a[1]);
        }
    }
}

/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn panel_avx2(x: &[f32], n: usize, rows: usize, panel: &[f32], out: PanelOut) {
    let mut r = 0;
    let mut lanes = [[0.0f32; PANEL]; ROWS_AVX2];
    while r < rows {
        let take = (rows - r).min(ROWS_AVX2);
        let xs = &x[r * n..];
        for half in 0..2 {
            // SAFETY: AVX2 and FMA are present (caller); `take` whole rows of `x`.
            unsafe {
                match take {
                    1 => panel_half_avx2::<1>(xs, n, panel, half, &mut lanes),
                    2 => panel_half_avx2::<2>(xs, n, panel, half, &mut lanes),
                    3 => panel_half_avx2::<3>(xs, n, panel, half, &mut lanes),
                    4 => panel_half_avx2::<4>(xs, n, panel, half, &mut lanes),
                    5 => panel_half_avx2::<5>(xs, n, panel, half, &mut lanes),
                    _ => panel_half_avx2::<ROWS_AVX2>(xs, n, panel, half, &mut lanes),
                }
            }
        }
        let o = out.rows_from(r);
        for (i, l) in lanes.iter().take(take).enumerate() {
            // SAFETY: `out` owns these rows (caller).
            unsafe { o.store(i, l) };
        }
        r += take;
    }
}

/// The AVX-512 micro-kernel: `R` rows × 32 outputs in 2R registers, one broadcast and two FMAs per row and input.
///
/// # Safety
/// The CPU must have AVX-512F; `x` must hold `R` rows of `n`, `panel` `n · PANEL` values, `out` must own `R` rows.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn panel_rows_avx512<const R: usize>(x: &[f32], n: usize, panel: &[f32], out: PanelOut) {
    use std::arch::x86_64::*;
    debug_assert!(x.len() >= (R - 1) * n + n && panel.len() >= n * PANEL);
    let mut acc = [[_mm512_setzero_ps(); 2]; R];
    let (xp, wp) = (x.as_ptr(), panel.as_ptr());
    for k in 0..n {
        // SAFETY: k < n, so every read is inside `panel` and inside row r of `x` (lengths checked above).
        unsafe {
            let w0 = _mm512_loadu_ps(wp.add(k * PANEL));
            let w1 = _mm512_loadu_ps(wp.add(k * PANEL + 16));
            for (r, a) in acc.iter_mut().enumerate() {
                let v = _mm512_set1_ps(*xp.add(r * n + k));
                a[0] = _mm512_fmadd_ps(v, w0, a[0]);
                a[1] = _mm512_fmadd_ps(v, w1, a[1]);
            }
        }
    }
    // SAFETY: the bias holds PANEL values; `out` owns R rows of `cols` columns (caller).
    unsafe {
        let (b0, b1) = (_mm512_loadu_ps(out.bias.as_ptr()), _mm512_loadu_ps(out.bias.as_ptr().add(16)));
        let m0 = if out.cols >= 16 { 0xffff } else { (1u32 << out.cols) as u16 - 1 };
        let m1 = if out.cols >= 32 {
            0xffff
        } else if out.cols <= 16 {
            0
        } else {
            (1u32 << (out.cols - 16)) as u16 - 1
        };
        for (r, a) in acc.iter().enumerate() {
            let p = out.ptr.add(r * out.stride);
            let (mut v0, mut v1) = (_mm512_add_ps(a[0], b0), _mm512_add_ps(a[1], b1));
            if out.gelu {
                let mut lanes = [0.0f32; PANEL];
                _mm512_storeu_ps(lanes.as_mut_ptr(), v0);
                _mm512_storeu_ps(lanes.as_mut_ptr().add(16), v1);
                for v in lanes.iter_mut() {
                    *v = gelu_fast(*v);
                }
                v0 = _mm512_loadu_ps(lanes.as_ptr());
                v1 = _mm512_loadu_ps(lanes.as_ptr().add(16));
            }
            _mm512_mask_storeu_ps(p, m0, v0);
            _mm512_mask_storeu_ps(p.add(16), m1, v1);
        }
    }
}

/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn panel_avx512(x: &[f32], n: usize, rows: usize, panel: &[f32], out: PanelOut) {
    let mut r = 0;
    while r < rows {
        let (xs, o) = (&x[r * n..], out.rows_from(r));
        let left = rows - r;
        // SAFETY: AVX-512F is present (caller); each call gets `take` whole rows.
        let take = unsafe {
            match left {
                1 => panel_rows_avx512::<1>(xs, n, panel, o),
                2 => panel_rows_avx512::<2>(xs, n, panel, o),
                3 => panel_rows_avx512::<3>(xs, n, panel, o),
                4 => panel_rows_avx512::<4>(xs, n, panel, o),
                5 => panel_rows_avx512::<5>(xs, n, panel, o),
                6 => panel_rows_avx512::<6>(xs, n, panel, o),
                7 => panel_rows_avx512::<7>(xs, n, panel, o),
                8 => panel_rows_avx512::<8>(xs, n, panel, o),
                9 => panel_rows_avx512::<9>(xs, n, panel, o),
                10 => panel_rows_avx512::<10>(xs, n, panel, o),
                11 => panel_rows_avx512::<11>(xs, n, panel, o),
                _ => panel_rows_avx512::<ROWS_AVX512>(xs, n, panel, o),
            }
            left.min(ROWS_AVX512)
        };
        r += take;
    }
}

/// The instruction set the kernels run with: the workspace's one dispatch ([`gs_core::cpu::isa`], overridden by
/// `AHA_KERNEL`, or by the older `AHA_NO_AVX512`).
fn isa() -> Isa {
    gs_core::cpu::isa()
}

/// Input rows per block of the backward kernel (this many rows of accumulators for one input column).
const BACK_ROWS: usize = 10;

/// `dx[r, k] = Σ_o dy[r, o]·W[o, k]` for `R` rows, reading `W` in its forward panel layout: `R` 8-lane accumulators
/// (vectorised by the compiler; each weight is streamed once for all ten rows; the AVX2 build runs
/// [`back_rows_avx2`] instead, this one's FMA build being its reference). Lane `l` sums outputs `l, l+8, l+16, l+24` of each panel in turn, and the
/// lanes are added in a fixed tree at the end: this order is the same on every CPU (see [`back_columns`]).
#[inline(always)]
fn back_rows_portable<const R: usize, const FUSED: bool>(dy: &[f32], stride: usize, packed: &[f32], n: usize, k: usize, out: *mut f32) {
    let panels = stride / PANEL;
    let mut acc = [[0.0f32; 8]; R];
    for p in 0..panels {
        let base = (p * n + k) * PANEL;
        let w = &packed[base..base + PANEL];
        for (r, a) in acc.iter_mut().enumerate() {
            let d = &dy[r * stride + p * PANEL..r * stride + (p + 1) * PANEL];
            for c in 0..PANEL / 8 {
                for l in 0..8 {
                    let (x, y) = (d[c * 8 + l], w[c * 8 + l]);
                    a[l] = if FUSED { x.mul_add(y, a[l]) } else { a[l] + x * y };
                }
            }
        }
    }
    for (r, v) in acc.iter().enumerate() {
        // SAFETY: `out` owns column k of these rows (see `Linear::backward_input`).
        unsafe { *out.add(r * n + k) = ((v[0] + v[4]) + (v[1] + v[5])) + ((v[2] + v[6]) + (v[3] + v[7])) };
    }
}

/// Columns `cols` of `dx = dy · W` for all rows on the portable kernel (`out` points at the whole `dx`,
/// `[rows, n]`, of which only these columns are written, so parallel callers write disjoint elements).
#[inline(always)]
fn back_columns_portable<const FUSED: bool>(
    dy: &[f32],
    stride: usize,
    rows: usize,
    packed: &[f32],
    n: usize,
    cols: std::ops::Range<usize>,
    out: *mut f32,
) {
    let mut r = 0;
    while r < rows {
        let left = (rows - r).min(BACK_ROWS);
        let (d, o) = (&dy[r * stride..], out.wrapping_add(r * n));
        for k in cols.clone() {
            match left {
                1 => back_rows_portable::<1, FUSED>(d, stride, packed, n, k, o),
                2 => back_rows_portable::<2, FUSED>(d, stride, packed, n, k, o),
                3 => back_rows_portable::<3, FUSED>(d, stride, packed, n, k, o),
                4 => back_rows_portable::<4, FUSED>(d, stride, packed, n, k, o),
                5 => back_rows_portable::<5, FUSED>(d, stride, packed, n, k, o),
                6 => back_rows_portable::<6, FUSED>(d, stride, packed, n, k, o),
                7 => back_rows_portable::<7, FUSED>(d, stride, packed, n, k, o),
                8 => back_rows_portable::<8, FUSED>(d, stride, packed, n, k, o),
                9 => back_rows_portable::<9, FUSED>(d, stride, packed, n, k, o),
                _ => back_rows_portable::<BACK_ROWS, FUSED>(d, stride, packed, n, k, o),
            }
        }
        r += left;
    }
}

/// [`back_rows_portable`] in AVX2 intrinsics, two input columns at a time: `R` rows × 2 columns of 8-lane
/// accumulators, each `dy` vector loaded once for both columns. Lane `l` of a column's accumulator sums the same
/// products in the same order as the portable kernel's, and the lanes are reduced by the same tree, so the bits are
/// the portable FMA kernel's (the compiler's build of it ran on 128-bit halves with shuffles).
///
/// # Safety
/// The CPU must have AVX2 and FMA; `dy` must hold `R` rows of `stride`, `packed` the panels of `n` inputs, `k + C ≤
/// n`, and `out` must own columns `k..k + C` of `R` rows of `n`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn back_rows_avx2<const R: usize, const C: usize>(dy: &[f32], stride: usize, packed: &[f32], n: usize, k: usize, out: *mut f32) {
    use std::arch::x86_64::*;
    let panels = stride / PANEL;
    debug_assert!(dy.len() >= (R - 1) * stride + stride && packed.len() >= panels * n * PANEL && k + C <= n);
    let mut acc = [[_mm256_setzero_ps(); C]; R];
    let (dp, wp) = (dy.as_ptr(), packed.as_ptr());
    for p in 0..panels {
        for c in 0..PANEL / 8 {
            // SAFETY: p < panels and k + C ≤ n, so the weights read are inside `packed`; row r's
            // `p·PANEL + 8c + 8 ≤ stride` values are inside `dy` (lengths checked above).
            unsafe {
                let mut w = [_mm256_setzero_ps(); C];
                for (i, w) in w.iter_mut().enumerate() {
                    *w = _mm256_loadu_ps(wp.add((p * n + k + i) * PANEL + c * 8));
                }
                for (r, a) in acc.iter_mut().enumerate() {
                    let d = _mm256_loadu_ps(dp.add(r * stride + p * PANEL + c * 8));
                    for (a, w) in a.iter_mut().zip(&w) {
                        *a = _mm256_fmadd_ps(d, *w, *a);
                    }
                }
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        for (i, v) in a.iter().enumerate() {
            let mut l = [0.0f32; 8];
            // SAFETY: `l` holds 8 values; `out` owns column k + i of row r (caller).
            unsafe {
                _mm256_storeu_ps(l.as_mut_ptr(), *v);
                *out.add(r * n + k + i) = ((l[0] + l[4]) + (l[1] + l[5])) + ((l[2] + l[6]) + (l[3] + l[7]));
            }
        }
    }
}

/// Input rows per block of the AVX2 backward kernel, which carries two columns at once (12 accumulators, two
/// weight vectors and a `dy` vector of the 16 registers).
const BACK_ROWS_AVX2: usize = 6;

/// The row blocks and column steps every backward driver shares: for each block of at most `block` rows of `dy`
/// (and of `out`, `[rows, n]`), `step(dy_rows, out_rows, rows_in_block, k)` runs a kernel from input column `k` of
/// `cols` and returns how many columns it did.
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn back_blocks(
    dy: &[f32],
    stride: usize,
    rows: usize,
    n: usize,
    cols: std::ops::Range<usize>,
    out: *mut f32,
    block: usize,
    mut step: impl FnMut(&[f32], *mut f32, usize, usize) -> usize,
) {
    let mut r = 0;
    while r < rows {
        let left = (rows - r).min(block);
        let (d, o) = (&dy[r * stride..], out.wrapping_add(r * n));
        let mut k = cols.start;
        while k < cols.end {
            k += step(d, o, left, k);
        }
        r += left;
    }
}

/// `$kernel::<R, $c>` for the `$left` rows of a block (`R` a constant up to `$block`).
#[cfg(target_arch = "x86_64")]
macro_rules! back_kernel {
    ($kernel:ident, $c:literal, $block:ident, $left:expr, ($d:expr, $stride:expr, $packed:expr, $n:expr, $k:expr, $o:expr)) => {
        match $left {
            1 => $kernel::<1, $c>($d, $stride, $packed, $n, $k, $o),
            2 => $kernel::<2, $c>($d, $stride, $packed, $n, $k, $o),
            3 => $kernel::<3, $c>($d, $stride, $packed, $n, $k, $o),
            4 => $kernel::<4, $c>($d, $stride, $packed, $n, $k, $o),
            5 => $kernel::<5, $c>($d, $stride, $packed, $n, $k, $o),
            _ => $kernel::<$block, $c>($d, $stride, $packed, $n, $k, $o),
        }
    };
}

/// # Safety
/// The CPU must have AVX2 and FMA; `out` as [`back_columns`] says.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn back_columns_avx2(dy: &[f32], stride: usize, rows: usize, packed: &[f32], n: usize, cols: std::ops::Range<usize>, out: *mut f32) {
    let end = cols.end;
    back_blocks(dy, stride, rows, n, cols, out, BACK_ROWS_AVX2, |d, o, left, k| {
        // SAFETY: AVX2 and FMA are present (caller); `left` rows of `d` and of `o`, columns k..k + 2 (or k + 1)
        // inside `cols`, which the caller's `out` owns.
        unsafe {
            if k + 2 <= end {
                back_kernel!(back_rows_avx2, 2, BACK_ROWS_AVX2, left, (d, stride, packed, n, k, o));
                2
            } else {
                back_kernel!(back_rows_avx2, 1, BACK_ROWS_AVX2, left, (d, stride, packed, n, k, o));
                1
            }
        }
    });
}

/// [`back_rows_avx2`] on 512-bit registers, four input columns at a time: each register holds two columns' 8-lane
/// accumulators side by side (lanes 0-7 column `k + 2i`, lanes 8-15 column `k + 2i + 1`), its weights the two
/// columns' 8 values of the chunk, and `dy`'s chunk is broadcast to both halves. Lane `l` of each half therefore
/// sums the same products in the same order as [`back_rows_avx2`]'s lane `l` (and the portable kernel's), and the
/// halves are reduced by the same tree: the same bits at twice the products per instruction. AVX-512F only
/// (`vinsertf64x4`, `vbroadcastf64x4`).
///
/// # Safety
/// The CPU must have AVX-512F; `dy` must hold `R` rows of `stride`, `packed` the panels of `n` inputs, `k + 2P ≤
/// n`, and `out` must own columns `k..k + 2P` of `R` rows of `n`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn back_rows_avx512<const R: usize, const P: usize>(dy: &[f32], stride: usize, packed: &[f32], n: usize, k: usize, out: *mut f32) {
    use std::arch::x86_64::*;
    let panels = stride / PANEL;
    debug_assert!(dy.len() >= (R - 1) * stride + stride && packed.len() >= panels * n * PANEL && k + 2 * P <= n);
    let mut acc = [[_mm512_setzero_ps(); P]; R];
    let (dp, wp) = (dy.as_ptr(), packed.as_ptr());
    for p in 0..panels {
        for c in 0..PANEL / 8 {
            // SAFETY: p < panels and k + 2P ≤ n, so the weights read are inside `packed`; row r's
            // `p·PANEL + 8c + 8 ≤ stride` values are inside `dy` (lengths checked above).
            unsafe {
                let mut w = [_mm512_setzero_ps(); P];
                for (i, w) in w.iter_mut().enumerate() {
                    let lo = _mm256_loadu_ps(wp.add((p * n + k + 2 * i) * PANEL + c * 8));
                    let hi = _mm256_loadu_ps(wp.add((p * n + k + 2 * i + 1) * PANEL + c * 8));
                    let both = _mm512_insertf64x4::<1>(_mm512_castpd256_pd512(_mm256_castps_pd(lo)), _mm256_castps_pd(hi));
                    *w = _mm512_castpd_ps(both);
                }
                for (r, a) in acc.iter_mut().enumerate() {
                    let d8 = _mm256_loadu_ps(dp.add(r * stride + p * PANEL + c * 8));
                    let d = _mm512_castpd_ps(_mm512_broadcast_f64x4(_mm256_castps_pd(d8)));
                    for (a, w) in a.iter_mut().zip(&w) {
                        *a = _mm512_fmadd_ps(d, *w, *a);
                    }
                }
            }
        }
    }
    for (r, a) in acc.iter().enumerate() {
        for (i, v) in a.iter().enumerate() {
            let mut l = [0.0f32; 16];
            // SAFETY: `l` holds 16 values; `out` owns columns k + 2i and k + 2i + 1 of row r (caller).
            unsafe {
                _mm512_storeu_ps(l.as_mut_ptr(), *v);
                for (h, l) in l.chunks_exact(8).enumerate() {
                    *out.add(r * n + k + 2 * i + h) = ((l[0] + l[4]) + (l[1] + l[5])) + ((l[2] + l[6]) + (l[3] + l[7]));
                }
            }
        }
    }
}

/// Input rows per block of the AVX-512 backward kernel (12 accumulators of four columns, two weight registers and a
/// `dy` broadcast of the 32 registers).
const BACK_ROWS_AVX512: usize = 6;

/// # Safety
/// The CPU must have AVX-512F (and with it AVX2 and FMA, which the last odd column's [`back_rows_avx2`] uses); `out`
/// as [`back_columns`] says.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn back_columns_avx512(
    dy: &[f32],
    stride: usize,
    rows: usize,
    packed: &[f32],
    n: usize,
    cols: std::ops::Range<usize>,
    out: *mut f32,
) {
    let end = cols.end;
    back_blocks(dy, stride, rows, n, cols, out, BACK_ROWS_AVX512, |d, o, left, k| {
        // SAFETY: AVX-512F, AVX2 and FMA are present (caller); `left` rows of `d` and of `o`, columns k..k + 4
        // (or + 2, + 1) inside `cols`, which the caller's `out` owns.
        unsafe {
            if k + 4 <= end {
                back_kernel!(back_rows_avx512, 2, BACK_ROWS_AVX512, left, (d, stride, packed, n, k, o));
                4
            } else if k + 2 <= end {
                back_kernel!(back_rows_avx512, 1, BACK_ROWS_AVX512, left, (d, stride, packed, n, k, o));
                2
            } else {
                back_kernel!(back_rows_avx2, 1, BACK_ROWS_AVX512, left, (d, stride, packed, n, k, o));
                1
            }
        }
    });
}

/// `out [rows, ..cols] = x [rows, n] · panel + bias`, on the best kernel this CPU has.
pub(crate) fn panel_product(x: &[f32], n: usize, rows: usize, panel: &[f32], out: PanelOut) {
    match isa() {
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `isa` found AVX-512F.
        Isa::Avx512 => unsafe { panel_avx512(x, n, rows, panel, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `isa` found AVX2 and FMA.
        Isa::Avx2 => unsafe { panel_avx2(x, n, rows, panel, out) },
        _ => panel_portable::<false>(x, n, rows, panel, out),
    }
}

/// `out[r, k] = Σ_o dy[r, o]·W[o, k]` for the input columns `cols`, on the best kernel this CPU has.
///
/// # Safety
/// `out` must point to a writable `[rows, n]` matrix whose columns `cols` no other thread writes meanwhile.
#[allow(clippy::too_many_arguments)]
pub(crate) unsafe fn back_columns(
    dy: &[f32],
    stride: usize,
    rows: usize,
    packed: &[f32],
    n: usize,
    cols: std::ops::Range<usize>,
    out: *mut f32,
) {
    match isa() {
        // The AVX-512 kernel sums in the AVX2 kernel's order (two columns per register). An earlier AVX-512 form
        // summed each panel in 16 lanes and reduced them with `_mm512_reduce_add_ps`, i.e. the same products in
        // another order, so the gradients, and with them every latent optimisation and PPO step, differed between
        // AVX2 and AVX-512 machines (the same commit's demo motion: 930 frames on an AVX-512 VM, 882 on an AVX2 one).
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `isa` found AVX-512F, which comes with AVX2 and FMA; the caller's contract covers `out`.
        Isa::Avx512 => unsafe { back_columns_avx512(dy, stride, rows, packed, n, cols, out) },
        #[cfg(target_arch = "x86_64")]
        // SAFETY: `isa` found AVX2 and FMA; the caller's contract covers `out`.
        Isa::Avx2 => unsafe { back_columns_avx2(dy, stride, rows, packed, n, cols, out) },
        _ => back_columns_portable::<false>(dy, stride, rows, packed, n, cols, out),
    }
}

/// The output matrix shared by the panel tasks of one product; each task writes only its own columns.
#[derive(Clone, Copy)]
pub(crate) struct SharedOut(pub(crate) *mut f32);

impl SharedOut {
    pub(crate) fn at(&self, offset: usize) -> *mut f32 {
        self.0.wrapping_add(offset)
    }
}
// SAFETY: tasks write disjoint columns of the matrix (one panel each) and the matrix outlives them.
unsafe impl Send for SharedOut {}
// SAFETY: as above.
unsafe impl Sync for SharedOut {}

#[cfg(test)]
mod tests {
    use super::*;

    fn values(seed: u64, n: usize) -> Vec<f32> {
        let mut rng = gs_core::linalg::SplitMix64::new(seed);
        crate::diffusion::normal(&mut rng, n)
    }

    /// The AVX2 intrinsics kernels compute the portable FMA kernel's sums in its order: the same bits, for row
    /// counts on and off the row blocks, inputs not a multiple of 8 and a last panel partly used, GELU on and off.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx2_kernels_give_the_portable_fma_kernels_bits() {
        if !(is_x86_feature_detected!("avx2") && is_x86_feature_detected!("fma")) {
            eprintln!("skipped: this CPU has no AVX2 + FMA");
            return;
        }
        for (n, m) in [(37usize, 45usize), (64, 32), (129, 70)] {
            let panels = m.div_ceil(PANEL);
            let packed = values(n as u64, panels * n * PANEL);
            let bias: Vec<[f32; PANEL]> = (0..panels).map(|p| std::array::from_fn(|j| (p * PANEL + j) as f32 * 0.01)).collect();
            for rows in [1usize, 2, 3, 5, 6, 7, 12, 13] {
                let x = values(7 + rows as u64, rows * n);
                for gelu in [false, true] {
                    let (mut a, mut b) = (vec![0.0f32; rows * m], vec![0.0f32; rows * m]);
                    for p in 0..panels {
                        let panel = &packed[p * n * PANEL..(p + 1) * n * PANEL];
                        let cols = PANEL.min(m - p * PANEL);
                        let oa = PanelOut { ptr: a.as_mut_ptr().wrapping_add(p * PANEL), stride: m, cols, bias: &bias[p], gelu };
                        let ob = PanelOut { ptr: b.as_mut_ptr().wrapping_add(p * PANEL), stride: m, cols, bias: &bias[p], gelu };
                        panel_portable::<true>(&x, n, rows, panel, oa);
                        // SAFETY: AVX2 and FMA checked above; `b` has `rows × m` values.
                        unsafe { panel_avx2(&x, n, rows, panel, ob) };
                    }
                    assert!(a.iter().zip(&b).all(|(u, v)| u.to_bits() == v.to_bits()), "forward {n}x{m}, {rows} rows");
                }
                let stride = panels * PANEL;
                let dy = values(99 + rows as u64, rows * stride);
                let (mut a, mut b) = (vec![0.0f32; rows * n], vec![0.0f32; rows * n]);
                back_columns_portable::<true>(&dy, stride, rows, &packed, n, 0..n, a.as_mut_ptr());
                // Two column ranges, one of odd length, as the parallel callers split them.
                // SAFETY: AVX2 and FMA checked above; `b` has `rows × n` values.
                unsafe {
                    back_columns_avx2(&dy, stride, rows, &packed, n, 0..n / 2 + 1, b.as_mut_ptr());
                    back_columns_avx2(&dy, stride, rows, &packed, n, n / 2 + 1..n, b.as_mut_ptr());
                }
                assert!(a.iter().zip(&b).all(|(u, v)| u.to_bits() == v.to_bits()), "backward {n}x{m}, {rows} rows");
            }
        }
    }

    /// The AVX-512 backward kernel (two columns per register, four at a time, then two, then one on the AVX2 kernel)
    /// gives the AVX2 kernel's bits, so an AVX-512 machine's gradients are an AVX2 machine's: column ranges of every
    /// remainder modulo 4, row counts on and off its 6-row block, a last panel partly used.
    #[test]
    #[cfg(target_arch = "x86_64")]
    fn the_avx512_backward_kernel_gives_the_avx2_kernels_bits() {
        if gs_core::cpu::detected() != Isa::Avx512 {
            eprintln!("skipped: this CPU has no AVX-512");
            return;
        }
        for (n, m) in [(37usize, 45usize), (64, 32), (256, 768), (129, 70)] {
            let panels = m.div_ceil(PANEL);
            let packed = values(n as u64 + 3, panels * n * PANEL);
            let stride = panels * PANEL;
            for rows in [1usize, 2, 5, 6, 7, 11, 13] {
                let dy = values(199 + rows as u64, rows * stride);
                let (mut a, mut b) = (vec![0.0f32; rows * n], vec![0.0f32; rows * n]);
                for (lo, hi) in [(0, n / 3), (n / 3, n / 3 + 5), (n / 3 + 5, n / 3 + 7), (n / 3 + 7, n)] {
                    // SAFETY: the CPU has AVX-512F (checked above), hence AVX2 and FMA; `a`, `b` hold `rows × n`.
                    unsafe {
                        back_columns_avx2(&dy, stride, rows, &packed, n, lo..hi, a.as_mut_ptr());
                        back_columns_avx512(&dy, stride, rows, &packed, n, lo..hi, b.as_mut_ptr());
                    }
                }
                assert!(a.iter().zip(&b).all(|(u, v)| u.to_bits() == v.to_bits()), "backward {n}x{m}, {rows} rows");
            }
        }
    }
}
