//! `aha navmap` and `aha path`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gs_core::{ReadOptions, read_scene};
use navmap::{NavMap, NavParams, RouteOptions, SeatParams, UpChoice};

use crate::args::parse_pair;

#[derive(clap::Args)]
pub struct NavmapArgs {
    /// The scene (any format aha reads)
    #[arg(long)]
    pub scene: PathBuf,
    /// Where to write navmap.bin
    #[arg(long)]
    pub out: PathBuf,
    /// Also draw the map as a PNG
    #[arg(long, value_name = "PNG")]
    pub preview: Option<PathBuf>,
    /// Up axis: auto, x, -x, y, -y, z or -z (the floor is still fitted within 15 degrees of it)
    #[arg(long, default_value = "auto")]
    pub up: UpChoice,
    /// Metres per scene unit
    #[arg(long, default_value_t = 1.0, value_name = "K")]
    pub metres_per_unit: f64,
    /// Gaussians less opaque than this are floaters
    #[arg(long, default_value_t = 0.1)]
    pub min_opacity: f32,
    /// Neighbours in the isolated-Gaussian test (0 turns it off)
    #[arg(long, default_value_t = 8)]
    pub outlier_k: usize,
    /// Robust standard deviations above the median log neighbour distance that make a Gaussian isolated
    #[arg(long, default_value_t = 4.0)]
    pub outlier_sigma: f64,
    /// Gaussians with a standard deviation above this many metres are dropped as huge
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub max_sigma: f64,
    /// Grid cell size, metres
    #[arg(long, default_value_t = 0.05, value_name = "M")]
    pub cell: f64,
    /// The body's height band above the floor that obstacles occupy, metres: LOW,HIGH
    #[arg(long, default_value = "0.10,1.80", value_name = "LOW,HIGH", value_parser = parse_pair)]
    pub band: [f64; 2],
    /// Half-height of the floor band around the floor, metres
    #[arg(long, default_value_t = 0.10, value_name = "M")]
    pub floor_band: f64,
    /// Radius of the closing that fills small gaps in the floor, metres
    #[arg(long, default_value_t = 0.10, value_name = "M")]
    pub floor_close: f64,
    /// Body radius τ, metres
    #[arg(long, default_value_t = 0.25, value_name = "M")]
    pub radius: f64,
    /// Treat the whole map as floor (for captures whose floor was not reconstructed)
    #[arg(long)]
    pub assume_floor: bool,
    /// Border around the scene's extent, metres
    #[arg(long, default_value_t = 0.5, value_name = "M")]
    pub margin: f64,
    /// Voxel size of the 3D signed distance φ (collisions of motion and refinement), metres; 0 builds none
    #[arg(long, default_value_t = 0.04, value_name = "M")]
    pub sdf_voxel: f64,
    /// Height of the top of the φ volume above the floor, metres
    #[arg(long, default_value_t = 2.2, value_name = "M")]
    pub sdf_top: f64,
    /// Height over the floor within which φ closes the bottom of shells of surface Gaussians (a sofa's base whose
    /// walls stop a few centimetres above the floor is solid, not hollow), metres; 0 leaves them open
    #[arg(long, default_value_t = 0.08, value_name = "M")]
    pub sdf_seal: f64,
    /// Heights of the seats to find above the floor, metres: LOW,HIGH
    #[arg(long, default_value = "0.35,0.65", value_name = "LOW,HIGH", value_parser = parse_pair)]
    pub seat_band: [f64; 2],
    /// Heights of the table-like surfaces to find, metres: LOW,HIGH
    #[arg(long, default_value = "0.6,1.1", value_name = "LOW,HIGH", value_parser = parse_pair)]
    pub surface_band: [f64; 2],
    /// Seed of the RANSAC fits
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Skip Gaussians with non-finite values instead of failing
    #[arg(long)]
    pub drop_invalid: bool,
}

