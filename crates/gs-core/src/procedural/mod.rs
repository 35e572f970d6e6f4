//! Procedural scenes with known geometry — the one place they are built, for tests, benchmarks, the demo and
//! trying the tool without a capture. Every generator is seeded and returns its ground truth beside the Gaussians.
//!
//! - [`room`]: a walled room with a door, a table, a chair and floaters ([`RoomTruth`]);
//! - [`field`]: a large floor with scattered boxes and pillars (benchmarks);
//! - [`checker_floor`]: a flat textured floor (the demo);
//! - [`chair_on_floor`]: one chair with a known seat on a floor ([`ChairTruth`]), for contact tests;
//! - [`furnished::furnished_room`]: seeded random furnished rooms (door, tables with chairs, a sofa, stools) with
//!   every seat's point, height and facing and every table top ([`furnished::FurnishedTruth`]), for seat finding and
//!   motion in a scene; [`furnished::furnished_room_detailed`]: the same layout built finer and textured
//!   ([`detail`]);
//! - [`corridor::corridor`]: seeded corridors with corners and narrowings ([`corridor::CorridorTruth`]), for the
//!   locomotion policy;
//! - [`default_room::default_room`]: the furnished default room of the demo, a detailed layout with two real captures
//!   (a houseplant, a box of tarot cards; CC-BY-4.0) placed in it.
//!
//! Surfaces are tiled with flat Gaussians (in-plane σ about 0.6 of the spacing, normal σ 5 mm) jittered by a seeded
//! generator, in metres, z up, floor at z = 0; every Gaussian is opaque (opacity 0.9) unless it is a floater.

pub mod corridor;
pub mod default_room;
pub mod detail;
pub mod furnished;

pub use corridor::{CorridorTruth, corridor};
pub use default_room::{DefaultRoomError, ObjectTruth, default_room};
pub use detail::{Detail, Material};
pub use furnished::{FurnishedTruth, SeatKind, SeatTruth, SurfaceTruth, furnished_room, furnished_room_detailed};

use glam::{DQuat, DVec3};

use crate::GaussianCloud;
use crate::linalg::SplitMix64;

/// An axis-aligned box on the floor, metres: `min`/`max` corners.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Box3 {
    pub min: [f64; 3],
    pub max: [f64; 3],
}

impl Box3 {
    /// Distance in the floor plane from `(x, y)` to the box's footprint (0 inside).
    pub fn footprint_distance(&self, x: f64, y: f64) -> f64 {
        let dx = (self.min[0] - x).max(x - self.max[0]).max(0.0);
        let dy = (self.min[1] - y).max(y - self.max[1]).max(0.0);
        dx.hypot(dy)
    }
}

/// What the procedural room holds (metres, generator frame).
#[derive(Clone, Debug)]
pub struct RoomTruth {
    /// Interior `[xmin, xmax, ymin, ymax]`.
    pub interior: [f64; 4],
    /// The door gap in the wall at `y = ymin`: `[x0, x1]`.
    pub door: [f64; 2],
    pub table: Box3,
    pub chair: Box3,
    /// Indices of the floater Gaussians in the cloud.
    pub floaters: Vec<usize>,
}

impl RoomTruth {
    /// The truth as JSON (metres, z up): interior, door gap, table and chair boxes (`[min, max]`).
    pub fn to_json(&self) -> serde_json::Value {
        serde_json::json!({"interior": self.interior, "door": self.door, "table": [self.table.min, self.table.max],
            "chair": [self.chair.min, self.chair.max]})
    }
}

/// A rectangle `origin + u·[0, lu] + v·[0, lv]` with orthonormal `u`, `v`.
#[derive(Clone, Copy)]
pub(crate) struct Rect {
    origin: DVec3,
    u: DVec3,
    v: DVec3,
    lu: f64,
    lv: f64,
}

pub(crate) fn rect(origin: DVec3, u: DVec3, v: DVec3, lu: f64, lv: f64) -> Rect {
    Rect { origin, u, v, lu, lv }
}

pub(crate) struct Builder {
    pub(crate) cloud: GaussianCloud,
    pub(crate) rng: SplitMix64,
    /// When set, every surface and loose Gaussian is also recorded, so a scene can be built again finer
    /// ([`detail`]) without changing its layout.
    pub(crate) log: Option<Vec<detail::Call>>,
}

impl Builder {
    pub(crate) fn new(seed: u64) -> Self {
        Builder { cloud: GaussianCloud::with_capacity(0, 0), rng: SplitMix64::new(seed), log: None }
    }

