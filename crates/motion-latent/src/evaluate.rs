//! `aha evaluate-model`: a model against held-out real clips.
//!
//! 1. Rollouts: every label of the model's prompt table is rolled out from the standing seed for a few seconds
//!    with several seeds; the [`crate::quality`] figures (skating, DART skate, penetration, lowest joint, jerk,
//!    speed) of the generated motions are set beside those of the held-out clips of the same label.
//!    The seam figures ([`crate::quality`]) put the joint speed and jerk across primitive seams beside those within
//!    primitives, for the generated motion and for the real clips cut at the same stride.
//! 2. Single primitives: from the held-out clips' real histories (stride 4, frame labels), the feet of the real
//!    future, of the VAE's reconstruction (encoder μ → decoder) and of one guided DDIM sample — which separates what
//!    the VAE cannot represent from denoiser error and rollout drift.

use std::collections::BTreeMap;

use gs_core::linalg::SplitMix64;
use gs_core::motion::Motion;

use crate::diffusion::{Condition, ddim_many, normal};
use crate::error::Result;
use crate::geometry::BodyFrame;
use crate::model::VaeEncoder;
use crate::prompts::PromptTable;
use crate::quality::{PLANTED_SPEED, PrimitiveFeet, Quality, mean, mean_feet, primitive_feet, quality};
use crate::rollout::{GenerateOptions, MotionModel, Sampler};
use crate::store::ModelFiles;
use crate::trainer::{FUTURE, HISTORY};

/// The foot joints the quality figures look at (SMPL left and right foot).
pub const FEET: [usize; 2] = [10, 11];
/// The row of the tables that averages every label.
pub const ALL: &str = "all";

/// One held-out clip: its motion (22 joints with world `joints`), its clip label and its per-frame labels.
pub struct ReferenceClip {
    pub motion: Motion,
    pub label: String,
    pub frame_labels: Vec<usize>,
}

/// How the rollouts are made.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvaluationOptions {
    /// Rollouts per label (seeds 0..seeds).
    pub seeds: u64,
    pub seconds: f64,
    pub guidance: f32,
    pub floor_tracking: bool,
    /// Rest heights of the [`FEET`] joints on the model's body (the skating ratio's contact height is above them).
    pub feet_rest_heights: [f64; 2],
}

/// Generated against real figures of one label (`real` is `None` for a label without held-out clips).
#[derive(Clone, Debug, PartialEq)]
pub struct LabelFigures {
    pub label: String,
    pub generated: Quality,
    pub real: Option<Quality>,
}

/// The feet of single primitives of one label: real future, VAE reconstruction, denoiser sample.
#[derive(Clone, Debug, PartialEq)]
pub struct PrimitiveFigures {
    pub label: String,
    pub primitives: usize,
    pub real: PrimitiveFeet,
    pub vae: PrimitiveFeet,
    pub denoiser: PrimitiveFeet,
}

/// Both tables, per label of the labels file and for [`ALL`].
#[derive(Clone, Debug, PartialEq)]
pub struct ModelEvaluation {
    pub rollouts: Vec<LabelFigures>,
    pub primitives: Vec<PrimitiveFigures>,
}

/// The figures of a motion's world joints.
pub fn motion_quality(m: &Motion, feet_rest_heights: [f64; 2]) -> Quality {
    let joints = m.joints.as_deref().unwrap_or_default();
    quality(joints, m.joint_count(), m.fps, &FEET, &feet_rest_heights, 0)
}

/// Evaluate `files` (built as `model`) with its prompt `table`, from the `seed` frames, against the held-out
/// `clips`, for the labels of the labels file (`labels`, whose order the frame labels index).
pub fn evaluate_model(
    files: &ModelFiles,
    model: &MotionModel,
    table: &PromptTable,
    seed: &[BodyFrame],
    labels: &[String],
    clips: &[ReferenceClip],
    opts: &EvaluationOptions,
) -> Result<ModelEvaluation> {
    let mut real: BTreeMap<String, Vec<Quality>> = BTreeMap::new();
    for c in clips {
        let q = motion_quality(&c.motion, opts.feet_rest_heights);
        real.entry(c.label.clone()).or_default().push(q);
        real.entry(ALL.into()).or_default().push(q);
    }
    let prims = ((opts.seconds * model.fps).ceil() as usize).saturating_sub(HISTORY).div_ceil(FUTURE).max(1);
    let mut generated: BTreeMap<String, Vec<Quality>> = BTreeMap::new();
    for label in table.prompts.keys() {
        let texts = vec![table.embedding(label)?; prims];
        for s in 0..opts.seeds {
            let how = GenerateOptions { seed: s, guidance: opts.guidance, sampler: Sampler::Ddim, floor_tracking: opts.floor_tracking };
            let q = motion_quality(&model.generate(&texts, seed, &how)?, opts.feet_rest_heights);
            generated.entry(label.clone()).or_default().push(q);
            generated.entry(ALL.into()).or_default().push(q);
        }
    }
    let rollouts = labels
        .iter()
        .map(String::as_str)
        .chain([ALL])
        .map(|label| LabelFigures {
            label: label.into(),
            generated: mean(generated.get(label).map(Vec::as_slice).unwrap_or_default()),
            real: real.get(label).map(|r| mean(r)),
        })
        .collect();
    let primitives = primitive_figures(files, model, table, labels, clips, opts.guidance)?;
    Ok(ModelEvaluation { rollouts, primitives })
}

