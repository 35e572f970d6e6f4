//! The artifact container shared by every `.bin` file of the pipeline.
//!
//! Layout: the safetensors format, so Python reads it with `safetensors` or a few lines of numpy:
//! 8-byte little-endian header length `n`, `n` bytes of JSON (padded with spaces to a multiple of 8), then the raw
//! little-endian tensor data. The JSON maps tensor names to `{dtype, shape, data_offsets}` (offsets relative to the
//! data start, contiguous, in file order) plus `__metadata__`, a string-to-string map holding:
//! `format` (e.g. `aha.navmap`), `format_version`, `program` (name and version of the writer), `command_line`
//! (JSON array), `inputs` (JSON object: input path -> `sha256:<hex>` of its content), and format-specific keys.
//!
//! Readers check `format` and refuse a newer `format_version`. Writers go through a temporary file in the target
//! folder that is renamed into place, so an interrupted stage never leaves a half-written artifact.

use crate::fsutil::write_unnamed;
use serde_json::{Map, Value};
use sha2::{Digest, Sha256};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

/// Headers above this size are refused (ours are a few KiB).
const MAX_HEADER: u64 = 64 << 20;

/// Element types that artifacts use (safetensors names).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DType {
    F32,
    F64,
    I32,
    U32,
    I64,
    U8,
    U16,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::U8 => 1,
            DType::U16 => 2,
            DType::F32 | DType::I32 | DType::U32 => 4,
            DType::F64 | DType::I64 => 8,
        }
    }
    pub fn name(self) -> &'static str {
        match self {
            DType::F32 => "F32",
            DType::F64 => "F64",
            DType::I32 => "I32",
            DType::U32 => "U32",
            DType::I64 => "I64",
            DType::U8 => "U8",
            DType::U16 => "U16",
        }
    }
    fn parse(s: &str) -> Option<DType> {
        Some(match s {
            "F32" => DType::F32,
            "F64" => DType::F64,
            "I32" => DType::I32,
            "U32" => DType::U32,
            "I64" => DType::I64,
            "U8" => DType::U8,
            "U16" => DType::U16,
            _ => return None,
        })
    }
}

/// What is wrong with an artifact.
#[derive(Debug, thiserror::Error)]
pub enum ArtifactProblem {
    #[error("{0}")]
    Io(#[from] std::io::Error),
    #[error("not an aha artifact: {0}")]
    NotAnArtifact(String),
    #[error("is a `{found}` artifact, but `{expected}` is needed here")]
    WrongFormat { expected: String, found: String },
    #[error("`{format}` version {found} is newer than this program reads ({supported}); upgrade aha")]
    TooNew { format: String, found: u32, supported: u32 },
    #[error("has no tensor `{0}`")]
    MissingTensor(String),
    #[error("tensor `{name}`: {why}")]
    BadTensor { name: String, why: String },
    #[error("metadata: {0}")]
    Metadata(String),
}

/// An artifact could not be read or written; names the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {problem}", path.display())]
pub struct ArtifactError {
    pub path: PathBuf,
    pub problem: ArtifactProblem,
}

impl ArtifactError {
    pub fn new(path: &Path, problem: impl Into<ArtifactProblem>) -> Self {
        Self { path: path.to_path_buf(), problem: problem.into() }
    }
}

/// Where a tensor lies in the file.
#[derive(Clone, Debug, PartialEq)]
pub struct TensorInfo {
    pub dtype: DType,
    pub shape: Vec<usize>,
    /// Absolute byte offsets in the file.
    pub start: u64,
    pub end: u64,
}

impl TensorInfo {
    pub fn elements(&self) -> usize {
        self.shape.iter().product()
    }
}

/// Quick check used by format detection: 8-byte length then `{`.
pub fn looks_like_safetensors(bytes: &[u8]) -> bool {
    bytes.len() > 9 && bytes[8] == b'{' && u64::from_le_bytes(bytes[..8].try_into().unwrap_or([0xff; 8])) < MAX_HEADER
}

/// Whether the file at `path` starts like an artifact (a safetensors container) rather than a scene file.
pub fn is_artifact_file(path: &Path) -> Result<bool, ArtifactError> {
    let mut head = [0u8; 16];
    let mut f = File::open(path).map_err(|e| ArtifactError::new(path, e))?;
    let n = f.read(&mut head).map_err(|e| ArtifactError::new(path, e))?;
    Ok(looks_like_safetensors(&head[..n]))
}

/// Read `buf.len()` bytes at `offset` without moving a shared file position, so threads may read one artifact at
/// once (a seek followed by a read would let two readers interleave and take each other's bytes).
#[cfg(unix)]
fn read_exact_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    std::os::unix::fs::FileExt::read_exact_at(file, buf, offset)
}

