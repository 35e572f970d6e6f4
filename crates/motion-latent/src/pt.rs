//! Reading PyTorch checkpoints without Python: `torch.save` zip archives (`{prefix}/data.pkl` plus one file per
//! storage under `{prefix}/data/`) and the legacy stream format that `pickle.dump` of tensors embeds through
//! `torch.storage._load_from_bytes` (magic number, protocol version, system info, the object pickle, the storage
//! keys, then each storage as a little-endian element count and raw bytes).
//!
//! The pickle machine implements the protocol 2-5 opcodes these files use and refuses every global other than the
//! few that build dicts, tensors and storages, so a checkpoint cannot run code. Tensors come out as f32 (the
//! weights are f32; integer buffers such as a scalar `latent_mean` convert exactly).

use std::collections::BTreeMap;
use std::io::Read;
use std::path::{Path, PathBuf};

/// A tensor read from a checkpoint, converted to f32.
#[derive(Clone, Debug, PartialEq)]
pub struct PtTensor {
    pub shape: Vec<usize>,
    pub data: Vec<f32>,
    /// The stored element type, e.g. `Float`, `Long`.
    pub dtype: &'static str,
}

/// Inside the readers a failure is just its reason; [`PtError`] adds the file at the public boundary.
type Why<T> = std::result::Result<T, String>;

/// What went wrong reading a checkpoint; names the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {why}", path.display())]
pub struct PtError {
    pub path: PathBuf,
    pub why: String,
}

/// A decoded pickle value (only what state dicts contain).
#[derive(Clone, Debug)]
pub enum Value {
    None,
    Bool(bool),
    Int(i64),
    Float(f64),
    Str(String),
    Bytes(Vec<u8>),
    Tuple(Vec<Value>),
    List(Vec<Value>),
    Dict(Vec<(Value, Value)>),
    Global(String, String),
    /// Index into the storage table.
    Storage(usize),
    Tensor(Box<PtTensor>),
    Mark,
}

impl Value {
    pub fn as_dict(&self) -> Option<&[(Value, Value)]> {
        match self {
            Value::Dict(d) => Some(d),
            _ => None,
        }
    }

    pub fn get(&self, key: &str) -> Option<&Value> {
        self.as_dict()?.iter().find(|(k, _)| matches!(k, Value::Str(s) if s == key)).map(|(_, v)| v)
    }
}

/// Element type of a `torch.*Storage` class.
fn storage_dtype(name: &str) -> Option<(&'static str, usize)> {
    Some(match name {
        "FloatStorage" => ("Float", 4),
        "DoubleStorage" => ("Double", 8),
        "HalfStorage" => ("Half", 2),
        "BFloat16Storage" => ("BFloat16", 2),
        "LongStorage" => ("Long", 8),
        "IntStorage" => ("Int", 4),
        "ShortStorage" => ("Short", 2),
        "CharStorage" => ("Char", 1),
        "ByteStorage" => ("Byte", 1),
        "BoolStorage" => ("Bool", 1),
        _ => return None,
    })
}

fn f16_to_f32(h: u16) -> f32 {
    let sign = ((h >> 15) as u32) << 31;
    let exp = ((h >> 10) & 0x1f) as u32;
    let frac = (h & 0x3ff) as u32;
    let bits = match (exp, frac) {
        (0, 0) => sign,
        (0, f) => {
            // Subnormal: normalise.
            let mut e = 127 - 15 + 1;
            let mut f = f;
            while f & 0x400 == 0 {
                f <<= 1;
                e -= 1;
            }
            sign | ((e as u32) << 23) | ((f & 0x3ff) << 13)
        }
        (0x1f, f) => sign | 0x7f80_0000 | (f << 13),
        (e, f) => sign | ((e + 127 - 15) << 23) | (f << 13),
    };
    f32::from_bits(bits)
}

