//! The optimiser: Levenberg-damped Gauss-Newton over one translation per frame, `T_0 … T_{n−1}` (3 unknowns each),
//! for an energy
//!
//! `E(T) = Σ_t e_t(T_t) + λ_r Σ_t ‖T_t‖² + λ_t Σ_t ‖T_t − T_{t−1}‖²`
//!
//! whose data terms `e_t = Σ r²` depend on one frame each. Each iteration linearises the residuals (`JᵀJ`, `Jᵀr` per
//! frame, from the caller's evaluator), adds the regulariser and the temporal coupling — a block-tridiagonal
//! system of 3x3 blocks — and solves it exactly by block elimination (the block Thomas algorithm, O(n)). A step is
//! kept only when it lowers E; otherwise the damping grows tenfold and the step is retried. The solve stops when
//! the largest per-frame step is below `step_tol`, or when E fell by less than `energy_tol` of itself twice in a
//! row, or after `max_iterations`.

use glam::{DMat3, DVec3};
use rayon::prelude::*;

/// The linearised data terms of one frame at the current translation: `Σ JᵀJ`, `Σ Jᵀr` and `Σ r²`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FrameTerms {
    pub jtj: DMat3,
    pub jtr: DVec3,
    pub energy: f64,
}

impl Default for FrameTerms {
    /// No terms (glam's own default matrix is the identity, not zero).
    fn default() -> Self {
        FrameTerms { jtj: DMat3::ZERO, jtr: DVec3::ZERO, energy: 0.0 }
    }
}

impl FrameTerms {
    /// Add a scalar residual `r` with gradient `j` (∂r/∂T).
    pub fn add(&mut self, r: f64, j: DVec3) {
        self.jtj += DMat3::from_cols(j * j.x, j * j.y, j * j.z);
        self.jtr += j * r;
        self.energy += r * r;
    }

    /// Add a 3-vector residual whose Jacobian is `scale · I`.
    pub fn add_vector(&mut self, r: DVec3, scale: f64) {
        self.jtj += DMat3::from_diagonal(DVec3::splat(scale * scale));
        self.jtr += r * scale;
        self.energy += r.length_squared();
    }

    pub fn scaled(self, w: f64) -> FrameTerms {
        FrameTerms { jtj: self.jtj * w, jtr: self.jtr * w, energy: self.energy * w }
    }
}

impl std::ops::AddAssign for FrameTerms {
    fn add_assign(&mut self, o: FrameTerms) {
        self.jtj += o.jtj;
        self.jtr += o.jtr;
        self.energy += o.energy;
    }
}

/// The regulariser, the temporal weight and the stopping rule.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SolveOptions {
    /// λ_r, on `‖T‖²`.
    pub lambda_reg: f64,
    /// λ_t, on `‖T_t − T_{t−1}‖²`.
    pub lambda_smooth: f64,
    pub max_iterations: usize,
    /// Stop when no frame's translation changes by more than this (metres).
    pub step_tol: f64,
    /// Or when two steps in a row lower E by less than this fraction of it.
    #[serde(default = "default_energy_tol")]
    pub energy_tol: f64,
}

fn default_energy_tol() -> f64 {
    1e-6
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions { lambda_reg: 0.01, lambda_smooth: 1.0, max_iterations: 60, step_tol: 1e-4, energy_tol: default_energy_tol() }
    }
}

/// What a solve did.
#[derive(Clone, Debug, PartialEq)]
pub struct Solution {
    pub translations: Vec<DVec3>,
    pub iterations: usize,
    pub energy_start: f64,
    pub energy_end: f64,
    /// The largest per-frame change of the last accepted step.
    pub last_step: f64,
    /// Whether the step tolerance was reached (not the iteration cap).
    pub converged: bool,
}

fn total(terms: &[FrameTerms], t: &[DVec3], o: &SolveOptions) -> f64 {
    let data: f64 = terms.iter().map(|f| f.energy).sum();
    let reg: f64 = t.iter().map(|v| v.length_squared()).sum::<f64>() * o.lambda_reg;
    let smooth: f64 = t.windows(2).map(|w| (w[1] - w[0]).length_squared()).sum::<f64>() * o.lambda_smooth;
    data + reg + smooth
}

/// Solve `A Δ = b` for the block-tridiagonal `A` with diagonal blocks `diag` and off-diagonal blocks `−λ I`.
fn block_thomas(diag: &[DMat3], lambda: f64, b: &[DVec3]) -> Vec<DVec3> {
    let n = diag.len();
    let mut inv = Vec::with_capacity(n);
    let mut y = Vec::with_capacity(n);
    for t in 0..n {
        let (d, rhs) = if t == 0 {
            (diag[0], b[0])
        } else {
            let prev: DMat3 = inv[t - 1];
            (diag[t] - prev * (lambda * lambda), b[t] + prev * y[t - 1] * lambda)
        };
        inv.push(d.inverse());
        y.push(rhs);
    }
    let mut x = vec![DVec3::ZERO; n];
    for t in (0..n).rev() {
        let rhs = if t + 1 < n { y[t] + x[t + 1] * lambda } else { y[t] };
        x[t] = inv[t] * rhs;
    }
    x
}

