//! The Gaussian cloud: structure of arrays, in the parametrisation 3DGS optimises.

use crate::sh;

/// A set of 3D Gaussians as structure of arrays.
///
/// Storage convention (the same as an INRIA PLY, so PLY round trips are bit-exact and conversions happen only at
/// file boundaries):
/// - `positions`: centres, in the scene's own frame and units.
/// - `rotations`: unit quaternions `(w, x, y, z)`; `R(q)` maps the Gaussian's local axes into the scene.
/// - `log_scales`: natural log of the per-axis standard deviation (`σ = exp(log_scale)`).
/// - `opacity_logits`: `α = sigmoid(opacity_logit)`.
/// - `sh`: `[N, K, 3]` coefficient-major with `K = (degree + 1)²`, RGB last; `sh[i*K*3 + 0..3]` is the DC term.
///
/// Every array has one entry per Gaussian; [`GaussianCloud::check`] verifies the lengths.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct GaussianCloud {
    pub positions: Vec<[f32; 3]>,
    pub rotations: Vec<[f32; 4]>,
    pub log_scales: Vec<[f32; 3]>,
    pub opacity_logits: Vec<f32>,
    pub sh: Vec<f32>,
    pub sh_degree: u8,
}

/// Logistic sigmoid, used to activate opacities.
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Inverse of [`sigmoid`], with `p` kept inside `[eps, 1 - eps]` so that quantised 0 and 1 stay finite.
pub fn logit(p: f32, eps: f32) -> f32 {
    let p = p.clamp(eps, 1.0 - eps);
    (p / (1.0 - p)).ln()
}

impl GaussianCloud {
    /// An empty cloud with room for `n` Gaussians of the given SH degree.
    pub fn with_capacity(n: usize, sh_degree: u8) -> Self {
        Self {
            positions: Vec::with_capacity(n),
            rotations: Vec::with_capacity(n),
            log_scales: Vec::with_capacity(n),
            opacity_logits: Vec::with_capacity(n),
            sh: Vec::with_capacity(n * sh::coeff_count(sh_degree) * 3),
            sh_degree,
        }
    }

    pub fn len(&self) -> usize {
        self.positions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }

    /// Coefficients per colour channel, `(degree + 1)²`.
    pub fn sh_coeffs(&self) -> usize {
        sh::coeff_count(self.sh_degree)
    }

    /// The `[K, 3]` SH block of Gaussian `i`.
    pub fn sh_of(&self, i: usize) -> &[f32] {
        let k3 = self.sh_coeffs() * 3;
        &self.sh[i * k3..(i + 1) * k3]
    }

    /// Append one Gaussian; `sh` must hold `K * 3` values for this cloud's degree.
    pub fn push(&mut self, position: [f32; 3], rotation: [f32; 4], log_scale: [f32; 3], opacity_logit: f32, sh: &[f32]) {
        debug_assert_eq!(sh.len(), self.sh_coeffs() * 3);
        self.positions.push(position);
        self.rotations.push(rotation);
        self.log_scales.push(log_scale);
        self.opacity_logits.push(opacity_logit);
        self.sh.extend_from_slice(sh);
    }

    /// Verify that every array has one entry per Gaussian.
    pub fn check(&self) -> Result<(), String> {
        let n = self.len();
        let sh_len = n * self.sh_coeffs() * 3;
        if self.sh_degree > 3 {
            return Err(format!("SH degree {} is above 3", self.sh_degree));
        }
        if self.rotations.len() != n || self.log_scales.len() != n || self.opacity_logits.len() != n || self.sh.len() != sh_len {
            return Err(format!(
                "inconsistent array lengths: {n} positions, {} rotations, {} scales, {} opacities, {} SH values (expected {sh_len})",
                self.rotations.len(),
                self.log_scales.len(),
                self.opacity_logits.len(),
                self.sh.len()
            ));
        }
        Ok(())
    }

    /// Activated opacity of Gaussian `i`.
    pub fn opacity(&self, i: usize) -> f32 {
        sigmoid(self.opacity_logits[i])
    }

    /// Per-axis standard deviations of Gaussian `i`.
    pub fn scale(&self, i: usize) -> [f32; 3] {
        self.log_scales[i].map(f32::exp)
    }

    /// Keep only the Gaussians for which `keep(i)` is true, preserving order.
    pub fn retain_indices(&mut self, keep: impl Fn(usize) -> bool) {
        let k3 = self.sh_coeffs() * 3;
        let mut w = 0;
        for r in 0..self.len() {
            if keep(r) {
                self.positions[w] = self.positions[r];
                self.rotations[w] = self.rotations[r];
                self.log_scales[w] = self.log_scales[r];
                self.opacity_logits[w] = self.opacity_logits[r];
                self.sh.copy_within(r * k3..(r + 1) * k3, w * k3);
                w += 1;
            }
        }
        self.positions.truncate(w);
        self.rotations.truncate(w);
        self.log_scales.truncate(w);
        self.opacity_logits.truncate(w);
        self.sh.truncate(w * k3);
    }

