//! Pose-dependent correction (the AHA! paper's Step 3, made linear): canonical per-Gaussian offsets predicted from
//! the pose before LBS.
//!
//! Pose feature `f(θ) = vec(R_j − I)` over the body joints (all but the root, 9 values each, as SMPL's pose blend
//! shapes use). PCA of the training features gives `K` components (`K` in 10..=20); at test time the pose's
//! coefficients `c = Uᵀ(f − f̄)` are clipped to ±2σ of the training coefficients, so unseen poses stay bounded.
//! Offsets are linear in `c`: `δ(θ) = b + Σ_k c_k W_k`, fitted by ridge regression (`λ` on `W` only) to the offsets
//! that carry each training frame's posed Gaussians back to the canonical space through the inverse of their
//! blended LBS map (`δ = A⁻¹(x_posed − t) − x_canonical`).

use crate::body::BodyError;
use glam::{DMat3, DVec3};
pub use gs_core::linalg::symmetric_eigen;

/// A fitted correction for `G` Gaussians.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseCorrection {
    /// Feature mean `[D]`, `D = 9 · (J − 1)`.
    pub mean: Vec<f64>,
    /// Principal components `[K, D]`, orthonormal rows.
    pub components: Vec<f64>,
    /// Standard deviation of each coefficient on the training poses `[K]`.
    pub sigma: Vec<f64>,
    /// Offset at the mean pose `[G, 3]`.
    pub bias: Vec<f64>,
    /// Offset per unit coefficient `[K, G, 3]`.
    pub offsets: Vec<f64>,
}

/// The pose feature of local joint rotations (root excluded).
pub fn pose_feature(rotations: &[DMat3]) -> Vec<f64> {
    let mut f = Vec::with_capacity(9 * rotations.len().saturating_sub(1));
    for r in rotations.iter().skip(1) {
        let m = *r - DMat3::IDENTITY;
        for row in 0..3 {
            for col in 0..3 {
                f.push(m.col(col)[row]);
            }
        }
    }
    f
}

/// Solve the small dense system `m x = b` (row-major `n x n`, several right-hand sides as columns of `b [n, r]`).
fn solve(mut m: Vec<f64>, n: usize, mut b: Vec<f64>, r: usize) -> Vec<f64> {
    for col in 0..n {
        let piv = (col..n).max_by(|&x, &y| m[x * n + col].abs().total_cmp(&m[y * n + col].abs())).unwrap_or(col);
        if piv != col {
            for k in 0..n {
                m.swap(col * n + k, piv * n + k);
            }
            for k in 0..r {
                b.swap(col * r + k, piv * r + k);
            }
        }
        let d = m[col * n + col];
        for row in col + 1..n {
            let f = m[row * n + col] / d;
            if f != 0.0 {
                for k in col..n {
                    m[row * n + k] -= f * m[col * n + k];
                }
                for k in 0..r {
                    b[row * r + k] -= f * b[col * r + k];
                }
            }
        }
    }
    for col in (0..n).rev() {
        let d = m[col * n + col];
        for k in 0..r {
            let mut x = b[col * r + k];
            for j in col + 1..n {
                x -= m[col * n + j] * b[j * r + k];
            }
            b[col * r + k] = x / d;
        }
    }
    b
}

/// One training frame: the local joint rotations and the observed posed centres with the blended LBS map
/// `(A, t)` of each Gaussian for that pose.
pub struct TrainingFrame {
    pub rotations: Vec<DMat3>,
    pub posed_means: Vec<DVec3>,
    pub blended: Vec<(DMat3, DVec3)>,
}

impl PoseCorrection {
    pub fn components(&self) -> usize {
        self.sigma.len()
    }

    pub fn gaussians(&self) -> usize {
        self.bias.len() / 3
    }

