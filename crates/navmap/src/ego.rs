//! The egocentric walkability grid of DIMOS (Zhao et al. 2023, `zkf1997/DIMOS`): an `N x N` grid of cells over
//! `±half_extent` metres around the agent, in its heading frame, each 1 where the map is walkable at the cell's
//! centre (nearest map cell; 0 off the map).
//!
//! Layout: row `r` runs along the heading (from `-half_extent` behind to `+half_extent` ahead), column `c` across it
//! (from `-half_extent` on the right to `+half_extent` on the left), so `out[r * N + c]` is at local
//! `(forward, left) = (-E + (r + ½)·2E/N, -E + (c + ½)·2E/N)`. The heading is the angle of the forward direction
//! from nav +x toward +y (radians).

use rayon::prelude::*;

use crate::NavMap;

/// Size of the egocentric grid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EgoSpec {
    pub n: usize,
    pub half_extent_m: f64,
}

impl Default for EgoSpec {
    fn default() -> Self {
        EgoSpec { n: 16, half_extent_m: 0.8 }
    }
}

impl NavMap {
    /// Fill `out` (`spec.n²` values) with the egocentric grid at nav `position`, facing `heading`.
    pub fn egocentric_into(&self, position: [f64; 2], heading: f64, spec: &EgoSpec, out: &mut [u8]) {
        let s = &self.spec;
        let inv = 1.0 / s.cell;
        let step = 2.0 * spec.half_extent_m / spec.n as f64 * inv;
        let (sin, cos) = heading.sin_cos();
        // Grid-unit steps along a row (forward) and a column (left), and the first sample's position.
        let (fwd, left) = ([cos * step, sin * step], [-sin * step, cos * step]);
        let first = -spec.half_extent_m * inv + 0.5 * step;
        let x0 = (position[0] - s.origin[0]) * inv + first * (cos - sin);
        let y0 = (position[1] - s.origin[1]) * inv + first * (sin + cos);
        let (w, h) = (s.width as f64, s.height as f64);
        let n = spec.n;
        let last = (n - 1) as f64;
        let corners = [(0.0, 0.0), (last, 0.0), (0.0, last), (last, last)];
        let inside = corners.iter().all(|&(r, c)| {
            let (x, y) = (x0 + r * fwd[0] + c * left[0], y0 + r * fwd[1] + c * left[1]);
            // A margin of 1e-3 cells absorbs the fixed-point rounding below.
            x >= 1e-3 && y >= 1e-3 && x < w - 1e-3 && y < h - 1e-3
        });
        if inside {
            // Every sample is on the map (the square is convex), so no per-sample bounds test; positions are
            // stepped in 16.16 fixed point (the grid is at most 8192 cells a side).
            let walkable = &self.walkable;
            let width = s.width;
            let fixed = |v: f64| (v * 65536.0).round() as i64;
            let (lx, ly) = (fixed(left[0]), fixed(left[1]));
            for (r, row) in out.chunks_mut(n).enumerate().take(n) {
                let mut fx = fixed(x0 + r as f64 * fwd[0]);
                let mut fy = fixed(y0 + r as f64 * fwd[1]);
                for o in row.iter_mut() {
                    *o = walkable[(fy >> 16) as usize * width + (fx >> 16) as usize];
                    fx += lx;
                    fy += ly;
                }
            }
            return;
        }
        for (r, row) in out.chunks_mut(n).enumerate().take(n) {
            let mut fx = x0 + r as f64 * fwd[0];
            let mut fy = y0 + r as f64 * fwd[1];
            for o in row.iter_mut() {
                *o = if fx >= 0.0 && fy >= 0.0 && fx < w && fy < h { self.walkable[fy as usize * s.width + fx as usize] } else { 0 };
                fx += left[0];
                fy += left[1];
            }
        }
    }

    /// The egocentric grid at nav `position`, facing `heading`.
    pub fn egocentric(&self, position: [f64; 2], heading: f64, spec: &EgoSpec) -> Vec<u8> {
        let mut out = vec![0u8; spec.n * spec.n];
        self.egocentric_into(position, heading, spec, &mut out);
        out
    }

    /// Egocentric grids for many agents `(x, y, heading)` at once, in parallel; `out` holds `queries.len() · n²`
    /// values, query by query.
    pub fn egocentric_batch(&self, queries: &[[f64; 3]], spec: &EgoSpec, out: &mut [u8]) {
        let per = spec.n * spec.n;
        out.par_chunks_mut(per * 256).zip(queries.par_chunks(256)).for_each(|(block, qs)| {
            for (o, q) in block.chunks_mut(per).zip(qs) {
                self.egocentric_into([q[0], q[1]], q[2], spec, o);
            }
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{GridSpec, NavParams, NavReport};
    use gs_core::Similarity;
    use gs_core::linalg::SplitMix64;

    fn random_map(w: usize, h: usize) -> NavMap {
        let mut rng = SplitMix64::new(9);
        let walkable: Vec<u8> = (0..w * h).map(|_| (rng.unit() < 0.6) as u8).collect();
        NavMap {
            scene_to_nav: Similarity::IDENTITY,
            spec: GridSpec { origin: [-1.0, 2.0], cell: 0.05, width: w, height: h },
            floor: vec![1; w * h],
            blocked: vec![0; w * h],
            components: vec![0; w * h],
            clearance: vec![1.0; w * h],
            body_distance: vec![1.0; w * h],
            walkable,
            floaters_xy: Vec::new(),
            params: NavParams::default(),
            report: NavReport::default(),
            sdf: None,
            seats: Vec::new(),
            surfaces: Vec::new(),
        }
    }

    #[test]
    fn matches_direct_sampling() {
        let map = random_map(60, 45);
        let spec = EgoSpec::default();
        let mut rng = SplitMix64::new(4);
        let (mut total, mut differ) = (0, 0);
        for _ in 0..400 {
            // Positions on and off the map, any heading.
            let p = [-1.5 + 4.0 * rng.unit(), 1.5 + 3.2 * rng.unit()];
            let heading = 7.0 * rng.unit() - 3.5;
            let got = map.egocentric(p, heading, &spec);
            let step = 2.0 * spec.half_extent_m / spec.n as f64;
            for r in 0..spec.n {
                for c in 0..spec.n {
                    let (f, l) = (-spec.half_extent_m + (r as f64 + 0.5) * step, -spec.half_extent_m + (c as f64 + 0.5) * step);
                    let x = p[0] + heading.cos() * f - heading.sin() * l;
                    let y = p[1] + heading.sin() * f + heading.cos() * l;
                    let want = map.spec.cell_of(x, y).map_or(0, |(ix, iy)| map.walkable[iy * 60 + ix]);
                    total += 1;
                    differ += (want != got[r * spec.n + c]) as usize;
                }
            }
        }
        // Only samples within rounding of a cell edge may differ.
        assert!(differ * 1000 < total, "{differ} of {total}");
    }
}
