//! Contact detection from joint kinematics (AHA Sec. 3.3): per contact joint `c` of a part, with `v = p_t − p_{t−1}`
//! and `a = v_t − v_{t−1}` (here in m/s and m/s², z up in the nav frame), the joint is in contact when
//!
//! `|v^z| < τ_v  ∧  a^z < τ_a  ∧  e_t < e_max  ∧  e_t − e_low < g`,   `e_t = h(p_t) − h₀`
//!
//! The first two are the paper's rule: not moving vertically, and not accelerating upward (lifting off). The other
//! two are the height gate added here. `h` is the scene's signed distance at the joint (the navmap's φ, whose floor
//! is exact; the height z where the map has no volume) and `h₀` the joint's height above the part's surface at rest
//! (the ankle sits about 8 cm above the sole), so `e_t` is how far the part is from touching. Without a gate the
//! apex of every swing — where the vertical velocity is zero too — and a hand held still in the air would count as
//! contacts. The absolute gate `e_max` (15 cm) rules out parts nowhere near the scene (hands at the hips while
//! walking); the relative gate keeps only frames within `g` (5 cm) of the lowest the part gets while still in this
//! motion (`e_low`, the 20th percentile of `e_t` over the frames that pass the kinematic rule, so one close pass by
//! an object does not set it), which separates stance from swing whether the whole motion floats or
//! sinks by a few centimetres — what refinement is for — or, as the default model's walks do, plants its feet a
//! few centimetres above the floor. A part is in contact when all of its joints are (a sole when both ankle and
//! foot are down, not at heel strike or toe-off alone: one translation cannot set a tilted sole flat); runs shorter than
//! [`DetectParams::min_frames`] are dropped and gaps of one frame closed.

use gs_avatar::parts::{ContactPart, PARTS};

/// The thresholds of the rule (defaults measured on the shipped CMU walks; see the crate notes).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DetectParams {
    /// τ_v: vertical speed below which a joint is still, m/s.
    pub tau_v: f64,
    /// τ_a: upward acceleration below which a joint is not lifting off, m/s².
    pub tau_a: f64,
    /// g: how far above the lowest it gets in the motion (metres) a part may be and still be in contact.
    pub gate_m: f64,
    /// e_max: how far from touching (metres) a part may be at all and still be in contact.
    pub max_height_m: f64,
    /// Shortest contact kept, frames.
    pub min_frames: usize,
}

impl Default for DetectParams {
    fn default() -> Self {
        DetectParams { tau_v: 0.15, tau_a: 3.0, gate_m: 0.05, max_height_m: 0.15, min_frames: 3 }
    }
}

/// Per frame, which parts are in contact (the columns of `motion.npz`'s `contacts`, in [`PARTS`] order).
#[derive(Clone, Debug, PartialEq)]
pub struct Contacts {
    pub frames: Vec<[bool; 5]>,
}

impl Contacts {
    pub fn frame_count(&self) -> usize {
        self.frames.len()
    }

    pub fn is_contact(&self, t: usize, part: ContactPart) -> bool {
        PARTS.iter().position(|&p| p == part).is_some_and(|k| self.frames.get(t).is_some_and(|f| f[k]))
    }

    /// As `motion.npz` stores them: `[T, 5]` of 0/1.
    pub fn to_columns(&self) -> (usize, Vec<f64>) {
        (PARTS.len(), self.frames.iter().flat_map(|f| f.map(|c| c as u8 as f64)).collect())
    }

    /// From `motion.npz`'s `contacts` (`[T, 5]`, nonzero = contact); `None` when there are not 5 columns.
    pub fn from_columns(columns: usize, values: &[f64]) -> Option<Contacts> {
        (columns == PARTS.len())
            .then(|| Contacts { frames: values.chunks_exact(5).map(|c| [0, 1, 2, 3, 4].map(|k| c[k] != 0.0)).collect() })
    }

    /// Lay the given entries of `motion.npz`'s `contacts` (`[T, 5]`) over these: a non-negative value sets the
    /// entry (nonzero = contact), a negative one ("not given") keeps what is here (detected).
    pub fn overlay(&mut self, values: &[f64]) {
        for (f, row) in self.frames.iter_mut().zip(values.chunks_exact(5)) {
            for k in 0..5 {
                if row[k] >= 0.0 {
                    f[k] = row[k] != 0.0;
                }
            }
        }
    }

    /// Frames in contact of each part.
    pub fn counts(&self) -> [usize; 5] {
        let mut n = [0usize; 5];
        for f in &self.frames {
            for k in 0..5 {
                n[k] += f[k] as usize;
            }
        }
        n
    }
}

/// One part's contact joints (indices into the motion's joints) and their rest heights above the part's surface.
#[derive(Clone, Debug, PartialEq)]
pub struct PartJoints {
    pub part: ContactPart,
    pub joints: Vec<(usize, f64)>,
}

