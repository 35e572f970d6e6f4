//! Contact regions of the body (AHA Sec. 3.3): each sole, the seat (buttocks and the back of the upper thighs) and
//! each palm, chosen on the body model by rule — skin weights and rest-pose geometry, so any SMPL-family body and the
//! default body get them without shipped vertex lists — then lifted to the canonical Gaussians by nearest
//! neighbour in canonical space, as the paper does.
//!
//! The rules work in the body's own rest frame, found from its joints: `up` from the ankles' midpoint to the head,
//! `left` from the right hip to the left hip (made orthogonal to up), `forward = left × up`. A point belongs to
//!
//! - a **sole** when its ankle-and-foot weight (and the toes', if the rig has them) is at least 0.5, its outward
//!   normal points down (`n·up < −0.5`), and it lies within [`SOLE_HEIGHT`] of that foot's lowest point;
//! - the **seat** when its pelvis-and-hips weight is at least 0.5, its normal points backward (`n·forward < −0.3`)
//!   and it lies between the upper third of the thigh and the hip joints' height;
//! - a **palm** when its wrist-and-hand weight (fingers included) is at least 0.5, it lies beyond the wrist along the
//!   forearm, and its normal faces the palm side, which in the rest poses of these bodies (T- or A-pose, palms
//!   down) is `n·up < −0.3`.
//!
//! On a mesh the normals are area-weighted face normals, oriented outward (away from the nearest bone); on
//! Gaussians without a mesh (avatars written before parts were stored) the outward direction from the nearest bone
//! stands in for the normal.

use glam::DVec3;
use kiddo::{ImmutableKdTree, SquaredEuclidean};

use crate::body::BodyModel;

/// A contact region. Stored in `avatar.bin` as its code (0 = none).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ContactPart {
    LeftSole,
    RightSole,
    /// Buttocks and the back of the upper thighs: what touches a seat.
    Seat,
    LeftPalm,
    RightPalm,
}

/// Every part, in the order of their codes (1..=5) and of the `contacts` columns of `motion.npz`.
pub const PARTS: [ContactPart; 5] =
    [ContactPart::LeftSole, ContactPart::RightSole, ContactPart::Seat, ContactPart::LeftPalm, ContactPart::RightPalm];

/// A sole is the part of the foot within this height (metres) of its lowest point.
pub const SOLE_HEIGHT: f64 = 0.015;
/// A Gaussian farther than this from every body vertex gets no part when parts are lifted from the mesh.
pub const LIFT_DISTANCE: f64 = 0.03;

impl ContactPart {
    /// The code stored in `avatar.bin` (1..=5).
    pub fn code(self) -> u8 {
        PARTS.iter().position(|&p| p == self).map_or(0, |i| i as u8 + 1)
    }

    pub fn from_code(code: u8) -> Option<ContactPart> {
        code.checked_sub(1).and_then(|i| PARTS.get(i as usize)).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            ContactPart::LeftSole => "left_sole",
            ContactPart::RightSole => "right_sole",
            ContactPart::Seat => "seat",
            ContactPart::LeftPalm => "left_palm",
            ContactPart::RightPalm => "right_palm",
        }
    }

    /// The joints whose motion says when this part is in contact (the ones a motion has; 22-joint motions lack the
    /// hands, whose wrists stand in).
    pub fn contact_joints(self) -> &'static [&'static str] {
        match self {
            ContactPart::LeftSole => &["left_ankle", "left_foot"],
            ContactPart::RightSole => &["right_ankle", "right_foot"],
            ContactPart::Seat => &["pelvis", "left_hip", "right_hip"],
            ContactPart::LeftPalm => &["left_wrist", "left_hand"],
            ContactPart::RightPalm => &["right_wrist", "right_hand"],
        }
    }
}

/// The skeleton facts the rules need, from joint names and rest positions.
struct Frame {
    up: DVec3,
    forward: DVec3,
    joints: Vec<DVec3>,
    names: Vec<String>,
    parents: Vec<i32>,
}

impl Frame {
    fn new(names: &[String], parents: &[i32], joints: &[DVec3]) -> Option<Frame> {
        let at = |n: &str| names.iter().position(|x| x == n).map(|i| joints[i]);
        let ankles = (at("left_ankle")? + at("right_ankle")?) * 0.5;
        let head = at("head").or_else(|| at("neck"))?;
        let up = (head - ankles).try_normalize()?;
        let side = at("left_hip")? - at("right_hip")?;
        let left = (side - up * side.dot(up)).try_normalize()?;
        Some(Frame { up, forward: left.cross(up), joints: joints.to_vec(), names: names.to_vec(), parents: parents.to_vec() })
    }

    fn joint(&self, name: &str) -> Option<DVec3> {
        self.names.iter().position(|x| x == name).map(|i| self.joints[i])
    }

