//! Scene proximity exactly as AHA writes it: the soft minimum distance to the scene Gaussian centres,
//!
//! `d_β(x) = −(1/β) log Σ_j exp(−β‖x − μ_j‖)`,  `∇d_β(x) = Σ_j w_j (x − μ_j)/‖x − μ_j‖`,  `w_j = softmax(−β‖x − μ_j‖)`,
//!
//! over the opacity-filtered, floater-free scene centres in the nav frame. The sum runs over the centres within
//! `r₁ + Δ` of `x` (`r₁` the nearest distance, found in a k-d tree), with `Δ = (ln N − ln(β·tol))/β`: each of the
//! at most `N` dropped terms is below `e^{−β(r₁+Δ)}` while the kept sum is at least `e^{−βr₁}`, so dropping them
//! lowers the sum by a factor of at most `1 + N e^{−βΔ} = 1 + β·tol` and moves `d_β` up by at most
//! `(1/β) ln(1 + β·tol) ≤ tol`. The bound of each query is returned with it.
//!
//! `β` sets how soft the minimum is: `d_β` lies `(1/β) ln n` below the nearest-centre distance when `n` centres are
//! about as near, e.g. 0.4 cm for 5 centres at β = 400 m⁻¹ (the default: the search margin, and so the cost, shrinks
//! as 1/β²).

use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::error::RefineError;

/// The scene centres and the kernel's parameters.
pub struct SceneProximity {
    tree: ImmutableKdTree<f32, 3>,
    centres: Vec<[f32; 3]>,
    beta: f64,
    /// The search margin `Δ` beyond the nearest centre.
    margin: f64,
}

/// One query: `d_β`, its gradient, the nearest centre and the bound on what the dropped terms could change.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Proximity {
    pub value: f64,
    pub gradient: [f64; 3],
    /// Index of the nearest centre and its distance.
    pub nearest: usize,
    pub nearest_distance: f64,
    /// `d_β` with every dropped term added lies in `[value − bound, value]`.
    pub bound: f64,
    /// How many centres the sum ran over.
    pub terms: usize,
}

impl SceneProximity {
    /// Index the nav-frame `centres` for the kernel `β` (1/m) with truncation tolerance `tol` (m).
    pub fn new(centres: Vec<[f32; 3]>, beta: f64, tol: f64) -> Result<SceneProximity, RefineError> {
        if !(beta.is_finite() && beta > 0.0 && tol.is_finite() && tol > 0.0) {
            return Err(RefineError::Parameter(format!("β {beta} and the tolerance {tol} must be positive")));
        }
        if centres.is_empty() {
            return Err(RefineError::Parameter("the scene has no Gaussians left after the floater filters".into()));
        }
        let tree = ImmutableKdTree::new_from_slice(&centres).map_err(|e| RefineError::Parameter(format!("cannot index the scene: {e}")))?;
        let n = centres.len() as f64;
        let margin = ((n.ln() - (beta * tol).min(1.0).ln()) / beta).max(0.0);
        Ok(SceneProximity { tree, centres, beta, margin })
    }

    pub fn len(&self) -> usize {
        self.centres.len()
    }

    pub fn is_empty(&self) -> bool {
        self.centres.is_empty()
    }

    pub fn beta(&self) -> f64 {
        self.beta
    }

    /// The centre of scene Gaussian `j` (nav frame).
    pub fn centre(&self, j: usize) -> [f64; 3] {
        self.centres[j].map(f64::from)
    }

    /// The nearest centre to `x` and its distance.
    pub fn nearest(&self, x: [f64; 3]) -> (usize, f64) {
        let q = x.map(|v| v as f32);
        let hit = self.tree.query(&q).nearest_one::<SquaredEuclidean<f32>>().execute();
        (hit.item as usize, (hit.distance as f64).sqrt())
    }

    /// The nearest centre within `radius` of `x`, if there is one: a bounded search, much cheaper than
    /// [`nearest`](Self::nearest) far from the scene.
    pub fn nearest_within(&self, x: [f64; 3], radius: f64) -> Option<(usize, f64)> {
        let q = x.map(|v| v as f32);
        let one = std::num::NonZero::new(1)?;
        let r2 = (radius * radius) as f32;
        let hits = self.tree.query(&q).nearest_n::<SquaredEuclidean<f32>>(one).within(r2).execute();
        hits.first().map(|h| (h.item as usize, (h.distance as f64).sqrt()))
    }

