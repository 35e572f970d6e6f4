//! Body models: a skeleton with a skinned template mesh, and where the model has them SMPL-style shape and pose
//! blend shapes and a joint regressor. Forward kinematics and mesh LBS follow `smplx/lbs.py` (`lbs`,
//! `batch_rigid_transform`) exactly, in f64:
//!
//! ```text
//! v_shaped = v_template + shapedirs · β            J = J_regressor · v_shaped
//! v_posed  = v_shaped + posedirs · vec(R[1:] − I)  G_i = G_parent(i) · [R_i | J_i − J_parent(i)]
//! v        = Σ_k w_k (G_k · [v_posed; 1] − G_k.R · J_k) + transl,   joints = G_i.t + transl
//! ```

use glam::{DMat3, DVec3};
use gs_core::npz::{Npz, NpzError};
use std::path::Path;

pub use gs_core::motion::SMPL_JOINTS;

const HAND_FINGERS: [&str; 15] = [
    "index1", "index2", "index3", "middle1", "middle2", "middle3", "pinky1", "pinky2", "pinky3", "ring1", "ring2", "ring3", "thumb1",
    "thumb2", "thumb3",
];

/// Which family a model file belongs to (from its joint count).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BodyKind {
    Smpl,
    SmplH,
    SmplX,
    /// Any other rig (e.g. the shipped CC0 body).
    Custom,
}

/// Joint names of a model family.
pub fn joint_names(kind: BodyKind, count: usize) -> Vec<String> {
    let body = SMPL_JOINTS[..22].iter().map(|s| s.to_string());
    let hands = |side: &'static str| HAND_FINGERS.iter().map(move |f| format!("{side}_{f}"));
    match kind {
        BodyKind::Smpl => SMPL_JOINTS.iter().map(|s| s.to_string()).collect(),
        BodyKind::SmplH => body.chain(hands("left")).chain(hands("right")).collect(),
        BodyKind::SmplX => body
            .chain(["jaw", "left_eye_smplhf", "right_eye_smplhf"].iter().map(|s| s.to_string()))
            .chain(hands("left"))
            .chain(hands("right"))
            .collect(),
        BodyKind::Custom => (0..count).map(|i| format!("joint_{i}")).collect(),
    }
}

/// Why a body model could not be loaded or used.
#[derive(Debug, thiserror::Error)]
pub enum BodyError {
    #[error(transparent)]
    Npz(#[from] NpzError),
    #[error("{path}: {why}")]
    Invalid { path: String, why: String },
    #[error("pose: {0}")]
    Pose(String),
    #[error("the pose correction cannot be fitted: {0}")]
    Correction(String),
}

/// A skinned body.
#[derive(Clone, Debug)]
pub struct BodyModel {
    pub kind: BodyKind,
    pub joint_names: Vec<String>,
    /// Parent of each joint, -1 for the root; parents come before children.
    pub parents: Vec<i32>,
    pub v_template: Vec<DVec3>,
    pub faces: Vec<[u32; 3]>,
    /// `[V, J]` skin weights, row-major.
    pub weights: Vec<f64>,
    /// `[V, 3, B]` shape blend shapes and B.
    pub shapedirs: Option<(Vec<f64>, usize)>,
    /// `[V, 3, P]` pose blend shapes (P = 9·(J-1)).
    pub posedirs: Option<Vec<f64>>,
    /// `[J, V]` joint regressor; without one, `rest_joints` are fixed.
    pub j_regressor: Option<Vec<f64>>,
    /// Joints of the template (regressed from it when there is a regressor).
    pub rest_joints: Vec<DVec3>,
}

/// A pose of a body: shape coefficients, one local rotation per joint (root first) and a root translation.
#[derive(Clone, Debug, PartialEq)]
pub struct BodyPose {
    pub betas: Vec<f64>,
    pub rotations: Vec<DMat3>,
    pub translation: DVec3,
}

/// The result of posing: world joints and vertices, and each joint's world transform relative to its rest pose
/// (`x ↦ R x + t` moves a rest-pose point bound rigidly to the joint).
#[derive(Clone, Debug)]
pub struct PosedBody {
    pub joints: Vec<DVec3>,
    pub vertices: Vec<DVec3>,
    pub skinning: Vec<(DMat3, DVec3)>,
}

/// Rodrigues' formula for an axis-angle vector.
pub fn axis_angle_to_matrix(v: DVec3) -> DMat3 {
    let angle = v.length();
    if angle < 1e-12 {
        // Second-order expansion keeps tiny rotations exact to rounding.
        let k = DMat3::from_cols(DVec3::new(0.0, v.z, -v.y), DVec3::new(-v.z, 0.0, v.x), DVec3::new(v.y, -v.x, 0.0));
        return DMat3::IDENTITY + k;
    }
    let a = v / angle;
    let k = DMat3::from_cols(DVec3::new(0.0, a.z, -a.y), DVec3::new(-a.z, 0.0, a.x), DVec3::new(a.y, -a.x, 0.0));
    DMat3::IDENTITY + k * angle.sin() + k * k * (1.0 - angle.cos())
}

/// Forward kinematics of any skeleton (parents before children): for each joint, the transform `x ↦ R x + t` that
/// carries a rest-pose point rigidly attached to it into the posed world (`G_i = G_parent · [R_i | J_i − J_parent]`,
/// then `t = G_i.t − G_i.R · J_i + translation`, as `smplx.lbs.batch_rigid_transform`).
pub fn skinning_transforms(parents: &[i32], rest: &[DVec3], rotations: &[DMat3], translation: DVec3) -> Vec<(DMat3, DVec3)> {
    let n = parents.len();
    let mut global: Vec<(DMat3, DVec3)> = Vec::with_capacity(n);
    for i in 0..n {
        let p = parents[i];
        let g = if p < 0 {
            (rotations[i], rest[i])
        } else {
            let (pr, pt) = global[p as usize];
            (pr * rotations[i], pt + pr * (rest[i] - rest[p as usize]))
        };
        global.push(g);
    }
    global.iter().zip(rest).map(|((r, t), j)| (*r, *t - *r * *j + translation)).collect()
}

fn invalid(path: &Path, why: impl Into<String>) -> BodyError {
    BodyError::Invalid { path: path.display().to_string(), why: why.into() }
}

impl BodyModel {
    pub fn joint_count(&self) -> usize {
        self.parents.len()
    }

