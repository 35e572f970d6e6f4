//! `motion.npz`: a skeletal motion, the file `aha motion` writes and `aha pose` / `aha refine` read.
//!
//! AMASS-style keys so numpy and AMASS tools read it: `poses` `[T, 3J]` (axis-angle, root first), `trans` `[T, 3]`
//! (root translation, added after posing as SMPL does), `betas`, `gender`, `mocap_framerate`; plus `joint_names`
//! `[J]`, `parents` `[J]`, optional `joints` `[T, J, 3]` (world joint positions), `contacts` `[T, C]` and `actions`
//! `[T]` (a label per frame, e.g. `walk`, `sit`, `stay seated`), and
//! `format` = `aha.motion`, `format_version` = 1. Plain AMASS files (no `joint_names`) are read too: their joints are
//! named by count (24 SMPL, 52 SMPL-H, 55 SMPL-X).

use crate::npz::{NpyArray, NpyData, Npz, NpzError, write_npz};
use std::path::{Path, PathBuf};

pub const MOTION_FORMAT: &str = "aha.motion";
pub const MOTION_VERSION: u32 = 1;

/// SMPL joint names (`smplx/joint_names.py` `SMPL_JOINT_NAMES`).
pub const SMPL_JOINTS: [&str; 24] = [
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
    "left_hand",
    "right_hand",
];

/// SMPL parents (`kintree_table[0]`).
pub const SMPL_PARENTS: [i32; 24] = [-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21];

/// The body joints of SMPL-X (and the first 22 of SMPL), the skeleton of DART's motion representation.
pub const BODY_JOINTS: usize = 22;

#[derive(Clone, Debug, PartialEq)]
pub struct Motion {
    pub fps: f64,
    pub joint_names: Vec<String>,
    /// Parents (-1 for the root) when the file gives them.
    pub parents: Option<Vec<i32>>,
    /// `T × J` axis-angle rotations, frame-major.
    pub poses: Vec<[f64; 3]>,
    /// `T` root translations.
    pub trans: Vec<[f64; 3]>,
    pub betas: Vec<f64>,
    pub gender: String,
    /// `T × J` world joint positions, when present.
    pub joints: Option<Vec<[f64; 3]>>,
    /// `T × C` contact labels, when present.
    pub contacts: Option<(usize, Vec<f64>)>,
    /// `T` action labels (what the body does at each frame, e.g. `walk`, `sit`), when present.
    pub actions: Option<Vec<String>>,
}

#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    #[error(transparent)]
    Npz(#[from] NpzError),
    #[error("{}: {why}", path.display())]
    Invalid { path: PathBuf, why: String },
}

/// Joint names of the SMPL family by count, for AMASS files that do not name them.
pub type NameByCount = fn(usize) -> Option<Vec<String>>;

impl Motion {
    pub fn frame_count(&self) -> usize {
        self.trans.len()
    }

    pub fn joint_count(&self) -> usize {
        self.joint_names.len()
    }

    /// Frames `start..start + n` (clamped to the motion's length), contacts included.
    pub fn slice(&self, start: usize, n: usize) -> Motion {
        let (j, end) = (self.joint_count(), (start + n).min(self.frame_count()));
        let start = start.min(end);
        Motion {
            fps: self.fps,
            joint_names: self.joint_names.clone(),
            parents: self.parents.clone(),
            poses: self.poses[start * j..end * j].to_vec(),
            trans: self.trans[start..end].to_vec(),
            betas: self.betas.clone(),
            gender: self.gender.clone(),
            joints: self.joints.as_ref().map(|v| v[start * j..end * j].to_vec()),
            contacts: self.contacts.as_ref().map(|(c, v)| (*c, v[start * c..end * c].to_vec())),
            actions: self.actions.as_ref().map(|a| a[start..end].to_vec()),
        }
    }

    /// The horizontal (x, y) bounding box of the root translations, `(min, max)`; `None` without frames.
    pub fn root_bounds_xy(&self) -> Option<([f64; 2], [f64; 2])> {
        let first = self.trans.first()?;
        let mut lo = [first[0], first[1]];
        let mut hi = lo;
        for t in &self.trans {
            for k in 0..2 {
                lo[k] = lo[k].min(t[k]);
                hi[k] = hi[k].max(t[k]);
            }
        }
        Some((lo, hi))
    }

    /// Axis-angle rotations of frame `t`.
    pub fn frame_poses(&self, t: usize) -> &[[f64; 3]] {
        let j = self.joint_count();
        &self.poses[t * j..(t + 1) * j]
    }

