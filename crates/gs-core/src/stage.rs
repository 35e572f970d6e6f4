//! Stage records: what `aha run` needs to skip a stage whose inputs and parameters have not changed.
//!
//! A [`StageRecord`] is written (atomically, as JSON) after a stage finishes: its parameters (the stage's command line
//! words, output paths included), and a [`FileStamp`] for every input and output file — size, modification time and
//! SHA-256 of the content. A stage is up to date when its record exists, its parameters are equal, every input's
//! content hash is the recorded one and every output is still there as it was written ([`StageRecord::check`]).
//! Content decides, not time: an input rewritten with the same bytes (a stage upstream re-run to the same result)
//! does not make the stage stale. A file whose size and modification time equal its stamp's is taken to have the
//! stamp's hash without reading it ([`stamp`]), so checking a whole pipeline that has not changed reads no content.
//! A folder stands for every file under it (sorted, stamped one by one). [`crate::pipeline::Runner`] writes the
//! paths of its output folder's files relative to that folder (in the stamps and in the words), and resolves them
//! when it reads a record back.

use std::fs;
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use serde::{Deserialize, Serialize};

use crate::artifact::hash_file;

/// One file's size, modification time (ns since the epoch) and content hash (`sha256:<hex>`).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct FileStamp {
    pub path: PathBuf,
    pub size: u64,
    pub mtime_ns: u128,
    pub sha256: String,
}

/// A finished stage: its name, parameters, input and output files, and how long it took.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StageRecord {
    pub stage: String,
    pub params: Vec<String>,
    pub inputs: Vec<FileStamp>,
    pub outputs: Vec<FileStamp>,
    pub seconds: f64,
}

/// Why a stage must run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Stale {
    /// It has never finished (or its record is unreadable).
    NoRecord,
    /// Its parameters differ from the recorded ones.
    Params,
    /// It was run by another program (the first parameter, e.g. another build of `aha`): the one recorded.
    Program(String),
    /// An input's content differs, or it is a new input, or it is gone.
    Input(PathBuf),
    /// An output is missing or is not the file the stage wrote.
    Output(PathBuf),
}

impl std::fmt::Display for Stale {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Stale::NoRecord => write!(f, "it has not run yet"),
            Stale::Params => write!(f, "its parameters changed"),
            Stale::Program(was) => write!(f, "it was run by another program ({was})"),
            Stale::Input(p) => write!(f, "input {} changed", p.display()),
            Stale::Output(p) => write!(f, "output {} is missing or was changed", p.display()),
        }
    }
}

fn mtime_ns(meta: &fs::Metadata) -> u128 {
    meta.modified().ok().and_then(|t| t.duration_since(UNIX_EPOCH).ok()).map_or(0, |d| d.as_nanos())
}

