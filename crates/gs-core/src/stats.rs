//! Summary statistics of a cloud, as `aha inspect` prints them.

use crate::cloud::{GaussianCloud, quantile, sigmoid};
use serde::Serialize;

/// Min / 2% / median / 98% / max of a quantity.
#[derive(Clone, Copy, Debug, Serialize, PartialEq)]
pub struct Spread {
    pub min: f32,
    pub p02: f32,
    pub median: f32,
    pub p98: f32,
    pub max: f32,
}

impl Spread {
    fn of(values: &mut [f32]) -> Option<Spread> {
        if values.is_empty() {
            return None;
        }
        Some(Spread {
            min: quantile(values, 0.0),
            p02: quantile(values, 0.02),
            median: quantile(values, 0.5),
            p98: quantile(values, 0.98),
            max: quantile(values, 1.0),
        })
    }
}

#[derive(Clone, Debug, Serialize)]
pub struct CloudSummary {
    pub count: usize,
    pub sh_degree: u8,
    pub bounds: Option<([f32; 3], [f32; 3])>,
    pub robust_bounds: Option<([f32; 3], [f32; 3])>,
    /// Activated opacity.
    pub opacity: Option<Spread>,
    /// Fraction of Gaussians with opacity below 0.1.
    pub faint_fraction: f32,
    /// Largest per-axis standard deviation of each Gaussian.
    pub max_scale: Option<Spread>,
    /// Smallest per-axis standard deviation of each Gaussian.
    pub min_scale: Option<Spread>,
}

impl CloudSummary {
    pub fn of(cloud: &GaussianCloud) -> CloudSummary {
        let mut opacity: Vec<f32> = cloud.opacity_logits.iter().map(|&o| sigmoid(o)).collect();
        let faint = opacity.iter().filter(|&&o| o < 0.1).count();
        let mut max_scale: Vec<f32> = cloud.log_scales.iter().map(|s| s[0].max(s[1]).max(s[2]).exp()).collect();
        let mut min_scale: Vec<f32> = cloud.log_scales.iter().map(|s| s[0].min(s[1]).min(s[2]).exp()).collect();
        CloudSummary {
            count: cloud.len(),
            sh_degree: cloud.sh_degree,
            bounds: cloud.bounds(),
            robust_bounds: cloud.quantile_bounds(0.02, 0.98),
            opacity: Spread::of(&mut opacity),
            faint_fraction: if cloud.is_empty() { 0.0 } else { faint as f32 / cloud.len() as f32 },
            max_scale: Spread::of(&mut max_scale),
            min_scale: Spread::of(&mut min_scale),
        }
    }
}

impl std::fmt::Display for CloudSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v3 = |v: [f32; 3]| format!("({:.4}, {:.4}, {:.4})", v[0], v[1], v[2]);
        writeln!(f, "gaussians:     {}", self.count)?;
        writeln!(f, "sh degree:     {}", self.sh_degree)?;
        if let Some((lo, hi)) = self.bounds {
            writeln!(f, "bounds:        {} .. {}", v3(lo), v3(hi))?;
            writeln!(f, "extent:        {}", v3([hi[0] - lo[0], hi[1] - lo[1], hi[2] - lo[2]]))?;
        }
        if let Some((lo, hi)) = self.robust_bounds {
            writeln!(f, "2-98% bounds:  {} .. {}", v3(lo), v3(hi))?;
        }
        let spread = |s: &Spread| format!("min {:.4}  2% {:.4}  median {:.4}  98% {:.4}  max {:.4}", s.min, s.p02, s.median, s.p98, s.max);
        if let Some(o) = &self.opacity {
            writeln!(f, "opacity:       {}  ({:.1}% below 0.1)", spread(o), self.faint_fraction * 100.0)?;
        }
        if let Some(s) = &self.max_scale {
            writeln!(f, "largest σ:     {}", spread(s))?;
        }
        if let Some(s) = &self.min_scale {
            writeln!(f, "smallest σ:    {}", spread(s))?;
        }
        Ok(())
    }
}