    /// The axis-aligned bounds of the template vertices, `(min, max)`.
    pub fn bounds(&self) -> (DVec3, DVec3) {
        self.v_template.iter().fold((DVec3::splat(f64::INFINITY), DVec3::splat(f64::NEG_INFINITY)), |(l, h), p| (l.min(*p), h.max(*p)))
    }

    pub fn vertex_count(&self) -> usize {
        self.v_template.len()
    }

    /// Load an official SMPL, SMPL-H or SMPL-X `.npz` (keys `v_template`, `shapedirs`, `posedirs`,
    /// `J_regressor`, `weights`, `kintree_table`, `f`; extra keys are ignored), or a body written by
    /// [`BodyModel::write_npz`] (no blend shapes or regressor, fixed rest joints `J`, optional `joint_names`).
    pub fn load_npz(path: &Path) -> Result<BodyModel, BodyError> {
        Self::from_npz(Npz::open(path)?)
    }

    /// The same as [`BodyModel::load_npz`] for an archive in memory.
    pub fn from_npz_bytes(name: &Path, bytes: Vec<u8>) -> Result<BodyModel, BodyError> {
        Self::from_npz(Npz::from_bytes(name, bytes)?)
    }

    fn from_npz(mut z: Npz) -> Result<BodyModel, BodyError> {
        let path = z.path().to_path_buf();
        let path = path.as_path();
        let (_, vt) = z.f64_array("v_template", &[None, Some(3)])?;
        let v = vt.len() / 3;
        let (wshape, weights) = z.f64_array("weights", &[Some(v), None])?;
        let j = wshape[1];
        if j == 0 {
            return Err(invalid(path, "weights has no joints"));
        }
        let kt = z.array("kintree_table")?;
        if kt.shape != [2, j] {
            return Err(invalid(path, format!("kintree_table has shape {:?}, expected [2, {j}]", kt.shape)));
        }
        let kt = kt
            .to_i64()
            .or_else(|| kt.to_f64().map(|f| f.iter().map(|&x| x as i64).collect()))
            .ok_or_else(|| invalid(path, "kintree_table is not numeric"))?;
        let parents: Vec<i32> = (0..j)
            .map(|i| {
                let p = kt[i];
                if i == 0 || p < 0 || p >= j as i64 { -1 } else { p as i32 }
            })
            .collect();
        for (i, &p) in parents.iter().enumerate().skip(1) {
            if p < 0 || p as usize >= i {
                return Err(invalid(path, format!("joint {i} has parent {p}: parents must precede their children")));
            }
        }
        let f = z.array("f")?;
        let fi = f.to_i64().ok_or_else(|| invalid(path, "f is not an integer array"))?;
        if f.shape.len() != 2 || f.shape[1] != 3 || fi.iter().any(|&x| x < 0 || x as usize >= v) {
            return Err(invalid(path, format!("f must be [F, 3] vertex indices below {v}")));
        }
        for (vi, row) in weights.chunks_exact(j).enumerate() {
            let s: f64 = row.iter().sum();
            if (s - 1.0).abs() > 1e-3 || row.iter().any(|&w| w < -1e-6) {
                return Err(invalid(path, format!("skin weights of vertex {vi} sum to {s} (or are negative)")));
            }
        }
        let j_regressor = if z.has("J_regressor") { Some(z.f64_array("J_regressor", &[Some(j), Some(v)])?.1) } else { None };
        let shapedirs = if z.has("shapedirs") {
            let (sshape, sd) = z.f64_array("shapedirs", &[Some(v), Some(3), None])?;
            Some((sd, sshape[2]))
        } else {
            None
        };
        let posedirs = if z.has("posedirs") { Some(z.f64_array("posedirs", &[Some(v), Some(3), Some(9 * (j - 1))])?.1) } else { None };
        let kind = match (j, j_regressor.is_some()) {
            (24, true) => BodyKind::Smpl,
            (52, true) => BodyKind::SmplH,
            (55, true) => BodyKind::SmplX,
            _ => BodyKind::Custom,
        };
        let mut kind = kind;
        let joint_names = if z.has("joint_names") {
            match z.array("joint_names")?.data {
                gs_core::npz::NpyData::Str(names) if names.len() == j => names,
                _ => return Err(invalid(path, format!("joint_names must hold {j} strings"))),
            }
        } else if kind == BodyKind::Custom && j == 24 {
            joint_names(BodyKind::Smpl, j)
        } else {
            joint_names(kind, j)
        };
        if kind == BodyKind::Custom && joint_names.iter().map(String::as_str).eq(SMPL_JOINTS) {
            // SMPL topology without SMPL's blend shapes (e.g. the shipped default body).
            kind = BodyKind::Smpl;
        }
        let v_template: Vec<DVec3> = vt.chunks_exact(3).map(|c| DVec3::new(c[0], c[1], c[2])).collect();
        let rest_joints = match &j_regressor {
            Some(_) => Vec::new(),
            None => {
                let (_, jt) = z
                    .f64_array("J", &[Some(j), Some(3)])
                    .map_err(|_| invalid(path, "a body without J_regressor needs rest joints `J` [J, 3]"))?;
                jt.chunks_exact(3).map(|c| DVec3::new(c[0], c[1], c[2])).collect()
            }
        };
        let mut model = BodyModel {
            kind,
            joint_names,
            parents,
            v_template,
            faces: fi.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect(),
            weights,
            shapedirs,
            posedirs,
            j_regressor,
            rest_joints,
        };
        if model.j_regressor.is_some() {
            model.rest_joints = model.regress_joints(&model.v_template);
        }
        Ok(model)
    }

