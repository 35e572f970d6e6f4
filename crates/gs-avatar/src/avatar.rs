//! Gaussian avatars: canonical Gaussians in a body's rest frame, each bound to up to four of its joints, stored as
//! `avatar.bin` (artifact format `aha.avatar`, version 1).
//!
//! Binding rules: `NearestFace` interpolates the skin weights barycentrically at the nearest point of the nearest
//! triangle (as Animatable Gaussians binds to the SMPL surface); `NearestVertex` copies the weights of the nearest
//! vertex (3DGS-Avatar, ExAvatar). Either way the four largest weights are kept and renormalised.

use crate::body::skinning_transforms;
use crate::body::{BodyError, BodyModel};
use crate::correction::PoseCorrection;
use crate::lbs::{SkinBinding, pose_gaussians};
use crate::parts::ContactPart;
use glam::{DMat3, DQuat, DVec3};
use gs_core::artifact::{Artifact, ArtifactError, ArtifactMeta, ArtifactProblem, ArtifactWriter, DType};
use gs_core::track::TrackFrame;
use gs_core::{GaussianCloud, sh};
use kiddo::{ImmutableKdTree, SquaredEuclidean};
use std::num::NonZero;
use std::path::Path;

pub const AVATAR_FORMAT: &str = "aha.avatar";
/// Version 2 adds the per-Gaussian contact parts (`contact_parts`); version 1 files still read (without them).
pub const AVATAR_VERSION: u32 = 2;

/// How a canonical Gaussian gets its skin weights.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::ValueEnum))]
pub enum BindingRule {
    /// Barycentric interpolation at the nearest point of the nearest triangle.
    #[cfg_attr(feature = "clap", value(name = "face"))]
    NearestFace,
    /// The nearest vertex's weights.
    #[cfg_attr(feature = "clap", value(name = "vertex"))]
    NearestVertex,
}

/// Canonical Gaussians bound to a skeleton.
#[derive(Clone, Debug)]
pub struct Avatar {
    pub gaussians: GaussianCloud,
    pub skin: Vec<SkinBinding>,
    pub joint_names: Vec<String>,
    pub parents: Vec<i32>,
    pub rest_joints: Vec<DVec3>,
    /// Optional pose-dependent correction of the canonical centres.
    pub correction: Option<PoseCorrection>,
    /// When the canonical Gaussians are not in the rest pose (e.g. an imported "da-pose" avatar): per joint, the
    /// transform from the canonical pose back to the rest pose, applied before the joint's rest-to-posed transform.
    pub inverse_bind: Option<Vec<(DMat3, DVec3)>>,
    /// The contact part of each Gaussian ([`crate::parts`]), chosen on the body and lifted to the Gaussians when
    /// the avatar was built; `None` for avatars without a body mesh or read from version 1 files (see
    /// [`Avatar::contact_parts`]).
    pub parts: Option<Vec<Option<ContactPart>>>,
}

/// Closest point on triangle `abc` to `p` (Ericson, Real-Time Collision Detection §5.1.5): barycentric weights.
pub fn closest_on_triangle(p: DVec3, a: DVec3, b: DVec3, c: DVec3) -> [f64; 3] {
    let (ab, ac, ap) = (b - a, c - a, p - a);
    let (d1, d2) = (ab.dot(ap), ac.dot(ap));
    if d1 <= 0.0 && d2 <= 0.0 {
        return [1.0, 0.0, 0.0];
    }
    let bp = p - b;
    let (d3, d4) = (ab.dot(bp), ac.dot(bp));
    if d3 >= 0.0 && d4 <= d3 {
        return [0.0, 1.0, 0.0];
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return [1.0 - v, v, 0.0];
    }
    let cp = p - c;
    let (d5, d6) = (ab.dot(cp), ac.dot(cp));
    if d6 >= 0.0 && d5 <= d6 {
        return [0.0, 0.0, 1.0];
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return [1.0 - w, 0.0, w];
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && (d4 - d3) >= 0.0 && (d5 - d6) >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return [0.0, 1.0 - w, w];
    }
    let denom = 1.0 / (va + vb + vc);
    let (v, w) = (vb * denom, vc * denom);
    [1.0 - v - w, v, w]
}

