//! Pipelines of stages (what `aha run` is built on): a pipeline file's per-stage TOML tables turned into stage
//! command-line words ([`PipelineFile`]), and the [`Runner`] that runs a list of [`Job`]s in order, each skipped
//! when its [`StageRecord`] shows the same parameters, the same input content and its outputs as it wrote them.
//!
//! - A table's keys become long options by name (`metres_per_unit = 0.5` → `--metres-per-unit=0.5`; `true` → the
//!   bare flag, `false` → nothing; a list of strings → the flag repeated; a list of numbers → one comma-joined
//!   value). `--flag=value` is always one word, so a value that starts with `-` (`up = "-y"`) is not taken for a
//!   flag. Keys the pipeline sets itself (the stage files) are refused by name ([`PipelineError::Managed`]).
//! - The runner writes a stage's record only after the stage finished (inputs stamped by content, reusing the
//!   upstream's stamps; see [`crate::stage`]), and removes it before the stage runs, so an interrupted run redoes
//!   exactly the stage it was in. An output folder (a render's frames) is cleared before its stage runs, so frames
//!   of an earlier or interrupted run do not stay beside the new ones. A dry run prints nothing itself: it reports
//!   what would run and why through [`Event`], counting a stage that would run as changing what reads its outputs.
//! - [`mod@plan`]: which stages `aha run` runs for a pipeline file, with which words, inputs and outputs.

pub mod plan;

pub use plan::{Plan, PlanHooks, STAGES, ScriptSource, plan};

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use crate::stage::{FileStamp, StageRecord, Stale, files_of, stamp_all};

