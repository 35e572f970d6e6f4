//! The default body: the CC0 MakeHuman base mesh with its CMU-MotionBuilder rig (`base.obj`, `rig.cmu_mb.json`,
//! `weights.cmu_mb.json`, as shipped by MakeHuman / MPFB2 and the `anny` package), converted to the SMPL joint
//! topology (24 joints, SMPL names and parent order), metres, z up, feet on z = 0.
//!
//! Frames: the mesh is Y-up in decimetres; we use Blender's z-up metres, `(x, y, z) = (x, −z, y)_mesh / 10` (the
//! rig's frame). Joint centres are the centres of the mesh's helper cubes that the rig names (MakeHuman's `CUBE`
//! strategy). In that frame the body faces −y with its left side on +x, which is how an
//! SMPL body stands in AMASS's z-up world, so no further rotation is needed; the whole body is lifted so the lowest
//! vertex is at z = 0. Only the `body` group of the mesh is kept (helper geometry — tights, hair, eyes, joint cubes —
//! is dropped) and quads are split into triangles. The rest pose is MakeHuman's A-pose (arms about 45° down).
//!
//! Joints (SMPL ← CMU bone head): each SMPL joint sits at the head of the CMU bone that rotates the same body
//! segment, and each CMU bone's skin weights go to that SMPL joint. Bones SMPL lacks are merged into the SMPL joint
//! whose segment they belong to: `LHipJoint`/`RHipJoint` (pelvis-to-hip links, heads at the pelvis) into `pelvis`;
//! `Neck1` into `neck`; `LeftFingerBase` (palm) into `left_wrist`; `LThumb` and `LeftHandFinger1` (fingers) into
//! `left_hand`, which is placed at the head of `LeftHandFinger1`, the knuckle line; the same on the right.

use crate::body::{BodyError, BodyKind, BodyModel, SMPL_JOINTS};
use glam::DVec3;
use serde_json::Value;
use std::path::Path;

/// For each SMPL joint: the CMU bone whose head places it, and every CMU bone whose weights it takes.
pub const SMPL_FROM_CMU: [(&str, &str, &[&str]); 24] = [
    ("pelvis", "Hips", &["Hips", "LHipJoint", "RHipJoint"]),
    ("left_hip", "LeftUpLeg", &["LeftUpLeg"]),
    ("right_hip", "RightUpLeg", &["RightUpLeg"]),
    ("spine1", "LowerBack", &["LowerBack"]),
    ("left_knee", "LeftLeg", &["LeftLeg"]),
    ("right_knee", "RightLeg", &["RightLeg"]),
    ("spine2", "Spine", &["Spine"]),
    ("left_ankle", "LeftFoot", &["LeftFoot"]),
    ("right_ankle", "RightFoot", &["RightFoot"]),
    ("spine3", "Spine1", &["Spine1"]),
    ("left_foot", "LeftToeBase", &["LeftToeBase"]),
    ("right_foot", "RightToeBase", &["RightToeBase"]),
    ("neck", "Neck", &["Neck", "Neck1"]),
    ("left_collar", "LeftShoulder", &["LeftShoulder"]),
    ("right_collar", "RightShoulder", &["RightShoulder"]),
    ("head", "Head", &["Head"]),
    ("left_shoulder", "LeftArm", &["LeftArm"]),
    ("right_shoulder", "RightArm", &["RightArm"]),
    ("left_elbow", "LeftForeArm", &["LeftForeArm"]),
    ("right_elbow", "RightForeArm", &["RightForeArm"]),
    ("left_wrist", "LeftHand", &["LeftHand", "LeftFingerBase"]),
    ("right_wrist", "RightHand", &["RightHand", "RightFingerBase"]),
    ("left_hand", "LeftHandFinger1", &["LeftHandFinger1", "LThumb"]),
    ("right_hand", "RightHandFinger1", &["RightHandFinger1", "RThumb"]),
];

pub use gs_core::motion::SMPL_PARENTS;

