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

impl EgoSpec {
    /// Local cell offsets (forward, left) for every output cell, in output order.
    fn offsets(&self) -> Vec<[f64; 2]> {
        let step = 2.0 * self.half_extent_m / self.n as f64;
        let at = |k: usize| -self.half_extent_m + (k as f64 + 0.5) * step;
        (0..self.n * self.n).map(|i| [at(i / self.n), at(i % self.n)]).collect()
    }
}

impl NavMap {
    /// Fill `out` (`spec.n²` values) with the egocentric grid at nav `position`, facing `heading`.
    pub fn egocentric_into(&self, position: [f64; 2], heading: f64, spec: &EgoSpec, out: &mut [u8]) {
        let offsets = spec.offsets();
        self.egocentric_with(&offsets, position, heading, out);
    }

    fn egocentric_with(&self, offsets: &[[f64; 2]], position: [f64; 2], heading: f64, out: &mut [u8]) {
        let (sin, cos) = heading.sin_cos();
        let s = &self.spec;
        let inv = 1.0 / s.cell;
        let (gx, gy) = ((position[0] - s.origin[0]) * inv, (position[1] - s.origin[1]) * inv);
        for (o, off) in out.iter_mut().zip(offsets) {
            let fx = gx + (cos * off[0] - sin * off[1]) * inv;
            let fy = gy + (sin * off[0] + cos * off[1]) * inv;
            *o = if fx >= 0.0 && fy >= 0.0 && (fx as usize) < s.width && (fy as usize) < s.height {
                self.walkable[fy as usize * s.width + fx as usize]
            } else {
                0
            };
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
        let offsets = spec.offsets();
        let per = spec.n * spec.n;
        out.par_chunks_mut(per * 64).zip(queries.par_chunks(64)).for_each(|(block, qs)| {
            for (o, q) in block.chunks_mut(per).zip(qs) {
                self.egocentric_with(&offsets, [q[0], q[1]], q[2], o);
            }
        });
    }
}
