//! The `aha` binary from the shell: inspect, convert, help and error messages.

use gs_core::artifact::ArtifactMeta;
use gs_core::track::{TRACK_FORMAT, TRACK_VERSION, TrackFrame, TrackWriter};

mod common;
use common::{aha, p, text};

#[test]
fn help_reads_like_a_manual() {
    let top = aha(&["--help"]);
    assert!(top.status.success());
    assert!(text(&top).contains("inspect") && text(&top).contains("convert"));
    let conv = text(&aha(&["convert", "--help"]));
    for flag in ["--drop-invalid", "--frame", "--sh-degree", ".splat", "temporary file"] {
        assert!(conv.contains(flag), "convert --help lacks {flag}:\n{conv}");
    }
    let insp = text(&aha(&["inspect", "--help"]));
    assert!(insp.contains("--json") && insp.contains("2-98%"), "{insp}");
}

#[test]
fn inspect_and_convert_a_real_scene() {
    let scene = aha_testkit::shared_or_skip!("data/scenes/gshairlod_donut/fused.ply");
    let o = aha(&["inspect", p(&scene)]);
    assert!(o.status.success(), "{}", text(&o));
    let t = text(&o);
    assert!(t.contains("INRIA 3DGS PLY") && t.contains("45624") && t.contains("2-98% bounds"), "{t}");
    let j = aha(&["inspect", "--json", p(&scene)]);
    let v: serde_json::Value = serde_json::from_slice(&j.stdout).expect("JSON output");
    assert_eq!(v["summary"]["count"], 45624);

    let dir = aha_testkit::scratch_dir("cli-convert");
    for ext in ["ply", "splat"] {
        let out = dir.join(format!("donut.{ext}"));
        let o = aha(&["convert", p(&scene), p(&out)]);
        assert!(o.status.success(), "{}", text(&o));
        let t = text(&aha(&["inspect", p(&out)]));
        assert!(t.contains("45624"), "{t}");
    }
}

#[test]
fn tracks_are_inspected_and_frames_exported() {
    let dir = aha_testkit::scratch_dir("cli-track");
    let track = dir.join("posed_gaussians.bin");
    let g = 10;
    let mut w =
        TrackWriter::create(&track, ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION), &vec![0.1; g * 3], 0, &vec![2.0; g], 3, 30.0).unwrap();
    for t in 0..3 {
        w.write_frame(&TrackFrame {
            means: (0..g).map(|i| [i as f32, t as f32, 0.0]).collect(),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; g],
            log_scales: vec![[-3.0; 3]; g],
        })
        .unwrap();
    }
    w.finish().unwrap();
    let t = text(&aha(&["inspect", p(&track)]));
    assert!(t.contains("aha.gaussian_track") && t.contains("frame_count:") && t.contains("means"), "{t}");
    let out = dir.join("frame2.ply");
    let o = aha(&["convert", p(&track), p(&out), "--frame", "2"]);
    assert!(o.status.success(), "{}", text(&o));
    let scene = gs_core::read_scene(&out, &Default::default()).unwrap();
    assert_eq!(scene.cloud.positions[4], [4.0, 2.0, 0.0]);
    let bad = aha(&["convert", p(&track), p(&dir.join("x.ply")), "--frame", "3"]);
    assert!(!bad.status.success() && text(&bad).contains("frame 3"), "{}", text(&bad));
    let no_frame = aha(&["convert", p(&track), p(&dir.join("x.ply"))]);
    assert!(!no_frame.status.success() && text(&no_frame).contains("--frame"));
}

#[test]
fn bad_inputs_give_clear_errors_and_no_output() {
    let dir = aha_testkit::scratch_dir("cli-errors");
    let missing = dir.join("nope.ply");
    let o = aha(&["inspect", p(&missing)]);
    assert_eq!(o.status.code(), Some(1));
    assert!(text(&o).contains("nope.ply"), "{}", text(&o));

    let garbage = dir.join("garbage.ply");
    let props: String =
        ["x", "y", "z", "f_dc_0", "f_dc_1", "f_dc_2", "opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
            .iter()
            .map(|n| format!("property float {n}\n"))
            .collect();
    let header = format!("ply\nformat binary_little_endian 1.0\nelement vertex 1000000\n{props}end_header\n");
    std::fs::write(&garbage, [header.as_bytes(), &[0u8; 56 * 3]].concat()).unwrap();
    let out = dir.join("out.ply");
    let o = aha(&["convert", p(&garbage), p(&out)]);
    assert!(!o.status.success());
    let t = text(&o);
    assert!(t.contains("garbage.ply") && t.contains("claims"), "{t}");
    assert!(!out.exists());
    assert_eq!(std::fs::read_dir(&dir).unwrap().count(), 1, "no partial files");

    let good = dir.join("good.ply");
    let mut c = gs_core::GaussianCloud::with_capacity(1, 0);
    c.push([0.0; 3], [1.0, 0.0, 0.0, 0.0], [0.0; 3], 0.0, &[0.0; 3]);
    gs_core::write_scene(&good, &c).unwrap();
    let o = aha(&["convert", p(&good), p(&dir.join("out.xyz"))]);
    assert!(!o.status.success() && text(&o).contains(".ply or .splat"), "{}", text(&o));
}