    /// One loose Gaussian (a floater), recorded.
    pub(crate) fn point(&mut self, p: DVec3, sigma: [f64; 3], opacity: f64, rgb: [f64; 3]) {
        if let Some(log) = &mut self.log {
            log.push(detail::Call::Point { p, sigma, opacity, rgb });
        }
        self.push(p, DQuat::IDENTITY, sigma, opacity, rgb);
    }

    pub(crate) fn push(&mut self, p: DVec3, rot: DQuat, sigma: [f64; 3], opacity: f64, rgb: [f64; 3]) {
        let q = rot.normalize();
        let sh: Vec<f32> = rgb.iter().map(|c| ((c - 0.5) / crate::sh::C0) as f32).collect();
        self.cloud.push(
            p.as_vec3().to_array(),
            [q.w as f32, q.x as f32, q.y as f32, q.z as f32],
            sigma.map(|s| s.ln() as f32),
            crate::cloud::logit(opacity as f32, 1e-6),
            &sh,
        );
    }

    /// Tile the rectangle `origin + u·[0, lu] + v·[0, lv]` (u, v orthonormal) at `spacing`.
    pub(crate) fn surface(&mut self, rect: Rect, spacing: f64, rgb: [f64; 3]) {
        self.surface_of(rect, spacing, rgb, Material::Plain);
    }

    /// [`Builder::surface`], recorded with the material a finer rebuild textures it with.
    pub(crate) fn surface_of(&mut self, rect: Rect, spacing: f64, rgb: [f64; 3], material: Material) {
        if let Some(log) = &mut self.log {
            log.push(detail::Call::Surface { rect, spacing, rgb, material });
        }
        let Rect { origin, u, v, lu, lv } = rect;
        let n = u.cross(v).normalize();
        let rot = DQuat::from_mat3(&glam::DMat3::from_cols(u, v, n));
        let (nu, nv) = ((lu / spacing).ceil().max(1.0) as usize, (lv / spacing).ceil().max(1.0) as usize);
        for i in 0..nu {
            for j in 0..nv {
                let a = ((i as f64 + self.rng.unit()) / nu as f64) * lu;
                let b = ((j as f64 + self.rng.unit()) / nv as f64) * lv;
                let shade = 0.9 + 0.1 * self.rng.unit();
                self.push(origin + u * a + v * b, rot, [0.6 * spacing, 0.6 * spacing, 0.005], 0.9, rgb.map(|c| c * shade));
            }
        }
    }

    /// The five visible faces of a box (all but the bottom).
    pub(crate) fn solid(&mut self, b: Box3, spacing: f64, rgb: [f64; 3]) {
        let [x0, y0, z0] = b.min;
        let [x1, y1, z1] = b.max;
        let (dx, dy, dz) = (x1 - x0, y1 - y0, z1 - z0);
        self.surface(rect(DVec3::new(x0, y0, z1), DVec3::X, DVec3::Y, dx, dy), spacing, rgb);
        self.surface(rect(DVec3::new(x0, y0, z0), DVec3::X, DVec3::Z, dx, dz), spacing, rgb);
        self.surface(rect(DVec3::new(x0, y1, z0), DVec3::X, DVec3::Z, dx, dz), spacing, rgb);
        self.surface(rect(DVec3::new(x0, y0, z0), DVec3::Y, DVec3::Z, dy, dz), spacing, rgb);
        self.surface(rect(DVec3::new(x1, y0, z0), DVec3::Y, DVec3::Z, dy, dz), spacing, rgb);
    }

    /// A table-like piece: a slab top at `top_z` (5 cm thick) on four square legs.
    pub(crate) fn furniture(&mut self, footprint: [f64; 4], top_z: f64, spacing: f64, rgb: [f64; 3]) -> Box3 {
        let [x0, x1, y0, y1] = footprint;
        self.solid(Box3 { min: [x0, y0, top_z - 0.05], max: [x1, y1, top_z] }, spacing, rgb);
        let leg = 0.05;
        for (lx, ly) in [(x0, y0), (x1 - leg, y0), (x0, y1 - leg), (x1 - leg, y1 - leg)] {
            self.solid(Box3 { min: [lx, ly, 0.0], max: [lx + leg, ly + leg, top_z - 0.05] }, spacing * 0.5, rgb);
        }
        Box3 { min: [x0, y0, 0.0], max: [x1, y1, top_z] }
    }
}

