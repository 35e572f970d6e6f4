//! `aha run pipeline.toml`: every stage (scene, navmap, motion, avatar, pose, refine, render, eval) from one file, each skipped when its recorded inputs (by content) and
//! parameters are unchanged (`gs_core::stage`).
//!
//! The file names the scene (a file, or `generate = "furnished"` with a seed), the motion script (a file, or an
//! inline `[motion.script]` table in the script format), and per stage any option of that stage's subcommand by its
//! long name (`[navmap] metres_per_unit = 0.5`, `[refine] off = true`, `[render] size = "640x360"`): a stage is the
//! subcommand's own code, run in-process with those words, so a pipeline stage and the command it prints behave the
//! same. Paths between stages are aha run's (DESIGN.md's artifact names, under the output folder); options naming
//! them are refused. Every stage's words are parsed before any stage runs, so an unknown key, a bad value or a script
//! that does not parse fails first, naming the stage and key; and the script is planned against the scene's navmap
//! (read when up to date, else built in memory), so a script the scene cannot satisfy fails before any stage runs.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;
use gs_core::stage::{StageRecord, stamp_all};

/// The stages in order; `--force` and `--until` name them.
pub const STAGES: [&str; 8] = ["scene", "navmap", "motion", "avatar", "pose", "refine", "render", "eval"];

#[derive(clap::Args)]
pub struct RunArgs {
    /// The pipeline file (TOML; see the README's "aha run" section)
    pub pipeline: PathBuf,
    /// Output folder [default: the file's `out`, else `out` beside the pipeline file]
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Run this stage even when it is up to date (repeatable)
    #[arg(long, value_name = "STAGE", value_parser = clap::builder::PossibleValuesParser::new(STAGES))]
    pub force: Vec<String>,
    /// Stop after this stage
    #[arg(long, value_name = "STAGE", value_parser = clap::builder::PossibleValuesParser::new(STAGES))]
    pub until: Option<String>,
    /// Print what would run and why, and the command of each stage, without running anything
    #[arg(long)]
    pub dry_run: bool,
}

/// One stage instance: its stage name, a record name (`render-follow` for one camera), the subcommand words, the
/// files it reads and those it writes.
struct Job {
    stage: &'static str,
    name: String,
    words: Vec<String>,
    inputs: Vec<PathBuf>,
    outputs: Vec<PathBuf>,
}

/// The tables of the pipeline file, read with the keys aha run itself uses taken out; what is left of each table
/// becomes that stage's options.
struct Pipeline {
    base: PathBuf,
    out: PathBuf,
    tables: BTreeMap<String, toml::Table>,
}

const TOP_KEYS: [&str; 9] = ["out", "scene", "navmap", "motion", "avatar", "pose", "refine", "render", "eval"];

impl Pipeline {
    fn read(path: &Path, out: Option<&Path>) -> Result<Pipeline> {
        let text = std::fs::read_to_string(path).with_context(|| format!("cannot read the pipeline file {}", path.display()))?;
        let doc: toml::Table = text.parse().map_err(|e| anyhow!("{}: not valid TOML: {e}", path.display()))?;
        let base = path.parent().map(Path::to_path_buf).unwrap_or_default();
        let mut tables = BTreeMap::new();
        let mut out_key = None;
        for (k, v) in doc {
            match (k.as_str(), v) {
                ("out", toml::Value::String(s)) => out_key = Some(s),
                ("out", _) => bail!("{}: `out` must be a folder path (a string)", path.display()),
                (name, toml::Value::Table(t)) if TOP_KEYS.contains(&name) => {
                    tables.insert(name.to_string(), t);
                }
                (name, _) if TOP_KEYS.contains(&name) => bail!("{}: `{name}` must be a table ([{name}])", path.display()),
                (name, _) => bail!("{}: unknown key `{name}` (known: {})", path.display(), TOP_KEYS.join(", ")),
            }
        }
        let out = match (out, out_key) {
            (Some(o), _) => o.to_path_buf(),
            (None, Some(o)) => base.join(o),
            (None, None) => base.join("out"),
        };
        Ok(Pipeline { base, out, tables })
    }