#[cfg(windows)]
fn read_exact_at(file: &File, mut buf: &mut [u8], mut offset: u64) -> std::io::Result<()> {
    while !buf.is_empty() {
        match std::os::windows::fs::FileExt::seek_read(file, buf, offset)? {
            0 => return Err(std::io::ErrorKind::UnexpectedEof.into()),
            n => {
                buf = &mut buf[n..];
                offset += n as u64;
            }
        }
    }
    Ok(())
}

#[cfg(not(any(unix, windows)))]
fn read_exact_at(file: &File, buf: &mut [u8], offset: u64) -> std::io::Result<()> {
    static LOCK: std::sync::Mutex<()> = std::sync::Mutex::new(());
    let _guard = LOCK.lock().unwrap_or_else(|e| e.into_inner());
    let mut f = file;
    f.seek(SeekFrom::Start(offset))?;
    f.read_exact(buf)
}

/// `sha256:<hex>` of a file's content.
pub fn hash_file(path: &Path) -> std::io::Result<String> {
    let mut f = File::open(path)?;
    let mut hasher = Sha256::new();
    let mut buf = vec![0u8; 1 << 20];
    loop {
        let n = f.read(&mut buf)?;
        if n == 0 {
            break;
        }
        hasher.update(&buf[..n]);
    }
    let digest = hasher.finalize();
    Ok(format!("sha256:{}", digest.iter().map(|b| format!("{b:02x}")).collect::<String>()))
}

/// Tensor bytes to be written.
struct PendingTensor {
    name: String,
    dtype: DType,
    shape: Vec<usize>,
    bytes: Vec<u8>,
}

/// Header fields common to every artifact.
#[derive(Clone, Debug)]
pub struct ArtifactMeta {
    format: String,
    format_version: u32,
    entries: BTreeMap<String, String>,
    inputs: BTreeMap<String, String>,
}

/// The command line artifacts record instead of this process's own, while one is set: `aha run` sets each stage's
/// own command (`aha navmap --scene …`), so what a stage writes does not depend on how the pipeline was invoked
/// (`--force`, `--until`) and content-based caching sees the same bytes.
static COMMAND_LINE: std::sync::Mutex<Option<Vec<String>>> = std::sync::Mutex::new(None);

/// Set (or with `None` clear) the command line recorded in the artifacts written from now on.
pub fn set_command_line(words: Option<Vec<String>>) {
    *COMMAND_LINE.lock().unwrap_or_else(|e| e.into_inner()) = words;
}

impl ArtifactMeta {
    /// Metadata for a new artifact of `format` at `format_version`, recording this program and its command line
    /// (see [`set_command_line`]).
    pub fn new(format: &str, format_version: u32) -> Self {
        let mut entries = BTreeMap::new();
        entries.insert("program".into(), format!("aha {}", env!("CARGO_PKG_VERSION")));
        let set = COMMAND_LINE.lock().unwrap_or_else(|e| e.into_inner()).clone();
        let args: Vec<String> = set.unwrap_or_else(|| std::env::args().collect());
        entries.insert("command_line".into(), Value::from(args).to_string());
        Self { format: format.into(), format_version, entries, inputs: BTreeMap::new() }
    }

