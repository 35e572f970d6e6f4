//! `aha train` on a few shipped CMU clips: the losses fall, a resumed run (with scheduled rollout training) ends
//! exactly where an uninterrupted one does, and the model folder it writes drives `aha motion --label`. Also
//! `aha motion --from-bvh` and `aha demo`.

mod common;
use common::{aha, p, text};

fn losses(dir: &std::path::Path, stage: f64) -> Vec<f64> {
    let log: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(dir.join("train_log.json")).unwrap()).unwrap();
    log["losses"].as_array().unwrap().iter().filter(|e| e[0].as_f64() == Some(stage)).map(|e| e[2].as_f64().unwrap()).collect()
}

#[test]
fn a_few_training_steps_lower_the_losses_and_resume_exactly() {
    let clips = aha_testkit::shared_or_skip!("data/mocap/cmu");
    let labels = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/motion/cmu_labels.json");
    let dir = aha_testkit::scratch_dir("cli-train");
    // Every run trains the tiny model on the same 4 clips; `extra` says what and how long.
    let run_train = |out: &std::path::Path, extra: &[&str]| {
        let mut args =
            vec!["train", "--clips", p(&clips), "--labels", labels, "--out", p(out), "--size", "tiny", "--max-clips", "4", "--batch", "16"];
        args.extend_from_slice(extra);
        let o = aha(&args);
        assert!(o.status.success(), "{}", text(&o));
        text(&o)
    };
    // The runs from scratch have the same schedule; `extra` adds --stop-after, --resume or training options.
    let schedule = ["--vae-steps", "60", "--denoiser-steps", "60", "--checkpoint-every", "10", "--lr", "2e-3"];
    let train = |out: &std::path::Path, extra: &[&str]| run_train(out, &[&schedule[..], extra].concat());
    let whole = dir.join("whole");
    let out = train(&whole, &[]);
    assert!(out.contains("primitives") && out.contains("wrote the model"), "{out}");
    for stage in [1.0, 2.0] {
        let l = losses(&whole, stage);
        assert_eq!(l.len(), 60);
        let (first, last) = (l[..10].iter().sum::<f64>() / 10.0, l[50..].iter().sum::<f64>() / 10.0);
        eprintln!("stage {stage}: mean loss of steps 1-10 {first:.4}, of steps 51-60 {last:.4}");
        assert!(last < 0.8 * first, "stage {stage}: {first} -> {last}");
    }
    // With scheduled rollout training and the balanced sampler (whose losses are not comparable step to step: the
    // model's own histories change as it learns), interrupted in the denoiser stage, then resumed: the same model
    // as the uninterrupted run.
    let rollout = ["--rollout-prob", "0.5", "--rollout-ramp", "0.5", "--balance-labels", "--boost-starts"];
    let whole = dir.join("rollout");
    let o = train(&whole, &rollout);
    assert!(o.contains("set off"), "{o}");
    let parts = dir.join("parts");
    let o = train(&parts, &[&rollout[..], &["--stop-after", "85"]].concat());
    assert!(o.contains("stopped at stage 2 step 25"), "{o}");
    assert!(!parts.join("model.safetensors").exists());
    let o = train(&parts, &[&rollout[..], &["--resume"]].concat());
    assert!(o.contains("resuming"), "{o}");
    let read = |d: &std::path::Path| {
        let a = gs_core::Artifact::open(&d.join("model.safetensors")).unwrap();
        a.order.iter().map(|n| (n.clone(), a.read_f32(n).unwrap())).collect::<Vec<_>>()
    };
    assert!(read(&whole) == read(&parts), "a resumed run differs from an uninterrupted one");
    // Fine-tuning the decoder alone (with the foot-contact and foot-velocity losses) leaves the encoder, and so the
    // latent space, as it was.
    let whole = dir.join("whole");
    let tuned = dir.join("decoder");
    let feet = ["--vae-foot-contact", "1", "--vae-foot-velocity", "1"];
    let decoder_only = [&["--vae-from", p(&whole), "--denoiser-too", "--decoder-steps", "5", "--denoiser-steps", "0"][..], &feet].concat();
    run_train(&tuned, &decoder_only);
    let (before, after) = (read(&whole), read(&tuned));
    let mut changed = 0;
    for ((name, a), (name_b, b)) in before.iter().zip(&after) {
        assert_eq!(name, name_b);
        let decoder = motion_latent::train::is_decoder_weight(name.trim_start_matches("vae."));
        if !name.starts_with("vae.") || !decoder {
            assert!(a == b, "{name} changed");
        } else if a != b {
            changed += 1;
        }
    }
    assert!(changed > 0, "no decoder weight changed");
    // The folder drives `aha motion`.
    let m = dir.join("walk.npz");
    let o = aha(&["motion", "--model", p(&whole), "--label", "walk", "--seconds", "2", "--out", p(&m)]);
    assert!(o.status.success(), "{}", text(&o));
    let motion = gs_core::motion::Motion::read(&m, |_| None).unwrap();
    assert_eq!((motion.frame_count(), motion.joint_count()), (66, 22));
    let o = aha(&["motion", "--model", p(&whole), "--label", "moonwalk", "--out", p(&m)]);
    assert!(!o.status.success() && text(&o).contains("unknown prompt `moonwalk`") && text(&o).contains("`walk`"), "{}", text(&o));
}

