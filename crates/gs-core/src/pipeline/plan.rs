//! The plan of `aha run`: a pipeline file's tables turned into the stages to run (scene, navmap, motion, avatar,
//! pose, refine, render per camera, eval), each with its command-line words, the files it reads and those it writes.
//!
//! The file names the scene (a file, or `generate = "furnished"` with a seed), the motion script (a file, or an
//! inline `[motion.script]` table in the script format), and per stage any option of that stage's subcommand by its
//! long name (`[navmap] metres_per_unit = 0.5`, `[refine] off = true`, `[render] size = "640x360"`). Paths between
//! stages are aha run's (DESIGN.md's artifact names, under the output folder); options naming them are refused
//! ([`PipelineError::Managed`]). User paths are relative to the pipeline file. What only a stage crate knows (whether
//! a script parses, which video format the render writes) comes in through [`PlanHooks`], since gs-core depends on
//! no stage crate.

use std::path::{Path, PathBuf};

use super::{Job, PipelineError, PipelineFile, value_error};

/// The stages in order; `aha run --force` and `--until` name them.
pub const STAGES: [&str; 8] = ["scene", "navmap", "motion", "avatar", "pose", "refine", "render", "eval"];

/// A motion script as the pipeline file gives it.
pub enum ScriptSource<'a> {
    File(&'a Path),
    /// An inline `[motion.script]` table, as script-format TOML text.
    Text(&'a str),
}

/// What the plan asks of the stages it does not know.
pub struct PlanHooks<'a> {
    /// Whether a motion script parses (its message when it does not).
    pub check_script: &'a dyn Fn(ScriptSource<'_>) -> Result<(), String>,
    /// The extension of the videos the render stage writes (`mp4` with ffmpeg, else `apng`).
    pub video_ext: &'a str,
}

/// The stages of a pipeline file, in order, and the inline script the motion stage reads (written to
/// `OUT/script.toml` before the stages run), if the file gives one.
pub struct Plan {
    pub jobs: Vec<Job>,
    pub inline_script: Option<String>,
}