    /// Indices of the joints whose names start with any of `prefixes`.
    fn joints_named(&self, prefixes: &[&str]) -> Vec<usize> {
        (0..self.names.len()).filter(|&j| prefixes.iter().any(|p| self.names[j].starts_with(p))).collect()
    }

    /// The outward direction of `p` from the nearest bone (segment from a joint to its parent).
    fn outward(&self, p: DVec3) -> DVec3 {
        let mut best = (f64::INFINITY, DVec3::Z);
        for (j, &parent) in self.parents.iter().enumerate() {
            let Ok(parent) = usize::try_from(parent) else { continue };
            let (a, b) = (self.joints[parent], self.joints[j]);
            let ab = b - a;
            let t = if ab.length_squared() > 0.0 { ((p - a).dot(ab) / ab.length_squared()).clamp(0.0, 1.0) } else { 0.0 };
            let d = p - (a + ab * t);
            if d.length_squared() < best.0 {
                best = (d.length_squared(), d);
            }
        }
        best.1.try_normalize().unwrap_or(self.up)
    }
}

/// The part of each point by the rules of the module notes: `points` with their outward `normals` and dense skin
/// weights `weights` (`[N, J]` row-major over the skeleton's joints). `None` when the skeleton lacks the joints
/// the rules need (ankles, hips, head or neck).
pub fn classify(
    names: &[String],
    parents: &[i32],
    rest_joints: &[DVec3],
    points: &[DVec3],
    normals: &[DVec3],
    weights: &[f64],
) -> Option<Vec<Option<ContactPart>>> {
    let f = Frame::new(names, parents, rest_joints)?;
    let j = names.len();
    let weight_of = |i: usize, js: &[usize]| js.iter().map(|&k| weights[i * j + k]).sum::<f64>();
    let side = |s: &str| {
        let foot = f.joints_named(&[&format!("{s}_ankle"), &format!("{s}_foot"), &format!("{s}_toe")]);
        let hand = f.joints_named(&[
            &format!("{s}_wrist"),
            &format!("{s}_hand"),
            &format!("{s}_index"),
            &format!("{s}_middle"),
            &format!("{s}_pinky"),
            &format!("{s}_ring"),
            &format!("{s}_thumb"),
        ]);
        (foot, hand)
    };
    let (left_foot, left_hand) = side("left");
    let (right_foot, right_hand) = side("right");
    let seat = f.joints_named(&["pelvis", "left_hip", "right_hip"]);
    let height = |p: DVec3| p.dot(f.up);
    // Each foot's lowest point (among points the foot's joints dominate).
    let lowest =
        |foot: &[usize]| (0..points.len()).filter(|&i| weight_of(i, foot) >= 0.5).map(|i| height(points[i])).fold(f64::INFINITY, f64::min);
    let (low_l, low_r) = (lowest(&left_foot), lowest(&right_foot));
    let hips = (f.joint("left_hip")? + f.joint("right_hip")?) * 0.5;
    let knees = match (f.joint("left_knee"), f.joint("right_knee")) {
        (Some(a), Some(b)) => (a + b) * 0.5,
        _ => hips - f.up * 0.4,
    };
    let (seat_lo, seat_hi) = (height(knees) + (height(hips) - height(knees)) * 2.0 / 3.0, height(hips));
    let palm = |wrist: &str, elbow: &str| -> Option<(DVec3, DVec3)> {
        let (w, e) = (f.joint(wrist)?, f.joint(elbow)?);
        Some((w, (w - e).try_normalize()?))
    };
    let (palm_l, palm_r) = (palm("left_wrist", "left_elbow"), palm("right_wrist", "right_elbow"));
    Some(
        (0..points.len())
            .map(|i| {
                let (p, n) = (points[i], normals[i]);
                let down = n.dot(f.up);
                if down < -0.5 {
                    if weight_of(i, &left_foot) >= 0.5 && height(p) - low_l <= SOLE_HEIGHT {
                        return Some(ContactPart::LeftSole);
                    }
                    if weight_of(i, &right_foot) >= 0.5 && height(p) - low_r <= SOLE_HEIGHT {
                        return Some(ContactPart::RightSole);
                    }
                }
                if n.dot(f.forward) < -0.3 && weight_of(i, &seat) >= 0.5 && (seat_lo..=seat_hi).contains(&height(p)) {
                    return Some(ContactPart::Seat);
                }
                if down < -0.3 {
                    for (hand, wrist, part) in [(&left_hand, palm_l, ContactPart::LeftPalm), (&right_hand, palm_r, ContactPart::RightPalm)]
                    {
                        if let Some((w, dir)) = wrist
                            && weight_of(i, hand) >= 0.5
                            && (p - w).dot(dir) > 0.0
                        {
                            return Some(part);
                        }
                    }
                }
                None
            })
            .collect(),
    )
}

