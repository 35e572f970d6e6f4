//! `aha demo`: every stage on the embedded defaults — a textured Gaussian floor, the default avatar, a walk from
//! the default motion model, posing, and a follow-camera render — by running the same subcommands a user would.

use std::path::Path;

use anyhow::{Context, Result, bail};
use gs_core::GaussianCloud;
use gs_core::cloud::logit;

/// A `size × size` m floor of flat Gaussians on z = 0 (z up), centred on `centre`, with a two-tone checkerboard of
/// 0.5 m tiles and thin darker grid lines every metre, so a sliding foot is visible against the pattern.
pub fn floor_scene(size: f64, spacing: f64, centre: [f64; 2]) -> GaussianCloud {
    let n = (size / spacing).round().max(1.0) as usize;
    let mut cloud = GaussianCloud::with_capacity(n * n, 0);
    let sh0 = 0.282_094_8f64;
    let (s_xy, s_z) = ((spacing * 0.6).ln() as f32, (0.004f64).ln() as f32);
    for i in 0..n {
        for j in 0..n {
            let x = centre[0] - size / 2.0 + (i as f64 + 0.5) * spacing;
            let y = centre[1] - size / 2.0 + (j as f64 + 0.5) * spacing;
            let tile = ((x / 0.5).floor() as i64 + (y / 0.5).floor() as i64).rem_euclid(2) == 0;
            let line = (x - x.round()).abs() < spacing * 0.6 || (y - y.round()).abs() < spacing * 0.6;
            let rgb: [f64; 3] = if line {
                [0.18, 0.2, 0.24]
            } else if tile {
                [0.82, 0.8, 0.74]
            } else {
                [0.52, 0.56, 0.62]
            };
            let sh: Vec<f32> = rgb.iter().map(|c| ((c - 0.5) / sh0) as f32).collect();
            cloud.push([x as f32, y as f32, 0.0], [1.0, 0.0, 0.0, 0.0], [s_xy, s_xy, s_z], logit(0.98, 1e-6), &sh);
        }
    }
    cloud
}

fn words(list: &[&str]) -> Vec<String> {
    list.iter().map(|s| s.to_string()).collect()
}

pub fn run(out: &Path, size: String, seconds: f64, seed: u64, run: impl Fn(&[String]) -> Result<()>) -> Result<()> {
    if !(seconds.is_finite() && seconds > 0.0 && seconds <= 120.0) {
        bail!("--seconds must be between 0 and 120, not {seconds}");
    }
    std::fs::create_dir_all(out).with_context(|| format!("{}", out.display()))?;
    let p = |name: &str| out.join(name).display().to_string();
    eprintln!("aha demo: 1/5 motion: {seconds} s of walking from the default model");
    let secs = seconds.to_string();
    let seed = seed.to_string();
    run(&words(&["motion", "--label", "walk", "--seconds", &secs, "--seed", &seed, "--out", &p("motion.npz")]))?;
    // The floor is laid under the whole walk.
    let motion = gs_core::motion::Motion::read(&out.join("motion.npz"), |_| None)?;
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for t in &motion.trans {
        for k in 0..2 {
            lo[k] = lo[k].min(t[k]);
            hi[k] = hi[k].max(t[k]);
        }
    }
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let extent = ((hi[0] - lo[0]).max(hi[1] - lo[1]) + 14.0).clamp(14.0, 60.0);
    eprintln!("aha demo: 2/5 floor: a {extent:.0} x {extent:.0} m checkerboard of Gaussians");
    let floor = floor_scene(extent, 0.05, centre);
    gs_core::write_scene(&out.join("floor.ply"), &floor)?;
    eprintln!("aha demo: 3/5 avatar: the default avatar");
    run(&words(&["avatar", "--default", "--out", &p("avatar.bin")]))?;
    eprintln!("aha demo: 4/5 pose");
    run(&words(&["pose", "--avatar", &p("avatar.bin"), "--motion", &p("motion.npz"), "--out", &p("posed_gaussians.bin")]))?;
    eprintln!("aha demo: 5/5 render with a follow camera");
    let mut render = words(&[
        "render",
        "--scene",
        &p("floor.ply"),
        "--track",
        &p("posed_gaussians.bin"),
        "--camera",
        "follow",
        "--up",
        "z",
        "--follow-side",
        "35",
        "--size",
        &size,
        "--out",
        &out.display().to_string(),
        "--background",
        "0.85,0.9,0.97",
    ]);
    let ffmpeg = std::process::Command::new("ffmpeg").arg("-version").output().map(|o| o.status.success()).unwrap_or(false);
    if ffmpeg {
        render.extend(words(&["--video", &p("demo.mp4")]));
    } else {
        eprintln!("aha demo: ffmpeg is not installed, so only the PNG frames are written");
    }
    run(&render)?;
    eprintln!("aha demo: done; see {}", if ffmpeg { p("demo.mp4") } else { p("frames") });
    Ok(())
}

#[cfg(test)]
mod tests {
    #[test]
    fn floor_is_flat_textured_and_where_asked() {
        let f = super::floor_scene(2.0, 0.05, [1.0, -3.0]);
        assert_eq!(f.len(), 1600);
        assert!(f.positions.iter().all(|p| p[2] == 0.0 && (0.0..=2.0).contains(&p[0]) && (-4.0..=-2.0).contains(&p[1])));
        let colours: std::collections::BTreeSet<i32> = (0..f.len()).map(|i| (f.sh_of(i)[0] * 100.0) as i32).collect();
        assert_eq!(colours.len(), 3, "two tiles and the grid lines");
    }
}
