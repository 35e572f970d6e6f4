//! Real spherical harmonics in the 3DGS convention (degree 0..3) and their rotation.
//!
//! The basis and constants are those of graphdeco-inria `utils/sh_utils.py` / diff-gaussian-rasterization
//! `computeColorFromSH`, including its sign choices (`-C1*y`, `+C1*z`, `-C1*x`, ...). Colour is
//! `max(Σ_k c_k Y_k(d) + 0.5, 0)` with `d` the unit direction from the camera to the Gaussian.
//!
//! Rotation: a function on the sphere rotated by `R` is `f'(d) = f(Rᵀ d)`. Each band `l` maps onto itself, so its
//! `2l+1` coefficients transform by a `(2l+1)²` matrix `D_l`. We obtain `D_l` exactly (up to rounding) by collocation:
//! with `2l+1` fixed generic directions `d_i`, `A_im = Y_lm(d_i)` and `B_im = Y_lm(Rᵀ d_i)`, the band's coefficients
//! satisfy `A c' = B c`, so `D_l = A⁻¹ B`. `A⁻¹` is computed once. This depends only on the basis functions, so it
//! stays right for whatever sign convention the basis uses.

use glam::{DMat3, DVec3};
use std::sync::OnceLock;

pub const C0: f64 = 0.282_094_791_773_878_14;
pub const C1: f64 = 0.488_602_511_902_919_9;
pub const C2: [f64; 5] =
    [1.092_548_430_592_079_2, -1.092_548_430_592_079_2, 0.315_391_565_252_520_05, -1.092_548_430_592_079_2, 0.546_274_215_296_039_6];
pub const C3: [f64; 7] = [
    -0.590_043_589_926_643_5,
    2.890_611_442_640_554,
    -0.457_045_799_464_465_8,
    0.373_176_332_590_115_4,
    -0.457_045_799_464_465_8,
    1.445_305_721_320_277,
    -0.590_043_589_926_643_5,
];

/// Number of SH coefficients per colour channel for a degree: `(degree + 1)²`.
pub const fn coeff_count(degree: u8) -> usize {
    let d = degree as usize + 1;
    d * d
}

/// The SH degree for a per-channel coefficient count, if it is one of 1, 4, 9, 16.
pub fn degree_for_count(count: usize) -> Option<u8> {
    match count {
        1 => Some(0),
        4 => Some(1),
        9 => Some(2),
        16 => Some(3),
        _ => None,
    }
}

/// Convert a DC coefficient to the colour it shows (`0.5 + C0·dc`), as `SH2RGB` does.
pub fn dc_to_colour(dc: f32) -> f32 {
    (0.5 + C0 * dc as f64) as f32
}

/// Convert a colour in [0, 1] to the DC coefficient that shows it (`RGB2SH`).
pub fn colour_to_dc(colour: f32) -> f32 {
    ((colour as f64 - 0.5) / C0) as f32
}

/// Floating-point types the SH basis is evaluated in (f64 for transforms, f32 in the renderer's hot loop).
pub trait ShScalar:
    Copy + std::ops::Add<Output = Self> + std::ops::Sub<Output = Self> + std::ops::Mul<Output = Self> + std::ops::Neg<Output = Self>
{
    fn of(v: f64) -> Self;
}

impl ShScalar for f32 {
    fn of(v: f64) -> Self {
        v as f32
    }
}

impl ShScalar for f64 {
    fn of(v: f64) -> Self {
        v
    }
}

