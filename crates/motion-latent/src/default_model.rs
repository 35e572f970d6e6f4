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

/// The locomotion policy that drives a model of `history` history frames: `file`, or without one the shipped
/// default policy ([`policy_path`]), which drives the default model only (`default_model`: the model is the
/// embedded default).
pub fn policy(file: Option<&Path>, default_model: bool, history: usize) -> Result<crate::policy::Policy> {
    let path = match file {
        Some(p) => p.to_path_buf(),
        None if default_model => policy_path()?,
        None => {
            return Err(MotionError::Invalid(
                "--controller policy with --model or a DART model needs --policy FILE (the default policy drives the default model)".into(),
            ));
        }
    };
    crate::policy::Policy::read(&path, history)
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
    ModelSource { folder: model, ..ModelSource::default() }.load()
}

/// A DART checkpoint: its VAE and denoiser folders (`mvae/*/`, `mld_denoiser/*/`, each with `args_read.yaml` and a
/// checkpoint) and `mean_std.pkl`, with the body's rest-pose pelvis and the frame rate, which it does not record
/// ([`crate::store::ModelFiles::from_dart`]).
#[derive(Clone, Copy, Debug)]
pub struct DartFiles<'a> {
    pub vae: &'a Path,
    pub denoiser: &'a Path,
    pub mean_std: &'a Path,
    pub pelvis_delta: [f64; 3],
    pub fps: f64,
}

/// Where a model comes from (`aha motion`'s `--model` / `--dart-*`, `--prompts`, `--seed-motion`): a DART checkpoint,
/// else the model folder `folder` or the embedded default; the label table and the standing seed given, else the
/// folder's `labels.json` and `seed.npz`.
#[derive(Clone, Copy, Debug, Default)]
pub struct ModelSource<'a> {
    pub folder: Option<&'a Path>,
    pub dart: Option<DartFiles<'a>>,
    pub prompts: Option<&'a Path>,
    pub seed: Option<&'a Path>,
}

impl ModelSource<'_> {
    /// The files read and the model built, with its label table (whose embeddings must be as wide as the
    /// denoiser's text input) and its seed.
    pub fn load(&self) -> Result<Loaded> {
        // A DART checkpoint has no model folder; otherwise the given one or the embedded default.
        let dir = match self.dart {
            Some(_) => None,
            None => Some(or_default(self.folder)?),
        };
        let from_folder = |given: Option<&Path>, name: &str, flag: &str| -> Result<PathBuf> {
            match (given, &dir) {
                (Some(p), _) => Ok(p.to_path_buf()),
                (None, Some(d)) if d.join(name).exists() => Ok(d.join(name)),
                _ => Err(MotionError::Invalid(format!("give {flag} (the model folder has no {name})"))),
            }
        };
        let prompts_path = from_folder(self.prompts, "labels.json", "--prompts")?;
        let seed_path = from_folder(self.seed, "seed.npz", "--seed-motion")?;
        let files = match (&dir, self.dart) {
            (Some(d), _) => crate::store::ModelFiles::read(d)?,
            (None, f) => {
                let f = f.ok_or_else(|| MotionError::Invalid("no model folder and no DART checkpoint".into()))?;
                crate::store::ModelFiles::from_dart(f.vae, f.denoiser, f.mean_std, f.pelvis_delta, f.fps)?
            }
        };
        let model = files.build()?;
        let prompts = crate::prompts::PromptTable::read(&prompts_path)?;
        let want = model.denoiser.cfg.clip_dim;
        if prompts.dim != want {
            return Err(MotionError::file(&prompts_path, format!("embeddings have {} values; the denoiser expects {want}", prompts.dim)));
        }
        let seed = crate::rollout::read_seed(&seed_path)?;
        Ok(Loaded { files, model, prompts, seed })
    }
}