#[test]
fn motion_from_bvh_and_its_errors() {
    let clip = aha_testkit::shared_or_skip!("data/mocap/cmu/02_01.bvh.gz");
    let dir = aha_testkit::scratch_dir("cli-bvh");
    let out = dir.join("m.npz");
    let o = aha(&["motion", "--from-bvh", p(&clip), "--drop-first-frame", "--fps", "120", "--out", p(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    let m = gs_core::motion::Motion::read(&out, |_| None).unwrap();
    assert_eq!((m.frame_count(), m.joint_count(), m.fps), (86, 22, 30.0));
    let bad = dir.join("bad.bvh");
    std::fs::write(&bad, "HIERARCHY\nROOT Hips\n{\n OFFSET 0 0 0\n CHANNELS 3 Xrotation Yrotation Zrotation\n}\nMOTION\nFrames: 5\nFrame Time: 0.01\n0 0 0\n").unwrap();
    let o = aha(&["motion", "--from-bvh", p(&bad), "--out", p(&dir.join("x.npz"))]);
    assert!(!o.status.success() && text(&o).contains("bad.bvh") && text(&o).contains("truncated"), "{}", text(&o));
    assert!(!dir.join("x.npz").exists());
}

#[test]
fn demo_runs_on_the_embedded_defaults() {
    // The AHA demo as an `aha run` pipeline in a generated room, at a tiny size: every artifact, both videos, the
    // metrics; its pipeline file re-runs with nothing to do.
    let dir = aha_testkit::scratch_dir("cli-demo");
    let o = aha(&["demo", "--out", p(&dir), "--size", "48x27"]);
    assert!(o.status.success(), "{}", text(&o));
    for f in ["pipeline.toml", "scene.ply", "navmap.bin", "motion.npz", "avatar.bin", "posed_gaussians.bin", "refined_gaussians.bin"] {
        assert!(dir.join(f).exists(), "{f} missing: {}", text(&o));
    }
    assert!(dir.join("render_follow/frames/000000.png").exists() && dir.join("render_orbit/frames/000000.png").exists());
    // A video with or without ffmpeg.
    let ext = if splat_render::output::find_ffmpeg().is_some() { "mp4" } else { "apng" };
    for cam in ["follow", "orbit"] {
        let video = dir.join(format!("{cam}.{ext}"));
        assert!(std::fs::metadata(&video).map(|m| m.len() > 100).unwrap_or(false), "{} missing: {}", video.display(), text(&o));
    }
    // The script's steps, judged.
    let v: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("metrics.json")).unwrap()).unwrap();
    let verbs: Vec<&str> = v["scene_motion"]["steps"].as_array().unwrap().iter().filter_map(|s| s["verb"].as_str()).collect();
    assert!(verbs.contains(&"sit") && verbs.contains(&"reach"), "{verbs:?}");
    // The furnished default room, with both captures placed, and the refinement off | on still of a seated frame.
    let truth: serde_json::Value = serde_json::from_slice(&std::fs::read(dir.join("scene_truth.json")).unwrap()).unwrap();
    let objects: Vec<&str> = truth["objects"].as_array().unwrap().iter().filter_map(|o| o["name"].as_str()).collect();
    assert_eq!(objects, ["plant", "tarot cards"]);
    let still = image::open(dir.join("refine_off_on.png")).unwrap();
    assert_eq!((still.width(), still.height()), (2 * 640 + splat_render::compare::DIVIDER_PX, 480));
    let o = aha(&["run", p(&dir.join("pipeline.toml"))]);
    assert!(o.status.success() && !text(&o).contains("running"), "{}", text(&o));
    // The two Gaussian tracks alone are 2.4 GB; a passing run does not keep them.
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn free_rollouts_of_the_default_model_stay_on_the_floor() {
    // Floor tracking (on by default) keeps the lowest joint near the seed's standing height (toes, ~2 cm) for 10 s
    // of the labels that stay on the floor; a figure that floats or sinks fails. (`other`, which holds the CMU
    // playground jumps, is left out: the default model's `other` jumps and rises, 0.176 m mean lowest joint against
    // 0.06 m in the real clips, as its model card says.)
    let dir = aha_testkit::scratch_dir("cli-floor");
    for label in ["walk", "sit-stand", "turn", "pick-reach"] {
        let out = dir.join(format!("{label}.npz"));
        let o = aha(&["motion", "--label", label, "--seconds", "10", "--seed", "1", "--out", p(&out)]);
        assert!(o.status.success(), "{}", text(&o));
        let m = gs_core::motion::Motion::read(&out, |_| None).unwrap();
        let joints = m.joints.as_ref().unwrap();
        let lowest: Vec<f64> = joints.chunks_exact(22).map(|f| f.iter().map(|j| j[2]).fold(f64::INFINITY, f64::min)).collect();
        let (lo, hi) = lowest.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &z| (a.min(z), b.max(z)));
        let mean = lowest.iter().sum::<f64>() / lowest.len() as f64;
        eprintln!("{label}: lowest joint {lo:.3} .. {hi:.3} m, mean {mean:.3} m");
        assert!(lo > -0.05 && mean > 0.0 && mean < 0.1 && hi < 0.4, "{label}: lowest joint {lo:.3} .. {hi:.3} m, mean {mean:.3}");
    }
}

#[test]
#[ignore = "fails on the shipped K4 model, which is issue 17's cause (1.85x and 2.83x); on until a retrained default ships"]
fn the_default_models_primitives_join_their_history() {
    // Issue 17's cause: the shipped model's VAE placed each decoded primitive a few centimetres off the history it
    // continues (reconstructing held-out real primitives from their real histories, the step from the history's last
    // frame to the first decoded frame was 1.85x the real step in `walk` and 2.8x over all labels, while the steps
    // inside a primitive matched), so every seam of a rollout jumped. The single-primitive table of
    // `aha evaluate-model` measures it.
    let clips = aha_testkit::shared_or_skip!("data/mocap/cmu");
    let labels = concat!(env!("CARGO_MANIFEST_DIR"), "/../../data/motion/cmu_labels.json");
    let dir = aha_testkit::scratch_dir("cli-seams");
    let json = dir.join("eval.json");
    let o = aha(&["evaluate-model", "--clips", p(&clips), "--labels", labels, "--seeds", "1", "--seconds", "0.4", "--json", p(&json)]);
    assert!(o.status.success(), "{}", text(&o));
    let e: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let step = |label: &str, which: &str| e["primitives"][label][which]["seam_speed"].as_f64().unwrap();
    for (label, most) in [("walk", 1.25), ("all", 1.7)] {
        let (vae, real) = (step(label, "vae"), step(label, "real"));
        assert!(vae <= most * real, "{label}: the VAE's first frame steps {vae:.2} m/s from the history, the real one {real:.2}");
    }
}
