//! Navmap benchmark: `cargo bench -p navmap --bench navmap`.
//!
//! A seeded procedural field of 1,000,000 Gaussians over 20 x 20 m (half tile the floor, half 60 boxes and pillars;
//! `gs_core::procedural::field`) at the default 5 cm cells (a 420 x 420 grid with the margin): the whole build
//! (filters, alignment, footprints, distance transform, d(u)), an A* route corner to corner, and 10,000 egocentric
//! 16 x 16 grids. Prints best and median of the runs. Set `AHA_NAVMAP_PROFILE=1` for per-stage timings.

use std::time::Instant;

use navmap::ego::EgoSpec;
use navmap::{NavParams, RouteOptions, UpChoice};

fn stats(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

fn main() {
    let cloud = gs_core::procedural::field(1_000_000, 20.0, 7);
    let threads = rayon::current_num_threads();
    println!("navmap benchmark: {} Gaussians over 20 x 20 m, {threads} rayon threads", cloud.len());
    println!("{:<44} {:>10} {:>10}", "case", "best ms", "median ms");
    let runs = 7;
    for (name, up) in [("build, up auto", UpChoice::Auto), ("build, --up z", UpChoice::Axis(glam::DVec3::Z))] {
        let params = NavParams { up, ..NavParams::default() };
        let mut t = Vec::new();
        for _ in 0..runs {
            let t0 = Instant::now();
            let map = navmap::build(&cloud, &params).expect("build");
            t.push(t0.elapsed().as_secs_f64() * 1e3);
            std::hint::black_box(&map);
        }
        let (best, med) = stats(t);
        println!("{name:<44} {best:>10.1} {med:>10.1}");
    }
    let map = navmap::build(&cloud, &NavParams::default()).expect("build");
    let (lo, hi) = map.spec.bounds();
    let from = map.nearest_walkable(lo[0], lo[1]).expect("walkable cell");
    let to = map.nearest_walkable(hi[0], hi[1]).expect("walkable cell");
    let mut t = Vec::new();
    let mut route = None;
    for _ in 0..runs * 3 {
        let t0 = Instant::now();
        route = Some(map.route(from, to, &RouteOptions::default()).expect("route"));
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    let route = route.expect("route");
    let (best, med) = stats(t);
    let label =
        format!("A* {}x{} corner to corner ({:.1} m, {} cells)", map.spec.width, map.spec.height, route.length_m, route.cells.len());
    println!("{label:<44} {best:>10.2} {med:>10.2}");
    let spec = EgoSpec::default();
    let mut queries = Vec::with_capacity(10_000);
    let mut state = 1u64;
    for _ in 0..10_000 {
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let u = (state >> 11) as f64 / (1u64 << 53) as f64;
        state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
        let v = (state >> 11) as f64 / (1u64 << 53) as f64;
        queries.push([lo[0] + u * (hi[0] - lo[0]), lo[1] + v * (hi[1] - lo[1]), u * 40.0]);
    }
    let mut out = vec![0u8; queries.len() * spec.n * spec.n];
    let mut t = Vec::new();
    for _ in 0..runs * 3 {
        let t0 = Instant::now();
        map.egocentric_batch(&queries, &spec, &mut out);
        t.push(t0.elapsed().as_secs_f64() * 1e3);
    }
    std::hint::black_box(&out);
    let (best, med) = stats(t);
    println!("{:<44} {best:>10.2} {med:>10.2}", "10,000 egocentric 16x16 grids");
}
