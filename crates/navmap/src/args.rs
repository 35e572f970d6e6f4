//! [`NavArgs`]: the build options `aha navmap` offers, as clap arguments (the `clap` feature), turned into
//! [`NavParams`] here rather than copied field by field in the command line.

use crate::{NavParams, SeatParams, UpChoice};

/// `LOW,HIGH`: two finite numbers separated by a comma, low first.
fn parse_band(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').collect();
    let [lo, hi] = parts.as_slice() else { return Err(format!("expected LOW,HIGH, got `{s}`")) };
    let num = |v: &str| v.trim().parse::<f64>().ok().filter(|x| x.is_finite()).ok_or_else(|| format!("`{v}` is not a finite number"));
    let (lo, hi) = (num(lo)?, num(hi)?);
    if lo > hi {
        return Err(format!("LOW,HIGH with LOW above HIGH: `{s}`"));
    }
    Ok([lo, hi])
}

/// What shapes a navmap, as `aha navmap`'s options (metres unless said; every default is [`NavParams::default`]'s).
#[derive(clap::Args, Clone, Debug, PartialEq)]
pub struct NavArgs {
    /// Up axis: auto, x, -x, y, -y, z or -z (the floor is still fitted within 15 degrees of it)
    #[arg(long, default_value = "auto", allow_hyphen_values = true)]
    pub up: UpChoice,
    /// Metres per scene unit
    #[arg(long, default_value_t = NavParams::default().metres_per_unit, value_name = "K")]
    pub metres_per_unit: f64,
    /// Gaussians less opaque than this are floaters
    #[arg(long, default_value_t = NavParams::default().min_opacity)]
    pub min_opacity: f32,
    /// Neighbours in the isolated-Gaussian test (0 turns it off)
    #[arg(long, default_value_t = NavParams::default().outlier_k)]
    pub outlier_k: usize,
    /// Robust standard deviations above the median log neighbour distance that make a Gaussian isolated
    #[arg(long, default_value_t = NavParams::default().outlier_sigma)]
    pub outlier_sigma: f64,
    /// Gaussians with a standard deviation above this many metres are dropped as huge
    #[arg(long, default_value_t = NavParams::default().max_sigma_m, value_name = "M")]
    pub max_sigma: f64,
    /// Grid cell size, metres
    #[arg(long, default_value_t = NavParams::default().cell_m, value_name = "M")]
    pub cell: f64,
    /// The body's height band above the floor that obstacles occupy, metres: LOW,HIGH
    #[arg(long, default_value = "0.10,1.80", value_name = "LOW,HIGH", value_parser = parse_band)]
    pub band: [f64; 2],
    /// Half-height of the floor band around the floor, metres
    #[arg(long, default_value_t = NavParams::default().floor_band_m, value_name = "M")]
    pub floor_band: f64,
    /// Radius of the closing that fills small gaps in the floor, metres
    #[arg(long, default_value_t = NavParams::default().floor_close_m, value_name = "M")]
    pub floor_close: f64,
    /// Body radius τ, metres
    #[arg(long, default_value_t = NavParams::default().radius_m, value_name = "M")]
    pub radius: f64,
    /// Treat the whole map as floor (for captures whose floor was not reconstructed)
    #[arg(long)]
    pub assume_floor: bool,
    /// Border around the scene's extent, metres
    #[arg(long, default_value_t = NavParams::default().margin_m, value_name = "M")]
    pub margin: f64,
    /// Voxel size of the 3D signed distance φ (collisions of motion and refinement), metres; 0 builds none
    #[arg(long, default_value_t = NavParams::default().sdf_voxel_m, value_name = "M")]
    pub sdf_voxel: f64,
    /// Height of the top of the φ volume above the floor, metres
    #[arg(long, default_value_t = NavParams::default().sdf_top_m, value_name = "M")]
    pub sdf_top: f64,
    /// Height over the floor within which φ closes the bottom of shells of surface Gaussians (a sofa's base whose
    /// walls stop a few centimetres above the floor is solid, not hollow), metres; 0 leaves them open
    #[arg(long, default_value_t = NavParams::default().sdf_seal_m, value_name = "M")]
    pub sdf_seal: f64,
    /// Heights of the seats to find above the floor, metres: LOW,HIGH
    #[arg(long, default_value = "0.35,0.65", value_name = "LOW,HIGH", value_parser = parse_band)]
    pub seat_band: [f64; 2],
    /// Heights of the table-like surfaces to find, metres: LOW,HIGH
    #[arg(long, default_value = "0.6,1.1", value_name = "LOW,HIGH", value_parser = parse_band)]
    pub surface_band: [f64; 2],
    /// Seed of the RANSAC fits
    #[arg(long, default_value_t = NavParams::default().seed)]
    pub seed: u64,
}

impl NavArgs {
    /// The parameters these options give (not yet validated: [`NavParams::validate`] names the bad option).
    pub fn params(&self) -> NavParams {
        NavParams {
            up: self.up,
            metres_per_unit: self.metres_per_unit,
            min_opacity: self.min_opacity,
            outlier_k: self.outlier_k,
            outlier_sigma: self.outlier_sigma,
            max_sigma_m: self.max_sigma,
            cell_m: self.cell,
            band_low_m: self.band[0],
            band_high_m: self.band[1],
            floor_band_m: self.floor_band,
            floor_close_m: self.floor_close,
            radius_m: self.radius,
            assume_floor: self.assume_floor,
            margin_m: self.margin,
            seed: self.seed,
            sdf_voxel_m: self.sdf_voxel,
            sdf_top_m: self.sdf_top,
            sdf_seal_m: self.sdf_seal,
            seats: SeatParams { seat_band: self.seat_band, surface_band: self.surface_band, ..SeatParams::default() },
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(clap::Parser)]
    struct Words {
        #[command(flatten)]
        nav: NavArgs,
    }

    #[test]
    fn no_options_give_the_default_parameters_and_options_set_theirs() {
        assert_eq!(Words::try_parse_from(["x"]).unwrap().nav.params(), NavParams::default());
        let w = Words::try_parse_from(["x", "--band", "0.2,1.5", "--up", "-y", "--seat-band", "0.3,0.6", "--cell", "0.1"]).unwrap();
        let p = w.nav.params();
        assert_eq!((p.band_low_m, p.band_high_m, p.cell_m, p.seats.seat_band), (0.2, 1.5, 0.1, [0.3, 0.6]));
        assert_eq!(p.up, UpChoice::Axis(glam::DVec3::NEG_Y));
        for bad in ["1.8,0.1", "0.1", "a,b", "0.1,inf"] {
            assert!(Words::try_parse_from(["x", "--band", bad]).is_err(), "{bad}");
        }
    }
}
