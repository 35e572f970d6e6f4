//! Floater filters: low opacity, isolation (a statistical outlier test on k-nearest-neighbour distances) and size.
//!
//! Isolation follows PCL's statistical outlier removal with robust statistics: for each centre the mean distance
//! to its `k` nearest neighbours, `m_i`; on `ln m_i` (densities vary multiplicatively between foreground and
//! background) a centre is an outlier when it is more than `sigma` robust standard deviations (1.4826 x MAD) above
//! the median. The median and MAD come from an even subsample of 20,000 centres. Centres that share a voxel of
//! side `T/sqrt(3)` (`T` the threshold distance) with at least `k` others are inliers without a query, since all
//! their `k` nearest neighbours are within `T`; only the rest are queried, which keeps a million centres fast.

use std::num::NonZero;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use crate::NavError;

/// How many centres each filter removed.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FilterCounts {
    pub input: usize,
    pub low_opacity: usize,
    pub isolated: usize,
    pub huge: usize,
    pub kept: usize,
}

const STATS_SAMPLE: usize = 20_000;

/// Mean distance from `p` to its `k` nearest neighbours other than itself (the first hit, at distance 0, is
/// skipped; duplicates of `p` count as neighbours at distance 0).
fn mean_knn(tree: &ImmutableKdTree<f32, 3>, p: &[f32; 3], k: usize) -> f64 {
    let n = NonZero::new(k + 1).unwrap_or(NonZero::<usize>::MIN);
    let hits = tree.query(p).nearest_n::<SquaredEuclidean<f32>>(n).execute();
    let d: f64 = hits.iter().skip(1).map(|h| (h.distance as f64).sqrt()).sum();
    d / (hits.len().saturating_sub(1)).max(1) as f64
}

fn median(v: &mut [f64]) -> f64 {
    let k = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(k, f64::total_cmp);
    *m
}

/// Which of `points` are isolated (true = outlier), by the test in the module docs; also returns the threshold
/// distance `T` (scene units). Fewer than `k + 2` points: nothing is isolated.
pub fn isolated(points: &[[f32; 3]], k: usize, sigma: f64) -> Result<(Vec<bool>, f64), NavError> {
    let n = points.len();
    if k == 0 || n < k + 2 {
        return Ok((vec![false; n], f64::INFINITY));
    }
    let tree: ImmutableKdTree<f32, 3> =
        ImmutableKdTree::new_from_slice(points).map_err(|e| NavError::Degenerate(format!("cannot index the Gaussian centres: {e}")))?;
    let step = n.div_ceil(STATS_SAMPLE).max(1);
    let mut logs: Vec<f64> = points.par_iter().step_by(step).map(|p| mean_knn(&tree, p, k).max(1e-30).ln()).collect();
    let med = median(&mut logs);
    let mut dev: Vec<f64> = logs.iter().map(|l| (l - med).abs()).collect();
    let mad = median(&mut dev);
    let threshold = (med + sigma * 1.4826 * mad.max(1e-3)).exp();

    // Voxel shortcut: sort centres by voxel key and accept whole well-populated voxels.
    let voxel = threshold / 3f64.sqrt();
    let key = |p: &[f32; 3]| -> u64 {
        let q = |x: f32| ((x as f64 / voxel).floor() as i64).clamp(-(1 << 20), (1 << 20) - 1) as u64 & 0x1f_ffff;
        (q(p[0]) << 42) | (q(p[1]) << 21) | q(p[2])
    };
    let mut order: Vec<(u64, u32)> = points.par_iter().enumerate().map(|(i, p)| (key(p), i as u32)).collect();
    order.par_sort_unstable();
    let mut to_query: Vec<u32> = Vec::new();
    let mut start = 0;
    while start < order.len() {
        let mut end = start + 1;
        while end < order.len() && order[end].0 == order[start].0 {
            end += 1;
        }
        if end - start < k + 1 {
            to_query.extend(order[start..end].iter().map(|&(_, i)| i));
        }
        start = end;
    }
    let mut out = vec![false; n];
    let flagged: Vec<u32> = to_query.par_iter().copied().filter(|&i| mean_knn(&tree, &points[i as usize], k) > threshold).collect();
    for i in flagged {
        out[i as usize] = true;
    }
    Ok((out, threshold))
}

#[cfg(test)]
mod tests {
    use super::*;
    use gs_core::linalg::SplitMix64;

    #[test]
    fn isolated_points_are_found_and_dense_ones_kept() {
        let mut rng = SplitMix64::new(1);
        let mut pts: Vec<[f32; 3]> = (0..30_000).map(|_| [rng.unit() as f32, rng.unit() as f32, 0.02 * rng.unit() as f32]).collect();
        let floaters: Vec<[f32; 3]> = (0..20).map(|i| [0.05 * i as f32, 0.5, 0.5 + 0.01 * i as f32]).collect();
        let first_floater = pts.len();
        pts.extend(&floaters);
        let (out, t) = isolated(&pts, 8, 3.0).unwrap();
        assert!(t.is_finite() && t > 0.0);
        let dense_removed = out[..first_floater].iter().filter(|&&o| o).count();
        assert!(dense_removed < 30, "{dense_removed} dense points flagged");
        assert!(out[first_floater..].iter().all(|&o| o), "all floaters flagged");
        // The voxel shortcut must agree with querying everything.
        let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&pts).unwrap();
        for (i, p) in pts.iter().enumerate().step_by(97) {
            assert_eq!(mean_knn(&tree, p, 8) > t, out[i], "point {i}");
        }
    }
}
