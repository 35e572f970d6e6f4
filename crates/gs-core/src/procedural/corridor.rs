//! Seeded corridors: a random walk of 3-5 axis-aligned legs (2-4 m each, turning ±90° at every joint, never
//! crossing itself), 1.1-1.6 m wide, floored, walled 2.2 m high along the whole boundary of the free region, with
//! 0-2 low boxes against the walls that narrow the way (never below 0.8 m of free width). For the locomotion
//! policy's training and evaluation rooms: long routes with corners and narrowings, unlike the furnished rooms.
//!
//! The free region is rasterised on a 0.1 m grid; each blocked cell 4-adjacent to a free one gets a wall face
//! (0.1 m wide) toward it. Metres, z up, floor at z = 0.

use glam::DVec3;

use super::{Box3, Builder, rect};
use crate::GaussianCloud;

/// What [`corridor`] built.
#[derive(Clone, Debug, PartialEq)]
pub struct CorridorTruth {
    /// The centreline, from its first end to its last.
    pub centreline: Vec<[f64; 2]>,
    pub width: f64,
    /// The boxes against the walls.
    pub boxes: Vec<Box3>,
}

impl CorridorTruth {
    /// The truth as JSON (what `aha scene corridor --truth` writes): centreline, width and boxes (min, max).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({"centreline": self.centreline, "width": self.width,
            "boxes": self.boxes.iter().map(|b| [b.min, b.max]).collect::<Vec<_>>()})
    }

    /// One line for people.
    pub fn summary(&self) -> String {
        format!("a corridor of {} legs, {:.2} m wide", self.centreline.len().saturating_sub(1), self.width)
    }
}

const CELL: f64 = 0.1;
const WALL_H: f64 = 2.2;

/// The leg rectangle `[x0, x1, y0, y1]` of the centreline segment `a → b` at width `w`.
fn leg_rect(a: [f64; 2], b: [f64; 2], w: f64) -> [f64; 4] {
    let h = w / 2.0;
    [a[0].min(b[0]) - h, a[0].max(b[0]) + h, a[1].min(b[1]) - h, a[1].max(b[1]) + h]
}

fn overlaps(p: [f64; 4], q: [f64; 4]) -> bool {
    p[0] < q[1] && q[0] < p[1] && p[2] < q[3] && q[2] < p[3]
}

