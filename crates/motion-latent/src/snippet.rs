//! Reverse mode through a snippet of K chained primitives, and Adam on all their start noises at once: AHA's
//! transition optimisation (Sec. 3.2, "optimise all start noises of the snippet jointly") over the rollout of
//! [`crate::rollout`], where each primitive's history is the previous one's decoding re-canonicalised.
//!
//! Forward, primitive `k` samples from noise `z_k` with the normalised history `h_k`, decodes future features `f_k`
//! (denormalised), places its joints in the world by its placement `P_k = (R_k, t_k)`, `W_k = R_k·p_k + t_k`, and
//! hands on `h_{k+1}, P_{k+1} = recanon(last H rows of [h_k; f_k], P̃_k)`, where `P̃_k` is `P_k` with the floor
//! tracking's vertical correction and the seam blend's held-feet shift added to its translation (exactly as
//! [`crate::rollout::MotionModel::step`] does, so the forward pass is the rollout's). Reverse, from `∂L/∂W_k`:
//!
//! - `∂L/∂f_k` = `R_kᵀ ∂L/∂W_k` in the joint slots, plus the re-canonicalisation's pull-back of `∂L/∂h_{k+1}`
//!   and `∂L/∂P_{k+1}` ([`crate::geometry::recanonicalise_backward`]: the local frame itself depends on the first
//!   history row's pelvis and hips);
//! - `∂L/∂P_k` = `Σ ∂L/∂W_k·p_kᵀ`, `Σ ∂L/∂W_k` plus what `P_{k+1}` pulls back;
//! - `∂L/∂z_k` and `∂L/∂h_k` by [`crate::grad::PrimitiveGrad::backward_inputs`] (DDIM, both guidance branches, the
//!   decoder).
//!
//! Constants of the reverse pass: the floor tracking's correction (a clamped minimum over a window of frames) and
//! the held-feet shift (a threshold on foot speed) are taken as they came out of the forward pass; both are
//! piecewise constant in the noises except where their thresholds switch. `tests/scene.rs` checks the whole
//! snippet's gradient against central differences of a float64 chain on DART's tiny checkpoint.

use glam::{DMat3, DVec3};

use crate::diffusion::Condition;
use crate::geometry::{Placement, RecanonGrad, recanonicalise_backward};
use crate::grad::{PrimitiveGrad, PrimitiveTape, world_joints};
use crate::rollout::{FloorTracking, MotionModel, RolloutState};

/// The model and its reverse passes.
pub struct SnippetGrad<'m> {
    model: &'m MotionModel,
    grad: PrimitiveGrad<'m>,
}

/// One primitive of a forward pass.
struct Link {
    tape: PrimitiveTape,
    /// The denormalised history it started from and the future it decoded.
    history: Vec<f64>,
    future: Vec<f64>,
    /// Its placement, and the one the re-canonicalisation started from with the held shift in it.
    place: Placement,
    before: Placement,
    held: DVec3,
}

/// A forward pass: the world joints `[F·J·3]` of each primitive (its raw decoding, as [`crate::scene`]'s losses see
/// one primitive) and what the reverse pass needs.
pub struct SnippetPass {
    pub joints: Vec<Vec<f32>>,
    links: Vec<Link>,
}

impl<'m> SnippetGrad<'m> {
    pub fn new(model: &'m MotionModel) -> Self {
        SnippetGrad { model, grad: PrimitiveGrad::new(&model.denoiser, &model.vae, &model.schedule) }
    }

    /// Roll `noises` out from `start` (text `texts[k]` for primitive `k`), keeping the tapes. `start` is not changed;
    /// the pass works on a copy holding only the frames the floor tracking looks back on.
    pub fn forward(
        &self,
        start: &RolloutState,
        texts: &[&[f32]],
        noises: &[Vec<f32>],
        guidance: f32,
        floor: Option<&FloorTracking>,
    ) -> SnippetPass {
        let m = self.model;
        let keep = floor.map_or(0, |f| f.window.max(m.vae.cfg.future));
        let tail = start.frames.len().saturating_sub(keep);
        let mut state = RolloutState { history: start.history.clone(), placement: start.placement, frames: start.frames[tail..].to_vec() };
        let (mut joints, mut links) = (Vec::with_capacity(noises.len()), Vec::with_capacity(noises.len()));
        for (z, text) in noises.iter().zip(texts) {
            let history_norm = m.normalizer.normalize(&state.history);
            let cond = Condition { history: &history_norm, text, guidance };
            let (features, tape) = self.grad.forward(std::slice::from_ref(z), std::slice::from_ref(&cond));
            let place = state.placement;
            joints.push(world_joints(&features[0], &m.normalizer, m.layout, &rows(&place.rotation), place.translation));
            let history = state.history.clone();
            let future = m.normalizer.denormalize(&features[0]);
            let (future, before, held) = m.advance_traced(&mut state, future, floor);
            links.push(Link { tape, history, future, place, before, held });
        }
        SnippetPass { joints, links }
    }

