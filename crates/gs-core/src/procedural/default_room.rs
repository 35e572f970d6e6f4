//! The furnished default room: a [`furnished_room`](super::furnished_room) layout built at [`Detail::default`]
//! (about 0.5-0.9 M Gaussians: a wooden floor, plastered walls, upholstery) with two real captures placed in it by
//! [`crate::compose::place`]: the houseplant in a free corner of the floor and the box of tarot cards standing on
//! the first table, both by Marcel Padilla, CC-BY-4.0, shipped in `data/scenes/` and embedded in the program.
//!
//! The layout and its truth (seats, tables, door) are exactly those of the plain room of the same seed; the placed
//! objects are added to the truth's pieces (as obstacles) and listed in [`FurnishedTruth::objects`].

use glam::DVec3;

use super::{Box3, Detail, FurnishedTruth, furnished_room_detailed};
use crate::GaussianCloud;
use crate::compose::{Placement, Size, append, place};
use crate::io::{ReadOptions, decode_scene};

/// A capture embedded in the program.
pub struct Captured {
    pub name: &'static str,
    /// Its credit line (it must travel with anything rendered from it).
    pub credit: &'static str,
    /// The `.splat` bytes.
    pub bytes: &'static [u8],
    /// Its up axis in its file, and the height it is placed at (metres).
    pub up: DVec3,
    pub height_m: f64,
}

/// The houseplant (a 0.75 m plant in its pot).
pub const PLANT: Captured = Captured {
    name: "plant",
    credit: "\"Houseplant\" 3DGS capture by Marcel Padilla, CC BY 4.0",
    bytes: include_bytes!("../../../../data/scenes/plant.splat"),
    up: DVec3::NEG_Y,
    height_m: 0.75,
};

/// The box of tarot cards (12 cm tall, standing).
pub const TAROT_CARDS: Captured = Captured {
    name: "tarot cards",
    credit: "\"Academic Tarot Cards box\" 3DGS capture by Marcel Padilla, CC BY 4.0",
    bytes: include_bytes!("../../../../data/scenes/academic_tarot_cards.splat"),
    up: DVec3::NEG_Y,
    height_m: 0.12,
};

/// An object placed in a room: its name, credit and box.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectTruth {
    pub name: String,
    pub credit: String,
    pub bounds: Box3,
}

/// Why the default room could not be built (an embedded capture that does not decode or place: a build defect).
#[derive(Debug, thiserror::Error)]
pub enum DefaultRoomError {
    #[error("the embedded {0} capture does not decode: {1}")]
    Decode(&'static str, crate::io::FormatError),
    #[error("the embedded {0} capture cannot be placed: {1}")]
    Place(&'static str, crate::compose::PlaceError),
}

/// The corner of the interior (inset 0.4 m) farthest from every piece and the door, if one is at least 0.5 m from
/// every piece's footprint and 1.2 m from the point inside the door.
fn free_corner(t: &FurnishedTruth) -> Option<[f64; 2]> {
    let [x0, x1, y0, y1] = t.interior;
    let inset = 0.4;
    let corners = [[x0 + inset, y0 + inset], [x1 - inset, y0 + inset], [x1 - inset, y1 - inset], [x0 + inset, y1 - inset]];
    corners
        .into_iter()
        .map(|c| {
            let pieces = t.pieces.iter().map(|b| b.footprint_distance(c[0], c[1])).fold(f64::INFINITY, f64::min);
            let door = (c[0] - t.inside_door[0]).hypot(c[1] - t.inside_door[1]);
            (c, pieces, door)
        })
        .filter(|(_, pieces, door)| *pieces >= 0.5 && *door >= 1.2)
        .max_by(|a, b| a.1.min(a.2).total_cmp(&b.1.min(b.2)))
        .map(|(c, _, _)| c)
}

/// Place `what` at `at` (its footprint's centre, its base at `at.z`) into `cloud` and the truth.
fn put(cloud: &mut GaussianCloud, truth: &mut FurnishedTruth, what: &Captured, at: [f64; 3], yaw_deg: f64) -> Result<(), DefaultRoomError> {
    let object = decode_scene(what.bytes, &ReadOptions::default()).map_err(|e| DefaultRoomError::Decode(what.name, e))?.cloud;
    let p = Placement { at, up: what.up, size: Size::Height(what.height_m), yaw_deg, keep_ground: false };
    let (placed, info) = place(&object, &p).map_err(|e| DefaultRoomError::Place(what.name, e))?;
    append(cloud, &placed);
    let bounds = Box3 { min: info.min, max: info.max };
    truth.pieces.push(bounds);
    truth.objects.push(ObjectTruth { name: what.name.into(), credit: what.credit.into(), bounds });
    Ok(())
}

/// The furnished default room of layout `seed` (see the module notes). The same seed gives the same bytes.
pub fn default_room(seed: u64) -> Result<(GaussianCloud, FurnishedTruth), DefaultRoomError> {
    let (mut cloud, mut truth) = furnished_room_detailed(seed, &Detail::default());
    if let Some(c) = free_corner(&truth) {
        put(&mut cloud, &mut truth, &PLANT, [c[0], c[1], 0.0], 25.0)?;
    }
    if let Some(t) = truth.surfaces.first().copied() {
        let centre = [(t.top[0] + t.top[1]) / 2.0, (t.top[2] + t.top[3]) / 2.0, t.top_z];
        put(&mut cloud, &mut truth, &TAROT_CARDS, centre, 30.0)?;
    }
    Ok((cloud, truth))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::procedural::furnished_room;

    #[test]
    fn the_default_room_is_the_plain_layout_finer_with_the_captures_standing_on_floor_and_table() {
        let (cloud, truth) = default_room(0).unwrap();
        let (plain, plain_truth) = furnished_room(0);
        assert!((500_000..=1_000_000).contains(&cloud.len()), "{} Gaussians", cloud.len());
        assert!(cloud.len() > 8 * plain.len());
        assert_eq!((truth.seats.clone(), truth.surfaces.clone(), truth.door), (plain_truth.seats, plain_truth.surfaces, plain_truth.door));
        assert_eq!(truth.objects.len(), 2, "{:?}", truth.objects);
        let plant = &truth.objects[0].bounds;
        assert!(plant.min[2].abs() < 1e-6 && (plant.max[2] - 0.75).abs() < 0.01, "{plant:?}");
        let cards = &truth.objects[1].bounds;
        let top = truth.surfaces[0];
        assert!((cards.min[2] - top.top_z).abs() < 1e-6 && (cards.max[2] - top.top_z - 0.12).abs() < 0.005, "{cards:?}");
        assert!(cards.min[0] >= top.top[0] && cards.max[0] <= top.top[1] && cards.min[1] >= top.top[2] && cards.max[1] <= top.top[3]);
        // The captures' Gaussians are there: many within each box.
        for o in &truth.objects {
            let b = o.bounds;
            let inside = cloud.positions.iter().filter(|p| (0..3).all(|a| p[a] as f64 >= b.min[a] && p[a] as f64 <= b.max[a])).count();
            assert!(inside > 20_000, "{}: {inside}", o.name);
        }
        assert!(cloud.check().is_ok());
        // Reproducible.
        assert_eq!(default_room(0).unwrap().0.positions, cloud.positions);
    }
}
