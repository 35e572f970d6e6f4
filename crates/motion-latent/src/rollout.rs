//! Autoregressive rollout (`mld/rollout_mld.py`; `dart_motion.md` §1.9): from a seed history, each primitive is
//! sampled (guided DDIM or DDPM) in the current canonical frame, decoded, denormalised, placed in the world, and the
//! last H frames are re-canonicalised (the predicted-joints path) to condition the next. The first primitive also
//! emits its H seed frames, so N primitives give H + F·N frames.

use crate::error::{MotionError, Result};
use glam::{DQuat, DVec3};
use gs_core::linalg::SplitMix64;
use gs_core::motion::Motion;

use crate::diffusion::{Condition, Schedule, ddim, ddpm, normal};
use crate::geometry::{BodyFrame, Layout, Placement, frame_from_features, recanonicalise};
use crate::model::{Denoiser, VaeDecoder};
use crate::seam::SeamBlend;

/// Per-dimension feature normalisation, `x_norm = (x − mean) / std` (no epsilon, as DART).
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    pub fn new(mean: Vec<f32>, std: Vec<f32>) -> Result<Self> {
        if mean.len() != std.len() || mean.is_empty() {
            return Err(MotionError::Shape(format!("mean has {} values and std {}", mean.len(), std.len())));
        }
        if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(MotionError::Invalid(format!("std[{i}] = {} is not a positive number", std[i])));
        }
        Ok(Normalizer { mean, std })
    }

    pub fn normalize(&self, x: &[f64]) -> Vec<f32> {
        let d = self.mean.len();
        x.iter().enumerate().map(|(i, &v)| ((v as f32) - self.mean[i % d]) / self.std[i % d]).collect()
    }

    pub fn denormalize(&self, x: &[f32]) -> Vec<f64> {
        let d = self.mean.len();
        x.iter().enumerate().map(|(i, &v)| (v * self.std[i % d] + self.mean[i % d]) as f64).collect()
    }
}

/// A loaded model: the two networks, the schedule, the normalisation and the body constants.
pub struct MotionModel {
    pub vae: VaeDecoder,
    pub denoiser: Denoiser,
    pub schedule: Schedule,
    pub normalizer: Normalizer,
    pub layout: Layout,
    /// The rest-pose pelvis of the model's body (DART: SMPL-X male, betas 0).
    pub pelvis_delta: DVec3,
    pub fps: f64,
    /// The optional inference-time seam blend of every decoded primitive onto its history ([`crate::seam`]);
    /// `None` places the decoded primitives as they are.
    pub seam: Option<SeamBlend>,
}

/// How each primitive's latent is sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum Sampler {
    /// Deterministic given the start noise.
    Ddim,
    /// Ancestral sampling, seeded.
    Ddpm,
}

/// What to roll out: one text embedding per primitive, the guidance scale, and the seed for the start noises.
pub struct RolloutRequest<'a> {
    pub texts: &'a [Vec<f32>],
    pub guidance: f32,
    pub sampler: Sampler,
    pub seed: u64,
    /// Start noises, one per primitive; drawn from `seed` when `None`.
    pub noises: Option<&'a [Vec<f32>]>,
    /// Keep the rollout on a known floor; `None` places the primitives exactly as the model predicts them.
    pub floor: Option<FloorTracking>,
}

/// Floor tracking for rollouts on a known floor. DART's canonical frames put the origin at the pelvis, so the model
/// never sees its height above the floor: small errors in its predicted vertical motion add up, primitive after
/// primitive, into a figure that floats up or sinks in. After each primitive the lowest joint of the last `window`
/// frames is compared with `contact_height` (the height the lowest joint has when standing, e.g. the seed's) and the
/// difference is fed in as a vertical offset that ramps in over the primitive's new frames and carries on to the
/// later ones. A figure below the contact height is lifted by the whole difference (nothing may go through the
/// floor); one above it is lowered by at most `max_step` metres per primitive (it may be mid-jump). The model's
/// inputs do not change (they are relative to the pelvis); a window longer than a jump keeps jumps and steps.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FloorTracking {
    pub contact_height: f64,
    pub window: usize,
    pub max_step: f64,
}

impl FloorTracking {
    /// Tracking with a 1 s window, lowering at most 3 cm per primitive, at the seed's lowest joint height.
    pub fn for_seed(seed: &[BodyFrame], fps: f64) -> FloorTracking {
        let lowest = seed.iter().flat_map(|f| f.joints.iter().map(|j| j.z)).fold(f64::INFINITY, f64::min);
        FloorTracking {
            contact_height: if lowest.is_finite() { lowest } else { 0.0 },
            window: fps.round().max(1.0) as usize,
            max_step: 0.03,
        }
    }