/// Why a pipeline file is refused or a pipeline run stopped. Messages name the file, the table and key, or the stage.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    #[error("cannot read the pipeline file {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path}: not valid TOML: {message}")]
    Toml { path: PathBuf, message: String },
    #[error("{path}: `out` must be a folder path (a string)")]
    Out { path: PathBuf },
    #[error("{path}: `{key}` must be a table ([{key}])")]
    NotTable { path: PathBuf, key: String },
    #[error("{path}: unknown key `{key}` (known: {known})")]
    UnknownKey { path: PathBuf, key: String, known: String },
    /// A table that is missing or inconsistent as a whole.
    #[error("[{table}]: {message}")]
    Table { table: String, message: String },
    /// A key with a value of the wrong kind.
    #[error("[{table}] {key}: {message}")]
    Value { table: String, key: String, message: String },
    /// A key naming a file the pipeline places itself.
    #[error("[{table}] {key}: aha run sets this itself (stage files live under the output folder)")]
    Managed { table: String, key: String },
    /// A table with keys no stage took.
    #[error("[{table}]: left unused")]
    Unused { table: String },
    #[error("cannot {what} {path}: {source}")]
    Io { what: &'static str, path: PathBuf, source: std::io::Error },
    #[error("stage {stage} failed")]
    Stage { stage: String, source: Box<dyn std::error::Error + Send + Sync> },
    #[error("stage {stage}: {what}")]
    Files { stage: String, what: &'static str, source: std::io::Error },
}

/// A pipeline file's tables, keyed by stage name: the pipeline takes the keys it uses itself ([`take`](Self::take))
/// and what is left of a table becomes that stage's options ([`options`](Self::options)).
pub struct PipelineFile {
    /// The file's folder: user paths in it are relative to it.
    pub base: PathBuf,
    /// The output folder: `out_arg`, else the file's `out` (relative to the file), else `out` beside the file.
    pub out: PathBuf,
    tables: BTreeMap<String, toml::Table>,
}

/// `p` absolute (against the working folder) and canonical (`.`, `..` and links resolved) as far as it exists, the
/// rest appended; as given when even that fails (an unreadable working folder).
fn absolute(p: &Path) -> PathBuf {
    let abs = std::path::absolute(p).unwrap_or_else(|_| p.to_path_buf());
    if let Ok(c) = std::fs::canonicalize(&abs) {
        return c;
    }
    match (abs.parent(), abs.file_name()) {
        (Some(parent), Some(name)) => absolute(parent).join(name),
        _ => abs,
    }
}

impl PipelineFile {
    /// Read `path`, whose top level holds `out` and tables named in `known`.
    pub fn read(path: &Path, out_arg: Option<&Path>, known: &[&str]) -> Result<PipelineFile, PipelineError> {
        let text = std::fs::read_to_string(path).map_err(|source| PipelineError::Read { path: path.into(), source })?;
        let doc: toml::Table = text.parse().map_err(|e| PipelineError::Toml { path: path.into(), message: format!("{e}") })?;
        // Absolute and canonical: the stage records compare the output paths in the stages' words, so
        // `aha run demo/pipeline.toml`, `aha run ./demo/pipeline.toml` and `cd demo && aha run pipeline.toml` must
        // name the same files the same way (each used to re-run every stage of the others' runs).
        let base = absolute(path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new(".")));
        let mut tables = BTreeMap::new();
        let mut out_key = None;
        for (k, v) in doc {
            match (k.as_str(), v) {
                ("out", toml::Value::String(s)) => out_key = Some(s),
                ("out", _) => return Err(PipelineError::Out { path: path.into() }),
                (name, toml::Value::Table(t)) if known.contains(&name) => {
                    tables.insert(name.to_string(), t);
                }
                (name, _) if known.contains(&name) => return Err(PipelineError::NotTable { path: path.into(), key: name.into() }),
                (name, _) => {
                    let known = std::iter::once("out").chain(known.iter().copied()).collect::<Vec<_>>().join(", ");
                    return Err(PipelineError::UnknownKey { path: path.into(), key: name.into(), known });
                }
            }
        }
        let out = absolute(&match (out_arg, out_key) {
            (Some(o), _) => o.to_path_buf(),
            (None, Some(o)) => base.join(o),
            (None, None) => base.join("out"),
        });
        Ok(PipelineFile { base, out, tables })
    }

    /// Take `key` out of `[table]`.
    pub fn take(&mut self, table: &str, key: &str) -> Option<toml::Value> {
        self.tables.get_mut(table).and_then(|t| t.remove(key))
    }

    /// Take a string `key` out of `[table]`; another kind of value is an error naming it.
    pub fn take_str(&mut self, table: &str, key: &str) -> Result<Option<String>, PipelineError> {
        match self.take(table, key) {
            None => Ok(None),
            Some(toml::Value::String(s)) => Ok(Some(s)),
            Some(v) => Err(value_error(table, key, format!("must be a string, not {v}"))),
        }
    }

    /// `[table]` as it is now (what has not been taken).
    pub fn table(&self, table: &str) -> Option<&toml::Table> {
        self.tables.get(table)
    }

    /// `[table]`, to rewrite a value in place (a path made relative to the pipeline file).
    pub fn table_mut(&mut self, table: &str) -> Option<&mut toml::Table> {
        self.tables.get_mut(table)
    }

    /// Drop `[table]` (after its keys were taken).
    pub fn remove(&mut self, table: &str) {
        self.tables.remove(table);
    }

    /// A user path: relative to the pipeline file's folder.
    pub fn path(&self, p: &str) -> PathBuf {
        self.base.join(p)
    }

    /// A stage file `name` in the output folder.
    pub fn at(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }

    /// The rest of `[table]` as command-line words (see the module header), refusing the keys in `managed`.
    pub fn options(&mut self, table: &str, managed: &[&str]) -> Result<Vec<String>, PipelineError> {
        let Some(t) = self.tables.remove(table) else { return Ok(Vec::new()) };
        let mut words = Vec::new();
        for (k, v) in t {
            if managed.contains(&k.as_str()) {
                return Err(PipelineError::Managed { table: table.into(), key: k });
            }
            let flag = format!("--{}", k.replace('_', "-"));
            let scalar = |v: &toml::Value| -> Result<String, PipelineError> {
                Ok(match v {
                    toml::Value::String(s) => s.clone(),
                    toml::Value::Integer(i) => i.to_string(),
                    toml::Value::Float(f) => f.to_string(),
                    other => return Err(value_error(table, &k, format!("a string, number or list of them, not {other}"))),
                })
            };
            match &v {
                toml::Value::Boolean(true) => words.push(flag),
                toml::Value::Boolean(false) => {}
                toml::Value::Array(items) if items.iter().all(|i| i.is_str()) => {
                    for i in items {
                        words.push(format!("{flag}={}", scalar(i)?));
                    }
                }
                toml::Value::Array(items) => {
                    let parts: Result<Vec<String>, PipelineError> = items.iter().map(scalar).collect();
                    words.push(format!("{flag}={}", parts?.join(",")));
                }
                other => words.push(format!("{flag}={}", scalar(other)?)),
            }
        }
        Ok(words)
    }

    /// An error for the first table that still holds keys no stage took.
    pub fn check_all_used(&self) -> Result<(), PipelineError> {
        match self.tables.iter().find(|(_, t)| !t.is_empty()) {
            Some((k, _)) => Err(PipelineError::Unused { table: k.clone() }),
            None => Ok(()),
        }
    }
}

