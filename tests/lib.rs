//! Test support for the `aha` workspace.
//!
//! Tests read real inputs and reference outputs from the `shared/` folder that sits beside the checkout
//! (`../shared` from the workspace root). The shipped program never reads it; tests that need it skip with a
//! message when it is absent, so `cargo test` still passes on a machine without it.
//! `AHA_SHARED` overrides the location.

use std::path::{Path, PathBuf};

/// The workspace root (the folder holding the top-level `Cargo.toml`).
pub fn workspace_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).parent().map(Path::to_path_buf).unwrap_or_else(|| PathBuf::from("."))
}

/// The `shared/` folder, if present.
pub fn shared_dir() -> Option<PathBuf> {
    let dir = match std::env::var_os("AHA_SHARED") {
        Some(d) => PathBuf::from(d),
        None => workspace_root().join("..").join("shared"),
    };
    dir.join("README.md").is_file().then_some(dir)
}

/// A file below `shared/`, or `None` (after printing why) when `shared/` or the file is missing.
pub fn shared_file(relative: &str) -> Option<PathBuf> {
    let Some(dir) = shared_dir() else {
        eprintln!("skipping: ../shared is absent (set AHA_SHARED to its location to run this test)");
        return None;
    };
    let path = dir.join(relative);
    if path.exists() {
        Some(path)
    } else {
        eprintln!("skipping: {} is missing from shared/", path.display());
        None
    }
}

/// Evaluates to the path of a shared file, or returns from the test (skipping it) when it is absent.
#[macro_export]
macro_rules! shared_or_skip {
    ($rel:expr) => {
        match $crate::shared_file($rel) {
            Some(p) => p,
            None => return,
        }
    };
}

/// A fresh, empty scratch folder under the target directory, unique to `name`.
pub fn scratch_dir(name: &str) -> PathBuf {
    let dir = workspace_root().join("target").join("test-scratch").join(format!("{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("cannot create {}: {e}", dir.display()));
    dir
}
