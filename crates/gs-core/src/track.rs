//! Gaussian tracks (`posed_gaussians.bin`, `refined_gaussians.bin`): one set of Gaussians over many frames.
//!
//! Stored in the artifact container as format `aha.gaussian_track`, version 1, with tensors (file order)
//! `sh` F32 `[G, K, 3]` and `opacity_logits` F32 `[G]` (constant per Gaussian), then `means` F32 `[F, G, 3]`,
//! `rotations` F32 `[F, G, 4]` (unit w,x,y,z) and `log_scales` F32 `[F, G, 3]`, and metadata `frame_count`,
//! `gaussian_count`, `fps`, `sh_degree`. Each frame is a contiguous slice of each per-frame tensor, so one frame is
//! read without touching the others and tracks of any length are written and rendered with bounded memory.
//!
//! Optional constant tensor `sh_frame` F32 `[G, 4]` (unit w,x,y,z): the rotation of each Gaussian when its SH
//! coefficients were expressed. At frame `t` the coefficients are turned by `R(q_t)·R(sh_frame)ᵀ`, so view-dependent
//! colour follows the Gaussian as bones rotate it ([`Track::frame_cloud`] applies this, exactly, with
//! [`crate::sh::ShRotation`]). Tracks without it have view-dependent colour fixed in the scene frame.

use crate::artifact::{Artifact, ArtifactError, ArtifactMeta, ArtifactProblem, DType, StreamingWriter};
use crate::cloud::GaussianCloud;
use crate::sh;
use std::path::Path;

pub const TRACK_FORMAT: &str = "aha.gaussian_track";
pub const TRACK_VERSION: u32 = 1;

/// Per-frame attributes of every Gaussian.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TrackFrame {
    pub means: Vec<[f32; 3]>,
    pub rotations: Vec<[f32; 4]>,
    pub log_scales: Vec<[f32; 3]>,
}

/// Writes a track frame by frame.
pub struct TrackWriter {
    out: StreamingWriter,
    gaussians: usize,
    frames: usize,
    written: usize,
    /// Index of the `means` tensor (the per-frame tensors follow the constant ones).
    first_frame_tensor: usize,
}

impl TrackWriter {
    /// Start a track of `frame_count` frames whose Gaussians have the given constant colour and opacity.
    /// `sh` is `[G, K, 3]` for `sh_degree`.
    pub fn create(
        path: &Path,
        meta: ArtifactMeta,
        sh: &[f32],
        sh_degree: u8,
        opacity_logits: &[f32],
        frame_count: usize,
        fps: f64,
    ) -> Result<TrackWriter, ArtifactError> {
        Self::create_with_sh_frame(path, meta, sh, sh_degree, opacity_logits, None, frame_count, fps)
    }

    /// [`TrackWriter::create`] with an `sh_frame` (see the module notes), for SH that turns with the Gaussians.
    #[allow(clippy::too_many_arguments)]
    pub fn create_with_sh_frame(
        path: &Path,
        mut meta: ArtifactMeta,
        sh: &[f32],
        sh_degree: u8,
        opacity_logits: &[f32],
        sh_frame: Option<&[[f32; 4]]>,
        frame_count: usize,
        fps: f64,
    ) -> Result<TrackWriter, ArtifactError> {
        let g = opacity_logits.len();
        let k = sh::coeff_count(sh_degree);
        let invalid = |why: String| ArtifactError::new(path, ArtifactProblem::Metadata(why));
        if sh.len() != g * k * 3 {
            return Err(invalid(format!("{} SH values for {g} Gaussians of degree {sh_degree}", sh.len())));
        }
        if !(fps.is_finite() && fps > 0.0) {
            return Err(invalid(format!("frame rate {fps} must be positive")));
        }
        if sh_frame.is_some_and(|f| f.len() != g) {
            return Err(invalid(format!("sh_frame must have one rotation for each of the {g} Gaussians")));
        }
        meta.set("frame_count", frame_count).set("gaussian_count", g).set("fps", fps).set("sh_degree", sh_degree);
        let mut specs: Vec<(&str, DType, Vec<usize>)> = vec![("sh", DType::F32, vec![g, k, 3]), ("opacity_logits", DType::F32, vec![g])];
        if sh_frame.is_some() {
            specs.push(("sh_frame", DType::F32, vec![g, 4]));
        }
        let first_frame_tensor = specs.len();
        specs.push(("means", DType::F32, vec![frame_count, g, 3]));
        specs.push(("rotations", DType::F32, vec![frame_count, g, 4]));
        specs.push(("log_scales", DType::F32, vec![frame_count, g, 3]));
        let spec_refs: Vec<(&str, DType, &[usize])> = specs.iter().map(|(n, d, s)| (*n, *d, s.as_slice())).collect();
        let mut out = StreamingWriter::create(path, &meta, &spec_refs)?;
        out.write_at(0, 0, bytemuck::cast_slice(&le(sh)))?;
        out.write_at(1, 0, bytemuck::cast_slice(&le(opacity_logits)))?;
        if let Some(f) = sh_frame {
            out.write_at(2, 0, bytemuck::cast_slice(&le(f.as_flattened())))?;
        }
        Ok(TrackWriter { out, gaussians: g, frames: frame_count, written: 0, first_frame_tensor })
    }