    /// Shift the `new` last frames of `frames` by a ramp up to the correction and return the correction.
    fn apply(&self, frames: &mut [BodyFrame], new: usize) -> f64 {
        let from = frames.len().saturating_sub(self.window.max(new));
        let lowest = frames[from..].iter().flat_map(|f| f.joints.iter().map(|j| j.z)).fold(f64::INFINITY, f64::min);
        if !lowest.is_finite() || new == 0 {
            return 0.0;
        }
        let c = (self.contact_height - lowest).max(-self.max_step);
        let start = frames.len() - new;
        for (i, f) in frames[start..].iter_mut().enumerate() {
            let dz = c * (i + 1) as f64 / new as f64;
            f.transl.z += dz;
            f.joints.iter_mut().for_each(|j| j.z += dz);
        }
        c
    }
}

/// The world frames of a rollout and the final placement and history (to chain another rollout).
pub struct RolloutResult {
    pub frames: Vec<BodyFrame>,
    pub placement: Placement,
    pub history: Vec<f64>,
}

/// A rollout in progress: the current history (H denormalised canonical frames), its placement in the world, and
/// the world frames so far (empty before the first primitive, which also emits its H history frames).
#[derive(Clone, Debug)]
pub struct RolloutState {
    pub history: Vec<f64>,
    pub placement: Placement,
    pub frames: Vec<BodyFrame>,
}

impl MotionModel {
    /// The state before the first primitive, from `seed_history` placed at `start`.
    pub fn start_state(&self, seed_history: &[f64], start: Placement) -> Result<RolloutState> {
        let (w, h) = (self.layout.width(), self.vae.cfg.history);
        if seed_history.len() != h * w {
            return Err(MotionError::Shape(format!("the seed history has {} values, {h} frames of {w} are needed", seed_history.len())));
        }
        Ok(RolloutState { history: seed_history.to_vec(), placement: start, frames: Vec::new() })
    }

    /// One primitive from `state`: sample from `noise` (DDIM, or DDPM drawing from `rng`), decode, place, track the
    /// floor, re-canonicalise. Returns the denormalised future features.
    pub fn step(
        &self,
        state: &mut RolloutState,
        text: &[f32],
        noise: &[f32],
        guidance: f32,
        ddpm_rng: Option<&mut SplitMix64>,
        floor: Option<&FloorTracking>,
    ) -> Vec<f64> {
        let history_norm = self.normalizer.normalize(&state.history);
        let c = Condition { history: &history_norm, text, guidance };
        let x0 = match ddpm_rng {
            None => ddim(&self.denoiser, &self.schedule, noise, &c).0,
            Some(rng) => ddpm(&self.denoiser, &self.schedule, noise, &c, rng),
        };
        let future = self.normalizer.denormalize(&self.vae.decode(&x0, &history_norm));
        self.advance(state, future, floor)
    }

    /// [`MotionModel::step`] (DDIM) for many rollouts at once: every denoiser pass and the decoder run as one batch
    /// over all of them (`texts` and `noises` one per state), so each weight panel is read once per pass for the
    /// whole batch. Each state ends as [`MotionModel::step`] would leave it from the same noise.
    pub fn step_many(
        &self,
        states: &mut [RolloutState],
        texts: &[&[f32]],
        noises: &[Vec<f32>],
        guidance: f32,
        floor: Option<&FloorTracking>,
    ) -> Vec<Vec<f64>> {
        let norms: Vec<Vec<f32>> = states.iter().map(|s| self.normalizer.normalize(&s.history)).collect();
        let conds: Vec<Condition> = norms.iter().zip(texts).map(|(h, t)| Condition { history: h, text: t, guidance }).collect();
        let x0 = crate::diffusion::ddim_many(&self.denoiser, &self.schedule, noises, &conds);
        let inputs: Vec<(&[f32], &[f32])> = x0.iter().zip(&norms).map(|(z, h)| (&z[..], &h[..])).collect();
        let decoded = self.vae.decode_many(&inputs);
        states.iter_mut().zip(decoded).map(|(s, d)| self.advance(s, self.normalizer.denormalize(&d), floor)).collect()
    }

    /// Place a decoded primitive (denormalised `future` features) after `state`: the world frames (with the seam
    /// blend when on), floor tracking, and the next re-canonicalised history. Returns `future`.
    fn advance(&self, state: &mut RolloutState, future: Vec<f64>, floor: Option<&FloorTracking>) -> Vec<f64> {
        self.advance_traced(state, future, floor).0
    }