/// Skin weights (dense, per joint) of the body at arbitrary points, by `rule`.
pub fn weights_at(body: &BodyModel, points: &[DVec3], rule: BindingRule) -> Result<Vec<Vec<f64>>, BodyError> {
    let j = body.joint_count();
    let verts: Vec<[f64; 3]> = body.v_template.iter().map(|v| v.to_array()).collect();
    let tree: ImmutableKdTree<f64, 3> =
        ImmutableKdTree::new_from_slice(&verts).map_err(|e| BodyError::Pose(format!("cannot index the body's vertices: {e}")))?;
    let mut incident: Vec<Vec<u32>> = vec![Vec::new(); verts.len()];
    for (fi, f) in body.faces.iter().enumerate() {
        for &v in f {
            incident[v as usize].push(fi as u32);
        }
    }
    let k = NonZero::new(12usize).unwrap_or(NonZero::<usize>::MIN);
    Ok(points
        .iter()
        .map(|p| {
            let row = |v: usize| &body.weights[v * j..(v + 1) * j];
            match rule {
                BindingRule::NearestVertex => {
                    let n = tree.query(&p.to_array()).nearest_one::<SquaredEuclidean<f64>>().execute();
                    row(n.item as usize).to_vec()
                }
                BindingRule::NearestFace => {
                    let near = tree.query(&p.to_array()).nearest_n::<SquaredEuclidean<f64>>(k).execute();
                    let mut best = (f64::INFINITY, 0usize, [1.0, 0.0, 0.0]);
                    for n in &near {
                        for &fi in &incident[n.item as usize] {
                            let f = body.faces[fi as usize];
                            let [a, b, c] = f.map(|v| body.v_template[v as usize]);
                            let bary = closest_on_triangle(*p, a, b, c);
                            let q = a * bary[0] + b * bary[1] + c * bary[2];
                            let d = (q - *p).length_squared();
                            if d < best.0 {
                                best = (d, fi as usize, bary);
                            }
                        }
                    }
                    if best.0.is_infinite() {
                        // A vertex without faces: fall back to its own weights.
                        return near.first().map_or(vec![0.0; j], |n| row(n.item as usize).to_vec());
                    }
                    let f = body.faces[best.1];
                    (0..j).map(|k| (0..3).map(|c| best.2[c] * row(f[c] as usize)[k]).sum()).collect()
                }
            }
        })
        .collect())
}

impl Avatar {
    /// Bind canonical Gaussians (already in the body's rest frame) to the body.
    pub fn bind(gaussians: GaussianCloud, body: &BodyModel, rule: BindingRule) -> Result<Avatar, BodyError> {
        let pts: Vec<DVec3> = gaussians.positions.iter().map(|p| DVec3::from(p.map(f64::from))).collect();
        let skin = weights_at(body, &pts, rule)?.iter().map(|w| SkinBinding::from_dense(w)).collect();
        let parts = crate::parts::lift_parts(body, &gaussians.positions);
        Ok(Avatar {
            gaussians,
            skin,
            joint_names: body.joint_names.clone(),
            parents: body.parents.clone(),
            rest_joints: body.rest_joints.clone(),
            correction: None,
            inverse_bind: None,
            parts,
        })
    }

    pub fn len(&self) -> usize {
        self.gaussians.len()
    }

    pub fn is_empty(&self) -> bool {
        self.gaussians.is_empty()
    }

    /// The contact part of each Gaussian: the stored parts, or — for avatars without them — the rules of
    /// [`crate::parts`] applied to the canonical Gaussians themselves (outward from the nearest bone, weights from
    /// the skin binding). `None` when the skeleton lacks the joints the rules need.
    pub fn contact_parts(&self) -> Option<Vec<Option<ContactPart>>> {
        if let Some(p) = &self.parts {
            return Some(p.clone());
        }
        let j = self.parents.len();
        let mut dense = vec![0.0f64; self.len() * j];
        for (i, s) in self.skin.iter().enumerate() {
            for (k, w) in s.joints.iter().zip(s.weights) {
                dense[i * j + *k as usize] += w as f64;
            }
        }
        let positions: Vec<DVec3> = self.gaussians.positions.iter().map(|p| DVec3::from(p.map(f64::from))).collect();
        crate::parts::gaussian_parts(&self.joint_names, &self.parents, &self.rest_joints, &positions, &dense)
    }