/// A key's value is of the wrong kind.
pub fn value_error(table: &str, key: &str, message: impl Into<String>) -> PipelineError {
    PipelineError::Value { table: table.into(), key: key.into(), message: message.into() }
}

/// One stage instance: its stage name, a record name (`render-follow` for one camera), the command-line words that
/// run it, the files it reads and those it writes (a folder stands for every file under it).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Job {
    pub stage: &'static str,
    pub name: String,
    pub words: Vec<String>,
    pub inputs: Vec<PathBuf>,
    pub outputs: Vec<PathBuf>,
}

/// What the runner did with a job: `index` of `total` (from 1).
#[derive(Clone, Debug, PartialEq)]
pub enum Event<'a> {
    UpToDate {
        index: usize,
        total: usize,
        job: &'a Job,
    },
    /// A dry run: it would run, and why.
    WouldRun {
        index: usize,
        total: usize,
        job: &'a Job,
        why: String,
    },
    Running {
        index: usize,
        total: usize,
        job: &'a Job,
        why: String,
    },
    Done {
        index: usize,
        total: usize,
        job: &'a Job,
        seconds: f64,
    },
}

/// Runs jobs in order, skipping those up to date.
#[derive(Clone, Debug)]
pub struct Runner {
    /// Where the stage records live (`OUT/.aha`).
    pub records: PathBuf,
    /// The program and its build, compared with the jobs' words: a stage run by another build runs again.
    pub program: String,
    /// Stage names to run even when up to date.
    pub force: Vec<String>,
    /// Report what would run and why; run nothing and write nothing.
    pub dry_run: bool,
}

impl Runner {
    fn record_path(&self, j: &Job) -> PathBuf {
        self.records.join(format!("{}.json", j.name))
    }

    /// The output folder the records sit in (`OUT` of `OUT/.aha`): records name its files relative to it, so a
    /// moved output folder (`mv`, or `cp -a`, which keeps modification times) is still up to date where it is.
    fn root(&self) -> &Path {
        self.records.parent().unwrap_or(Path::new(""))
    }

    /// `p` as a record names it: relative to [`Runner::root`] when under it, else as it is.
    fn relative(&self, p: &Path) -> PathBuf {
        p.strip_prefix(self.root()).map_or_else(|_| p.to_path_buf(), Path::to_path_buf)
    }

    /// What a job's record compares: the program, then the job's words, those that are paths in the output folder
    /// relative to it.
    pub fn params(&self, j: &Job) -> Vec<String> {
        let word = |w: &String| self.relative(Path::new(w)).to_string_lossy().into_owned();
        std::iter::once(self.program.clone()).chain(j.words.iter().map(word)).collect()
    }

    /// The job's record when it shows the job up to date (its files named as the job names them); else why it must
    /// run.
    pub fn current(&self, j: &Job) -> Result<StageRecord, Stale> {
        let mut r = StageRecord::read(&self.record_path(j)).ok_or(Stale::NoRecord)?;
        for f in r.inputs.iter_mut().chain(r.outputs.iter_mut()) {
            f.path = self.root().join(&f.path);
        }
        r.check(&self.params(j), &j.inputs, &j.outputs)?;
        Ok(r)
    }