    /// A format-specific metadata entry.
    pub fn set(&mut self, key: &str, value: impl ToString) -> &mut Self {
        self.entries.insert(key.into(), value.to_string());
        self
    }

    /// Record an input file by its content hash.
    pub fn input(&mut self, path: &Path) -> Result<&mut Self, ArtifactError> {
        let hash = hash_file(path).map_err(|e| ArtifactError::new(path, e))?;
        Ok(self.input_hash(path, hash))
    }

    /// Record an input whose hash ([`hash_file`]) is already known (e.g. computed on another thread).
    pub fn input_hash(&mut self, path: &Path, hash: String) -> &mut Self {
        self.inputs.insert(path.display().to_string(), hash);
        self
    }

    fn to_map(&self) -> Map<String, Value> {
        let mut m = Map::new();
        for (k, v) in &self.entries {
            m.insert(k.clone(), Value::String(v.clone()));
        }
        m.insert("format".into(), Value::String(self.format.clone()));
        m.insert("format_version".into(), Value::String(self.format_version.to_string()));
        let inputs: Map<String, Value> = self.inputs.iter().map(|(k, v)| (k.clone(), Value::String(v.clone()))).collect();
        m.insert("inputs".into(), Value::String(Value::Object(inputs).to_string()));
        m
    }
}

/// The layout of an artifact about to be written: its header bytes and where each tensor goes.
pub struct Plan {
    pub header: Vec<u8>,
    /// Absolute offsets (start) of each tensor, in the order given.
    pub offsets: Vec<u64>,
    pub total_len: u64,
}

/// Lay out `specs` (name, dtype, shape) after a header carrying `meta`.
pub fn plan(meta: &ArtifactMeta, specs: &[(&str, DType, &[usize])]) -> Plan {
    let mut json = Map::new();
    json.insert("__metadata__".into(), Value::Object(meta.to_map()));
    let mut rel = 0u64;
    let mut rel_offsets = Vec::with_capacity(specs.len());
    for (name, dtype, shape) in specs {
        let len = shape.iter().product::<usize>() as u64 * dtype.size() as u64;
        rel_offsets.push(rel);
        let mut t = Map::new();
        t.insert("dtype".into(), Value::String(dtype.name().into()));
        t.insert("shape".into(), Value::from(shape.to_vec()));
        t.insert("data_offsets".into(), Value::from(vec![rel, rel + len]));
        json.insert(name.to_string(), Value::Object(t));
        rel += len;
    }
    let mut text = Value::Object(json).to_string().into_bytes();
    while !text.len().is_multiple_of(8) {
        text.push(b' ');
    }
    let data_start = 8 + text.len() as u64;
    let mut header = (text.len() as u64).to_le_bytes().to_vec();
    header.extend_from_slice(&text);
    Plan { header, offsets: rel_offsets.iter().map(|o| o + data_start).collect(), total_len: data_start + rel }
}

/// Builds an artifact in memory and writes it atomically.
pub struct ArtifactWriter {
    pub meta: ArtifactMeta,
    tensors: Vec<PendingTensor>,
}

impl ArtifactWriter {
    pub fn new(format: &str, format_version: u32) -> Self {
        Self::with_meta(ArtifactMeta::new(format, format_version))
    }

    /// A writer with metadata prepared by the caller (e.g. with input hashes already recorded).
    pub fn with_meta(meta: ArtifactMeta) -> Self {
        Self { meta, tensors: Vec::new() }
    }

    fn push(&mut self, name: &str, dtype: DType, shape: &[usize], bytes: Vec<u8>) {
        debug_assert_eq!(bytes.len(), shape.iter().product::<usize>() * dtype.size());
        self.tensors.push(PendingTensor { name: name.into(), dtype, shape: shape.to_vec(), bytes });
    }

