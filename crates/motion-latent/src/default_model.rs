//! The default motion model (`data/models/default/`) and its locomotion policy, embedded in the program so `aha motion` and `aha demo` work
//! on a fresh machine. Its files are unpacked once into a cache folder named by their content hash (the model
//! reader works on files), written atomically so an interrupted unpacking is never used.

use std::path::{Path, PathBuf};

use crate::error::{MotionError, Result};

const FILES: [(&str, &[u8]); 5] = [
    ("model.safetensors", include_bytes!("../../../data/models/default/model.safetensors")),
    ("config.json", include_bytes!("../../../data/models/default/config.json")),
    ("labels.json", include_bytes!("../../../data/models/default/labels.json")),
    ("seed.npz", include_bytes!("../../../data/models/default/seed.npz")),
    ("policy.safetensors", include_bytes!("../../../data/models/default/policy.safetensors")),
];

/// FNV-1a over all the files: names the cache folder, so another build's model never shadows this one.
fn content_hash() -> u64 {
    let mut h = 0xcbf2_9ce4_8422_2325u64;
    for (name, bytes) in FILES {
        for b in name.as_bytes().iter().chain(bytes.iter()) {
            h = (h ^ *b as u64).wrapping_mul(0x0000_0100_0000_01b3);
        }
    }
    h
}

/// The folder holding the unpacked default model (`AHA_CACHE_DIR`, else `$XDG_CACHE_HOME/aha`, else
/// `~/.cache/aha`, else the temporary folder).
pub fn dir() -> Result<PathBuf> {
    let base = std::env::var_os("AHA_CACHE_DIR")
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("XDG_CACHE_HOME").map(|d| PathBuf::from(d).join("aha")))
        .or_else(|| std::env::var_os("HOME").map(|d| PathBuf::from(d).join(".cache").join("aha")))
        .unwrap_or_else(|| std::env::temp_dir().join("aha-cache"));
    let dir = base.join(format!("default-model-{:016x}", content_hash()));
    for (name, bytes) in FILES {
        let path = dir.join(name);
        if std::fs::metadata(&path).map(|m| m.len() == bytes.len() as u64).unwrap_or(false) {
            continue;
        }
        std::fs::create_dir_all(&dir).map_err(|e| MotionError::file(&dir, format!("cannot create the model cache: {e}")))?;
        gs_core::write_atomically(&path, |w| std::io::Write::write_all(w, bytes))?;
    }
    Ok(dir)
}

/// `model` when given, else the default model's folder ([`dir`]).
pub fn or_default(model: Option<&Path>) -> Result<PathBuf> {
    match model {
        Some(d) => Ok(d.to_path_buf()),
        None => dir(),
    }
}

/// The default locomotion policy of the default model (`policy.safetensors` beside it, `aha train-policy`'s
/// output; see `data/models/default/POLICY.md`).
pub fn policy_path() -> Result<PathBuf> {
    let p = dir()?.join("policy.safetensors");
    if p.exists() { Ok(p) } else { Err(MotionError::file(&p, "this build ships no default policy; give --policy FILE")) }
}

/// A model folder ready for rollouts: its files, the model built from them, its label table (`labels.json`) and its
/// standing seed (`seed.npz`), what `aha train-policy`, `aha evaluate-policy` and `aha evaluate-model` start from.
pub struct Loaded {
    pub files: crate::store::ModelFiles,
    pub model: crate::rollout::MotionModel,
    pub prompts: crate::prompts::PromptTable,
    pub seed: Vec<crate::geometry::BodyFrame>,
}

/// Load the model folder `model`, or the embedded default ([`or_default`]).
pub fn load(model: Option<&Path>) -> Result<Loaded> {
    let dir = or_default(model)?;
    let files = crate::store::ModelFiles::read(&dir)?;
    let model = files.build()?;
    let prompts = crate::prompts::PromptTable::read(&dir.join("labels.json"))?;
    let seed = crate::rollout::read_seed(&dir.join("seed.npz"))?;
    Ok(Loaded { files, model, prompts, seed })
}