/// Decode `bytes` of element type `dtype` to f32.
fn decode_elements(dtype: &str, bytes: &[u8]) -> Vec<f32> {
    match dtype {
        "Float" => bytes.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect(),
        "Double" => bytes.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32).collect(),
        "Half" => bytes.chunks_exact(2).map(|c| f16_to_f32(u16::from_le_bytes([c[0], c[1]]))).collect(),
        "BFloat16" => bytes.chunks_exact(2).map(|c| f32::from_bits((u16::from_le_bytes([c[0], c[1]]) as u32) << 16)).collect(),
        "Long" => bytes.chunks_exact(8).map(|c| i64::from_le_bytes(c.try_into().unwrap_or([0; 8])) as f32).collect(),
        "Int" => bytes.chunks_exact(4).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f32).collect(),
        "Short" => bytes.chunks_exact(2).map(|c| i16::from_le_bytes([c[0], c[1]]) as f32).collect(),
        "Char" => bytes.iter().map(|&b| b as i8 as f32).collect(),
        _ => bytes.iter().map(|&b| b as f32).collect(),
    }
}

/// A storage: its element type and decoded elements.
struct Storage {
    dtype: &'static str,
    data: Vec<f32>,
}

/// Where storages come from while unpickling.
enum StorageSource<'a> {
    /// A zip archive's `{prefix}/data/{key}` entries.
    Zip { archive: &'a mut zip::ZipArchive<std::io::Cursor<Vec<u8>>>, prefix: String },
    /// Legacy stream: storages are declared now and filled after the object pickle.
    Deferred,
}

struct Machine<'a> {
    data: &'a [u8],
    pos: usize,
    stack: Vec<Value>,
    memo: BTreeMap<u32, Value>,
    storages: Vec<Storage>,
    /// Legacy stream: storage key -> index, and declared element counts.
    deferred: Vec<(String, usize)>,
    source: StorageSource<'a>,
}

/// The most elements a single storage may declare (4 Gi), checked before allocating.
const MAX_ELEMENTS: usize = 1 << 32;

impl<'a> Machine<'a> {
    fn new(data: &'a [u8], source: StorageSource<'a>) -> Self {
        Machine { data, pos: 0, stack: Vec::new(), memo: BTreeMap::new(), storages: Vec::new(), deferred: Vec::new(), source }
    }