    pub fn f32(&mut self, name: &str, shape: &[usize], data: &[f32]) -> &mut Self {
        self.push(name, DType::F32, shape, data.iter().flat_map(|v| v.to_le_bytes()).collect());
        self
    }
    pub fn f64(&mut self, name: &str, shape: &[usize], data: &[f64]) -> &mut Self {
        self.push(name, DType::F64, shape, data.iter().flat_map(|v| v.to_le_bytes()).collect());
        self
    }
    pub fn u32(&mut self, name: &str, shape: &[usize], data: &[u32]) -> &mut Self {
        self.push(name, DType::U32, shape, data.iter().flat_map(|v| v.to_le_bytes()).collect());
        self
    }
    pub fn i32(&mut self, name: &str, shape: &[usize], data: &[i32]) -> &mut Self {
        self.push(name, DType::I32, shape, data.iter().flat_map(|v| v.to_le_bytes()).collect());
        self
    }
    pub fn u8(&mut self, name: &str, shape: &[usize], data: &[u8]) -> &mut Self {
        self.push(name, DType::U8, shape, data.to_vec());
        self
    }

    pub fn write(&self, path: &Path) -> Result<(), ArtifactError> {
        let specs: Vec<(&str, DType, &[usize])> = self.tensors.iter().map(|t| (t.name.as_str(), t.dtype, t.shape.as_slice())).collect();
        let plan = plan(&self.meta, &specs);
        write_unnamed(path, |w| {
            w.write_all(&plan.header)?;
            for t in &self.tensors {
                w.write_all(&t.bytes)?;
            }
            Ok(())
        })
        .map_err(|e| ArtifactError::new(path, e))
    }
}

/// Writes an artifact whose tensors are filled piece by piece (e.g. one frame at a time), with bounded memory.
pub struct StreamingWriter {
    path: PathBuf,
    file: Option<File>,
    tmp: PathBuf,
    pub plan: Plan,
}

impl StreamingWriter {
    /// Create the (temporary) file, write the header and reserve the data.
    pub fn create(path: &Path, meta: &ArtifactMeta, specs: &[(&str, DType, &[usize])]) -> Result<Self, ArtifactError> {
        let plan = plan(meta, specs);
        let tmp = path.with_file_name(format!(
            ".{}.partial-{}",
            path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default(),
            std::process::id()
        ));
        let err = |e: std::io::Error| ArtifactError::new(path, e);
        let mut file = File::create(&tmp).map_err(err)?;
        file.write_all(&plan.header).map_err(err)?;
        file.set_len(plan.total_len).map_err(err)?;
        Ok(Self { path: path.to_path_buf(), file: Some(file), tmp, plan })
    }

    /// Write `bytes` at `offset` bytes into tensor `index`.
    pub fn write_at(&mut self, index: usize, offset: u64, bytes: &[u8]) -> Result<(), ArtifactError> {
        let at = self.plan.offsets[index] + offset;
        let path = self.path.clone();
        let file = self.file.as_mut().ok_or_else(|| ArtifactError::new(&path, std::io::Error::other("writer already finished")))?;
        file.seek(SeekFrom::Start(at)).and_then(|_| file.write_all(bytes)).map_err(|e| ArtifactError::new(&path, e))
    }

    /// Sync and move the file into place.
    pub fn finish(mut self) -> Result<(), ArtifactError> {
        let err = |e: std::io::Error| ArtifactError::new(&self.path, e);
        if let Some(file) = self.file.take() {
            file.sync_all().map_err(err)?;
        }
        let renamed = std::fs::rename(&self.tmp, &self.path);
        if renamed.is_err() {
            let _ = std::fs::remove_file(&self.tmp);
        }
        renamed.map_err(err)
    }
}

impl Drop for StreamingWriter {
    fn drop(&mut self) {
        if self.file.is_some() {
            let _ = std::fs::remove_file(&self.tmp);
        }
    }
}

/// An opened artifact: its metadata and tensor table; tensor data is read on demand.
#[derive(Debug)]
pub struct Artifact {
    pub path: PathBuf,
    file: File,
    pub metadata: BTreeMap<String, String>,
    pub tensors: BTreeMap<String, TensorInfo>,
    /// Tensor names in file order.
    pub order: Vec<String>,
}

