//! Routes: A* on the walkable cells, then shortening to a polyline that stays on walkable cells.
//!
//! Moves are 8-connected; a diagonal move needs both orthogonal neighbours walkable (no corner cutting). Step costs
//! are octile (100 straight, 141 diagonal) times `1 + w · max(0, 1 - c/c₀)`, with `c` the destination's clearance
//! above τ and `c₀` the comfort margin, so routes keep away from obstacles where they can. The octile heuristic
//! stays admissible because the penalty only adds cost. Reachability is checked first on the precomputed
//! components, so an unreachable goal is refused without searching the whole region.
//!
//! Shortening walks the A* cells and keeps a waypoint only where the straight segment from the last waypoint would
//! leave the walkable cells (every cell the segment passes through is tested, Amanatides-Woo traversal), so the
//! polyline keeps the clearance the walkable mask guarantees.

use pathfinding::prelude::astar;

use crate::{NavError, NavMap};

/// Route-planning options.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RouteOptions {
    /// Weight `w` of the clearance penalty (0 = plain shortest path).
    pub clearance_weight: f64,
    /// Comfort margin `c₀` beyond τ, metres.
    pub comfort_m: f64,
}

impl Default for RouteOptions {
    fn default() -> Self {
        RouteOptions { clearance_weight: 1.0, comfort_m: 0.25 }
    }
}

/// A planned route in nav metres.
#[derive(Clone, Debug, PartialEq)]
pub struct Route {
    /// From the start point to the goal point, inclusive.
    pub waypoints: Vec<[f64; 2]>,
    pub length_m: f64,
    /// The A* cells (row-major indices), before shortening.
    pub cells: Vec<u32>,
    /// The smallest clearance along the polyline, sampled every quarter cell (metres).
    pub min_clearance_m: f64,
}

impl Route {
    /// `{"waypoints": [[x, y], ...], "length_m": L, "min_clearance_m": c}`.
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({
            "waypoints": self.waypoints.iter().map(|w| [w[0], w[1]]).collect::<Vec<_>>(),
            "length_m": self.length_m,
            "min_clearance_m": self.min_clearance_m,
        })
    }
}

impl NavMap {
    /// Check that `(x, y)` is a walkable point; the error names `which` and the nearest walkable point.
    fn endpoint_cell(&self, which: &'static str, x: f64, y: f64) -> Result<usize, NavError> {
        if !(x.is_finite() && y.is_finite()) {
            return Err(NavError::Parameter(format!("{which} ({x}, {y}) is not a finite point")));
        }
        let s = &self.spec;
        let Some((ix, iy)) = s.cell_of(x, y) else {
            let (lo, hi) = s.bounds();
            return Err(NavError::OutsideMap { which, x, y, xmin: lo[0], xmax: hi[0], ymin: lo[1], ymax: hi[1] });
        };
        let i = iy * s.width + ix;
        if self.walkable[i] != 0 {
            return Ok(i);
        }
        let why = self.why_not_walkable(i);
        match self.nearest_walkable(x, y) {
            Some([nx, ny]) => Err(NavError::NotWalkable { which, x, y, why, nx, ny }),
            None => Err(NavError::NothingWalkable { which, x, y, why }),
        }
    }

    /// Whether every cell the segment `a → b` passes through is walkable.
    pub fn segment_walkable(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        let s = &self.spec;
        let to_grid = |p: [f64; 2]| [(p[0] - s.origin[0]) / s.cell, (p[1] - s.origin[1]) / s.cell];
        let (ga, gb) = (to_grid(a), to_grid(b));
        let mut cx = ga[0].floor() as i64;
        let mut cy = ga[1].floor() as i64;
        let (ex, ey) = (gb[0].floor() as i64, gb[1].floor() as i64);
        let (dx, dy) = (gb[0] - ga[0], gb[1] - ga[1]);
        let step_x: i64 = if dx > 0.0 { 1 } else { -1 };
        let step_y: i64 = if dy > 0.0 { 1 } else { -1 };
        let t_delta_x = if dx != 0.0 { 1.0 / dx.abs() } else { f64::INFINITY };
        let t_delta_y = if dy != 0.0 { 1.0 / dy.abs() } else { f64::INFINITY };
        let frac = |v: f64, step: i64| if step > 0 { v.floor() + 1.0 - v } else { v - v.floor() };
        let mut t_max_x = if dx != 0.0 { frac(ga[0], step_x) * t_delta_x } else { f64::INFINITY };
        let mut t_max_y = if dy != 0.0 { frac(ga[1], step_y) * t_delta_y } else { f64::INFINITY };
        let walk = |x: i64, y: i64| {
            x >= 0 && y >= 0 && (x as usize) < s.width && (y as usize) < s.height && self.walkable[y as usize * s.width + x as usize] != 0
        };
        let limit = (s.width + s.height) * 2 + 4;
        for _ in 0..limit {
            if !walk(cx, cy) {
                return false;
            }
            if cx == ex && cy == ey {
                return true;
            }
            if (t_max_x - t_max_y).abs() < 1e-12 {
                // Through a corner exactly: both side cells must be walkable too.
                if !walk(cx + step_x, cy) || !walk(cx, cy + step_y) {
                    return false;
                }
                cx += step_x;
                cy += step_y;
                t_max_x += t_delta_x;
                t_max_y += t_delta_y;
            } else if t_max_x < t_max_y {
                cx += step_x;
                t_max_x += t_delta_x;
            } else {
                cy += step_y;
                t_max_y += t_delta_y;
            }
            if t_max_x.min(t_max_y) > 1.0 + 1e-9 && !(cx == ex && cy == ey) {
                // Numerical guard: the segment ended; test the last cell reached.
                return walk(cx, cy) && walk(ex, ey);
            }
        }
        false
    }

