//! PLY: header parsing shared by the INRIA and SuperSplat/PlayCanvas compressed layouts, the readers, and the INRIA
//! binary writer. Layouts follow `shared/reference/formats_and_rasterizer.md` §1a-1b (graphdeco-inria
//! `scene/gaussian_model.py`, playcanvas/splat-transform `decompress-ply.ts`).

use super::error::{FResult, FormatError, truncated};
use crate::cloud::{GaussianCloud, logit};
use crate::sh;
use rayon::prelude::*;
use std::io::Write;

/// Headers longer than this are not PLY headers we accept (real ones are a few KiB).
const MAX_HEADER_BYTES: usize = 1 << 20;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Encoding {
    Ascii,
    BinaryLe,
    BinaryBe,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Scalar {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    F32,
    F64,
}

impl Scalar {
    fn parse(name: &str) -> Option<Scalar> {
        Some(match name {
            "char" | "int8" => Scalar::I8,
            "uchar" | "uint8" => Scalar::U8,
            "short" | "int16" => Scalar::I16,
            "ushort" | "uint16" => Scalar::U16,
            "int" | "int32" => Scalar::I32,
            "uint" | "uint32" => Scalar::U32,
            "float" | "float32" => Scalar::F32,
            "double" | "float64" => Scalar::F64,
            _ => return None,
        })
    }

    fn size(self) -> usize {
        match self {
            Scalar::I8 | Scalar::U8 => 1,
            Scalar::I16 | Scalar::U16 => 2,
            Scalar::I32 | Scalar::U32 | Scalar::F32 => 4,
            Scalar::F64 => 8,
        }
    }
}

#[derive(Clone, Debug)]
pub(crate) struct Property {
    pub name: String,
    pub ty: Scalar,
    /// `Some(count type)` for a list property.
    pub list_count: Option<Scalar>,
}

#[derive(Clone, Debug)]
pub(crate) struct Element {
    pub name: String,
    pub count: u64,
    pub props: Vec<Property>,
}

impl Element {
    fn has_lists(&self) -> bool {
        self.props.iter().any(|p| p.list_count.is_some())
    }

    /// Bytes per record of a binary element without list properties.
    pub fn stride(&self) -> usize {
        self.props.iter().map(|p| p.ty.size()).sum()
    }

    /// Byte offset and type of a property within a binary record.
    pub fn column(&self, name: &str) -> Option<Column> {
        let mut off = 0;
        for p in &self.props {
            if p.name == name {
                return Some(Column { off, ty: p.ty });
            }
            off += p.ty.size();
        }
        None
    }

    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.props.iter().position(|p| p.name == name)
    }
}

#[derive(Clone, Copy, Debug)]
pub(crate) struct Column {
    pub off: usize,
    pub ty: Scalar,
}

#[derive(Clone, Debug)]
pub(crate) struct Header {
    pub encoding: Encoding,
    pub elements: Vec<Element>,
    /// Offset of the first body byte.
    pub body: usize,
}

impl Header {
    pub fn element(&self, name: &str) -> Option<(usize, &Element)> {
        self.elements.iter().enumerate().find(|(_, e)| e.name == name)
    }
}

pub(crate) fn is_ply(bytes: &[u8]) -> bool {
    bytes.starts_with(b"ply\n") || bytes.starts_with(b"ply\r\n")
}