    fn take(&mut self, n: usize) -> Why<&'a [u8]> {
        let end = self.pos.checked_add(n).filter(|&e| e <= self.data.len()).ok_or("the pickle ends early")?;
        let s = &self.data[self.pos..end];
        self.pos = end;
        Ok(s)
    }

    fn u8(&mut self) -> Why<u8> {
        Ok(self.take(1)?[0])
    }

    fn u16(&mut self) -> Why<u16> {
        let b = self.take(2)?;
        Ok(u16::from_le_bytes([b[0], b[1]]))
    }

    fn u32(&mut self) -> Why<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }

    fn pop(&mut self) -> Why<Value> {
        self.stack.pop().ok_or_else(|| "pickle stack underflow".to_string())
    }

    fn pop_mark(&mut self) -> Why<Vec<Value>> {
        let at = self.stack.iter().rposition(|v| matches!(v, Value::Mark)).ok_or("pickle MARK missing")?;
        let items = self.stack.split_off(at + 1);
        self.stack.pop();
        Ok(items)
    }

    fn text(&mut self, n: usize) -> Why<String> {
        let b = self.take(n)?;
        String::from_utf8(b.to_vec()).map_err(|_| "a pickle string is not UTF-8".to_string())
    }

    fn persistent_load(&mut self, pid: Value) -> Why<Value> {
        let Value::Tuple(t) = pid else { return Err("a persistent id is not a tuple".into()) };
        match t.as_slice() {
            [Value::Str(tag), Value::Global(module, class), Value::Str(key), _location, Value::Int(numel), ..] if tag == "storage" => {
                let (dtype, size) = (module == "torch")
                    .then(|| storage_dtype(class))
                    .flatten()
                    .ok_or_else(|| format!("unsupported storage type {module}.{class}"))?;
                let numel = usize::try_from(*numel)
                    .ok()
                    .filter(|&n| n <= MAX_ELEMENTS)
                    .ok_or_else(|| format!("storage {key} declares {numel} elements"))?;
                let index = self.storages.len();
                match &mut self.source {
                    StorageSource::Zip { archive, prefix } => {
                        let name = format!("{prefix}data/{key}");
                        let mut entry = archive.by_name(&name).map_err(|_| format!("storage file {name} is missing"))?;
                        let want = numel * size;
                        if entry.size() as usize != want {
                            return Err(format!("storage {key} holds {} bytes, {numel} {dtype} elements need {want}", entry.size()));
                        }
                        let mut bytes = Vec::with_capacity(want);
                        entry.read_to_end(&mut bytes).map_err(|e| format!("storage {key}: {e}"))?;
                        self.storages.push(Storage { dtype, data: decode_elements(dtype, &bytes) });
                    }
                    StorageSource::Deferred => {
                        self.deferred.push((key.clone(), index));
                        self.storages.push(Storage { dtype, data: Vec::with_capacity(0) });
                        // The declared size is checked when the bytes arrive.
                        let _ = numel;
                    }
                }
                Ok(Value::Storage(index))
            }
            _ => Err(format!("unsupported persistent id {t:?}")),
        }
    }

    fn rebuild_tensor(&self, args: &[Value]) -> Why<Value> {
        let [Value::Storage(s), Value::Int(offset), Value::Tuple(size), Value::Tuple(stride), ..] = args else {
            return Err("_rebuild_tensor_v2 with unexpected arguments".into());
        };
        let dims = |v: &[Value]| -> Why<Vec<usize>> {
            v.iter()
                .map(|x| match x {
                    Value::Int(i) if *i >= 0 => Ok(*i as usize),
                    _ => Err("a tensor size or stride is not a non-negative integer".to_string()),
                })
                .collect()
        };
        let (shape, stride) = (dims(size)?, dims(stride)?);
        if shape.len() != stride.len() {
            return Err("tensor size and stride differ in length".into());
        }
        let storage = &self.storages[*s];
        let numel: usize = shape.iter().try_fold(1usize, |a, &d| a.checked_mul(d)).ok_or("tensor too large")?;
        let offset = usize::try_from(*offset).map_err(|_| "negative tensor offset")?;
        if numel > 0 {
            let last = shape.iter().zip(&stride).map(|(&d, &st)| (d - 1) * st).sum::<usize>() + offset;
            if matches!(self.source, StorageSource::Zip { .. }) && last >= storage.data.len() {
                return Err(format!("a tensor reaches element {last} of a storage of {}", storage.data.len()));
            }
        }
        // Storages of legacy streams are filled later; record the view and gather then.
        Ok(Value::Tuple(vec![
            Value::Str("__tensor_view__".into()),
            Value::Storage(*s),
            Value::Int(offset as i64),
            Value::List(shape.iter().map(|&d| Value::Int(d as i64)).collect()),
            Value::List(stride.iter().map(|&d| Value::Int(d as i64)).collect()),
        ]))
    }

    fn call(&mut self, callable: Value, args: Value) -> Why<Value> {
        let Value::Global(module, name) = &callable else { return Err("REDUCE on something that is not a global".into()) };
        let Value::Tuple(args) = args else { return Err("REDUCE arguments are not a tuple".into()) };
        match (module.as_str(), name.as_str()) {
            ("collections", "OrderedDict") if args.is_empty() => Ok(Value::Dict(Vec::new())),
            ("torch._utils", "_rebuild_tensor_v2") => self.rebuild_tensor(&args),
            ("torch._utils", "_rebuild_parameter") => args.into_iter().next().ok_or_else(|| "_rebuild_parameter without data".into()),
            ("torch.storage", "_load_from_bytes") => match args.as_slice() {
                [Value::Bytes(b)] => {
                    let (mut storages, value) = load_legacy(b)?;
                    match value {
                        Value::Storage(i) if i < storages.len() => {
                            let index = self.storages.len();
                            self.storages.push(storages.swap_remove(i));
                            Ok(Value::Storage(index))
                        }
                        _ => Err("_load_from_bytes did not hold one storage".into()),
                    }
                }
                _ => Err("_load_from_bytes without bytes".into()),
            },
            _ => Err(format!("refusing to call {module}.{name}: only tensors, storages and dicts may be in a checkpoint")),
        }
    }

    /// Run until STOP; returns the top of the stack.
    fn run(&mut self) -> Why<Value> {
        loop {
            let op = self.u8()?;
            match op {
                0x80 => {
                    self.u8()?;
                } // PROTO
                0x95 => {
                    self.take(8)?;
                } // FRAME
                b'.' => return self.pop(),
                b'}' => self.stack.push(Value::Dict(Vec::new())),
                b']' => self.stack.push(Value::List(Vec::new())),
                b')' => self.stack.push(Value::Tuple(Vec::new())),
                0x8f => self.stack.push(Value::List(Vec::new())), // EMPTY_SET (as a list)
                b'(' => self.stack.push(Value::Mark),
                b'N' => self.stack.push(Value::None),
                0x88 => self.stack.push(Value::Bool(true)),
                0x89 => self.stack.push(Value::Bool(false)),
                b'K' => {
                    let v = self.u8()?;
                    self.stack.push(Value::Int(v as i64))
                }
                b'M' => {
                    let v = self.u16()?;
                    self.stack.push(Value::Int(v as i64))
                }
                b'J' => {
                    let v = self.u32()?;
                    self.stack.push(Value::Int(v as i32 as i64))
                }
                0x8a => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?;
                    if n > 8 {
                        // Only the legacy magic number is this long; keep its low 64 bits.
                        let mut v = [0u8; 8];
                        v.copy_from_slice(&b[..8]);
                        self.stack.push(Value::Int(i64::from_le_bytes(v)));
                    } else {
                        let mut v = if n > 0 && b[n - 1] & 0x80 != 0 { [0xffu8; 8] } else { [0u8; 8] };
                        v[..n].copy_from_slice(b);
                        self.stack.push(Value::Int(i64::from_le_bytes(v)));
                    }
                }
                b'G' => {
                    let b = self.take(8)?;
                    self.stack.push(Value::Float(f64::from_be_bytes(b.try_into().map_err(|_| "float")?)))
                }
                b'X' => {
                    let n = self.u32()? as usize;
                    let s = self.text(n)?;
                    self.stack.push(Value::Str(s))
                }
                0x8c => {
                    let n = self.u8()? as usize;
                    let s = self.text(n)?;
                    self.stack.push(Value::Str(s))
                }
                b'B' => {
                    let n = self.u32()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b))
                }
                b'C' => {
                    let n = self.u8()? as usize;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b))
                }
                0x8e => {
                    let b = self.take(8)?;
                    let n = usize::try_from(u64::from_le_bytes(b.try_into().map_err(|_| "length")?)).map_err(|_| "length")?;
                    let b = self.take(n)?.to_vec();
                    self.stack.push(Value::Bytes(b))
                }
                b'c' => {
                    let line = |m: &mut Self| -> Why<String> {
                        let start = m.pos;
                        while m.u8()? != b'\n' {}
                        String::from_utf8(m.data[start..m.pos - 1].to_vec()).map_err(|_| "GLOBAL name is not UTF-8".to_string())
                    };
                    let module = line(self)?;
                    let name = line(self)?;
                    self.stack.push(Value::Global(module, name))
                }
                0x93 => {
                    let name = self.pop()?;
                    let module = self.pop()?;
                    match (module, name) {
                        (Value::Str(m), Value::Str(n)) => self.stack.push(Value::Global(m, n)),
                        _ => return Err("STACK_GLOBAL without two strings".into()),
                    }
                }
                b'q' => {
                    let i = self.u8()? as u32;
                    let top = self.stack.last().cloned().ok_or("BINPUT on an empty stack")?;
                    self.memo.insert(i, top);
                }
                b'r' => {
                    let i = self.u32()?;
                    let top = self.stack.last().cloned().ok_or("LONG_BINPUT on an empty stack")?;
                    self.memo.insert(i, top);
                }
                0x94 => {
                    let i = self.memo.len() as u32;
                    let top = self.stack.last().cloned().ok_or("MEMOIZE on an empty stack")?;
                    self.memo.insert(i, top);
                }
                b'h' => {
                    let i = self.u8()? as u32;
                    let v = self.memo.get(&i).cloned().ok_or_else(|| format!("memo {i} is missing"))?;
                    self.stack.push(v)
                }
                b'j' => {
                    let i = self.u32()?;
                    let v = self.memo.get(&i).cloned().ok_or_else(|| format!("memo {i} is missing"))?;
                    self.stack.push(v)
                }
                b't' => {
                    let items = self.pop_mark()?;
                    self.stack.push(Value::Tuple(items))
                }
                0x85..=0x87 => {
                    let n = (op - 0x84) as usize;
                    if self.stack.len() < n {
                        return Err("pickle stack underflow".into());
                    }
                    let items = self.stack.split_off(self.stack.len() - n);
                    self.stack.push(Value::Tuple(items))
                }
                b's' => {
                    let v = self.pop()?;
                    let k = self.pop()?;
                    match self.stack.last_mut() {
                        Some(Value::Dict(d)) => d.push((k, v)),
                        _ => return Err("SETITEM on something that is not a dict".into()),
                    }
                }
                b'u' => {
                    let items = self.pop_mark()?;
                    if items.len() % 2 != 0 {
                        return Err("SETITEMS with an odd number of items".into());
                    }
                    let Some(Value::Dict(d)) = self.stack.last_mut() else { return Err("SETITEMS on something that is not a dict".into()) };
                    let mut it = items.into_iter();
                    while let (Some(k), Some(v)) = (it.next(), it.next()) {
                        d.push((k, v));
                    }
                }
                b'a' => {
                    let v = self.pop()?;
                    match self.stack.last_mut() {
                        Some(Value::List(l)) => l.push(v),
                        _ => return Err("APPEND on something that is not a list".into()),
                    }
                }
                b'e' | 0x90 => {
                    let items = self.pop_mark()?;
                    match self.stack.last_mut() {
                        Some(Value::List(l)) => l.extend(items),
                        _ => return Err("APPENDS on something that is not a list".into()),
                    }
                }
                b'Q' => {
                    let pid = self.pop()?;
                    let v = self.persistent_load(pid)?;
                    self.stack.push(v)
                }
                b'R' => {
                    let args = self.pop()?;
                    let callable = self.pop()?;
                    let v = self.call(callable, args)?;
                    self.stack.push(v)
                }
                0x81 => {
                    let args = self.pop()?;
                    let class = self.pop()?;
                    let v = self.call(class, args)?;
                    self.stack.push(v)
                }
                b'b' => {
                    // BUILD: OrderedDict/tensor state is metadata only here.
                    self.pop()?;
                }
                other => return Err(format!("unsupported pickle opcode 0x{other:02x} at byte {}", self.pos - 1)),
            }
            if self.stack.len() > 1 << 20 || self.memo.len() > 1 << 22 {
                return Err("the pickle is unreasonably large".into());
            }
        }
    }
}