    /// The centres any query within `slack` of `x` sums over: all those within `r₁ + Δ + 2·slack` of `x`, `r₁` the
    /// distance of `x`'s nearest centre (as [`nearest`](Self::nearest) or [`nearest_within`](Self::nearest_within)
    /// gives it; a point `y` with `‖y − x‖ ≤ slack` has its nearest distance `r₁(y) ≤ r₁ + slack`, and sums over
    /// centres within `r₁(y) + Δ` of itself). Written to `out` in index order; `false` (and `out` empty) when there
    /// are more than `cap` of them, so that a caller keeps the tree query.
    pub fn neighbourhood(&self, x: [f64; 3], r1: f64, slack: f64, cap: usize, out: &mut Vec<u32>) -> bool {
        out.clear();
        let reach = r1 + self.margin + 2.0 * slack;
        let q = x.map(|v| v as f32);
        let hits = self.tree.query(&q).within::<SquaredEuclidean<f32>>((reach * reach) as f32).unsorted().execute();
        if hits.len() > cap || hits.is_empty() {
            return false;
        }
        out.extend(hits.iter().map(|h| h.item));
        out.sort_unstable();
        true
    }

    /// [`query`](Self::query) at `x` over the centres `items` only, which must hold every centre within `r₁ + Δ` of
    /// `x` (a [`neighbourhood`](Self::neighbourhood) of a point within its slack of `x`): the same terms, so the same
    /// value up to rounding, without a tree traversal.
    pub fn query_among(&self, x: [f64; 3], items: &[u32]) -> Proximity {
        let distance = |j: u32| {
            let c = self.centres[j as usize];
            let d = [x[0] - c[0] as f64, x[1] - c[1] as f64, x[2] - c[2] as f64];
            d[0] * d[0] + d[1] * d[1] + d[2] * d[2]
        };
        let Some((nearest, r1)) = items.iter().map(|&j| (j, distance(j))).min_by(|a, b| a.1.total_cmp(&b.1)) else {
            return self.query(x);
        };
        let r1 = r1.sqrt();
        let reach2 = (r1 + self.margin) * (r1 + self.margin);
        self.sum(x, nearest as usize, r1, items.iter().filter(|&&j| distance(j) <= reach2).map(|&j| j as usize))
    }

    /// `d_β` at `x` with its gradient (see the module notes). One traversal of the tree in the common case: the 16
    /// nearest centres; a radius search only when they do not reach `r₁ + Δ`.
    pub fn query(&self, x: [f64; 3]) -> Proximity {
        let q = x.map(|v| v as f32);
        let Some(sixteen) = std::num::NonZero::new(16) else { return self.radius_query(x) };
        let near = self.tree.query(&q).nearest_n::<SquaredEuclidean<f32>>(sixteen).execute();
        let Some(first) = near.first() else { return self.radius_query(x) };
        let r1 = (first.distance as f64).sqrt();
        let reach = r1 + self.margin;
        let complete = near.len() < 16 || near.last().is_some_and(|l| (l.distance as f64).sqrt() > reach);
        if !complete {
            return self.radius_query(x);
        }
        let items = near.iter().filter(|h| (h.distance as f64).sqrt() <= reach).map(|h| h.item as usize);
        self.sum(x, first.item as usize, r1, items)
    }

    fn radius_query(&self, x: [f64; 3]) -> Proximity {
        let (nearest, r1) = self.nearest(x);
        let reach = r1 + self.margin;
        let q = x.map(|v| v as f32);
        let hits = self.tree.query(&q).within::<SquaredEuclidean<f32>>((reach * reach) as f32).unsorted().execute();
        self.sum(x, nearest, r1, hits.iter().map(|h| h.item as usize))
    }