    /// Plan a route from `from` to `to` (nav metres).
    pub fn route(&self, from: [f64; 2], to: [f64; 2], opts: &RouteOptions) -> Result<Route, NavError> {
        let start = self.endpoint_cell("start", from[0], from[1])?;
        let goal = self.endpoint_cell("goal", to[0], to[1])?;
        if self.components[start] != self.components[goal] {
            return Err(NavError::Unreachable { sx: from[0], sy: from[1], gx: to[0], gy: to[1] });
        }
        let s = &self.spec;
        let (w, h) = (s.width, s.height);
        let tau = self.params.radius_m;
        let comfort = opts.comfort_m.max(1e-9);
        let weight = opts.clearance_weight.max(0.0);
        // Per-cell cost factor, in 1/1000 (integer costs keep A* exact and deterministic).
        let factor: Vec<u32> = self
            .clearance
            .iter()
            .map(|&c| {
                let above = (c as f64 - tau).max(0.0);
                (1000.0 * (1.0 + weight * (1.0 - above / comfort).max(0.0))).round() as u32
            })
            .collect();
        let walk =
            |x: i64, y: i64| x >= 0 && y >= 0 && (x as usize) < w && (y as usize) < h && self.walkable[y as usize * w + x as usize] != 0;
        let (gx, gy) = ((goal % w) as i64, (goal / w) as i64);
        let result = astar(
            &(start as u32),
            |&i| {
                let (x, y) = ((i as usize % w) as i64, (i as usize / w) as i64);
                let mut next: Vec<(u32, u64)> = Vec::with_capacity(8);
                for (dx, dy) in [(1i64, 0i64), (-1, 0), (0, 1), (0, -1), (1, 1), (1, -1), (-1, 1), (-1, -1)] {
                    let (nx, ny) = (x + dx, y + dy);
                    if !walk(nx, ny) {
                        continue;
                    }
                    let diagonal = dx != 0 && dy != 0;
                    if diagonal && !(walk(x + dx, y) && walk(x, y + dy)) {
                        continue;
                    }
                    let j = ny as usize * w + nx as usize;
                    let base: u64 = if diagonal { 141 } else { 100 };
                    next.push((j as u32, base * factor[j] as u64));
                }
                next
            },
            |&i| {
                let (x, y) = ((i as usize % w) as i64, (i as usize / w) as i64);
                let (ax, ay) = ((x - gx).unsigned_abs(), (y - gy).unsigned_abs());
                let (lo, hi) = (ax.min(ay), ax.max(ay));
                (100 * (hi - lo) + 141 * lo) * 1000
            },
            |&i| i as usize == goal,
        );
        let Some((cells, _)) = result else {
            return Err(NavError::Unreachable { sx: from[0], sy: from[1], gx: to[0], gy: to[1] });
        };
        let centres: Vec<[f64; 2]> = cells.iter().map(|&i| s.centre(i as usize % w, i as usize / w)).collect();
        let mut waypoints = vec![from];
        let mut last = from;
        let mut k = 1;
        while k < centres.len() {
            // Extend the straight run as far as it stays walkable.
            let target = if k + 1 == centres.len() { to } else { centres[k + 1] };
            if self.segment_walkable(last, target) {
                k += 1;
                continue;
            }
            last = centres[k];
            waypoints.push(last);
            k += 1;
        }
        if waypoints.last() != Some(&to) {
            if !self.segment_walkable(last, to) {
                // Never skip the final approach: go through the goal cell's centre first.
                waypoints.push(centres[centres.len() - 1]);
            }
            waypoints.push(to);
        }
        let length_m: f64 = waypoints.windows(2).map(|p| ((p[1][0] - p[0][0]).powi(2) + (p[1][1] - p[0][1]).powi(2)).sqrt()).sum();
        let mut min_clearance = f64::INFINITY;
        for p in waypoints.windows(2) {
            let len = ((p[1][0] - p[0][0]).powi(2) + (p[1][1] - p[0][1]).powi(2)).sqrt();
            let n = ((len / (0.25 * s.cell)).ceil() as usize).max(1);
            for t in 0..=n {
                let f = t as f64 / n as f64;
                let (x, y) = (p[0][0] + f * (p[1][0] - p[0][0]), p[0][1] + f * (p[1][1] - p[0][1]));
                min_clearance = min_clearance.min(self.sdf(x, y).0);
            }
        }
        Ok(Route { waypoints, length_m, cells, min_clearance_m: min_clearance })
    }
}