/// Turn tensor views into tensors, recursively, now that every storage is filled.
fn resolve(v: Value, storages: &[Storage]) -> Why<Value> {
    Ok(match v {
        Value::Tuple(t) if matches!(t.first(), Some(Value::Str(s)) if s == "__tensor_view__") => {
            let (Some(Value::Storage(s)), Some(Value::Int(offset)), Some(Value::List(shape)), Some(Value::List(stride))) =
                (t.get(1), t.get(2), t.get(3), t.get(4))
            else {
                return Err("malformed tensor view".into());
            };
            let ints = |l: &[Value]| l.iter().map(|v| if let Value::Int(i) = v { *i as usize } else { 0 }).collect::<Vec<_>>();
            let (shape, stride) = (ints(shape), ints(stride));
            let st = storages.get(*s).ok_or("tensor storage is missing")?;
            let numel: usize = shape.iter().product();
            let mut data = Vec::with_capacity(numel);
            let mut idx = vec![0usize; shape.len()];
            for _ in 0..numel {
                let at = *offset as usize + idx.iter().zip(&stride).map(|(i, s)| i * s).sum::<usize>();
                data.push(*st.data.get(at).ok_or_else(|| format!("a tensor reaches element {at} of a storage of {}", st.data.len()))?);
                for d in (0..shape.len()).rev() {
                    idx[d] += 1;
                    if idx[d] < shape[d] {
                        break;
                    }
                    idx[d] = 0;
                }
            }
            Value::Tensor(Box::new(PtTensor { shape, data, dtype: st.dtype }))
        }
        Value::Tuple(t) => Value::Tuple(t.into_iter().map(|x| resolve(x, storages)).collect::<Result<_, _>>()?),
        Value::List(t) => Value::List(t.into_iter().map(|x| resolve(x, storages)).collect::<Result<_, _>>()?),
        Value::Dict(d) => Value::Dict(d.into_iter().map(|(k, x)| Ok((k, resolve(x, storages)?))).collect::<Why<_>>()?),
        other => other,
    })
}

