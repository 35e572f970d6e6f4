//! Parsers for command-line values shared by several subcommands: image sizes, frame ranges, comma-separated
//! numbers and signed axes.

use glam::DVec3;

/// `WxH`, each side 1..=`splat_render::camera::MAX_SIDE`.
pub fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s.split_once(['x', 'X']).ok_or("expected WxH, e.g. 1280x720")?;
    let w: u32 = w.trim().parse().map_err(|_| format!("bad width `{w}`"))?;
    let h: u32 = h.trim().parse().map_err(|_| format!("bad height `{h}`"))?;
    if w == 0 || h == 0 || w > splat_render::camera::MAX_SIDE || h > splat_render::camera::MAX_SIDE {
        return Err(format!("{w}x{h}: each side must be 1..={}", splat_render::camera::MAX_SIDE));
    }
    Ok((w, h))
}

/// `A..B`, a non-empty half-open range.
pub fn parse_range(s: &str) -> Result<(usize, usize), String> {
    let (a, b) = s.split_once("..").ok_or("expected A..B")?;
    let a: usize = a.parse().map_err(|_| format!("bad start `{a}`"))?;
    let b: usize = b.parse().map_err(|_| format!("bad end `{b}`"))?;
    if b <= a {
        return Err(format!("empty range {a}..{b}"));
    }
    Ok((a, b))
}

/// `N` finite numbers separated by commas, e.g. `1.5,-2,0`.
pub fn parse_numbers<const N: usize>(s: &str) -> Result<[f64; N], String> {
    let v: Vec<f64> = s
        .split(',')
        .map(|p| p.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|_| format!("expected {N} numbers separated by commas, got `{s}`"))?;
    let arr: [f64; N] = v.try_into().map_err(|_| format!("expected {N} numbers separated by commas, got `{s}`"))?;
    if !arr.iter().all(|x| x.is_finite()) {
        return Err(format!("expected {N} finite numbers, got `{s}`"));
    }
    Ok(arr)
}

pub fn parse_pair(s: &str) -> Result<[f64; 2], String> {
    parse_numbers::<2>(s)
}

pub fn parse_vec3(s: &str) -> Result<DVec3, String> {
    parse_numbers::<3>(s).map(DVec3::from_array)
}

/// `x`, `-x`, `y`, `-y`, `z` or `-z`.
pub fn parse_axis(s: &str) -> Result<DVec3, String> {
    gs_core::transform::parse_signed_axis(s).ok_or_else(|| format!("`{s}` is not one of x, -x, y, -y, z, -z"))
}

/// The inference-time seam blend (`motion_latent::seam`), shared by the commands that roll out.
#[derive(clap::Args, Clone, Debug)]
pub struct SeamArgs {
    /// Show each decoded primitive as the model decodes it, without fading its first frames onto the history
    /// carried on (the seam blend, on by default: position, first step and rotations made continuous at every
    /// seam, planted feet held, the model's own history untouched); for ablations and for comparing with DART
    #[arg(long)]
    pub no_seam_blend: bool,
    /// Frames over which the seam blend fades (at most the primitive's future frames less its history)
    #[arg(long, default_value_t = motion_latent::seam::SeamBlend::default().frames)]
    pub seam_frames: usize,
}

impl SeamArgs {
    /// The blend these arguments ask for (`None` when off), at the model's frame rate.
    pub fn blend(&self, fps: f64) -> Option<motion_latent::seam::SeamBlend> {
        (!self.no_seam_blend).then_some(motion_latent::seam::SeamBlend { frames: self.seam_frames.max(1), fps })
    }
}
