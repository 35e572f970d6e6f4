//! What refinement fixes, measured the same way on the posed and on the refined track (nav frame, metres):
//!
//! - **penetration**: the opacity-weighted share of human Gaussians more than `tol` inside the scene — below the
//!   floor or inside an object by the navmap's φ (its floor is exact, objects are 4 cm voxels) — averaged over
//!   frames, and the mean and largest depth of those that are;
//! - **contact distance**: for the Gaussians of each contact part at its contact frames, `|φ|`, the distance to
//!   the scene surface (exact on floors), median and mean; the median of AHA's `d_β` to the scene centres; and,
//!   per part, the touch distance — each frame's 10th percentile of `d_β`, the part's touching portion (a seat
//!   or a rolling sole touches with part of itself), median over frames;
//! - **contact sliding**: the horizontal speed of those Gaussians between consecutive contact frames (m/s);
//! - **tearing**: for pairs of canonical neighbours (4 nearest per Gaussian), `1 + |d_refined − d_posed| / d_rest`
//!   — how much refinement changed their distance, relative to their distance at rest (1 = unchanged; 2 = changed
//!   by as much as they are apart) — the largest over all frames, and the 99th percentile over frames of each
//!   frame's largest;
//! - **displacement**: how far Gaussians moved, the largest of all and the largest among those outside every
//!   contact part and spread zone.

use std::collections::BTreeMap;

use gs_avatar::parts::{ContactPart, PARTS};

/// Figures of one part.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct PartFigures {
    pub contact_frames: usize,
    pub gaussians: usize,
    pub contact_distance_median_m: f64,
    pub contact_distance_mean_m: f64,
    pub contact_distance_dbeta_median_m: f64,
    /// Per contact frame, the 10th percentile of the part's `d_β` (its touching portion), median over frames.
    pub touch_distance_dbeta_m: f64,
    pub sliding_speed_mean_m_s: f64,
    pub sliding_speed_median_m_s: f64,
}

/// The figures of one track.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct TrackMetrics {
    pub frames: usize,
    pub gaussians: usize,
    pub penetration_share: f64,
    pub penetration_share_below_floor: f64,
    pub penetration_depth_mean_m: f64,
    pub penetration_depth_max_m: f64,
    pub contact_distance_median_m: f64,
    pub contact_distance_mean_m: f64,
    pub contact_distance_dbeta_median_m: f64,
    pub sliding_speed_mean_m_s: f64,
    pub sliding_speed_median_m_s: f64,
    pub parts: BTreeMap<String, PartFigures>,
    pub tearing_max_stretch: f64,
    /// The 99th percentile over frames of the frame's largest stretch.
    pub tearing_p99_stretch: f64,
    pub displacement_max_m: f64,
    pub displacement_max_outside_zones_m: f64,
}

/// Accumulates the figures frame by frame.
pub struct MetricsAccumulator {
    tol: f64,
    weighted_share: f64,
    floor_share: f64,
    depth_sum: f64,
    depth_count: usize,
    depth_max: f64,
    frames: usize,
    gaussians: usize,
    /// Per part: contact distances (|φ|), d_β samples, sliding speeds.
    distances: [Vec<f64>; 5],
    dbeta: [Vec<f64>; 5],
    touch: [Vec<f64>; 5],
    sliding: [Vec<f64>; 5],
    contact_frames: [usize; 5],
    part_sizes: [usize; 5],
    stretches: Vec<f64>,
    displacement_max: f64,
    displacement_outside: f64,
}

fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

fn mean(v: &[f64]) -> f64 {
    if v.is_empty() { 0.0 } else { v.iter().sum::<f64>() / v.len() as f64 }
}

impl MetricsAccumulator {
    /// Gaussians more than `tol` metres inside the scene count as penetrating; `part_sizes` are the members per
    /// part.
    pub fn new(tol: f64, gaussians: usize, part_sizes: [usize; 5]) -> Self {
        MetricsAccumulator {
            tol,
            weighted_share: 0.0,
            floor_share: 0.0,
            depth_sum: 0.0,
            depth_count: 0,
            depth_max: 0.0,
            frames: 0,
            gaussians,
            distances: Default::default(),
            dbeta: Default::default(),
            touch: Default::default(),
            sliding: Default::default(),
            contact_frames: [0; 5],
            part_sizes,
            stretches: Vec::new(),
            displacement_max: 0.0,
            displacement_outside: 0.0,
        }
    }

