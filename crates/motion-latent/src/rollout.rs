//! Autoregressive rollout (`mld/rollout_mld.py`; `dart_motion.md` §1.9): from a seed history, each primitive is
//! sampled (guided DDIM or DDPM) in the current canonical frame, decoded, denormalised, placed in the world, and the
//! last H frames are re-canonicalised (the predicted-joints path) to condition the next. The first primitive also
//! emits its H seed frames, so N primitives give H + F·N frames.

use glam::{DQuat, DVec3};
use gs_core::linalg::SplitMix64;
use gs_core::motion::Motion;

use crate::diffusion::{Condition, Schedule, ddim, ddpm, normal};
use crate::geometry::{BodyFrame, Layout, Placement, frame_from_features, recanonicalise};
use crate::model::{Denoiser, VaeDecoder};

/// Per-dimension feature normalisation, `x_norm = (x − mean) / std` (no epsilon, as DART).
#[derive(Clone, Debug, PartialEq)]
pub struct Normalizer {
    pub mean: Vec<f32>,
    pub std: Vec<f32>,
}

impl Normalizer {
    pub fn new(mean: Vec<f32>, std: Vec<f32>) -> Result<Self, String> {
        if mean.len() != std.len() || mean.is_empty() {
            return Err(format!("mean has {} values and std {}", mean.len(), std.len()));
        }
        if let Some(i) = std.iter().position(|s| !(s.is_finite() && *s > 0.0)) {
            return Err(format!("std[{i}] = {} is not a positive number", std[i]));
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
}

/// How each primitive's latent is sampled.
#[derive(Clone, Copy, Debug, PartialEq)]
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
}

/// The world frames of a rollout and the final placement and history (to chain another rollout).
pub struct RolloutResult {
    pub frames: Vec<BodyFrame>,
    pub placement: Placement,
    pub history: Vec<f64>,
}

impl MotionModel {
    /// Roll out from `seed_history` (H denormalised canonical frames) placed at `start`.
    pub fn rollout(&self, seed_history: &[f64], start: Placement, req: &RolloutRequest) -> Result<RolloutResult, String> {
        let (w, h, f) = (self.layout.width(), self.vae.cfg.history, self.vae.cfg.future);
        if seed_history.len() != h * w {
            return Err(format!("the seed history has {} values, {h} frames of {w} are needed", seed_history.len()));
        }
        let latent = self.vae.cfg.latent_tokens * self.vae.cfg.latent_width;
        if let Some(n) = req.noises
            && (n.len() != req.texts.len() || n.iter().any(|v| v.len() != latent))
        {
            return Err(format!("need {} start noises of {latent} values", req.texts.len()));
        }
        let mut rng = SplitMix64::new(req.seed);
        let mut placement = start;
        let mut history = seed_history.to_vec();
        let mut frames = Vec::with_capacity(h + f * req.texts.len());
        for (k, text) in req.texts.iter().enumerate() {
            let history_norm = self.normalizer.normalize(&history);
            let noise = match req.noises {
                Some(n) => n[k].clone(),
                None => normal(&mut rng, latent),
            };
            let c = Condition { history: &history_norm, text, guidance: req.guidance };
            let x0 = match req.sampler {
                Sampler::Ddim => ddim(&self.denoiser, &self.schedule, &noise, &c).0,
                Sampler::Ddpm => ddpm(&self.denoiser, &self.schedule, &noise, &c, &mut rng),
            };
            let future = self.normalizer.denormalize(&self.vae.decode(&x0, &history_norm));
            let mut window = history.clone();
            window.extend_from_slice(&future);
            let emit = if k == 0 { &window[..] } else { &future[..] };
            for fr in emit.chunks_exact(w) {
                frames.push(placement.to_world(&frame_from_features(fr, self.layout)));
            }
            let last = &window[window.len() - h * w..];
            let (next, _, _, next_place) = recanonicalise(last, self.layout, &placement);
            history = next;
            placement = next_place;
        }
        Ok(RolloutResult { frames, placement, history })
    }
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
    }
}
