//! The refinement itself (AHA Sec. 3.3): per contact part and frame, small translations of human Gaussians so
//! contacts touch the scene and nothing penetrates it, never touching the body mesh. For a Gaussian `k` of a part
//! at frame `t`, with `x` its posed centre in the nav frame and `T` its translation, the paper's energy is
//!
//! `λ_s δ ‖x + T − μ_j(k,t)‖² + λ_d ψ(x + T, δ) + λ_r ‖T‖²,   ψ = d_β² at contact (δ = 1), max(0, r − d_β)² elsewhere`
//!
//! plus `λ_t Σ_t ‖T_t − T_{t−1}‖²`. `μ_j(k,t)` is the scene centre nearest to the Gaussian's posed centre at frame
//! `t`; the snap applies at contact frames only (elsewhere it would pull a swinging foot down). (Holding `μ_j` for a
//! whole contact would also counter sliding, but pins a skating foot to where it was: tried, it tore the default
//! model's walks by pulling feet 15 cm back.) Added here: a penetration
//! term `λ_p max(0, −φ)²` on the navmap's φ (exact floor, voxelised objects) for every Gaussian that moves, so a
//! sunk part comes out whole.
//!
//! Two modes:
//! - [`Mode::Paper`]: every contact Gaussian has its own `T_{k,t}`; nothing else moves (a foot's sole can tear
//!   from the rest of the shoe).
//! - [`Mode::Spread`] (the default): each part has one `T_{p,t}`, solved on a sample of its Gaussians, and spreads
//!   to its neighbours with a smooth falloff in canonical space, `w = 1 − smoothstep(d/R)`, off the limbs it must
//!   not drag (a sole's zone leaves the other leg alone), so the foot moves as a whole. The penetration term counts
//!   only the neighbours with `w ≥` [`PEN_MIN_WEIGHT`] (½): what the part's translation moves by less than half of
//!   it, freeing it would take more than twice its depth of motion of the whole part (a knee at the seat's edge
//!   lifted a foot 24 cm).
//!
//! At a contact frame only the Gaussians whose posed centre has a scene centre within `g + 3 cm` (the detection
//! gate plus a margin) and lies outside the scene (φ > −1 cm) are pulled to it: the touching part of a seat or of a
//! tilted sole, not a hand resting on a thigh; a Gaussian inside the scene is the penetration term's, since `d_β`
//! is unsigned (inside a seat's slab its nearest centres may be the slab's underside). Where no centre is in reach
//! but φ's surface is — a floor the capture did not reconstruct and the navmap assumes — `λ_d φ²` takes the place
//! of `d_β²` (an addition to the paper, whose scenes have their floors).
//! Both solve with [`crate::solve::gauss_newton`] (block-tridiagonal over frames) to a step tolerance. Each sample's
//! d_β neighbourhood at each frame is gathered once before the solve (every centre within `r₁ + Δ + 2·3 cm`), so
//! while a translation stays within 3 cm the solver's queries sum the same terms as the tree query without
//! traversing the tree ([`crate::proximity::SceneProximity::neighbourhood`]); beyond that they use the tree.
//!
//! Here: the parameters, inputs and report, and the driver (contacts, parts, solve per part, apply); the problem each
//! solve minimises is built in `refine/problem.rs`.

use std::path::Path;
use std::time::Instant;

use glam::DVec3;
use gs_avatar::avatar::Avatar;
use gs_avatar::parts::{ContactPart, PARTS};
use gs_core::motion::Motion;
use gs_core::{GaussianCloud, Similarity, Track};
use navmap::NavMap;
use rayon::prelude::*;

use crate::apply::{Moves, Pass, measure_frames, write_and_measure};
use crate::detect::{Contacts, DetectParams, PartJoints, detect};
use crate::error::RefineError;
use crate::metrics::TrackMetrics;
use crate::proximity::SceneProximity;
use crate::solve::{SolveOptions, gauss_newton};

mod problem;
use problem::{Penetration, problem, read_positions, spread_weights};

