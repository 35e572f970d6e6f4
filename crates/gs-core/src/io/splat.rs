//! antimatter15 `.splat`: 32 bytes per splat, no header (§1c of the format notes).

use super::error::{FResult, FormatError};
use crate::cloud::{GaussianCloud, logit, sigmoid};
use crate::sh;
use std::io::Write;

pub(crate) const RECORD: usize = 32;

pub(crate) fn read_splat(bytes: &[u8]) -> FResult<GaussianCloud> {
    if bytes.is_empty() {
        return Err(FormatError::Empty);
    }
    if !bytes.len().is_multiple_of(RECORD) {
        return Err(FormatError::Invalid(format!(
            "{} bytes is not a whole number of 32-byte .splat records ({} left over)",
            bytes.len(),
            bytes.len() % RECORD
        )));
    }
    let n = bytes.len() / RECORD;
    let mut cloud = GaussianCloud::with_capacity(n, 0);
    let f = |r: &[u8], o: usize| f32::from_le_bytes([r[o], r[o + 1], r[o + 2], r[o + 3]]);
    for rec in bytes.chunks_exact(RECORD) {
        let pos = [f(rec, 0), f(rec, 4), f(rec, 8)];
        // Linear scales; a zero or negative scale has no log and is reported as invalid (NaN/-inf) later.
        let scale = [f(rec, 12), f(rec, 16), f(rec, 20)].map(|s| if s > 0.0 { s.ln() } else { f32::NAN });
        let rgb = [rec[24], rec[25], rec[26]].map(|c| sh::colour_to_dc(c as f32 / 255.0));
        let opacity = logit(rec[27] as f32 / 255.0, 1e-6);
        let q = [rec[28], rec[29], rec[30], rec[31]].map(|b| (b as f32 - 128.0) / 128.0);
        cloud.push(pos, q, scale, opacity, &rgb);
    }
    Ok(cloud)
}

pub(crate) fn write_splat(cloud: &GaussianCloud, out: &mut impl Write) -> std::io::Result<()> {
    let mut buf = Vec::with_capacity(RECORD * 4096);
    let k3 = cloud.sh_coeffs() * 3;
    for i in 0..cloud.len() {
        for v in cloud.positions[i] {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        for v in cloud.log_scales[i] {
            buf.extend_from_slice(&v.exp().to_le_bytes());
        }
        let dc = &cloud.sh[i * k3..i * k3 + 3];
        for &c in dc {
            buf.push((sh::dc_to_colour(c) * 255.0).round().clamp(0.0, 255.0) as u8);
        }
        buf.push((sigmoid(cloud.opacity_logits[i]) * 255.0).round().clamp(0.0, 255.0) as u8);
        let q = cloud.rotations[i];
        let n = q.iter().map(|v| v * v).sum::<f32>().sqrt().max(f32::MIN_POSITIVE);
        for v in q {
            buf.push((v / n * 128.0 + 128.0).round().clamp(0.0, 255.0) as u8);
        }
        if buf.len() >= (1 << 20) {
            out.write_all(&buf)?;
            buf.clear();
        }
    }
    out.write_all(&buf)
}
