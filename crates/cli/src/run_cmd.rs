//! `aha run pipeline.toml`: every stage (scene, navmap, motion, avatar, pose, refine, render, eval) from one file,
//! each skipped when its recorded inputs (by content) and parameters are unchanged. The file's tables, the plan of
//! stages (their words, files in and files out) and the runner that skips, runs and records them are
//! `gs_core::pipeline`'s; this module gives the plan what only the stage crates know (does a script parse, which
//! video format the render writes), checks every stage's words as the CLI would, and plans the motion script against
//! the scene's navmap (read when up to date, else built in memory), so an unknown key, a bad value or a script the
//! scene cannot satisfy fails before any stage runs, naming the stage and key or action. A stage is the
//! subcommand's own code, run in-process with those words, so a pipeline stage and the command it prints behave the
//! same.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::{Context, Result, anyhow};
use clap::Parser;
use gs_core::pipeline::{Event, Job, PipelineFile, Plan, PlanHooks, Runner, ScriptSource, plan};

pub use gs_core::pipeline::STAGES;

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
    let parses = |s: ScriptSource<'_>| {
        match s {
            ScriptSource::File(f) => motion_latent::script::Script::read(f).map(drop),
            ScriptSource::Text(t) => motion_latent::script::Script::parse(t).map(drop),
        }
        .map_err(|e| e.to_string())
    };
    let video_ext = if splat_render::output::find_ffmpeg().is_some() { "mp4" } else { "apng" };
    let Plan { jobs, inline_script: inline } =
        plan(&mut p, &PlanHooks { check_script: &parses, video_ext }).map_err(|e| anyhow!("{file}: {e:#}"))?;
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