/// How translations are shared (see the module notes).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// One translation per part, spread to its neighbours with a smooth falloff.
    Spread,
    /// One translation per contact Gaussian, as the paper.
    Paper,
}

/// Every parameter, with its default; recorded in the output's metadata.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct RefineParams {
    pub mode: Mode,
    /// β of `d_β`, 1/m.
    pub beta: f64,
    /// Truncation tolerance of the `d_β` sum, metres.
    pub proximity_tol_m: f64,
    /// r: the clearance non-contact Gaussians keep from the scene centres, metres.
    pub clearance_m: f64,
    pub lambda_snap: f64,
    pub lambda_dist: f64,
    /// λ_p of the penetration term on φ.
    pub lambda_pen: f64,
    pub solve: SolveOptions,
    pub detect: DetectParams,
    /// R, the spread falloff radius in canonical space, metres.
    pub spread_radius_m: f64,
    /// Gaussians per part the spread solve evaluates (a deterministic stride).
    pub samples_per_part: usize,
    /// Metrics: Gaussians deeper than this inside the scene penetrate, metres.
    pub penetration_tol_m: f64,
}

impl Default for RefineParams {
    fn default() -> Self {
        RefineParams {
            mode: Mode::Spread,
            beta: 400.0,
            proximity_tol_m: 1e-4,
            clearance_m: 0.01,
            lambda_snap: 1.0,
            lambda_dist: 1.0,
            lambda_pen: 100.0,
            solve: SolveOptions::default(),
            detect: DetectParams::default(),
            spread_radius_m: 0.4,
            samples_per_part: 64,
            penetration_tol_m: 0.01,
        }
    }
}

impl RefineParams {
    pub fn validate(&self) -> Result<(), RefineError> {
        let positive = [
            ("--beta", self.beta),
            ("--spread-radius", self.spread_radius_m),
            ("--step-tol", self.solve.step_tol),
            ("--lambda-reg", self.solve.lambda_reg),
            ("proximity tolerance", self.proximity_tol_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(RefineError::Parameter(format!("{name} must be a positive number, not {v}")));
            }
        }
        let non_negative = [
            ("--clearance", self.clearance_m),
            ("--lambda-snap", self.lambda_snap),
            ("--lambda-dist", self.lambda_dist),
            ("--lambda-pen", self.lambda_pen),
            ("--lambda-smooth", self.solve.lambda_smooth),
            ("--tau-v", self.detect.tau_v),
            ("--gate", self.detect.gate_m),
            ("--max-contact-height", self.detect.max_height_m),
            ("--penetration-tol", self.penetration_tol_m),
        ];
        for (name, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(RefineError::Parameter(format!("{name} must be zero or positive, not {v}")));
            }
        }
        if !self.detect.tau_a.is_finite() {
            return Err(RefineError::Parameter(format!("--tau-a must be a number, not {}", self.detect.tau_a)));
        }
        if self.samples_per_part == 0 || self.solve.max_iterations == 0 {
            return Err(RefineError::Parameter("--samples and --max-iterations must be positive".into()));
        }
        Ok(())
    }
}

/// The files a refinement reads, for messages and the output's recorded inputs.
#[derive(Clone, Copy, Debug)]
pub struct InputPaths<'a> {
    pub track: &'a Path,
    pub motion: &'a Path,
    pub avatar: &'a Path,
    pub scene: &'a Path,
    pub navmap: &'a Path,
}

/// Everything a refinement reads, loaded.
pub struct Inputs<'a> {
    pub track: &'a Track,
    pub avatar: &'a Avatar,
    pub motion: &'a Motion,
    pub scene: &'a GaussianCloud,
    pub navmap: &'a NavMap,
    pub paths: InputPaths<'a>,
}

/// How one solve went.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct PartSolve {
    pub part: String,
    /// The Gaussians solved for (spread: the part's samples; paper: each member, summed).
    pub gaussians: usize,
    pub iterations: usize,
    pub converged: bool,
    pub energy_start: f64,
    pub energy_end: f64,
    /// The largest translation of the part over frames, metres.
    pub max_translation_m: f64,
}