    /// Pose from local joint rotations and a root translation: the pose-dependent correction (if any) moves the
    /// canonical centres, then LBS.
    pub fn pose_with(&self, rotations: &[DMat3], translation: DVec3) -> TrackFrame {
        let transforms = skinning_transforms(&self.parents, &self.rest_joints, rotations, translation);
        match &self.correction {
            Some(c) => {
                let corrected: Vec<[f32; 3]> = self
                    .gaussians
                    .positions
                    .iter()
                    .zip(c.offsets_for(rotations))
                    .map(|(p, o)| [p[0] + o.x as f32, p[1] + o.y as f32, p[2] + o.z as f32])
                    .collect();
                let transforms = self.canonical_transforms(&transforms);
                let n = self.len();
                let mut f = TrackFrame { means: vec![[0.0; 3]; n], rotations: vec![[0.0; 4]; n], log_scales: vec![[0.0; 3]; n] };
                let g = &self.gaussians;
                pose_gaussians(
                    &corrected,
                    &g.rotations,
                    &g.log_scales,
                    &self.skin,
                    &transforms,
                    &mut f.means,
                    &mut f.rotations,
                    &mut f.log_scales,
                );
                f
            }
            None => self.pose(&transforms),
        }
    }

    /// Joint transforms that act on the canonical Gaussians: rest-to-posed, after canonical-to-rest when the avatar
    /// has inverse bind transforms.
    fn canonical_transforms(&self, transforms: &[(DMat3, DVec3)]) -> Vec<(DMat3, DVec3)> {
        match &self.inverse_bind {
            Some(ib) => transforms.iter().zip(ib).map(|((r, t), (ri, ti))| (*r * *ri, *r * *ti + *t)).collect(),
            None => transforms.to_vec(),
        }
    }

    /// Each Gaussian's blended affine LBS map `(A, t)` for the given joint transforms.
    pub fn blended_maps(&self, transforms: &[(DMat3, DVec3)]) -> Vec<(DMat3, DVec3)> {
        let transforms = self.canonical_transforms(transforms);
        self.skin.iter().map(|b| crate::lbs::blend(b, &transforms)).collect()
    }

    /// Pose with per-joint rest-to-posed transforms (from [`BodyModel::skinning_transforms`]); no correction.
    pub fn pose(&self, transforms: &[(DMat3, DVec3)]) -> TrackFrame {
        let mut f = TrackFrame::default();
        self.pose_into(transforms, &mut f);
        f
    }

    /// [`Avatar::pose`] into an existing frame, reusing its buffers (for long sequences).
    pub fn pose_into(&self, transforms: &[(DMat3, DVec3)], f: &mut TrackFrame) {
        let transforms = &self.canonical_transforms(transforms);
        let n = self.len();
        f.means.resize(n, [0.0; 3]);
        f.rotations.resize(n, [0.0; 4]);
        f.log_scales.resize(n, [0.0; 3]);
        let g = &self.gaussians;
        pose_gaussians(
            &g.positions,
            &g.rotations,
            &g.log_scales,
            &self.skin,
            transforms,
            &mut f.means,
            &mut f.rotations,
            &mut f.log_scales,
        );
    }

    /// Write `avatar.bin`, recording the content hashes of `inputs`.
    pub fn write(&self, path: &Path, inputs: &[&Path]) -> Result<(), ArtifactError> {
        let mut meta = ArtifactMeta::new(AVATAR_FORMAT, AVATAR_VERSION);
        for i in inputs {
            meta.input(i)?;
        }
        let g = &self.gaussians;
        let n = g.len();
        let j = self.parents.len();
        meta.set("gaussian_count", n).set("joint_count", j).set("sh_degree", g.sh_degree);
        meta.set("joint_names", serde_json::Value::from(self.joint_names.clone()));
        let mut w = ArtifactWriter::with_meta(meta);
        let k = sh::coeff_count(g.sh_degree);
        w.f32("sh", &[n, k, 3], &g.sh)
            .f32("opacity_logits", &[n], &g.opacity_logits)
            .f32("means", &[n, 3], g.positions.as_flattened())
            .f32("rotations", &[n, 4], g.rotations.as_flattened())
            .f32("log_scales", &[n, 3], g.log_scales.as_flattened())
            .u32("skin_joints", &[n, 4], &self.skin.iter().flat_map(|s| s.joints.map(u32::from)).collect::<Vec<_>>())
            .f32("skin_weights", &[n, 4], &self.skin.iter().flat_map(|s| s.weights).collect::<Vec<_>>())
            .i32("parents", &[j], &self.parents)
            .f64("rest_joints", &[j, 3], &self.rest_joints.iter().flat_map(|p| p.to_array()).collect::<Vec<_>>());
        if let Some(ib) = &self.inverse_bind {
            let flat: Vec<f64> = ib
                .iter()
                .flat_map(|(r, t)| {
                    [
                        r.x_axis.x, r.y_axis.x, r.z_axis.x, t.x, r.x_axis.y, r.y_axis.y, r.z_axis.y, t.y, r.x_axis.z, r.y_axis.z,
                        r.z_axis.z, t.z, 0.0, 0.0, 0.0, 1.0,
                    ]
                })
                .collect();
            w.f64("inverse_bind", &[j, 4, 4], &flat);
        }
        if let Some(parts) = &self.parts {
            w.u8("contact_parts", &[n], &parts.iter().map(|p| p.map_or(0, ContactPart::code)).collect::<Vec<_>>());
        }
        if let Some(c) = &self.correction {
            let (k, d) = (c.components(), c.mean.len());
            w.meta.set("pose_correction_components", k);
            w.f64("pc_mean", &[d], &c.mean)
                .f64("pc_components", &[k, d], &c.components)
                .f64("pc_sigma", &[k], &c.sigma)
                .f64("pc_bias", &[n, 3], &c.bias)
                .f64("pc_offsets", &[k, n, 3], &c.offsets);
        }
        w.write(path)
    }