    /// Append the next frame.
    pub fn write_frame(&mut self, frame: &TrackFrame) -> Result<(), ArtifactError> {
        let g = self.gaussians;
        let bad = |why: String| ArtifactError::new(Path::new("<track being written>"), ArtifactProblem::Metadata(why));
        if self.written >= self.frames {
            return Err(bad(format!("more than the {} frames declared", self.frames)));
        }
        if frame.means.len() != g || frame.rotations.len() != g || frame.log_scales.len() != g {
            return Err(bad(format!("frame {} does not have {g} Gaussians", self.written)));
        }
        let finite = frame
            .means
            .iter()
            .flatten()
            .chain(frame.rotations.iter().flatten())
            .chain(frame.log_scales.iter().flatten())
            .all(|v| v.is_finite());
        if !finite {
            return Err(bad(format!("frame {} holds non-finite values", self.written)));
        }
        let t = self.written as u64;
        let g = g as u64;
        let f0 = self.first_frame_tensor;
        self.out.write_at(f0, t * g * 12, bytemuck::cast_slice(&le(frame.means.as_flattened())))?;
        self.out.write_at(f0 + 1, t * g * 16, bytemuck::cast_slice(&le(frame.rotations.as_flattened())))?;
        self.out.write_at(f0 + 2, t * g * 12, bytemuck::cast_slice(&le(frame.log_scales.as_flattened())))?;
        self.written += 1;
        Ok(())
    }

    /// Check every frame was written and move the file into place.
    pub fn finish(self) -> Result<(), ArtifactError> {
        if self.written != self.frames {
            return Err(ArtifactError::new(
                Path::new("<track being written>"),
                ArtifactProblem::Metadata(format!("only {} of {} frames were written", self.written, self.frames)),
            ));
        }
        self.out.finish()
    }
}

/// The values as little-endian f32 words (a no-op copy on little-endian machines).
fn le(v: &[f32]) -> Vec<u32> {
    v.iter().map(|x| x.to_bits().to_le()).collect()
}

/// An opened track; frames are read on demand.
#[derive(Debug)]
pub struct Track {
    pub artifact: Artifact,
    pub frame_count: usize,
    pub gaussian_count: usize,
    pub fps: f64,
    pub sh_degree: u8,
    pub sh: Vec<f32>,
    pub opacity_logits: Vec<f32>,
    /// The rotations in which the SH coefficients are expressed, when the colour turns with the Gaussians.
    pub sh_frame: Option<Vec<[f32; 4]>>,
}

impl Track {
    pub fn open(path: &Path) -> Result<Track, ArtifactError> {
        let artifact = Artifact::open_as(path, TRACK_FORMAT, TRACK_VERSION)?;
        let frames: usize = artifact.meta_parse("frame_count")?;
        let g: usize = artifact.meta_parse("gaussian_count")?;
        let fps: f64 = artifact.meta_parse("fps")?;
        let degree: u8 = artifact.meta_parse("sh_degree")?;
        if degree > 3 {
            return Err(artifact.err(ArtifactProblem::Metadata(format!("sh_degree {degree} is above 3"))));
        }
        let k = sh::coeff_count(degree);
        artifact.require("sh", DType::F32, &[Some(g), Some(k), Some(3)])?;
        artifact.require("opacity_logits", DType::F32, &[Some(g)])?;
        artifact.require("means", DType::F32, &[Some(frames), Some(g), Some(3)])?;
        artifact.require("rotations", DType::F32, &[Some(frames), Some(g), Some(4)])?;
        artifact.require("log_scales", DType::F32, &[Some(frames), Some(g), Some(3)])?;
        let sh = artifact.read_f32("sh")?;
        let opacity_logits = artifact.read_f32("opacity_logits")?;
        let sh_frame = if artifact.tensors.contains_key("sh_frame") {
            artifact.require("sh_frame", DType::F32, &[Some(g), Some(4)])?;
            Some(artifact.read_f32("sh_frame")?.chunks_exact(4).map(|c| crate::cloud::normalised_quat([c[0], c[1], c[2], c[3]])).collect())
        } else {
            None
        };
        Ok(Track { artifact, frame_count: frames, gaussian_count: g, fps, sh_degree: degree, sh, opacity_logits, sh_frame })
    }

