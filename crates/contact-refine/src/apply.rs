//! Applying the solved translations and measuring: every frame of the posed track is read once, moved (nav-frame
//! translations turned into the scene frame), measured before and after ([`crate::metrics`]) and written.

use glam::DVec3;
use gs_avatar::avatar::Avatar;
use gs_avatar::parts::PARTS;
use gs_core::artifact::ArtifactMeta;
use gs_core::track::{TRACK_FORMAT, TRACK_VERSION, TrackWriter};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;
use std::path::Path;

use crate::detect::Contacts;
use crate::error::RefineError;
use crate::metrics::{MetricsAccumulator, TrackMetrics};
use crate::refine::{Inputs, RefineParams, SceneView};

/// Translations per Gaussian and frame, as a sparse table: for each moved Gaussian, its nav translation per frame.
pub(crate) struct Moves {
    /// `(Gaussian, weight, part)`: spread moves Gaussian by `weight · T_part`.
    pub(crate) spread: Vec<(usize, f64, usize)>,
    pub(crate) part_tracks: [Vec<DVec3>; 5],
    /// Paper mode: `(Gaussian, translations per frame)`.
    pub(crate) own: Vec<(usize, Vec<DVec3>)>,
}

impl Moves {
    /// The nav translation of every moved Gaussian at frame `t`, accumulated into `out` (indexed by Gaussian).
    fn at(&self, t: usize, out: &mut [DVec3]) {
        out.iter_mut().for_each(|v| *v = DVec3::ZERO);
        for &(i, w, k) in &self.spread {
            out[i] += self.part_tracks[k][t] * w;
        }
        for (i, tr) in &self.own {
            out[*i] = tr[t];
        }
    }
}

/// What the output pass reads: the inputs, the scene, the solved moves and which Gaussians they touch, the
/// contacts, the parts' members and the members whose `d_β` the metrics sample.
pub(crate) struct Pass<'a> {
    pub(crate) inputs: &'a Inputs<'a>,
    pub(crate) scene: &'a SceneView<'a>,
    pub(crate) moves: &'a Moves,
    pub(crate) zone: &'a [bool],
    pub(crate) contacts: &'a Contacts,
    pub(crate) parts: &'a [Vec<usize>; 5],
    pub(crate) samples: &'a [Vec<usize>; 5],
    pub(crate) params: &'a RefineParams,
}

/// Write the refined track to `out` (recording the inputs' `hashes` and the parameters) and measure both tracks.
pub(crate) fn write_and_measure(
    pass: &Pass,
    hashes: &[(std::path::PathBuf, String)],
    out: &Path,
) -> Result<(TrackMetrics, TrackMetrics), RefineError> {
    let (inputs, params) = (pass.inputs, pass.params);
    let track = inputs.track;
    let mut meta = ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION);
    for (p, h) in hashes {
        meta.input_hash(p, h.clone());
    }
    meta.set("refinement", params.mode_name())
        .set("refine_params", serde_json::to_string(params).map_err(|e| RefineError::Parameter(e.to_string()))?);
    let writer = TrackWriter::create_with_sh_frame(
        out,
        meta,
        &track.sh,
        track.sh_degree,
        &track.opacity_logits,
        track.sh_frame.as_deref(),
        track.frame_count,
        track.fps,
    )?;
    measure_frames(pass, Some(writer))
}

/// Canonical neighbour pairs `(i, j, rest distance)` touching the moved Gaussians: each moved Gaussian with its 4
/// nearest.
fn neighbour_pairs(avatar: &Avatar, zone: &[bool]) -> Vec<(usize, usize, f64)> {
    let pts = &avatar.gaussians.positions;
    let Ok(tree) = ImmutableKdTree::<f32, 3>::new_from_slice(pts) else { return Vec::new() };
    let Some(five) = std::num::NonZero::new(5) else { return Vec::new() };
    let mut pairs: Vec<(usize, usize)> = (0..pts.len())
        .into_par_iter()
        .filter(|&i| zone[i])
        .flat_map_iter(|i| {
            tree.query(&pts[i])
                .nearest_n::<SquaredEuclidean<f32>>(five)
                .execute()
                .into_iter()
                .map(|h| h.item as usize)
                .filter(move |&j| j != i)
                .map(move |j| (i.min(j), i.max(j)))
                .collect::<Vec<_>>()
        })
        .collect();
    pairs.sort_unstable();
    pairs.dedup();
    let d = |i: usize, j: usize| {
        let (a, b) = (pts[i], pts[j]);
        (((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)) as f64).sqrt()
    };
    pairs.into_iter().map(|(i, j)| (i, j, d(i, j))).filter(|p| p.2 > 1e-6).collect()
}

