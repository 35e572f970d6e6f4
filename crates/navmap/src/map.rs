//! [`NavMap`], the built map, and its queries: walkability, the signed clearance and its gradient, the nearest
//! walkable point. [`NavReport`] is what the build found.

use gs_core::Similarity;

use crate::volume::SdfVolume;
use crate::{FilterCounts, GridSpec, NavParams, Seat, Surface, grid};

/// A built navigation map. Grids are row-major `[spec.height, spec.width]`.
#[derive(Clone, Debug)]
pub struct NavMap {
    pub scene_to_nav: Similarity,
    pub spec: GridSpec,
    /// Floor support after closing (1 = floor).
    pub floor: Vec<u8>,
    /// 1 where Gaussians occupy the body band.
    pub blocked: Vec<u8>,
    /// 1 where a body of radius τ can stand.
    pub walkable: Vec<u8>,
    /// Signed distance to the blocked cells (metres; negative inside).
    pub clearance: Vec<f32>,
    /// d(u): distance from the cell's body axis to the nearest kept Gaussian centre (metres), capped at
    /// [`NavParams::body_distance_cap`] (τ + one cell: beyond it the value only says "farther than the cap").
    pub body_distance: Vec<f32>,
    /// Walkable component label per cell (0 = not walkable), 4-connected (the same reachability as 8-connected
    /// moves without corner cutting).
    pub components: Vec<u32>,
    /// Nav xy of the Gaussians the filters removed (at most [`MAX_FLOATERS_KEPT`]), for previews.
    pub floaters_xy: Vec<[f32; 2]>,
    pub params: NavParams,
    pub report: NavReport,
    /// φ, the 3D signed distance to the scene ([`crate::volume`]); `None` for maps built without it (or written
    /// before it existed).
    pub sdf: Option<SdfVolume>,
    /// Seats and table-height surfaces found in the scene ([`crate::seats`]); empty for maps written before them.
    pub seats: Vec<Seat>,
    pub surfaces: Vec<Surface>,
}

/// At most this many removed floaters are kept for the preview.
pub const MAX_FLOATERS_KEPT: usize = 200_000;

/// What the build found, for people and scripts.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct NavReport {
    pub counts: FilterCounts,
    /// `+y`, `-z`, or the vector.
    pub up_axis: String,
    pub up_scene: [f64; 3],
    pub up_method: String,
    pub floor_found: bool,
    pub floor_inlier_share: f64,
    /// The floor plane `up · p = floor_offset_scene` in scene units.
    pub floor_offset_scene: f64,
    pub height_m: f64,
    /// Isolation threshold (mean kNN distance, scene units).
    pub isolation_threshold: f64,
    pub floor_cells: usize,
    pub blocked_cells: usize,
    pub walkable_cells: usize,
    pub warnings: Vec<String>,
}

impl NavMap {
    /// The scene's signed-distance proxy at nav `(x, y)`: the bilinearly interpolated clearance to obstacles
    /// (metres, negative inside) and its gradient. For the motion collision loss and contact refinement.
    pub fn sdf(&self, x: f64, y: f64) -> (f64, [f64; 2]) {
        grid::bilinear(&self.spec, &self.clearance, x, y)
    }

    /// φ at nav point `p` (metres, negative inside the scene) and its gradient, trilinear in the volume; `None`
    /// when the map has no volume.
    pub fn phi(&self, p: [f64; 3]) -> Option<(f64, [f64; 3])> {
        self.sdf.as_ref().map(|v| v.sample(p))
    }

