//! Seeded random furnished rooms, the test bed of seat finding and of motion in a scene: a walled room with a door
//! (and a patch of floor outside it), one or two tables with chairs pulled out around them, a sofa against a wall,
//! sometimes a stool, and a few faint floaters. Every seat's point, height and facing and every table top is
//! returned as ground truth.
//!
//! Pieces stand axis-aligned, facing one of the four directions. A piece is placed by rejection sampling: its
//! footprint, grown by half of [`GAP`] on every side, may not overlap another piece's, the walls (a sofa's back
//! excepted, which stands against one) or the square inside the door, so there is a walkable corridor of at least
//! `GAP − 2·0.25` m (the default body radius) around every piece. The same seed gives the same bytes.

use glam::DVec3;

use super::{Box3, Builder, Detail, Material, rect};
use crate::GaussianCloud;

/// The free space kept between the grown footprints of pieces, and between them and the walls (metres).
pub const GAP: f64 = 0.8;

/// What kind of seat a [`SeatTruth`] is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SeatKind {
    /// Square seat with a backrest.
    Chair,
    /// Wide seat with a backrest and armrests.
    Sofa,
    /// Square seat, no backrest.
    Stool,
}

/// One seat: the centre of its free top (inside the backrest and armrests), the top's height and rectangle
/// `[x0, x1, y0, y1]`, and the direction a sitter faces (away from the backrest; `None` for a stool).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SeatTruth {
    pub kind: SeatKind,
    pub point: [f64; 2],
    pub seat_z: f64,
    pub top: [f64; 4],
    pub facing: Option<[f64; 2]>,
}

impl SeatTruth {
    /// How far the front edge of the seat's top lies from its `point` along its facing (metres), or `None` for a
    /// seat that faces no way.
    pub fn front_depth(&self) -> Option<f64> {
        let (f, t, p) = (self.facing?, self.top, self.point);
        [[t[0], t[2]], [t[1], t[2]], [t[0], t[3]], [t[1], t[3]]]
            .iter()
            .map(|c| (c[0] - p[0]) * f[0] + (c[1] - p[1]) * f[1])
            .reduce(f64::max)
    }
}

/// A table top `[x0, x1, y0, y1]` at height `top_z`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfaceTruth {
    pub top: [f64; 4],
    pub top_z: f64,
}

/// What [`furnished_room`] built (metres, z up, floor at z = 0).
#[derive(Clone, Debug, PartialEq)]
pub struct FurnishedTruth {
    /// Interior `[xmin, xmax, ymin, ymax]`.
    pub interior: [f64; 4],
    /// The door's centre on its wall, and the unit normal pointing into the room.
    pub door: [f64; 2],
    pub door_inward: [f64; 2],
    /// A point 0.8 m inside the door and one 0.8 m outside it (on the floor patch beyond the door).
    pub inside_door: [f64; 2],
    pub outside_door: [f64; 2],
    pub seats: Vec<SeatTruth>,
    pub surfaces: Vec<SurfaceTruth>,
    /// Every piece's bounding box (placed objects included).
    pub pieces: Vec<Box3>,
    /// Captured objects placed in the room ([`fn@super::default_room`]).
    pub objects: Vec<super::ObjectTruth>,
}

impl SeatKind {
    pub fn name(self) -> &'static str {
        match self {
            SeatKind::Chair => "chair",
            SeatKind::Sofa => "sofa",
            SeatKind::Stool => "stool",
        }
    }
}

impl FurnishedTruth {
    /// The truth as JSON (scene frame, metres, z up): interior, door points, seats and tables.
    pub fn to_json(&self) -> serde_json::Value {
        let seats: Vec<serde_json::Value> = self
            .seats
            .iter()
            .map(|s| serde_json::json!({"kind": s.kind.name(), "point": s.point, "height": s.seat_z, "top": s.top, "facing": s.facing}))
            .collect();
        let tables: Vec<serde_json::Value> = self.surfaces.iter().map(|s| serde_json::json!({"top": s.top, "height": s.top_z})).collect();
        let objects: Vec<serde_json::Value> = self
            .objects
            .iter()
            .map(|o| serde_json::json!({"name": o.name, "credit": o.credit, "min": o.bounds.min, "max": o.bounds.max}))
            .collect();
        serde_json::json!({"interior": self.interior, "door": self.door, "inside_door": self.inside_door,
            "outside_door": self.outside_door, "seats": seats, "tables": tables, "objects": objects})
    }