#[derive(clap::Args)]
pub struct PathArgs {
    /// The navmap.bin to plan on
    #[arg(long)]
    pub navmap: PathBuf,
    /// Start, nav metres
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true, value_parser = parse_pair)]
    pub from: [f64; 2],
    /// Goal, nav metres
    #[arg(long, value_name = "X,Y", allow_hyphen_values = true, value_parser = parse_pair)]
    pub to: [f64; 2],
    /// Write the route as JSON ({"waypoints": [[x, y], ...], "length_m": L, "min_clearance_m": c}); default: stdout
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Draw the map with the route as a PNG
    #[arg(long, value_name = "PNG")]
    pub preview: Option<PathBuf>,
    /// Weight of the clearance penalty (0: plain shortest path)
    #[arg(long, default_value_t = 1.0)]
    pub clearance_weight: f64,
    /// Clearance beyond the body radius below which the penalty applies, metres
    #[arg(long, default_value_t = 0.25, value_name = "M")]
    pub comfort: f64,
}

/// The navmap these options build from `cloud` (what `aha navmap` writes; `aha run` checks a script against it
/// before any stage runs).
pub fn build(args: &NavmapArgs, cloud: &gs_core::GaussianCloud) -> Result<NavMap> {
    let band = args.band;
    let params = NavParams {
        up: args.up,
        metres_per_unit: args.metres_per_unit,
        min_opacity: args.min_opacity,
        outlier_k: args.outlier_k,
        outlier_sigma: args.outlier_sigma,
        max_sigma_m: args.max_sigma,
        cell_m: args.cell,
        band_low_m: band[0],
        band_high_m: band[1],
        floor_band_m: args.floor_band,
        floor_close_m: args.floor_close,
        radius_m: args.radius,
        assume_floor: args.assume_floor,
        margin_m: args.margin,
        seed: args.seed,
        sdf_voxel_m: args.sdf_voxel,
        sdf_top_m: args.sdf_top,
        sdf_seal_m: args.sdf_seal,
        seats: SeatParams { seat_band: args.seat_band, surface_band: args.surface_band, ..SeatParams::default() },
    };
    params.validate()?;
    navmap::build(cloud, &params).with_context(|| format!("{}", args.scene.display()))
}

pub fn navmap(args: &NavmapArgs) -> Result<()> {
    let scene = read_scene(&args.scene, &ReadOptions { drop_invalid: args.drop_invalid })?;
    let map = build(args, &scene.cloud)?;
    map.write(&args.out, &[&args.scene])?;
    if let Some(p) = &args.preview {
        navmap::preview::write_png(&map, None, p)?;
    }
    for line in map.summary().lines() {
        eprintln!("aha: {line}");
    }
    eprintln!("aha: wrote {}", args.out.display());
    Ok(())
}

pub fn path(args: &PathArgs) -> Result<()> {
    let (from, to) = (args.from, args.to);
    let map = NavMap::read(&args.navmap)?;
    let opts = RouteOptions { clearance_weight: args.clearance_weight, comfort_m: args.comfort };
    if !(opts.clearance_weight.is_finite() && opts.clearance_weight >= 0.0 && opts.comfort_m.is_finite() && opts.comfort_m > 0.0) {
        bail!("--clearance-weight must be >= 0 and --comfort > 0");
    }
    let route = map.route(from, to, &opts).with_context(|| format!("{}", args.navmap.display()))?;
    let json = serde_json::to_string_pretty(&route.to_json())?;
    match &args.out {
        Some(p) => {
            gs_core::write_text_atomically(p, &json)?;
            eprintln!(
                "aha: route of {:.2} m with {} waypoints, clearance >= {:.2} m; wrote {}",
                route.length_m,
                route.waypoints.len(),
                route.min_clearance_m,
                p.display()
            );
        }
        None => println!("{json}"),
    }
    if let Some(p) = &args.preview {
        navmap::preview::write_png(&map, Some(&route.waypoints), p)?;
    }
    Ok(())
}
