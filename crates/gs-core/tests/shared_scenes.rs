//! Real scene files from `../shared` decode correctly; skipped with a message when `../shared` is absent.

use aha_testkit::shared_or_skip;
use gs_core::artifact::Artifact;
use gs_core::cloud::sigmoid;
use gs_core::io::{SceneFormat, decode_scene, encode_scene};
use gs_core::sh::dc_to_colour;
use gs_core::{GaussianCloud, ReadOptions, WriteFormat, read_scene};

fn load(rel: &str) -> Option<gs_core::LoadedScene> {
    let path = aha_testkit::shared_file(rel)?;
    Some(read_scene(&path, &ReadOptions::default()).unwrap_or_else(|e| panic!("{e}")))
}

fn assert_finite(c: &GaussianCloud, name: &str) {
    assert!(c.check().is_ok(), "{name}");
    assert!(c.invalid_entries().is_empty(), "{name} has invalid entries");
    for q in &c.rotations {
        let n: f32 = q.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-5, "{name}: quaternion norm² {n}");
    }
}

#[test]
fn every_shared_scene_decodes_with_its_documented_count() {
    let table: &[(&str, SceneFormat, usize, u8)] = &[
        ("data/scenes/playcanvas_engine/biker.compressed.ply", SceneFormat::CompressedPly, 152_746, 0),
        ("data/scenes/playcanvas_engine/biker.spz", SceneFormat::Spz, 152_746, 0),
        ("data/scenes/playcanvas_engine/guitar.compressed.ply", SceneFormat::CompressedPly, 90_854, 0),
        ("data/scenes/marcelpadilla_splats/plant/plant.splat", SceneFormat::Splat, 113_648, 0),
        ("data/scenes/marcelpadilla_splats/academic_tarot_cards/academic_tarot_cards.splat", SceneFormat::Splat, 114_865, 0),
        ("data/scenes/marcelpadilla_splats/lucy/lucy_10k.splat", SceneFormat::Splat, 10_000, 0),
        ("data/scenes/gshairlod_donut/fused.ply", SceneFormat::InriaPly, 45_624, 0),
        ("data/scenes/loaders_gl/train-1000.ply", SceneFormat::InriaPly, 1_000, 3),
        ("data/scenes/test_only/bonsai-7k-mini.splat", SceneFormat::Splat, 272_956, 0),
        ("golden/render/tiny_case_sh3.ply", SceneFormat::InriaPly, 4, 3),
        ("golden/render/basic_case_sh3.ply", SceneFormat::InriaPly, 16, 3),
    ];
    for &(rel, format, count, degree) in table {
        let scene = aha_testkit::shared_or_skip!(load(rel), continue);
        assert_eq!(scene.format, format, "{rel}");
        assert_eq!(scene.cloud.len(), count, "{rel}");
        assert_eq!(scene.cloud.sh_degree, degree, "{rel}");
        assert_eq!(scene.dropped, 0);
        assert_finite(&scene.cloud, rel);
    }
}

#[test]
fn biker_spz_and_compressed_ply_hold_the_same_splats() {
    let (Some(ply), Some(spz)) =
        (load("data/scenes/playcanvas_engine/biker.compressed.ply"), load("data/scenes/playcanvas_engine/biker.spz"))
    else {
        return;
    };
    let (a, b) = (&ply.cloud, &spz.cloud);
    assert_eq!(a.len(), b.len());
    let (lo, hi) = a.bounds().unwrap();
    let extent = (0..3).map(|i| hi[i] - lo[i]).fold(0.0f32, f32::max);
    let (mut dp, mut dq, mut dc, mut da, mut ds) = (0.0f32, 1.0f32, 0.0f32, 0.0f32, 0.0f32);
    for i in 0..a.len() {
        for k in 0..3 {
            dp = dp.max((a.positions[i][k] - b.positions[i][k]).abs());
            dc = dc.max((dc_to_colour(a.sh[i * 3 + k]) - dc_to_colour(b.sh[i * 3 + k])).abs());
            // SPZ clamps log-scales at -10 (its u8 code starts there); compare the values it can represent.
            if a.log_scales[i][k] > -10.0 {
                ds = ds.max((a.log_scales[i][k] - b.log_scales[i][k]).abs());
            } else {
                assert!(b.log_scales[i][k] <= -10.0 + 0.5 / 16.0, "clamped SPZ scale {}", b.log_scales[i][k]);
            }
        }
        let dot: f32 = (0..4).map(|k| a.rotations[i][k] * b.rotations[i][k]).sum();
        dq = dq.min(dot.abs());
        da = da.max((sigmoid(a.opacity_logits[i]) - sigmoid(b.opacity_logits[i])).abs());
    }
    eprintln!(
        "biker spz vs compressed: position {dp:.2e} (extent {extent}), |dot| {dq:.6}, colour {dc:.4}, alpha {da:.4}, log-scale {ds:.4}"
    );
    assert!(dp <= 2e-4 * extent, "positions differ by {dp}");
    assert!(dq >= 0.9999, "quaternion |dot| {dq}");
    // SPZ colour steps are 1/(0.15·255) in DC units (C0/(0.15·255) ≈ 0.0074 in colour); 8-bit alpha in both files.
    let spz_colour_step = (gs_core::sh::C0 / (0.15 * 255.0)) as f32;
    assert!(dc <= spz_colour_step, "colours differ by {dc}");
    assert!(da <= 1.0 / 255.0 + 1e-6, "alphas differ by {da}");
    // SPZ log-scales are stored in steps of 1/16; the compressed PLY's 11/10-bit steps are much finer.
    assert!(ds <= 0.5 / 16.0 + 0.01, "log-scales differ by {ds}");
}