    fn take(&mut self, table: &str, key: &str) -> Option<toml::Value> {
        self.tables.get_mut(table).and_then(|t| t.remove(key))
    }

    fn take_str(&mut self, table: &str, key: &str) -> Result<Option<String>> {
        match self.take(table, key) {
            None => Ok(None),
            Some(toml::Value::String(s)) => Ok(Some(s)),
            Some(v) => bail!("[{table}] {key} must be a string, not {v}"),
        }
    }

    /// A user path: relative to the pipeline file's folder.
    fn path(&self, p: &str) -> PathBuf {
        self.base.join(p)
    }

    fn at(&self, name: &str) -> PathBuf {
        self.out.join(name)
    }

    /// The rest of `[table]` as command-line words, refusing the keys aha run sets.
    fn options(&mut self, table: &str, managed: &[&str]) -> Result<Vec<String>> {
        let Some(t) = self.tables.remove(table) else { return Ok(Vec::new()) };
        let mut words = Vec::new();
        for (k, v) in t {
            if managed.contains(&k.as_str()) {
                bail!("[{table}] {k}: aha run sets this itself (stage files live under the output folder)");
            }
            let flag = format!("--{}", k.replace('_', "-"));
            let scalar = |v: &toml::Value| -> Result<String> {
                Ok(match v {
                    toml::Value::String(s) => s.clone(),
                    toml::Value::Integer(i) => i.to_string(),
                    toml::Value::Float(f) => f.to_string(),
                    other => bail!("[{table}] {k}: a string, number or list of them, not {other}"),
                })
            };
            match &v {
                toml::Value::Boolean(true) => words.push(flag),
                toml::Value::Boolean(false) => {}
                // `--flag=value`, so a value that starts with '-' (`up = "-y"`) is not taken for a flag.
                toml::Value::Array(items) if items.iter().all(|i| i.is_str()) => {
                    for i in items {
                        words.push(format!("{flag}={}", scalar(i)?));
                    }
                }
                toml::Value::Array(items) => {
                    let parts: Result<Vec<String>> = items.iter().map(scalar).collect();
                    words.push(format!("{flag}={}", parts?.join(",")));
                }
                other => words.push(format!("{flag}={}", scalar(other)?)),
            }
        }
        Ok(words)
    }
}

