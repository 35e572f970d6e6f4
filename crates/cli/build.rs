//! Build script: a content id of the sources and embedded data the program is built from (`AHA_BUILD_ID`), which
//! `aha run` records with every stage, so a stage run by a differently built `aha` (a changed controller, a new
//! default model) is not taken for up to date. FNV-1a (64 bit) over each file's path and bytes, in path order, for
//! every file under `crates/` (tests, benches and examples excepted) and `data/`, and `Cargo.lock`.

use std::path::{Path, PathBuf};

fn collect(dir: &Path, out: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else { return };
    for e in entries.flatten() {
        let p = e.path();
        if p.is_dir() {
            let name = e.file_name();
            if !["tests", "benches", "examples", "target"].iter().any(|n| name == *n) {
                collect(&p, out);
            }
        } else {
            out.push(p);
        }
    }
}

fn main() {
    let root = PathBuf::from(std::env::var("CARGO_MANIFEST_DIR").unwrap_or_default()).join("../..");
    let mut files = Vec::new();
    for dir in ["crates", "data"] {
        collect(&root.join(dir), &mut files);
        println!("cargo:rerun-if-changed={}", root.join(dir).display());
    }
    files.push(root.join("Cargo.lock"));
    println!("cargo:rerun-if-changed={}", root.join("Cargo.lock").display());
    files.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut feed = |bytes: &[u8]| {
        for b in bytes {
            h ^= *b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for f in &files {
        let rel = f.strip_prefix(&root).unwrap_or(f);
        feed(rel.to_string_lossy().as_bytes());
        feed(&std::fs::read(f).unwrap_or_default());
    }
    println!("cargo:rustc-env=AHA_BUILD_ID={h:016x}");
}