    /// One line: the room's size, how many seats and tables, the door points.
    pub fn summary(&self) -> String {
        let i = self.interior;
        format!(
            "furnished room {:.1} x {:.1} m, {} seats, {} tables; inside the door at ({:.2}, {:.2}), outside at ({:.2}, {:.2})",
            i[1] - i[0],
            i[3] - i[2],
            self.seats.len(),
            self.surfaces.len(),
            self.inside_door[0],
            self.inside_door[1],
            self.outside_door[0],
            self.outside_door[1]
        )
    }
}

/// A rectangle `[x0, x1, y0, y1]`.
type Rect2 = [f64; 4];

fn grow(r: Rect2, by: f64) -> Rect2 {
    [r[0] - by, r[1] + by, r[2] - by, r[3] + by]
}

fn overlaps(a: Rect2, b: Rect2) -> bool {
    a[0] < b[1] && b[0] < a[1] && a[2] < b[3] && b[2] < a[3]
}

/// A box given in a piece's own frame (centre at the origin, facing +y) placed at `centre` facing `facing`
/// (one of ±x, ±y).
fn place(local: Box3, centre: [f64; 2], facing: [f64; 2]) -> Box3 {
    // Local +y maps to `facing`, local +x to facing rotated by −90°.
    let (fx, fy) = (facing[0], facing[1]);
    let map = |x: f64, y: f64| [centre[0] + x * fy + y * fx, centre[1] - x * fx + y * fy];
    let a = map(local.min[0], local.min[1]);
    let b = map(local.max[0], local.max[1]);
    Box3 { min: [a[0].min(b[0]), a[1].min(b[1]), local.min[2]], max: [a[0].max(b[0]), a[1].max(b[1]), local.max[2]] }
}

fn footprint(b: &Box3) -> Rect2 {
    [b.min[0], b.max[0], b.min[1], b.max[1]]
}

/// A piece waiting to be built: its boxes (solids), table-like slabs, the seats and surfaces it offers, and
/// whether it may stand against a wall (on its back side).
struct Piece {
    solids: Vec<(Box3, f64)>,
    tables: Vec<(Rect2, f64)>,
    seats: Vec<SeatTruth>,
    surfaces: Vec<SurfaceTruth>,
    rgb: [f64; 3],
}

impl Piece {
    fn bounds(&self) -> Rect2 {
        let mut r = [f64::INFINITY, f64::NEG_INFINITY, f64::INFINITY, f64::NEG_INFINITY];
        let tables = self.tables.iter().map(|t| t.0);
        for f in self.solids.iter().map(|s| footprint(&s.0)).chain(tables) {
            r = [r[0].min(f[0]), r[1].max(f[1]), r[2].min(f[2]), r[3].max(f[3])];
        }
        r
    }
}

const FACINGS: [[f64; 2]; 4] = [[0.0, 1.0], [1.0, 0.0], [0.0, -1.0], [-1.0, 0.0]];

/// A chair (seat `s` square at `seat_z`, backrest behind) centred at `centre`, facing `facing`.
fn chair(centre: [f64; 2], facing: [f64; 2], s: f64, seat_z: f64, back_h: f64) -> (Vec<(Box3, f64)>, SeatTruth) {
    let h = s / 2.0;
    let leg = 0.04;
    let mut solids = vec![(place(Box3 { min: [-h, -h, seat_z - 0.05], max: [h, h, seat_z] }, centre, facing), 0.03)];
    for (lx, ly) in [(-h, -h), (h - leg, -h), (-h, h - leg), (h - leg, h - leg)] {
        solids.push((place(Box3 { min: [lx, ly, 0.0], max: [lx + leg, ly + leg, seat_z - 0.05] }, centre, facing), 0.02));
    }
    solids.push((place(Box3 { min: [-h, -h, seat_z], max: [h, -h + 0.04, seat_z + back_h] }, centre, facing), 0.03));
    let free = place(Box3 { min: [-h, -h + 0.04, 0.0], max: [h, h, seat_z] }, centre, facing);
    let top = footprint(&free);
    let seat =
        SeatTruth { kind: SeatKind::Chair, point: [(top[0] + top[1]) / 2.0, (top[2] + top[3]) / 2.0], seat_z, top, facing: Some(facing) };
    (solids, seat)
}