fn words(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn show(p: &Path) -> String {
    p.display().to_string()
}

/// The jobs of a pipeline file, in order, and the inline script to write (if any).
fn plan(p: &mut Pipeline) -> Result<(Vec<Job>, Option<String>)> {
    let mut jobs = Vec::new();
    // scene
    let scene = match (p.take_str("scene", "file")?, p.take_str("scene", "generate")?) {
        (Some(_), Some(_)) => bail!("[scene]: give `file` or `generate`, not both"),
        (None, None) => bail!("[scene]: missing; give `file = \"scene.ply\"` or `generate = \"furnished\"`"),
        (Some(f), None) => {
            let f = p.path(&f);
            if !f.is_file() {
                bail!("[scene] file: {} does not exist", f.display());
            }
            if let Some(t) = p.tables.get("scene").filter(|t| !t.is_empty()) {
                bail!("[scene]: unknown key `{}` beside `file`", t.keys().next().map_or("", |k| k.as_str()));
            }
            p.tables.remove("scene");
            f
        }
        (None, Some(kind)) => {
            let out = p.at("scene.ply");
            let mut w = words(&["scene", &kind, "--out", &show(&out), "--truth", &show(&p.at("scene_truth.json"))]);
            // Files the scene reads (a base scene, placed objects) are its inputs, relative to the pipeline file.
            let mut inputs = Vec::new();
            if let Some(b) = p.take_str("scene", "base")? {
                let f = p.path(&b);
                w.extend(["--base".into(), show(&f)]);
                inputs.push(f);
            }
            let place = match p.take("scene", "place") {
                None => Vec::new(),
                Some(toml::Value::String(one)) => vec![one],
                Some(toml::Value::Array(items)) => items
                    .into_iter()
                    .map(|i| i.as_str().map(str::to_string).ok_or_else(|| anyhow!("[scene] place: a list of \"FILE@X,Y,Z...\" strings")))
                    .collect::<Result<_>>()?,
                Some(other) => bail!("[scene] place: a list of \"FILE@X,Y,Z...\" strings, not {other}"),
            };
            for spec in place {
                spec.parse::<gs_core::compose::PlaceSpec>().map_err(|e| anyhow!("[scene] place: {e}"))?;
                let Some((file, rest)) = spec.rsplit_once('@') else { bail!("[scene] place: `{spec}` has no '@'") };
                let f = p.path(file);
                if !f.is_file() {
                    bail!("[scene] place: {} does not exist", f.display());
                }
                w.extend(["--place".into(), format!("{}@{rest}", show(&f))]);
                inputs.push(f);
            }
            w.extend(p.options("scene", &["out", "truth", "kind", "script"])?);
            jobs.push(Job { stage: "scene", name: "scene".into(), words: w, inputs, outputs: vec![out.clone(), p.at("scene_truth.json")] });
            out
        }
    };
    // navmap
    let (nav, preview) = (p.at("navmap.bin"), p.at("navmap.png"));
    let mut w = words(&["navmap", "--scene", &show(&scene), "--out", &show(&nav), "--preview", &show(&preview)]);
    w.extend(p.options("navmap", &["scene", "out", "preview"])?);
    jobs.push(Job { stage: "navmap", name: "navmap".into(), words: w, inputs: vec![scene.clone()], outputs: vec![nav.clone(), preview] });
    // motion
    let mut inline = None;
    let script = match p.take("motion", "script") {
        Some(toml::Value::String(f)) => {
            let f = p.path(&f);
            motion_latent::script::Script::read(&f).map_err(|e| anyhow!("[motion] script: {e}"))?;
            f
        }
        Some(toml::Value::Table(t)) => {
            let text = toml::to_string(&t).map_err(|e| anyhow!("[motion.script]: {e}"))?;
            motion_latent::script::Script::parse(&text).map_err(|e| anyhow!("[motion.script]: {e}"))?;
            inline = Some(text);
            p.at("script.toml")
        }
        Some(v) => bail!("[motion] script must be a file name or a [motion.script] table, not {v}"),
        None => bail!("[motion] script: missing; give `script = \"script.toml\"` or a [motion.script] table"),
    };
    let motion = p.at("motion.npz");
    let mut inputs = vec![nav.clone(), script.clone()];
    // A model folder and a policy file are resolved relative to the pipeline file and become inputs.
    for key in ["model", "policy"] {
        if let Some(toml::Value::String(m)) = p.tables.get("motion").and_then(|t| t.get(key)) {
            let m = p.path(m);
            inputs.push(m.clone());
            if let Some(t) = p.tables.get_mut("motion") {
                t.insert(key.into(), toml::Value::String(show(&m)));
            }
        }
    }
    let mut w = words(&["motion", "--navmap", &show(&nav), "--script", &show(&script), "--out", &show(&motion)]);
    w.extend(p.options("motion", &["navmap", "out", "label", "text"])?);
    jobs.push(Job { stage: "motion", name: "motion".into(), words: w, inputs, outputs: vec![motion.clone()] });
    // avatar
    let avatar = p.at("avatar.bin");
    let mut w = words(&["avatar", "--out", &show(&avatar)]);
    let mut inputs = Vec::new();
    match p.take_str("avatar", "gaussians")? {
        Some(g) => {
            let g = p.path(&g);
            w.extend(["--gaussians".to_string(), show(&g)]);
            inputs.push(g);
        }
        None => w.push("--default".into()),
    }
    w.extend(p.options("avatar", &["out", "default"])?);
    jobs.push(Job { stage: "avatar", name: "avatar".into(), words: w, inputs, outputs: vec![avatar.clone()] });
    // pose
    let posed = p.at("posed_gaussians.bin");
    let mut w = words(&["pose", "--avatar", &show(&avatar), "--motion", &show(&motion), "--navmap", &show(&nav), "--out", &show(&posed)]);
    w.extend(p.options("pose", &["avatar", "motion", "navmap", "out"])?);
    jobs.push(Job {
        stage: "pose",
        name: "pose".into(),
        words: w,
        inputs: vec![avatar.clone(), motion.clone(), nav.clone()],
        outputs: vec![posed.clone()],
    });
    // refine
    let (refined, report) = (p.at("refined_gaussians.bin"), p.at("refine_report.json"));
    let mut w = words(&[
        "refine",
        "--track",
        &show(&posed),
        "--motion",
        &show(&motion),
        "--avatar",
        &show(&avatar),
        "--scene",
        &show(&scene),
        "--navmap",
        &show(&nav),
        "--out",
        &show(&refined),
        "--report",
        &show(&report),
    ]);
    w.extend(p.options("refine", &["track", "motion", "avatar", "scene", "navmap", "out", "report"])?);
    jobs.push(Job {
        stage: "refine",
        name: "refine".into(),
        words: w,
        inputs: vec![posed, motion.clone(), avatar.clone(), scene.clone(), nav.clone()],
        outputs: vec![refined.clone(), report],
    });
    // render, one job per camera
    let cameras: Vec<String> = match p.take("render", "cameras") {
        None => vec!["follow".into()],
        Some(toml::Value::Array(a)) => a
            .into_iter()
            .map(|v| match v {
                toml::Value::String(s) => Ok(s),
                other => Err(anyhow!("[render] cameras: names or camera files, not {other}")),
            })
            .collect::<Result<_>>()?,
        Some(v) => bail!("[render] cameras must be a list, e.g. [\"follow\", \"orbit\"], not {v}"),
    };
    let options = p.options("render", &["scene", "track", "camera", "out", "video"])?;
    let ext = if splat_render::output::find_ffmpeg().is_some() { "mp4" } else { "apng" };
    for cam in &cameras {
        let (name, camera, mut inputs) = match cam.as_str() {
            "follow" | "orbit" => (cam.clone(), cam.clone(), Vec::new()),
            file => {
                let f = p.path(file);
                let stem = f.file_stem().map_or("camera".into(), |s| s.to_string_lossy().into_owned());
                (stem, show(&f), vec![f])
            }
        };
        let (dir, video) = (p.at(&format!("render_{name}")), p.at(&format!("{name}.{ext}")));
        let mut w = words(&["render", "--scene", &show(&scene), "--track", &show(&refined), "--camera", &camera]);
        w.extend(words(&["--out", &show(&dir), "--video", &show(&video)]));
        w.extend(options.iter().cloned());
        inputs.extend([scene.clone(), refined.clone()]);
        jobs.push(Job { stage: "render", name: format!("render-{name}"), words: w, inputs, outputs: vec![dir, video] });
    }
    // eval
    let metrics = p.at("metrics.json");
    let mut w = words(&["eval", "--motion", &show(&motion), "--navmap", &show(&nav), "--track", &show(&refined)]);
    w.extend(words(&["--scene", &show(&scene), "--avatar", &show(&avatar), "--out", &show(&metrics)]));
    w.extend(p.options("eval", &["motion", "navmap", "track", "scene", "avatar", "out"])?);
    jobs.push(Job {
        stage: "eval",
        name: "eval".into(),
        words: w,
        inputs: vec![motion, nav, refined, scene, avatar],
        outputs: vec![metrics],
    });
    if let Some((k, _)) = p.tables.iter().find(|(_, t)| !t.is_empty()) {
        bail!("[{k}]: left unused");
    }
    Ok((jobs, inline))
}

#[derive(clap::Parser)]
struct NavWords {
    #[command(flatten)]
    args: crate::nav_cmd::NavmapArgs,
}

#[derive(clap::Parser)]
struct SceneWords {
    #[command(flatten)]
    args: crate::scene_cmd::SceneArgs,
}

fn record_path(j: &Job, records: &Path) -> PathBuf {
    records.join(format!("{}.json", j.name))
}

/// The stage's record when it shows the stage up to date; else why the stage must run.
fn record_if_current(j: &Job, records: &Path) -> Result<StageRecord, String> {
    let r = StageRecord::read(&record_path(j, records)).ok_or("it has not run yet")?;
    r.check(&params(j), &j.inputs, &j.outputs).map_err(|s| s.to_string())?;
    Ok(r)
}

fn up_to_date(j: &Job, records: &Path) -> bool {
    record_if_current(j, records).is_ok()
}

/// Plan the motion script against the scene's navmap before any stage runs, so a script the scene cannot satisfy
/// (a seat that is not there, an unreachable goal) fails first. The navmap is read when its stage is up to date,
/// else built in memory (from the scene generated in memory when the scene stage would run): the navmap stage's
/// own code, run once more on a first run (a fraction of a second for a generated room).
fn check_script(jobs: &[Job], records: &Path, inline: Option<&str>) -> Result<()> {
    let (Some(nav), Some(motion)) = (jobs.iter().find(|j| j.stage == "navmap"), jobs.iter().find(|j| j.stage == "motion")) else {
        return Ok(());
    };
    let map = if up_to_date(nav, records) {
        navmap::NavMap::read(&nav.outputs[0])?
    } else {
        let words = NavWords::try_parse_from(&nav.words).map_err(|e| anyhow!("{e}"))?;
        let cloud = match jobs.iter().find(|j| j.stage == "scene").filter(|j| !up_to_date(j, records)) {
            Some(scene) => crate::scene_cmd::build(&SceneWords::try_parse_from(&scene.words).map_err(|e| anyhow!("{e}"))?.args)?.cloud,
            None => gs_core::read_scene(&words.args.scene, &gs_core::ReadOptions { drop_invalid: words.args.drop_invalid })?.cloud,
        };
        crate::nav_cmd::build(&words.args, &cloud)?
    };
    let script = motion.inputs[1].as_path();
    let parsed = match inline {
        Some(text) => motion_latent::script::Script::parse(text),
        None => motion_latent::script::Script::read(script),
    };
    parsed.and_then(|s| s.plan(&map, &navmap::RouteOptions::default())).map_err(|e| anyhow!("stage motion ({}): {e}", script.display()))?;
    Ok(())
}

/// What a stage's record compares: the program, its version and build (a content id of the sources and embedded data
/// it was built from, `build.rs`), then the stage's words. A stage run by a differently built `aha` runs again.
fn params(j: &Job) -> Vec<String> {
    let program = format!("aha {} (build {})", env!("CARGO_PKG_VERSION"), env!("AHA_BUILD_ID"));
    std::iter::once(program).chain(j.words.iter().cloned()).collect()
}

/// Run (or with `--dry-run` describe) a pipeline. `parse` checks a stage's words as the CLI would, `dispatch` runs
/// them in this process.
pub fn run(args: &RunArgs, parse: impl Fn(&[String]) -> Result<()>, dispatch: impl Fn(&[String]) -> Result<()>) -> Result<()> {
    let mut p = Pipeline::read(&args.pipeline, args.out.as_deref())?;
    let file = args.pipeline.display().to_string();
    let (jobs, inline) = plan(&mut p).map_err(|e| anyhow!("{file}: {e:#}"))?;
    for j in &jobs {
        parse(&j.words).map_err(|e| anyhow!("{file}: stage {} ({}): {e:#}", j.stage, j.words.join(" ")))?;
    }
    let last = args.until.as_deref().and_then(|u| STAGES.iter().position(|s| *s == u)).unwrap_or(STAGES.len());
    let jobs: Vec<Job> = jobs.into_iter().filter(|j| STAGES.iter().position(|s| *s == j.stage).is_some_and(|i| i <= last)).collect();
    let records = p.out.join(".aha");
    check_script(&jobs, &records, inline.as_deref()).map_err(|e| anyhow!("{file}: {e:#}"))?;
    if !args.dry_run {
        std::fs::create_dir_all(&records).with_context(|| format!("cannot create {}", records.display()))?;
        if let Some(text) = &inline {
            gs_core::write_text_if_changed(&p.at("script.toml"), text)?;
        }
    }
    let total = Instant::now();
    // Stages that will run in a dry run: their outputs count as changed downstream.
    let mut rebuilt: Vec<PathBuf> = Vec::new();
    // Stamps of the outputs so far: a stage's inputs are its upstream's outputs, not hashed again.
    let mut known: Vec<gs_core::stage::FileStamp> = Vec::new();
    let n = jobs.len();
    for (i, j) in jobs.iter().enumerate() {
        let record_path = record_path(j, &records);
        let status = if args.force.iter().any(|f| f == j.stage) {
            Err("forced".to_string())
        } else if let Some(up) = j.inputs.iter().find(|i| rebuilt.contains(i)).filter(|_| args.dry_run) {
            Err(format!("its input {} is rebuilt first", up.display()))
        } else {
            record_if_current(j, &records)
        };
        let tag = format!("[{}/{n}] {}", i + 1, j.name);
        match status {
            Ok(r) => {
                eprintln!("aha run: {tag}: up to date");
                known.extend(r.outputs);
            }
            Err(why) if args.dry_run => {
                println!("{tag}: would run ({why}): aha {}", j.words.join(" "));
                rebuilt.extend(j.outputs.iter().flat_map(|o| gs_core::stage::files_of(o).unwrap_or_else(|_| vec![o.clone()])));
                rebuilt.extend(j.outputs.iter().cloned());
            }
            Err(why) => {
                eprintln!("aha run: {tag}: running ({why})");
                // No record while the stage runs: an interrupted stage runs again next time. An output folder (a
                // render's frames) starts empty, so frames of an earlier or interrupted run (and the temporary file
                // a killed write leaves) do not stay beside the new ones.
                let _ = std::fs::remove_file(&record_path);
                for o in j.outputs.iter().filter(|o| o.is_dir()) {
                    std::fs::remove_dir_all(o).with_context(|| format!("cannot clear {}", o.display()))?;
                }
                let clock = Instant::now();
                gs_core::artifact::set_command_line(Some(std::iter::once("aha".to_string()).chain(j.words.iter().cloned()).collect()));
                let done = dispatch(&j.words);
                gs_core::artifact::set_command_line(None);
                done.with_context(|| format!("stage {} failed", j.name))?;
                let inputs = stamp_all(&j.inputs, &known).with_context(|| format!("stage {}: cannot read its inputs", j.name))?;
                let outputs = stamp_all(&j.outputs, &[]).with_context(|| format!("stage {}: an output is missing after it ran", j.name))?;
                let seconds = clock.elapsed().as_secs_f64();
                known.extend(outputs.iter().cloned());
                StageRecord { stage: j.name.clone(), params: params(j), inputs, outputs, seconds }
                    .write(&record_path)
                    .with_context(|| format!("cannot write {}", record_path.display()))?;
                eprintln!("aha run: {tag}: done in {seconds:.1} s");
            }
        }
    }
    if !args.dry_run {
        eprintln!("aha run: finished in {:.1} s; outputs in {}", total.elapsed().as_secs_f64(), p.out.display());
    }
    Ok(())
}