fn words(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

fn show(p: &Path) -> String {
    p.display().to_string()
}

fn table_error(table: &str, message: impl Into<String>) -> PipelineError {
    PipelineError::Table { table: table.into(), message: message.into() }
}

/// The scene stage (a generated scene) or the user's scene file; returns the scene the other stages read.
fn scene(p: &mut PipelineFile, jobs: &mut Vec<Job>) -> Result<PathBuf, PipelineError> {
    match (p.take_str("scene", "file")?, p.take_str("scene", "generate")?) {
        (Some(_), Some(_)) => Err(table_error("scene", "give `file` or `generate`, not both")),
        (None, None) => Err(table_error("scene", "missing; give `file = \"scene.ply\"` or `generate = \"furnished\"`")),
        (Some(f), None) => {
            let f = p.path(&f);
            if !f.is_file() {
                return Err(value_error("scene", "file", format!("{} does not exist", f.display())));
            }
            if let Some(t) = p.table("scene").filter(|t| !t.is_empty()) {
                let key = t.keys().next().map_or("", |k| k.as_str());
                return Err(table_error("scene", format!("unknown key `{key}` beside `file`")));
            }
            p.remove("scene");
            Ok(f)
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
            let list = || value_error("scene", "place", "a list of \"FILE@X,Y,Z...\" strings");
            let place: Vec<String> = match p.take("scene", "place") {
                None => Vec::new(),
                Some(toml::Value::String(one)) => vec![one],
                Some(toml::Value::Array(items)) => {
                    items.into_iter().map(|i| i.as_str().map(str::to_string).ok_or_else(list)).collect::<Result<_, _>>()?
                }
                Some(other) => {
                    return Err(value_error("scene", "place", format!("a list of \"FILE@X,Y,Z...\" strings, not {other}")));
                }
            };
            for spec in place {
                spec.parse::<crate::compose::PlaceSpec>().map_err(|e| value_error("scene", "place", e.to_string()))?;
                let Some((file, rest)) = spec.rsplit_once('@') else {
                    return Err(value_error("scene", "place", format!("`{spec}` has no '@'")));
                };
                let f = p.path(file);
                if !f.is_file() {
                    return Err(value_error("scene", "place", format!("{} does not exist", f.display())));
                }
                w.extend(["--place".into(), format!("{}@{rest}", show(&f))]);
                inputs.push(f);
            }
            w.extend(p.options("scene", &["out", "truth", "kind", "script"])?);
            jobs.push(Job { stage: "scene", name: "scene".into(), words: w, inputs, outputs: vec![out.clone(), p.at("scene_truth.json")] });
            Ok(out)
        }
    }
}

/// The motion script's file (the user's, or `OUT/script.toml` for an inline table) and the inline text.
fn script(p: &mut PipelineFile, hooks: &PlanHooks) -> Result<(PathBuf, Option<String>), PipelineError> {
    match p.take("motion", "script") {
        Some(toml::Value::String(f)) => {
            let f = p.path(&f);
            (hooks.check_script)(ScriptSource::File(&f)).map_err(|e| value_error("motion", "script", e))?;
            Ok((f, None))
        }
        Some(toml::Value::Table(t)) => {
            let text = toml::to_string(&t).map_err(|e| table_error("motion.script", e.to_string()))?;
            (hooks.check_script)(ScriptSource::Text(&text)).map_err(|e| table_error("motion.script", e))?;
            Ok((p.at("script.toml"), Some(text)))
        }
        Some(v) => Err(value_error("motion", "script", format!("a file name or a [motion.script] table, not {v}"))),
        None => Err(value_error("motion", "script", "missing; give `script = \"script.toml\"` or a [motion.script] table")),
    }
}

/// The render stage's cameras: `follow`, `orbit` or camera files (default: `follow`).
fn cameras(p: &mut PipelineFile) -> Result<Vec<String>, PipelineError> {
    match p.take("render", "cameras") {
        None => Ok(vec!["follow".into()]),
        Some(toml::Value::Array(a)) => a
            .into_iter()
            .map(|v| match v {
                toml::Value::String(s) => Ok(s),
                other => Err(value_error("render", "cameras", format!("names or camera files, not {other}"))),
            })
            .collect(),
        Some(v) => Err(value_error("render", "cameras", format!("a list, e.g. [\"follow\", \"orbit\"], not {v}"))),
    }
}

/// The stages of pipeline file `p`, in order (see the module header); every key of the file must be used.
pub fn plan(p: &mut PipelineFile, hooks: &PlanHooks) -> Result<Plan, PipelineError> {
    let mut jobs = Vec::new();
    let scene = scene(p, &mut jobs)?;
    // navmap
    let (nav, preview) = (p.at("navmap.bin"), p.at("navmap.png"));
    let mut w = words(&["navmap", "--scene", &show(&scene), "--out", &show(&nav), "--preview", &show(&preview)]);
    w.extend(p.options("navmap", &["scene", "out", "preview"])?);
    jobs.push(Job { stage: "navmap", name: "navmap".into(), words: w, inputs: vec![scene.clone()], outputs: vec![nav.clone(), preview] });
    // motion
    let (script, inline_script) = script(p, hooks)?;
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
    let inputs = vec![avatar.clone(), motion.clone(), nav.clone()];
    jobs.push(Job { stage: "pose", name: "pose".into(), words: w, inputs, outputs: vec![posed.clone()] });
    // refine
    let (refined, report) = (p.at("refined_gaussians.bin"), p.at("refine_report.json"));
    let mut w = words(&["refine", "--track", &show(&posed), "--motion", &show(&motion), "--avatar", &show(&avatar)]);
    w.extend(words(&["--scene", &show(&scene), "--navmap", &show(&nav), "--out", &show(&refined), "--report", &show(&report)]));
    w.extend(p.options("refine", &["track", "motion", "avatar", "scene", "navmap", "out", "report"])?);
    let inputs = vec![posed, motion.clone(), avatar.clone(), scene.clone(), nav.clone()];
    jobs.push(Job { stage: "refine", name: "refine".into(), words: w, inputs, outputs: vec![refined.clone(), report] });
    // render, one job per camera
    let cameras = cameras(p)?;
    let options = p.options("render", &["scene", "track", "camera", "out", "video"])?;
    for cam in &cameras {
        let (name, camera, mut inputs) = match cam.as_str() {
            "follow" | "orbit" => (cam.clone(), cam.clone(), Vec::new()),
            file => {
                let f = p.path(file);
                let stem = f.file_stem().map_or("camera".into(), |s| s.to_string_lossy().into_owned());
                (stem, show(&f), vec![f])
            }
        };
        let (dir, video) = (p.at(&format!("render_{name}")), p.at(&format!("{name}.{}", hooks.video_ext)));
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
    let inputs = vec![motion, nav, refined, scene, avatar];
    jobs.push(Job { stage: "eval", name: "eval".into(), words: w, inputs, outputs: vec![metrics] });
    p.check_all_used()?;
    Ok(Plan { jobs, inline_script })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn read(body: &str, name: &str) -> PipelineFile {
        let d = aha_testkit::scratch_dir(&format!("gs-core-plan-{name}"));
        let file = d.join("pipeline.toml");
        std::fs::write(&file, body).unwrap();
        PipelineFile::read(&file, None, &STAGES).unwrap()
    }

    type Check<'a> = &'a dyn Fn(ScriptSource<'_>) -> Result<(), String>;

    fn hooks<'a>(check: Check<'a>) -> PlanHooks<'a> {
        PlanHooks { check_script: check, video_ext: "apng" }
    }

    const BODY: &str = "[scene]\ngenerate = \"furnished\"\nseed = 3\n[motion]\nseed = 1\n[motion.script]\naction = [{ idle = 1.5 }]\n[refine]\noff = true\n[render]\ncameras = [\"follow\", \"orbit\"]\nsize = \"96x54\"\n";

    #[test]
    fn a_pipeline_file_plans_every_stage_with_its_files() {
        let seen = std::cell::RefCell::new(Vec::new());
        let check = |s: ScriptSource<'_>| {
            if let ScriptSource::Text(t) = s {
                seen.borrow_mut().push(t.to_string());
            }
            Ok(())
        };
        let mut p = read(BODY, "all");
        let plan = plan(&mut p, &hooks(&check)).unwrap();
        let names: Vec<&str> = plan.jobs.iter().map(|j| j.name.as_str()).collect();
        assert_eq!(names, ["scene", "navmap", "motion", "avatar", "pose", "refine", "render-follow", "render-orbit", "eval"]);
        // The inline script is checked once and written for the motion stage, which reads it as an input.
        assert_eq!(seen.borrow().len(), 1);
        assert_eq!(plan.inline_script.as_deref(), Some(seen.borrow()[0].as_str()));
        let motion = &plan.jobs[2];
        assert_eq!(motion.inputs, [p.at("navmap.bin"), p.at("script.toml")]);
        assert!(motion.words.ends_with(&["--seed=1".to_string()]), "{:?}", motion.words);
        // Options become the stage's words; every stage reads what the ones before wrote.
        assert!(plan.jobs[5].words.contains(&"--off".to_string()));
        let orbit = &plan.jobs[7];
        assert_eq!(orbit.outputs, [p.at("render_orbit"), p.at("orbit.apng")]);
        assert!(orbit.words.contains(&"--size=96x54".to_string()) && orbit.inputs.contains(&p.at("refined_gaussians.bin")));
        assert_eq!(plan.jobs[0].outputs[0], plan.jobs[1].inputs[0]);
    }

    #[test]
    fn bad_tables_are_refused_naming_the_table_and_key() {
        let ok = |_: ScriptSource<'_>| Ok(());
        let refuse = |_: ScriptSource<'_>| Err("action 0: unknown verb `fly`".to_string());
        let cases: [(String, Check, &str); 6] = [
            (BODY.replace("generate = \"furnished\"\nseed = 3\n", ""), &ok, "[scene]: missing"),
            (BODY.replace("seed = 3", "file = \"x.ply\""), &ok, "[scene]: give `file` or `generate`, not both"),
            (BODY.replace("generate = \"furnished\"\nseed = 3", "file = \"none.ply\""), &ok, "[scene] file: "),
            (BODY.to_string(), &refuse, "[motion.script]: action 0: unknown verb `fly`"),
            (BODY.replace("cameras = [\"follow\", \"orbit\"]", "cameras = \"follow\""), &ok, "[render] cameras: a list"),
            (BODY.replace("off = true", "out = \"r.bin\""), &ok, "[refine] out: aha run sets this itself"),
        ];
        for (k, (body, check, want)) in cases.iter().enumerate() {
            let mut p = read(body, &format!("bad{k}"));
            let e = plan(&mut p, &hooks(*check)).err().map(|e| e.to_string()).unwrap_or_default();
            assert!(e.contains(want), "case {k}: want {want:?} in {e:?}");
        }
    }
}
