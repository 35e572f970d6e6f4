//! Niantic SPZ (§1d of the format notes, nianticlabs/spz `load-spz.cc`): the gzip generation (versions 2-3) and
//! version 4 (plain header, table of contents, zstd streams). SPZ stores RUB axes (three.js); we convert to the
//! PLY/COLMAP RDF frame on load: positions `(x, -y, -z)`, quaternions conjugated by that flip, SH signs per band.

use super::error::{FResult, FormatError, truncated};
use crate::cloud::{GaussianCloud, logit};
use crate::sh;
use std::io::Read;

pub(crate) const MAGIC: u32 = 0x5053_474e; // "NGSP"
const NEWEST_VERSION: u32 = 4;
/// A sanity bound on the splat count (real captures hold a few million).
const MAX_POINTS: u64 = 1 << 27;
const COLOR_SCALE: f32 = 0.15;
/// Sign of each SH coefficient k = 1..15 under the RUB <-> RDF flip (x, -y, -z), from the basis' parity in y and z.
const FLIP_SH: [f32; 15] = [-1., -1., 1., -1., 1., 1., -1., 1., -1., 1., -1., -1., 1., -1., 1.];

pub(crate) fn is_gzip(bytes: &[u8]) -> bool {
    bytes.starts_with(&[0x1f, 0x8b])
}

fn u32_at(b: &[u8], o: usize) -> u32 {
    u32::from_le_bytes([b[o], b[o + 1], b[o + 2], b[o + 3]])
}

fn u64_at(b: &[u8], o: usize) -> u64 {
    let mut a = [0u8; 8];
    a.copy_from_slice(&b[o..o + 8]);
    u64::from_le_bytes(a)
}

struct Layout {
    n: usize,
    degree: u8,
    fractional_bits: u8,
    version: u32,
}

impl Layout {
    fn rest(&self) -> usize {
        sh::coeff_count(self.degree) - 1
    }
    fn rotation_bytes(&self) -> usize {
        if self.version >= 3 { 4 } else { 3 }
    }
    /// Stream sizes in file order: positions, alphas, colours, scales, rotations, sh.
    fn stream_sizes(&self) -> [usize; 6] {
        let n = self.n;
        [n * 9, n, n * 3, n * 3, n * self.rotation_bytes(), n * self.rest() * 3]
    }
}

fn check_layout(version: u32, n: u32, degree: u8, fractional_bits: u8) -> FResult<Layout> {
    if version > NEWEST_VERSION {
        return Err(FormatError::Unsupported(format!("SPZ version {version} is newer than this program reads ({NEWEST_VERSION})")));
    }
    if version < 2 {
        return Err(FormatError::Unsupported(format!("SPZ version {version} (only 2, 3 and 4 are read)")));
    }
    if degree > 3 {
        return Err(FormatError::Invalid(format!("SPZ SH degree {degree} (at most 3)")));
    }
    if fractional_bits > 23 {
        return Err(FormatError::Invalid(format!("SPZ fractional bits {fractional_bits} (at most 23)")));
    }
    if n as u64 > MAX_POINTS {
        return Err(FormatError::CountTooLarge { what: "SPZ points".into(), claimed: n as u64, limit: MAX_POINTS });
    }
    Ok(Layout { n: n as usize, degree, fractional_bits, version })
}

/// Read at most `size` bytes from a decompressor, growing the buffer only as data really arrives, so a header that
/// lies about the count cannot make us allocate more than the stream holds.
fn read_exactly(mut r: impl Read, size: usize, what: &str) -> FResult<Vec<u8>> {
    let mut out = Vec::with_capacity(size.min(1 << 24));
    (&mut r).take(size as u64).read_to_end(&mut out).map_err(|e| FormatError::Decompress(format!("{what}: {e}")))?;
    if out.len() != size {
        return Err(truncated(format!("SPZ {what}"), size as u64, out.len() as u64));
    }
    Ok(out)
}

pub(crate) fn read_spz(bytes: &[u8]) -> FResult<GaussianCloud> {
    if is_gzip(bytes) {
        return read_legacy(bytes);
    }
    if bytes.len() < 32 {
        return Err(truncated("SPZ header", 32, bytes.len() as u64));
    }
    if u32_at(bytes, 0) != MAGIC {
        return Err(FormatError::Invalid("not an SPZ file (bad magic)".into()));
    }
    let version = u32_at(bytes, 4);
    if version < 4 {
        return Err(FormatError::Invalid(format!("SPZ version {version} must be gzip-compressed, but this file is not")));
    }
    let layout = check_layout(version, u32_at(bytes, 8), bytes[12], bytes[13])?;
    let num_streams = bytes[15] as usize;
    let toc = u32_at(bytes, 16) as usize;
    let sizes = layout.stream_sizes();
    let present: Vec<usize> = (0..6).filter(|&s| sizes[s] > 0).collect();
    if num_streams != present.len() {
        return Err(FormatError::Invalid(format!("SPZ has {num_streams} streams where {} are expected", present.len())));
    }
    let toc_end = toc.saturating_add(num_streams * 16);
    if toc < 32 || toc_end > bytes.len() {
        return Err(truncated("SPZ table of contents", toc_end as u64, bytes.len() as u64));
    }
    let mut offset = toc_end;
    let mut streams: [Vec<u8>; 6] = Default::default();
    for (t, &s) in present.iter().enumerate() {
        let comp = u64_at(bytes, toc + 16 * t);
        let uncomp = u64_at(bytes, toc + 16 * t + 8);
        if uncomp != sizes[s] as u64 {
            return Err(FormatError::Invalid(format!(
                "SPZ stream {t} holds {uncomp} bytes where {} are expected for {} points",
                sizes[s], layout.n
            )));
        }
        let end = (offset as u64).saturating_add(comp);
        if end > bytes.len() as u64 {
            return Err(truncated(format!("SPZ stream {t}"), end, bytes.len() as u64));
        }
        let data = &bytes[offset..end as usize];
        let dec = ruzstd::decoding::StreamingDecoder::new(data).map_err(|e| FormatError::Decompress(format!("zstd stream {t}: {e}")))?;
        streams[s] = read_exactly(dec, sizes[s], &format!("stream {t}"))?;
        offset = end as usize;
    }
    let [pos, alpha, col, scl, rot, shs] = streams;
    Ok(unpack(&layout, &pos, &alpha, &col, &scl, &rot, &shs))
}