/// Read every frame, apply the moves, measure the input and the output, and write the output when a writer is
/// given.
pub(crate) fn measure_frames(pass: &Pass, mut writer: Option<TrackWriter>) -> Result<(TrackMetrics, TrackMetrics), RefineError> {
    let Pass { inputs, scene, moves, zone, contacts, parts, samples, params } = *pass;
    let (track, avatar) = (inputs.track, inputs.avatar);
    let n = track.gaussian_count;
    let sizes = parts.clone().map(|m| m.len());
    let mut before = MetricsAccumulator::new(params.penetration_tol_m, n, sizes);
    let mut after = MetricsAccumulator::new(params.penetration_tol_m, n, sizes);
    let alpha: Vec<f64> = track.opacity_logits.iter().map(|&l| gs_core::cloud::sigmoid(l) as f64).collect();
    let pairs = neighbour_pairs(avatar, zone);
    let mut shift = vec![DVec3::ZERO; n];
    let mut prev: Option<(Vec<DVec3>, Vec<DVec3>)> = None;
    let profile = std::env::var_os("AHA_REFINE_PROFILE").is_some();
    let mut spent = [0.0f64; 6];
    let mut clock = std::time::Instant::now();
    let mut lap = |k: usize, spent: &mut [f64; 6]| {
        if profile {
            spent[k] += clock.elapsed().as_secs_f64();
            clock = std::time::Instant::now();
        }
    };
    for t in 0..track.frame_count {
        let mut frame = track.frame(t)?;
        if frame.means.iter().any(|m| !m.iter().all(|v| v.is_finite())) {
            return Err(RefineError::NotFinite(format!("{}: frame {t} holds non-finite centres", inputs.paths.track.display())));
        }
        let nav_in: Vec<DVec3> = frame.means.par_iter().map(|m| scene.to_nav.apply_point(DVec3::from(m.map(f64::from)))).collect();
        moves.at(t, &mut shift);
        let nav_out: Vec<DVec3> = nav_in.iter().zip(&shift).map(|(p, s)| *p + *s).collect();
        lap(0, &mut spent);
        // φ of the input; the output's differs only where something moved.
        let (phi_in, z_in): (Vec<f64>, Vec<f64>) = nav_in.par_iter().map(|p| (scene.phi(p.to_array()).0, p.z)).unzip();
        let (phi_out, z_out): (Vec<f64>, Vec<f64>) = (0..n)
            .into_par_iter()
            .map(|i| if shift[i] == DVec3::ZERO { (phi_in[i], z_in[i]) } else { (scene.phi(nav_out[i].to_array()).0, nav_out[i].z) })
            .unzip();
        before.penetration(&phi_in, &z_in, &alpha);
        after.penetration(&phi_out, &z_out, &alpha);
        lap(1, &mut spent);
        for (k, part) in PARTS.iter().enumerate() {
            if !contacts.frames.get(t).is_some_and(|f| f[k]) || parts[k].is_empty() {
                continue;
            }
            let was_contact = t > 0 && contacts.frames[t - 1][k];
            for (track_nav, which, acc) in [(&nav_in, 0usize, &mut before), (&nav_out, 1, &mut after)] {
                let d: Vec<f64> = parts[k].par_iter().map(|&i| scene.phi(track_nav[i].to_array()).0).collect();
                let b: Vec<f64> = samples[k].par_iter().map(|&i| scene.prox.query(track_nav[i].to_array()).value).collect();
                let fps = track.fps;
                let sliding: Vec<f64> = match (&prev, was_contact) {
                    (Some(p), true) => {
                        let last = if which == 0 { &p.0 } else { &p.1 };
                        parts[k].iter().map(|&i| (track_nav[i] - last[i]).truncate().length() * fps).collect()
                    }
                    _ => Vec::new(),
                };
                acc.contact(*part, &d, &b, &sliding);
            }
        }
        lap(2, &mut spent);
        if !pairs.is_empty() {
            let ratios: Vec<f64> = pairs
                .par_iter()
                .map(|&(i, j, rest)| {
                    // How much the refinement changed the pair's distance, relative to their distance at rest (the
                    // posed distance can be near zero where skin folds, which would make a plain ratio explode).
                    let (din, dout) = ((nav_in[i] - nav_in[j]).length(), (nav_out[i] - nav_out[j]).length());
                    1.0 + (dout - din).abs() / rest
                })
                .collect();
            after.stretch(ratios);
        }
        let (largest, outside) = shift.iter().zip(zone).fold((0.0f64, 0.0f64), |(a, b), (s, &z)| {
            let l = s.length();
            (a.max(l), if z { b } else { b.max(l) })
        });
        after.displacement(largest, outside);
        lap(3, &mut spent);
        if let Some(w) = writer.as_mut() {
            for (m, s) in frame.means.iter_mut().zip(&shift) {
                if *s != DVec3::ZERO {
                    let d = scene.to_scene(*s);
                    *m = [m[0] + d.x as f32, m[1] + d.y as f32, m[2] + d.z as f32];
                }
            }
            w.write_frame(&frame)?;
        }
        prev = Some((nav_in, nav_out));
        lap(4, &mut spent);
    }
    if profile {
        eprintln!(
            "refine: frames read+moved {:.2} s, penetration {:.2} s, contacts {:.2} s, tearing {:.2} s, write {:.2} s",
            spent[0], spent[1], spent[2], spent[3], spent[4]
        );
    }
    if let Some(w) = writer {
        w.finish()?;
    }
    Ok((before.finish(), after.finish()))
}