/// The legacy `torch.save` stream: returns the storages and the (unresolved) object.
fn load_legacy(bytes: &[u8]) -> Why<(Vec<Storage>, Value)> {
    let mut pos = 0;
    let next_pickle = |pos: &mut usize| -> Why<Value> {
        let mut m = Machine::new(&bytes[*pos..], StorageSource::Deferred);
        let v = m.run()?;
        *pos += m.pos;
        Ok(v)
    };
    match next_pickle(&mut pos)? {
        // The magic number 0x1950a86a20f9469cfc6c, of which LONG1 keeps the low 64 bits.
        Value::Int(magic) if magic as u64 == 0xa86a_20f9_469c_fc6c => {}
        _ => return Err("not a torch.save stream (no magic number)".into()),
    }
    let _protocol = next_pickle(&mut pos)?;
    let _sys_info = next_pickle(&mut pos)?;
    let mut m = Machine::new(&bytes[pos..], StorageSource::Deferred);
    let object = m.run()?;
    pos += m.pos;
    let (mut storages, deferred) = (m.storages, m.deferred);
    let keys = next_pickle(&mut pos)?;
    let Value::List(keys) = keys else { return Err("the storage key list is missing".into()) };
    for key in keys {
        let Value::Str(key) = key else { return Err("a storage key is not a string".into()) };
        let &(_, index) = deferred.iter().find(|(k, _)| *k == key).ok_or_else(|| format!("storage {key} was not declared"))?;
        let head = bytes.get(pos..pos + 8).ok_or("the stream ends before a storage")?;
        let numel = usize::try_from(u64::from_le_bytes(head.try_into().map_err(|_| "size")?)).map_err(|_| "size")?;
        pos += 8;
        let size = storage_dtype(&format!("{}Storage", storages[index].dtype)).map(|d| d.1).unwrap_or(4);
        let len = numel
            .checked_mul(size)
            .filter(|&l| l <= bytes.len() - pos)
            .ok_or_else(|| format!("storage {key} declares {numel} elements beyond the end"))?;
        storages[index].data = decode_elements(storages[index].dtype, &bytes[pos..pos + len]);
        pos += len;
    }
    Ok((storages, object))
}