    /// Read frame `t` only.
    pub fn frame(&self, t: usize) -> Result<TrackFrame, ArtifactError> {
        if t >= self.frame_count {
            return Err(self.artifact.err(ArtifactProblem::Metadata(format!("frame {t} requested, the track has {}", self.frame_count))));
        }
        let g = self.gaussian_count;
        let pairs3 = |v: Vec<f32>| v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>();
        let means = pairs3(self.artifact.read_f32_range("means", t * g * 3, g * 3)?);
        let rotations =
            self.artifact.read_f32_range("rotations", t * g * 4, g * 4)?.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect();
        let log_scales = pairs3(self.artifact.read_f32_range("log_scales", t * g * 3, g * 3)?);
        Ok(TrackFrame { means, rotations, log_scales })
    }

    /// Frame `t` as a standalone cloud (e.g. to export as a PLY any 3DGS viewer opens, or to render). With an
    /// `sh_frame`, each Gaussian's SH bands are turned by its rotation since `sh_frame`.
    pub fn frame_cloud(&self, t: usize) -> Result<GaussianCloud, ArtifactError> {
        let f = self.frame(t)?;
        let mut sh = self.sh.clone();
        if let (Some(frames), true) = (&self.sh_frame, self.sh_degree > 0) {
            let k3 = sh::coeff_count(self.sh_degree) * 3;
            let quat = |q: [f32; 4]| glam::DQuat::from_xyzw(q[1] as f64, q[2] as f64, q[3] as f64, q[0] as f64).normalize();
            for (i, block) in sh.chunks_exact_mut(k3).enumerate() {
                let turn = glam::DMat3::from_quat(quat(f.rotations[i]) * quat(frames[i]).conjugate());
                sh::ShRotation::new(turn).apply(block, self.sh_degree);
            }
        }
        Ok(GaussianCloud {
            positions: f.means,
            rotations: f.rotations,
            log_scales: f.log_scales,
            opacity_logits: self.opacity_logits.clone(),
            sh,
            sh_degree: self.sh_degree,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_and_are_read_individually() {
        let dir = std::env::temp_dir().join(format!("gs-core-track-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.bin");
        let g = 5;
        let sh: Vec<f32> = (0..g * 4 * 3).map(|i| i as f32 * 0.01).collect();
        let opa: Vec<f32> = (0..g).map(|i| i as f32 - 2.0).collect();
        let frame = |t: usize| TrackFrame {
            means: (0..g).map(|i| [t as f32, i as f32, 0.5]).collect(),
            rotations: (0..g).map(|_| [1.0, 0.0, 0.0, 0.0]).collect(),
            log_scales: (0..g).map(|i| [-(t as f32), -1.0, i as f32 * -0.1]).collect(),
        };
        let mut w = TrackWriter::create(&path, ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION), &sh, 1, &opa, 4, 30.0).unwrap();
        for t in 0..4 {
            w.write_frame(&frame(t)).unwrap();
        }
        assert!(!path.exists(), "the track appears only once finished");
        w.finish().unwrap();
        let tr = Track::open(&path).unwrap();
        assert_eq!((tr.frame_count, tr.gaussian_count, tr.fps, tr.sh_degree), (4, g, 30.0, 1));
        assert_eq!(tr.frame(2).unwrap(), frame(2));
        assert_eq!(tr.frame_cloud(3).unwrap().sh, sh);
        assert!(tr.frame(4).is_err());

        let mut w =
            TrackWriter::create(&path.with_extension("short"), ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION), &sh, 1, &opa, 3, 30.0)
                .unwrap();
        w.write_frame(&frame(0)).unwrap();
        assert!(w.finish().is_err());
        assert!(!path.with_extension("short").exists());
        let leftovers: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .filter(|e| e.file_name().to_string_lossy().contains("partial"))
            .collect();
        assert!(leftovers.is_empty());
    }

    #[test]
    fn threads_reading_one_track_get_their_own_frames() {
        // One Track shared by many threads (as the refinement and the renderer read it): each frame read must be
        // that frame, not bytes another reader's seek moved to.
        use rayon::prelude::*;
        let dir = std::env::temp_dir().join(format!("gs-core-track-par-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("t.bin");
        let (g, frames) = (3000, 64);
        let frame = |t: usize| TrackFrame {
            means: (0..g).map(|i| [t as f32, i as f32, 0.5]).collect(),
            rotations: (0..g).map(|_| [1.0, 0.0, 0.0, 0.0]).collect(),
            log_scales: (0..g).map(|_| [-(t as f32), -1.0, -2.0]).collect(),
        };
        let mut w =
            TrackWriter::create(&path, ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION), &vec![0.0; g * 3], 0, &vec![0.0; g], frames, 30.0)
                .unwrap();
        for t in 0..frames {
            w.write_frame(&frame(t)).unwrap();
        }
        w.finish().unwrap();
        let tr = Track::open(&path).unwrap();
        for _ in 0..4 {
            let wrong = (0..frames * 4).into_par_iter().filter(|k| tr.frame(k % frames).unwrap() != frame(k % frames)).count();
            assert_eq!(wrong, 0);
        }
        let _ = std::fs::remove_dir_all(&dir);
    }
}