/// Time of each phase, seconds.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct Timings {
    pub scene_filter_s: f64,
    pub kd_tree_s: f64,
    pub contacts_s: f64,
    pub read_s: f64,
    pub solve_s: f64,
    pub write_and_metrics_s: f64,
    pub total_s: f64,
}

/// What a refinement did, and the metrics of its input and output.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Report {
    pub params: RefineParams,
    pub mode: Mode,
    /// Whether the contacts were detected (`false`: taken from the motion's `contacts`).
    pub contacts_detected: bool,
    pub contact_frames: std::collections::BTreeMap<String, usize>,
    pub part_gaussians: std::collections::BTreeMap<String, usize>,
    pub scene_gaussians: usize,
    pub solves: Vec<PartSolve>,
    pub before: TrackMetrics,
    pub after: TrackMetrics,
    pub timings: Timings,
}

impl Report {
    /// A few lines for people: the contacts, the solves and the headline metrics before and after.
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let r = self;
        let mut out = String::new();
        let _ = writeln!(
            out,
            "contacts {} ({}); {} scene Gaussians",
            if r.contacts_detected { "detected" } else { "from the motion" },
            r.contact_frames.iter().map(|(p, n)| format!("{p} {n} frames")).collect::<Vec<_>>().join(", "),
            r.scene_gaussians
        );
        for s in &r.solves {
            let _ = writeln!(
                out,
                "{}: {} Gaussians, {} iterations{}, largest translation {:.1} mm",
                s.part,
                s.gaussians,
                s.iterations,
                if s.converged { "" } else { " (not converged)" },
                s.max_translation_m * 1e3
            );
        }
        let (b, a) = (&r.before, &r.after);
        let _ = writeln!(out, "                     posed -> refined");
        let _ = writeln!(out, "penetration share    {:.4} -> {:.4}", b.penetration_share, a.penetration_share);
        let _ = writeln!(out, "contact distance     {:.4} -> {:.4} m (median)", b.contact_distance_median_m, a.contact_distance_median_m);
        let _ = writeln!(out, "contact sliding      {:.3} -> {:.3} m/s (mean)", b.sliding_speed_mean_m_s, a.sliding_speed_mean_m_s);
        let _ = writeln!(out, "tearing              {:.3} -> {:.3} (largest stretch)", b.tearing_max_stretch, a.tearing_max_stretch);
        out
    }
}

/// The scene as refinement sees it: its proximity kernel, φ, and the frame conversions.
pub(crate) struct SceneView<'a> {
    pub(crate) prox: SceneProximity,
    pub(crate) navmap: &'a NavMap,
    pub(crate) to_nav: Similarity,
}

impl SceneView<'_> {
    /// φ and its gradient at nav `p`; the floor height `z` where the navmap has no volume.
    pub(crate) fn phi(&self, p: [f64; 3]) -> (f64, [f64; 3]) {
        self.navmap.phi(p).unwrap_or((p[2], [0.0, 0.0, 1.0]))
    }

    /// A nav-frame displacement as a scene-frame one.
    pub(crate) fn to_scene(&self, d: DVec3) -> DVec3 {
        self.to_nav.rotation.inverse() * d / self.to_nav.scale
    }
}

/// The navmap must have been built from this scene (when it records its inputs); `scene_hash` is the scene's
/// [`gs_core::artifact::hash_file`].
fn check_navmap_scene(paths: &InputPaths, scene_hash: &str) -> Result<(), RefineError> {
    let a = gs_core::Artifact::open(paths.navmap)?;
    let Some(inputs) = a.metadata.get("inputs").and_then(|s| serde_json::from_str::<serde_json::Map<String, serde_json::Value>>(s).ok())
    else {
        return Ok(());
    };
    if inputs.is_empty() {
        return Ok(());
    }
    if inputs.values().any(|v| v.as_str() == Some(scene_hash)) {
        return Ok(());
    }
    let built: Vec<String> = inputs.keys().cloned().collect();
    Err(RefineError::Mismatch {
        path: paths.navmap.into(),
        why: format!(
            "it was built from {}, not from {} (their contents differ); build the navmap of this scene",
            built.join(", "),
            paths.scene.display()
        ),
    })
}