    /// Change the SH degree: coefficients above the new degree are dropped, new ones are zero.
    pub fn set_sh_degree(&mut self, degree: u8) {
        let degree = degree.min(3);
        if degree == self.sh_degree {
            return;
        }
        let (old_k, new_k) = (self.sh_coeffs(), sh::coeff_count(degree));
        let mut out = vec![0.0f32; self.len() * new_k * 3];
        let keep = old_k.min(new_k) * 3;
        for i in 0..self.len() {
            out[i * new_k * 3..i * new_k * 3 + keep].copy_from_slice(&self.sh[i * old_k * 3..i * old_k * 3 + keep]);
        }
        self.sh = out;
        self.sh_degree = degree;
    }

    /// Gaussians whose position, rotation, scale, opacity or SH holds a non-finite value, or whose quaternion has zero
    /// length, each with the name of the first offending attribute.
    pub fn invalid_entries(&self) -> Vec<(usize, &'static str)> {
        let k3 = self.sh_coeffs() * 3;
        let mut bad = Vec::new();
        for i in 0..self.len() {
            let what = if !self.positions[i].iter().all(|v| v.is_finite()) {
                Some("position")
            } else if !self.rotations[i].iter().all(|v| v.is_finite()) {
                Some("rotation")
            } else if self.rotations[i].iter().all(|&v| v == 0.0) {
                Some("rotation (zero quaternion)")
            } else if !self.log_scales[i].iter().all(|v| v.is_finite()) {
                Some("scale")
            } else if !self.opacity_logits[i].is_finite() {
                Some("opacity")
            } else if !self.sh[i * k3..(i + 1) * k3].iter().all(|v| v.is_finite()) {
                Some("colour (SH)")
            } else {
                None
            };
            if let Some(w) = what {
                bad.push((i, w));
            }
        }
        bad
    }

    /// Normalise every quaternion that is not already of unit length (within f32 rounding). Quaternions that are
    /// already unit are left bit-for-bit untouched, so write/read round trips stay exact.
    pub fn normalise_rotations(&mut self) {
        for q in &mut self.rotations {
            *q = normalised_quat(*q);
        }
    }

    /// Axis-aligned bounds of the centres, `None` for an empty cloud.
    pub fn bounds(&self) -> Option<([f32; 3], [f32; 3])> {
        let first = *self.positions.first()?;
        Some(self.positions.iter().fold((first, first), |(lo, hi), p| {
            ([lo[0].min(p[0]), lo[1].min(p[1]), lo[2].min(p[2])], [hi[0].max(p[0]), hi[1].max(p[1]), hi[2].max(p[2])])
        }))
    }

    /// Per-axis `lo`/`hi` quantiles of the centres (e.g. 0.02 and 0.98 for a box that ignores floaters).
    pub fn quantile_bounds(&self, lo: f64, hi: f64) -> Option<([f32; 3], [f32; 3])> {
        if self.is_empty() {
            return None;
        }
        let mut out = ([0.0f32; 3], [0.0f32; 3]);
        let mut axis: Vec<f32> = Vec::with_capacity(self.len());
        for a in 0..3 {
            axis.clear();
            axis.extend(self.positions.iter().map(|p| p[a]));
            out.0[a] = quantile(&mut axis, lo);
            out.1[a] = quantile(&mut axis, hi);
        }
        Some(out)
    }
}

/// The `q`-quantile (nearest rank) of `values`, reordering them. `values` must not be empty.
pub fn quantile(values: &mut [f32], q: f64) -> f32 {
    let idx = ((values.len() - 1) as f64 * q.clamp(0.0, 1.0)).round() as usize;
    let (_, v, _) = values.select_nth_unstable_by(idx, |a, b| a.total_cmp(b));
    *v
}

/// `q / |q|`, unless `q` is already unit within f32 rounding (then `q` unchanged) or zero (then unchanged too, and
/// reported by [`GaussianCloud::invalid_entries`]).
pub fn normalised_quat(q: [f32; 4]) -> [f32; 4] {
    let n2 = q.iter().map(|&v| v as f64 * v as f64).sum::<f64>();
    if (n2 - 1.0).abs() <= 4e-7 || n2 == 0.0 || !n2.is_finite() {
        return q;
    }
    let inv = 1.0 / n2.sqrt();
    q.map(|v| (v as f64 * inv) as f32)
}