    /// Write the body (template, faces, weights, parents as `kintree_table`, rest joints `J`, joint names) as a
    /// compressed `.npz` that [`BodyModel::load_npz`] and numpy read. Blend shapes are written when present.
    pub fn write_npz(&self, out: impl std::io::Write + std::io::Seek) -> std::io::Result<()> {
        use gs_core::npz::{NpyArray, NpyData, write_npz};
        let j = self.joint_count();
        let v = self.vertex_count();
        let f32s = |x: &[f64]| NpyData::F32(x.iter().map(|&a| a as f32).collect());
        let flat = |p: &[DVec3]| p.iter().flat_map(|q| q.to_array()).collect::<Vec<f64>>();
        let mut kt: Vec<i64> = self.parents.iter().map(|&p| p as i64).collect();
        kt.extend(0..j as i64);
        let mut arrays = vec![
            ("v_template", NpyArray { shape: vec![v, 3], data: f32s(&flat(&self.v_template)) }),
            (
                "f",
                NpyArray { shape: vec![self.faces.len(), 3], data: NpyData::I64(self.faces.iter().flatten().map(|&i| i as i64).collect()) },
            ),
            ("weights", NpyArray { shape: vec![v, j], data: f32s(&self.weights) }),
            ("kintree_table", NpyArray { shape: vec![2, j], data: NpyData::I64(kt) }),
            ("J", NpyArray { shape: vec![j, 3], data: f32s(&flat(&self.rest_joints)) }),
            ("joint_names", NpyArray { shape: vec![j], data: NpyData::Str(self.joint_names.clone()) }),
        ];
        if let Some((sd, b)) = &self.shapedirs {
            arrays.push(("shapedirs", NpyArray { shape: vec![v, 3, *b], data: f32s(sd) }));
        }
        if let Some(pd) = &self.posedirs {
            arrays.push(("posedirs", NpyArray { shape: vec![v, 3, 9 * (j - 1)], data: f32s(pd) }));
        }
        if let Some(jr) = &self.j_regressor {
            arrays.push(("J_regressor", NpyArray { shape: vec![j, v], data: f32s(jr) }));
        }
        write_npz(out, &arrays, true)
    }