/// A sofa `w` wide centred at `centre`, facing `facing`: a solid base to `seat_z`, a 0.2 m backrest to 0.85 m and
/// 0.15 m armrests 0.2 m above the seat.
fn sofa(centre: [f64; 2], facing: [f64; 2], w: f64, seat_z: f64) -> Piece {
    let (hw, hd) = (w / 2.0, 0.425);
    let at = |min: [f64; 3], max: [f64; 3]| place(Box3 { min, max }, centre, facing);
    let solids = vec![
        (at([-hw, -hd, 0.0], [hw, hd, seat_z]), 0.03),
        (at([-hw, -hd, seat_z], [hw, -hd + 0.2, 0.85]), 0.03),
        (at([-hw, -hd + 0.2, seat_z], [-hw + 0.15, hd, seat_z + 0.2]), 0.03),
        (at([hw - 0.15, -hd + 0.2, seat_z], [hw, hd, seat_z + 0.2]), 0.03),
    ];
    let top = footprint(&at([-hw + 0.15, -hd + 0.2, 0.0], [hw - 0.15, hd, seat_z]));
    let seat =
        SeatTruth { kind: SeatKind::Sofa, point: [(top[0] + top[1]) / 2.0, (top[2] + top[3]) / 2.0], seat_z, top, facing: Some(facing) };
    Piece { solids, tables: Vec::new(), seats: vec![seat], surfaces: Vec::new(), rgb: [0.45, 0.2, 0.2] }
}

/// A table (`a` x `b` m, top at `top_z`) centred at `centre` with chairs pulled out on up to three sides.
fn table_group(b: &mut Builder, centre: [f64; 2]) -> Piece {
    let (mut lx, mut ly) = (1.0 + 0.6 * b.rng.unit(), 0.7 + 0.2 * b.rng.unit());
    if b.rng.unit() < 0.5 {
        std::mem::swap(&mut lx, &mut ly);
    }
    let top_z = 0.72 + 0.06 * b.rng.unit();
    let top = [centre[0] - lx / 2.0, centre[0] + lx / 2.0, centre[1] - ly / 2.0, centre[1] + ly / 2.0];
    let mut piece = Piece {
        solids: Vec::new(),
        tables: vec![(top, top_z)],
        seats: Vec::new(),
        surfaces: vec![SurfaceTruth { top, top_z }],
        rgb: [0.4, 0.25, 0.15],
    };
    let chairs = 1 + b.rng.below(3);
    let first = b.rng.below(4);
    for k in 0..chairs {
        let out = FACINGS[(first + k) % 4];
        let s = 0.42 + 0.06 * b.rng.unit();
        let gap = 0.30 + 0.10 * b.rng.unit();
        let half_side = if out[0] != 0.0 { ly / 2.0 } else { lx / 2.0 };
        let along = (b.rng.unit() - 0.5) * 2.0 * (half_side - s / 2.0).clamp(0.0, 0.2);
        let reach = if out[0] != 0.0 { lx / 2.0 } else { ly / 2.0 } + gap + s / 2.0;
        let c = [centre[0] + out[0] * reach + out[1].abs() * along, centre[1] + out[1] * reach + out[0].abs() * along];
        let seat_z = 0.43 + 0.07 * b.rng.unit();
        let (solids, seat) = chair(c, [-out[0], -out[1]], s, seat_z, 0.40 + 0.05 * b.rng.unit());
        piece.solids.extend(solids);
        piece.seats.push(seat);
    }
    piece
}