pub(crate) fn parse_header(bytes: &[u8]) -> FResult<Header> {
    if !is_ply(bytes) {
        return Err(FormatError::Header("does not start with the `ply` magic line".into()));
    }
    let window = &bytes[..bytes.len().min(MAX_HEADER_BYTES)];
    let mut pos = 0;
    let mut lines = Vec::new();
    let body = loop {
        let Some(nl) = window[pos..].iter().position(|&b| b == b'\n') else {
            return Err(FormatError::Header(if bytes.len() > MAX_HEADER_BYTES {
                format!("no `end_header` in the first {MAX_HEADER_BYTES} bytes")
            } else {
                "the header never ends (no `end_header` line)".into()
            }));
        };
        let raw = &window[pos..pos + nl];
        pos += nl + 1;
        let line = std::str::from_utf8(raw)
            .map_err(|_| FormatError::Header(format!("line {} is not text", lines.len() + 1)))?
            .trim_end_matches('\r')
            .trim();
        if line == "end_header" {
            break pos;
        }
        lines.push(line.to_string());
    };
    let mut encoding = None;
    let mut elements: Vec<Element> = Vec::new();
    for (no, line) in lines.iter().enumerate().skip(1) {
        let words: Vec<&str> = line.split_whitespace().collect();
        let bad = |why: &str| FormatError::Header(format!("line {}: {why}: `{line}`", no + 1));
        match words.first().copied() {
            None | Some("comment") | Some("obj_info") => {}
            Some("format") => {
                encoding = Some(match words.get(1).copied() {
                    Some("ascii") => Encoding::Ascii,
                    Some("binary_little_endian") => Encoding::BinaryLe,
                    Some("binary_big_endian") => Encoding::BinaryBe,
                    _ => return Err(bad("unknown format")),
                });
            }
            Some("element") => {
                let (Some(name), Some(count)) = (words.get(1), words.get(2)) else {
                    return Err(bad("an element needs a name and a count"));
                };
                let count = count.parse::<u64>().map_err(|_| bad("element count is not a non-negative integer"))?;
                elements.push(Element { name: name.to_string(), count, props: Vec::new() });
            }
            Some("property") => {
                let Some(el) = elements.last_mut() else {
                    return Err(bad("property before any element"));
                };
                let prop = if words.get(1) == Some(&"list") {
                    let (Some(ct), Some(vt), Some(name)) = (words.get(2), words.get(3), words.get(4)) else {
                        return Err(bad("a list property needs a count type, a value type and a name"));
                    };
                    Property {
                        name: name.to_string(),
                        ty: Scalar::parse(vt).ok_or_else(|| bad("unknown property type"))?,
                        list_count: Some(Scalar::parse(ct).ok_or_else(|| bad("unknown property type"))?),
                    }
                } else {
                    let (Some(ty), Some(name)) = (words.get(1), words.get(2)) else {
                        return Err(bad("a property needs a type and a name"));
                    };
                    Property {
                        name: name.to_string(),
                        ty: Scalar::parse(ty).ok_or_else(|| bad("unknown property type"))?,
                        list_count: None,
                    }
                };
                el.props.push(prop);
            }
            Some(_) => return Err(bad("unknown header keyword")),
        }
    }
    let encoding = encoding.ok_or_else(|| FormatError::Header("no `format` line".into()))?;
    Ok(Header { encoding, elements, body })
}

/// Byte range of element `index` in a binary body, checking that its claimed count fits in the file before
/// anything is allocated. Elements with list properties may only come after the ones that are read.
fn binary_span(header: &Header, index: usize, file_len: usize) -> FResult<(usize, usize)> {
    let mut start = header.body;
    for el in &header.elements[..index] {
        if el.has_lists() {
            return Err(FormatError::Unsupported(format!(
                "element `{}` with list properties comes before element `{}`",
                el.name, header.elements[index].name
            )));
        }
        start = start.saturating_add((el.count as usize).saturating_mul(el.stride()));
    }
    let el = &header.elements[index];
    if el.has_lists() {
        return Err(FormatError::Unsupported(format!("element `{}` has list properties", el.name)));
    }
    let stride = el.stride().max(1);
    let available = file_len.saturating_sub(start);
    let limit = (available / stride) as u64;
    if el.count > limit {
        return Err(FormatError::CountTooLarge { what: format!("`{}` records of {stride} bytes", el.name), claimed: el.count, limit });
    }
    Ok((start, start + el.count as usize * el.stride()))
}

#[inline]
fn read_value(rec: &[u8], c: Column, be: bool) -> f32 {
    let o = c.off;
    macro_rules! rd {
        ($t:ty, $n:literal) => {{
            let mut b = [0u8; $n];
            b.copy_from_slice(&rec[o..o + $n]);
            if be { <$t>::from_be_bytes(b) } else { <$t>::from_le_bytes(b) }
        }};
    }
    match c.ty {
        Scalar::F32 => rd!(f32, 4),
        Scalar::F64 => rd!(f64, 8) as f32,
        Scalar::U8 => rec[o] as f32,
        Scalar::I8 => rec[o] as i8 as f32,
        Scalar::I16 => rd!(i16, 2) as f32,
        Scalar::U16 => rd!(u16, 2) as f32,
        Scalar::I32 => rd!(i32, 4) as f32,
        Scalar::U32 => rd!(u32, 4) as f32,
    }
}

