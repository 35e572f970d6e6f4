//! NumPy `.npy` / `.npz` arrays (the format of SMPL-family model files and of `motion.npz`).
//!
//! Reads the npy format versions 1-3 (NEP 1): little- or big-endian `f4`, `f8`, `i1`-`i8`, `u1`-`u8`, `b1`, and
//! fixed-width unicode `U<n>`, in C or Fortran order (Fortran arrays are returned in C order). Pickled object
//! arrays are refused. A header's shape is checked against the bytes present before anything is allocated.
//! Writes npy version 1.0 into uncompressed (`np.savez`) or deflated (`np.savez_compressed`) archives.

use std::collections::BTreeMap;
use std::io::{Read, Seek, Write};
use std::path::{Path, PathBuf};

/// Element data of one array, in C order.
#[derive(Clone, Debug, PartialEq)]
pub enum NpyData {
    F64(Vec<f64>),
    F32(Vec<f32>),
    I64(Vec<i64>),
    U64(Vec<u64>),
    Bool(Vec<bool>),
    /// Fixed-width unicode strings (`<U n`), trailing NULs removed.
    Str(Vec<String>),
}

#[derive(Clone, Debug, PartialEq)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: NpyData,
}

/// What is wrong with an `.npz`/`.npy`; always reported with the file and the array.
#[derive(Debug, thiserror::Error)]
pub enum NpzError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: not an npz archive ({why})", path.display())]
    NotNpz { path: PathBuf, why: String },
    #[error("{}: array `{name}`: {why}", path.display())]
    Array { path: PathBuf, name: String, why: String },
    #[error("{}: has no array `{name}` (it has: {available})", path.display())]
    Missing { path: PathBuf, name: String, available: String },
}