    /// [`Self::advance`], also returning what [`crate::snippet`]'s reverse pass needs: the placement the
    /// re-canonicalisation started from (the primitive's own, its translation moved by the floor tracking and the
    /// held feet) and the held shift (in the primitive's frame).
    pub(crate) fn advance_traced(
        &self,
        state: &mut RolloutState,
        future: Vec<f64>,
        floor: Option<&FloorTracking>,
    ) -> (Vec<f64>, Placement, DVec3) {
        let (w, h, f) = (self.layout.width(), self.vae.cfg.history, self.vae.cfg.future);
        // What is shown: the decoding, or with the seam blend its first frames faded onto the history; the model's
        // next history is always the decoding itself.
        let mut shown = None;
        let mut held = DVec3::ZERO;
        if let Some(blend) = &self.seam {
            let mut rows = future.clone();
            held = blend.apply(&state.history, &mut rows, self.layout).held;
            shown = Some(rows);
        }
        let mut window = std::mem::take(&mut state.history);
        let first = state.frames.is_empty();
        if first {
            for fr in window.chunks_exact(w) {
                state.frames.push(state.placement.to_world(&frame_from_features(fr, self.layout)));
            }
        }
        for fr in shown.as_deref().unwrap_or(&future).chunks_exact(w) {
            state.frames.push(state.placement.to_world(&frame_from_features(fr, self.layout)));
        }
        window.extend_from_slice(&future);
        if let Some(floor) = floor {
            state.placement.translation.z += floor.apply(&mut state.frames, f);
        }
        state.placement.translation += state.placement.rotation * held;
        let last = &window[window.len() - h * w..];
        let before = state.placement;
        let (next, _, _, next_place) = recanonicalise(last, self.layout, &state.placement);
        state.history = next;
        state.placement = next_place;
        (future, before, held)
    }

    /// Roll out from `seed_history` (H denormalised canonical frames) placed at `start`.
    pub fn rollout(&self, seed_history: &[f64], start: Placement, req: &RolloutRequest) -> Result<RolloutResult> {
        let mut state = self.start_state(seed_history, start)?;
        let latent = self.vae.cfg.latent_tokens * self.vae.cfg.latent_width;
        if let Some(n) = req.noises
            && (n.len() != req.texts.len() || n.iter().any(|v| v.len() != latent))
        {
            return Err(MotionError::Shape(format!("need {} start noises of {latent} values", req.texts.len())));
        }
        let mut rng = SplitMix64::new(req.seed);
        state.frames.reserve(self.vae.cfg.history + self.vae.cfg.future * req.texts.len());
        for (k, text) in req.texts.iter().enumerate() {
            let noise = match req.noises {
                Some(n) => n[k].clone(),
                None => normal(&mut rng, latent),
            };
            let ddpm_rng = (req.sampler == Sampler::Ddpm).then_some(&mut rng);
            self.step(&mut state, text, &noise, req.guidance, ddpm_rng, req.floor.as_ref());
        }
        Ok(RolloutResult { frames: state.frames, placement: state.placement, history: state.history })
    }
}

/// How [`MotionModel::generate`] samples a motion.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GenerateOptions {
    /// Seed of the start noises (and of DDPM).
    pub seed: u64,
    pub guidance: f32,
    pub sampler: Sampler,
    /// Keep the figure on the seed's floor height ([`FloorTracking::for_seed`]).
    pub floor_tracking: bool,
}

impl MotionModel {
    /// Roll the model out from the seed frames, one text embedding per primitive, into a motion of the 22 SMPL-X
    /// body joints (SMPL names and parents, gender `male` as DART's body).
    pub fn generate(&self, texts: &[Vec<f32>], seed: &[BodyFrame], opts: &GenerateOptions) -> Result<Motion> {
        let (seed_features, start) = crate::geometry::features_from_frames(seed, self.layout, self.pelvis_delta)?;
        let floor = opts.floor_tracking.then(|| FloorTracking::for_seed(seed, self.fps));
        let req = RolloutRequest { texts, guidance: opts.guidance, sampler: opts.sampler, seed: opts.seed, noises: None, floor };
        let result = self.rollout(&seed_features, start, &req)?;
        Ok(body_motion(&result.frames, self.fps))
    }
}