/// Area-weighted vertex normals of a mesh, oriented outward: flipped as a whole when most of them point toward
/// the skeleton's bones.
fn vertex_normals(body: &BodyModel, frame: &Frame) -> Vec<DVec3> {
    let mut n = vec![DVec3::ZERO; body.v_template.len()];
    for f in &body.faces {
        let [a, b, c] = f.map(|v| body.v_template[v as usize]);
        let fnorm = (b - a).cross(c - a);
        for v in f {
            n[*v as usize] += fnorm;
        }
    }
    let n: Vec<DVec3> = n.iter().map(|v| v.try_normalize().unwrap_or(DVec3::ZERO)).collect();
    let agree: f64 = body.v_template.iter().zip(&n).map(|(p, v)| v.dot(frame.outward(*p)).signum()).sum();
    if agree < 0.0 { n.iter().map(|v| -*v).collect() } else { n }
}

/// The part of every vertex of `body` (its template, rest pose); `None` when its skeleton lacks the joints the
/// rules need.
pub fn body_parts(body: &BodyModel) -> Option<Vec<Option<ContactPart>>> {
    let frame = Frame::new(&body.joint_names, &body.parents, &body.rest_joints)?;
    let normals = vertex_normals(body, &frame);
    classify(&body.joint_names, &body.parents, &body.rest_joints, &body.v_template, &normals, &body.weights)
}

/// Parts lifted from the body's vertices to canonical Gaussian centres `positions` by nearest vertex (none beyond
/// [`LIFT_DISTANCE`]). `None` when the body's skeleton lacks the joints the rules need.
pub fn lift_parts(body: &BodyModel, positions: &[[f32; 3]]) -> Option<Vec<Option<ContactPart>>> {
    let labels = body_parts(body)?;
    let verts: Vec<[f64; 3]> = body.v_template.iter().map(|v| v.to_array()).collect();
    let tree: ImmutableKdTree<f64, 3> = ImmutableKdTree::new_from_slice(&verts).ok()?;
    Some(
        positions
            .iter()
            .map(|p| {
                let q = [p[0] as f64, p[1] as f64, p[2] as f64];
                let hit = tree.query(&q).nearest_one::<SquaredEuclidean<f64>>().execute();
                if hit.distance <= LIFT_DISTANCE * LIFT_DISTANCE { labels[hit.item as usize] } else { None }
            })
            .collect(),
    )
}

/// Parts of Gaussians bound to a skeleton without its mesh (the rules on the Gaussians themselves, outward from
/// the nearest bone): for avatars whose file holds no parts.
pub fn gaussian_parts(
    names: &[String],
    parents: &[i32],
    rest_joints: &[DVec3],
    positions: &[DVec3],
    weights: &[f64],
) -> Option<Vec<Option<ContactPart>>> {
    let frame = Frame::new(names, parents, rest_joints)?;
    let normals: Vec<DVec3> = positions.iter().map(|p| frame.outward(*p)).collect();
    classify(names, parents, rest_joints, positions, &normals, weights)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_body_has_two_soles_a_seat_and_two_palms_where_they_belong() {
        let body = BodyModel::default_body();
        let parts = body_parts(&body).unwrap();
        let count = |p: ContactPart| parts.iter().filter(|x| **x == Some(p)).count();
        for p in PARTS {
            assert!(count(p) >= 20, "{}: {} vertices", p.name(), count(p));
        }
        let frame = Frame::new(&body.joint_names, &body.parents, &body.rest_joints).unwrap();
        let mean = |p: ContactPart| {
            let v: Vec<DVec3> = parts.iter().zip(&body.v_template).filter(|(x, _)| **x == Some(p)).map(|(_, v)| *v).collect();
            v.iter().copied().sum::<DVec3>() / v.len() as f64
        };
        let left = frame.up.cross(frame.forward);
        let lowest = body.v_template.iter().map(|v| v.dot(frame.up)).fold(f64::INFINITY, f64::min);
        // Soles at the bottom, each on its own side of the pelvis.
        let pelvis = body.rest_joints[0];
        assert!(mean(ContactPart::LeftSole).dot(frame.up) - lowest < 0.02);
        assert!((mean(ContactPart::LeftSole) - pelvis).dot(left) > 0.05 && (mean(ContactPart::RightSole) - pelvis).dot(left) < -0.05);
        // The seat behind the hips, below them.
        let hips = (body.rest_joints[1] + body.rest_joints[2]) * 0.5;
        let seat = mean(ContactPart::Seat);
        assert!((seat - hips).dot(frame.forward) < -0.03 && (seat - hips).dot(frame.up) < 0.0, "{seat} vs hips {hips}");
        // Palms beyond the wrists.
        let (lw, rw) = (body.rest_joints[20], body.rest_joints[21]);
        assert!((mean(ContactPart::LeftPalm) - lw).dot(lw - body.rest_joints[18]) > 0.0);
        assert!((mean(ContactPart::RightPalm) - rw).dot(rw - body.rest_joints[19]) > 0.0);
        for p in PARTS {
            assert_eq!(ContactPart::from_code(p.code()), Some(p));
        }
        assert_eq!(ContactPart::from_code(0), None);
    }
}