    /// Fit `k` components with ridge weight `lambda` to `frames` of Gaussians whose canonical centres are `canonical`.
    pub fn fit(canonical: &[DVec3], frames: &[TrainingFrame], k: usize, lambda: f64) -> Result<PoseCorrection, BodyError> {
        let f = frames.len();
        if f < 2 {
            return Err(BodyError::Correction(format!("{f} training frames: at least two are needed")));
        }
        let feats: Vec<Vec<f64>> = frames.iter().map(|fr| pose_feature(&fr.rotations)).collect();
        let d = feats[0].len();
        if d == 0 || feats.iter().any(|x| x.len() != d) {
            return Err(BodyError::Correction("training frames must all have the same joints".into()));
        }
        let k = k.min(d).min(f - 1).max(1);
        let mean: Vec<f64> = (0..d).map(|i| feats.iter().map(|x| x[i]).sum::<f64>() / f as f64).collect();
        let mut cov = vec![0.0; d * d];
        for x in &feats {
            for i in 0..d {
                let xi = x[i] - mean[i];
                for j in 0..d {
                    cov[i * d + j] += xi * (x[j] - mean[j]) / f as f64;
                }
            }
        }
        let (_, vecs) = symmetric_eigen(cov, d);
        let components: Vec<f64> = vecs[..k * d].to_vec();
        let coeffs: Vec<Vec<f64>> =
            feats.iter().map(|x| (0..k).map(|c| (0..d).map(|i| components[c * d + i] * (x[i] - mean[i])).sum()).collect()).collect();
        let sigma: Vec<f64> = (0..k).map(|c| (coeffs.iter().map(|v| v[c] * v[c]).sum::<f64>() / f as f64).sqrt().max(1e-12)).collect();
        // Targets: canonical-space offsets per frame.
        let g = canonical.len();
        let mut targets = vec![0.0; f * g * 3];
        for (t, fr) in frames.iter().enumerate() {
            if fr.posed_means.len() != g || fr.blended.len() != g {
                return Err(BodyError::Correction(format!("training frame {t} has {} Gaussians, the avatar {g}", fr.posed_means.len())));
            }
            for i in 0..g {
                let (a, tr) = fr.blended[i];
                let back = a.inverse() * (fr.posed_means[i] - tr);
                let off = back - canonical[i];
                for c in 0..3 {
                    targets[(t * g + i) * 3 + c] = off[c];
                }
            }
        }
        // Ridge regression with design [1, c_1..c_K]: (ZᵀZ + λ diag(0, 1..1)) W = Zᵀ Δ.
        let p = k + 1;
        let mut ztz = vec![0.0; p * p];
        for v in &coeffs {
            let z: Vec<f64> = std::iter::once(1.0).chain(v.iter().copied()).collect();
            for i in 0..p {
                for j in 0..p {
                    ztz[i * p + j] += z[i] * z[j];
                }
            }
        }
        for i in 1..p {
            ztz[i * p + i] += lambda;
        }
        let r = g * 3;
        let mut ztd = vec![0.0; p * r];
        for (t, v) in coeffs.iter().enumerate() {
            let z: Vec<f64> = std::iter::once(1.0).chain(v.iter().copied()).collect();
            for (i, zi) in z.iter().enumerate() {
                for q in 0..r {
                    ztd[i * r + q] += zi * targets[t * r + q];
                }
            }
        }
        let w = solve(ztz, p, ztd, r);
        Ok(PoseCorrection { mean, components, sigma, bias: w[..r].to_vec(), offsets: w[r..].to_vec() })
    }

    /// The clipped PCA coefficients of a pose.
    pub fn coefficients(&self, rotations: &[DMat3]) -> Vec<f64> {
        let x = pose_feature(rotations);
        let d = self.mean.len();
        (0..self.components())
            .map(|c| {
                let v: f64 = (0..d.min(x.len())).map(|i| self.components[c * d + i] * (x[i] - self.mean[i])).sum();
                v.clamp(-2.0 * self.sigma[c], 2.0 * self.sigma[c])
            })
            .collect()
    }

    /// Canonical offsets for a pose, `[G]`.
    pub fn offsets_for(&self, rotations: &[DMat3]) -> Vec<DVec3> {
        let c = self.coefficients(rotations);
        let g = self.gaussians();
        (0..g)
            .map(|i| {
                let mut o = DVec3::new(self.bias[i * 3], self.bias[i * 3 + 1], self.bias[i * 3 + 2]);
                for (k, ck) in c.iter().enumerate() {
                    let w = &self.offsets[(k * g + i) * 3..(k * g + i) * 3 + 3];
                    o += DVec3::new(w[0], w[1], w[2]) * *ck;
                }
                o
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jacobi_eigen_of_a_known_matrix() {
        let a = vec![4.0, 1.0, 0.0, 1.0, 3.0, 0.0, 0.0, 0.0, 1.0];
        let (vals, vecs) = symmetric_eigen(a.clone(), 3);
        assert!((vals[0] - (3.5 + 0.5f64 * 5f64.sqrt())).abs() < 1e-12 && (vals[2] - 1.0).abs() < 1e-12);
        for k in 0..3 {
            let v = &vecs[k * 3..k * 3 + 3];
            for i in 0..3 {
                let av: f64 = (0..3).map(|j| a[i * 3 + j] * v[j]).sum();
                assert!((av - vals[k] * v[i]).abs() < 1e-10);
            }
        }
    }
}