/// The feet of single primitives from the held-out clips' real histories, per label (see the module notes); each
/// denoiser sample is seeded by the primitive's index.
fn primitive_figures(
    files: &ModelFiles,
    model: &MotionModel,
    table: &PromptTable,
    labels: &[String],
    clips: &[ReferenceClip],
    guidance: f32,
) -> Result<Vec<PrimitiveFigures>> {
    let layout = model.layout;
    let (h, f) = (model.vae.cfg.history, model.vae.cfg.future);
    let pairs: Vec<(Motion, Vec<usize>)> = clips.iter().map(|c| (c.motion.clone(), c.frame_labels.clone())).collect();
    let ds = crate::train::primitives(&pairs, layout, model.pelvis_delta, h, f, 4)?;
    let encoder = VaeEncoder::load(&files.vae, files.vae_cfg)?;
    let latent_std = files.vae.get("latent_std").and_then(|t| t.data.first().copied()).unwrap_or(1.0);
    let embeddings: Vec<Vec<f32>> = labels.iter().map(|l| table.embedding(l).unwrap_or_default()).collect();
    let w = layout.width();
    let mut figures: BTreeMap<String, [Vec<PrimitiveFeet>; 3]> = BTreeMap::new();
    let mut rng = SplitMix64::new(0);
    let latent = model.vae.cfg.latent_tokens * model.vae.cfg.latent_width;
    let idx: Vec<usize> = (0..ds.len()).filter(|&i| embeddings[ds.labels[i]].len() == model.denoiser.cfg.clip_dim).collect();
    for chunk in idx.chunks(64) {
        let norm: Vec<Vec<f32>> = chunk
            .iter()
            .map(|&i| {
                let x: Vec<f64> = ds.features[i * (h + f) * w..(i + 1) * (h + f) * w].iter().map(|&v| v as f64).collect();
                model.normalizer.normalize(&x)
            })
            .collect();
        let pairs: Vec<(&[f32], &[f32])> = norm.iter().map(|x| x.split_at(h * w)).collect();
        let mus: Vec<Vec<f32>> =
            encoder.encode_many(&pairs).into_iter().map(|(mu, _)| mu.iter().map(|v| v / latent_std).collect()).collect();
        let noises: Vec<Vec<f32>> = chunk.iter().map(|_| normal(&mut rng, latent)).collect();
        let conds: Vec<Condition> = chunk
            .iter()
            .zip(&pairs)
            .map(|(&i, (hist, _))| Condition { history: hist, text: &embeddings[ds.labels[i]], guidance })
            .collect();
        let sampled = ddim_many(&model.denoiser, &model.schedule, &noises, &conds);
        let decode = |zs: &[Vec<f32>]| {
            let inputs: Vec<(&[f32], &[f32])> = zs.iter().zip(&pairs).map(|(z, (hist, _))| (&z[..], *hist)).collect();
            model.vae.decode_many(&inputs)
        };
        let (recs, samples) = (decode(&mus), decode(&sampled));
        for (k, &i) in chunk.iter().enumerate() {
            let real: Vec<f64> = ds.features[(i * (h + f) + h - 1) * w..(i + 1) * (h + f) * w].iter().map(|&v| v as f64).collect();
            let (last, real) = real.split_at(w);
            let figs = [
                primitive_feet(last, real, layout, &FEET, model.fps),
                primitive_feet(last, &model.normalizer.denormalize(&recs[k]), layout, &FEET, model.fps),
                primitive_feet(last, &model.normalizer.denormalize(&samples[k]), layout, &FEET, model.fps),
            ];
            for label in [labels[ds.labels[i]].as_str(), ALL] {
                let e = figures.entry(label.into()).or_default();
                for (list, fig) in e.iter_mut().zip(figs) {
                    list.push(fig);
                }
            }
        }
    }
    Ok(labels
        .iter()
        .map(String::as_str)
        .chain([ALL])
        .filter_map(|label| {
            let lists = figures.get(label)?;
            Some(PrimitiveFigures {
                label: label.into(),
                primitives: lists[0].len(),
                real: mean_feet(&lists[0]),
                vae: mean_feet(&lists[1]),
                denoiser: mean_feet(&lists[2]),
            })
        })
        .collect())
}

