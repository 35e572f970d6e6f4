//! `aha motion` with DART's tiny checkpoints: a real rollout from the shell, read back by our reader and by numpy.

use gs_core::Artifact;
use motion_latent::geometry::{Layout, Placement, frame_from_features};
use motion_latent::rollout::frames_to_motion;

mod common;
use common::{aha, p, text};

#[test]
fn motion_from_tiny_dart_checkpoints() {
    let golden = Artifact::open(&aha_testkit::shared_or_skip!("golden/dart/dart_tiny_golden.safetensors")).unwrap();
    let root = aha_testkit::shared_or_skip!("golden/dart/tiny_checkpoints");
    let dir = aha_testkit::scratch_dir("cli-motion");
    // A seed motion: the golden history frames and the first decoded future frame, as world frames.
    let (vae_dir, den_dir, mean_std) = (root.join("mvae/tiny_vae"), root.join("mld_denoiser/tiny_den"), root.join("mean_std_h2_f8.pkl"));
    let norm = motion_latent::store::ModelFiles::from_dart(&vae_dir, &den_dir, &mean_std, [0.0; 3], 30.0).unwrap().normalizer;
    let hist = norm.denormalize(&golden.read_f32("in.history_normalized").unwrap()[..552]);
    let fut = norm.denormalize(&golden.read_f32("out.vae_decode_features_normalized").unwrap()[..276]);
    let place = Placement {
        rotation: glam::DMat3::from_rotation_z(0.7),
        translation: glam::DVec3::new(1.0, 2.0, 0.9),
        pelvis_delta: glam::DVec3::new(0.0031, -0.3514, 0.012),
    };
    let frames: Vec<_> =
        [&hist[..276], &hist[276..], &fut[..]].iter().map(|f| place.to_world(&frame_from_features(f, Layout::DART))).collect();
    let names: Vec<String> = gs_avatar::body::SMPL_JOINTS[..22].iter().map(|s| s.to_string()).collect();
    let seed = frames_to_motion(&frames, names, gs_avatar::makehuman::SMPL_PARENTS[..22].to_vec(), 30.0, "male");
    let seed_path = dir.join("seed.npz");
    seed.write(std::fs::File::create(&seed_path).unwrap()).unwrap();
    let emb: Vec<String> = golden.read_f32("in.text_embedding").unwrap()[..512].iter().map(|v| v.to_string()).collect();
    let prompts = dir.join("prompts.json");
    std::fs::write(
        &prompts,
        format!(r#"{{"format":"aha.prompts","format_version":1,"dim":512,"prompts":{{"walk":[{}]}}}}"#, emb.join(",")),
    )
    .unwrap();
    let out = dir.join("motion.npz");
    let run = |text_arg: &str, out: &std::path::Path, extra: &[&str]| {
        let mut all = vec![
            "motion",
            "--dart-vae",
            p(&vae_dir),
            "--dart-denoiser",
            p(&den_dir),
            "--mean-std",
            p(&mean_std),
            "--prompts",
            p(&prompts),
            "--text",
            text_arg,
            "--seed-motion",
            p(&seed_path),
            "--out",
            p(out),
            "--seed",
            "3",
        ];
        all.extend_from_slice(extra);
        aha(&all)
    };
    let args = |text_arg: &str, out: &std::path::Path| run(text_arg, out, &[]);
    let o = args("walk*2", &out);
    assert!(o.status.success(), "{}", text(&o));
    assert!(text(&o).contains("18 frames"), "{}", text(&o));
    let m = gs_core::motion::Motion::read(&out, |_| None).unwrap();
    assert_eq!((m.frame_count(), m.joint_count()), (18, 22));
    // The first two frames are the seed's first two frames (the history, placed back in the world).
    let j = m.joints.as_ref().unwrap();
    let sj = seed.joints.as_ref().unwrap();
    let e = j[..44].iter().zip(&sj[..44]).map(|(a, b)| (0..3).map(|k| (a[k] - b[k]).abs()).fold(0.0, f64::max)).fold(0.0, f64::max);
    assert!(e < 1e-5, "{e}");
    // Same seed, same bytes.
    let out2 = dir.join("motion2.npz");
    assert!(args("walk*2", &out2).status.success());
    assert_eq!(std::fs::read(&out).unwrap(), std::fs::read(&out2).unwrap());
    // An unknown prompt lists the known ones; nothing is written.
    let bad = dir.join("bad.npz");
    let o = args("walk,jump", &bad);
    assert!(!o.status.success() && text(&o).contains("unknown prompt `jump`") && text(&o).contains("`walk`"), "{}", text(&o));
    assert!(!bad.exists());
    // Exported to the project's format and rolled out from there: the same motion.
    let exported = dir.join("model");
    let out3 = dir.join("motion3.npz");
    let exported_run = run("walk*2", &out3, &["--export-model", p(&exported)]);
    assert!(exported_run.status.success(), "{}", text(&exported_run));
    let out4 = dir.join("motion4.npz");
    let o = aha(&[
        "motion",
        "--model",
        p(&exported),
        "--prompts",
        p(&prompts),
        "--text",
        "walk*2",
        "--seed-motion",
        p(&seed_path),
        "--out",
        p(&out4),
        "--seed",
        "3",
    ]);
    assert!(o.status.success(), "{}", text(&o));
    assert_eq!(std::fs::read(&out4).unwrap(), std::fs::read(&out).unwrap());
    let o = aha(&["motion", "--prompts", p(&prompts), "--text", "walk", "--seed-motion", p(&seed_path), "--out", p(&bad)]);
    // Without a model the embedded default one is used, whose label table is not 512-D CLIP.
    assert!(!o.status.success() && text(&o).contains("embeddings have 512 values; the denoiser expects"), "{}", text(&o));
    // numpy reads it (skipped without numpy).
    let script = format!(
        "import numpy as np\nd = np.load('{}')\nassert d['poses'].shape == (18, 66), d['poses'].shape\nassert d['trans'].shape == (18, 3)\nassert d['joints'].shape == (18, 22, 3)\nassert float(d['mocap_framerate']) == 30.0\nassert str(d['format']) == 'aha.motion'\nprint('numpy ok')\n",
        p(&out)
    );
    match std::process::Command::new("python3").args(["-c", &script]).output() {
        Ok(o) if String::from_utf8_lossy(&o.stderr).contains("No module named 'numpy'") => {
            eprintln!("skipping the numpy check: numpy is absent")
        }
        Ok(o) => assert!(String::from_utf8_lossy(&o.stdout).contains("numpy ok"), "{}", String::from_utf8_lossy(&o.stderr)),
        Err(_) => eprintln!("skipping the numpy check: no python3"),
    }
}

/// Joint speed across seams / within primitives and seam / interior jerk of a motion.npz rolled out by `aha motion`.
fn seam_ratios(path: &std::path::Path) -> (f64, f64) {
    let m = gs_core::motion::Motion::read(path, |_| None).unwrap();
    let joints = m.joints.as_ref().unwrap();
    let q = motion_latent::quality::quality(joints, m.joint_count(), m.fps, &[10, 11], &[0.05, 0.05], 0);
    (q.seam_speed / q.within_speed, q.seam_jerk / q.interior_jerk)
}

#[test]
fn rollouts_join_their_primitives_without_a_pop() {
    // Issue 17: every primitive of the default model stepped into its first frame farther than it moves inside
    // (1.8x in `walk`, seed 11), a pop every 8 frames. The seam blend (on by default) makes the shown motion
    // continuous at every seam; `--no-seam-blend` shows the raw decoding, which still pops.
    let dir = aha_testkit::scratch_dir("cli-seam-blend");
    for (label, seed) in [("walk", "11"), ("idle", "3"), ("run", "5")] {
        let (blended, raw) = (dir.join(format!("{label}.npz")), dir.join(format!("{label}-raw.npz")));
        for (out, extra) in [(&blended, None), (&raw, Some("--no-seam-blend"))] {
            let mut args = vec!["motion", "--label", label, "--seconds", "6", "--seed", seed, "--out", p(out)];
            args.extend(extra);
            let o = aha(&args);
            assert!(o.status.success(), "{}", text(&o));
        }
        let (speed, jerk) = seam_ratios(&blended);
        assert!(speed <= 1.2 && jerk <= 2.0, "{label}: seam/within speed {speed:.2}x, seam/interior jerk {jerk:.2}x");
        let (raw_speed, raw_jerk) = seam_ratios(&raw);
        assert!(raw_jerk > 3.0 * jerk, "{label}: raw seams {raw_speed:.2}x / {raw_jerk:.2}x against blended {speed:.2}x / {jerk:.2}x");
    }
}

#[test]
fn inspect_summarises_a_motion() {
    let dir = aha_testkit::scratch_dir("cli-inspect-motion");
    let out = dir.join("walk.npz");
    let o = aha(&["motion", "--label", "walk", "--seconds", "2", "--seed", "1", "--out", p(&out)]);
    assert!(o.status.success(), "{}", text(&o));
    let m = gs_core::motion::Motion::read(&out, |_| None).unwrap();
    let o = aha(&["inspect", p(&out), "--json"]);
    assert!(o.status.success(), "{}", text(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(v["kind"], "motion");
    let s = &v["summary"];
    assert_eq!(s["frames"].as_u64().unwrap() as usize, m.frame_count());
    assert_eq!(s["joints"].as_u64().unwrap(), 22);
    assert!(s["has_joints"].as_bool().unwrap());
    let path: f64 = m.trans.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
    assert!((s["path_length_xy"].as_f64().unwrap() - path).abs() < 1e-9);
    let o = aha(&["inspect", p(&out)]);
    assert!(o.status.success() && text(&o).contains("root path:"), "{}", text(&o));
    // A truncated motion.npz is an error naming the file.
    let bad = dir.join("bad.npz");
    let bytes = std::fs::read(&out).unwrap();
    std::fs::write(&bad, &bytes[..bytes.len() / 2]).unwrap();
    let o = aha(&["inspect", p(&bad)]);
    assert!(!o.status.success() && text(&o).contains("bad.npz"), "{}", text(&o));
}
