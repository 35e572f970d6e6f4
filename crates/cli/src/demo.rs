//! `aha demo`: every stage on the embedded defaults — a textured Gaussian floor, the default avatar, a walk from
//! the default motion model, posing, and a follow-camera render — by running the same subcommands a user would.

use std::path::Path;

use anyhow::{Context, Result, bail};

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
    let (lo, hi) = motion.root_bounds_xy().context("the demo motion has no frames")?;
    let centre = [(lo[0] + hi[0]) / 2.0, (lo[1] + hi[1]) / 2.0];
    let extent = ((hi[0] - lo[0]).max(hi[1] - lo[1]) + 14.0).clamp(14.0, 60.0);
    eprintln!("aha demo: 2/5 floor: a {extent:.0} x {extent:.0} m checkerboard of Gaussians");
    let floor = gs_core::procedural::checker_floor(extent, 0.05, centre);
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
    let video = if splat_render::output::find_ffmpeg().is_some() { "demo.mp4" } else { "demo.apng" };
    render.extend(words(&["--video", &p(video)]));
    run(&render)?;
    eprintln!("aha demo: done; see {}", p(video));
    Ok(())
}