impl NpyArray {
    pub fn len(&self) -> usize {
        self.shape.iter().product()
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Numeric data as f64 (`None` for strings).
    pub fn to_f64(&self) -> Option<Vec<f64>> {
        Some(match &self.data {
            NpyData::F64(v) => v.clone(),
            NpyData::F32(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::I64(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::U64(v) => v.iter().map(|&x| x as f64).collect(),
            NpyData::Bool(v) => v.iter().map(|&x| x as u8 as f64).collect(),
            NpyData::Str(_) => return None,
        })
    }

    /// Integer data as i64 (`None` for floats and strings).
    pub fn to_i64(&self) -> Option<Vec<i64>> {
        Some(match &self.data {
            NpyData::I64(v) => v.clone(),
            NpyData::U64(v) => v.iter().map(|&x| x as i64).collect(),
            NpyData::Bool(v) => v.iter().map(|&x| x as i64).collect(),
            _ => return None,
        })
    }
}

fn parse_header_field<'a>(header: &'a str, key: &str) -> Option<&'a str> {
    let at = header.find(&format!("'{key}'"))? + key.len() + 2;
    Some(header[at..].trim_start().trim_start_matches(':').trim_start())
}

/// Parse one `.npy` held in memory.
pub fn parse_npy(b: &[u8]) -> Result<NpyArray, String> {
    if b.len() < 10 || !b.starts_with(b"\x93NUMPY") {
        return Err("not an npy array (bad magic)".into());
    }
    let (hlen, start): (usize, usize) = match b[6] {
        1 => (u16::from_le_bytes([b[8], b[9]]) as usize, 10),
        2 | 3 if b.len() >= 12 => (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12),
        v => return Err(format!("npy format version {v} is not supported")),
    };
    let end = start.checked_add(hlen).filter(|&e| e <= b.len()).ok_or("truncated npy header")?;
    let header = std::str::from_utf8(&b[start..end]).map_err(|_| "npy header is not text")?;
    let descr = parse_header_field(header, "descr").ok_or("npy header lacks 'descr'")?;
    let descr: String = descr.trim_start_matches('\'').chars().take_while(|&c| c != '\'').collect();
    let fortran = parse_header_field(header, "fortran_order").ok_or("npy header lacks 'fortran_order'")?.starts_with("True");
    let shape_txt = parse_header_field(header, "shape").ok_or("npy header lacks 'shape'")?;
    let close = shape_txt.find(')').ok_or("bad shape")?;
    let shape = shape_txt[1..close]
        .split(',')
        .filter(|s| !s.trim().is_empty())
        .map(|s| s.trim().parse::<usize>().map_err(|_| format!("bad shape `{}`", &shape_txt[..=close])))
        .collect::<Result<Vec<_>, _>>()?;
    let n = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("shape overflows")?;
    let body = &b[end..];
    let (order, kind, size) = {
        let mut c = descr.chars();
        let order = c.next().ok_or("empty dtype")?;
        let kind = c.next().ok_or("bad dtype")?;
        let size: usize = c.as_str().parse().map_err(|_| format!("unsupported dtype `{descr}`"))?;
        (order, kind, size)
    };
    let item = if kind == 'U' { size.checked_mul(4).ok_or("bad dtype")? } else { size };
    if kind == 'O' {
        return Err("object (pickled) arrays are not read".into());
    }
    if n.checked_mul(item).is_none_or(|need| need > body.len()) {
        return Err(format!("shape {shape:?} of {descr} needs {} bytes, only {} present", n.saturating_mul(item), body.len()));
    }
    let be = order == '>';
    let word = |i: usize| -> &[u8] { &body[i * item..(i + 1) * item] };
    macro_rules! num {
        ($t:ty, $n:literal) => {
            (0..n)
                .map(|i| {
                    let mut a = [0u8; $n];
                    a.copy_from_slice(word(i));
                    if be { <$t>::from_be_bytes(a) } else { <$t>::from_le_bytes(a) }
                })
                .collect::<Vec<$t>>()
        };
    }
    let mut data = match (kind, size) {
        ('f', 8) => NpyData::F64(num!(f64, 8)),
        ('f', 4) => NpyData::F32(num!(f32, 4)),
        ('i', 8) => NpyData::I64(num!(i64, 8)),
        ('i', 4) => NpyData::I64(num!(i32, 4).into_iter().map(i64::from).collect()),
        ('i', 2) => NpyData::I64(num!(i16, 2).into_iter().map(i64::from).collect()),
        ('i', 1) => NpyData::I64(body[..n].iter().map(|&v| v as i8 as i64).collect()),
        ('u', 8) => NpyData::U64(num!(u64, 8)),
        ('u', 4) => NpyData::U64(num!(u32, 4).into_iter().map(u64::from).collect()),
        ('u', 2) => NpyData::U64(num!(u16, 2).into_iter().map(u64::from).collect()),
        ('u', 1) => NpyData::U64(body[..n].iter().map(|&v| v as u64).collect()),
        ('b', 1) => NpyData::Bool(body[..n].iter().map(|&v| v != 0).collect()),
        ('U', chars) => NpyData::Str(
            (0..n)
                .map(|i| {
                    let w = word(i);
                    (0..chars)
                        .map(|c| {
                            let mut a = [0u8; 4];
                            a.copy_from_slice(&w[c * 4..c * 4 + 4]);
                            if be { u32::from_be_bytes(a) } else { u32::from_le_bytes(a) }
                        })
                        .take_while(|&u| u != 0)
                        .map(|u| char::from_u32(u).unwrap_or('\u{fffd}'))
                        .collect()
                })
                .collect(),
        ),
        _ => return Err(format!("unsupported dtype `{descr}`")),
    };
    if fortran && shape.len() > 1 {
        data = fortran_to_c(data, &shape);
    }
    Ok(NpyArray { shape, data })
}

/// Reorder column-major data into row-major.
fn fortran_to_c(data: NpyData, shape: &[usize]) -> NpyData {
    let n: usize = shape.iter().product();
    // Element at C index `i` has multi-index m; its Fortran position is Σ m_k · Π_{j<k} shape_j.
    let perm: Vec<usize> = (0..n)
        .map(|i| {
            let mut rem = i;
            let mut idx = vec![0usize; shape.len()];
            for k in (0..shape.len()).rev() {
                idx[k] = rem % shape[k];
                rem /= shape[k];
            }
            let mut pos = 0;
            let mut stride = 1;
            for k in 0..shape.len() {
                pos += idx[k] * stride;
                stride *= shape[k];
            }
            pos
        })
        .collect();
    fn take<T: Clone>(v: Vec<T>, perm: &[usize]) -> Vec<T> {
        perm.iter().map(|&p| v[p].clone()).collect()
    }
    match data {
        NpyData::F64(v) => NpyData::F64(take(v, &perm)),
        NpyData::F32(v) => NpyData::F32(take(v, &perm)),
        NpyData::I64(v) => NpyData::I64(take(v, &perm)),
        NpyData::U64(v) => NpyData::U64(take(v, &perm)),
        NpyData::Bool(v) => NpyData::Bool(take(v, &perm)),
        NpyData::Str(v) => NpyData::Str(take(v, &perm)),
    }
}

/// An opened `.npz`: array names, read on demand.
pub struct Npz {
    path: PathBuf,
    zip: zip::ZipArchive<std::io::Cursor<Vec<u8>>>,
}

impl Npz {
    pub fn open(path: &Path) -> Result<Npz, NpzError> {
        let bytes = std::fs::read(path).map_err(|e| NpzError::Io { path: path.into(), source: e })?;
        Npz::from_bytes(path, bytes)
    }

