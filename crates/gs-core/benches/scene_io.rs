//! Scene I/O benchmark: `cargo bench -p gs-core --bench scene_io`.
//!
//! Writes and loads a seeded 1,000,000-splat SH-degree-3 INRIA PLY (about 250 MB) and loads each real scene file of
//! `../shared/data/scenes` (when present), printing the best of several runs as a table.

use gs_core::{GaussianCloud, ReadOptions, read_scene, write_scene};
use std::path::Path;
use std::time::Instant;

fn synthetic(n: usize) -> GaussianCloud {
    let mut seed = 0x2545_f491_4f6c_dd1du64;
    let mut rnd = move || {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        (seed >> 40) as f32 / (1u64 << 24) as f32
    };
    let mut c = GaussianCloud::with_capacity(n, 3);
    let mut sh = [0.0f32; 48];
    for _ in 0..n {
        for v in &mut sh {
            *v = rnd() - 0.5;
        }
        let q = [rnd() + 0.1, rnd() - 0.5, rnd() - 0.5, rnd() - 0.5];
        c.push([rnd() * 10.0, rnd() * 10.0, rnd() * 3.0], q, [rnd() * -6.0, rnd() * -6.0, rnd() * -6.0], rnd() * 8.0 - 4.0, &sh);
    }
    c.normalise_rotations();
    c
}

fn best_of<T>(runs: usize, mut f: impl FnMut() -> T) -> (f64, T) {
    let mut best = f64::INFINITY;
    let mut out = None;
    for _ in 0..runs {
        let t = Instant::now();
        let r = f();
        best = best.min(t.elapsed().as_secs_f64());
        out = Some(r);
    }
    (best, out.expect("at least one run"))
}

fn row(name: &str, op: &str, splats: usize, bytes: u64, secs: f64) {
    println!(
        "| {name:<44} | {op:<5} | {splats:>9} | {:>8.1} | {:>9.1} | {:>12.2} | {:>8.0} |",
        bytes as f64 / 1e6,
        secs * 1e3,
        splats as f64 / secs / 1e6,
        bytes as f64 / secs / 1e6
    );
}

fn main() {
    let threads = rayon::current_num_threads();
    println!("scene I/O, best of 3 runs, {threads} rayon threads\n");
    println!("| {:<44} | {:<5} | {:>9} | {:>8} | {:>9} | {:>12} | {:>8} |", "file", "op", "splats", "MB", "ms", "Msplats/s", "MB/s");
    println!("|{:-<46}|{:-<7}|{:-<11}|{:-<10}|{:-<11}|{:-<14}|{:-<10}|", "", "", "", "", "", "", "");
    let dir = std::env::temp_dir().join(format!("aha-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let path = dir.join("synthetic_1m_sh3.ply");
    let cloud = synthetic(1_000_000);
    let (w, _) = best_of(3, || write_scene(&path, &cloud).expect("write"));
    let size = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
    row("synthetic 1M SH3 INRIA PLY", "write", cloud.len(), size, w);
    let (r, loaded) = best_of(3, || read_scene(&path, &ReadOptions::default()).expect("read"));
    assert_eq!(loaded.cloud, cloud);
    row("synthetic 1M SH3 INRIA PLY", "read", cloud.len(), size, r);
    let _ = std::fs::remove_dir_all(&dir);

    let Some(shared) = aha_testkit::shared_dir() else {
        println!("\n(../shared is absent: real files skipped)");
        return;
    };
    let scenes = shared.join("data/scenes");
    let files = [
        "playcanvas_engine/biker.compressed.ply",
        "playcanvas_engine/biker.spz",
        "playcanvas_engine/guitar.compressed.ply",
        "marcelpadilla_splats/plant/plant.splat",
        "marcelpadilla_splats/academic_tarot_cards/academic_tarot_cards.splat",
        "marcelpadilla_splats/lucy/lucy_10k.splat",
        "gshairlod_donut/fused.ply",
        "loaders_gl/train-1000.ply",
        "test_only/bonsai-7k-mini.splat",
    ];
    for f in files {
        let p = scenes.join(f);
        if !Path::new(&p).exists() {
            continue;
        }
        let size = std::fs::metadata(&p).map(|m| m.len()).unwrap_or(0);
        let (r, s) = best_of(5, || read_scene(&p, &ReadOptions::default()).expect("read"));
        row(f, "read", s.cloud.len(), size, r);
    }
}