/// The 16 basis values at the unit direction `d` (only the first `coeff_count(degree)` are meaningful to a caller
/// using a lower degree; all are filled).
pub fn basis<F: ShScalar>(d: [F; 3]) -> [F; 16] {
    let [x, y, z] = d;
    let c = F::of;
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, yz, xz) = (x * y, y * z, x * z);
    [
        c(C0),
        -(c(C1) * y),
        c(C1) * z,
        -(c(C1) * x),
        c(C2[0]) * xy,
        c(C2[1]) * yz,
        c(C2[2]) * (c(2.0) * zz - xx - yy),
        c(C2[3]) * xz,
        c(C2[4]) * (xx - yy),
        c(C3[0]) * y * (c(3.0) * xx - yy),
        c(C3[1]) * xy * z,
        c(C3[2]) * y * (c(4.0) * zz - xx - yy),
        c(C3[3]) * z * (c(2.0) * zz - c(3.0) * xx - c(3.0) * yy),
        c(C3[4]) * x * (c(4.0) * zz - xx - yy),
        c(C3[5]) * z * (xx - yy),
        c(C3[6]) * x * (xx - c(3.0) * yy),
    ]
}

/// Evaluate the colour of one Gaussian: `coeffs` is `[K, 3]` coefficient-major, `d` a unit direction.
/// Returns the raw SH sum plus 0.5, clamped at 0 (the 3DGS convention).
pub fn eval_colour(coeffs: &[f32], degree: u8, d: [f64; 3]) -> [f32; 3] {
    let k = coeff_count(degree).min(coeffs.len() / 3);
    let b = basis(d);
    let mut c = [0.0f64; 3];
    for (i, bi) in b.iter().enumerate().take(k) {
        for ch in 0..3 {
            c[ch] += bi * coeffs[i * 3 + ch] as f64;
        }
    }
    c.map(|v| (v + 0.5).max(0.0) as f32)
}

/// [`eval_colour`] in single precision (what gsplat computes), for hot loops.
pub fn eval_colour_f32(coeffs: &[f32], degree: u8, d: [f32; 3]) -> [f32; 3] {
    let k = coeff_count(degree).min(coeffs.len() / 3);
    let b = basis(d);
    let mut c = [0.0f32; 3];
    for (i, bi) in b.iter().enumerate().take(k) {
        for ch in 0..3 {
            c[ch] += bi * coeffs[i * 3 + ch];
        }
    }
    c.map(|v| (v + 0.5).max(0.0))
}

/// Fixed, well-spread directions used for collocation (normalised when used).
const COLLOCATION_DIRS: [[f64; 3]; 7] = [
    [0.91, 0.27, 0.31],
    [-0.22, 0.85, 0.48],
    [0.13, -0.36, 0.92],
    [-0.71, -0.52, 0.47],
    [0.41, -0.78, -0.47],
    [-0.33, 0.21, -0.92],
    [0.64, 0.69, -0.33],
];

fn normalised(v: [f64; 3]) -> [f64; 3] {
    let n = (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
    [v[0] / n, v[1] / n, v[2] / n]
}

/// Band `l` occupies coefficients `l²..(l+1)²`.
fn band_range(l: usize) -> std::ops::Range<usize> {
    l * l..(l + 1) * (l + 1)
}

/// Invert a small dense matrix (row-major, `n x n`) by Gauss-Jordan with partial pivoting.
fn invert(mut a: Vec<f64>, n: usize) -> Vec<f64> {
    let mut inv = vec![0.0; n * n];
    for i in 0..n {
        inv[i * n + i] = 1.0;
    }
    for col in 0..n {
        let pivot = (col..n).max_by(|&r, &s| a[r * n + col].abs().total_cmp(&a[s * n + col].abs())).unwrap_or(col);
        if pivot != col {
            for j in 0..n {
                a.swap(col * n + j, pivot * n + j);
                inv.swap(col * n + j, pivot * n + j);
            }
        }
        let p = a[col * n + col];
        for j in 0..n {
            a[col * n + j] /= p;
            inv[col * n + j] /= p;
        }
        for r in 0..n {
            if r != col {
                let f = a[r * n + col];
                if f != 0.0 {
                    for j in 0..n {
                        a[r * n + j] -= f * a[col * n + j];
                        inv[r * n + j] -= f * inv[col * n + j];
                    }
                }
            }
        }
    }
    inv
}

/// `A⁻¹` for bands 1..3 (the collocation matrices are constant, so they are inverted once).
fn collocation_inverses() -> &'static [Vec<f64>; 3] {
    static INV: OnceLock<[Vec<f64>; 3]> = OnceLock::new();
    INV.get_or_init(|| {
        [1usize, 2, 3].map(|l| {
            let n = 2 * l + 1;
            let mut a = vec![0.0; n * n];
            for (i, d) in COLLOCATION_DIRS.iter().take(n).enumerate() {
                let b = basis(normalised(*d));
                for (m, k) in band_range(l).enumerate() {
                    a[i * n + m] = b[k];
                }
            }
            invert(a, n)
        })
    })
}