    /// An archive held in memory (e.g. embedded in the program); `name` is used in messages.
    pub fn from_bytes(name: &Path, bytes: Vec<u8>) -> Result<Npz, NpzError> {
        let zip =
            zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| NpzError::NotNpz { path: name.into(), why: e.to_string() })?;
        Ok(Npz { path: name.into(), zip })
    }

    /// Array names (without the `.npy` suffix).
    pub fn names(&self) -> Vec<String> {
        self.zip.file_names().filter_map(|n| n.ok()).map(|n| n.trim_end_matches(".npy").to_string()).collect()
    }

    pub fn has(&self, name: &str) -> bool {
        self.zip.index_for_name(&format!("{name}.npy")).is_some()
    }

    /// Read one array.
    pub fn array(&mut self, name: &str) -> Result<NpyArray, NpzError> {
        let path = self.path.clone();
        let available = self.names().join(", ");
        let mut entry = match self.zip.by_name(&format!("{name}.npy")) {
            Ok(e) => e,
            Err(zip::result::ZipError::FileNotFound) => return Err(NpzError::Missing { path, name: name.into(), available }),
            Err(e) => return Err(NpzError::NotNpz { path, why: e.to_string() }),
        };
        let bad = |why: String| NpzError::Array { path: path.clone(), name: name.into(), why };
        // Guard against an entry claiming more than any sane model file holds.
        if entry.size() > (8u64 << 30) {
            return Err(bad(format!("{} bytes uncompressed is too large", entry.size())));
        }
        let mut bytes = Vec::with_capacity(entry.size() as usize);
        entry.read_to_end(&mut bytes).map_err(|e| bad(e.to_string()))?;
        parse_npy(&bytes).map_err(bad)
    }

    /// Read an array that must be numeric with the given shape (`None` entries match any size), as f64.
    pub fn f64_array(&mut self, name: &str, shape: &[Option<usize>]) -> Result<(Vec<usize>, Vec<f64>), NpzError> {
        let a = self.array(name)?;
        let ok = a.shape.len() == shape.len() && a.shape.iter().zip(shape).all(|(&d, w)| w.is_none_or(|w| w == d));
        if !ok {
            let want: Vec<String> = shape.iter().map(|d| d.map_or("*".into(), |d| d.to_string())).collect();
            return Err(NpzError::Array {
                path: self.path.clone(),
                name: name.into(),
                why: format!("shape {:?}, expected ({})", a.shape, want.join(", ")),
            });
        }
        let v = a.to_f64().ok_or_else(|| NpzError::Array { path: self.path.clone(), name: name.into(), why: "is not numeric".into() })?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(NpzError::Array { path: self.path.clone(), name: name.into(), why: "holds non-finite values".into() });
        }
        Ok((a.shape, v))
    }

    pub fn path(&self) -> &Path {
        &self.path
    }
}

/// Whether the file at `path` is a zip archive (an `.npz`): its first bytes are a zip local file header. The twin
/// of [`crate::artifact::is_artifact_file`], for telling a `motion.npz` from scenes and artifacts by content.
pub fn is_npz_file(path: &Path) -> Result<bool, NpzError> {
    let io = |source| NpzError::Io { path: path.to_path_buf(), source };
    let mut head = [0u8; 4];
    let n = std::fs::File::open(path).map_err(io)?.read(&mut head).map_err(io)?;
    Ok(n == 4 && head == *b"PK\x03\x04")
}

/// Read all arrays of an `.npz`.
pub fn read_npz(path: &Path) -> Result<BTreeMap<String, NpyArray>, NpzError> {
    let mut z = Npz::open(path)?;
    let mut out = BTreeMap::new();
    for n in z.names() {
        let a = z.array(&n)?;
        out.insert(n, a);
    }
    Ok(out)
}

