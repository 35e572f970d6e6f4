//! Floater filters: low opacity, isolation (a statistical outlier test on k-nearest-neighbour distances) and size.
//!
//! Isolation follows PCL's statistical outlier removal with robust statistics: for each centre the mean distance
//! to its `k` nearest neighbours, `m_i`; on `ln m_i` (densities vary multiplicatively between foreground and
//! background) a centre is an outlier when it is more than `sigma` robust standard deviations (1.4826 x MAD) above
//! the median, and always when it is more than [`MIN_RATIO`] times the median distance (so a very regular capture,
//! with a tiny MAD, does not lose its ordinary points). The median and MAD come from an even subsample of 20,000
//! centres. A centre whose voxel and its 26 neighbours (voxels of side `T/(2·sqrt 3)`, `T` the threshold distance)
//! hold at least `k` other centres is an inlier without a query, since all its `k` nearest neighbours are then
//! within `T`; only the rest are queried, which keeps a million centres fast.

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
/// The isolation threshold is at least this multiple of the median mean-kNN distance.
pub const MIN_RATIO: f64 = 4.0;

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
    let threshold = (med + sigma * 1.4826 * mad).exp().max(MIN_RATIO * med.exp());

    // A centre's 3x3x3 block of voxels of side T/(2 sqrt 3) lies within T of it.
    let to_query = sparse_block_members(points, threshold / (2.0 * 3f64.sqrt()), k, step);
    let mut out = vec![false; n];
    let flagged: Vec<u32> = to_query.par_iter().copied().filter(|&i| mean_knn(&tree, &points[i as usize], k) > threshold).collect();
    for i in flagged {
        out[i as usize] = true;
    }
    Ok((out, threshold))
}

/// Most columns in the dense column index of [`sparse_block_members`].
const MAX_COLUMNS: usize = 1 << 24;

/// The centres that need a query: those whose 3x3x3 block of voxels (side `voxel`) holds fewer than `k + 1`
/// centres, plus those outside the 0.5%-99.5% horizontal box of a subsample (taken every `step`). Centres are
/// sorted by (column, layer); a dense index of columns over the box finds the nine neighbouring columns, and a
/// binary search within each the three layers.
fn sparse_block_members(points: &[[f32; 3]], voxel: f64, k: usize, step: usize) -> Vec<u32> {
    let mut lo = [0.0f64; 2];
    let mut hi = [0.0f64; 2];
    for axis in 0..2 {
        let mut v: Vec<f32> = points.iter().step_by(step).map(|p| p[axis]).collect();
        lo[axis] = gs_core::cloud::quantile(&mut v, 0.005) as f64 - voxel;
        hi[axis] = gs_core::cloud::quantile(&mut v, 0.995) as f64 + voxel;
    }
    let nx = ((hi[0] - lo[0]) / voxel).ceil();
    let ny = ((hi[1] - lo[1]) / voxel).ceil();
    if !(nx.is_finite() && ny.is_finite() && nx >= 1.0 && ny >= 1.0 && nx * ny <= MAX_COLUMNS as f64) {
        return (0..points.len() as u32).collect();
    }
    let (nx, ny) = (nx as usize, ny as usize);
    let column = |p: &[f32; 3]| -> Option<usize> {
        let fx = ((p[0] as f64 - lo[0]) / voxel).floor();
        let fy = ((p[1] as f64 - lo[1]) / voxel).floor();
        (fx >= 0.0 && fy >= 0.0 && (fx as usize) < nx && (fy as usize) < ny).then(|| fy as usize * nx + fx as usize)
    };
    let layer = |p: &[f32; 3]| ((p[2] as f64 / voxel).floor().clamp(-1e9, 1e9) as i64 + (1i64 << 31)) as u64;
    let mut outside: Vec<u32> = Vec::new();
    let mut order: Vec<(u64, u32)> = Vec::with_capacity(points.len());
    for (i, p) in points.iter().enumerate() {
        match column(p) {
            Some(c) => order.push((((c as u64) << 32) | layer(p), i as u32)),
            None => outside.push(i as u32),
        }
    }
    order.par_sort_unstable();
    let mut col_start = vec![0u32; nx * ny + 1];
    for &(key, _) in &order {
        col_start[(key >> 32) as usize + 1] += 1;
    }
    for c in 0..nx * ny {
        col_start[c + 1] += col_start[c];
    }
    let layers: Vec<u32> = order.iter().map(|&(key, _)| key as u32).collect();
    let block_count = |c: usize, l: u32| -> usize {
        let (cx, cy) = ((c % nx) as i64, (c / nx) as i64);
        let mut count = 0;
        for dy in -1..=1i64 {
            for dx in -1..=1i64 {
                let (x, y) = (cx + dx, cy + dy);
                if x < 0 || y < 0 || x >= nx as i64 || y >= ny as i64 {
                    continue;
                }
                let col = y as usize * nx + x as usize;
                let slice = &layers[col_start[col] as usize..col_start[col + 1] as usize];
                let a = slice.partition_point(|&v| v < l.saturating_sub(1));
                let b = slice.partition_point(|&v| v <= l.saturating_add(1));
                count += b - a;
            }
        }
        count
    };
    let sparse: Vec<u32> = order
        .par_chunks(4096)
        .flat_map_iter(|chunk| {
            let mut out = Vec::new();
            let mut start = 0;
            while start < chunk.len() {
                let key = chunk[start].0;
                let mut end = start + 1;
                while end < chunk.len() && chunk[end].0 == key {
                    end += 1;
                }
                if block_count((key >> 32) as usize, key as u32) < k + 1 {
                    out.extend(chunk[start..end].iter().map(|&(_, i)| i));
                }
                start = end;
            }
            out
        })
        .collect();
    outside.extend(sparse);
    outside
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
