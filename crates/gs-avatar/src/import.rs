//! Importers: avatars and tracks made by other tools.
//!
//! - [`import_habitat_npz`]: a Habitat-GS canonical avatar (`canonical_gs.npz`) with its own weights and inverse
//!   bind matrices.
//! - [`import_ply_sequence`]: a folder of per-frame posed PLYs (e.g. Animatable Gaussians' `posed_gaussians/`) as a
//!   Gaussian track.

use std::path::{Path, PathBuf};

use gs_core::artifact::ArtifactMeta;
use gs_core::track::{TRACK_FORMAT, TRACK_VERSION, TrackWriter};
use gs_core::{GaussianCloud, SceneError, Similarity, sh};

use crate::avatar::Avatar;
use crate::body::{BodyError, BodyModel};
use crate::lbs::SkinBinding;

/// Import a Habitat-GS canonical avatar (`canonical_gs.npz`: `means` `[N,3]`, `shs` `[N,3]` or `[N,K,3]`, linear
/// `scales` `[N,3]`, w-first `quats` `[N,4]`, linear `opacities` `[N]` or `[N,1]`, `lbs_weights` `[N,J]`,
/// `joints_inv_bind_matrix` `[J,4,4]` = `inv(A_cano)`). The canonical pose may differ from the rest pose (e.g. SMPL's "da-pose"); the Gaussians
/// are kept as they are and the inverse bind matrices are stored, so posing computes Habitat-GS's own
/// `x' = Σ_j w_j (M_j · invBind_j) x` exactly. The skeleton (names, parents, rest joints) comes from `body`, whose
/// joint count must match the weights.
pub fn import_habitat_npz(path: &Path, body: &BodyModel) -> Result<Avatar, BodyError> {
    use gs_core::npz::Npz;
    let mut z = Npz::open(path)?;
    let bad = |why: String| BodyError::Invalid { path: path.display().to_string(), why };
    let (_, means) = z.f64_array("means", &[None, Some(3)])?;
    let n = means.len() / 3;
    if n == 0 {
        return Err(bad("holds no Gaussians".into()));
    }
    let (_, scales) = z.f64_array("scales", &[Some(n), Some(3)])?;
    let (_, quats) = z.f64_array("quats", &[Some(n), Some(4)])?;
    let op = z.array("opacities")?;
    if op.len() != n {
        return Err(bad(format!("opacities has {} values for {n} Gaussians", op.len())));
    }
    let opac = op.to_f64().ok_or_else(|| bad("opacities are not numeric".into()))?;
    let shs = z.array("shs")?;
    let k = match shs.shape.as_slice() {
        [m, 3] if *m == n => 1,
        [m, kk, 3] if *m == n => *kk,
        s => return Err(bad(format!("shs has shape {s:?}, expected [{n}, 3] or [{n}, K, 3]"))),
    };
    let degree = sh::degree_for_count(k).ok_or_else(|| bad(format!("{k} SH coefficients per channel is not a 3DGS degree")))?;
    let sh_vals: Vec<f32> = shs.to_f64().ok_or_else(|| bad("shs are not numeric".into()))?.iter().map(|&v| v as f32).collect();
    let j = body.joint_count();
    let (_, weights) = z.f64_array("lbs_weights", &[Some(n), Some(j)]).map_err(|e| bad(format!("{e} (the body has {j} joints)")))?;
    let (_, inv_bind) = z.f64_array("joints_inv_bind_matrix", &[Some(j), Some(4), Some(4)])?;
    let mut cloud = GaussianCloud::with_capacity(n, degree);
    let mut skin = Vec::with_capacity(n);
    for i in 0..n {
        let q = [quats[i * 4] as f32, quats[i * 4 + 1] as f32, quats[i * 4 + 2] as f32, quats[i * 4 + 3] as f32];
        let s = [0, 1, 2].map(|c| (scales[i * 3 + c].max(1e-30)).ln() as f32);
        let m = [means[i * 3] as f32, means[i * 3 + 1] as f32, means[i * 3 + 2] as f32];
        cloud.push(
            m,
            gs_core::cloud::normalised_quat(q),
            s,
            gs_core::cloud::logit(opac[i] as f32, 1e-6),
            &sh_vals[i * k * 3..(i + 1) * k * 3],
        );
        skin.push(SkinBinding::from_dense(&weights[i * j..(i + 1) * j]));
    }
    if !cloud.invalid_entries().is_empty() {
        return Err(bad(format!("{} Gaussians have non-finite or degenerate values", cloud.invalid_entries().len())));
    }
    Ok(Avatar {
        gaussians: cloud,
        skin,
        joint_names: body.joint_names.clone(),
        parents: body.parents.clone(),
        rest_joints: body.rest_joints.clone(),
        correction: None,
        inverse_bind: Some(crate::avatar::matrices_to_transforms(&inv_bind, j)),
        // The canonical pose is not the body's rest pose, so the body's parts cannot be lifted; they are computed
        // from the Gaussians when needed (`Avatar::contact_parts`).
        parts: None,
    })
}