#[inline]
fn read_u32(rec: &[u8], c: Column, be: bool) -> u32 {
    let mut b = [0u8; 4];
    b.copy_from_slice(&rec[c.off..c.off + 4]);
    if be { u32::from_be_bytes(b) } else { u32::from_le_bytes(b) }
}

/// Columns of the INRIA layout, looked up by name.
struct InriaColumns {
    position: [usize; 3],
    dc: [usize; 3],
    rest: Vec<usize>,
    opacity: usize,
    scale: [usize; 3],
    rot: [usize; 4],
    degree: u8,
}

fn inria_columns(el: &Element) -> FResult<InriaColumns> {
    let mut missing = Vec::new();
    let mut find = |name: &str| {
        el.index_of(name).unwrap_or_else(|| {
            missing.push(name.to_string());
            0
        })
    };
    let position = [find("x"), find("y"), find("z")];
    let dc = [find("f_dc_0"), find("f_dc_1"), find("f_dc_2")];
    let opacity = find("opacity");
    let scale = [find("scale_0"), find("scale_1"), find("scale_2")];
    let rot = [find("rot_0"), find("rot_1"), find("rot_2"), find("rot_3")];
    if !missing.is_empty() {
        return Err(FormatError::Invalid(format!(
            "not a 3DGS PLY: element `vertex` lacks {}",
            missing.iter().map(|m| format!("`{m}`")).collect::<Vec<_>>().join(", ")
        )));
    }
    let rest_count = el.props.iter().filter(|p| p.name.starts_with("f_rest_")).count();
    let degree = match rest_count {
        0 => 0,
        9 => 1,
        24 => 2,
        45 => 3,
        n => return Err(FormatError::Invalid(format!("{n} `f_rest_*` properties (a 3DGS PLY has 0, 9, 24 or 45)"))),
    };
    let rest = (0..rest_count)
        .map(|j| el.index_of(&format!("f_rest_{j}")).ok_or_else(|| FormatError::Invalid(format!("`f_rest_{j}` is missing"))))
        .collect::<FResult<Vec<_>>>()?;
    Ok(InriaColumns { position, dc, rest, opacity, scale, rot, degree })
}

/// Gather one record's values (by property index) into a cloud slot.
struct Slot<'a> {
    position: &'a mut [f32; 3],
    rotation: &'a mut [f32; 4],
    log_scale: &'a mut [f32; 3],
    opacity: &'a mut f32,
    sh: &'a mut [f32],
}

fn fill_slot(cols: &InriaColumns, value: impl Fn(usize) -> f32, s: Slot<'_>) {
    *s.position = cols.position.map(&value);
    *s.rotation = cols.rot.map(&value);
    *s.log_scale = cols.scale.map(&value);
    *s.opacity = value(cols.opacity);
    for c in 0..3 {
        s.sh[c] = value(cols.dc[c]);
    }
    // f_rest is channel-major in the file (f_rest_{c*K + k}); memory is coefficient-major.
    let k = cols.rest.len() / 3;
    for c in 0..3 {
        for j in 0..k {
            s.sh[(j + 1) * 3 + c] = value(cols.rest[c * k + j]);
        }
    }
}

fn alloc_cloud(n: usize, degree: u8) -> GaussianCloud {
    GaussianCloud {
        positions: vec![[0.0; 3]; n],
        rotations: vec![[0.0; 4]; n],
        log_scales: vec![[0.0; 3]; n],
        opacity_logits: vec![0.0; n],
        sh: vec![0.0; n * sh::coeff_count(degree) * 3],
        sh_degree: degree,
    }
}

