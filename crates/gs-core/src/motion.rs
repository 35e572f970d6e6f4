//! `motion.npz`: a skeletal motion, the file `aha motion` writes and `aha pose` / `aha refine` read.
//!
//! AMASS-style keys so numpy and AMASS tools read it: `poses` `[T, 3J]` (axis-angle, root first), `trans` `[T, 3]`
//! (root translation, added after posing as SMPL does), `betas`, `gender`, `mocap_framerate`; plus `joint_names`
//! `[J]`, `parents` `[J]`, optional `joints` `[T, J, 3]` (world joint positions), `contacts` `[T, C]` and `actions`
//! `[T]` (a label per frame, e.g. `walk`, `sit`, `stay seated`), the optional steps of a scripted motion
//! ([`MotionStep`]: `step_action` `[S]`, `step_verb` `[S]`, `step_frames` `[S, 2]`, `step_joint` `[S]` (−1: none),
//! `step_target` `[S, 3]` (NaN where not given) and `step_route_m` `[S]` (the A* route's length of a walk, else
//! NaN)), and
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
    /// The steps of a scripted motion, when present.
    pub steps: Option<Vec<MotionStep>>,
}

/// One step of a scripted motion: the script action it comes from, its verb, frames `[start, end)`, the joint that
/// had to reach a target and the target (nav metres; a NaN height means horizontal only, as for walks), and for a
/// walk the length of its A* route.
#[derive(Clone, Debug, PartialEq)]
pub struct MotionStep {
    pub action: usize,
    pub verb: String,
    pub frames: [usize; 2],
    pub joint: Option<usize>,
    pub target: Option<[f64; 3]>,
    pub route_m: Option<f64>,
}

#[derive(Debug, thiserror::Error)]
pub enum MotionError {
    #[error(transparent)]
    Npz(#[from] NpzError),
    #[error("{}: {why}", path.display())]
    Invalid { path: PathBuf, why: String },
}

/// What `aha inspect` says of a motion: its size, where the root goes and what the body does.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MotionSummary {
    pub frames: usize,
    pub fps: f64,
    pub seconds: f64,
    pub joints: usize,
    pub gender: String,
    /// Whether world joint positions are stored.
    pub has_joints: bool,
    pub root_start: [f64; 3],
    pub root_end: [f64; 3],
    /// Length of the root's horizontal (x, y) path, metres, and its mean speed, m/s.
    pub path_length_xy: f64,
    pub mean_speed_xy: f64,
    /// The lowest and highest root height.
    pub root_z: [f64; 2],
    /// Runs of consecutive frames with the same action label, in order: `(label, first frame, frames)`.
    pub actions: Vec<(String, usize, usize)>,
    /// Contact label columns, when present.
    pub contact_columns: Option<usize>,
}