    fn regress_joints(&self, verts: &[DVec3]) -> Vec<DVec3> {
        match &self.j_regressor {
            Some(jr) => {
                let v = verts.len();
                (0..self.joint_count())
                    .map(|k| jr[k * v..(k + 1) * v].iter().zip(verts).fold(DVec3::ZERO, |a, (w, p)| a + *p * *w))
                    .collect()
            }
            None => self.rest_joints.clone(),
        }
    }

    /// Template plus shape blend shapes.
    pub fn shaped_vertices(&self, betas: &[f64]) -> Result<Vec<DVec3>, BodyError> {
        let mut out = self.v_template.clone();
        if betas.iter().all(|&b| b == 0.0) {
            return Ok(out);
        }
        let Some((sd, b)) = &self.shapedirs else {
            return Err(BodyError::Pose("this body has no shape blend shapes, so betas must be zero".into()));
        };
        if betas.len() > *b {
            return Err(BodyError::Pose(format!("{} betas given, the model has {b} shape directions", betas.len())));
        }
        for (vi, p) in out.iter_mut().enumerate() {
            for c in 0..3 {
                let row = &sd[(vi * 3 + c) * b..(vi * 3 + c) * b + betas.len()];
                p[c] += row.iter().zip(betas).map(|(d, bt)| d * bt).sum::<f64>();
            }
        }
        Ok(out)
    }

    /// Rest joints for a shape.
    pub fn shaped_joints(&self, betas: &[f64]) -> Result<Vec<DVec3>, BodyError> {
        Ok(self.regress_joints(&self.shaped_vertices(betas)?))
    }

    /// Forward kinematics: world transforms of every joint relative to the rest pose, for rest joints `rest`.
    pub fn skinning_transforms(&self, rest: &[DVec3], rotations: &[DMat3], translation: DVec3) -> Vec<(DMat3, DVec3)> {
        skinning_transforms(&self.parents, rest, rotations, translation)
    }

    /// Pose the body: joints, skinned vertices and skinning transforms.
    pub fn pose(&self, pose: &BodyPose) -> Result<PosedBody, BodyError> {
        let j = self.joint_count();
        if pose.rotations.len() != j {
            return Err(BodyError::Pose(format!("{} joint rotations given, the body has {j} joints", pose.rotations.len())));
        }
        if !pose.translation.is_finite() || pose.betas.iter().any(|b| !b.is_finite()) || pose.rotations.iter().any(|r| !r.is_finite()) {
            return Err(BodyError::Pose("non-finite pose values".into()));
        }
        let mut verts = self.shaped_vertices(&pose.betas)?;
        let rest = self.regress_joints(&verts);
        if let Some(pd) = &self.posedirs {
            let p = 9 * (j - 1);
            let mut feature = Vec::with_capacity(p);
            for r in &pose.rotations[1..] {
                let m = *r - DMat3::IDENTITY;
                for row in 0..3 {
                    for col in 0..3 {
                        feature.push(m.col(col)[row]);
                    }
                }
            }
            for (vi, v) in verts.iter_mut().enumerate() {
                for c in 0..3 {
                    let dirs = &pd[(vi * 3 + c) * p..(vi * 3 + c + 1) * p];
                    v[c] += dirs.iter().zip(&feature).map(|(d, f)| d * f).sum::<f64>();
                }
            }
        }
        let skinning = self.skinning_transforms(&rest, &pose.rotations, pose.translation);
        let vertices = verts
            .iter()
            .enumerate()
            .map(|(vi, v)| {
                let w = &self.weights[vi * j..(vi + 1) * j];
                let (mut m, mut t) = (DMat3::ZERO, DVec3::ZERO);
                for (k, &wk) in w.iter().enumerate() {
                    if wk != 0.0 {
                        m += skinning[k].0 * wk;
                        t += skinning[k].1 * wk;
                    }
                }
                m * *v + t
            })
            .collect();
        let joints = skinning.iter().zip(&rest).map(|((r, t), jr)| *r * *jr + *t).collect();
        Ok(PosedBody { joints, vertices, skinning })
    }

    /// The default body shipped with aha: the CC0 MakeHuman base mesh in SMPL topology (see [`crate::makehuman`]),
    /// 13,380 vertices, 24 joints, metres, z up, feet on z = 0, facing -y.
    pub fn default_body() -> BodyModel {
        static BYTES: &[u8] = include_bytes!("../../../data/body/default_body.npz");
        // The file is part of the program and tested; failing to read it is a build defect, not a user error.
        #[allow(clippy::expect_used)]
        BodyModel::from_npz_bytes(Path::new("<embedded default body>"), BYTES.to_vec()).expect("the embedded default body is valid")
    }

    /// Rest pose rotations (identity for every joint).
    pub fn rest_rotations(&self) -> Vec<DMat3> {
        vec![DMat3::IDENTITY; self.joint_count()]
    }
}
