//! `aha render` from the shell: a real scene with a golden camera, tracks with a follow camera, frame ranges, EXR,
//! and the errors users hit.

use gs_core::artifact::ArtifactMeta;
use gs_core::track::{TRACK_FORMAT, TRACK_VERSION, TrackFrame, TrackWriter};
use std::path::Path;

mod common;
use common::{aha, p, text};

#[test]
fn the_cli_renders_a_real_scene_with_the_golden_camera() {
    let scene = aha_testkit::shared_or_skip!("data/scenes/playcanvas_engine/biker.compressed.ply");
    let npz = aha_testkit::shared_or_skip!("golden/render/biker_cam0.npz");
    let g = aha_testkit::read_npz(&npz);
    let vm = &g["viewmat"].data;
    let k = &g["K"].data;
    let (w, h) = (g["width"].data[0], g["height"].data[0]);
    let dir = aha_testkit::scratch_dir("cli-render-golden");
    let cams = dir.join("cams.json");
    let rows: Vec<Vec<f64>> = (0..4).map(|r| vm[r * 4..r * 4 + 4].to_vec()).collect();
    let json =
        serde_json::json!({"frames": [{"viewmat": rows, "K": [[k[0], 0, k[2]], [0, k[4], k[5]], [0, 0, 1]], "width": w, "height": h}]});
    std::fs::write(&cams, json.to_string()).unwrap();
    let out = dir.join("out");
    let bg = g["background"].data.iter().map(|v| v.to_string()).collect::<Vec<_>>().join(",");
    let o = aha(&["render", "--scene", p(&scene), "--camera", p(&cams), "--out", p(&out), "--background", &bg, "--exr"]);
    assert!(o.status.success(), "{}", text(&o));
    let png = image::open(out.join("frames/000000.png")).unwrap().to_rgb8();
    assert_eq!((png.width() as f64, png.height() as f64), (w, h));
    let rgb = &g["rgb"].data;
    let mse = png.as_raw().iter().zip(rgb).map(|(a, b)| (*a as f64 / 255.0 - b).powi(2)).sum::<f64>() / rgb.len() as f64;
    let psnr = 10.0 * (1.0 / mse).log10();
    eprintln!("aha render biker cam0 (8-bit PNG): PSNR {psnr:.1} dB");
    assert!(psnr >= 45.0, "PSNR {psnr}");
    // The EXR holds the unquantised frame and a depth channel.
    let exr = exr::prelude::read_all_flat_layers_from_file(out.join("frames/000000.exr")).unwrap();
    let names: Vec<String> = exr.layer_data[0].channel_data.list.iter().map(|c| c.name.to_string()).collect();
    assert_eq!(names, ["A", "B", "G", "R", "Z"]);
    assert!(out.join("cameras.json").is_file());
}

fn walking_track(path: &Path, frames: usize) {
    let g = 50;
    let sh: Vec<f32> = (0..g).flat_map(|i| [gs_core::sh::colour_to_dc(i as f32 / g as f32), 0.2, 0.8]).collect();
    let mut w = TrackWriter::create(path, ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION), &sh, 0, &vec![3.0; g], frames, 30.0).unwrap();
    for t in 0..frames {
        let x = t as f32 * 0.05;
        w.write_frame(&TrackFrame {
            means: (0..g).map(|i| [x + (i % 5) as f32 * 0.05, -((i / 5) as f32) * 0.17, 0.0]).collect(),
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; g],
            log_scales: vec![[(0.05f32).ln(); 3]; g],
        })
        .unwrap();
    }
    w.finish().unwrap();
}