/// A 6 x 5 m room: floor, four 2.5 m walls with a 1.2 m door gap in the south wall, a table (1.2 x 0.8 m, 0.75 m
/// high) in the middle, a chair (0.45 m seat, back to 0.9 m) near the north-east corner, and `floater_count`
/// low-opacity floaters (opacity 0.03) in mid-air plus 10 opaque isolated ones.
pub fn room(floater_count: usize, seed: u64) -> (GaussianCloud, RoomTruth) {
    let mut b = Builder::new(seed);
    let (xmin, xmax, ymin, ymax, wall_h) = (-3.0, 3.0, -2.5, 2.5, 2.5);
    let door = [-0.6, 0.6];
    let floor_rgb = [0.55, 0.45, 0.35];
    let wall_rgb = [0.85, 0.85, 0.8];
    b.surface(rect(DVec3::new(xmin, ymin, 0.0), DVec3::X, DVec3::Y, xmax - xmin, ymax - ymin), 0.05, floor_rgb);
    b.surface(rect(DVec3::new(xmin, ymax, 0.0), DVec3::X, DVec3::Z, xmax - xmin, wall_h), 0.06, wall_rgb);
    b.surface(rect(DVec3::new(xmin, ymin, 0.0), DVec3::Y, DVec3::Z, ymax - ymin, wall_h), 0.06, wall_rgb);
    b.surface(rect(DVec3::new(xmax, ymin, 0.0), DVec3::Y, DVec3::Z, ymax - ymin, wall_h), 0.06, wall_rgb);
    b.surface(rect(DVec3::new(xmin, ymin, 0.0), DVec3::X, DVec3::Z, door[0] - xmin, wall_h), 0.06, wall_rgb);
    b.surface(rect(DVec3::new(door[1], ymin, 0.0), DVec3::X, DVec3::Z, xmax - door[1], wall_h), 0.06, wall_rgb);
    // Lintel above the door.
    b.surface(rect(DVec3::new(door[0], ymin, 2.1), DVec3::X, DVec3::Z, door[1] - door[0], wall_h - 2.1), 0.06, wall_rgb);
    let table = b.furniture([-0.4, 0.8, -0.5, 0.3], 0.75, 0.04, [0.4, 0.25, 0.15]);
    let chair_fp = [1.9, 2.35, 1.5, 1.95];
    let mut chair = b.furniture(chair_fp, 0.45, 0.03, [0.2, 0.3, 0.6]);
    b.solid(Box3 { min: [chair_fp[1] - 0.05, chair_fp[2], 0.45], max: [chair_fp[1], chair_fp[3], 0.9] }, 0.03, [0.2, 0.3, 0.6]);
    chair.max[2] = 0.9;
    let mut floaters = Vec::new();
    for k in 0..floater_count + 10 {
        let p = DVec3::new(
            xmin + 0.3 + (xmax - xmin - 0.6) * b.rng.unit(),
            ymin + 0.3 + (ymax - ymin - 0.6) * b.rng.unit(),
            0.3 + 1.4 * b.rng.unit(),
        );
        let opacity = if k < floater_count { 0.03 } else { 0.9 };
        floaters.push(b.cloud.len());
        b.push(p, DQuat::IDENTITY, [0.04, 0.04, 0.04], opacity, [0.9, 0.9, 0.9]);
    }
    (b.cloud, RoomTruth { interior: [xmin, xmax, ymin, ymax], door, table, chair, floaters })
}

/// What [`chair_on_floor`] built: the seat's top surface (`[x0, x1, y0, y1]` at height `seat_z`) and the chair's
/// bounding box.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ChairTruth {
    pub seat: [f64; 4],
    pub seat_z: f64,
    pub bounds: Box3,
}

/// A chair whose seat top is the rectangle `seat` (`[x0, x1, y0, y1]`, metres) at height `seat_z`, on four legs set
/// in by a quarter of each side (under the seat's middle, clear of the sitter's calves),
/// with a backrest along the `y1` edge up to `seat_z + 0.45` when `back`, standing on a `floor_size` m square floor
/// of 3 cm flat Gaussians centred on the seat (metres, z up, floor at z = 0). The chair's surfaces are 1 cm apart:
/// as dense as a captured seat, for contact tests.
pub fn chair_on_floor(seat: [f64; 4], seat_z: f64, back: bool, floor_size: f64, seed: u64) -> (GaussianCloud, ChairTruth) {
    let mut b = Builder::new(seed);
    let [x0, x1, y0, y1] = seat;
    let (cx, cy) = ((x0 + x1) / 2.0, (y0 + y1) / 2.0);
    let half = floor_size / 2.0;
    b.surface(rect(DVec3::new(cx - half, cy - half, 0.0), DVec3::X, DVec3::Y, floor_size, floor_size), 0.03, [0.55, 0.45, 0.35]);
    let rgb = [0.25, 0.3, 0.55];
    let (ix, iy) = ((x1 - x0) / 4.0, (y1 - y0) / 4.0);
    b.furniture([x0 + ix, x1 - ix, y0 + iy, y1 - iy], seat_z, 0.01, rgb);
    b.solid(Box3 { min: [x0, y0, seat_z - 0.05], max: [x1, y1, seat_z] }, 0.01, rgb);
    let mut bounds = Box3 { min: [x0, y0, 0.0], max: [x1, y1, seat_z] };
    // The seat's underside too: the slab is a closed solid (the room's furniture leaves it open).
    b.surface(rect(DVec3::new(x0, y0, seat_z - 0.05), DVec3::X, DVec3::Y, x1 - x0, y1 - y0), 0.01, rgb);
    if back {
        let top = seat_z + 0.45;
        b.solid(Box3 { min: [x0, y1 - 0.04, seat_z], max: [x1, y1, top] }, 0.01, rgb);
        bounds.max[2] = top;
    }
    (b.cloud, ChairTruth { seat, seat_z, bounds })
}