/// World frames of the 22 body joints as a motion with SMPL's joint names and parents.
pub fn body_motion(frames: &[BodyFrame], fps: f64) -> Motion {
    use gs_core::motion::{BODY_JOINTS, SMPL_JOINTS, SMPL_PARENTS};
    let names = SMPL_JOINTS[..BODY_JOINTS].iter().map(|s| s.to_string()).collect();
    frames_to_motion(frames, names, SMPL_PARENTS[..BODY_JOINTS].to_vec(), fps, "male")
}

/// The first 3 frames of the 22-joint motion with world joints at `path`, as a model's seed history.
pub fn read_seed(path: &std::path::Path) -> Result<Vec<BodyFrame>> {
    let m = Motion::read(path, |_| None)?;
    let j = m.joint_count();
    if j != gs_core::motion::BODY_JOINTS {
        return Err(MotionError::file(path, format!("the seed motion has {j} joints; a DART seed needs the 22 SMPL-X body joints")));
    }
    if m.joints.is_none() {
        return Err(MotionError::file(path, "the seed motion has no `joints` array"));
    }
    if m.frame_count() < 3 {
        return Err(MotionError::file(path, format!("the seed motion has {} frames; 3 are needed", m.frame_count())));
    }
    let mut frames = crate::geometry::frames_from_motion(&m, Layout::DART).map_err(|e| e.in_file(path))?;
    frames.truncate(3);
    Ok(frames)
}

/// World frames as `motion.npz` (axis-angle poses, root first; `trans` = the body model's translation parameter;
/// world joints).
pub fn frames_to_motion(frames: &[BodyFrame], joint_names: Vec<String>, parents: Vec<i32>, fps: f64, gender: &str) -> Motion {
    let aa = |m: &glam::DMat3| {
        let (axis, angle) = DQuat::from_mat3(m).normalize().to_axis_angle();
        (axis * angle).to_array()
    };
    let mut poses = Vec::new();
    let mut joints = Vec::new();
    for fr in frames {
        poses.push(aa(&fr.global_orient));
        poses.extend(fr.body_pose.iter().map(aa));
        joints.extend(fr.joints.iter().map(|j| j.to_array()));
    }
    Motion {
        fps,
        joint_names,
        parents: Some(parents),
        poses,
        trans: frames.iter().map(|f| f.transl.to_array()).collect(),
        betas: vec![0.0; 10],
        gender: gender.into(),
        joints: Some(joints),
        contacts: None,
        actions: None,
        steps: None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use glam::DMat3;

    fn frame(z: f64) -> BodyFrame {
        BodyFrame {
            transl: DVec3::new(0.0, 0.0, z + 0.9),
            global_orient: DMat3::IDENTITY,
            body_pose: vec![],
            joints: vec![DVec3::new(0.0, 0.0, z)],
        }
    }

    #[test]
    fn floor_tracking_lifts_in_full_and_lowers_by_a_bounded_ramp() {
        let floor = FloorTracking { contact_height: 0.0, window: 4, max_step: 0.03 };
        // Floating 10 cm: the 4 new frames ramp down to a 3 cm correction; the older frames stay.
        let mut frames: Vec<BodyFrame> = (0..8).map(|_| frame(0.1)).collect();
        let c = floor.apply(&mut frames, 4);
        assert!((c + 0.03).abs() < 1e-12);
        let z: Vec<f64> = frames.iter().map(|f| f.joints[0].z).collect();
        for (k, want) in [0.1, 0.1, 0.1, 0.1, 0.0925, 0.085, 0.0775, 0.07].iter().enumerate() {
            assert!((z[k] - want).abs() < 1e-12, "{z:?}");
            assert!((frames[k].transl.z - 0.9 - want).abs() < 1e-12);
        }
        // A jump inside the window, with the feet on the floor before it: no correction.
        let mut frames: Vec<BodyFrame> = [0.0, 0.0, 0.2, 0.3, 0.2].iter().map(|&z| frame(z)).collect();
        assert_eq!(floor.apply(&mut frames, 3), 0.0);
        // Sunk 1 cm: lifted by exactly 1 cm; sunk 10 cm: lifted by all 10 (the floor bounds only the lowering).
        let mut frames: Vec<BodyFrame> = (0..4).map(|_| frame(-0.01)).collect();
        assert!((floor.apply(&mut frames, 4) - 0.01).abs() < 1e-12);
        assert!((frames[3].joints[0].z).abs() < 1e-12);
        let mut frames: Vec<BodyFrame> = (0..4).map(|_| frame(-0.1)).collect();
        assert!((floor.apply(&mut frames, 4) - 0.1).abs() < 1e-12);
        assert!((frames[3].joints[0].z).abs() < 1e-12 && (frames[1].joints[0].z + 0.05).abs() < 1e-12);
    }
}