/// Minimise E from `start`; `eval(t, T_t)` returns frame `t`'s linearised data terms. Frames are evaluated in
/// parallel when `parallel`.
pub fn gauss_newton(start: Vec<DVec3>, eval: &(dyn Fn(usize, DVec3) -> FrameTerms + Sync), o: &SolveOptions, parallel: bool) -> Solution {
    let n = start.len();
    let eval_all = |t: &[DVec3]| -> Vec<FrameTerms> {
        if parallel { (0..n).into_par_iter().map(|k| eval(k, t[k])).collect() } else { (0..n).map(|k| eval(k, t[k])).collect() }
    };
    let mut t = start;
    let mut terms = eval_all(&t);
    let mut energy = total(&terms, &t, o);
    let energy_start = energy;
    let (mut damping, mut iterations, mut last_step, mut converged) = (0.0f64, 0usize, 0.0f64, n == 0);
    let mut small_decreases = 0usize;
    while iterations < o.max_iterations && !converged {
        iterations += 1;
        let mut accepted = false;
        for _ in 0..12 {
            let diag: Vec<DMat3> = (0..n)
                .map(|k| {
                    let neighbours = (k > 0) as u8 as f64 + (k + 1 < n) as u8 as f64;
                    let d = terms[k].jtj + DMat3::from_diagonal(DVec3::splat(o.lambda_reg + o.lambda_smooth * neighbours));
                    d + DMat3::from_diagonal(DVec3::new(d.x_axis.x, d.y_axis.y, d.z_axis.z) * damping)
                })
                .collect();
            let b: Vec<DVec3> = (0..n)
                .map(|k| {
                    let mut g = terms[k].jtr + t[k] * o.lambda_reg;
                    if k > 0 {
                        g += (t[k] - t[k - 1]) * o.lambda_smooth;
                    }
                    if k + 1 < n {
                        g -= (t[k + 1] - t[k]) * o.lambda_smooth;
                    }
                    -g
                })
                .collect();
            let step = block_thomas(&diag, o.lambda_smooth, &b);
            let trial: Vec<DVec3> = t.iter().zip(&step).map(|(a, d)| *a + *d).collect();
            if trial.iter().any(|v| !v.is_finite()) {
                damping = (damping * 10.0).max(1e-3);
                continue;
            }
            let trial_terms = eval_all(&trial);
            let trial_energy = total(&trial_terms, &trial, o);
            if trial_energy <= energy {
                last_step = step.iter().map(|d| d.abs().max_element()).fold(0.0, f64::max);
                small_decreases = if energy - trial_energy < o.energy_tol * energy { small_decreases + 1 } else { 0 };
                t = trial;
                terms = trial_terms;
                energy = trial_energy;
                damping *= 0.1;
                accepted = true;
                converged = last_step < o.step_tol || small_decreases >= 2;
                break;
            }
            damping = (damping * 10.0).max(1e-3);
        }
        if !accepted {
            // No damped step lowers E any more: a minimum to the solver's precision.
            converged = true;
            last_step = 0.0;
        }
    }
    Solution { translations: t, iterations, energy_start, energy_end: energy, last_step, converged }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn block_elimination_solves_the_tridiagonal_system() {
        let n = 7;
        let diag: Vec<DMat3> = (0..n)
            .map(|k| {
                DMat3::from_diagonal(DVec3::new(3.0 + k as f64, 4.0, 5.0))
                    + DMat3::from_cols_array(&[0.0, 0.5, 0.0, 0.5, 0.0, 0.2, 0.0, 0.2, 0.0])
            })
            .collect();
        let b: Vec<DVec3> = (0..n).map(|k| DVec3::new(k as f64, 1.0 - k as f64, 0.5)).collect();
        let lambda = 0.7;
        let x = block_thomas(&diag, lambda, &b);
        for k in 0..n {
            let mut r = diag[k] * x[k];
            if k > 0 {
                r -= x[k - 1] * lambda;
            }
            if k + 1 < n {
                r -= x[k + 1] * lambda;
            }
            assert!((r - b[k]).length() < 1e-12, "row {k}: {r} vs {}", b[k]);
        }
    }

    #[test]
    fn a_nonlinear_pull_converges_to_the_smooth_compromise() {
        // Frames 10..20 want z = 0.03 through a saturating residual; the rest want nothing: the solution follows
        // with smooth shoulders, and the optimum satisfies the normal equations.
        let eval = |t: usize, v: DVec3| {
            let mut f = FrameTerms::default();
            if (10..20).contains(&t) {
                let r = (v.z - 0.03).tanh() * 3.0;
                let dr = 3.0 * (1.0 - (v.z - 0.03).tanh().powi(2));
                f.add(r, DVec3::new(0.0, 0.0, dr));
            }
            f
        };
        let o = SolveOptions { lambda_reg: 0.01, lambda_smooth: 0.5, max_iterations: 50, step_tol: 1e-10, energy_tol: 1e-14 };
        let s = gauss_newton(vec![DVec3::ZERO; 30], &eval, &o, true);
        assert!(s.converged && s.energy_end < s.energy_start, "{s:?}");
        // The optimum, from an independent dense Newton solve of the same energy (numpy): 0.0299667024 in the
        // middle, 0.0128801008 at the ends; Gauss-Newton reaches it in a few iterations.
        assert!((s.translations[15].z - 0.029_966_702_4).abs() < 1e-8, "{}", s.translations[15].z);
        assert!((s.translations[0].z - 0.012_880_100_8).abs() < 1e-8, "{}", s.translations[0].z);
        assert!(s.iterations <= 6, "{} iterations", s.iterations);
        for w in s.translations.windows(2) {
            assert!((w[1].z - w[0].z).abs() < 0.01);
        }
    }
}