/// About `count` Gaussians over a `side` x `side` m floor with scattered boxes and pillars (metres, z up), for
/// benchmarks: half of them tile the floor, the rest the obstacles.
pub fn field(count: usize, side: f64, seed: u64) -> GaussianCloud {
    let mut b = Builder::new(seed);
    let floor_spacing = (side * side / (count as f64 * 0.5)).sqrt();
    b.surface(rect(DVec3::new(-side / 2.0, -side / 2.0, 0.0), DVec3::X, DVec3::Y, side, side), floor_spacing, [0.5, 0.5, 0.5]);
    let mut obstacles = Vec::new();
    let mut area = 0.0;
    while obstacles.len() < 60 {
        let (w, d, h) = (0.3 + 1.5 * b.rng.unit(), 0.3 + 1.5 * b.rng.unit(), 0.4 + 1.8 * b.rng.unit());
        let (x, y) = ((b.rng.unit() - 0.5) * (side - 2.0), (b.rng.unit() - 0.5) * (side - 2.0));
        let bx = Box3 { min: [x, y, 0.0], max: [x + w, y + d, h] };
        area += w * d + 2.0 * (w + d) * h;
        obstacles.push(bx);
    }
    let spacing = (area / (count as f64 - b.cloud.len() as f64).max(1.0)).sqrt();
    for bx in obstacles {
        b.solid(bx, spacing, [0.6, 0.3, 0.2]);
    }
    b.cloud
}

/// A `size × size` m floor of flat Gaussians on z = 0 (z up), centred on `centre`, with a two-tone checkerboard of
/// 0.5 m tiles and thin darker grid lines every metre, so a sliding foot is visible against the pattern.
pub fn checker_floor(size: f64, spacing: f64, centre: [f64; 2]) -> GaussianCloud {
    let n = (size / spacing).round().max(1.0) as usize;
    let mut cloud = GaussianCloud::with_capacity(n * n, 0);
    let (s_xy, s_z) = ((spacing * 0.6).ln() as f32, (0.004f64).ln() as f32);
    for i in 0..n {
        for j in 0..n {
            let x = centre[0] - size / 2.0 + (i as f64 + 0.5) * spacing;
            let y = centre[1] - size / 2.0 + (j as f64 + 0.5) * spacing;
            let tile = ((x / 0.5).floor() as i64 + (y / 0.5).floor() as i64).rem_euclid(2) == 0;
            let line = (x - x.round()).abs() < spacing * 0.6 || (y - y.round()).abs() < spacing * 0.6;
            let rgb: [f64; 3] = if line {
                [0.18, 0.2, 0.24]
            } else if tile {
                [0.82, 0.8, 0.74]
            } else {
                [0.52, 0.56, 0.62]
            };
            let sh: Vec<f32> = rgb.iter().map(|c| ((c - 0.5) / crate::sh::C0) as f32).collect();
            cloud.push([x as f32, y as f32, 0.0], [1.0, 0.0, 0.0, 0.0], [s_xy, s_xy, s_z], crate::cloud::logit(0.98, 1e-6), &sh);
        }
    }
    cloud
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_checker_floor_is_flat_textured_and_where_asked() {
        let f = super::checker_floor(2.0, 0.05, [1.0, -3.0]);
        assert_eq!(f.len(), 1600);
        assert!(f.positions.iter().all(|p| p[2] == 0.0 && (0.0..=2.0).contains(&p[0]) && (-4.0..=-2.0).contains(&p[1])));
        let colours: std::collections::BTreeSet<i32> = (0..f.len()).map(|i| (f.sh_of(i)[0] * 100.0) as i32).collect();
        assert_eq!(colours.len(), 3, "two tiles and the grid lines");
    }
}