    /// Read `avatar.bin`, validating shapes, joint indices and weights.
    pub fn read(path: &Path) -> Result<Avatar, ArtifactError> {
        let a = Artifact::open_as(path, AVATAR_FORMAT, AVATAR_VERSION)?;
        let n: usize = a.meta_parse("gaussian_count")?;
        let j: usize = a.meta_parse("joint_count")?;
        let degree: u8 = a.meta_parse("sh_degree")?;
        let bad = |why: String| a.err(ArtifactProblem::Metadata(why));
        if degree > 3 || j == 0 || j > u16::MAX as usize {
            return Err(bad(format!("sh_degree {degree} / joint_count {j} out of range")));
        }
        let names: Vec<String> = a
            .metadata
            .get("joint_names")
            .and_then(|s| serde_json::from_str(s).ok())
            .filter(|v: &Vec<String>| v.len() == j)
            .ok_or_else(|| bad(format!("joint_names must list {j} names")))?;
        let k = sh::coeff_count(degree);
        a.require("sh", DType::F32, &[Some(n), Some(k), Some(3)])?;
        a.require("skin_joints", DType::U32, &[Some(n), Some(4)])?;
        a.require("skin_weights", DType::F32, &[Some(n), Some(4)])?;
        a.require("parents", DType::I32, &[Some(j)])?;
        a.require("rest_joints", DType::F64, &[Some(j), Some(3)])?;
        let triples = |v: Vec<f32>| v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect::<Vec<_>>();
        a.require("means", DType::F32, &[Some(n), Some(3)])?;
        a.require("rotations", DType::F32, &[Some(n), Some(4)])?;
        a.require("log_scales", DType::F32, &[Some(n), Some(3)])?;
        let gaussians = GaussianCloud {
            positions: triples(a.read_f32("means")?),
            rotations: a.read_f32("rotations")?.chunks_exact(4).map(|c| [c[0], c[1], c[2], c[3]]).collect(),
            log_scales: triples(a.read_f32("log_scales")?),
            opacity_logits: a.read_f32("opacity_logits")?,
            sh: a.read_f32("sh")?,
            sh_degree: degree,
        };
        if !gaussians.invalid_entries().is_empty() {
            return Err(bad(format!("{} Gaussians hold non-finite values", gaussians.invalid_entries().len())));
        }
        let joints = a.read_u32("skin_joints")?;
        let weights = a.read_f32("skin_weights")?;
        let mut skin = Vec::with_capacity(n);
        for i in 0..n {
            let js = [0, 1, 2, 3].map(|s| joints[i * 4 + s]);
            let ws = [0, 1, 2, 3].map(|s| weights[i * 4 + s]);
            if js.iter().any(|&x| x as usize >= j)
                || ws.iter().any(|w| !w.is_finite() || *w < 0.0)
                || (ws.iter().sum::<f32>() - 1.0).abs() > 1e-3
            {
                return Err(bad(format!("Gaussian {i}: skin joints {js:?} / weights {ws:?} are invalid")));
            }
            skin.push(SkinBinding { joints: js.map(|x| x as u16), weights: ws });
        }
        let parents = a.read_i32("parents")?;
        if parents.iter().enumerate().any(|(i, &p)| (i == 0 && p != -1) || (i > 0 && (p < 0 || p as usize >= i))) {
            return Err(bad("parents must have the root first and precede their children".into()));
        }
        let rest_joints = a.read_f64("rest_joints")?.chunks_exact(3).map(|c| DVec3::new(c[0], c[1], c[2])).collect();
        let correction = if a.tensors.contains_key("pc_mean") {
            let k: usize = a.meta_parse("pose_correction_components")?;
            let d = 9 * (j - 1);
            a.require("pc_mean", DType::F64, &[Some(d)])?;
            a.require("pc_components", DType::F64, &[Some(k), Some(d)])?;
            a.require("pc_sigma", DType::F64, &[Some(k)])?;
            a.require("pc_bias", DType::F64, &[Some(n), Some(3)])?;
            a.require("pc_offsets", DType::F64, &[Some(k), Some(n), Some(3)])?;
            let c = PoseCorrection {
                mean: a.read_f64("pc_mean")?,
                components: a.read_f64("pc_components")?,
                sigma: a.read_f64("pc_sigma")?,
                bias: a.read_f64("pc_bias")?,
                offsets: a.read_f64("pc_offsets")?,
            };
            let finite = [&c.mean, &c.components, &c.sigma, &c.bias, &c.offsets].iter().all(|v| v.iter().all(|x| x.is_finite()));
            if !finite || c.sigma.iter().any(|s| *s <= 0.0) {
                return Err(bad("the pose correction holds non-finite values or non-positive sigmas".into()));
            }
            Some(c)
        } else {
            None
        };
        let inverse_bind = if a.tensors.contains_key("inverse_bind") {
            a.require("inverse_bind", DType::F64, &[Some(j), Some(4), Some(4)])?;
            let m = a.read_f64("inverse_bind")?;
            if m.iter().any(|v| !v.is_finite()) {
                return Err(bad("inverse_bind holds non-finite values".into()));
            }
            Some(matrices_to_transforms(&m, j))
        } else {
            None
        };
        let parts = if a.tensors.contains_key("contact_parts") {
            a.require("contact_parts", DType::U8, &[Some(n)])?;
            let codes = a.read_u8("contact_parts")?;
            if let Some(c) = codes.iter().find(|&&c| c as usize > crate::parts::PARTS.len()) {
                return Err(bad(format!("contact_parts holds the code {c}; the parts are 0 (none) to {}", crate::parts::PARTS.len())));
            }
            Some(codes.into_iter().map(ContactPart::from_code).collect())
        } else {
            None
        };
        Ok(Avatar { gaussians, skin, joint_names: names, parents, rest_joints, correction, inverse_bind, parts })
    }
}