    /// Read a motion; `names_by_count` names the joints of files without `joint_names`.
    pub fn read(path: &Path, names_by_count: NameByCount) -> Result<Motion, MotionError> {
        let mut z = Npz::open(path)?;
        let bad = |why: String| MotionError::Invalid { path: path.to_path_buf(), why };
        if z.has("format") {
            match z.array("format")?.data {
                NpyData::Str(s) if s.first().map(String::as_str) == Some(MOTION_FORMAT) => {}
                other => return Err(bad(format!("format is {other:?}, expected `{MOTION_FORMAT}`"))),
            }
            let v = z
                .array("format_version")?
                .to_i64()
                .and_then(|v| v.first().copied())
                .ok_or_else(|| bad("format_version is not an integer".into()))?;
            if v > MOTION_VERSION as i64 {
                return Err(bad(format!("format_version {v} is newer than this program reads ({MOTION_VERSION}); upgrade aha")));
            }
        }
        let (tshape, trans) = z.f64_array("trans", &[None, Some(3)])?;
        let t = tshape[0];
        let (pshape, poses) = z.f64_array("poses", &[Some(t), None])?;
        if pshape[1] % 3 != 0 || pshape[1] == 0 {
            return Err(bad(format!("poses has {} values per frame, not a multiple of 3", pshape[1])));
        }
        let j = pshape[1] / 3;
        let joint_names = if z.has("joint_names") {
            match z.array("joint_names")?.data {
                NpyData::Str(n) if n.len() == j => n,
                _ => return Err(bad(format!("joint_names must list the {j} joints of poses"))),
            }
        } else {
            names_by_count(j).ok_or_else(|| bad(format!("{j} joints per frame and no joint_names (24, 52 or 55 are known)")))?
        };
        let parents = if z.has("parents") {
            let p = z.array("parents")?.to_i64().ok_or_else(|| bad("parents must be integers".into()))?;
            if p.len() != j {
                return Err(bad(format!("parents has {} entries for {j} joints", p.len())));
            }
            Some(p.iter().map(|&x| x as i32).collect())
        } else {
            None
        };
        let fps = if z.has("mocap_framerate") { z.f64_array("mocap_framerate", &[])?.1[0] } else { 30.0 };
        if !(fps.is_finite() && fps > 0.0) {
            return Err(bad(format!("mocap_framerate {fps} must be positive")));
        }
        let betas =
            if z.has("betas") { z.array("betas")?.to_f64().ok_or_else(|| bad("betas are not numeric".into()))? } else { Vec::new() };
        let gender = if z.has("gender") {
            match z.array("gender")?.data {
                NpyData::Str(s) => s.into_iter().next().unwrap_or_default(),
                _ => String::new(),
            }
        } else {
            "neutral".into()
        };
        let joints = if z.has("joints") { Some(triples(&z.f64_array("joints", &[Some(t), Some(j), Some(3)])?.1)) } else { None };
        let contacts = if z.has("contacts") {
            let (s, c) = z.f64_array("contacts", &[Some(t), None])?;
            Some((s[1], c))
        } else {
            None
        };
        let actions = if z.has("actions") {
            match z.array("actions")?.data {
                NpyData::Str(a) if a.len() == t => Some(a),
                _ => return Err(bad(format!("actions must hold one label per frame ({t})"))),
            }
        } else {
            None
        };
        Ok(Motion { fps, joint_names, parents, poses: triples(&poses), trans: triples(&trans), betas, gender, joints, contacts, actions })
    }

    /// Write `motion.npz` (compressed).
    pub fn write(&self, out: impl std::io::Write + std::io::Seek) -> std::io::Result<()> {
        let (t, j) = (self.frame_count(), self.joint_count());
        let f64s = |v: Vec<f64>| NpyData::F64(v);
        let flat = |v: &[[f64; 3]]| v.iter().flatten().copied().collect::<Vec<f64>>();
        let mut arrays = vec![
            ("poses", NpyArray { shape: vec![t, 3 * j], data: f64s(flat(&self.poses)) }),
            ("trans", NpyArray { shape: vec![t, 3], data: f64s(flat(&self.trans)) }),
            ("betas", NpyArray { shape: vec![self.betas.len()], data: f64s(self.betas.clone()) }),
            ("gender", NpyArray { shape: vec![], data: NpyData::Str(vec![self.gender.clone()]) }),
            ("mocap_framerate", NpyArray { shape: vec![], data: f64s(vec![self.fps]) }),
            ("joint_names", NpyArray { shape: vec![j], data: NpyData::Str(self.joint_names.clone()) }),
            ("format", NpyArray { shape: vec![], data: NpyData::Str(vec![MOTION_FORMAT.into()]) }),
            ("format_version", NpyArray { shape: vec![], data: NpyData::I64(vec![MOTION_VERSION as i64]) }),
        ];
        if let Some(p) = &self.parents {
            arrays.push(("parents", NpyArray { shape: vec![j], data: NpyData::I64(p.iter().map(|&x| x as i64).collect()) }));
        }
        if let Some(js) = &self.joints {
            arrays.push(("joints", NpyArray { shape: vec![t, j, 3], data: f64s(flat(js)) }));
        }
        if let Some((c, v)) = &self.contacts {
            arrays.push(("contacts", NpyArray { shape: vec![t, *c], data: f64s(v.clone()) }));
        }
        if let Some(a) = &self.actions {
            arrays.push(("actions", NpyArray { shape: vec![t], data: NpyData::Str(a.clone()) }));
        }
        write_npz(out, &arrays, true)
    }
}

fn triples(v: &[f64]) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}