    /// `∂L/∂z_k` for every primitive from `∂L/∂W_k` (world joints, as [`SnippetPass::joints`]).
    pub fn backward(&self, pass: &SnippetPass, d_joints: &[Vec<f32>]) -> Vec<Vec<f32>> {
        let m = self.model;
        let (w, h, nj) = (m.layout.width(), m.vae.cfg.history, m.layout.joints);
        let jp = m.layout.joints_pos();
        let mut dz = vec![Vec::new(); pass.links.len()];
        // What the primitive after this one pulls back onto its history and placement.
        let mut g_hist = vec![0.0f64; h * w];
        let (mut g_rot, mut g_trans) = (DMat3::ZERO, DVec3::ZERO);
        for (k, link) in pass.links.iter().enumerate().rev() {
            let nf = link.future.len() / w;
            let mut g_future = vec![0.0f64; link.future.len()];
            let mut g_history = vec![0.0f64; link.history.len()];
            // The re-canonicalisation of the window's last H rows (the last primitive's next history is unused).
            if k + 1 < pass.links.len() {
                let window: Vec<f64> = link.history.iter().chain(&link.future).copied().collect();
                let from = window.len() - h * w;
                let g = RecanonGrad { history: &g_hist, rotation: g_rot, translation: g_trans };
                let (g_rows, g_r, g_t) = recanonicalise_backward(&window[from..], m.layout, &link.before, &g);
                for (i, v) in g_rows.into_iter().enumerate() {
                    let at = from + i;
                    if at < link.history.len() {
                        g_history[at] += v;
                    } else {
                        g_future[at - link.history.len()] += v;
                    }
                }
                // P̃ = (R, t + floor + R·held).
                (g_rot, g_trans) = (g_r + outer(g_t, link.held), g_t);
            } else {
                (g_rot, g_trans) = (DMat3::ZERO, DVec3::ZERO);
            }
            // W = R·p + t on the raw decoding's joints.
            let rt = link.place.rotation.transpose();
            for f in 0..nf {
                for j in 0..nj {
                    let gw = &d_joints[k][(f * nj + j) * 3..(f * nj + j) * 3 + 3];
                    let gw = DVec3::new(gw[0] as f64, gw[1] as f64, gw[2] as f64);
                    let at = f * w + jp.start + 3 * j;
                    let p = DVec3::new(link.future[at], link.future[at + 1], link.future[at + 2]);
                    g_rot += outer(gw, p);
                    g_trans += gw;
                    let gp = rt * gw;
                    g_future[at] += gp.x;
                    g_future[at + 1] += gp.y;
                    g_future[at + 2] += gp.z;
                }
            }
            // Through the networks, in normalised units.
            let std = &m.normalizer.std;
            let d_norm: Vec<f32> = g_future.iter().enumerate().map(|(i, v)| (*v * std[i % w] as f64) as f32).collect();
            let (gz, gh) = self.grad.backward_inputs(&link.tape, &[d_norm]).swap_remove(0);
            dz[k] = gz;
            for (i, v) in gh.iter().enumerate() {
                g_history[i] += *v as f64 / std[i % w] as f64;
            }
            g_hist = g_history;
        }
        dz
    }
}

/// A rotation as the row-major 9 values [`world_joints`] takes.
pub(crate) fn rows(r: &DMat3) -> [f64; 9] {
    [r.x_axis.x, r.y_axis.x, r.z_axis.x, r.x_axis.y, r.y_axis.y, r.z_axis.y, r.x_axis.z, r.y_axis.z, r.z_axis.z]
}

/// `a·bᵀ`.
fn outer(a: DVec3, b: DVec3) -> DMat3 {
    DMat3::from_cols(a * b.x, a * b.y, a * b.z)
}