    /// What the build found, in a few lines: the up axis and floor, the floater counts, the grid's areas, φ, and
    /// the warnings.
    pub fn summary(&self) -> String {
        use std::fmt::Write;
        let mut out = String::new();
        let r = &self.report;
        let c = &r.counts;
        let _ = writeln!(
            out,
            "up {} ({}); floor {} ({:.1}% of centres on it); scene {:.2} m tall",
            r.up_axis,
            r.up_method,
            if r.floor_found { "plane fitted" } else { "not found" },
            100.0 * r.floor_inlier_share,
            r.height_m
        );
        let _ = writeln!(
            out,
            "{} Gaussians: {} below opacity {}, {} isolated, {} huge removed; {} kept",
            c.input, c.low_opacity, self.params.min_opacity, c.isolated, c.huge, c.kept
        );
        let (lo, hi) = self.spec.bounds();
        let cell_area = self.spec.cell * self.spec.cell;
        let _ = writeln!(
            out,
            "grid {} x {} at {} m over x {:.2}..{:.2}, y {:.2}..{:.2}: floor {:.1} m², obstacles {:.1} m², walkable {:.1} m² in {} regions",
            self.spec.width,
            self.spec.height,
            self.spec.cell,
            lo[0],
            hi[0],
            lo[1],
            hi[1],
            r.floor_cells as f64 * cell_area,
            r.blocked_cells as f64 * cell_area,
            r.walkable_cells as f64 * cell_area,
            self.components.iter().max().copied().unwrap_or(0)
        );
        if let Some(v) = &self.sdf {
            let s = v.spec;
            let inside = v.values.iter().filter(|&&d| d < 0.0).count();
            let _ = writeln!(
                out,
                "φ volume {} x {} x {} voxels of {} m up to {:.2} m; {:.1}% inside the scene",
                s.nx,
                s.ny,
                s.nz,
                s.voxel,
                s.origin[2] + s.nz as f64 * s.voxel,
                100.0 * inside as f64 / v.values.len().max(1) as f64
            );
        }
        let _ = writeln!(out, "{} seats, {} surfaces", self.seats.len(), self.surfaces.len());
        for (k, s) in self.seats.iter().enumerate() {
            let _ = writeln!(
                out,
                "  seat:{k} at ({:.2}, {:.2}), {:.2} m high, {:.2} x {:.2} m, facing ({:.2}, {:.2}){}, approach ({:.2}, {:.2})",
                s.point[0],
                s.point[1],
                s.height,
                s.size[0],
                s.size[1],
                s.facing[0],
                s.facing[1],
                if s.backrest { ", backrest" } else { "" },
                s.approach[0],
                s.approach[1]
            );
        }
        for (k, t) in self.surfaces.iter().enumerate() {
            let _ = writeln!(
                out,
                "  surface:{k} at ({:.2}, {:.2}), {:.2} m high, {:.2} x {:.2} m, approach ({:.2}, {:.2})",
                t.centre[0],
                t.centre[1],
                t.height,
                2.0 * t.half[0],
                2.0 * t.half[1],
                t.approach[0],
                t.approach[1]
            );
        }
        for w in &r.warnings {
            let _ = writeln!(out, "warning: {w}");
        }
        out
    }

    /// Whether a body centred at nav `(x, y)` can stand there.
    pub fn is_walkable(&self, x: f64, y: f64) -> bool {
        self.spec.cell_of(x, y).is_some_and(|(ix, iy)| self.walkable[iy * self.spec.width + ix] != 0)
    }

    /// Why the cell `i` is not walkable, in words.
    pub fn why_not_walkable(&self, i: usize) -> &'static str {
        if self.blocked[i] != 0 {
            "inside an obstacle"
        } else if self.floor[i] == 0 {
            "no captured floor there"
        } else {
            "closer than the body radius to an obstacle"
        }
    }

    /// The centre of the walkable cell nearest to nav `p` within `reach` metres, if any.
    pub fn nearest_walkable_within(&self, p: [f64; 2], reach: f64) -> Option<[f64; 2]> {
        crate::seats::approach(&self.spec, &self.walkable, p, reach, None)
    }

    /// The centre of the walkable cell nearest to nav `(x, y)`, if any.
    pub fn nearest_walkable(&self, x: f64, y: f64) -> Option<[f64; 2]> {
        let s = &self.spec;
        let mut best: Option<(f64, [f64; 2])> = None;
        for iy in 0..s.height {
            for ix in 0..s.width {
                if self.walkable[iy * s.width + ix] == 0 {
                    continue;
                }
                let c = s.centre(ix, iy);
                let d = (c[0] - x).powi(2) + (c[1] - y).powi(2);
                if best.is_none_or(|b| d < b.0) {
                    best = Some((d, c));
                }
            }
        }
        best.map(|b| b.1)
    }
}
