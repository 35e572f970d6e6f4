//! `aha run pipeline.toml`: every stage (scene, navmap, motion, avatar, pose, refine, render, eval) from one file,
//! each skipped when its recorded inputs (by content) and parameters are unchanged. The file's tables, their keys as
//! options and the runner that skips, runs and records stages are `gs_core::pipeline`'s; this module is the plan:
//! which stages with which words, files in and files out.
//!
//! The file names the scene (a file, or `generate = "furnished"` with a seed), the motion script (a file, or an
//! inline `[motion.script]` table in the script format), and per stage any option of that stage's subcommand by its
//! long name (`[navmap] metres_per_unit = 0.5`, `[refine] off = true`, `[render] size = "640x360"`): a stage is the
//! subcommand's own code, run in-process with those words, so a pipeline stage and the command it prints behave the
//! same. Paths between stages are aha run's (DESIGN.md's artifact names, under the output folder); options naming
//! them are refused. Every stage's words are parsed before any stage runs, so an unknown key, a bad value or a script
//! that does not parse fails first, naming the stage and key; and the script is planned against the scene's navmap
//! (read when up to date, else built in memory), so a script the scene cannot satisfy fails before any stage runs.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, anyhow, bail};
use clap::Parser;
use gs_core::pipeline::{Event, Job, PipelineFile, Runner};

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

fn words(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn show(p: &Path) -> String {
    p.display().to_string()
}

/// The jobs of a pipeline file, in order, and the inline script to write (if any).
fn plan(p: &mut PipelineFile) -> Result<(Vec<Job>, Option<String>)> {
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
            if let Some(t) = p.table("scene").filter(|t| !t.is_empty()) {
                bail!("[scene]: unknown key `{}` beside `file`", t.keys().next().map_or("", |k| k.as_str()));
            }
            p.remove("scene");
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
        if let Some(toml::Value::String(m)) = p.table("motion").and_then(|t| t.get(key)) {
            let m = p.path(m);
            inputs.push(m.clone());
            if let Some(t) = p.table_mut("motion") {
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
    p.check_all_used()?;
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

/// Plan the motion script against the scene's navmap before any stage runs, so a script the scene cannot satisfy
/// (a seat that is not there, an unreachable goal) fails first. The navmap is read when its stage is up to date,
/// else built in memory (from the scene generated in memory when the scene stage would run): the navmap stage's
/// own code, run once more on a first run (a fraction of a second for a generated room).
fn check_script(jobs: &[Job], runner: &Runner, inline: Option<&str>) -> Result<()> {
    let (Some(nav), Some(motion)) = (jobs.iter().find(|j| j.stage == "navmap"), jobs.iter().find(|j| j.stage == "motion")) else {
        return Ok(());
    };
    let up_to_date = |j: &Job| runner.current(j).is_ok();
    let map = if up_to_date(nav) {
        navmap::NavMap::read(&nav.outputs[0])?
    } else {
        let words = NavWords::try_parse_from(&nav.words).map_err(|e| anyhow!("{e}"))?;
        let cloud = match jobs.iter().find(|j| j.stage == "scene").filter(|j| !up_to_date(j)) {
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

/// What a stage's record compares besides its words: the program, its version and build (a content id of the sources
/// and embedded data it was built from, `build.rs`). A stage run by a differently built `aha` runs again.
fn program() -> String {
    format!("aha {} (build {})", env!("CARGO_PKG_VERSION"), env!("AHA_BUILD_ID"))
}

/// Run (or with `--dry-run` describe) a pipeline. `parse` checks a stage's words as the CLI would, `dispatch` runs
/// them in this process.
pub fn run(args: &RunArgs, parse: impl Fn(&[String]) -> Result<()>, dispatch: impl Fn(&[String]) -> Result<()>) -> Result<()> {
    let mut p = PipelineFile::read(&args.pipeline, args.out.as_deref(), &STAGES)?;
    let file = args.pipeline.display().to_string();
    let (jobs, inline) = plan(&mut p).map_err(|e| anyhow!("{file}: {e:#}"))?;
    for j in &jobs {
        parse(&j.words).map_err(|e| anyhow!("{file}: stage {} ({}): {e:#}", j.stage, j.words.join(" ")))?;
    }
    let last = args.until.as_deref().and_then(|u| STAGES.iter().position(|s| *s == u)).unwrap_or(STAGES.len());
    let jobs: Vec<Job> = jobs.into_iter().filter(|j| STAGES.iter().position(|s| *s == j.stage).is_some_and(|i| i <= last)).collect();
    let runner = Runner { records: p.out.join(".aha"), program: program(), force: args.force.clone(), dry_run: args.dry_run };
    check_script(&jobs, &runner, inline.as_deref()).map_err(|e| anyhow!("{file}: {e:#}"))?;
    if !args.dry_run
        && let Some(text) = &inline
    {
        std::fs::create_dir_all(&p.out).with_context(|| format!("cannot create {}", p.out.display()))?;
        gs_core::write_text_if_changed(&p.at("script.toml"), text)?;
    }
    let total = Instant::now();
    let tag = |index: usize, total: usize, job: &Job| format!("[{index}/{total}] {}", job.name);
    runner.run(
        &jobs,
        |j| dispatch(&j.words),
        |event| match event {
            Event::UpToDate { index, total, job } => eprintln!("aha run: {}: up to date", tag(index, total, job)),
            Event::WouldRun { index, total, job, why } => {
                println!("{}: would run ({why}): aha {}", tag(index, total, job), job.words.join(" "))
            }
            Event::Running { index, total, job, why } => eprintln!("aha run: {}: running ({why})", tag(index, total, job)),
            Event::Done { index, total, job, seconds } => eprintln!("aha run: {}: done in {seconds:.1} s", tag(index, total, job)),
        },
    )?;
    if !args.dry_run {
        eprintln!("aha run: finished in {:.1} s; outputs in {}", total.elapsed().as_secs_f64(), p.out.display());
    }
    Ok(())
}