fn n_floats(c: &GaussianCloud) -> usize {
    c.len() * (3 + 3 + c.sh_coeffs() * 3 + 1 + 3 + 4)
}

#[test]
fn golden_sh3_plys_round_trip_bit_exactly_and_match_their_safetensors() {
    for case in ["tiny_case", "basic_case"] {
        let ply_path = shared_or_skip!(format!("golden/render/{case}_sh3.ply"), continue);
        let st_path = shared_or_skip!(format!("golden/render/{case}.safetensors"), continue);
        let original = std::fs::read(&ply_path).unwrap();
        let scene = decode_scene(&original, &ReadOptions::default()).unwrap();
        let mut written = Vec::new();
        encode_scene(&scene.cloud, WriteFormat::Ply, &mut written).unwrap();
        let again = decode_scene(&written, &ReadOptions::default()).unwrap();
        let bits = |c: &GaussianCloud| {
            let mut v: Vec<u32> = c.positions.iter().flatten().map(|x| x.to_bits()).collect();
            v.extend(c.rotations.iter().flatten().map(|x| x.to_bits()));
            v.extend(c.log_scales.iter().flatten().map(|x| x.to_bits()));
            v.extend(c.opacity_logits.iter().map(|x| x.to_bits()));
            v.extend(c.sh.iter().map(|x| x.to_bits()));
            v
        };
        assert_eq!(bits(&scene.cloud), bits(&again.cloud), "{case}: write/read changed bits");
        // The file's quaternions are not unit length and the cloud's are: every other byte is the original's.
        let body = original.len() - n_floats(&scene.cloud) * 4;
        assert_eq!(written.len(), original.len());
        assert_eq!(written[..body], original[..body], "{case}: header differs");
        let floats = |b: &[u8]| b[body..].chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect::<Vec<_>>();
        let (w, o) = (floats(&written), floats(&original));
        for (j, (x, y)) in w.iter().zip(&o).enumerate() {
            if j % 62 < 58 {
                assert_eq!(x, y, "{case}: value {j} changed");
            }
        }
        let mut rewritten = Vec::new();
        encode_scene(&again.cloud, WriteFormat::Ply, &mut rewritten).unwrap();
        assert_eq!(rewritten, written, "{case}: a second write differs");

        let st = Artifact::open(&st_path).unwrap();
        let c = &scene.cloud;
        let n = c.len();
        let means = st.read_f32("means").unwrap();
        let quats = st.read_f32("quats").unwrap();
        let scales = st.read_f32("scales").unwrap();
        let opac = st.read_f32("opacities").unwrap();
        let coeffs = st.read_f32("coeffs").unwrap();
        assert_eq!(means.len(), n * 3);
        for i in 0..n {
            let qn: f32 = (0..4).map(|k| quats[i * 4 + k].powi(2)).sum::<f32>().sqrt();
            for k in 0..3 {
                assert_eq!(means[i * 3 + k], c.positions[i][k], "{case} mean");
                // brush's test inputs hold the raw (pre-activation) parameters, as the PLY does.
                assert_eq!(scales[i * 3 + k], c.log_scales[i][k], "{case} log-scale {i} {k}");
            }
            for k in 0..4 {
                assert!((quats[i * 4 + k] / qn - c.rotations[i][k]).abs() <= 1e-6, "{case} quat");
            }
            assert_eq!(opac[i], c.opacity_logits[i], "{case} opacity logit {i}");
            assert_eq!(coeffs[i * 48..(i + 1) * 48], c.sh[i * 48..(i + 1) * 48], "{case} SH of {i}");
        }
    }
}