/// Per-band rotation matrices for one rotation `R` (bands 1..3; band 0 is invariant).
#[derive(Clone, Debug)]
pub struct ShRotation {
    /// `D_1` (3x3), `D_2` (5x5), `D_3` (7x7), row-major.
    bands: [Vec<f64>; 3],
}

impl ShRotation {
    /// Matrices that turn coefficients of `f` into those of `f'(d) = f(Rᵀ d)`.
    pub fn new(rotation: DMat3) -> Self {
        let inverses = collocation_inverses();
        let rt = rotation.transpose();
        let bands = [1usize, 2, 3].map(|l| {
            let n = 2 * l + 1;
            let mut b = vec![0.0; n * n];
            for (i, d) in COLLOCATION_DIRS.iter().take(n).enumerate() {
                let rd = rt * DVec3::from(normalised(*d));
                let y = basis(rd.to_array());
                for (m, k) in band_range(l).enumerate() {
                    b[i * n + m] = y[k];
                }
            }
            let ainv = &inverses[l - 1];
            let mut dmat = vec![0.0; n * n];
            for r in 0..n {
                for c in 0..n {
                    dmat[r * n + c] = (0..n).map(|j| ainv[r * n + j] * b[j * n + c]).sum();
                }
            }
            dmat
        });
        Self { bands }
    }

    /// Rotate one Gaussian's coefficients in place: `coeffs` is `[K, 3]` coefficient-major for `degree`.
    pub fn apply(&self, coeffs: &mut [f32], degree: u8) {
        for l in 1..=degree.min(3) as usize {
            let n = 2 * l + 1;
            let range = band_range(l);
            let d = &self.bands[l - 1];
            let mut src = [[0.0f64; 3]; 7];
            for (m, k) in range.clone().enumerate() {
                for ch in 0..3 {
                    src[m][ch] = coeffs[k * 3 + ch] as f64;
                }
            }
            for (r, k) in range.enumerate() {
                for ch in 0..3 {
                    let v: f64 = (0..n).map(|c| d[r * n + c] * src[c][ch]).sum();
                    coeffs[k * 3 + ch] = v as f32;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DQuat;

    #[test]
    fn rotated_coefficients_evaluate_like_the_original_in_rotated_directions() {
        let mut seed = 12345u64;
        let mut rnd = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            ((seed >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        };
        for _ in 0..20 {
            let axis = DVec3::new(rnd(), rnd(), rnd()).normalize();
            let rot = DMat3::from_quat(DQuat::from_axis_angle(axis, rnd() * 3.0));
            let coeffs: Vec<f32> = (0..48).map(|_| rnd() as f32).collect();
            let mut rotated = coeffs.clone();
            ShRotation::new(rot).apply(&mut rotated, 3);
            for _ in 0..10 {
                let d = DVec3::new(rnd(), rnd(), rnd()).normalize();
                let before = eval_colour(&coeffs, 3, d.to_array());
                let after = eval_colour(&rotated, 3, (rot * d).to_array());
                for ch in 0..3 {
                    assert!((before[ch] - after[ch]).abs() < 1e-5, "{before:?} vs {after:?}");
                }
            }
        }
    }

    #[test]
    fn identity_rotation_keeps_coefficients() {
        let coeffs: Vec<f32> = (0..48).map(|i| (i as f32 * 0.37).sin()).collect();
        let mut out = coeffs.clone();
        ShRotation::new(DMat3::IDENTITY).apply(&mut out, 3);
        for (a, b) in coeffs.iter().zip(&out) {
            assert!((a - b).abs() < 1e-6);
        }
    }
}
