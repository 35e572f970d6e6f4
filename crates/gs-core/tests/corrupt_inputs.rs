//! Damaged and hostile inputs give errors that name the problem (and, through `read_scene`, the file); none panics.

use gs_core::io::{FormatError, decode_scene, encode_scene};
use gs_core::{GaussianCloud, ReadOptions, WriteFormat, read_scene};

fn synthetic(n: usize, degree: u8) -> GaussianCloud {
    let mut c = GaussianCloud::with_capacity(n, degree);
    let k3 = gs_core::sh::coeff_count(degree) * 3;
    for i in 0..n {
        let f = i as f32;
        let sh: Vec<f32> = (0..k3).map(|k| ((k as f32 + f) * 0.37).sin()).collect();
        c.push([f.sin(), f.cos(), f * 0.01], [1.0, 0.0, 0.0, 0.0], [-3.0, -2.5, -2.0], 0.5, &sh);
    }
    c
}

fn encoded(c: &GaussianCloud, f: WriteFormat) -> Vec<u8> {
    let mut v = Vec::new();
    encode_scene(c, f, &mut v).unwrap();
    v
}

fn ascii_ply(c: &GaussianCloud) -> Vec<u8> {
    let mut s = format!(
        "ply\nformat ascii 1.0\nelement vertex {}\nproperty float x\nproperty float y\nproperty float z\nproperty float f_dc_0\nproperty float f_dc_1\nproperty float f_dc_2\nproperty float opacity\nproperty float scale_0\nproperty float scale_1\nproperty float scale_2\nproperty float rot_0\nproperty float rot_1\nproperty float rot_2\nproperty float rot_3\nend_header\n",
        c.len()
    );
    for i in 0..c.len() {
        let p = c.positions[i];
        let sh = c.sh_of(i);
        let sc = c.log_scales[i];
        let q = c.rotations[i];
        s += &format!(
            "{} {} {} {} {} {} {} {} {} {} {} {} {} {}\n",
            p[0], p[1], p[2], sh[0], sh[1], sh[2], c.opacity_logits[i], sc[0], sc[1], sc[2], q[0], q[1], q[2], q[3]
        );
    }
    s.into_bytes()
}

/// Samples of every format: synthetic ones always, real ones from `../shared` when present.
fn samples() -> Vec<(String, Vec<u8>)> {
    let c = synthetic(300, 3);
    let mut v = vec![
        ("binary PLY".to_string(), encoded(&c, WriteFormat::Ply)),
        ("ASCII PLY".to_string(), ascii_ply(&synthetic(40, 0))),
        (".splat".to_string(), encoded(&c, WriteFormat::Splat)),
    ];
    for rel in ["data/scenes/playcanvas_engine/guitar.compressed.ply", "data/scenes/playcanvas_engine/biker.spz"] {
        if let Some(p) = aha_testkit::shared_file(rel) {
            v.push((rel.to_string(), std::fs::read(p).unwrap()));
        }
    }
    v
}

fn decode(bytes: &[u8]) -> Result<gs_core::LoadedScene, FormatError> {
    decode_scene(bytes, &ReadOptions::default())
}

#[test]
fn intact_samples_decode() {
    for (name, bytes) in samples() {
        assert!(decode(&bytes).is_ok(), "{name}: {:?}", decode(&bytes).err());
    }
}

#[test]
fn truncation_at_many_offsets_is_an_error() {
    for (name, bytes) in samples() {
        let n = bytes.len();
        let mut cuts: Vec<usize> = (0..64).map(|k| k * n / 64).collect();
        cuts.extend([1, 2, 3, 4, 7, 8, 15, 16, 31, 33, n - 1, n - 5]);
        if let Some(h) = bytes.windows(11).position(|w| w == b"end_header\n") {
            cuts.extend(h.saturating_sub(3)..h + 14);
        }
        for cut in cuts {
            let r = decode(&bytes[..cut]);
            // A .splat cut at a record boundary is a valid, shorter file; everything else must fail.
            if name == ".splat" && cut % 32 == 0 && cut > 0 {
                assert_eq!(r.map(|s| s.cloud.len()).unwrap_or(0), cut / 32);
                continue;
            }
            // ASCII cannot tell a shortened last number from a shorter one: only a cut inside the last line may pass.
            if name == "ASCII PLY" && r.is_ok() {
                let last_line = bytes[..n - 1].iter().rposition(|&b| b == b'\n').unwrap_or(0);
                assert!(cut > last_line + 1, "ASCII PLY cut at {cut}/{n} decoded");
                continue;
            }
            let e = match r {
                Err(e) => e.to_string(),
                Ok(s) => panic!("{name} cut at {cut}/{n} decoded to {} Gaussians", s.cloud.len()),
            };
            assert!(!e.is_empty());
        }
    }
}

