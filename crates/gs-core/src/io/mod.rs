//! Scene file I/O. Formats are detected from the bytes, never from the extension; writers pick the format from the
//! output extension.

mod error;
mod ply;
mod splat;
mod spz;

pub use error::{FormatError, SceneError};

use crate::cloud::GaussianCloud;
use crate::fsutil::write_unnamed;
use error::FResult;
use std::fmt;
use std::path::Path;

/// The scene formats this crate reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SceneFormat {
    /// graphdeco-inria PLY (binary or ASCII), any SH degree.
    InriaPly,
    /// SuperSplat / PlayCanvas `.compressed.ply`.
    CompressedPly,
    /// antimatter15 `.splat`.
    Splat,
    /// Niantic `.spz` (versions 2-4).
    Spz,
}

impl fmt::Display for SceneFormat {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            SceneFormat::InriaPly => "INRIA 3DGS PLY",
            SceneFormat::CompressedPly => "SuperSplat compressed PLY",
            SceneFormat::Splat => "antimatter15 .splat",
            SceneFormat::Spz => "Niantic SPZ",
        })
    }
}

/// Formats that can be written, chosen from a file name.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WriteFormat {
    /// INRIA binary little-endian PLY (lossless).
    Ply,
    /// antimatter15 `.splat` (8-bit colour/opacity/rotation, SH above degree 0 dropped).
    Splat,
}

impl WriteFormat {
    pub fn from_path(path: &Path) -> Result<WriteFormat, SceneError> {
        let name = path.file_name().map(|n| n.to_string_lossy().to_lowercase()).unwrap_or_default();
        if name.ends_with(".compressed.ply") {
            Err(SceneError::new(path, FormatError::Unsupported("writing compressed PLY (write .ply or .splat)".into())))
        } else if name.ends_with(".ply") {
            Ok(WriteFormat::Ply)
        } else if name.ends_with(".splat") {
            Ok(WriteFormat::Splat)
        } else if name.ends_with(".spz") {
            Err(SceneError::new(path, FormatError::Unsupported("writing SPZ (write .ply or .splat)".into())))
        } else {
            Err(SceneError::new(path, FormatError::Unsupported("output extension: use .ply or .splat".into())))
        }
    }
}

/// How to treat Gaussians with non-finite values or zero-length quaternions.
#[derive(Clone, Copy, Debug, Default)]
pub struct ReadOptions {
    /// Drop them (and report how many in [`LoadedScene::dropped`]) instead of failing.
    pub drop_invalid: bool,
}

/// A decoded scene.
#[derive(Clone, Debug)]
pub struct LoadedScene {
    pub cloud: GaussianCloud,
    pub format: SceneFormat,
    /// Gaussians dropped because of invalid values (only with [`ReadOptions::drop_invalid`]).
    pub dropped: usize,
}

/// Identify the format of a scene from its first bytes.
pub fn detect_format(bytes: &[u8]) -> Result<SceneFormat, FormatError> {
    if bytes.is_empty() {
        return Err(FormatError::Empty);
    }
    if ply::is_ply(bytes) {
        let header = ply::parse_header(bytes)?;
        return Ok(if ply::is_compressed(&header) { SceneFormat::CompressedPly } else { SceneFormat::InriaPly });
    }
    if spz::is_gzip(bytes) || (bytes.len() >= 4 && u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]) == spz::MAGIC) {
        return Ok(SceneFormat::Spz);
    }
    if crate::artifact::looks_like_safetensors(bytes) {
        return Err(FormatError::Unrecognised("this is a safetensors/aha artifact, not a scene (try `aha inspect`)".into()));
    }
    if bytes.len().is_multiple_of(splat::RECORD) {
        return Ok(SceneFormat::Splat);
    }
    let head: String = bytes.iter().take(8).map(|b| format!("{b:02x}")).collect();
    Err(FormatError::Unrecognised(format!(
        "not PLY, SPZ or .splat (first bytes {head}; a .splat must be a multiple of 32 bytes, this is {})",
        bytes.len()
    )))
}

/// Decode a scene held in memory.
pub fn decode_scene(bytes: &[u8], options: &ReadOptions) -> Result<LoadedScene, FormatError> {
    decode_as(bytes, detect_format(bytes)?, options)
}

/// Decode a scene with a given reader, bypassing detection (used by the fuzz targets, and for files whose content
/// is ambiguous).
pub fn decode_as(bytes: &[u8], format: SceneFormat, options: &ReadOptions) -> Result<LoadedScene, FormatError> {
    if bytes.is_empty() {
        return Err(FormatError::Empty);
    }
    let mut cloud = match format {
        SceneFormat::InriaPly => ply::read_inria(bytes, &ply::parse_header(bytes)?)?,
        SceneFormat::CompressedPly => ply::read_compressed(bytes, &ply::parse_header(bytes)?)?,
        SceneFormat::Splat => splat::read_splat(bytes)?,
        SceneFormat::Spz => spz::read_spz(bytes)?,
    };
    let dropped = sanitise(&mut cloud, options)?;
    Ok(LoadedScene { cloud, format, dropped })
}

/// Normalise quaternions, then fail on (or drop) Gaussians with invalid values.
fn sanitise(cloud: &mut GaussianCloud, options: &ReadOptions) -> FResult<usize> {
    cloud.normalise_rotations();
    let bad = cloud.invalid_entries();
    if bad.is_empty() {
        return Ok(0);
    }
    if !options.drop_invalid {
        let first: Vec<String> = bad.iter().take(5).map(|(i, what)| format!("#{i} {what}")).collect();
        return Err(FormatError::NonFinite { count: bad.len(), first: first.join(", ") });
    }
    let mut keep = vec![true; cloud.len()];
    for (i, _) in &bad {
        keep[*i] = false;
    }
    cloud.retain_indices(|i| keep[i]);
    Ok(bad.len())
}

/// Read a scene file in any supported format.
pub fn read_scene(path: &Path, options: &ReadOptions) -> Result<LoadedScene, SceneError> {
    let bytes = std::fs::read(path).map_err(|e| SceneError::new(path, e.into()))?;
    decode_scene(&bytes, options).map_err(|e| SceneError::new(path, e))
}

/// Encode a cloud in a format into any writer.
pub fn encode_scene(cloud: &GaussianCloud, format: WriteFormat, out: &mut impl std::io::Write) -> std::io::Result<()> {
    match format {
        WriteFormat::Ply => ply::write_inria(cloud, out),
        WriteFormat::Splat => splat::write_splat(cloud, out),
    }
}

/// Write a cloud to `path` (format from the extension), atomically: a temporary file in the same folder is renamed
/// into place once complete.
pub fn write_scene(path: &Path, cloud: &GaussianCloud) -> Result<WriteFormat, SceneError> {
    let format = WriteFormat::from_path(path)?;
    cloud.check().map_err(|e| SceneError::new(path, FormatError::Invalid(e)))?;
    write_unnamed(path, |w| encode_scene(cloud, format, w)).map_err(|e| SceneError::new(path, e.into()))?;
    Ok(format)
}