/// Run `f(i, slot)` for every Gaussian of `cloud`, in parallel blocks.
fn for_each_slot(cloud: &mut GaussianCloud, f: impl Fn(usize, Slot<'_>) + Sync) {
    const BLOCK: usize = 8192;
    let k3 = cloud.sh_coeffs() * 3;
    cloud
        .positions
        .par_chunks_mut(BLOCK)
        .zip(cloud.rotations.par_chunks_mut(BLOCK))
        .zip(cloud.log_scales.par_chunks_mut(BLOCK))
        .zip(cloud.opacity_logits.par_chunks_mut(BLOCK))
        .zip(cloud.sh.par_chunks_mut(BLOCK * k3))
        .enumerate()
        .for_each(|(b, ((((pos, rot), scl), opa), shs))| {
            for j in 0..pos.len() {
                let slot = Slot {
                    position: &mut pos[j],
                    rotation: &mut rot[j],
                    log_scale: &mut scl[j],
                    opacity: &mut opa[j],
                    sh: &mut shs[j * k3..(j + 1) * k3],
                };
                f(b * BLOCK + j, slot);
            }
        });
}

/// Read an INRIA-layout PLY (binary either endianness, or ASCII).
pub(crate) fn read_inria(bytes: &[u8], header: &Header) -> FResult<GaussianCloud> {
    let (index, el) = header.element("vertex").ok_or_else(|| FormatError::Invalid("no `vertex` element".into()))?;
    if el.has_lists() {
        return Err(FormatError::Unsupported("list properties in element `vertex`".into()));
    }
    let cols = inria_columns(el)?;
    if header.encoding == Encoding::Ascii {
        return read_inria_ascii(bytes, header, index, &cols);
    }
    let (start, end) = binary_span(header, index, bytes.len())?;
    let n = el.count as usize;
    let stride = el.stride();
    let body = &bytes[start..end];
    let be = header.encoding == Encoding::BinaryBe;
    let columns: Vec<Column> = {
        let mut off = 0;
        el.props
            .iter()
            .map(|p| {
                let c = Column { off, ty: p.ty };
                off += p.ty.size();
                c
            })
            .collect()
    };
    let mut cloud = alloc_cloud(n, cols.degree);
    for_each_slot(&mut cloud, |i, slot| {
        let rec = &body[i * stride..(i + 1) * stride];
        fill_slot(&cols, |p| read_value(rec, columns[p], be), slot);
    });
    Ok(cloud)
}

fn read_inria_ascii(bytes: &[u8], header: &Header, index: usize, cols: &InriaColumns) -> FResult<GaussianCloud> {
    let text = std::str::from_utf8(&bytes[header.body..]).map_err(|_| FormatError::Invalid("ASCII PLY body is not text".into()))?;
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    for el in &header.elements[..index] {
        for _ in 0..el.count {
            lines.next().ok_or_else(|| truncated(format!("element `{}`", el.name), el.count, 0))?;
        }
    }
    let el = &header.elements[index];
    let nprops = el.props.len();
    // Each value needs at least one digit and one separator: refuse impossible counts before allocating.
    let limit = (text.len() / (2 * nprops.max(1))) as u64;
    if el.count > limit {
        return Err(FormatError::CountTooLarge { what: "ASCII `vertex` records".into(), claimed: el.count, limit });
    }
    let n = el.count as usize;
    let mut cloud = alloc_cloud(n, cols.degree);
    let k3 = cloud.sh_coeffs() * 3;
    let mut values = vec![0.0f32; nprops];
    for i in 0..n {
        let line = lines.next().ok_or_else(|| FormatError::Truncated {
            what: format!("ASCII vertex {i} of {n}"),
            needed: n as u64,
            available: i as u64,
        })?;
        let mut tokens = line.split_whitespace();
        for (p, v) in values.iter_mut().enumerate() {
            let tok =
                tokens.next().ok_or_else(|| FormatError::Invalid(format!("ASCII vertex {i}: {p} values where {nprops} are declared")))?;
            *v = tok.parse::<f32>().map_err(|_| FormatError::Invalid(format!("ASCII vertex {i}: `{tok}` is not a number")))?;
        }
        let slot = Slot {
            position: &mut cloud.positions[i],
            rotation: &mut cloud.rotations[i],
            log_scale: &mut cloud.log_scales[i],
            opacity: &mut cloud.opacity_logits[i],
            sh: &mut cloud.sh[i * k3..(i + 1) * k3],
        };
        fill_slot(cols, |p| values[p], slot);
    }
    Ok(cloud)
}

/// Is this a SuperSplat/PlayCanvas compressed PLY (a `chunk` element and packed vertex properties)?
pub(crate) fn is_compressed(header: &Header) -> bool {
    header.element("chunk").is_some()
        && header.element("vertex").is_some_and(|(_, v)| v.props.iter().any(|p| p.name.starts_with("packed_")))
}

fn unorm(v: u32, bits: u32) -> f32 {
    let max = (1u32 << bits) - 1;
    (v & max) as f32 / max as f32
}

fn lerp(a: f32, b: f32, t: f32) -> f32 {
    a * (1.0 - t) + b * t
}

/// 11-10-11 packed vector: x in bits 31..21, y in 20..11, z in 10..0.
fn unpack_111011(v: u32) -> [f32; 3] {
    [unorm(v >> 21, 11), unorm(v >> 11, 10), unorm(v, 11)]
}

/// 2-10-10-10 "largest omitted" quaternion in w,x,y,z order.
fn unpack_rotation(v: u32) -> [f32; 4] {
    let norm = std::f32::consts::SQRT_2; // 1 / (√2/2)
    let a = (unorm(v >> 20, 10) - 0.5) * norm;
    let b = (unorm(v >> 10, 10) - 0.5) * norm;
    let c = (unorm(v, 10) - 0.5) * norm;
    let m = (1.0 - (a * a + b * b + c * c)).max(0.0).sqrt();
    match v >> 30 {
        0 => [m, a, b, c],
        1 => [a, m, b, c],
        2 => [a, b, m, c],
        _ => [a, b, c, m],
    }
}

/// Read a SuperSplat/PlayCanvas compressed PLY (§1b).
pub(crate) fn read_compressed(bytes: &[u8], header: &Header) -> FResult<GaussianCloud> {
    if header.encoding != Encoding::BinaryLe {
        return Err(FormatError::Unsupported("compressed PLY must be binary_little_endian".into()));
    }
    let (ci, chunk) = header.element("chunk").ok_or_else(|| FormatError::Invalid("no `chunk` element".into()))?;
    let (vi, vertex) = header.element("vertex").ok_or_else(|| FormatError::Invalid("no `vertex` element".into()))?;
    let chunk_names: &[&str] = &[
        "min_x",
        "min_y",
        "min_z",
        "max_x",
        "max_y",
        "max_z",
        "min_scale_x",
        "min_scale_y",
        "min_scale_z",
        "max_scale_x",
        "max_scale_y",
        "max_scale_z",
        "min_r",
        "min_g",
        "min_b",
        "max_r",
        "max_g",
        "max_b",
    ];
    let nfloat = chunk.props.len();
    if (nfloat != 12 && nfloat != 18) || chunk.props.iter().any(|p| p.ty != Scalar::F32) {
        return Err(FormatError::Invalid(format!("element `chunk` must have 12 or 18 float properties, found {nfloat}")));
    }
    let chunk_cols = chunk_names[..nfloat]
        .iter()
        .map(|n| chunk.column(n).ok_or_else(|| FormatError::Invalid(format!("element `chunk` lacks `{n}`"))))
        .collect::<FResult<Vec<_>>>()?;
    let packed_col = |name: &str| {
        vertex
            .column(name)
            .filter(|c| c.ty == Scalar::U32)
            .ok_or_else(|| FormatError::Invalid(format!("element `vertex` lacks uint `{name}`")))
    };
    let (pp, pr, ps, pc) =
        (packed_col("packed_position")?, packed_col("packed_rotation")?, packed_col("packed_scale")?, packed_col("packed_color")?);
    let n = vertex.count as usize;
    let expected_chunks = n.div_ceil(256) as u64;
    if chunk.count != expected_chunks {
        return Err(FormatError::Invalid(format!("{} chunks for {n} splats (expected {expected_chunks})", chunk.count)));
    }
    let (cs, ce) = binary_span(header, ci, bytes.len())?;
    let (vs, ve) = binary_span(header, vi, bytes.len())?;
    let chunks_raw = &bytes[cs..ce];
    let verts = &bytes[vs..ve];
    let cstride = chunk.stride();
    let vstride = vertex.stride();
    let chunks: Vec<[f32; 18]> = chunks_raw
        .chunks_exact(cstride)
        .map(|rec| {
            let mut v = [0.0f32; 18];
            for (slot, c) in v.iter_mut().zip(&chunk_cols) {
                *slot = read_value(rec, *c, false);
            }
            v
        })
        .collect();
    // Optional SH element: uchar f_rest_*, channel-major.
    let mut sh_block: Option<(&[u8], usize, Vec<Column>)> = None;
    let mut degree = 0u8;
    if let Some((si, shel)) = header.element("sh") {
        let count = shel.props.len();
        degree = match count {
            9 => 1,
            24 => 2,
            45 => 3,
            _ => return Err(FormatError::Invalid(format!("element `sh` has {count} properties (9, 24 or 45 expected)"))),
        };
        if shel.count != vertex.count {
            return Err(FormatError::Invalid(format!("element `sh` has {} records for {} splats", shel.count, vertex.count)));
        }
        let cols = (0..count)
            .map(|j| {
                shel.column(&format!("f_rest_{j}"))
                    .filter(|c| c.ty == Scalar::U8)
                    .ok_or_else(|| FormatError::Invalid(format!("element `sh` lacks uchar `f_rest_{j}`")))
            })
            .collect::<FResult<Vec<_>>>()?;
        let (ss, se) = binary_span(header, si, bytes.len())?;
        sh_block = Some((&bytes[ss..se], shel.stride(), cols));
    }
    let has_colour_range = nfloat == 18;
    let mut cloud = alloc_cloud(n, degree);
    let rest_k = sh::coeff_count(degree) - 1;
    for_each_slot(&mut cloud, |i, s| {
        let rec = &verts[i * vstride..(i + 1) * vstride];
        let ch = &chunks[i / 256];
        let p = unpack_111011(read_u32(rec, pp, false));
        *s.position = [lerp(ch[0], ch[3], p[0]), lerp(ch[1], ch[4], p[1]), lerp(ch[2], ch[5], p[2])];
        *s.rotation = unpack_rotation(read_u32(rec, pr, false));
        let sc = unpack_111011(read_u32(rec, ps, false));
        *s.log_scale = [lerp(ch[6], ch[9], sc[0]), lerp(ch[7], ch[10], sc[1]), lerp(ch[8], ch[11], sc[2])];
        let col = read_u32(rec, pc, false);
        let rgb = [unorm(col >> 24, 8), unorm(col >> 16, 8), unorm(col >> 8, 8)];
        for c in 0..3 {
            let colour = if has_colour_range { lerp(ch[12 + c], ch[15 + c], rgb[c]) } else { rgb[c] };
            s.sh[c] = sh::colour_to_dc(colour);
        }
        *s.opacity = logit(unorm(col, 8), 1e-6);
        if let Some((block, stride, cols)) = &sh_block {
            let srec = &block[i * stride..(i + 1) * stride];
            for c in 0..3 {
                for j in 0..rest_k {
                    let q = srec[cols[c * rest_k + j].off];
                    let nrm = match q {
                        0 => 0.0,
                        255 => 1.0,
                        _ => (q as f32 + 0.5) / 256.0,
                    };
                    s.sh[(j + 1) * 3 + c] = (nrm - 0.5) * 8.0;
                }
            }
        }
    });
    Ok(cloud)
}

/// Write an INRIA binary little-endian PLY with the standard property order (normals written as zeros).
pub(crate) fn write_inria(cloud: &GaussianCloud, out: &mut impl Write) -> std::io::Result<()> {
    let k = cloud.sh_coeffs() - 1;
    let mut header = String::from("ply\nformat binary_little_endian 1.0\n");
    header += &format!("element vertex {}\n", cloud.len());
    let mut names: Vec<String> = ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"].iter().map(|s| s.to_string()).collect();
    names.extend((0..3 * k).map(|j| format!("f_rest_{j}")));
    names.extend(["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"].iter().map(|s| s.to_string()));
    for n in &names {
        header += &format!("property float {n}\n");
    }
    header += "end_header\n";
    out.write_all(header.as_bytes())?;
    let k3 = cloud.sh_coeffs() * 3;
    let mut rec: Vec<f32> = Vec::with_capacity(names.len());
    let mut buf: Vec<u8> = Vec::with_capacity(names.len() * 4 * 4096);
    for i in 0..cloud.len() {
        rec.clear();
        rec.extend_from_slice(&cloud.positions[i]);
        rec.extend_from_slice(&[0.0; 3]);
        let shv = &cloud.sh[i * k3..(i + 1) * k3];
        rec.extend_from_slice(&shv[..3]);
        for c in 0..3 {
            for j in 0..k {
                rec.push(shv[(j + 1) * 3 + c]);
            }
        }
        rec.push(cloud.opacity_logits[i]);
        rec.extend_from_slice(&cloud.log_scales[i]);
        rec.extend_from_slice(&cloud.rotations[i]);
        for v in &rec {
            buf.extend_from_slice(&v.to_le_bytes());
        }
        if buf.len() >= (1 << 20) {
            out.write_all(&buf)?;
            buf.clear();
        }
    }
    out.write_all(&buf)
}