fn npy_bytes(a: &NpyArray) -> Vec<u8> {
    let (descr, body): (String, Vec<u8>) = match &a.data {
        NpyData::F64(v) => ("<f8".into(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        NpyData::F32(v) => ("<f4".into(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        NpyData::I64(v) => ("<i8".into(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        NpyData::U64(v) => ("<u8".into(), v.iter().flat_map(|x| x.to_le_bytes()).collect()),
        NpyData::Bool(v) => ("|b1".into(), v.iter().map(|&x| x as u8).collect()),
        NpyData::Str(v) => {
            let width = v.iter().map(|s| s.chars().count()).max().unwrap_or(0).max(1);
            let mut body = Vec::with_capacity(v.len() * width * 4);
            for s in v {
                let mut chars: Vec<u32> = s.chars().map(|c| c as u32).collect();
                chars.resize(width, 0);
                body.extend(chars.iter().flat_map(|c| c.to_le_bytes()));
            }
            (format!("<U{width}"), body)
        }
    };
    let shape = match a.shape.len() {
        1 => format!("({},)", a.shape[0]),
        _ => format!("({})", a.shape.iter().map(|d| d.to_string()).collect::<Vec<_>>().join(", ")),
    };
    let mut header = format!("{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}");
    // Pad so that magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
    while (10 + header.len() + 1) % 64 != 0 {
        header.push(' ');
    }
    header.push('\n');
    let mut out = b"\x93NUMPY\x01\x00".to_vec();
    out.extend((header.len() as u16).to_le_bytes());
    out.extend(header.as_bytes());
    out.extend(body);
    out
}

/// Write arrays as an `.npz` archive into `out` (deflated when `compress`).
pub fn write_npz<W: Write + Seek>(out: W, arrays: &[(&str, NpyArray)], compress: bool) -> std::io::Result<()> {
    let mut zip = zip::ZipWriter::new(out);
    let method = if compress { zip::CompressionMethod::Deflated } else { zip::CompressionMethod::Stored };
    let opts = zip::write::SimpleFileOptions::default().compression_method(method).last_modified_time(zip::DateTime::default());
    for (name, a) in arrays {
        zip.start_file(format!("{name}.npy"), opts).map_err(std::io::Error::other)?;
        zip.write_all(&npy_bytes(a))?;
    }
    zip.finish().map_err(std::io::Error::other)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn written_npz_reads_back() {
        let dir = std::env::temp_dir().join(format!("gs-core-npz-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("a.npz");
        let arrays = [
            ("x", NpyArray { shape: vec![2, 3], data: NpyData::F64(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]) }),
            ("i", NpyArray { shape: vec![3], data: NpyData::I64(vec![-1, 0, 7]) }),
            ("g", NpyArray { shape: vec![], data: NpyData::Str(vec!["neutral".into()]) }),
            ("f", NpyArray { shape: vec![1], data: NpyData::F32(vec![0.5]) }),
        ];
        for compress in [false, true] {
            let file = std::fs::File::create(&path).unwrap();
            write_npz(file, &arrays, compress).unwrap();
            let back = read_npz(&path).unwrap();
            for (n, a) in &arrays {
                assert_eq!(&back[*n], a);
            }
        }
        let mut z = Npz::open(&path).unwrap();
        assert!(z.array("nope").unwrap_err().to_string().contains("has no array `nope`"));
        assert!(z.f64_array("x", &[Some(3), None]).is_err());
        assert_eq!(z.f64_array("x", &[Some(2), None]).unwrap().1.len(), 6);
    }

    #[test]
    fn fortran_order_big_endian_and_lies_are_handled() {
        let mut b = b"\x93NUMPY\x01\x00".to_vec();
        let h = "{'descr': '>f4', 'fortran_order': True, 'shape': (2, 3), }          \n";
        b.extend((h.len() as u16).to_le_bytes());
        b.extend(h.as_bytes());
        // Column-major 2x3 [[1,2,3],[4,5,6]] is 1,4,2,5,3,6.
        for v in [1.0f32, 4.0, 2.0, 5.0, 3.0, 6.0] {
            b.extend(v.to_be_bytes());
        }
        let a = parse_npy(&b).unwrap();
        assert_eq!(a.data, NpyData::F32(vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]));
        let lying = String::from_utf8_lossy(&b).replace("(2, 3)", "(2000000, 3000000)");
        assert!(parse_npy(lying.as_bytes()).is_err());
        assert!(parse_npy(&b[..20]).is_err());
        assert!(parse_npy(b"not npy at all").is_err());
    }
}