/// A stool: a 0.36 m square seat at 0.55-0.62 m on four legs.
fn stool(b: &mut Builder, centre: [f64; 2]) -> Piece {
    let (h, z) = (0.18, 0.55 + 0.07 * b.rng.unit());
    let mut solids = vec![(Box3 { min: [centre[0] - h, centre[1] - h, z - 0.05], max: [centre[0] + h, centre[1] + h, z] }, 0.03)];
    for (dx, dy) in [(-h, -h), (h - 0.04, -h), (-h, h - 0.04), (h - 0.04, h - 0.04)] {
        let (x, y) = (centre[0] + dx, centre[1] + dy);
        solids.push((Box3 { min: [x, y, 0.0], max: [x + 0.04, y + 0.04, z - 0.05] }, 0.02));
    }
    let top = [centre[0] - h, centre[0] + h, centre[1] - h, centre[1] + h];
    let seat = SeatTruth { kind: SeatKind::Stool, point: centre, seat_z: z, top, facing: None };
    Piece { solids, tables: Vec::new(), seats: vec![seat], surfaces: Vec::new(), rgb: [0.3, 0.5, 0.3] }
}

/// A room of 5-8 x 4.5-7 m (walls 2.6 m, a 1 m door on a random wall with 1.5 m of floor outside it), a table with
/// 1-3 chairs, a sofa against a wall without the door, a stool half of the time and a second table group in rooms
/// over 35 m² when it fits, and 30 faint floaters (opacity 0.03). Seeded; see the module notes.
pub fn furnished_room(seed: u64) -> (GaussianCloud, FurnishedTruth) {
    let mut b = Builder::new(seed ^ 0xF0_51_7E_D0);
    let truth = build(&mut b);
    (b.cloud, truth)
}

/// The layout of [`furnished_room`]`(seed)` (the same truth) built again at `detail`: finer Gaussians, a wooden
/// floor, plastered walls with a skirting board, upholstery and wood grain on the furniture.
pub fn furnished_room_detailed(seed: u64, detail: &Detail) -> (GaussianCloud, FurnishedTruth) {
    let mut b = Builder::new(seed ^ 0xF0_51_7E_D0);
    b.log = Some(Vec::new());
    let truth = build(&mut b);
    let calls = b.log.take().unwrap_or_default();
    (detail.rebuild(&calls, seed), truth)
}

