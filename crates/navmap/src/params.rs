//! [`NavParams`]: everything that shapes a navmap, with its defaults and checks; stored in `navmap.bin` so a map
//! can be rebuilt.

use glam::DVec3;

use crate::{NavError, UpChoice};

/// Everything that shapes a navmap; stored in the artifact so a map can be rebuilt.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NavParams {
    pub up: UpChoice,
    pub metres_per_unit: f64,
    pub min_opacity: f32,
    /// Neighbours in the isolation test (0 turns it off).
    pub outlier_k: usize,
    /// Robust standard deviations above the median log kNN distance that make a centre isolated.
    pub outlier_sigma: f64,
    /// Gaussians with a standard deviation above this (metres) along any axis are dropped as huge.
    pub max_sigma_m: f64,
    pub cell_m: f64,
    pub band_low_m: f64,
    pub band_high_m: f64,
    /// Half-height of the floor band around z = 0.
    pub floor_band_m: f64,
    /// Radius of the closing that fills small gaps in the floor.
    pub floor_close_m: f64,
    /// Body radius τ.
    pub radius_m: f64,
    /// Treat every cell as floor (for captures whose floor was not reconstructed).
    pub assume_floor: bool,
    /// Border added around the scene's extent.
    pub margin_m: f64,
    pub seed: u64,
    /// Voxel size of the 3D signed distance φ ([`crate::volume`]); 0 builds no volume. Maps written before the
    /// volume existed read as 0.
    #[serde(default)]
    pub sdf_voxel_m: f64,
    /// Top of the φ volume above the floor (it starts 0.1 m below the floor).
    #[serde(default = "default_sdf_top")]
    pub sdf_top_m: f64,
    /// Height over the floor below which φ's flood fill treats free voxels as closed
    /// ([`crate::volume::SdfVolume::build`]): a shell of surface Gaussians whose walls stop within it of the floor
    /// (a box, a sofa's base) is solid, not hollow. Maps written before it existed read as 0 (no seal).
    #[serde(default)]
    pub sdf_seal_m: f64,
    /// What makes a seat or a surface ([`crate::seats`]); maps written before seats existed read the defaults.
    #[serde(default)]
    pub seats: crate::SeatParams,
}

fn default_sdf_top() -> f64 {
    2.2
}

/// Voxels in the φ volume at most; a finer voxel over a larger scene is coarsened to fit (with a warning).
pub const MAX_SDF_VOXELS: usize = 48_000_000;

impl serde::Serialize for UpChoice {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&self.to_string())
    }
}

impl<'de> serde::Deserialize<'de> for UpChoice {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let s = String::deserialize(d)?;
        parse_up_text(&s).map_err(serde::de::Error::custom)
    }
}

/// An up choice as written by `Display`: a named axis, `auto`, or `(x, y, z)`.
fn parse_up_text(s: &str) -> Result<UpChoice, String> {
    if let Ok(u) = s.parse::<UpChoice>() {
        return Ok(u);
    }
    let v: Vec<f64> = s
        .trim_matches(|c| c == '(' || c == ')')
        .split(',')
        .map(|t| t.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .map_err(|e| format!("up `{s}`: {e}"))?;
    match v.as_slice() {
        [x, y, z] if (x * x + y * y + z * z) > 0.0 => Ok(UpChoice::Axis(DVec3::new(*x, *y, *z).normalize())),
        _ => Err(format!("up `{s}` is not an axis")),
    }
}

impl Default for NavParams {
    fn default() -> Self {
        NavParams {
            up: UpChoice::Auto,
            metres_per_unit: 1.0,
            min_opacity: 0.1,
            outlier_k: 8,
            outlier_sigma: 4.0,
            max_sigma_m: 0.5,
            cell_m: 0.05,
            band_low_m: 0.10,
            band_high_m: 1.80,
            floor_band_m: 0.10,
            floor_close_m: 0.10,
            radius_m: 0.25,
            assume_floor: false,
            margin_m: 0.5,
            seed: 0,
            sdf_voxel_m: 0.04,
            sdf_top_m: default_sdf_top(),
            sdf_seal_m: 0.08,
            seats: crate::SeatParams::default(),
        }
    }
}

/// The most cells along either side of the grid.
pub const MAX_GRID_SIDE: usize = 8192;

impl NavParams {
    /// [`crate::NavMap::body_distance`] is exact below this (τ + one cell) and holds this value beyond.
    pub fn body_distance_cap(&self) -> f64 {
        self.radius_m + self.cell_m
    }

    pub fn validate(&self) -> Result<(), NavError> {
        let positive = [
            ("--metres-per-unit", self.metres_per_unit),
            ("--cell", self.cell_m),
            ("--radius", self.radius_m),
            ("--max-sigma", self.max_sigma_m),
            ("--floor-band", self.floor_band_m),
        ];
        for (name, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(NavError::Parameter(format!("{name} must be a positive number, not {v}")));
            }
        }
        for (name, v) in [
            ("--floor-close", self.floor_close_m),
            ("--margin", self.margin_m),
            ("--outlier-sigma", self.outlier_sigma),
            ("--sdf-voxel", self.sdf_voxel_m),
            ("--sdf-seal", self.sdf_seal_m),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(NavError::Parameter(format!("{name} must be zero or positive, not {v}")));
            }
        }
        if !(self.min_opacity.is_finite() && (0.0..1.0).contains(&self.min_opacity)) {
            return Err(NavError::Parameter(format!("--min-opacity must be in [0, 1), not {}", self.min_opacity)));
        }
        if !(self.band_low_m.is_finite() && self.band_high_m.is_finite() && self.band_low_m >= 0.0 && self.band_high_m > self.band_low_m) {
            return Err(NavError::Parameter(format!(
                "the body band must satisfy 0 <= low < high, not {}..{} m",
                self.band_low_m, self.band_high_m
            )));
        }
        if self.sdf_voxel_m > 0.0 && !(self.sdf_top_m.is_finite() && self.sdf_top_m > 0.0) {
            return Err(NavError::Parameter(format!("--sdf-top must be a positive height, not {}", self.sdf_top_m)));
        }
        self.seats.validate().map_err(NavError::Parameter)?;
        Ok(())
    }
}
