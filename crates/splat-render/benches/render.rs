//! Render benchmark: `cargo bench -p splat-render --bench render`.
//!
//! (a) a seeded synthetic 1,000,000-Gaussian room (10 x 10 x 3 m box: 85% of the Gaussians on the floor, walls and
//!     ceiling, 15% inside; log-normal scales with a median of 2 cm; opacities uniform in [0.05, 1]; SH degree 3)
//!     seen from inside at 1920x1080, also with the room prepared once (`splat_render::Prepared`, as `aha render`
//!     renders a path's static scene); (b) the biker at 1280x720 and (c) at 640x360 (from `../shared`, if present).
//! Prints ms per frame (best and median of the runs), Gaussians/s, blends/s, work counters and peak memory.

use glam::DVec3;
use gs_core::{GaussianCloud, ReadOptions, read_scene};
use splat_render::{Camera, GaussianView, Intrinsics, Prepared, RenderOptions, RenderStats, Renderer};
use std::time::Instant;

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.next().max(1e-300), self.next());
        (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos()
    }
}

fn synthetic_room(n: usize) -> GaussianCloud {
    let mut rng = Rng(0x5eed_1234_abcd_ef01);
    let mut c = GaussianCloud::with_capacity(n, 3);
    let size = [10.0, 10.0, 3.0];
    let mut sh = [0.0f32; 48];
    for _ in 0..n {
        let mut p = [rng.next() * size[0], rng.next() * size[1], rng.next() * size[2]];
        if rng.next() < 0.85 {
            // Snap to one of the six faces, weighted by area.
            let areas = [30.0, 30.0, 30.0, 30.0, 100.0, 100.0];
            let mut pick = rng.next() * areas.iter().sum::<f64>();
            let mut face = 0;
            while pick > areas[face] {
                pick -= areas[face];
                face += 1;
            }
            let axis = [0, 0, 1, 1, 2, 2][face];
            p[axis] = if face % 2 == 0 { 0.0 } else { size[axis] } + rng.normal() * 0.01;
        }
        let q = [rng.normal(), rng.normal(), rng.normal(), rng.normal()];
        let qn = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        let log_s = [0, 1, 2].map(|_| (0.02f64.ln() + 0.6 * rng.normal()) as f32);
        let opacity = 0.05 + 0.95 * rng.next();
        for (k, v) in sh.iter_mut().enumerate() {
            *v = if k < 3 { (rng.next() * 3.0 - 1.5) as f32 } else { (rng.normal() * 0.1) as f32 };
        }
        c.push(p.map(|v| v as f32), q.map(|v| (v / qn) as f32), log_s, gs_core::cloud::logit(opacity as f32, 1e-6), &sh);
    }
    c
}

fn peak_rss_mb() -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| s.lines().find(|l| l.starts_with("VmHWM")).and_then(|l| l.split_whitespace().nth(1)?.parse::<f64>().ok()))
        .map_or(f64::NAN, |kb| kb / 1024.0)
}

/// Floating-point operations per blended pair (σ: 7, exp ≈ 10, α clamp/threshold: 2, T update: 2, colour + depth
/// accumulation: 8, weight: 1) and per evaluated-but-skipped pair (σ and the exponential: about 17).
const FLOPS_PER_BLEND: f64 = 30.0;
const FLOPS_PER_EVAL: f64 = 17.0;