/// Body regions of the default avatar and their colours (linear RGB in [0, 1]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Region {
    Skin,
    Hair,
    Shirt,
    Trousers,
    Shoes,
}

impl Region {
    pub fn colour(self) -> [f32; 3] {
        match self {
            Region::Skin => [0.80, 0.60, 0.48],
            Region::Hair => [0.18, 0.11, 0.07],
            Region::Shirt => [0.16, 0.36, 0.70],
            Region::Trousers => [0.20, 0.21, 0.27],
            Region::Shoes => [0.08, 0.08, 0.09],
        }
    }
}

/// The region of a surface point of an SMPL-topology body, from its dominant joint (and, on the head, its place).
pub fn region_of(body: &BodyModel, p: DVec3, weights: &[f64]) -> Region {
    let top = (0..weights.len()).max_by(|&a, &b| weights[a].total_cmp(&weights[b])).unwrap_or(0);
    let name = body.joint_names.get(top).map(String::as_str).unwrap_or("");
    match name {
        "head" => {
            let h = body.rest_joints[top];
            // Hair on the crown and the back of the head; the face (towards -y) stays skin.
            if p.z > h.z + 0.06 || (p.y > h.y + 0.01 && p.z > h.z - 0.04) { Region::Hair } else { Region::Skin }
        }
        "neck" | "left_elbow" | "right_elbow" | "left_wrist" | "right_wrist" | "left_hand" | "right_hand" => Region::Skin,
        "spine1" | "spine2" | "spine3" | "left_collar" | "right_collar" | "left_shoulder" | "right_shoulder" => Region::Shirt,
        "pelvis" | "left_hip" | "right_hip" | "left_knee" | "right_knee" => Region::Trousers,
        "left_ankle" | "right_ankle" | "left_foot" | "right_foot" => Region::Shoes,
        _ => Region::Skin,
    }
}

