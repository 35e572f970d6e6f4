//! The refinement's problem ([`super::refine`]'s maths, in the module notes there): the per-part weights that spread a
//! part's translation to its neighbours ([`super::Mode::Spread`]), the posed centres the solve needs read from the track,
//! and per frame the terms of each sampled Gaussian — the snap to its nearest scene centre and `d_β` at contact
//! frames (or φ where the capture has no centre in reach), the clearance `max(0, r − d_β)²` elsewhere, the
//! penetration term on φ — gathered with each sample's `d_β` neighbourhood once before the solve, for
//! [`crate::solve::gauss_newton`].

use std::path::Path;

use glam::DVec3;
use gs_avatar::avatar::Avatar;
use gs_avatar::parts::{ContactPart, PARTS};
use gs_core::{Similarity, Track};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::{RefineParams, SceneView};
use crate::detect::Contacts;
use crate::error::RefineError;
use crate::solve::FrameTerms;

/// The Gaussians each part's translation moves and by how much (spread mode): within `R` of one of its members,
/// `w = 1 − smoothstep(d/R)`, members 1, other parts' members 0, and nothing on the limbs the part must not drag
/// along (the other leg for a sole, the arms for the seat, the legs and the other arm for a palm), which fade out
/// by their skin weights: `w · (1 − Σ_{excluded j} skin_j)`. Both falloffs are smooth, so no neighbours are torn
/// apart at a joint boundary (a hard cut by dominant joint tore the back at the spine and the armpit in the sitting
/// test).
pub(super) fn spread_weights(
    avatar: &Avatar,
    parts: &[Vec<usize>; 5],
    labels: &[Option<ContactPart>],
    radius: f64,
) -> [Vec<(usize, f64)>; 5] {
    const ARMS: [&str; 14] = [
        "left_elbow",
        "right_elbow",
        "left_wrist",
        "right_wrist",
        "left_hand",
        "right_hand",
        "left_index",
        "right_index",
        "left_middle",
        "right_middle",
        "left_pinky",
        "right_pinky",
        "left_thumb",
        "right_thumb",
    ];
    const LEGS: [&str; 10] = [
        "left_hip",
        "right_hip",
        "left_knee",
        "right_knee",
        "left_ankle",
        "right_ankle",
        "left_foot",
        "right_foot",
        "left_toe",
        "right_toe",
    ];
    let excluded = |part: ContactPart| -> Vec<&'static str> {
        match part {
            ContactPart::LeftSole => vec!["right_"],
            ContactPart::RightSole => vec!["left_"],
            ContactPart::Seat => ARMS.to_vec(),
            ContactPart::LeftPalm => [&["right_", "pelvis"][..], &LEGS].concat(),
            ContactPart::RightPalm => [&["left_", "pelvis"][..], &LEGS].concat(),
        }
    };
    let mut out: [Vec<(usize, f64)>; 5] = Default::default();
    for (k, part) in PARTS.iter().enumerate() {
        if parts[k].is_empty() {
            continue;
        }
        let pts: Vec<[f32; 3]> = parts[k].iter().map(|&i| avatar.gaussians.positions[i]).collect();
        let Ok(tree) = ImmutableKdTree::<f32, 3>::new_from_slice(&pts) else { continue };
        let skip = excluded(*part);
        let barred: Vec<bool> = avatar.joint_names.iter().map(|n| skip.iter().any(|p| n.starts_with(p))).collect();
        out[k] = (0..avatar.len())
            .into_par_iter()
            .filter_map(|i| {
                if labels[i] == Some(*part) {
                    return Some((i, 1.0));
                }
                if labels[i].is_some() {
                    return None;
                }
                // The excluded limbs fade out with their skin weights (smooth across a joint boundary).
                let s = &avatar.skin[i];
                let on_barred: f64 = s
                    .joints
                    .iter()
                    .zip(s.weights)
                    .filter(|(j, _)| barred.get(**j as usize).copied().unwrap_or(false))
                    .map(|(_, w)| w as f64)
                    .sum();
                let keep = (1.0 - on_barred).clamp(0.0, 1.0);
                if keep <= 0.0 {
                    return None;
                }
                let d =
                    (tree.query(&avatar.gaussians.positions[i]).nearest_one::<SquaredEuclidean<f32>>().execute().distance as f64).sqrt();
                let u = d / radius;
                (u < 1.0).then_some((i, keep * (1.0 - u * u * (3.0 - 2.0 * u))))
            })
            .collect();
    }
    out
}

/// Nav-frame centres of the given Gaussians at every frame, read once: `[frame][slot]`, with `slot_of[i]` the slot
/// of Gaussian `i` (or `usize::MAX`).
pub(super) struct Positions {
    pub(super) slot_of: Vec<usize>,
    pub(super) frames: Vec<Vec<DVec3>>,
}