/// Why a PLY sequence could not be imported.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    #[error("cannot read the folder {}: {source}", dir.display())]
    Folder { dir: PathBuf, source: std::io::Error },
    #[error("{} holds no .ply files", .0.display())]
    Empty(PathBuf),
    #[error("{}: {count} Gaussians of SH degree {degree}, but the first frame has {first_count} of degree {first_degree}", path.display())]
    Mismatch { path: PathBuf, count: usize, degree: u8, first_count: usize, first_degree: u8 },
    #[error("the frame rate {0} must be positive")]
    Fps(f64),
    #[error(transparent)]
    Scene(#[from] SceneError),
    #[error(transparent)]
    Artifact(#[from] gs_core::ArtifactError),
}

/// The `.ply` files of a folder, in file-name order (a frame sequence).
pub fn ply_files(dir: &Path) -> Result<Vec<PathBuf>, SequenceError> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map_err(|source| SequenceError::Folder { dir: dir.to_path_buf(), source })?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x.eq_ignore_ascii_case("ply")))
        .collect();
    files.sort();
    Ok(files)
}

/// What [`import_ply_sequence`] wrote.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SequenceImport {
    pub frames: usize,
    pub gaussians: usize,
    /// Frames whose colours or opacities differ from the first frame's (the track keeps the first frame's).
    pub colour_changes: usize,
}

/// Import the per-frame posed PLYs of `dir`, in file-name order, as a track at `fps`: per-frame means, rotations and
/// scales; colour and opacity from the first frame (the track format keeps them constant). `placement` moves every
/// frame (e.g. into a scene).
pub fn import_ply_sequence(dir: &Path, fps: f64, placement: Option<&Similarity>, out: &Path) -> Result<SequenceImport, SequenceError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(SequenceError::Fps(fps));
    }
    let files = ply_files(dir)?;
    if files.is_empty() {
        return Err(SequenceError::Empty(dir.to_path_buf()));
    }
    let first = gs_core::read_scene(&files[0], &Default::default())?.cloud;
    let mut meta = ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION);
    meta.set("source", format!("PLY sequence of {} frames", files.len()));
    let mut writer = TrackWriter::create(out, meta, &first.sh, first.sh_degree, &first.opacity_logits, files.len(), fps)?;
    let mut colour_changes = 0usize;
    for (t, f) in files.iter().enumerate() {
        let mut c: GaussianCloud = if t == 0 { first.clone() } else { gs_core::read_scene(f, &Default::default())?.cloud };
        if c.len() != first.len() || c.sh_degree != first.sh_degree {
            return Err(SequenceError::Mismatch {
                path: f.clone(),
                count: c.len(),
                degree: c.sh_degree,
                first_count: first.len(),
                first_degree: first.sh_degree,
            });
        }
        if c.sh != first.sh || c.opacity_logits != first.opacity_logits {
            colour_changes += 1;
        }
        if let Some(s) = placement {
            s.apply_to_cloud(&mut c);
        }
        writer.write_frame(&gs_core::TrackFrame { means: c.positions, rotations: c.rotations, log_scales: c.log_scales })?;
    }
    writer.finish()?;
    Ok(SequenceImport { frames: files.len(), gaussians: first.len(), colour_changes })
}