/// The checks that need no computation: counts, frames, frame rates, parameters, the navmap's scene.
fn validate(inputs: &Inputs, params: &RefineParams) -> Result<(), RefineError> {
    params.validate()?;
    let (t, a, m) = (inputs.track, inputs.avatar, inputs.motion);
    let mismatch = |path: &Path, why: String| Err(RefineError::Mismatch { path: path.into(), why });
    if t.gaussian_count != a.len() {
        return mismatch(
            inputs.paths.track,
            format!("the track has {} Gaussians, but the avatar {} has {}", t.gaussian_count, inputs.paths.avatar.display(), a.len()),
        );
    }
    if t.frame_count == 0 {
        return mismatch(inputs.paths.track, "the track has no frames".into());
    }
    if m.frame_count() < t.frame_count {
        return mismatch(
            inputs.paths.motion,
            format!("the motion has {} frames, fewer than the track's {}", m.frame_count(), t.frame_count),
        );
    }
    if (m.fps - t.fps).abs() > 1e-6 * t.fps {
        return mismatch(inputs.paths.motion, format!("the motion runs at {} fps and the track at {}", m.fps, t.fps));
    }
    if m.joints.is_none() && m.contacts.is_none() {
        return mismatch(inputs.paths.motion, "the motion has neither world `joints` (to detect contacts) nor `contacts`".into());
    }
    Ok(())
}

/// The content hashes of the five inputs (track, motion, avatar, scene, navmap), in that order, computed in
/// parallel: the output records them, and the scene's is checked against the navmap's.
fn input_hashes(paths: &InputPaths) -> Result<Vec<(std::path::PathBuf, String)>, RefineError> {
    let list = [paths.track, paths.motion, paths.avatar, paths.scene, paths.navmap];
    list.par_iter()
        .map(|p| {
            gs_core::artifact::hash_file(p)
                .map(|h| (p.to_path_buf(), h))
                .map_err(|e| RefineError::Mismatch { path: p.to_path_buf(), why: format!("cannot read it: {e}") })
        })
        .collect()
}

/// Per part, the avatar's Gaussians in it.
fn members(parts: &[Option<ContactPart>]) -> [Vec<usize>; 5] {
    let mut m: [Vec<usize>; 5] = Default::default();
    for (i, p) in parts.iter().enumerate() {
        if let Some(k) = p.and_then(|p| PARTS.iter().position(|&q| q == p)) {
            m[k].push(i);
        }
    }
    m
}

/// Gaussians per part whose `d_β` the metrics sample at each contact frame.
const METRIC_SAMPLES: usize = 48;

/// Spread neighbours that a part's translation moves by less than this share of it are left out of its
/// penetration term: freeing a Gaussian moved by `w·T` takes `T = depth / w`, so a knee pressing into a seat's
/// front edge at `w` = 0.25 lifted the whole foot 24 cm in the demo's sitting (frames 491-504; the sole itself was
/// clear). What a part's small translation cannot free is the motion's to avoid.
pub const PEN_MIN_WEIGHT: f64 = 0.5;

/// Every `len / n`-th index of `v` (at most `n`), deterministic.
fn stride_sample(v: &[usize], n: usize) -> Vec<usize> {
    if v.len() <= n {
        return v.to_vec();
    }
    (0..n).map(|k| v[k * v.len() / n]).collect()
}

