//! `aha run pipeline.toml` on a generated furnished room at a tiny size (1.5 s of motion, 50 frames of 96x54): a first run runs every stage; a second does
//! nothing; a changed refinement parameter re-runs refine and render only; a deleted motion re-runs motion, whose
//! identical bytes leave everything after it up to date; a run killed mid-render finishes the render when run again;
//! every output byte-identical to the first run's. Bad pipeline files, and scripts the scene cannot satisfy, fail
//! before any stage runs, naming the key or the action.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

mod common;
use common::{aha, p, text};

const PIPELINE: &str = r#"
out = "out"

[scene]
generate = "furnished"
seed = 3

[motion]
seed = 1

[motion.script]
start = { at = "surface:0" }

[[motion.script.action]]
idle = 1.5

[refine]
lambda_reg = 0.01

[render]
size = "96x54"
frames = "0..50"
"#;

/// SHA-256 of every file under `out` but the stage records; the refinement report and the metrics without their
/// `timings` (the one thing a re-run may not reproduce).
fn hashes(out: &Path) -> BTreeMap<PathBuf, String> {
    gs_core::stage::files_of(out)
        .unwrap()
        .into_iter()
        .filter(|f| !f.starts_with(out.join(".aha")))
        .map(|f| {
            let h = if f.ends_with("refine_report.json") || f.ends_with("metrics.json") {
                let mut v: serde_json::Value = serde_json::from_slice(&std::fs::read(&f).unwrap()).unwrap();
                v.as_object_mut().unwrap().remove("timings").expect("the report has timings");
                v.to_string()
            } else {
                gs_core::artifact::hash_file(&f).unwrap()
            };
            (f, h)
        })
        .collect()
}

/// The stages a run ran and those it found up to date, from its progress lines.
fn ran(log: &str) -> (Vec<String>, Vec<String>) {
    let (mut run, mut skipped) = (Vec::new(), Vec::new());
    for line in log.lines().filter_map(|l| l.strip_prefix("aha run: [")) {
        let Some((_, rest)) = line.split_once("] ") else { continue };
        let Some((name, what)) = rest.split_once(": ") else { continue };
        if what.starts_with("running") {
            run.push(name.to_string());
        } else if what == "up to date" {
            skipped.push(name.to_string());
        }
    }
    (run, skipped)
}

fn run(file: &Path, extra: &[&str]) -> (Vec<String>, Vec<String>) {
    let mut args = vec!["run", p(file)];
    args.extend_from_slice(extra);
    let o = aha(&args);
    let t = text(&o);
    assert!(o.status.success(), "{t}");
    ran(&t)
}