impl std::fmt::Display for MotionSummary {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let v = |p: [f64; 3]| format!("({:.3}, {:.3}, {:.3})", p[0], p[1], p[2]);
        writeln!(f, "frames:        {} ({:.2} s at {} fps)", self.frames, self.seconds, self.fps)?;
        writeln!(
            f,
            "joints:        {} ({}; world positions {})",
            self.joints,
            self.gender,
            if self.has_joints { "stored" } else { "not stored" }
        )?;
        writeln!(f, "root transl:   {} -> {}", v(self.root_start), v(self.root_end))?;
        writeln!(
            f,
            "root path:     {:.3} m horizontally, {:.3} m/s on average; transl z {:.3} to {:.3} m",
            self.path_length_xy, self.mean_speed_xy, self.root_z[0], self.root_z[1]
        )?;
        if let Some(c) = self.contact_columns {
            writeln!(f, "contacts:      {c} columns")?;
        }
        if !self.actions.is_empty() {
            writeln!(f, "actions:")?;
            for (label, first, n) in &self.actions {
                writeln!(f, "  {label:<12} frames {first}..{} ({:.2} s)", first + n, *n as f64 / self.fps.max(1e-9))?;
            }
        }
        Ok(())
    }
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

    /// The seated frame of a scripted motion: over its first `sit` step and the `stay` right after it, the frame
    /// whose root joint is lowest (`z`, the nav frame's up). `None` without steps, a sit or joint positions.
    pub fn seated_frame(&self) -> Option<usize> {
        let (nj, joints, steps) = (self.joint_count(), self.joints.as_ref()?, self.steps.as_ref()?);
        let k = steps.iter().position(|s| s.verb == "sit")?;
        let end = steps.get(k + 1).filter(|s| s.verb == "stay").map_or(steps[k].frames[1], |s| s.frames[1]);
        let root_z = |t: usize| joints.get(t * nj).map_or(f64::INFINITY, |p| p[2]);
        (steps[k].frames[0]..end).min_by(|a, b| root_z(*a).total_cmp(&root_z(*b)))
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
            steps: None,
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

    /// The summary `aha inspect` prints.
    pub fn summary(&self) -> MotionSummary {
        let n = self.frame_count();
        let first = self.trans.first().copied().unwrap_or([0.0; 3]);
        let last = self.trans.last().copied().unwrap_or([0.0; 3]);
        let path: f64 = self.trans.windows(2).map(|w| (w[1][0] - w[0][0]).hypot(w[1][1] - w[0][1])).sum();
        let seconds = if self.fps > 0.0 { n as f64 / self.fps } else { 0.0 };
        let moving = if self.fps > 0.0 && n > 1 { (n - 1) as f64 / self.fps } else { 0.0 };
        let z = self.trans.iter().map(|t| t[2]);
        let root_z = if n == 0 { [0.0; 2] } else { [z.clone().fold(f64::INFINITY, f64::min), z.fold(f64::NEG_INFINITY, f64::max)] };
        let mut actions: Vec<(String, usize, usize)> = Vec::new();
        for (i, a) in self.actions.iter().flatten().enumerate() {
            match actions.last_mut() {
                Some((label, _, count)) if label == a => *count += 1,
                _ => actions.push((a.clone(), i, 1)),
            }
        }
        MotionSummary {
            frames: n,
            fps: self.fps,
            seconds,
            joints: self.joint_count(),
            gender: self.gender.clone(),
            has_joints: self.joints.is_some(),
            root_start: first,
            root_end: last,
            path_length_xy: path,
            mean_speed_xy: if moving > 0.0 { path / moving } else { 0.0 },
            root_z,
            actions,
            contact_columns: self.contacts.as_ref().map(|c| c.0),
        }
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
        let steps = if z.has("step_verb") { Some(read_steps(&mut z, t, &bad)?) } else { None };
        Ok(Motion {
            fps,
            joint_names,
            parents,
            poses: triples(&poses),
            trans: triples(&trans),
            betas,
            gender,
            joints,
            contacts,
            actions,
            steps,
        })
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
        if let Some(st) = &self.steps {
            let n = st.len();
            let i64s = |v: Vec<i64>| NpyData::I64(v);
            arrays.push(("step_action", NpyArray { shape: vec![n], data: i64s(st.iter().map(|s| s.action as i64).collect()) }));
            arrays.push(("step_verb", NpyArray { shape: vec![n], data: NpyData::Str(st.iter().map(|s| s.verb.clone()).collect()) }));
            let frames = st.iter().flat_map(|s| s.frames.map(|f| f as i64)).collect();
            arrays.push(("step_frames", NpyArray { shape: vec![n, 2], data: i64s(frames) }));
            let joint = st.iter().map(|s| s.joint.map_or(-1, |j| j as i64)).collect();
            arrays.push(("step_joint", NpyArray { shape: vec![n], data: i64s(joint) }));
            let target = st.iter().flat_map(|s| s.target.unwrap_or([f64::NAN; 3])).collect();
            arrays.push(("step_target", NpyArray { shape: vec![n, 3], data: f64s(target) }));
            let route = st.iter().map(|s| s.route_m.unwrap_or(f64::NAN)).collect();
            arrays.push(("step_route_m", NpyArray { shape: vec![n], data: f64s(route) }));
        }
        write_npz(out, &arrays, true)
    }
}

/// The `step_*` arrays of a motion of `t` frames, each checked against the others and the frames.
fn read_steps(z: &mut Npz, t: usize, bad: &dyn Fn(String) -> MotionError) -> Result<Vec<MotionStep>, MotionError> {
    let verbs = match z.array("step_verb")?.data {
        NpyData::Str(v) => v,
        _ => return Err(bad("step_verb must hold strings".into())),
    };
    let n = verbs.len();
    let mut ints = |name: &str, shape: &[Option<usize>]| -> Result<Vec<i64>, MotionError> {
        let a = z.array(name)?;
        let want: Vec<usize> = shape.iter().map(|s| s.unwrap_or(n)).collect();
        match a.data {
            NpyData::I64(v) if a.shape == want => Ok(v),
            _ => Err(bad(format!("{name} must be integers of shape {want:?}"))),
        }
    };
    let action = ints("step_action", &[None])?;
    let frames = ints("step_frames", &[None, Some(2)])?;
    let joint = ints("step_joint", &[None])?;
    // NaN marks "not given" here, so these are read without the finite check of the other arrays.
    let mut floats = |name: &str, len: usize| -> Result<Vec<f64>, MotionError> {
        let a = z.array(name)?;
        match a.to_f64() {
            Some(v) if v.len() == len && a.shape.iter().product::<usize>() == len => Ok(v),
            _ => Err(bad(format!("{name} must be {len} numbers"))),
        }
    };
    let target = floats("step_target", 3 * n)?;
    let route = floats("step_route_m", n)?;
    (0..n)
        .map(|i| {
            let (a, b) = (frames[2 * i], frames[2 * i + 1]);
            if a < 0 || b < a || b as usize > t || action[i] < 0 {
                return Err(bad(format!("step {i} ({}): frames {a}..{b} are not within the {t} frames", verbs[i])));
            }
            let tg = [target[3 * i], target[3 * i + 1], target[3 * i + 2]];
            Ok(MotionStep {
                action: action[i] as usize,
                verb: verbs[i].clone(),
                frames: [a as usize, b as usize],
                joint: (joint[i] >= 0).then_some(joint[i] as usize),
                target: (tg[0].is_finite() && tg[1].is_finite()).then_some(tg),
                route_m: route[i].is_finite().then_some(route[i]),
            })
        })
        .collect()
}

fn triples(v: &[f64]) -> Vec<[f64; 3]> {
    v.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect()
}