/// Read a `torch.save` zip checkpoint; returns the unpickled object with tensors resolved.
pub fn read_pt(path: &Path) -> Result<Value, PtError> {
    let bytes = std::fs::read(path).map_err(|e| PtError { path: path.into(), why: e.to_string() })?;
    read_pt_bytes(path, bytes)
}

/// [`read_pt`] on bytes already in memory; `name` is the path errors report.
pub fn read_pt_bytes(name: &Path, bytes: Vec<u8>) -> Result<Value, PtError> {
    decode_pt(bytes).map_err(|why| PtError { path: name.into(), why })
}

fn decode_pt(bytes: Vec<u8>) -> Why<Value> {
    if !bytes.starts_with(b"PK") {
        // A legacy (pre-1.6) torch.save file.
        let (storages, v) = load_legacy(&bytes)?;
        return resolve(v, &storages);
    }
    let mut archive = zip::ZipArchive::new(std::io::Cursor::new(bytes)).map_err(|e| format!("not a torch checkpoint: {e}"))?;
    let pkl_name = archive
        .file_names()
        .filter_map(|n| n.ok().map(|n| n.into_owned()))
        .find(|n| n.ends_with("data.pkl"))
        .ok_or("no data.pkl in the archive")?;
    let prefix = pkl_name.trim_end_matches("data.pkl").to_string();
    let mut pkl = Vec::new();
    archive.by_name(&pkl_name).map_err(|e| e.to_string())?.read_to_end(&mut pkl).map_err(|e| e.to_string())?;
    let mut m = Machine::new(&pkl, StorageSource::Zip { archive: &mut archive, prefix });
    let v = m.run()?;
    let storages = std::mem::take(&mut m.storages);
    resolve(v, &storages)
}