/// Render `cloud` from `cam` `runs` times; `prepared`: with its camera-independent projection data computed once
/// beforehand, as a camera path's static scene is rendered.
fn bench(name: &str, cloud: &GaussianCloud, cam: &Camera, runs: usize, prepared: bool) {
    let mut r = Renderer::new();
    let opts = RenderOptions::default();
    let data = prepared.then(|| Prepared::of(&GaussianView::from(cloud)));
    let src = [match &data {
        Some(d) => GaussianView::from(cloud).with_prepared(d),
        None => GaussianView::from(cloud),
    }];
    let mut times = Vec::new();
    let mut stats = RenderStats::default();
    let (mut frame, _) = r.render(cam, &src, &opts).expect("render");
    for _ in 0..runs {
        let t = Instant::now();
        let s = r.render_into(cam, &src, &opts, &mut frame).expect("render");
        times.push(t.elapsed().as_secs_f64());
        stats = s;
    }
    times.sort_by(f64::total_cmp);
    let best = times[0];
    let median = times[times.len() / 2];
    let gflop = (stats.blended as f64 * FLOPS_PER_BLEND + (stats.evaluated - stats.blended) as f64 * FLOPS_PER_EVAL) / 1e9;
    println!(
        "| {name:<28} | {:>9} | {:>7.1} | {:>7.1} | {:>9.2} | {:>10} | {:>12} | {:>12} | {:>9.2} | {:>6.2} | {:>6.0} |",
        cloud.len(),
        best * 1e3,
        median * 1e3,
        cloud.len() as f64 / best / 1e6,
        stats.tile_entries,
        stats.evaluated,
        stats.blended,
        stats.blended as f64 / best / 1e9,
        gflop / best,
        peak_rss_mb()
    );
}

fn main() {
    println!(
        "splat-render, {} rayon threads, {:?} blend kernel; times per frame\n",
        rayon::current_num_threads(),
        splat_render::raster::kernel()
    );
    println!("blend kernel alone: {:.2} ns per (Gaussian, 8-pixel group)\n", splat_render::raster::kernel_ns_per_entry(4096, 2000));
    println!(
        "| {:<28} | {:>9} | {:>7} | {:>7} | {:>9} | {:>10} | {:>12} | {:>12} | {:>9} | {:>6} | {:>6} |",
        "case", "gaussians", "best ms", "med ms", "MGauss/s", "tile pairs", "evaluated", "blended", "Gblend/s", "GFLOP/s", "RSS MB"
    );
    println!(
        "|{:-<30}|{:-<11}|{:-<9}|{:-<9}|{:-<11}|{:-<12}|{:-<14}|{:-<14}|{:-<11}|{:-<8}|{:-<8}|",
        "", "", "", "", "", "", "", "", "", "", ""
    );
    // `cargo bench -p splat-render --bench render -- c` runs only the cases whose label contains "(c)".
    let only: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).map(|a| format!("({a})")).collect();
    let wanted = |label: &str| only.is_empty() || only.iter().any(|o| label.contains(o.as_str()));
    let room = if wanted("(a)") { synthetic_room(1_000_000) } else { GaussianCloud::default() };
    let k = Intrinsics::from_fov_y(1920, 1080, 60.0);
    let cam = Camera::look_at(DVec3::new(5.0, 2.0, 1.6), DVec3::new(5.0, 10.0, 1.2), DVec3::Z, k).expect("camera");
    if wanted("(a)") {
        bench("(a) room 1M SH3 1920x1080", &room, &cam, 5, false);
        bench("(a) room, prepared (a path)", &room, &cam, 5, true);
    }
    drop(room);
    let path = aha_testkit::shared_or_skip!("data/scenes/playcanvas_engine/biker.compressed.ply");
    let biker = read_scene(&path, &ReadOptions::default()).expect("biker").cloud;
    // The biker golden's first camera, at the benchmark resolutions.
    for (label, w, h) in [("(b) biker 1280x720", 1280, 720), ("(c) biker 640x360", 640, 360)] {
        if !wanted(label) {
            continue;
        }
        let k = Intrinsics::from_fov_y(w, h, 60.0);
        let cam =
            Camera::look_at(DVec3::new(0.0, -1.9, -4.7), DVec3::new(-0.06, -1.6, 0.05), DVec3::new(0.0, -1.0, 0.0), k).expect("camera");
        bench(label, &biker, &cam, 15, false);
    }
}
