//! `navmap.bin`: the `aha.navmap` artifact (version 3; version 1 files, which lack φ, and version 2 files, which
//! lack seats, still read).
//!
//! Tensors: `scene_to_nav` F64 [4, 4] (row-major, `p_nav = M · [p_scene, 1]`), `origin` F64 \[2\] (nav xy of the
//! grid's corner), `floor`, `blocked`, `walkable` U8 [H, W], `clearance` and `body_distance` F32 [H, W] (metres),
//! `floaters_xy` F32 [M, 2]; since version 2, when built with a volume, `sdf` F32 [NZ, NY, NX] (φ in metres at
//! voxel centres) with `sdf_origin` F64 \[3\] (nav corner of the volume); since version 3, `seats` F64 [S, 11]
//! (per seat: x, y, height, facing x, facing y, backrest 0/1, approach x, approach y, size along, size across,
//! area m²) and `surfaces` F64 [T, 10] (centre x, y, height, axis x, axis y, half extents along and across,
//! approach x, y, area m²), nav frame, metres. Metadata: `cell_size_m`, `params` and
//! `report` (JSON), `up_axis`, `metres_per_unit`, `floor_offset_scene`, `sdf_voxel_m` when there is a volume.

use std::path::Path;

use gs_core::artifact::DType;
use gs_core::{Artifact, ArtifactMeta, ArtifactWriter, Similarity};

use crate::volume::{SdfVolume, VolumeSpec};
use crate::{GridSpec, NavError, NavMap, NavParams, NavReport, Seat, Surface, label_components};

pub const NAVMAP_FORMAT: &str = "aha.navmap";
pub const NAVMAP_VERSION: u32 = 3;

/// Columns of the `seats` and `surfaces` tensors.
const SEAT_COLUMNS: usize = 11;
const SURFACE_COLUMNS: usize = 10;

impl NavMap {
    /// Write the map to `path` atomically; `inputs` (e.g. the scene) are recorded by content hash.
    pub fn write(&self, path: &Path, inputs: &[&Path]) -> Result<(), NavError> {
        let mut meta = ArtifactMeta::new(NAVMAP_FORMAT, NAVMAP_VERSION);
        for p in inputs {
            meta.input(p)?;
        }
        let json = |v: serde_json::Result<String>| v.map_err(|e| NavError::File { path: path.into(), why: e.to_string() });
        meta.set("cell_size_m", self.spec.cell)
            .set("params", json(serde_json::to_string(&self.params))?)
            .set("report", json(serde_json::to_string(&self.report))?)
            .set("up_axis", &self.report.up_axis)
            .set("metres_per_unit", self.scene_to_nav.scale)
            .set("floor_offset_scene", self.report.floor_offset_scene);
        let (h, w) = (self.spec.height, self.spec.width);
        let floaters: Vec<f32> = self.floaters_xy.iter().flat_map(|p| *p).collect();
        let mut writer = ArtifactWriter::with_meta(meta);
        writer
            .f64("scene_to_nav", &[4, 4], &self.scene_to_nav.to_row_major())
            .f64("origin", &[2], &self.spec.origin)
            .u8("floor", &[h, w], &self.floor)
            .u8("blocked", &[h, w], &self.blocked)
            .u8("walkable", &[h, w], &self.walkable)
            .f32("clearance", &[h, w], &self.clearance)
            .f32("body_distance", &[h, w], &self.body_distance)
            .f32("floaters_xy", &[self.floaters_xy.len(), 2], &floaters);
        if let Some(v) = &self.sdf {
            let s = v.spec;
            writer.meta.set("sdf_voxel_m", s.voxel);
            writer.f32("sdf", &[s.nz, s.ny, s.nx], &v.values).f64("sdf_origin", &[3], &s.origin);
        }
        let seats: Vec<f64> = self
            .seats
            .iter()
            .flat_map(|s| {
                let [x, y] = s.point;
                let [fx, fy] = s.facing;
                let [ax, ay] = s.approach;
                [x, y, s.height, fx, fy, s.backrest as u8 as f64, ax, ay, s.size[0], s.size[1], s.area_m2]
            })
            .collect();
        let surfaces: Vec<f64> = self
            .surfaces
            .iter()
            .flat_map(|t| {
                let [x, y] = t.centre;
                let [ux, uy] = t.axis;
                let [ax, ay] = t.approach;
                [x, y, t.height, ux, uy, t.half[0], t.half[1], ax, ay, t.area_m2]
            })
            .collect();
        writer.f64("seats", &[self.seats.len(), SEAT_COLUMNS], &seats).f64("surfaces", &[self.surfaces.len(), SURFACE_COLUMNS], &surfaces);
        writer.write(path)?;
        Ok(())
    }

    /// The nav-to-scene similarity of the navmap at `path` (the inverse of its `scene_to_nav`), without reading the
    /// grids: what `aha pose` needs to place a track in the navmap's scene.
    pub fn read_nav_to_scene(path: &Path) -> Result<Similarity, NavError> {
        Ok(read_scene_to_nav(&Artifact::open_as(path, NAVMAP_FORMAT, NAVMAP_VERSION)?, path)?.inverse())
    }

