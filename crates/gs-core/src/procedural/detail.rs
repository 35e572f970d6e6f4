//! Building a recorded procedural scene again, finer and textured, without changing its layout.
//!
//! A `Builder` with its log switched on records every surface it tiles (`Call::Surface`: the rectangle,
//! spacing, colour and [`Material`]) and every loose Gaussian (`Call::Point`). `Detail::rebuild` tiles the same
//! rectangles at `spacing × detail.spacing` with a second seeded generator, so the layout (drawn from the first
//! generator, whose draws depend on the coarse tiling) and its ground truth stay those of the plain scene.
//!
//! Colours are baked, as in a capture with SH degree 0: a face's colour is its material's texture at the
//! Gaussian's position times a fixed shade for the way the face points (tops 1.0, faces toward ±x 0.86, toward
//! ±y 0.78, undersides 0.6), so boxes read as solids under any camera. Textures, all functions of position:
//! - [`Material::Floor`]: oak boards 0.16 m wide and 1.2 m long, each row shifted by 0.37 of a board, a tone per
//!   board (0.8-1.08), a grain along the board and dark 6 mm seams;
//! - [`Material::Wall`]: plaster with low-frequency mottling (±3 %) and a 0.1 m skirting board (0.55 of the wall's
//!   colour) at the bottom;
//! - [`Material::Plain`] (furniture): a fine per-Gaussian weave (±6 %) and a slow grain (±5 %).

use glam::{DQuat, DVec3};

use super::{Builder, Rect};
use crate::GaussianCloud;

/// What a surface is made of (how a detailed rebuild textures it).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Material {
    Plain,
    Floor,
    Wall,
}

/// One recorded building step.
#[derive(Clone, Copy)]
pub(crate) enum Call {
    Surface { rect: Rect, spacing: f64, rgb: [f64; 3], material: Material },
    Point { p: DVec3, sigma: [f64; 3], opacity: f64, rgb: [f64; 3] },
}

/// How much finer a detailed rebuild is.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Detail {
    /// Every surface's spacing is multiplied by this (0.3: about 11x the Gaussians).
    pub spacing: f64,
}

impl Default for Detail {
    /// About 0.5-0.9 M Gaussians for a furnished room.
    fn default() -> Self {
        Detail { spacing: 0.3 }
    }
}

/// A hash of integers to `[0, 1)`.
fn hash01(a: i64, b: i64, salt: u64) -> f64 {
    let mut h = (a as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ (b as u64).wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ salt;
    h ^= h >> 31;
    h = h.wrapping_mul(0xBF58_476D_1CE4_E5B9);
    h ^= h >> 29;
    (h >> 11) as f64 / (1u64 << 53) as f64
}

/// Smooth value noise on a unit lattice, in `[0, 1)`.
fn value_noise(x: f64, y: f64, salt: u64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let s = |t: f64| t * t * (3.0 - 2.0 * t);
    let (sx, sy) = (s(fx), s(fy));
    let (i, j) = (x0 as i64, y0 as i64);
    let a = hash01(i, j, salt) * (1.0 - sx) + hash01(i + 1, j, salt) * sx;
    let b = hash01(i, j + 1, salt) * (1.0 - sx) + hash01(i + 1, j + 1, salt) * sx;
    a * (1.0 - sy) + b * sy
}

/// The baked shade of a face with unit normal `n`.
fn shade(n: DVec3) -> f64 {
    if n.z > 0.5 {
        1.0
    } else if n.z < -0.5 {
        0.6
    } else if n.x.abs() > n.y.abs() {
        0.86
    } else {
        0.78
    }
}

/// The colour factor of `material` at world point `p` (`jitter` a per-Gaussian uniform draw).
fn texture(material: Material, p: DVec3, jitter: f64) -> [f64; 3] {
    match material {
        Material::Floor => {
            let (board_w, board_l) = (0.16, 1.2);
            let row = (p.y / board_w).floor();
            let shifted = p.x / board_l + 0.37 * row;
            let col = shifted.floor();
            let tone = 0.8 + 0.28 * hash01(row as i64, col as i64, 11);
            let phase = std::f64::consts::TAU * hash01(row as i64, col as i64, 12);
            let grain = 1.0 + 0.05 * (p.x * 90.0 + phase + 3.0 * value_noise(p.x * 4.0, p.y * 30.0, 13)).sin();
            let (u, v) = (shifted - col, p.y / board_w - row);
            let seam = u * board_l < 0.006 || v * board_w < 0.006;
            let f = tone * grain * if seam { 0.45 } else { 1.0 } * (0.97 + 0.06 * jitter);
            [f, f * 0.98, f * 0.95]
        }
        Material::Wall => {
            let mottle = 0.97 + 0.06 * value_noise(p.x * 3.0 + p.y * 3.0, p.z * 3.0, 21);
            let f = if p.z < 0.1 { 0.55 } else { mottle } * (0.985 + 0.03 * jitter);
            [f; 3]
        }
        Material::Plain => {
            let f = (0.94 + 0.12 * jitter) * (0.95 + 0.1 * value_noise(p.x * 8.0 + p.z * 5.0, p.y * 8.0 - p.z * 5.0, 31));
            [f; 3]
        }
    }
}

impl Detail {
    /// Tile `calls` again at this detail with the generator seeded by `seed` (see the module notes).
    pub(crate) fn rebuild(&self, calls: &[Call], seed: u64) -> GaussianCloud {
        let mut b = Builder::new(seed ^ 0xDE_7A_11_ED);
        for call in calls {
            match *call {
                Call::Surface { rect, spacing, rgb, material } => {
                    let Rect { origin, u, v, lu, lv } = rect;
                    let spacing = spacing * self.spacing;
                    let n = u.cross(v).normalize();
                    let rot = DQuat::from_mat3(&glam::DMat3::from_cols(u, v, n));
                    let face = shade(n);
                    let (nu, nv) = ((lu / spacing).ceil().max(1.0) as usize, (lv / spacing).ceil().max(1.0) as usize);
                    for i in 0..nu {
                        for j in 0..nv {
                            let a = ((i as f64 + b.rng.unit()) / nu as f64) * lu;
                            let c = ((j as f64 + b.rng.unit()) / nv as f64) * lv;
                            let p = origin + u * a + v * c;
                            let t = texture(material, p, b.rng.unit());
                            let rgb = [rgb[0] * t[0] * face, rgb[1] * t[1] * face, rgb[2] * t[2] * face].map(|x| x.clamp(0.0, 1.0));
                            b.push(p, rot, [0.6 * spacing, 0.6 * spacing, 0.004], 0.95, rgb);
                        }
                    }
                }
                Call::Point { p, sigma, opacity, rgb } => b.push(p, DQuat::IDENTITY, sigma, opacity, rgb),
            }
        }
        b.cloud
    }
}