fn bad(path: &Path, why: impl Into<String>) -> BodyError {
    BodyError::Invalid { path: path.display().to_string(), why: why.into() }
}

/// A parsed Wavefront OBJ: vertices and, per group, faces as vertex-index polygons.
struct Obj {
    vertices: Vec<DVec3>,
    faces: Vec<(String, Vec<usize>)>,
}

fn parse_obj(path: &Path, text: &str) -> Result<Obj, BodyError> {
    let mut vertices = Vec::new();
    let mut faces = Vec::new();
    let mut group = String::from("default");
    for (no, line) in text.lines().enumerate() {
        let mut w = line.split_whitespace();
        match w.next() {
            Some("v") => {
                let c: Vec<f64> = w
                    .take(3)
                    .map(|t| t.parse::<f64>())
                    .collect::<Result<_, _>>()
                    .map_err(|_| bad(path, format!("line {}: bad vertex", no + 1)))?;
                if c.len() != 3 || c.iter().any(|x| !x.is_finite()) {
                    return Err(bad(path, format!("line {}: a vertex needs three finite numbers", no + 1)));
                }
                vertices.push(DVec3::new(c[0], c[1], c[2]));
            }
            Some("g") => group = w.next().unwrap_or("default").to_string(),
            Some("f") => {
                let idx: Vec<usize> = w
                    .map(|t| t.split('/').next().and_then(|i| i.parse::<i64>().ok()))
                    .map(|i| match i {
                        Some(i) if i > 0 && (i as usize) <= vertices.len() => Ok(i as usize - 1),
                        Some(i) if i < 0 && (-i as usize) <= vertices.len() => Ok(vertices.len() - (-i) as usize),
                        _ => Err(bad(path, format!("line {}: bad face index", no + 1))),
                    })
                    .collect::<Result<_, _>>()?;
                if idx.len() < 3 {
                    return Err(bad(path, format!("line {}: a face needs at least three vertices", no + 1)));
                }
                faces.push((group.clone(), idx));
            }
            _ => {}
        }
    }
    Ok(Obj { vertices, faces })
}