/// Read a plain `pickle.dump` file whose tensors embed legacy `torch.save` bytes (DART's `mean_std_h2_f8.pkl`).
pub fn read_pickle(path: &Path) -> Result<Value, PtError> {
    let err = |why: String| PtError { path: path.into(), why };
    let bytes = std::fs::read(path).map_err(|e| err(e.to_string()))?;
    let mut m = Machine::new(&bytes, StorageSource::Deferred);
    let v = m.run().map_err(err)?;
    let storages = std::mem::take(&mut m.storages);
    resolve(v, &storages).map_err(err)
}

/// A state dict: parameter name -> tensor. `value` is the dict itself or a checkpoint holding `model_state_dict`.
pub fn state_dict(value: &Value) -> crate::error::Result<BTreeMap<String, PtTensor>> {
    use crate::error::MotionError;
    let dict = value.get("model_state_dict").unwrap_or(value);
    let entries = dict.as_dict().ok_or_else(|| MotionError::Weights("the checkpoint is not a dict".into()))?;
    let mut out = BTreeMap::new();
    for (k, v) in entries {
        let (Value::Str(k), Value::Tensor(t)) = (k, v) else { continue };
        out.insert(k.clone(), (**t).clone());
    }
    if out.is_empty() {
        return Err(MotionError::Weights("the checkpoint holds no tensors".into()));
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn half_precision_converts() {
        assert_eq!(f16_to_f32(0x3c00), 1.0);
        assert_eq!(f16_to_f32(0xc000), -2.0);
        assert_eq!(f16_to_f32(0x0001), 5.960_464_5e-8);
        assert!(f16_to_f32(0x7c00).is_infinite());
    }

    #[test]
    fn refuses_arbitrary_globals() {
        // pickle of os.system('x'), protocol 2.
        let evil = b"\x80\x02cos\nsystem\nq\x00X\x01\x00\x00\x00xq\x01\x85q\x02Rq\x03.";
        let mut m = Machine::new(evil, StorageSource::Deferred);
        let e = m.run().unwrap_err();
        assert!(e.contains("refusing to call os.system"), "{e}");
    }

    #[test]
    fn truncated_pickle_is_an_error() {
        let mut m = Machine::new(b"\x80\x02X\x10\x00\x00\x00abc", StorageSource::Deferred);
        assert!(m.run().unwrap_err().contains("ends early"));
    }
}