    /// The kernel over the centres `items` (all those within `r₁ + Δ`), `r₁` the nearest distance.
    fn sum(&self, x: [f64; 3], nearest: usize, r1: f64, items: impl Iterator<Item = usize>) -> Proximity {
        let beta = self.beta;
        let (mut sum, mut grad) = (0.0f64, [0.0f64; 3]);
        let mut terms = 0usize;
        for j in items {
            let c = self.centres[j];
            let d = [x[0] - c[0] as f64, x[1] - c[1] as f64, x[2] - c[2] as f64];
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let w = (-beta * (r - r1)).exp();
            sum += w;
            if r > 1e-12 {
                for a in 0..3 {
                    grad[a] += w * d[a] / r;
                }
            }
            terms += 1;
        }
        if terms == 0 {
            // The nearest centre itself (rounding kept it out of the f32 radius search).
            let c = self.centre(nearest);
            let d = [x[0] - c[0], x[1] - c[1], x[2] - c[2]];
            let r = r1.max(1e-12);
            return Proximity { value: r1, gradient: d.map(|v| v / r), nearest, nearest_distance: r1, bound: 0.0, terms: 1 };
        }
        let dropped = (self.centres.len() - terms) as f64;
        let bound = (dropped * (-beta * self.margin).exp() / sum).ln_1p() / beta;
        Proximity { value: r1 - sum.ln() / beta, gradient: grad.map(|g| g / sum), nearest, nearest_distance: r1, bound, terms }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn exact(centres: &[[f32; 3]], beta: f64, x: [f64; 3]) -> f64 {
        let s: f64 = centres
            .iter()
            .map(|c| {
                let r = ((x[0] - c[0] as f64).powi(2) + (x[1] - c[1] as f64).powi(2) + (x[2] - c[2] as f64).powi(2)).sqrt();
                (-beta * r).exp()
            })
            .sum();
        -s.ln() / beta
    }

    #[test]
    fn the_truncated_sum_is_within_its_bound_of_the_full_sum_and_the_gradient_is_exact() {
        let mut rng = gs_core::linalg::SplitMix64::new(3);
        // A floor of 2 cm spaced centres with jitter, and some clutter above it.
        let mut centres = Vec::new();
        for i in 0..60 {
            for j in 0..60 {
                centres.push([i as f32 * 0.02 + 0.004 * rng.unit() as f32, j as f32 * 0.02, 0.002 * rng.unit() as f32]);
            }
        }
        for _ in 0..500 {
            centres.push([rng.unit() as f32 * 1.2, rng.unit() as f32 * 1.2, rng.unit() as f32 * 0.8]);
        }
        for beta in [50.0, 200.0] {
            let p = SceneProximity::new(centres.clone(), beta, 1e-4).unwrap();
            for x in [[0.5, 0.5, 0.03], [0.31, 0.77, 0.0], [0.6, 0.2, 0.4], [2.0, 2.0, 1.0]] {
                let q = p.query(x);
                let full = exact(&centres, beta, x);
                assert!(
                    q.value >= full - 1e-9 && q.value - full <= q.bound + 1e-9,
                    "β {beta} at {x:?}: {} vs {full}, bound {}",
                    q.value,
                    q.bound
                );
                assert!(q.bound <= 1e-4 && q.terms < centres.len(), "{q:?}");
                assert!(q.value <= q.nearest_distance + 1e-12);
                for a in 0..3 {
                    let mut y = x;
                    y[a] += 1e-6;
                    let fd = (p.query(y).value - q.value) / 1e-6;
                    assert!((fd - q.gradient[a]).abs() < 1e-3, "β {beta} axis {a}: {fd} vs {}", q.gradient[a]);
                }
            }
        }
        // A neighbourhood with slack answers every query within the slack as the tree does.
        let p = SceneProximity::new(centres.clone(), 200.0, 1e-4).unwrap();
        let mut hood = Vec::new();
        for x in [[0.5, 0.5, 0.03], [0.31, 0.77, 0.0], [0.6, 0.2, 0.4]] {
            let r1 = p.nearest(x).1;
            assert!(p.neighbourhood(x, r1, 0.02, 100_000, &mut hood));
            assert!(!hood.is_empty() && hood.windows(2).all(|w| w[0] < w[1]));
            for _ in 0..20 {
                let d = [rng.unit() - 0.5, rng.unit() - 0.5, rng.unit() - 0.5];
                let n = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt().max(1e-9);
                let y = [x[0] + 0.02 * d[0] / n, x[1] + 0.02 * d[1] / n, x[2] + 0.02 * d[2] / n];
                let (a, b) = (p.query(y), p.query_among(y, &hood));
                assert_eq!((a.nearest, a.terms), (b.nearest, b.terms), "at {y:?}");
                assert!((a.value - b.value).abs() < 1e-12 && (0..3).all(|k| (a.gradient[k] - b.gradient[k]).abs() < 1e-9));
            }
            assert!(!p.neighbourhood(x, r1, 0.02, 3, &mut hood) && hood.is_empty());
        }
        assert_eq!(p.nearest_within([0.5, 0.5, 0.03], 0.5).map(|h| h.0), Some(p.nearest([0.5, 0.5, 0.03]).0));
        assert_eq!(p.nearest_within([5.0, 5.0, 5.0], 0.5), None);
        assert!(SceneProximity::new(vec![], 200.0, 1e-4).is_err());
        assert!(SceneProximity::new(centres, -1.0, 1e-4).is_err());
    }
}