fn read_legacy(bytes: &[u8]) -> FResult<GaussianCloud> {
    let mut dec = flate2::read::GzDecoder::new(bytes);
    let header = read_exactly(&mut dec, 16, "header")?;
    if u32_at(&header, 0) != MAGIC {
        return Err(FormatError::Unrecognised("a gzip file whose content is not SPZ".into()));
    }
    let layout = check_layout(u32_at(&header, 4), u32_at(&header, 8), header[12], header[13])?;
    if layout.version >= 4 {
        return Err(FormatError::Invalid(format!("SPZ version {} inside gzip (version 4 files are not gzipped)", layout.version)));
    }
    let sizes = layout.stream_sizes();
    let total: usize = sizes.iter().sum();
    // Deflate cannot expand by more than about 1032:1.
    let limit = bytes.len().saturating_mul(1100);
    if total > limit {
        return Err(FormatError::CountTooLarge {
            what: "SPZ points (for this compressed size)".into(),
            claimed: layout.n as u64,
            limit: (limit / total.max(1) * layout.n) as u64,
        });
    }
    let body = read_exactly(&mut dec, total, "data")?;
    let mut parts = Vec::with_capacity(6);
    let mut o = 0;
    for s in sizes {
        parts.push(&body[o..o + s]);
        o += s;
    }
    Ok(unpack(&layout, parts[0], parts[1], parts[2], parts[3], parts[4], parts[5]))
}

fn unpack(l: &Layout, pos: &[u8], alpha: &[u8], col: &[u8], scl: &[u8], rot: &[u8], shs: &[u8]) -> GaussianCloud {
    let n = l.n;
    let rest = l.rest();
    let mut cloud = GaussianCloud::with_capacity(n, l.degree);
    let scale = 1.0 / (1u32 << l.fractional_bits) as f32;
    let mut shv = vec![0.0f32; sh::coeff_count(l.degree) * 3];
    for i in 0..n {
        let p = |c: usize| {
            let b = &pos[i * 9 + c * 3..i * 9 + c * 3 + 3];
            let mut v = b[0] as i32 | (b[1] as i32) << 8 | (b[2] as i32) << 16;
            if v & 0x80_0000 != 0 {
                v |= !0xff_ffff;
            }
            v as f32 * scale
        };
        let position = [p(0), -p(1), -p(2)];
        let opacity = logit(alpha[i] as f32 / 255.0, 1e-6);
        for c in 0..3 {
            shv[c] = (col[i * 3 + c] as f32 / 255.0 - 0.5) / COLOR_SCALE;
        }
        let log_scale = [0, 1, 2].map(|c| scl[i * 3 + c] as f32 / 16.0 - 10.0);
        let xyzw = if l.version >= 3 {
            let mut comp = u32_at(rot, i * 4);
            let largest = (comp >> 30) as usize;
            let mut q = [0.0f32; 4];
            let mut sum = 0.0;
            for c in (0..4).rev() {
                if c != largest {
                    let mag = comp & 511;
                    let neg = (comp >> 9) & 1;
                    comp >>= 10;
                    let v = std::f32::consts::FRAC_1_SQRT_2 * mag as f32 / 511.0;
                    q[c] = if neg == 1 { -v } else { v };
                    sum += q[c] * q[c];
                }
            }
            q[largest] = (1.0 - sum).max(0.0).sqrt();
            q
        } else {
            let v = [0, 1, 2].map(|c| rot[i * 3 + c] as f32 / 127.5 - 1.0);
            let w = (1.0 - (v[0] * v[0] + v[1] * v[1] + v[2] * v[2])).max(0.0).sqrt();
            [v[0], v[1], v[2], w]
        };
        // Conjugation by the axis flip: (x, y, z, w) -> (x, -y, -z, w); stored as w, x, y, z.
        let rotation = [xyzw[3], xyzw[0], -xyzw[1], -xyzw[2]];
        for k in 0..rest {
            for c in 0..3 {
                let q = shs[(i * rest + k) * 3 + c];
                shv[(k + 1) * 3 + c] = (q as f32 - 128.0) / 128.0 * FLIP_SH[k];
            }
        }
        cloud.push(position, rotation, log_scale, opacity, &shv);
    }
    cloud
}