#[test]
fn converting_real_scenes_to_ply_and_splat_keeps_them() {
    let scene = aha_testkit::shared_or_skip!(load("data/scenes/loaders_gl/train-1000.ply"));
    let dir = aha_testkit::scratch_dir("convert-real");
    let ply = dir.join("train.ply");
    gs_core::write_scene(&ply, &scene.cloud).unwrap();
    let back = read_scene(&ply, &ReadOptions::default()).unwrap();
    assert_eq!(back.cloud, scene.cloud);
    let splat = dir.join("train.splat");
    gs_core::write_scene(&splat, &scene.cloud).unwrap();
    let s = read_scene(&splat, &ReadOptions::default()).unwrap();
    assert_eq!(s.format, SceneFormat::Splat);
    assert_eq!(s.cloud.len(), 1000);
    for i in 0..1000 {
        for k in 0..3 {
            assert_eq!(s.cloud.positions[i][k], scene.cloud.positions[i][k]);
            assert!((s.cloud.log_scales[i][k] - scene.cloud.log_scales[i][k]).abs() < 1e-5);
            let (c0, c1) = (dc_to_colour(scene.cloud.sh[i * 48 + k]).clamp(0.0, 1.0), dc_to_colour(s.cloud.sh[i * 3 + k]));
            assert!((c0 - c1).abs() <= 0.5 / 255.0 + 1e-5, "colour {c0} vs {c1}");
        }
        let dot: f32 = (0..4).map(|k| s.cloud.rotations[i][k] * scene.cloud.rotations[i][k]).sum();
        assert!(dot.abs() > 0.995, "quaternion dot {dot}");
    }
}

/// Re-packs the first `m` splats of the v4 biker as a gzip SPZ version 3 file (the legacy container), which must
/// decode to the same splats: this exercises the gzip generation with real data.
#[test]
fn legacy_gzip_spz_decodes_like_version_4() {
    use std::io::{Read, Write};
    let path = shared_or_skip!("data/scenes/playcanvas_engine/biker.spz");
    let b = std::fs::read(&path).unwrap();
    let u32_at = |o: usize| u32::from_le_bytes(b[o..o + 4].try_into().unwrap());
    let u64_at = |o: usize| u64::from_le_bytes(b[o..o + 8].try_into().unwrap());
    let (n, streams, toc) = (u32_at(8) as usize, b[15] as usize, u32_at(16) as usize);
    let mut off = toc + 16 * streams;
    let mut raw = Vec::new();
    for s in 0..streams {
        let (c, u) = (u64_at(toc + 16 * s) as usize, u64_at(toc + 16 * s + 8) as usize);
        let mut out = Vec::new();
        ruzstd::decoding::StreamingDecoder::new(&b[off..off + c]).unwrap().read_to_end(&mut out).unwrap();
        assert_eq!(out.len(), u);
        raw.push(out);
        off += c;
    }
    let m = 1000;
    let per = [9, 1, 3, 3, 4];
    let mut legacy = Vec::new();
    legacy.extend_from_slice(&b[0..4]);
    legacy.extend_from_slice(&3u32.to_le_bytes());
    legacy.extend_from_slice(&(m as u32).to_le_bytes());
    legacy.extend_from_slice(&[b[12], b[13], 0, 0]);
    for (s, p) in raw.iter().zip(per) {
        legacy.extend_from_slice(&s[..m * p]);
    }
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(&legacy).unwrap();
    let file = gz.finish().unwrap();
    let old = decode_scene(&file, &ReadOptions::default()).unwrap();
    let new = decode_scene(&b, &ReadOptions::default()).unwrap();
    assert_eq!((old.format, old.cloud.len(), n), (SceneFormat::Spz, m, new.cloud.len()));
    assert_eq!(old.cloud.positions[..], new.cloud.positions[..m]);
    assert_eq!(old.cloud.rotations[..], new.cloud.rotations[..m]);
    assert_eq!(old.cloud.sh[..], new.cloud.sh[..m * 3]);
    // The same header with version 4 inside gzip is refused.
    legacy[4] = 4;
    let mut gz = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::default());
    gz.write_all(&legacy).unwrap();
    assert!(decode_scene(&gz.finish().unwrap(), &ReadOptions::default()).is_err());
}