/// The contacts: the motion's own `contacts`, else detected from its joints. A negative value in `contacts` means
/// "not given" (the motion stage writes the contacts its transitions intend — the pelvis on a seat, a hand at its
/// reach point — and leaves the soles to detection): those entries are detected.
fn contacts(inputs: &Inputs, parts: &[Vec<usize>; 5], scene: &SceneView, params: &RefineParams) -> Result<(Contacts, bool), RefineError> {
    let (m, a) = (inputs.motion, inputs.avatar);
    let mut given = None;
    if let Some((cols, values)) = &m.contacts {
        let c = Contacts::from_columns(*cols, values).ok_or_else(|| RefineError::Mismatch {
            path: inputs.paths.motion.into(),
            why: format!("`contacts` has {cols} columns; 5 are expected (left_sole, right_sole, seat, left_palm, right_palm)"),
        })?;
        if values.iter().all(|v| *v >= 0.0) {
            return Ok((c, false));
        }
        given = Some(values);
    }
    let joints = m.joints.as_deref().unwrap_or_default();
    let canonical = |i: usize| DVec3::from(a.gaussians.positions[i].map(f64::from));
    let part_joints: Vec<PartJoints> = PARTS
        .iter()
        .zip(parts)
        .filter(|(_, ms)| !ms.is_empty())
        .map(|(&part, ms)| {
            let joints = part
                .contact_joints()
                .iter()
                .filter_map(|name| {
                    let mj = m.joint_names.iter().position(|n| n == name)?;
                    let aj = a.joint_names.iter().position(|n| n == name)?;
                    // The joint's height above the part: its distance to the nearest part Gaussian at rest.
                    let rest = ms.iter().map(|&i| (canonical(i) - a.rest_joints[aj]).length()).fold(f64::INFINITY, f64::min);
                    Some((mj, rest))
                })
                .collect();
            PartJoints { part, joints }
        })
        .collect();
    let height = |p: [f64; 3]| scene.phi(p).0;
    let mut detected = detect(joints, m.joint_count(), m.fps, &part_joints, &height, &params.detect);
    if let Some(values) = given {
        detected.overlay(values);
    }
    Ok((detected, true))
}

/// Refine `inputs` and write the refined track to `out`; returns the report with both tracks' metrics.
pub fn refine(inputs: &Inputs, params: &RefineParams, out: &Path) -> Result<Report, RefineError> {
    std::thread::scope(|scope| {
        // Hashing the inputs (hundreds of MB for a long track) overlaps the solve.
        let hashes = scope.spawn(|| input_hashes(&inputs.paths));
        let join = move || hashes.join().unwrap_or_else(|_| Err(RefineError::Parameter("hashing the inputs failed".into())));
        refine_with(inputs, params, out, join)
    })
}