impl ModelEvaluation {
    /// The two tables of `aha evaluate-model`, in markdown.
    pub fn markdown(&self) -> String {
        use std::fmt::Write;
        let e = self;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "| label | skating ratio gen / real | DART skate gen / real (m/s) | penetration mean gen / real (m) | max gen / real (m) | lowest joint gen / real (m) | jerk gen / real (m/s³) | speed gen / real (m/s) | pelvis height gen / real (m) | seam / within joint speed gen / real (m/s) | seam / interior jerk gen / real (m/s³) |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|---|---|---|---|---|");
        for row in &e.rollouts {
            let (g, r) = (&row.generated, row.real.as_ref());
            let rr = |f: fn(&Quality) -> f64, d: usize| r.map_or("–".to_string(), |r| format!("{:.d$}", f(r)));
            let _ = writeln!(
                out,
                "| {} | {:.3} / {} | {:.3} / {} | {:.4} / {} | {:.3} / {} | {:.3} / {} | {:.1} / {} | {:.2} / {} | {:.2}-{:.2} / {} | {:.2}/{:.2} / {} | {:.0}/{:.0} / {} |",
                row.label,
                g.skating_ratio,
                rr(|q| q.skating_ratio, 3),
                g.dart_skate,
                rr(|q| q.dart_skate, 3),
                g.penetration_mean,
                rr(|q| q.penetration_mean, 4),
                g.penetration_max,
                rr(|q| q.penetration_max, 3),
                g.lowest_mean,
                rr(|q| q.lowest_mean, 3),
                g.jerk,
                rr(|q| q.jerk, 1),
                g.speed,
                rr(|q| q.speed, 2),
                g.pelvis_min,
                g.pelvis_max,
                r.map_or("–".to_string(), |r| format!("{:.2}-{:.2}", r.pelvis_min, r.pelvis_max)),
                g.seam_speed,
                g.within_speed,
                r.map_or("–".to_string(), |r| format!("{:.2}/{:.2}", r.seam_speed, r.within_speed)),
                g.seam_jerk,
                g.interior_jerk,
                r.map_or("–".to_string(), |r| format!("{:.0}/{:.0}", r.seam_jerk, r.interior_jerk))
            );
        }
        out.push('\n');
        let _ = writeln!(
            out,
            "One primitive from the held-out clips' real histories (feet {}, {}; planted = slower than {PLANTED_SPEED} m/s):",
            FEET[0], FEET[1]
        );
        out.push('\n');
        let _ = writeln!(
            out,
            "| label | primitives | feet planted real / VAE / denoiser | foot speed real / VAE / denoiser (m/s) | pelvis speed real / VAE / denoiser (m/s) | joint speed at the seam / within, real / VAE / denoiser (m/s) |"
        );
        let _ = writeln!(out, "|---|---|---|---|---|---|");
        for p in &e.primitives {
            let (r, v, d) = (&p.real, &p.vae, &p.denoiser);
            let _ = writeln!(
                out,
                "| {} | {} | {:.3} / {:.3} / {:.3} | {:.2} / {:.2} / {:.2} | {:.2} / {:.2} / {:.2} | {:.2}/{:.2} / {:.2}/{:.2} / {:.2}/{:.2} |",
                p.label,
                p.primitives,
                r.planted,
                v.planted,
                d.planted,
                r.foot_speed,
                v.foot_speed,
                d.foot_speed,
                r.pelvis_speed,
                v.pelvis_speed,
                d.pelvis_speed,
                r.seam_speed,
                r.joint_speed,
                v.seam_speed,
                v.joint_speed,
                d.seam_speed,
                d.joint_speed
            );
        }
        out
    }

    /// The figures as JSON: per label `{"generated": {...}, "real": {...} | null}`, and under `primitives` per label
    /// `{"primitives": n, "real": {...}, "vae": {...}, "denoiser": {...}}`.
    pub fn to_json(&self) -> serde_json::Value {
        let q = |q: &Quality| {
            serde_json::json!({"skating_ratio": q.skating_ratio, "dart_skate": q.dart_skate, "penetration_mean": q.penetration_mean,
                "penetration_max": q.penetration_max, "lowest_mean": q.lowest_mean, "jerk": q.jerk, "speed": q.speed, "pelvis_min": q.pelvis_min, "pelvis_max": q.pelvis_max,
                "seam_speed": q.seam_speed, "within_speed": q.within_speed, "seam_jerk": q.seam_jerk, "interior_jerk": q.interior_jerk, "frames": q.frames})
        };
        let p = |p: &PrimitiveFeet| serde_json::json!({"planted": p.planted, "foot_speed": p.foot_speed, "pelvis_speed": p.pelvis_speed, "seam_speed": p.seam_speed, "joint_speed": p.joint_speed});
        let mut json = serde_json::Map::new();
        for r in &self.rollouts {
            json.insert(
                r.label.clone(),
                serde_json::json!({"generated": q(&r.generated), "real": r.real.as_ref().map_or(serde_json::Value::Null, q)}),
            );
        }
        let prims: serde_json::Map<String, serde_json::Value> = self
            .primitives
            .iter()
            .map(|r| {
                (
                    r.label.clone(),
                    serde_json::json!({"primitives": r.primitives, "real": p(&r.real), "vae": p(&r.vae), "denoiser": p(&r.denoiser)}),
                )
            })
            .collect();
        json.insert("primitives".into(), serde_json::Value::Object(prims));
        serde_json::Value::Object(json)
    }
}