/// Build the SMPL-topology default body from the MakeHuman files.
pub fn body_from_makehuman(obj_path: &Path, rig_path: &Path, weights_path: &Path) -> Result<BodyModel, BodyError> {
    let read = |p: &Path| std::fs::read_to_string(p).map_err(|e| bad(p, e.to_string()));
    let obj = parse_obj(obj_path, &read(obj_path)?)?;
    let rig: Value = serde_json::from_str(&read(rig_path)?).map_err(|e| bad(rig_path, e.to_string()))?;
    let weights: Value = serde_json::from_str(&read(weights_path)?).map_err(|e| bad(weights_path, e.to_string()))?;
    let weights = weights.get("weights").and_then(Value::as_object).ok_or_else(|| bad(weights_path, "no `weights` object"))?;

    // Keep the body surface only, re-indexed in original order.
    let mut keep = vec![usize::MAX; obj.vertices.len()];
    let body_faces: Vec<&Vec<usize>> = obj.faces.iter().filter(|(g, _)| g == "body").map(|(_, f)| f).collect();
    if body_faces.is_empty() {
        return Err(bad(obj_path, "no `body` group"));
    }
    for f in &body_faces {
        for &v in f.iter() {
            keep[v] = 0;
        }
    }
    let mut next = 0;
    for k in keep.iter_mut() {
        if *k == 0 {
            *k = next;
            next += 1;
        }
    }
    let to_z_up = |p: DVec3| DVec3::new(p.x, -p.z, p.y) / 10.0;
    let mut v_template: Vec<DVec3> = obj.vertices.iter().zip(&keep).filter(|(_, k)| **k != usize::MAX).map(|(p, _)| to_z_up(*p)).collect();
    let keep_ref = &keep;
    let faces: Vec<[u32; 3]> = body_faces
        .iter()
        .flat_map(|f| (1..f.len() - 1).map(move |i| [keep_ref[f[0]] as u32, keep_ref[f[i]] as u32, keep_ref[f[i + 1]] as u32]))
        .collect();
    let lift = -v_template.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    for p in &mut v_template {
        p.z += lift;
    }

    // MakeHuman places a joint at the centre of its helper cube (`strategy: CUBE`): the mean of the vertices of the
    // OBJ group `cube_name`. The rig's `default_position`s belong to a differently proportioned default character
    // (the ankles and hands would fall outside this mesh), so they are used only for bones without a cube.
    let mut cube_vertices: std::collections::HashMap<&str, std::collections::BTreeSet<usize>> = std::collections::HashMap::new();
    for (g, f) in &obj.faces {
        if g.starts_with("joint-") {
            cube_vertices.entry(g.as_str()).or_default().extend(f.iter().copied());
        }
    }
    let bone_head = |name: &str| -> Result<DVec3, BodyError> {
        let head = rig.get(name).and_then(|b| b.get("head")).ok_or_else(|| bad(rig_path, format!("no bone `{name}`")))?;
        if let Some(cube) = head.get("cube_name").and_then(Value::as_str).and_then(|c| cube_vertices.get(c)) {
            let sum = cube.iter().fold(DVec3::ZERO, |a, &v| a + to_z_up(obj.vertices[v]));
            return Ok(sum / cube.len() as f64 + DVec3::new(0.0, 0.0, lift));
        }
        let c: Vec<f64> = head
            .get("default_position")
            .and_then(Value::as_array)
            .map(|a| a.iter().filter_map(Value::as_f64).collect())
            .unwrap_or_default();
        if c.len() != 3 {
            return Err(bad(rig_path, format!("bone `{name}` has neither a helper cube in the mesh nor a head position")));
        }
        Ok(DVec3::new(c[0], c[1], c[2] + lift))
    };
    let rest_joints = SMPL_FROM_CMU.iter().map(|(_, bone, _)| bone_head(bone)).collect::<Result<Vec<_>, _>>()?;

    let v = v_template.len();
    let mut dense = vec![0.0f64; v * 24];
    let mut used = std::collections::BTreeSet::new();
    for (j, (_, _, bones)) in SMPL_FROM_CMU.iter().enumerate() {
        for bone in bones.iter() {
            let list =
                weights.get(*bone).and_then(Value::as_array).ok_or_else(|| bad(weights_path, format!("no weights for bone `{bone}`")))?;
            used.insert(bone.to_string());
            for pair in list {
                let (Some(vi), Some(w)) = (pair.get(0).and_then(Value::as_u64), pair.get(1).and_then(Value::as_f64)) else {
                    return Err(bad(weights_path, format!("bone `{bone}`: entries must be [vertex, weight]")));
                };
                let vi = vi as usize;
                if vi >= keep.len() {
                    return Err(bad(weights_path, format!("bone `{bone}`: vertex {vi} is past the mesh's {}", keep.len())));
                }
                if keep[vi] != usize::MAX {
                    dense[keep[vi] * 24 + j] += w;
                }
            }
        }
    }
    let unmapped: Vec<&String> = weights.keys().filter(|k| !used.contains(*k)).collect();
    if !unmapped.is_empty() {
        return Err(bad(weights_path, format!("bones without an SMPL joint: {unmapped:?}")));
    }
    for (vi, row) in dense.chunks_exact_mut(24).enumerate() {
        let s: f64 = row.iter().sum();
        if s <= 0.0 {
            return Err(bad(weights_path, format!("body vertex {vi} has no skin weight")));
        }
        row.iter_mut().for_each(|w| *w /= s);
    }
    Ok(BodyModel {
        kind: BodyKind::Smpl,
        joint_names: SMPL_JOINTS.iter().map(|s| s.to_string()).collect(),
        parents: SMPL_PARENTS.to_vec(),
        v_template,
        faces,
        weights: dense,
        shapedirs: None,
        posedirs: None,
        j_regressor: None,
        rest_joints,
    })
}