fn refine_with(
    inputs: &Inputs,
    params: &RefineParams,
    out: &Path,
    hashes: impl FnOnce() -> Result<Vec<(std::path::PathBuf, String)>, RefineError>,
) -> Result<Report, RefineError> {
    let start = Instant::now();
    validate(inputs, params)?;
    let mut timings = Timings::default();
    let (avatar, track) = (inputs.avatar, inputs.track);
    let labels = avatar.contact_parts().ok_or_else(|| RefineError::Mismatch {
        path: inputs.paths.avatar.into(),
        why: "the avatar's skeleton lacks the joints the contact-part rules need (ankles, hips, head or neck)".into(),
    })?;
    let parts = members(&labels);
    let (scene, [filter_s, tree_s]) = scene_view(inputs, params)?;
    timings.scene_filter_s = filter_s;
    timings.kd_tree_s = tree_s;
    let clock = Instant::now();
    let (contacts, detected) = contacts(inputs, &parts, &scene, params)?;
    timings.contacts_s = clock.elapsed().as_secs_f64();
    let frames = track.frame_count;
    // What to read, and what moves.
    let clock = Instant::now();
    let weights = match params.mode {
        Mode::Spread => spread_weights(avatar, &parts, &labels, params.spread_radius_m),
        Mode::Paper => parts.clone().map(|m| m.into_iter().map(|i| (i, 1.0)).collect()),
    };
    let contact_samples: [Vec<usize>; 5] = match params.mode {
        Mode::Spread => parts.clone().map(|m| stride_sample(&m, params.samples_per_part)),
        Mode::Paper => parts.clone(),
    };
    // The penetration samples: a stride over the whole zone, of which those the part moves by less than
    // PEN_MIN_WEIGHT of its translation are dropped; the term stays a mean over the whole stride.
    let pens: [Penetration; 5] = weights.clone().map(|w| {
        let idx: Vec<usize> = (0..w.len()).collect();
        let stride = stride_sample(&idx, 4 * params.samples_per_part);
        Penetration { count: stride.len(), samples: stride.into_iter().map(|k| w[k]).filter(|s| s.1 >= PEN_MIN_WEIGHT).collect() }
    });
    let metric_samples: [Vec<usize>; 5] = parts.clone().map(|m| stride_sample(&m, METRIC_SAMPLES));
    let mut needed: Vec<usize> =
        contact_samples.iter().flatten().copied().chain(pens.iter().flat_map(|p| &p.samples).map(|p| p.0)).collect();
    needed.sort_unstable();
    needed.dedup();
    let pos = read_positions(track, &scene.to_nav, &needed, inputs.paths.track)?;
    timings.read_s = clock.elapsed().as_secs_f64();
    // Solve.
    let clock = Instant::now();
    let mut solves = Vec::new();
    let mut moves = Moves { spread: Vec::new(), part_tracks: Default::default(), own: Vec::new() };
    for (k, part) in PARTS.iter().enumerate() {
        if parts[k].is_empty() {
            continue;
        }
        match params.mode {
            Mode::Spread => {
                let pr = problem(&contact_samples[k], &pens[k], k, &contacts, &pos, &scene, params);
                let eval = |t: usize, tr: DVec3| pr.terms(t, tr, &scene, params);
                let s = gauss_newton(vec![DVec3::ZERO; frames], &eval, &params.solve, true);
                check_finite(&s.translations, part)?;
                solves.push(PartSolve {
                    part: part.name().into(),
                    gaussians: contact_samples[k].len(),
                    iterations: s.iterations,
                    converged: s.converged,
                    energy_start: s.energy_start,
                    energy_end: s.energy_end,
                    max_translation_m: s.translations.iter().map(|v| v.length()).fold(0.0, f64::max),
                });
                moves.part_tracks[k] = s.translations;
                moves.spread.extend(weights[k].iter().map(|&(i, w)| (i, w, k)));
            }
            Mode::Paper => {
                let results: Vec<(usize, crate::solve::Solution)> = parts[k]
                    .par_iter()
                    .map(|&i| {
                        let pen = Penetration { samples: vec![(i, 1.0)], count: 1 };
                        let pr = problem(&[i], &pen, k, &contacts, &pos, &scene, params);
                        let eval = |t: usize, tr: DVec3| pr.terms(t, tr, &scene, params);
                        (i, gauss_newton(vec![DVec3::ZERO; frames], &eval, &params.solve, false))
                    })
                    .collect();
                let mut summary = PartSolve {
                    part: part.name().into(),
                    gaussians: results.len(),
                    iterations: 0,
                    converged: true,
                    energy_start: 0.0,
                    energy_end: 0.0,
                    max_translation_m: 0.0,
                };
                for (i, s) in results {
                    check_finite(&s.translations, part)?;
                    summary.iterations = summary.iterations.max(s.iterations);
                    summary.converged &= s.converged;
                    summary.energy_start += s.energy_start;
                    summary.energy_end += s.energy_end;
                    summary.max_translation_m = s.translations.iter().map(|v| v.length()).fold(summary.max_translation_m, f64::max);
                    moves.own.push((i, s.translations));
                }
                solves.push(summary);
            }
        }
    }
    timings.solve_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let zone: Vec<bool> = {
        let mut z = vec![false; avatar.len()];
        for &(i, ..) in &moves.spread {
            z[i] = true;
        }
        for (i, _) in &moves.own {
            z[*i] = true;
        }
        z
    };
    let hashes = hashes()?;
    check_navmap_scene(&inputs.paths, &hashes[3].1)?;
    let pass =
        Pass { inputs, scene: &scene, moves: &moves, zone: &zone, contacts: &contacts, parts: &parts, samples: &metric_samples, params };
    let (before, after) = write_and_measure(&pass, &hashes, out)?;
    timings.write_and_metrics_s = clock.elapsed().as_secs_f64();
    timings.total_s = start.elapsed().as_secs_f64();
    let names = |v: [usize; 5]| PARTS.iter().zip(v).map(|(p, n)| (p.name().to_string(), n)).collect();
    let counts = contacts.counts();
    let frames_counted: [usize; 5] = [0, 1, 2, 3, 4].map(|k| counts[k].min(frames));
    Ok(Report {
        params: params.clone(),
        mode: params.mode,
        contacts_detected: detected,
        contact_frames: names(frames_counted),
        part_gaussians: names(parts.clone().map(|m| m.len())),
        scene_gaussians: scene.prox.len(),
        solves,
        before,
        after,
        timings,
    })
}