/// Build the room into `b` (see [`furnished_room`]).
fn build(b: &mut Builder) -> FurnishedTruth {
    let b = &mut *b;
    let (w, d) = (5.0 + 3.0 * b.rng.unit(), 4.5 + 2.5 * b.rng.unit());
    let (xmin, xmax, ymin, ymax) = (-w / 2.0, w / 2.0, -d / 2.0, d / 2.0);
    let wall_h = 2.6;
    let door_wall = b.rng.below(4);
    // Walls: 0 south (y = ymin), 1 east (x = xmax), 2 north, 3 west; the door's centre along its wall.
    let wall_len = if door_wall.is_multiple_of(2) { w } else { d };
    let along = (b.rng.unit() - 0.5) * (wall_len - 2.0 * 1.1);
    let (door, inward): ([f64; 2], [f64; 2]) = match door_wall {
        0 => ([along, ymin], [0.0, 1.0]),
        1 => ([xmax, along], [-1.0, 0.0]),
        2 => ([along, ymax], [0.0, -1.0]),
        _ => ([xmin, along], [1.0, 0.0]),
    };
    let floor_rgb = [0.55, 0.45, 0.35];
    let wall_rgb = [0.85, 0.85, 0.8];
    b.surface_of(rect(DVec3::new(xmin, ymin, 0.0), DVec3::X, DVec3::Y, w, d), 0.05, floor_rgb, Material::Floor);
    // The floor patch outside the door: 2 m along the wall, 1.5 m deep.
    let (ox, oy) = (door[0] - inward[0] * 0.75, door[1] - inward[1] * 0.75);
    let (px, py) = if inward[0] != 0.0 { (1.5, 2.0) } else { (2.0, 1.5) };
    b.surface_of(rect(DVec3::new(ox - px / 2.0, oy - py / 2.0, 0.0), DVec3::X, DVec3::Y, px, py), 0.05, floor_rgb, Material::Floor);
    let half_door = 0.5;
    for wall in 0..4 {
        let (origin, u, len) = match wall {
            0 => (DVec3::new(xmin, ymin, 0.0), DVec3::X, w),
            1 => (DVec3::new(xmax, ymin, 0.0), DVec3::Y, d),
            2 => (DVec3::new(xmin, ymax, 0.0), DVec3::X, w),
            _ => (DVec3::new(xmin, ymin, 0.0), DVec3::Y, d),
        };
        if wall != door_wall {
            b.surface_of(rect(origin, u, DVec3::Z, len, wall_h), 0.06, wall_rgb, Material::Wall);
            continue;
        }
        let c = if wall.is_multiple_of(2) { door[0] - xmin } else { door[1] - ymin };
        b.surface_of(rect(origin, u, DVec3::Z, c - half_door, wall_h), 0.06, wall_rgb, Material::Wall);
        b.surface_of(rect(origin + u * (c + half_door), u, DVec3::Z, len - c - half_door, wall_h), 0.06, wall_rgb, Material::Wall);
        let lintel = rect(origin + u * (c - half_door) + DVec3::Z * 2.1, u, DVec3::Z, 2.0 * half_door, wall_h - 2.1);
        b.surface_of(lintel, 0.06, wall_rgb, Material::Wall);
    }
    let inside_door = [door[0] + inward[0] * 0.8, door[1] + inward[1] * 0.8];
    let outside_door = [door[0] - inward[0] * 0.8, door[1] - inward[1] * 0.8];
    let door_zone = [inside_door[0] - 0.8, inside_door[0] + 0.8, inside_door[1] - 0.8, inside_door[1] + 0.8];

    let mut placed: Vec<Rect2> = vec![door_zone];
    let mut pieces: Vec<Piece> = Vec::new();
    // A piece stands at least GAP from the walls (a sofa's back against one) and from every other piece.
    let fits = |r: Rect2, against_wall: bool, placed: &[Rect2]| {
        let m = if against_wall { 0.0 } else { GAP };
        let inside = r[0] >= xmin + m && r[1] <= xmax - m && r[2] >= ymin + m && r[3] <= ymax - m;
        inside && placed.iter().all(|p| !overlaps(grow(r, GAP / 2.0), grow(*p, GAP / 2.0)))
    };
    let place_sofa = |b: &mut Builder, placed: &mut Vec<Rect2>, pieces: &mut Vec<Piece>| {
        for _ in 0..300 {
            let wall = b.rng.below(4);
            if wall == door_wall {
                continue;
            }
            let sw = 1.6 + 0.4 * b.rng.unit();
            let seat_z = 0.40 + 0.05 * b.rng.unit();
            let facing = match wall {
                0 => [0.0, 1.0],
                1 => [-1.0, 0.0],
                2 => [0.0, -1.0],
                _ => [1.0, 0.0],
            };
            let span = if wall.is_multiple_of(2) { w } else { d };
            let t = (b.rng.unit() - 0.5) * (span - sw - 0.8);
            let back_off = 0.425 + 0.02;
            let centre = match wall {
                0 => [t, ymin + back_off],
                1 => [xmax - back_off, t],
                2 => [t, ymax - back_off],
                _ => [xmin + back_off, t],
            };
            let piece = sofa(centre, facing, sw, seat_z);
            // Its back stands against the wall; its other sides keep the gap.
            let bounds = piece.bounds();
            let front = grow(bounds, GAP / 2.0);
            let clear_of_walls = match wall {
                0 | 2 => front[0] >= xmin && front[1] <= xmax,
                _ => front[2] >= ymin && front[3] <= ymax,
            };
            if clear_of_walls && fits(bounds, true, placed) {
                placed.push(bounds);
                pieces.push(piece);
                break;
            }
        }
    };
    // A free-standing piece `make` builds at a random centre, placed at the first of 300 tries where it fits.
    let place_free = |b: &mut Builder, placed: &mut Vec<Rect2>, pieces: &mut Vec<Piece>, make: fn(&mut Builder, [f64; 2]) -> Piece| {
        for _ in 0..300 {
            let c = [xmin + w * b.rng.unit(), ymin + d * b.rng.unit()];
            let piece = make(b, c);
            let bounds = piece.bounds();
            if fits(bounds, false, placed) {
                placed.push(bounds);
                pieces.push(piece);
                break;
            }
        }
    };
    // The first table group (every room has one), the sofa (it needs a free wall), a second table group in big
    // rooms, then a stool.
    let tables = if w * d > 35.0 { 2 } else { 1 };
    for k in 0..tables {
        if k == 1 {
            place_sofa(b, &mut placed, &mut pieces);
        }
        place_free(b, &mut placed, &mut pieces, table_group);
    }
    if tables == 1 {
        place_sofa(b, &mut placed, &mut pieces);
    }
    if b.rng.unit() < 0.5 {
        place_free(b, &mut placed, &mut pieces, stool);
    }
    let mut truth = FurnishedTruth {
        interior: [xmin, xmax, ymin, ymax],
        door,
        door_inward: inward,
        inside_door,
        outside_door,
        seats: Vec::new(),
        surfaces: Vec::new(),
        pieces: Vec::new(),
        objects: Vec::new(),
    };
    for piece in pieces {
        for (solid, spacing) in &piece.solids {
            b.solid(*solid, *spacing, piece.rgb);
        }
        for (top, z) in &piece.tables {
            let bx = b.furniture(*top, *z, 0.03, piece.rgb);
            truth.pieces.push(bx);
        }
        let r = piece.bounds();
        let top = piece.solids.iter().map(|s| s.0.max[2]).chain(piece.tables.iter().map(|t| t.1)).fold(0.0, f64::max);
        truth.pieces.push(Box3 { min: [r[0], r[2], 0.0], max: [r[1], r[3], top] });
        truth.seats.extend(piece.seats);
        truth.surfaces.extend(piece.surfaces);
    }
    for _ in 0..30 {
        let p = DVec3::new(xmin + w * b.rng.unit(), ymin + d * b.rng.unit(), 0.3 + 1.6 * b.rng.unit());
        b.point(p, [0.04, 0.04, 0.04], 0.03, [0.9, 0.9, 0.9]);
    }
    truth
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rooms_are_reproducible_varied_and_their_seats_are_where_the_gaussians_are() {
        let (a, ta) = furnished_room(3);
        let (a2, ta2) = furnished_room(3);
        assert_eq!(ta, ta2);
        assert_eq!(a.positions, a2.positions);
        let (_, tb) = furnished_room(4);
        assert_ne!(ta.interior, tb.interior);
        let mut kinds = std::collections::BTreeSet::new();
        for seed in 0..20 {
            let (cloud, t) = furnished_room(seed);
            let chairs = t.seats.iter().filter(|s| s.kind == SeatKind::Chair).count();
            assert!(!t.surfaces.is_empty() && chairs >= 1, "seed {seed}: {} tables, {chairs} chairs", t.surfaces.len());
            for s in &t.seats {
                kinds.insert(format!("{:?}", s.kind));
                assert!((0.35..=0.65).contains(&s.seat_z));
                let inside = |p: [f64; 2]| p[0] >= s.top[0] && p[0] <= s.top[1] && p[1] >= s.top[2] && p[1] <= s.top[3];
                assert!(inside(s.point));
                // Gaussians lie on the seat's top at its height.
                let on_top =
                    cloud.positions.iter().filter(|p| inside([p[0] as f64, p[1] as f64]) && (p[2] as f64 - s.seat_z).abs() < 1e-3).count();
                assert!(on_top > 50, "seed {seed}: {on_top} Gaussians on {s:?}");
            }
            // Pieces keep their distance from each other.
            for (i, p) in t.pieces.iter().enumerate() {
                for q in &t.pieces[i + 1..] {
                    let disjoint = p.max[0] <= q.min[0] || q.max[0] <= p.min[0] || p.max[1] <= q.min[1] || q.max[1] <= p.min[1];
                    let nested = (p.min[0] >= q.min[0] && p.max[0] <= q.max[0] && p.min[1] >= q.min[1] && p.max[1] <= q.max[1])
                        || (q.min[0] >= p.min[0] && q.max[0] <= p.max[0] && q.min[1] >= p.min[1] && q.max[1] <= p.max[1]);
                    assert!(disjoint || nested, "seed {seed}: {p:?} and {q:?} overlap");
                }
            }
        }
        assert_eq!(kinds.len(), 3, "{kinds:?}");
    }
}