/// A corridor (see the module notes).
pub fn corridor(seed: u64) -> (GaussianCloud, CorridorTruth) {
    let mut b = Builder::new(seed ^ 0xC044_1D0E);
    let width = 1.1 + 0.5 * b.rng.unit();
    let legs = 3 + b.rng.below(3);
    let mut line = vec![[0.0, 0.0]];
    let mut dir = b.rng.below(4);
    let mut rects: Vec<[f64; 4]> = Vec::new();
    let mut tries = 0;
    while line.len() <= legs && tries < 200 {
        tries += 1;
        let len = 2.0 + 2.0 * b.rng.unit();
        let d = [[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]][dir];
        let Some(&a) = line.last() else { break };
        let e = [a[0] + d[0] * len, a[1] + d[1] * len];
        let r = leg_rect(a, e, width);
        // Legs other than the previous one must keep clear (a wall's thickness) of the new leg.
        let grown = [r[0] - 0.3, r[1] + 0.3, r[2] - 0.3, r[3] + 0.3];
        if rects.len() > 1 && rects[..rects.len() - 1].iter().any(|q| overlaps(grown, *q)) {
            dir = (dir + if b.rng.unit() < 0.5 { 1 } else { 3 }) % 4;
            continue;
        }
        rects.push(r);
        line.push(e);
        dir = (dir + if b.rng.unit() < 0.5 { 1 } else { 3 }) % 4;
    }
    // Rasterise the free region with a wall ring around it.
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for r in &rects {
        lo = [lo[0].min(r[0]), lo[1].min(r[2])];
        hi = [hi[0].max(r[1]), hi[1].max(r[3])];
    }
    let origin = [lo[0] - 2.0 * CELL, lo[1] - 2.0 * CELL];
    let (nx, ny) = (((hi[0] - lo[0]) / CELL).ceil() as usize + 4, ((hi[1] - lo[1]) / CELL).ceil() as usize + 4);
    let centre = |i: usize, j: usize| [origin[0] + (i as f64 + 0.5) * CELL, origin[1] + (j as f64 + 0.5) * CELL];
    let free: Vec<bool> = (0..nx * ny)
        .map(|k| {
            let c = centre(k % nx, k / nx);
            rects.iter().any(|r| c[0] > r[0] && c[0] < r[1] && c[1] > r[2] && c[1] < r[3])
        })
        .collect();
    let floor_rgb = [0.5, 0.47, 0.42];
    let wall_rgb = [0.8, 0.8, 0.76];
    for j in 0..ny {
        for i in 0..nx {
            let k = j * nx + i;
            let (x, y) = (origin[0] + i as f64 * CELL, origin[1] + j as f64 * CELL);
            if free[k] {
                b.surface(rect(DVec3::new(x, y, 0.0), DVec3::X, DVec3::Y, CELL, CELL), 0.05, floor_rgb);
                continue;
            }
            // A wall face toward each free 4-neighbour.
            let at = |di: isize, dj: isize| {
                let (a, c) = (i as isize + di, j as isize + dj);
                a >= 0 && c >= 0 && (a as usize) < nx && (c as usize) < ny && free[c as usize * nx + a as usize]
            };
            if at(1, 0) {
                b.surface(rect(DVec3::new(x + CELL, y, 0.0), DVec3::Y, DVec3::Z, CELL, WALL_H), 0.07, wall_rgb);
            }
            if at(-1, 0) {
                b.surface(rect(DVec3::new(x, y, 0.0), DVec3::Y, DVec3::Z, CELL, WALL_H), 0.07, wall_rgb);
            }
            if at(0, 1) {
                b.surface(rect(DVec3::new(x, y + CELL, 0.0), DVec3::X, DVec3::Z, CELL, WALL_H), 0.07, wall_rgb);
            }
            if at(0, -1) {
                b.surface(rect(DVec3::new(x, y, 0.0), DVec3::X, DVec3::Z, CELL, WALL_H), 0.07, wall_rgb);
            }
        }
    }
    // Boxes against a wall, in the middle stretch of a leg, leaving at least 0.8 m free.
    let mut boxes = Vec::new();
    let count = b.rng.below(3);
    for _ in 0..count {
        let leg = b.rng.below(line.len() - 1);
        let (a, e) = (line[leg], line[leg + 1]);
        let t = 0.3 + 0.4 * b.rng.unit();
        let p = [a[0] + (e[0] - a[0]) * t, a[1] + (e[1] - a[1]) * t];
        let depth = (0.2 + 0.3 * b.rng.unit()).min(width - 0.8);
        let side = if b.rng.unit() < 0.5 { 1.0 } else { -1.0 };
        let along_x = (e[1] - a[1]).abs() < 1e-9;
        let h = width / 2.0;
        let (len, z) = (0.4 + 0.4 * b.rng.unit(), 0.4 + 0.5 * b.rng.unit());
        let bx = if along_x {
            let y0 = if side > 0.0 { p[1] + h - depth } else { p[1] - h };
            Box3 { min: [p[0] - len / 2.0, y0, 0.0], max: [p[0] + len / 2.0, y0 + depth, z] }
        } else {
            let x0 = if side > 0.0 { p[0] + h - depth } else { p[0] - h };
            Box3 { min: [x0, p[1] - len / 2.0, 0.0], max: [x0 + depth, p[1] + len / 2.0, z] }
        };
        b.solid(bx, 0.04, [0.45, 0.32, 0.22]);
        boxes.push(bx);
    }
    (b.cloud, CorridorTruth { centreline: line, width, boxes })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn corridors_are_seeded_and_do_not_cross_themselves() {
        for seed in 0..20 {
            let (c, t) = corridor(seed);
            let (c2, _) = corridor(seed);
            assert_eq!(c.positions, c2.positions);
            assert!(t.centreline.len() >= 3, "seed {seed}: {} legs", t.centreline.len() - 1);
            let rects: Vec<[f64; 4]> = t.centreline.windows(2).map(|w| leg_rect(w[0], w[1], t.width)).collect();
            for i in 0..rects.len() {
                for j in i + 2..rects.len() {
                    assert!(!overlaps(rects[i], rects[j]), "seed {seed}: legs {i} and {j} overlap");
                }
            }
            assert!(t.width >= 1.1 && t.width <= 1.6);
        }
    }
}