#[test]
fn counts_multiplied_by_a_thousand_are_refused_before_allocating() {
    for (name, bytes) in samples() {
        let forged = if let Some(at) = find(&bytes, b"element vertex ") {
            let end = at + 15 + bytes[at + 15..].iter().position(|&b| b == b'\n').unwrap();
            let count: u64 = std::str::from_utf8(&bytes[at + 15..end]).unwrap().parse().unwrap();
            let mut f = bytes[..at + 15].to_vec();
            f.extend_from_slice((count * 1000).to_string().as_bytes());
            f.extend_from_slice(&bytes[end..]);
            f
        } else if bytes.starts_with(b"NGSP") {
            let mut f = bytes.clone();
            let n = u32::from_le_bytes([f[8], f[9], f[10], f[11]]) as u64 * 1000;
            f[8..12].copy_from_slice(&(n.min(u32::MAX as u64) as u32).to_le_bytes());
            f
        } else {
            continue;
        };
        let e = decode(&forged).err().unwrap_or_else(|| panic!("{name}: forged count accepted"));
        let msg = e.to_string();
        assert!(msg.contains("claims") || msg.contains("expected") || msg.contains("streams"), "{name}: {msg}");
    }
    // A ridiculous count in a tiny file.
    let tiny = b"ply\nformat binary_little_endian 1.0\nelement vertex 18446744073709551615\nproperty float x\nend_header\n";
    assert!(matches!(decode(tiny), Err(FormatError::CountTooLarge { .. }) | Err(FormatError::Invalid(_))));
}

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

#[test]
fn wrong_property_types_and_lists_are_errors() {
    let ply = encoded(&synthetic(50, 1), WriteFormat::Ply);
    let text_end = find(&ply, b"end_header\n").unwrap() + 11;
    let header = std::str::from_utf8(&ply[..text_end]).unwrap();
    let body = &ply[text_end..];
    let variants = [
        header.replacen("property float x", "property double x", 1),
        header.replacen("property float opacity", "property list uchar float opacity", 1),
        header.replacen("property float x", "property quaternion x", 1),
        header.replacen("property float rot_3\n", "", 1),
        header.replacen("property float f_rest_3\n", "", 1),
        header.replacen("binary_little_endian", "binary_middle_endian", 1),
        header.replacen("element vertex", "element vertex -", 1),
        header.replacen("end_header", "end_headr", 1),
    ];
    for v in variants {
        let mut bytes = v.clone().into_bytes();
        bytes.extend_from_slice(body);
        let e = decode(&bytes).err().unwrap_or_else(|| panic!("accepted:\n{v}"));
        assert!(!e.to_string().is_empty());
    }
    // Types other than float are accepted when the record size is right (a uchar+padding layout is legal PLY).
    let uchar = header.replacen("property float nx", "property uchar nx\nproperty uchar pad0\nproperty uchar pad1\nproperty uchar pad2", 1);
    let mut bytes = uchar.into_bytes();
    bytes.extend_from_slice(body);
    assert_eq!(decode(&bytes).unwrap().cloud.len(), 50);
}

#[test]
fn nans_are_reported_with_where_or_dropped_on_request() {
    let mut c = synthetic(20, 0);
    c.positions[3][1] = f32::NAN;
    c.log_scales[7][0] = f32::INFINITY;
    c.rotations[9] = [0.0; 4];
    for f in [WriteFormat::Ply, WriteFormat::Splat] {
        let bytes = encoded(&c, f);
        let e = decode(&bytes).unwrap_err().to_string();
        assert!(e.contains("3 Gaussians") && e.contains("#3 position") && e.contains("#7 scale"), "{f:?}: {e}");
        let ok = decode_scene(&bytes, &ReadOptions { drop_invalid: true }).unwrap();
        assert_eq!((ok.cloud.len(), ok.dropped), (17, 3));
    }
}

#[test]
fn empty_and_random_inputs_are_errors_that_name_the_file() {
    let dir = aha_testkit::scratch_dir("corrupt");
    let empty = dir.join("empty.ply");
    std::fs::write(&empty, b"").unwrap();
    let e = read_scene(&empty, &ReadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("empty.ply") && e.contains("empty"), "{e}");
    assert!(read_scene(&dir.join("missing.ply"), &ReadOptions::default()).unwrap_err().to_string().contains("missing.ply"));

    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    for len in [1usize, 5, 31, 32, 64, 100, 1000, 4096, 32 * 500] {
        for _ in 0..8 {
            let bytes: Vec<u8> = (0..len)
                .map(|_| {
                    seed ^= seed << 13;
                    seed ^= seed >> 7;
                    seed ^= seed << 17;
                    (seed >> 24) as u8
                })
                .collect();
            let _ = decode(&bytes);
            for prefix in [&b"ply\n"[..], b"NGSP\x04\0\0\0", b"\x1f\x8b"] {
                let mut p = prefix.to_vec();
                p.extend_from_slice(&bytes);
                let _ = decode(&p);
            }
        }
    }
    let random = dir.join("noise.bin");
    std::fs::write(&random, [7u8; 33]).unwrap();
    let e = read_scene(&random, &ReadOptions::default()).unwrap_err().to_string();
    assert!(e.contains("noise.bin") && e.contains("unrecognised"), "{e}");
}

#[test]
fn spz_versions_and_bad_streams_are_refused() {
    let p = aha_testkit::shared_or_skip!("data/scenes/playcanvas_engine/biker.spz");
    let good = std::fs::read(p).unwrap();
    let mut newer = good.clone();
    newer[4] = 5;
    assert!(decode(&newer).unwrap_err().to_string().contains("newer"));
    let mut streams = good.clone();
    streams[15] = 4;
    assert!(decode(&streams).is_err());
    let mut garbage = good.clone();
    for b in &mut garbage[120..400] {
        *b = 0xAB;
    }
    assert!(decode(&garbage).is_err());
}