pub(super) fn read_positions(track: &Track, to_nav: &Similarity, needed: &[usize], path: &Path) -> Result<Positions, RefineError> {
    let mut slot_of = vec![usize::MAX; track.gaussian_count];
    for (s, &i) in needed.iter().enumerate() {
        slot_of[i] = s;
    }
    let frames = (0..track.frame_count)
        .into_par_iter()
        .map(|t| {
            let f = track.frame(t)?;
            needed
                .iter()
                .map(|&i| {
                    let p = DVec3::from(f.means[i].map(f64::from));
                    if p.is_finite() {
                        Ok(to_nav.apply_point(p))
                    } else {
                        Err(RefineError::NotFinite(format!("{}: frame {t}, Gaussian {i} has a non-finite centre", path.display())))
                    }
                })
                .collect::<Result<Vec<_>, _>>()
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Positions { slot_of, frames })
}

/// What a contact Gaussian touches at a frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Touch {
    /// Scene centres within reach: the paper's snap and `d_β` terms.
    Centres,
    /// No centre within reach, but φ's surface is (a floor the capture did not reconstruct, which the navmap
    /// assumes): `φ²` pulls it there.
    Surface,
    /// Out of reach, or inside the scene (the penetration term's).
    Nothing,
}

/// One translation track: Gaussian samples `(slot, weight)` of the contact terms and of the penetration term, and
/// the snap targets per contact frame.
pub(super) struct Problem<'a> {
    pub(super) contact_samples: Vec<usize>,
    pub(super) pen_samples: Vec<(usize, f64)>,
    /// The stride the penetration samples were drawn from (the term's mean is over it).
    pub(super) pen_count: usize,
    /// Per frame: contact, and the snap target of each contact sample.
    pub(super) contact: Vec<bool>,
    pub(super) targets: Vec<Vec<DVec3>>,
    /// Per frame and contact sample: whether the clearance term can be active (near the scene at rest).
    pub(super) near: Vec<Vec<bool>>,
    /// Per contact frame and sample: what the posed Gaussian is pulled to (see [`Touch`]).
    pub(super) touching: Vec<Vec<Touch>>,
    /// Per frame: the scene centres each d_β query of a sample can sum over while its translation stays within
    /// [`HOOD_SLACK`] (see [`SceneProximity::neighbourhood`]).
    pub(super) hoods: Vec<Hoods>,
    pub(super) pos: &'a Positions,
}

/// How far (m) a translation may go from zero before d_β queries leave the cached neighbourhoods for the tree.
pub(super) const HOOD_SLACK: f64 = 0.03;
/// Neighbourhoods with more centres than this are not cached (the tree query is as cheap).
pub(super) const HOOD_CAP: usize = 768;

/// One frame's neighbourhoods: sample `k`'s centres are `items[start[k]..start[k + 1]]`, empty when not cached.
#[derive(Default)]
pub(super) struct Hoods {
    pub(super) start: Vec<u32>,
    pub(super) items: Vec<u32>,
}

impl Hoods {
    fn of(&self, k: usize) -> Option<&[u32]> {
        let (a, b) = (*self.start.get(k)? as usize, *self.start.get(k + 1)? as usize);
        (b > a).then(|| &self.items[a..b])
    }
}

impl Problem<'_> {
    /// d_β at `x`, the posed sample `k` of frame `t` moved by `tr`: over its cached neighbourhood when `tr` is
    /// within the slack, else through the tree. Both sum the same terms.
    fn proximity(&self, t: usize, k: usize, x: DVec3, tr: DVec3, scene: &SceneView) -> crate::proximity::Proximity {
        match self.hoods[t].of(k) {
            Some(items) if tr.length() <= HOOD_SLACK => scene.prox.query_among(x.to_array(), items),
            _ => scene.prox.query(x.to_array()),
        }
    }

    pub(super) fn terms(&self, t: usize, tr: DVec3, scene: &SceneView, p: &RefineParams) -> FrameTerms {
        let mut f = FrameTerms::default();
        let frame = &self.pos.frames[t];
        let nc = self.contact_samples.len().max(1) as f64;
        let (ws, wd) = ((p.lambda_snap / nc).sqrt(), (p.lambda_dist / nc).sqrt());
        for (k, &slot) in self.contact_samples.iter().enumerate() {
            let x = frame[slot] + tr;
            if self.contact[t] {
                match self.touching[t][k] {
                    Touch::Centres => {
                        if ws > 0.0 {
                            f.add_vector((x - self.targets[t][k]) * ws, ws);
                        }
                        let q = self.proximity(t, k, x, tr, scene);
                        f.add(wd * q.value, DVec3::from(q.gradient) * wd);
                    }
                    Touch::Surface => {
                        let (phi, g) = scene.phi(x.to_array());
                        f.add(wd * phi, DVec3::from(g) * wd);
                    }
                    Touch::Nothing => {}
                }
            } else if self.near[t][k] {
                let q = self.proximity(t, k, x, tr, scene);
                if q.value < p.clearance_m {
                    f.add(wd * (p.clearance_m - q.value), -DVec3::from(q.gradient) * wd);
                }
            }
        }
        let np = self.pen_count.max(1) as f64;
        let wp = (p.lambda_pen / np).sqrt();
        if wp > 0.0 {
            for &(slot, w) in &self.pen_samples {
                let x = frame[slot] + tr * w;
                let (phi, g) = scene.phi(x.to_array());
                if phi < 0.0 {
                    f.add(-wp * phi, -DVec3::from(g) * (wp * w));
                }
            }
        }
        f
    }
}