/// The default avatar: `count` flat Gaussian discs sampled uniformly (by area, seeded) over the body's surface, in
/// the tangent plane, sized so neighbouring discs overlap, coloured by body region, bound by `NearestFace` at their
/// exact sample points.
pub fn default_avatar(body: &BodyModel, count: usize, seed: u64) -> Result<Avatar, BodyError> {
    if count == 0 || body.faces.is_empty() {
        return Err(BodyError::Pose("the default avatar needs a body with faces and at least one Gaussian".into()));
    }
    let tri = |f: &[u32; 3]| f.map(|v| body.v_template[v as usize]);
    let areas: Vec<f64> = body
        .faces
        .iter()
        .map(|f| {
            let [a, b, c] = tri(f);
            0.5 * (b - a).cross(c - a).length()
        })
        .collect();
    let total: f64 = areas.iter().sum();
    let mut cumulative = Vec::with_capacity(areas.len());
    let mut acc = 0.0;
    for a in &areas {
        acc += a;
        cumulative.push(acc / total);
    }
    let mut state = seed ^ 0x9e37_79b9_7f4a_7c15;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    // Mean spacing of the samples; random samples clump, so discs of σ = 0.9·spacing are needed to leave no holes
    // (tested: none at 1080p from 2 m).
    let spacing = (total / count as f64).sqrt();
    let sigma = 0.9 * spacing;
    let j = body.joint_count();
    let mut cloud = GaussianCloud::with_capacity(count, 0);
    let mut skin = Vec::with_capacity(count);
    for _ in 0..count {
        let u = rnd();
        let fi = cumulative.partition_point(|&c| c < u).min(body.faces.len() - 1);
        let f = body.faces[fi];
        let [a, b, c] = tri(&f);
        let (mut r1, mut r2) = (rnd(), rnd());
        if r1 + r2 > 1.0 {
            (r1, r2) = (1.0 - r1, 1.0 - r2);
        }
        let bary = [1.0 - r1 - r2, r1, r2];
        let p = a * bary[0] + b * bary[1] + c * bary[2];
        let n = (b - a).cross(c - a).normalize_or(DVec3::Z);
        let t1 = (b - a).normalize_or(n.any_orthonormal_vector());
        let t2 = n.cross(t1);
        let q = DQuat::from_mat3(&DMat3::from_cols(t1, t2, n)).normalize();
        let w: Vec<f64> = (0..j).map(|k| (0..3).map(|c| bary[c] * body.weights[f[c] as usize * j + k]).sum()).collect();
        let colour = region_of(body, p, &w).colour();
        // A little deterministic variation so surfaces read as cloth and skin rather than flat paint.
        let jitter = (rnd() as f32 - 0.5) * 0.06;
        let dc = colour.map(|c| sh::colour_to_dc((c + jitter).clamp(0.0, 1.0)));
        cloud.push(
            p.as_vec3().to_array(),
            [q.w as f32, q.x as f32, q.y as f32, q.z as f32],
            [sigma.ln() as f32, sigma.ln() as f32, (0.15 * sigma).ln() as f32],
            gs_core::cloud::logit(0.95, 1e-6),
            &dc,
        );
        skin.push(SkinBinding::from_dense(&w));
    }
    let parts = crate::parts::lift_parts(body, &cloud.positions);
    Ok(Avatar {
        gaussians: cloud,
        skin,
        joint_names: body.joint_names.clone(),
        parents: body.parents.clone(),
        rest_joints: body.rest_joints.clone(),
        correction: None,
        inverse_bind: None,
        parts,
    })
}

/// Row-major 4x4 matrices `[J, 4, 4]` as affine transforms.
pub(crate) fn matrices_to_transforms(m: &[f64], j: usize) -> Vec<(DMat3, DVec3)> {
    (0..j)
        .map(|b| {
            let m = &m[b * 16..(b + 1) * 16];
            let r = DMat3::from_cols(DVec3::new(m[0], m[4], m[8]), DVec3::new(m[1], m[5], m[9]), DVec3::new(m[2], m[6], m[10]));
            (r, DVec3::new(m[3], m[7], m[11]))
        })
        .collect()
}