impl Artifact {
    /// Open any artifact (or plain safetensors file), validating the header and the tensor table.
    pub fn open(path: &Path) -> Result<Artifact, ArtifactError> {
        let fail = |p: ArtifactProblem| ArtifactError::new(path, p);
        let not = |why: String| ArtifactError::new(path, ArtifactProblem::NotAnArtifact(why));
        let mut file = File::open(path).map_err(|e| fail(e.into()))?;
        let file_len = file.metadata().map_err(|e| fail(e.into()))?.len();
        if file_len < 8 {
            return Err(not(format!("{file_len} bytes is too short for a header")));
        }
        let mut len_bytes = [0u8; 8];
        file.read_exact(&mut len_bytes).map_err(|e| fail(e.into()))?;
        let header_len = u64::from_le_bytes(len_bytes);
        if header_len > MAX_HEADER || header_len > file_len - 8 {
            return Err(not(format!("header length {header_len} does not fit in a {file_len}-byte file")));
        }
        let mut text = vec![0u8; header_len as usize];
        file.read_exact(&mut text).map_err(|e| fail(e.into()))?;
        let json: Value = serde_json::from_slice(&text).map_err(|e| not(format!("header is not JSON ({e})")))?;
        let Value::Object(obj) = json else {
            return Err(not("header is not a JSON object".into()));
        };
        let data_start = 8 + header_len;
        let data_len = file_len - data_start;
        let mut metadata = BTreeMap::new();
        let mut tensors = BTreeMap::new();
        for (name, v) in obj {
            if name == "__metadata__" {
                let Value::Object(m) = v else {
                    return Err(fail(ArtifactProblem::Metadata("`__metadata__` is not an object".into())));
                };
                for (k, v) in m {
                    let Value::String(s) = v else {
                        return Err(fail(ArtifactProblem::Metadata(format!("`{k}` is not a string"))));
                    };
                    metadata.insert(k, s);
                }
                continue;
            }
            let bad = |why: &str| fail(ArtifactProblem::BadTensor { name: name.clone(), why: why.into() });
            let dtype = v.get("dtype").and_then(Value::as_str).ok_or_else(|| bad("no dtype"))?;
            let dtype = DType::parse(dtype).ok_or_else(|| bad(&format!("unsupported dtype {dtype}")))?;
            let shape = v
                .get("shape")
                .and_then(Value::as_array)
                .ok_or_else(|| bad("no shape"))?
                .iter()
                .map(|d| d.as_u64().map(|d| d as usize).ok_or_else(|| bad("shape entries must be non-negative integers")))
                .collect::<Result<Vec<_>, _>>()?;
            let offs = v.get("data_offsets").and_then(Value::as_array).ok_or_else(|| bad("no data_offsets"))?;
            let (Some(s), Some(e)) = (offs.first().and_then(Value::as_u64), offs.get(1).and_then(Value::as_u64)) else {
                return Err(bad("data_offsets must be two integers"));
            };
            if e < s || e > data_len {
                return Err(bad(&format!("data [{s}, {e}) lies outside the {data_len} data bytes")));
            }
            let elements = shape.iter().try_fold(1u64, |a, &d| a.checked_mul(d as u64)).ok_or_else(|| bad("shape overflows"))?;
            if elements.checked_mul(dtype.size() as u64) != Some(e - s) {
                return Err(bad(&format!(
                    "shape {shape:?} of {} needs {} bytes, but {} are given",
                    dtype.name(),
                    elements.saturating_mul(dtype.size() as u64),
                    e - s
                )));
            }
            tensors.insert(name, TensorInfo { dtype, shape, start: data_start + s, end: data_start + e });
        }
        let mut order: Vec<String> = tensors.keys().cloned().collect();
        order.sort_by_key(|n| tensors[n].start);
        Ok(Artifact { path: path.to_path_buf(), file, metadata, tensors, order })
    }