#[test]
fn follow_camera_renders_a_track_and_frame_ranges_merge() {
    let dir = aha_testkit::scratch_dir("cli-render-follow");
    let track = dir.join("posed_gaussians.bin");
    walking_track(&track, 6);
    let out = dir.join("out");
    let base = ["render", "--track", p(&track), "--camera", "follow", "--out", p(&out), "--size", "48x32", "--follow-distance", "2"];
    let o = aha(&[&base[..], &["--frames", "0..3"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    let o = aha(&[&base[..], &["--frames", "3..6"]].concat());
    assert!(o.status.success(), "{}", text(&o));
    for t in 0..6 {
        let img = image::open(out.join(format!("frames/{t:06}.png"))).unwrap().to_rgb8();
        assert_eq!(img.dimensions(), (48, 32));
        let lit = img.pixels().filter(|px| px.0.iter().any(|&c| c > 20)).count();
        assert!(lit > 20, "frame {t}: the subject is in view ({lit} lit pixels)");
    }
    let cams: serde_json::Value = serde_json::from_slice(&std::fs::read(out.join("cameras.json")).unwrap()).unwrap();
    assert_eq!(cams["frames"].as_array().unwrap().len(), 6);
}

#[test]
fn render_errors_are_clear() {
    let dir = aha_testkit::scratch_dir("cli-render-errors");
    let track = dir.join("t.bin");
    walking_track(&track, 2);
    let out = dir.join("out");
    let missing = dir.join("missing.ply");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["render", "--camera", "orbit", "--out", p(&out)], "nothing to render"),
        (vec!["render", "--track", p(&track), "--camera", "nope.json", "--out", p(&out)], "nope.json"),
        (vec!["render", "--track", p(&track), "--camera", "orbit", "--out", p(&out), "--size", "0x10"], "each side"),
        (vec!["render", "--track", p(&track), "--camera", "orbit", "--out", p(&out), "--size", "99999x10"], "each side"),
        (vec!["render", "--track", p(&track), "--camera", "orbit", "--out", p(&out), "--frames", "5..2"], "empty range"),
        (vec!["render", "--track", p(&track), "--camera", "orbit", "--out", p(&out), "--orbit-frames", "3", "--frames", "7..9"], "past"),
        (vec!["render", "--track", p(&track), "--camera", "orbit", "--out", p(&out), "--up", "w"], "not one of"),
        (vec!["render", "--scene", p(&missing), "--camera", "orbit", "--out", p(&out)], "missing.ply"),
        (vec!["render", "--scene", p(&track), "--camera", "orbit", "--out", p(&out)], "artifact"),
    ];
    for (args, needle) in cases {
        let o = aha(&args);
        assert!(!o.status.success(), "{args:?} succeeded");
        assert!(text(&o).contains(needle), "{args:?}: {}", text(&o));
        assert!(!text(&o).contains("panicked"), "{}", text(&o));
    }
}

#[test]
fn video_is_written_with_or_without_ffmpeg() {
    let dir = aha_testkit::scratch_dir("cli-render-video");
    let track = dir.join("t.bin");
    walking_track(&track, 4);
    let render = |video: &std::path::Path| {
        aha(&["render", "--track", p(&track), "--camera", "orbit", "--out", p(&dir.join("o")), "--size", "32x32", "--video", p(video)])
    };
    // An animated PNG needs nothing installed: one frame per rendered frame.
    let apng = dir.join("v.png");
    let o = render(&apng);
    assert!(o.status.success(), "{}", text(&o));
    let frames = std::fs::read_dir(dir.join("o/frames")).unwrap().count() as u32;
    let reader = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&apng).unwrap())).read_info().unwrap();
    assert_eq!(reader.info().animation_control.map(|a| a.num_frames), Some(frames));
    // An MP4 with ffmpeg; without it the animated PNG beside it, and the message says so.
    let mp4 = dir.join("v.mp4");
    let o = render(&mp4);
    assert!(o.status.success(), "{}", text(&o));
    if splat_render::output::find_ffmpeg().is_some() {
        assert!(std::fs::metadata(&mp4).unwrap().len() > 100);
    } else {
        assert!(text(&o).contains("ffmpeg is not installed") && dir.join("v.apng").is_file(), "{}", text(&o));
        assert!(!mp4.exists());
    }
}