/// The files `path` stands for: itself, or every file under a folder, sorted.
pub fn files_of(path: &Path) -> std::io::Result<Vec<PathBuf>> {
    if !path.is_dir() {
        return Ok(vec![path.to_path_buf()]);
    }
    let mut out = Vec::new();
    let mut stack = vec![path.to_path_buf()];
    while let Some(dir) = stack.pop() {
        for entry in fs::read_dir(&dir)? {
            let p = entry?.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    Ok(out)
}

/// Stamp `path` (a file), reusing `known`'s hash when size and modification time are unchanged.
pub fn stamp(path: &Path, known: &[FileStamp]) -> std::io::Result<FileStamp> {
    let meta = fs::metadata(path)?;
    let (size, mtime_ns) = (meta.len(), mtime_ns(&meta));
    if let Some(k) = known.iter().find(|k| k.path == path && k.size == size && k.mtime_ns == mtime_ns) {
        return Ok(k.clone());
    }
    Ok(FileStamp { path: path.to_path_buf(), size, mtime_ns, sha256: hash_file(path)? })
}

/// Stamps of every file `paths` stand for (see [`files_of`]).
pub fn stamp_all(paths: &[PathBuf], known: &[FileStamp]) -> std::io::Result<Vec<FileStamp>> {
    let mut out = Vec::new();
    for p in paths {
        for f in files_of(p)? {
            out.push(stamp(&f, known)?);
        }
    }
    Ok(out)
}

impl StageRecord {
    /// Read a record; `None` when it is missing or unreadable (the stage then simply runs).
    pub fn read(path: &Path) -> Option<StageRecord> {
        fs::read_to_string(path).ok().and_then(|t| serde_json::from_str(&t).ok())
    }

    /// Write the record atomically.
    pub fn write(&self, path: &Path) -> std::io::Result<()> {
        let text = serde_json::to_string_pretty(self).map_err(std::io::Error::other)?;
        crate::fsutil::write_text_atomically(path, &text)
    }

    /// `Ok` when the stage with these parameters and inputs need not run; else why it must. The first parameter
    /// names the program that runs the stage ([`Stale::Program`] when only it differs). Inputs are stamped (hashed
    /// only when their size or time changed); outputs must be the files the stage wrote, by size and time.
    pub fn check(&self, params: &[String], inputs: &[PathBuf], outputs: &[PathBuf]) -> Result<(), Stale> {
        if self.params != params {
            return match (self.params.split_first(), params.split_first()) {
                (Some((was, a)), Some((now, b))) if was != now && a == b => Err(Stale::Program(was.clone())),
                _ => Err(Stale::Params),
            };
        }
        let now = stamp_all(inputs, &self.inputs).map_err(|_| Stale::Input(first_missing(inputs)))?;
        if now.len() != self.inputs.len() {
            return Err(Stale::Input(first_missing(inputs)));
        }
        for (a, b) in now.iter().zip(&self.inputs) {
            if a.path != b.path || a.sha256 != b.sha256 {
                return Err(Stale::Input(a.path.clone()));
            }
        }
        for o in outputs {
            if !o.exists() {
                return Err(Stale::Output(o.clone()));
            }
        }
        let files: Vec<PathBuf> = outputs.iter().flat_map(|o| files_of(o).unwrap_or_default()).collect();
        if files.len() != self.outputs.len() {
            return Err(Stale::Output(outputs.first().cloned().unwrap_or_default()));
        }
        for (f, s) in files.iter().zip(&self.outputs) {
            let meta = fs::metadata(f).map_err(|_| Stale::Output(f.clone()))?;
            if *f != s.path || meta.len() != s.size || mtime_ns(&meta) != s.mtime_ns {
                return Err(Stale::Output(f.clone()));
            }
        }
        Ok(())
    }
}

fn first_missing(paths: &[PathBuf]) -> PathBuf {
    paths.iter().find(|p| !p.exists()).or(paths.first()).cloned().unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("aha-stage-{name}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_record_is_up_to_date_until_an_input_or_parameter_or_output_changes() {
        let d = dir("check");
        let (input, output) = (d.join("in.txt"), d.join("out"));
        fs::write(&input, "scene").unwrap();
        fs::create_dir_all(&output).unwrap();
        fs::write(output.join("frame_0000.png"), "frame").unwrap();
        let params = vec!["navmap".to_string(), "--cell".into(), "0.1".into()];
        let (inputs, outputs) = (vec![input.clone()], vec![output.clone()]);
        let record = StageRecord {
            stage: "navmap".into(),
            params: params.clone(),
            inputs: stamp_all(&inputs, &[]).unwrap(),
            outputs: stamp_all(&outputs, &[]).unwrap(),
            seconds: 0.0,
        };
        assert_eq!(record.check(&params, &inputs, &outputs), Ok(()));
        assert_eq!(record.check(&params[..1], &inputs, &outputs), Err(Stale::Params));
        // Another program (the first parameter: the runner's `aha` build) with the same words: said as such.
        let rebuilt = [vec!["aha 2".to_string()], params[1..].to_vec()].concat();
        assert_eq!(record.check(&rebuilt, &inputs, &outputs), Err(Stale::Program("navmap".into())));
        // The same bytes written again: still up to date (content, not time, decides).
        fs::write(&input, "scene").unwrap();
        assert_eq!(record.check(&params, &inputs, &outputs), Ok(()));
        fs::write(&input, "scene 2").unwrap();
        assert_eq!(record.check(&params, &inputs, &outputs), Err(Stale::Input(input.clone())));
        fs::write(&input, "scene").unwrap();
        fs::write(output.join("frame_0001.png"), "more").unwrap();
        assert!(matches!(record.check(&params, &inputs, &outputs), Err(Stale::Output(_))));
        fs::remove_dir_all(&output).unwrap();
        assert_eq!(record.check(&params, &inputs, &outputs), Err(Stale::Output(output.clone())));
        fs::remove_file(&input).unwrap();
        assert_eq!(record.check(&params, &inputs, &outputs), Err(Stale::Input(input)));
        let _ = fs::remove_dir_all(&d);
    }

    #[test]
    fn a_known_stamp_is_reused_only_when_size_and_time_match() {
        let d = dir("stamp");
        let f = d.join("a.bin");
        fs::write(&f, "abc").unwrap();
        let s = stamp(&f, &[]).unwrap();
        assert!(s.sha256.starts_with("sha256:ba7816bf"), "{}", s.sha256);
        let fake = FileStamp { sha256: "sha256:recorded".into(), ..s.clone() };
        assert_eq!(stamp(&f, std::slice::from_ref(&fake)).unwrap().sha256, "sha256:recorded");
        let moved = FileStamp { size: 99, ..fake };
        assert_eq!(stamp(&f, &[moved]).unwrap(), s);
        let _ = fs::remove_dir_all(&d);
    }
}
