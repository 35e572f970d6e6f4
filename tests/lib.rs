//! Test support for the `aha` workspace.
//!
//! Tests read real inputs and reference outputs from the `shared/` folder that sits beside the checkout
//! (`../shared` from the workspace root). The shipped program never reads it; tests that need it skip with a
//! message when it is absent, so `cargo test` still passes on a machine without it — through one macro,
//! [`shared_or_skip!`]. `AHA_SHARED` overrides the location; `AHA_REQUIRE_SHARED=1` turns every such skip into a
//! failure (CI sets it).

use std::path::{Path, PathBuf};

/// The workspace root (the folder holding the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."))
}

/// Whether a test that needs `../shared` must fail instead of skipping when it is absent (`AHA_REQUIRE_SHARED=1`,
/// which `.ci/run` sets: CI has `../shared`, so a skip there would hide a test that never ran).
pub fn shared_required() -> bool {
    std::env::var_os("AHA_REQUIRE_SHARED").is_some_and(|v| !v.is_empty() && v != "0")
}

/// The `shared/` folder, if present.
pub fn shared_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("AHA_SHARED") {
        Some(d) => PathBuf::from(d),
        None => workspace_root().join("..").join("shared"),
    };
    dir.join("README.md").is_file().then_some(dir)
}

/// Report a missing shared input: a skip message, or (with `AHA_REQUIRE_SHARED=1`) a panic that fails the test.
pub fn missing(why: &str) {
    if shared_required() {
        panic!("AHA_REQUIRE_SHARED is set, but {why}");
    }
    eprintln!("skipping: {why}");
}

/// A file below `shared/`, or `None` (after [`missing`] said why) when `shared/` or the file is absent.
pub fn shared_file(relative: &str) -> Option<PathBuf> {
    let Some(dir) = shared_dir() else {
        missing("../shared is absent (set AHA_SHARED to its location to run this test)");
        return None;
    };
    let path = dir.join(relative);
    if path.exists() {
        Some(path)
    } else {
        missing(&format!("{} is missing from shared/", path.display()));
        None
    }
}

/// What [`shared_or_skip!`] accepts: a path below `shared/` (looked up with [`shared_file`]), or an `Option` that a
/// helper built from shared inputs (its `None` has already been reported through [`missing`]).
pub trait SharedInput {
    type Output;
    fn resolve(self) -> Option<Self::Output>;
}

impl SharedInput for &str {
    type Output = PathBuf;
    fn resolve(self) -> Option<PathBuf> {
        shared_file(self)
    }
}

impl SharedInput for &String {
    type Output = PathBuf;
    fn resolve(self) -> Option<PathBuf> {
        shared_file(self)
    }
}

impl SharedInput for String {
    type Output = PathBuf;
    fn resolve(self) -> Option<PathBuf> {
        shared_file(&self)
    }
}

impl<T> SharedInput for Option<T> {
    type Output = T;
    fn resolve(self) -> Option<T> {
        self
    }
}

/// The one way a test skips for want of `../shared`: evaluates to the shared path (or the helper's value), or
/// skips — `return` by default, or the given statement (`continue` in a loop over cases, so the other cases still
/// run). With `AHA_REQUIRE_SHARED=1` a missing input fails the test instead.
///
/// ```ignore
/// let scene = shared_or_skip!("data/scenes/gshairlod_donut/fused.ply");
/// let model = shared_or_skip!(tiny_model());           // a helper returning Option<_> via shared_file
/// for case in CASES { let p = shared_or_skip!(&format!("golden/render/{case}.npz"), continue); }
/// ```
#[macro_export]
macro_rules! shared_or_skip {
    ($input:expr) => {
        $crate::shared_or_skip!($input, return)
    };
    ($input:expr, $skip:expr) => {
        match $crate::SharedInput::resolve($input) {
            Some(v) => v,
            None => $skip,
        }
    };
}

/// A fresh, empty scratch folder under the target directory, unique to `name` and this process. The folders of
/// earlier runs with the same name (`NAME-PID`) are removed first, so scratch space does not grow run after run
/// (the demo's alone holds 2.4 GB of Gaussian tracks).
pub fn scratch_dir(name: &str) -> PathBuf {
    let root = workspace_root().join("target").join("test-scratch");
    if let Ok(entries) = std::fs::read_dir(&root) {
        for e in entries.flatten() {
            let file = e.file_name();
            let earlier = file.to_str().and_then(|f| f.strip_prefix(name)).and_then(|r| r.strip_prefix('-'));
            if earlier.is_some_and(|pid| pid.parse::<u32>().is_ok()) {
                let _ = std::fs::remove_dir_all(e.path());
            }
        }
    }
    let dir = root.join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    dir
}

/// One array from an `.npz` file, converted to f64.
#[derive(Clone, Debug)]
pub struct NpyArray {
    pub shape: Vec<usize>,
    pub data: Vec<f64>,
}

/// Read every array of an `.npz` (numpy `savez` / `savez_compressed`) with little-endian `f4`, `f8`, `i4`, `i8`,
/// `u1` or `b1` data in C order. For tests only: panics on anything else.
pub fn read_npz(path: &Path) -> std::collections::BTreeMap<String, NpyArray> {
    use std::io::Read;
    let file = std::fs::File::open(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut zip = zip::ZipArchive::new(file).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut out = std::collections::BTreeMap::new();
    for i in 0..zip.len() {
        let mut entry = zip.by_index(i).expect("zip entry");
        let name = entry.name().expect("entry name").trim_end_matches(".npy").to_string();
        let mut bytes = Vec::new();
        entry.read_to_end(&mut bytes).expect("read npy");
        out.insert(name, parse_npy(&bytes));
    }
    out
}

fn parse_npy(b: &[u8]) -> NpyArray {
    assert!(b.starts_with(b"\x93NUMPY"), "not an npy");
    let (hlen, start) = if b[6] == 1 {
        (u16::from_le_bytes([b[8], b[9]]) as usize, 10)
    } else {
        (u32::from_le_bytes([b[8], b[9], b[10], b[11]]) as usize, 12)
    };
    let header = std::str::from_utf8(&b[start..start + hlen]).expect("npy header");
    let field = |key: &str| {
        let at = header.find(key).unwrap_or_else(|| panic!("npy header lacks {key}: {header}")) + key.len();
        header[at..].trim_start_matches([':', ' ', '\'']).to_string()
    };
    let descr: String = field("'descr'").chars().take_while(|&c| c != '\'').collect();
    assert!(field("'fortran_order'").starts_with("False"), "Fortran order is not supported");
    let shape_txt = field("'shape'");
    let inner = &shape_txt[shape_txt.find('(').expect("shape") + 1..shape_txt.find(')').expect("shape")];
    let shape: Vec<usize> = inner.split(',').filter(|s| !s.trim().is_empty()).map(|s| s.trim().parse().expect("dim")).collect();
    let body = &b[start + hlen..];
    let n: usize = shape.iter().product();
    let data: Vec<f64> = match descr.as_str() {
        "<f4" => body.chunks_exact(4).take(n).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64).collect(),
        "<f8" => body.chunks_exact(8).take(n).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes"))).collect(),
        "<i4" => body.chunks_exact(4).take(n).map(|c| i32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64).collect(),
        "<i8" => body.chunks_exact(8).take(n).map(|c| i64::from_le_bytes(c.try_into().expect("8 bytes")) as f64).collect(),
        "|u1" | "|b1" => body.iter().take(n).map(|&v| v as f64).collect(),
        other => panic!("unsupported npy dtype {other}"),
    };
    assert_eq!(data.len(), n, "npy body is short");
    NpyArray { shape, data }
}