    /// Open an artifact that must be of `format` with a `format_version` of at most `newest`.
    pub fn open_as(path: &Path, format: &str, newest: u32) -> Result<Artifact, ArtifactError> {
        let a = Artifact::open(path)?;
        let found = a.format().ok_or_else(|| {
            ArtifactError::new(
                path,
                ArtifactProblem::NotAnArtifact(format!("a safetensors file without `format` metadata (expected `{format}`)")),
            )
        })?;
        if found != format {
            return Err(ArtifactError::new(path, ArtifactProblem::WrongFormat { expected: format.into(), found: found.into() }));
        }
        let version = a.format_version()?;
        if version > newest {
            return Err(ArtifactError::new(path, ArtifactProblem::TooNew { format: format.into(), found: version, supported: newest }));
        }
        Ok(a)
    }

    pub fn format(&self) -> Option<&str> {
        self.metadata.get("format").map(String::as_str)
    }

    pub fn format_version(&self) -> Result<u32, ArtifactError> {
        self.metadata
            .get("format_version")
            .and_then(|v| v.parse().ok())
            .ok_or_else(|| self.err(ArtifactProblem::Metadata("`format_version` is missing or not an integer".into())))
    }

    pub fn err(&self, problem: ArtifactProblem) -> ArtifactError {
        ArtifactError::new(&self.path, problem)
    }

    /// A metadata value parsed with `FromStr`.
    pub fn meta_parse<T: std::str::FromStr>(&self, key: &str) -> Result<T, ArtifactError> {
        let raw = self.metadata.get(key).ok_or_else(|| self.err(ArtifactProblem::Metadata(format!("`{key}` is missing"))))?;
        raw.parse().map_err(|_| self.err(ArtifactProblem::Metadata(format!("`{key}` = `{raw}` is not valid"))))
    }

    pub fn tensor(&self, name: &str) -> Result<&TensorInfo, ArtifactError> {
        self.tensors.get(name).ok_or_else(|| self.err(ArtifactProblem::MissingTensor(name.into())))
    }

    /// The tensor `name`, which must have `dtype` and the given shape (`None` entries match any size).
    pub fn require(&self, name: &str, dtype: DType, shape: &[Option<usize>]) -> Result<&TensorInfo, ArtifactError> {
        let t = self.tensor(name)?;
        let ok = t.dtype == dtype && t.shape.len() == shape.len() && t.shape.iter().zip(shape).all(|(&a, b)| b.is_none_or(|b| a == b));
        if !ok {
            let want: Vec<String> = shape.iter().map(|d| d.map_or("*".into(), |d| d.to_string())).collect();
            return Err(self.err(ArtifactProblem::BadTensor {
                name: name.into(),
                why: format!("is {} {:?}, expected {} [{}]", t.dtype.name(), t.shape, dtype.name(), want.join(", ")),
            }));
        }
        Ok(t)
    }

    /// Raw bytes `[offset, offset + len)` of a tensor's data.
    pub fn read_bytes(&self, name: &str, offset: u64, len: u64) -> Result<Vec<u8>, ArtifactError> {
        let t = self.tensor(name)?;
        if offset.checked_add(len).is_none_or(|e| e > t.end - t.start) {
            return Err(
                self.err(ArtifactProblem::BadTensor { name: name.into(), why: format!("read of {len} bytes at {offset} is out of range") })
            );
        }
        let mut buf = vec![0u8; len as usize];
        read_exact_at(&self.file, &mut buf, t.start + offset).map_err(|e| self.err(e.into()))?;
        Ok(buf)
    }

    fn read_typed<T: Copy, const N: usize>(
        &self,
        name: &str,
        dtype: DType,
        start: usize,
        count: usize,
        conv: fn([u8; N]) -> T,
    ) -> Result<Vec<T>, ArtifactError> {
        let t = self.tensor(name)?;
        if t.dtype != dtype {
            return Err(self
                .err(ArtifactProblem::BadTensor { name: name.into(), why: format!("is {}, expected {}", t.dtype.name(), dtype.name()) }));
        }
        let bytes = self.read_bytes(name, (start * N) as u64, (count * N) as u64)?;
        Ok(bytes.chunks_exact(N).map(|c| conv(c.try_into().unwrap_or([0; N]))).collect())
    }