    /// Run (or in a dry run, describe) `jobs` in order: `dispatch` runs one job's words in this process, `report`
    /// hears what happened to each.
    pub fn run<E>(
        &self,
        jobs: &[Job],
        mut dispatch: impl FnMut(&Job) -> Result<(), E>,
        mut report: impl FnMut(Event),
    ) -> Result<(), PipelineError>
    where
        E: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        if !self.dry_run {
            std::fs::create_dir_all(&self.records).map_err(|source| PipelineError::Io {
                what: "create",
                path: self.records.clone(),
                source,
            })?;
        }
        // Outputs of jobs that would run in a dry run: what reads them counts as changed.
        let mut rebuilt: Vec<PathBuf> = Vec::new();
        // Stamps of the outputs so far: a job's inputs are its upstream's outputs, not hashed again.
        let mut known: Vec<FileStamp> = Vec::new();
        let total = jobs.len();
        for (i, job) in jobs.iter().enumerate() {
            let index = i + 1;
            let status = if self.force.iter().any(|f| f == job.stage) {
                Err("forced".to_string())
            } else if let Some(up) = job.inputs.iter().find(|i| rebuilt.contains(i)).filter(|_| self.dry_run) {
                Err(format!("its input {} is rebuilt first", up.display()))
            } else {
                self.current(job).map_err(|s| s.to_string())
            };
            match status {
                Ok(r) => {
                    report(Event::UpToDate { index, total, job });
                    known.extend(r.outputs);
                }
                Err(why) if self.dry_run => {
                    report(Event::WouldRun { index, total, job, why });
                    rebuilt.extend(job.outputs.iter().flat_map(|o| files_of(o).unwrap_or_else(|_| vec![o.clone()])));
                    rebuilt.extend(job.outputs.iter().cloned());
                }
                Err(why) => {
                    report(Event::Running { index, total, job, why });
                    let seconds = self.run_one(job, &mut dispatch, &mut known)?;
                    report(Event::Done { index, total, job, seconds });
                }
            }
        }
        Ok(())
    }

    /// Run one job and write its record; the seconds it took.
    fn run_one<E>(
        &self,
        job: &Job,
        dispatch: &mut impl FnMut(&Job) -> Result<(), E>,
        known: &mut Vec<FileStamp>,
    ) -> Result<f64, PipelineError>
    where
        E: Into<Box<dyn std::error::Error + Send + Sync>>,
    {
        let record = self.record_path(job);
        // No record while the stage runs (a missing one is fine), and its output folders start empty.
        let _ = std::fs::remove_file(&record);
        for o in job.outputs.iter().filter(|o| o.is_dir()) {
            std::fs::remove_dir_all(o).map_err(|source| PipelineError::Io { what: "clear", path: o.clone(), source })?;
        }
        let clock = Instant::now();
        crate::artifact::set_command_line(Some(std::iter::once("aha".to_string()).chain(job.words.iter().cloned()).collect()));
        let done = dispatch(job);
        crate::artifact::set_command_line(None);
        done.map_err(|e| PipelineError::Stage { stage: job.name.clone(), source: e.into() })?;
        let files = |what, source| PipelineError::Files { stage: job.name.clone(), what, source };
        let inputs = stamp_all(&job.inputs, known).map_err(|e| files("cannot read its inputs", e))?;
        let outputs = stamp_all(&job.outputs, &[]).map_err(|e| files("an output is missing after it ran", e))?;
        let seconds = clock.elapsed().as_secs_f64();
        known.extend(outputs.iter().cloned());
        let named = |stamps: Vec<FileStamp>| stamps.into_iter().map(|f| FileStamp { path: self.relative(&f.path), ..f }).collect();
        StageRecord { stage: job.name.clone(), params: self.params(job), inputs: named(inputs), outputs: named(outputs), seconds }
            .write(&record)
            .map_err(|source| PipelineError::Io { what: "write", path: record, source })?;
        Ok(seconds)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(name: &str) -> PathBuf {
        aha_testkit::scratch_dir(&format!("gs-core-pipeline-{name}"))
    }

    #[test]
    fn tables_become_long_options_and_managed_or_unknown_keys_are_refused() {
        let d = dir("options");
        let file = d.join("p.toml");
        std::fs::write(&file, "[navmap]\nmetres_per_unit = 0.5\nup = \"-y\"\nassume_floor = true\nquiet = false\n[render]\ncameras = [\"a\", \"b\"]\nbackground = [0.5, 1]\nout = \"x\"\n").unwrap();
        let mut p = PipelineFile::read(&file, None, &["navmap", "render"]).unwrap();
        assert_eq!(p.out, d.join("out"));
        assert_eq!(p.options("navmap", &["out"]).unwrap(), ["--assume-floor", "--metres-per-unit=0.5", "--up=-y"]);
        assert!(matches!(p.options("render", &["out"]), Err(PipelineError::Managed { key, .. }) if key == "out"));
        std::fs::write(&file, "colour = 1\n").unwrap();
        let e = PipelineFile::read(&file, None, &["navmap"]).err().unwrap().to_string();
        assert!(e.contains("unknown key `colour`") && e.contains("p.toml"), "{e}");
        std::fs::write(&file, "[navmap]\nwobble = 1\n").unwrap();
        let mut p = PipelineFile::read(&file, Some(&d.join("o")), &["navmap"]).unwrap();
        assert_eq!((p.out.clone(), p.take_str("navmap", "wobble").is_err()), (d.join("o"), true));
        // However the file is named, the stage files are named the same way (the records compare them).
        std::fs::write(&file, "out = \"./run/.\"\n").unwrap();
        let spelled = [file.clone(), d.join(".").join("p.toml"), d.join("..").join(d.file_name().unwrap()).join("p.toml")];
        let run = std::fs::canonicalize(&d).unwrap().join("run");
        for f in &spelled {
            let p = PipelineFile::read(f, None, &[]).unwrap();
            assert_eq!((p.out.clone(), p.at("scene.ply")), (run.clone(), run.join("scene.ply")), "{}", f.display());
        }
    }

    #[test]
    fn a_job_runs_once_until_its_input_changes_and_a_failed_job_leaves_no_record() {
        let d = dir("runner");
        let (input, output) = (d.join("in.txt"), d.join("out.txt"));
        std::fs::write(&input, "a").unwrap();
        let job = Job {
            stage: "copy",
            name: "copy".into(),
            words: vec!["copy".into()],
            inputs: vec![input.clone()],
            outputs: vec![output.clone()],
        };
        let runner = Runner { records: d.join(".aha"), program: "test".into(), force: Vec::new(), dry_run: false };
        let copy = |j: &Job| std::fs::copy(&j.inputs[0], &j.outputs[0]).map(|_| ());
        let ran = |runner: &Runner| {
            let mut ran = Vec::new();
            runner.run(std::slice::from_ref(&job), copy, |e| ran.push(matches!(e, Event::Running { .. }))).unwrap();
            ran
        };
        assert_eq!(ran(&runner), [true, false]);
        assert_eq!(ran(&runner), [false]);
        // The record names the folder's files relative to it: moved (times kept), the folder is still up to date.
        let text = std::fs::read_to_string(d.join(".aha/copy.json")).unwrap();
        assert!(text.contains("\"in.txt\"") && !text.contains(d.to_str().unwrap()), "{text}");
        let moved = d.with_file_name("gs-core-pipeline-runner-moved");
        let _ = std::fs::remove_dir_all(&moved);
        std::fs::rename(&d, &moved).unwrap();
        let at = |p: &Path| moved.join(p.strip_prefix(&d).unwrap());
        let there = Job { inputs: vec![at(&input)], outputs: vec![at(&output)], ..job.clone() };
        let runner_there = Runner { records: moved.join(".aha"), ..runner.clone() };
        let mut events = Vec::new();
        runner_there.run(std::slice::from_ref(&there), copy, |e| events.push(matches!(e, Event::Running { .. }))).unwrap();
        assert_eq!(events, [false]);
        std::fs::rename(&moved, &d).unwrap();
        std::fs::write(&input, "b").unwrap();
        assert_eq!(ran(&runner), [true, false]);
        assert_eq!(std::fs::read_to_string(&output).unwrap(), "b");
        std::fs::write(&input, "c").unwrap();
        let fail = |_: &Job| Err(std::io::Error::other("boom"));
        let e = runner.run(std::slice::from_ref(&job), fail, |_| {}).err().unwrap();
        assert_eq!(e.to_string(), "stage copy failed");
        assert!(!d.join(".aha/copy.json").exists());
        let dry = Runner { dry_run: true, ..runner };
        let mut why = Vec::new();
        dry.run(std::slice::from_ref(&job), copy, |e| {
            if let Event::WouldRun { why: w, .. } = e {
                why.push(w)
            }
        })
        .unwrap();
        assert_eq!(why, ["it has not run yet"]);
    }
}
