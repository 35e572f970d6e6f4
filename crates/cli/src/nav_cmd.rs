//! `aha navmap` and `aha path`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gs_core::{ReadOptions, read_scene};
use navmap::{NavMap, RouteOptions};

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
    #[command(flatten)]
    pub params: navmap::NavArgs,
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
    let params = args.params.params();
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