/// The penetration term's samples `(Gaussian, spread weight)` and the size of the stride they were kept from.
pub(super) struct Penetration {
    pub(super) samples: Vec<(usize, f64)>,
    pub(super) count: usize,
}

/// One frame of a [`Problem`]: snap targets, what each sample touches, where the clearance term can act, and the
/// d_β neighbourhoods of the samples that will be queried.
pub(super) struct FrameProblem {
    pub(super) targets: Vec<DVec3>,
    pub(super) touching: Vec<Touch>,
    pub(super) near: Vec<bool>,
    pub(super) hoods: Hoods,
}

/// Build the problem of the contact samples `samples` (Gaussian indices) of part `k`.
pub(super) fn problem<'a>(
    samples: &[usize],
    pen: &Penetration,
    k: usize,
    contacts: &Contacts,
    pos: &'a Positions,
    scene: &SceneView,
    p: &RefineParams,
) -> Problem<'a> {
    let frames = pos.frames.len();
    let contact_samples: Vec<usize> = samples.iter().map(|&i| pos.slot_of[i]).collect();
    let contact: Vec<bool> = (0..frames).map(|t| contacts.frames[t][k]).collect();
    // μ_j(k,t): the scene centre nearest to the Gaussian's posed centre at that frame, and whether it is in reach
    // (bounded searches: a sample far from the scene costs little).
    let reach_contact = p.detect.gate_m + 0.03;
    let reach = p.clearance_m + 0.05;
    let per_frame: Vec<FrameProblem> = (0..frames)
        .into_par_iter()
        .map(|t| {
            let mut fp = FrameProblem { targets: Vec::new(), touching: Vec::new(), near: Vec::new(), hoods: Hoods::default() };
            let mut hood = Vec::new();
            fp.hoods.start.push(0);
            for &slot in &contact_samples {
                let x = pos.frames[t][slot].to_array();
                // The nearest centre's distance of a sample whose d_β the solve will query.
                let queried = if contact[t] {
                    let hit = scene.prox.nearest_within(x, reach_contact).filter(|h| h.1 < reach_contact);
                    // A Gaussian inside the scene is left to the penetration term: d_β is unsigned, and inside a
                    // slab its nearest centres may lie below it.
                    let phi = scene.phi(x).0;
                    let touch = match hit {
                        _ if phi <= -0.01 => Touch::Nothing,
                        Some(_) => Touch::Centres,
                        None if phi < reach_contact => Touch::Surface,
                        None => Touch::Nothing,
                    };
                    fp.targets.push(hit.map_or(DVec3::from(x), |h| DVec3::from(scene.prox.centre(h.0))));
                    fp.touching.push(touch);
                    hit.filter(|_| touch == Touch::Centres).map(|h| h.1)
                } else {
                    let hit = scene.prox.nearest_within(x, reach).filter(|h| h.1 < reach);
                    fp.near.push(hit.is_some());
                    hit.map(|h| h.1)
                };
                if let Some(r1) = queried
                    && scene.prox.neighbourhood(x, r1, HOOD_SLACK, HOOD_CAP, &mut hood)
                {
                    fp.hoods.items.extend_from_slice(&hood);
                }
                fp.hoods.start.push(fp.hoods.items.len() as u32);
            }
            fp
        })
        .collect();
    let (mut targets, mut touching, mut near, mut hoods) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
    for fp in per_frame {
        targets.push(fp.targets);
        touching.push(fp.touching);
        near.push(fp.near);
        hoods.push(fp.hoods);
    }
    let pen_samples = pen.samples.iter().map(|&(i, w)| (pos.slot_of[i], w)).collect();
    Problem { contact_samples, pen_samples, pen_count: pen.count, contact, targets, near, touching, hoods, pos }
}