    /// Read a map written by [`NavMap::write`]; any inconsistency is an error naming the file.
    pub fn read(path: &Path) -> Result<NavMap, NavError> {
        let a = Artifact::open_as(path, NAVMAP_FORMAT, NAVMAP_VERSION)?;
        let bad = |why: String| NavError::File { path: path.into(), why };
        let scene_to_nav = read_scene_to_nav(&a, path)?;
        a.require("origin", DType::F64, &[Some(2)])?;
        let origin = a.read_f64("origin")?;
        let floor_info = a.require("floor", DType::U8, &[None, None])?;
        let (h, w) = (floor_info.shape[0], floor_info.shape[1]);
        if h == 0 || w == 0 {
            return Err(bad(format!("the grid is {w} x {h} cells")));
        }
        for name in ["blocked", "walkable"] {
            a.require(name, DType::U8, &[Some(h), Some(w)])?;
        }
        for name in ["clearance", "body_distance"] {
            a.require(name, DType::F32, &[Some(h), Some(w)])?;
        }
        a.require("floaters_xy", DType::F32, &[None, Some(2)])?;
        let cell: f64 = a.meta_parse("cell_size_m")?;
        if !(cell.is_finite() && cell > 0.0 && origin.iter().all(|o| o.is_finite())) {
            return Err(bad(format!("cell size {cell} or origin {origin:?} is not valid")));
        }
        let params: NavParams = serde_json::from_str(a.metadata.get("params").map(String::as_str).unwrap_or(""))
            .map_err(|e| bad(format!("metadata `params`: {e}")))?;
        let report: NavReport = serde_json::from_str(a.metadata.get("report").map(String::as_str).unwrap_or(""))
            .map_err(|e| bad(format!("metadata `report`: {e}")))?;
        let clearance = a.read_f32("clearance")?;
        let body_distance = a.read_f32("body_distance")?;
        if clearance.iter().chain(&body_distance).any(|v| v.is_nan()) {
            return Err(bad("the distance fields hold NaN".into()));
        }
        let walkable: Vec<u8> = a.read_u8("walkable")?.into_iter().map(|v| (v != 0) as u8).collect();
        let components = label_components(&walkable, w, h);
        let floaters_xy = a.read_f32("floaters_xy")?.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        let sdf = if a.tensors.contains_key("sdf") {
            let info = a.require("sdf", DType::F32, &[None, None, None])?;
            let (nz, ny, nx) = (info.shape[0], info.shape[1], info.shape[2]);
            a.require("sdf_origin", DType::F64, &[Some(3)])?;
            let o = a.read_f64("sdf_origin")?;
            let voxel: f64 = a.meta_parse("sdf_voxel_m")?;
            if nx * ny * nz == 0 || !(voxel.is_finite() && voxel > 0.0) || o.iter().any(|v| !v.is_finite()) {
                return Err(bad(format!("the φ volume is {nx} x {ny} x {nz} voxels of {voxel} m at {o:?}")));
            }
            let values = a.read_f32("sdf")?;
            if values.iter().any(|v| v.is_nan()) {
                return Err(bad("the φ volume holds NaN".into()));
            }
            Some(SdfVolume { spec: VolumeSpec { origin: [o[0], o[1], o[2]], voxel, nx, ny, nz }, values })
        } else {
            None
        };
        let (seats, surfaces) = read_seats(&a, path)?;
        Ok(NavMap {
            scene_to_nav,
            spec: GridSpec { origin: [origin[0], origin[1]], cell, width: w, height: h },
            floor: a.read_u8("floor")?,
            blocked: a.read_u8("blocked")?,
            walkable,
            clearance,
            body_distance,
            components,
            floaters_xy,
            params,
            report,
            sdf,
            seats,
            surfaces,
        })
    }
}

/// The seats and surfaces of an opened navmap (none in files before version 3).
fn read_seats(a: &Artifact, path: &Path) -> Result<(Vec<Seat>, Vec<Surface>), NavError> {
    let bad = |why: String| NavError::File { path: path.into(), why };
    let table = |name: &str, columns: usize| -> Result<Vec<f64>, NavError> {
        if !a.tensors.contains_key(name) {
            return Ok(Vec::new());
        }
        a.require(name, DType::F64, &[None, Some(columns)])?;
        let v = a.read_f64(name)?;
        if v.iter().any(|x| !x.is_finite()) {
            return Err(bad(format!("`{name}` holds a value that is not finite")));
        }
        Ok(v)
    };
    let seats = table("seats", SEAT_COLUMNS)?
        .chunks_exact(SEAT_COLUMNS)
        .map(|r| Seat {
            point: [r[0], r[1]],
            height: r[2],
            facing: [r[3], r[4]],
            backrest: r[5] != 0.0,
            approach: [r[6], r[7]],
            size: [r[8], r[9]],
            area_m2: r[10],
        })
        .collect();
    let surfaces = table("surfaces", SURFACE_COLUMNS)?
        .chunks_exact(SURFACE_COLUMNS)
        .map(|r| Surface {
            centre: [r[0], r[1]],
            height: r[2],
            axis: [r[3], r[4]],
            half: [r[5], r[6]],
            approach: [r[7], r[8]],
            area_m2: r[9],
        })
        .collect();
    Ok((seats, surfaces))
}

/// The `scene_to_nav` similarity of an opened navmap artifact.
fn read_scene_to_nav(a: &Artifact, path: &Path) -> Result<Similarity, NavError> {
    let bad = |why: String| NavError::File { path: path.into(), why };
    a.require("scene_to_nav", DType::F64, &[Some(4), Some(4)])?;
    let m: [f64; 16] = a.read_f64("scene_to_nav")?.try_into().map_err(|_| bad("scene_to_nav must be 4 x 4".into()))?;
    Similarity::from_row_major(&m).map_err(|e| bad(format!("scene_to_nav: {e}")))
}