    /// `count` f32 elements of a tensor from element `start`.
    pub fn read_f32_range(&self, name: &str, start: usize, count: usize) -> Result<Vec<f32>, ArtifactError> {
        self.read_typed(name, DType::F32, start, count, f32::from_le_bytes)
    }

    pub fn read_f32(&self, name: &str) -> Result<Vec<f32>, ArtifactError> {
        let n = self.tensor(name)?.elements();
        self.read_f32_range(name, 0, n)
    }

    pub fn read_f64(&self, name: &str) -> Result<Vec<f64>, ArtifactError> {
        let n = self.tensor(name)?.elements();
        self.read_typed(name, DType::F64, 0, n, f64::from_le_bytes)
    }

    pub fn read_u32(&self, name: &str) -> Result<Vec<u32>, ArtifactError> {
        let n = self.tensor(name)?.elements();
        self.read_typed(name, DType::U32, 0, n, u32::from_le_bytes)
    }

    pub fn read_i32(&self, name: &str) -> Result<Vec<i32>, ArtifactError> {
        let n = self.tensor(name)?.elements();
        self.read_typed(name, DType::I32, 0, n, i32::from_le_bytes)
    }

    pub fn read_u8(&self, name: &str) -> Result<Vec<u8>, ArtifactError> {
        let t = self.tensor(name)?;
        if t.dtype != DType::U8 {
            return Err(self.err(ArtifactProblem::BadTensor { name: name.into(), why: format!("is {}, expected U8", t.dtype.name()) }));
        }
        self.read_bytes(name, 0, t.end - t.start)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmpdir(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("gs-core-artifact-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn write_read_and_refuse_wrong_or_newer_formats() {
        let dir = tmpdir("rw");
        let path = dir.join("a.bin");
        let mut w = ArtifactWriter::new("aha.test", 2);
        w.meta.set("cell_size", 0.05);
        w.f32("grid", &[2, 3], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]).u8("mask", &[3], &[1, 0, 1]).f64("m", &[1], &[0.5]);
        w.write(&path).unwrap();
        let a = Artifact::open_as(&path, "aha.test", 2).unwrap();
        assert_eq!(a.read_f32("grid").unwrap(), vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(a.read_f32_range("grid", 4, 2).unwrap(), vec![5.0, 6.0]);
        assert_eq!(a.read_u8("mask").unwrap(), vec![1, 0, 1]);
        assert_eq!(a.meta_parse::<f64>("cell_size").unwrap(), 0.05);
        assert!(a.metadata["program"].starts_with("aha "));
        let e = Artifact::open_as(&path, "aha.navmap", 1).unwrap_err().to_string();
        assert!(e.contains("a.bin") && e.contains("aha.test") && e.contains("aha.navmap"), "{e}");
        let e = Artifact::open_as(&path, "aha.test", 1).unwrap_err().to_string();
        assert!(e.contains("newer"), "{e}");
        assert!(a.read_f32("mask").is_err());
        assert!(matches!(a.read_f32("nope").unwrap_err().problem, ArtifactProblem::MissingTensor(_)));
        // No temporary files are left behind.
        assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1);
    }

    #[test]
    fn corrupt_headers_are_errors() {
        let dir = tmpdir("bad");
        let path = dir.join("b.bin");
        let mut w = ArtifactWriter::new("aha.test", 1);
        w.f32("x", &[4], &[1.0; 4]);
        w.write(&path).unwrap();
        let good = std::fs::read(&path).unwrap();
        for cut in [0, 3, 8, 20, good.len() - 1] {
            std::fs::write(&path, &good[..cut]).unwrap();
            assert!(Artifact::open(&path).is_err(), "truncated at {cut}");
        }
        let mut huge = good.clone();
        huge[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        std::fs::write(&path, &huge).unwrap();
        assert!(Artifact::open(&path).unwrap_err().to_string().contains("header length"));
    }
}