fn check_finite(tr: &[DVec3], part: &ContactPart) -> Result<(), RefineError> {
    if tr.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(RefineError::NotFinite(format!("the {} solve produced non-finite translations", part.name())))
    }
}

/// The scene as the navmap filtered it, in the nav frame, indexed for `d_β`; with the seconds the filters and the
/// k-d tree took.
fn scene_view<'a>(inputs: &Inputs<'a>, params: &RefineParams) -> Result<(SceneView<'a>, [f64; 2]), RefineError> {
    let clock = Instant::now();
    let kept = navmap::pipeline::filter_floaters(inputs.scene, &inputs.navmap.params)?;
    let to_nav = inputs.navmap.scene_to_nav;
    let centres: Vec<[f32; 3]> = kept
        .keep
        .par_iter()
        .map(|&i| {
            let p = inputs.scene.positions[i as usize];
            to_nav.apply_point(DVec3::new(p[0] as f64, p[1] as f64, p[2] as f64)).as_vec3().to_array()
        })
        .collect();
    let filter_s = clock.elapsed().as_secs_f64();
    let clock = Instant::now();
    let prox = SceneProximity::new(centres, params.beta, params.proximity_tol_m)?;
    Ok((SceneView { prox, navmap: inputs.navmap, to_nav }, [filter_s, clock.elapsed().as_secs_f64()]))
}

/// The contacts a refinement of `inputs` uses: the motion's own, or detected (see [`crate::detect`]).
pub fn contacts_for(inputs: &Inputs, params: &RefineParams) -> Result<Contacts, RefineError> {
    validate(inputs, params)?;
    check_navmap_scene(&inputs.paths, &gs_core::artifact::hash_file(inputs.paths.scene).map_err(RefineError::Write)?)?;
    let labels = inputs.avatar.contact_parts().unwrap_or_else(|| vec![None; inputs.avatar.len()]);
    let (scene, _) = scene_view(inputs, params)?;
    Ok(contacts(inputs, &members(&labels), &scene, params)?.0)
}

/// The metrics of the posed track alone (refinement off).
pub fn measure(inputs: &Inputs, params: &RefineParams) -> Result<TrackMetrics, RefineError> {
    validate(inputs, params)?;
    check_navmap_scene(&inputs.paths, &gs_core::artifact::hash_file(inputs.paths.scene).map_err(RefineError::Write)?)?;
    let labels = inputs.avatar.contact_parts().unwrap_or_else(|| vec![None; inputs.avatar.len()]);
    let parts = members(&labels);
    let (scene, _) = scene_view(inputs, params)?;
    let (contacts, _) = contacts(inputs, &parts, &scene, params)?;
    let metric_samples: [Vec<usize>; 5] = parts.clone().map(|m| stride_sample(&m, METRIC_SAMPLES));
    let moves = Moves { spread: Vec::new(), part_tracks: Default::default(), own: Vec::new() };
    let zone = vec![false; inputs.avatar.len()];
    let pass =
        Pass { inputs, scene: &scene, moves: &moves, zone: &zone, contacts: &contacts, parts: &parts, samples: &metric_samples, params };
    let (before, _) = measure_frames(&pass, None)?;
    Ok(before)
}

impl RefineParams {
    pub(crate) fn mode_name(&self) -> &'static str {
        match self.mode {
            Mode::Spread => "spread",
            Mode::Paper => "paper",
        }
    }
}