#[test]
fn a_pipeline_reruns_only_what_changed_and_resumes_an_interrupted_render() {
    let dir = aha_testkit::scratch_dir("cli-run");
    let file = dir.join("pipeline.toml");
    std::fs::write(&file, PIPELINE).unwrap();
    let out = dir.join("out");
    let all = ["scene", "navmap", "motion", "avatar", "pose", "refine", "render-follow", "eval"].map(String::from).to_vec();
    assert_eq!(run(&file, &[]).0, all);
    for name in [
        "scene.ply",
        "navmap.bin",
        "script.toml",
        "motion.npz",
        "avatar.bin",
        "posed_gaussians.bin",
        "refined_gaussians.bin",
        "metrics.json",
    ] {
        assert!(out.join(name).is_file(), "{name}");
    }
    assert!(out.join("render_follow/frames").read_dir().unwrap().count() == 50);
    let first = hashes(&out);

    // Nothing changed: nothing runs, nothing is rewritten.
    let times: Vec<_> = first.keys().map(|f| std::fs::metadata(f).unwrap().modified().unwrap()).collect();
    assert_eq!(run(&file, &[]), (vec![], all.clone()));
    assert_eq!(times, first.keys().map(|f| std::fs::metadata(f).unwrap().modified().unwrap()).collect::<Vec<_>>());
    // Nor when the file is named another way, from its own folder (the records once held the words as spelled).
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_aha")).args(["run", "./pipeline.toml"]).current_dir(&dir).output().unwrap();
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(ran(&text(&o)), (vec![], all.clone()));
    // Nor when the output folder was moved: the records name its files relative to it.
    let moved = dir.join("moved");
    std::fs::rename(&out, &moved).unwrap();
    assert_eq!(run(&file, &["--out", p(&moved)]), (vec![], all.clone()));
    std::fs::rename(&moved, &out).unwrap();

    // A refinement parameter: refine and render only; back to the old value: the first run's bytes.
    std::fs::write(&file, PIPELINE.replace("lambda_reg = 0.01", "lambda_reg = 0.02")).unwrap();
    let dry = aha(&["run", p(&file), "--dry-run"]);
    let t = text(&dry);
    assert!(t.contains("refine: would run (its parameters changed)") && t.contains("render-follow: would run"), "{t}");
    assert!(!t.contains("motion: would run"), "{t}");
    assert_eq!(run(&file, &[]).0, ["refine", "render-follow", "eval"]);
    assert_ne!(hashes(&out), first);
    std::fs::write(&file, PIPELINE).unwrap();
    assert_eq!(run(&file, &[]).0, ["refine", "render-follow", "eval"]);
    assert_eq!(hashes(&out), first);

    // A deleted motion: motion runs again, to the same bytes, so pose, refine and render stay up to date.
    std::fs::remove_file(out.join("motion.npz")).unwrap();
    let (r, s) = run(&file, &[]);
    assert_eq!(r, ["motion"]);
    assert!(s.contains(&"pose".to_string()) && s.contains(&"render-follow".to_string()));
    assert_eq!(hashes(&out), first);

    // Killed mid-render: the next run renders again and ends with the same files.
    let frames = out.join("render_follow/frames");
    std::fs::remove_dir_all(&frames).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_aha"))
        .args(["run", p(&file), "--force", "render"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let clock = Instant::now();
    while frames.read_dir().map_or(0, |d| d.count()) < 5 && clock.elapsed() < Duration::from_secs(120) {
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap();
    child.wait().unwrap();
    let partial = frames.read_dir().map_or(0, |d| d.count());
    let (r, _) = run(&file, &[]);
    assert_eq!(r, ["render-follow"], "after a kill with {partial} frames written");
    assert_eq!(hashes(&out), first);

    // --until stops early; --force runs an up-to-date stage (whose same bytes leave the rest up to date).
    assert_eq!(
        run(&file, &["--force", "navmap", "--until", "motion"]),
        (vec!["navmap".to_string()], all[..1].iter().chain(&all[2..3]).cloned().collect())
    );
}

#[test]
fn bad_pipeline_files_fail_before_any_stage_runs() {
    let dir = aha_testkit::scratch_dir("cli-run-bad");
    let base = PIPELINE.replace("out = \"out\"", "");
    let cases: Vec<(String, &str)> = vec![
        (format!("colour = 1\n{base}"), "unknown key `colour`"),
        (base.replace("lambda_reg = 0.01", "lambda_reg = 0.01\nwobble = 2"), "stage refine"),
        (base.replace("lambda_reg = 0.01", "lambda_reg = 0.01\nwobble = 2"), "--wobble"),
        (base.replace("[refine]", "[refine]\nout = \"x.bin\""), "[refine] out: aha run sets this itself"),
        (base.replace("generate = \"furnished\"", "file = \"missing.ply\""), "[scene] file"),
        (base.replace("idle = 1.5", "fly = 1.5"), "[motion.script]"),
        (base.replace("size = \"96x54\"", "size = \"huge\""), "stage render"),
        (base.replace("[scene]\n", "").replace("generate = \"furnished\"\nseed = 3\n", ""), "[scene]: missing"),
    ];
    for (k, (body, want)) in cases.iter().enumerate() {
        let sub = dir.join(format!("case{k}"));
        std::fs::create_dir_all(&sub).unwrap();
        let file = sub.join("pipeline.toml");
        std::fs::write(&file, body).unwrap();
        let o = aha(&["run", p(&file)]);
        let t = text(&o);
        assert!(!o.status.success() && t.contains(want), "case {k}: want {want:?} in {t}");
        assert!(t.contains(p(&file)), "case {k}: the message names the file: {t}");
        assert!(!sub.join("out").exists(), "case {k}: nothing may be written");
    }
    // A script the scene cannot satisfy fails before any stage runs too (the navmap is built in memory to plan it),
    // naming the action; nothing is written.
    let sub = dir.join("unsatisfiable");
    std::fs::create_dir_all(&sub).unwrap();
    let file = sub.join("pipeline.toml");
    std::fs::write(&file, base.replace("idle = 1.5", "sit = \"seat:99\"")).unwrap();
    let o = aha(&["run", p(&file)]);
    let t = text(&o);
    assert!(!o.status.success() && t.contains("action 0 (sit): seat:99 was not found") && t.contains("stage motion"), "{t}");
    assert!(!sub.join("out").exists(), "nothing may be written: {t}");
}