/// Detect contacts in `joints` (`[T, J]` world positions, nav frame) at `fps`; `height(p)` is the scene's signed
/// distance at `p` (see the module notes).
pub fn detect(
    joints: &[[f64; 3]],
    nj: usize,
    fps: f64,
    parts: &[PartJoints],
    height: &dyn Fn([f64; 3]) -> f64,
    params: &DetectParams,
) -> Contacts {
    let t_count = joints.len() / nj.max(1);
    let mut frames = vec![[false; 5]; t_count];
    let z = |t: usize, j: usize| joints[t * nj + j][2];
    for pj in parts {
        let Some(k) = PARTS.iter().position(|&p| p == pj.part) else { continue };
        // How far from touching each joint is, per frame; whether it passes the kinematic rule; and the lowest it
        // gets while still (the 20th percentile over the frames that pass it, so one close pass by an object
        // does not set the reference).
        let above: Vec<Vec<f64>> =
            pj.joints.iter().map(|&(j, rest)| (0..t_count).map(|t| height(joints[t * nj + j]) - rest).collect()).collect();
        let still: Vec<Vec<bool>> = pj
            .joints
            .iter()
            .map(|&(j, _)| {
                (0..t_count)
                    .map(|t| {
                        if t_count < 3 {
                            return false;
                        }
                        // Backward differences; the first frames use the first available ones.
                        let t1 = t.max(1);
                        let t2 = t.max(2);
                        let v = (z(t1, j) - z(t1 - 1, j)) * fps;
                        let v_prev = (z(t2 - 1, j) - z(t2 - 2, j)) * fps;
                        let a = ((z(t2, j) - z(t2 - 1, j)) * fps - v_prev) * fps;
                        v.abs() < params.tau_v && a < params.tau_a
                    })
                    .collect()
            })
            .collect();
        let low: Vec<f64> = above
            .iter()
            .zip(&still)
            .map(|(e, s)| {
                let mut v: Vec<f64> = e.iter().zip(s).filter(|(_, s)| **s).map(|(e, _)| *e).collect();
                v.sort_by(f64::total_cmp);
                v.get(v.len() / 5).copied().unwrap_or(0.0)
            })
            .collect();
        let mut on = vec![false; t_count];
        for (t, slot) in on.iter_mut().enumerate() {
            *slot = !pj.joints.is_empty()
                && (0..pj.joints.len()).all(|c| {
                    let e = above[c][t];
                    still[c][t] && e < params.max_height_m && e - low[c] < params.gate_m
                });
        }
        clean(&mut on, params.min_frames);
        for (f, c) in frames.iter_mut().zip(on) {
            f[k] = c;
        }
    }
    Contacts { frames }
}

/// Close one-frame gaps, then drop runs shorter than `min_frames`.
fn clean(on: &mut [bool], min_frames: usize) {
    for t in 1..on.len().saturating_sub(1) {
        if !on[t] && on[t - 1] && on[t + 1] {
            on[t] = true;
        }
    }
    let mut t = 0;
    while t < on.len() {
        if on[t] {
            let s = t;
            while t < on.len() && on[t] {
                t += 1;
            }
            if t - s < min_frames {
                on[s..t].fill(false);
            }
        } else {
            t += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stepping_ankle_is_in_contact_on_the_ground_and_not_in_the_air() {
        // 30 fps: 10 frames planted at the rest height 0.08, 10 frames of a swing up to 0.2 m, 10 frames planted.
        let fps = 30.0;
        let mut joints = Vec::new();
        for t in 0..30 {
            let z = if (10..20).contains(&t) { 0.08 + 0.12 * (std::f64::consts::PI * (t - 9) as f64 / 11.0).sin() } else { 0.08 };
            joints.push([0.0, 0.0, z]);
        }
        let parts = [PartJoints { part: ContactPart::LeftSole, joints: vec![(0, 0.08)] }];
        let c = detect(&joints, 1, fps, &parts, &|p| p[2], &DetectParams::default());
        let on: Vec<bool> = (0..30).map(|t| c.is_contact(t, ContactPart::LeftSole)).collect();
        assert!(on[2..9].iter().all(|&x| x) && on[22..].iter().all(|&x| x), "{on:?}");
        assert!(on[12..18].iter().all(|&x| !x), "{on:?}");
        assert!(!c.is_contact(5, ContactPart::Seat));
        // Floating 4 cm, the same steps are found; 20 cm above the ground nothing is (the height gates).
        let lifted = |dz: f64| -> Vec<[f64; 3]> { joints.iter().map(|p| [p[0], p[1], p[2] + dz]).collect() };
        let floating = detect(&lifted(0.04), 1, fps, &parts, &|p| p[2], &DetectParams::default());
        assert_eq!(floating, c);
        let high = detect(&lifted(0.2), 1, fps, &parts, &|p| p[2], &DetectParams::default());
        assert_eq!(high.counts()[0], 0);
        let c = floating;
        // Round trip through motion.npz's columns.
        let (cols, v) = c.to_columns();
        assert_eq!(Contacts::from_columns(cols, &v), Some(c));
        assert_eq!(Contacts::from_columns(4, &[0.0; 8]), None);
        // Given entries override, negative ones keep the detected contacts.
        let mut d = Contacts { frames: vec![[true, false, false, true, false], [false, true, true, false, false]] };
        d.overlay(&[-1.0, -1.0, 1.0, 0.0, -1.0, -1.0, -1.0, 0.0, -1.0, 1.0]);
        assert_eq!(d.frames, [[true, false, true, false, false], [false, true, false, false, true]]);
    }
}