    /// One frame's penetration: `phi[i]` (φ, or the height where there is no volume) and `z[i]` of every Gaussian,
    /// with opacities `alpha`.
    pub fn penetration(&mut self, phi: &[f64], z: &[f64], alpha: &[f64]) {
        let total: f64 = alpha.iter().sum::<f64>().max(1e-12);
        let (mut inside, mut below) = (0.0, 0.0);
        for i in 0..phi.len() {
            let depth = (-phi[i]).max(-z[i]);
            if depth > self.tol {
                inside += alpha[i];
                self.depth_sum += depth;
                self.depth_count += 1;
                self.depth_max = self.depth_max.max(depth);
            }
            if -z[i] > self.tol {
                below += alpha[i];
            }
        }
        self.weighted_share += inside / total;
        self.floor_share += below / total;
        self.frames += 1;
    }

    /// A part in contact at this frame: its Gaussians' `|φ|`, sampled `d_β` and sliding speeds (empty at the
    /// first frame of a contact).
    pub fn contact(&mut self, part: ContactPart, distances: &[f64], dbeta: &[f64], sliding: &[f64]) {
        let Some(k) = PARTS.iter().position(|&p| p == part) else { return };
        self.contact_frames[k] += 1;
        self.distances[k].extend(distances.iter().map(|d| d.abs()));
        self.dbeta[k].extend_from_slice(dbeta);
        if !dbeta.is_empty() {
            let mut d = dbeta.to_vec();
            d.sort_by(f64::total_cmp);
            self.touch[k].push(d[d.len() / 10]);
        }
        self.sliding[k].extend_from_slice(sliding);
    }

    /// Neighbour stretch ratios of one frame (their largest is kept).
    pub fn stretch(&mut self, ratios: impl IntoIterator<Item = f64>) {
        self.stretches.push(ratios.into_iter().fold(1.0, f64::max));
    }

    pub fn displacement(&mut self, largest: f64, largest_outside: f64) {
        self.displacement_max = self.displacement_max.max(largest);
        self.displacement_outside = self.displacement_outside.max(largest_outside);
    }

    pub fn finish(mut self) -> TrackMetrics {
        let n = self.frames.max(1) as f64;
        let mut parts = BTreeMap::new();
        let (mut all_d, mut all_b, mut all_s) = (Vec::new(), Vec::new(), Vec::new());
        for (k, part) in PARTS.iter().enumerate() {
            all_d.extend_from_slice(&self.distances[k]);
            all_b.extend_from_slice(&self.dbeta[k]);
            all_s.extend_from_slice(&self.sliding[k]);
            let f = PartFigures {
                contact_frames: self.contact_frames[k],
                gaussians: self.part_sizes[k],
                contact_distance_mean_m: mean(&self.distances[k]),
                contact_distance_median_m: median(&mut self.distances[k]),
                contact_distance_dbeta_median_m: median(&mut self.dbeta[k]),
                touch_distance_dbeta_m: median(&mut self.touch[k]),
                sliding_speed_mean_m_s: mean(&self.sliding[k]),
                sliding_speed_median_m_s: median(&mut self.sliding[k]),
            };
            parts.insert(part.name().to_string(), f);
        }
        let mut stretches = std::mem::take(&mut self.stretches);
        stretches.sort_by(f64::total_cmp);
        let pick = |q: f64| if stretches.is_empty() { 1.0 } else { stretches[((stretches.len() - 1) as f64 * q) as usize] };
        TrackMetrics {
            frames: self.frames,
            gaussians: self.gaussians,
            penetration_share: self.weighted_share / n,
            penetration_share_below_floor: self.floor_share / n,
            penetration_depth_mean_m: if self.depth_count > 0 { self.depth_sum / self.depth_count as f64 } else { 0.0 },
            penetration_depth_max_m: self.depth_max,
            contact_distance_mean_m: mean(&all_d),
            contact_distance_median_m: median(&mut all_d),
            contact_distance_dbeta_median_m: median(&mut all_b),
            sliding_speed_mean_m_s: mean(&all_s),
            sliding_speed_median_m_s: median(&mut all_s),
            parts,
            tearing_max_stretch: pick(1.0).max(1.0),
            tearing_p99_stretch: pick(0.99).max(1.0),
            displacement_max_m: self.displacement_max,
            displacement_max_outside_zones_m: self.displacement_outside,
        }
    }
}
