//! Driving an avatar with a motion (`aha pose`): the avatar's joints matched to the motion's by name
//! ([`JointMap`]), then per frame forward kinematics of the avatar's skeleton with the motion's local rotations
//! (axis-angle) and root translation, and linear blend skinning of the Gaussians ([`Avatar::pose_with`]), written as
//! a Gaussian track ([`pose_motion`]), optionally placed in a scene by a similarity (the inverse of a navmap's
//! `scene_to_nav`).

use std::path::Path;

use glam::{DMat3, DVec3};
use gs_core::artifact::ArtifactMeta;
use gs_core::motion::Motion;
use gs_core::track::{TRACK_FORMAT, TRACK_VERSION, TrackWriter};
use gs_core::{ArtifactError, GaussianCloud, Similarity};

use crate::avatar::Avatar;
use crate::body::{BodyKind, axis_angle_to_matrix, joint_names};

/// Why a motion cannot drive an avatar.
#[derive(Debug, thiserror::Error)]
pub enum PoseError {
    #[error("the skeletons differ: the motion has no joint{} {} of the avatar (its joints: {})", plural(.missing.len()), .missing.join(", "), .motion_joints.join(", "))]
    MissingJoints { missing: Vec<String>, motion_joints: Vec<String> },
    #[error("the skeletons differ: joints {} have different parents in the motion and the avatar", .joints.join(", "))]
    DifferentParents { joints: Vec<String> },
    #[error("the motion has no frames")]
    NoFrames,
    #[error("the motion has {motion} frames and the posed frames {posed}")]
    FrameCounts { motion: usize, posed: usize },
    #[error("frame {frame} has {got} Gaussians, the avatar {avatar}")]
    GaussianCount { frame: usize, got: usize, avatar: usize },
    #[error(transparent)]
    Body(#[from] crate::body::BodyError),
    #[error(transparent)]
    Artifact(#[from] ArtifactError),
}

fn plural(n: usize) -> &'static str {
    if n > 1 { "s" } else { "" }
}

/// Joint names of the SMPL family by count (24 SMPL, 52 SMPL-H, 55 SMPL-X), for AMASS files that do not name their
/// joints (`Motion::read`'s `names_by_count`).
pub fn names_by_count(j: usize) -> Option<Vec<String>> {
    match j {
        24 => Some(joint_names(BodyKind::Smpl, j)),
        52 => Some(joint_names(BodyKind::SmplH, j)),
        55 => Some(joint_names(BodyKind::SmplX, j)),
        _ => None,
    }
}

/// For each avatar joint, the motion joint of the same name, or `None` for a leaf the motion lacks (it keeps its
/// rest pose).
#[derive(Clone, Debug, PartialEq)]
pub struct JointMap {
    pub index: Vec<Option<usize>>,
    /// Avatar leaf joints the motion has no rotations for.
    pub resting_leaves: Vec<String>,
    /// How many of the motion's joints the avatar does not have (ignored).
    pub ignored: usize,
}

impl JointMap {
    /// Match by name. Leaf joints the motion lacks keep their rest pose when every joint of the motion is one of
    /// the avatar's (a subset skeleton, such as the 22 body joints of DART's motions); any other missing joint — a
    /// motion with joints the avatar does not know is more likely named differently — or a different parent is an
    /// error naming them.
    pub fn new(avatar: &Avatar, motion: &Motion) -> Result<JointMap, PoseError> {
        let index: Vec<Option<usize>> = avatar.joint_names.iter().map(|n| motion.joint_names.iter().position(|m| m == n)).collect();
        let is_leaf = |j: usize| !avatar.parents.contains(&(j as i32));
        let missing: Vec<String> = avatar.joint_names.iter().zip(&index).filter(|(_, i)| i.is_none()).map(|(n, _)| n.clone()).collect();
        let all_leaves = (0..index.len()).filter(|&j| index[j].is_none()).all(is_leaf);
        let subset = motion.joint_names.iter().all(|m| avatar.joint_names.contains(m));
        let resting_leaves_only = all_leaves && subset && index.iter().any(Option::is_some);
        if !missing.is_empty() && !resting_leaves_only {
            return Err(PoseError::MissingJoints { missing, motion_joints: motion.joint_names.clone() });
        }
        if let Some(mp) = &motion.parents {
            let joints: Vec<String> = avatar
                .parents
                .iter()
                .enumerate()
                .filter(|(i, p)| {
                    let Some(k) = index[*i] else { return false };
                    let mine = if **p < 0 { None } else { Some(avatar.joint_names[**p as usize].as_str()) };
                    let theirs = usize::try_from(mp[k]).ok().and_then(|q| motion.joint_names.get(q)).map(String::as_str);
                    mine != theirs
                })
                .map(|(i, _)| avatar.joint_names[i].clone())
                .collect();
            if !joints.is_empty() {
                return Err(PoseError::DifferentParents { joints });
            }
        }
        let ignored = motion.joint_count() - index.iter().flatten().count();
        Ok(JointMap { index, resting_leaves: missing, ignored })
    }

    /// The avatar's local joint rotations at frame `t` of `motion` (identity for resting leaves).
    pub fn rotations(&self, motion: &Motion, t: usize) -> Vec<DMat3> {
        let poses = motion.frame_poses(t);
        self.index.iter().map(|i| i.map_or(DMat3::IDENTITY, |i| axis_angle_to_matrix(DVec3::from(poses[i])))).collect()
    }
}

/// Pose `avatar` with every frame of `motion` and write the Gaussian track to `out` (streamed, atomically), placed
/// by `placement` when given (means, rotations, scales and the SH bands); `inputs` (avatar, motion, navmap) are
/// recorded by content hash.
pub fn pose_motion(
    avatar: &Avatar,
    motion: &Motion,
    map: &JointMap,
    placement: Option<&Similarity>,
    inputs: &[&Path],
    out: &Path,
) -> Result<(), PoseError> {
    let frames = motion.frame_count();
    if frames == 0 {
        return Err(PoseError::NoFrames);
    }
    let mut meta = ArtifactMeta::new(TRACK_FORMAT, TRACK_VERSION);
    for p in inputs {
        meta.input(p)?;
    }
    // The constant attributes; a placement rotation turns the SH bands once for all frames.
    let mut constant = GaussianCloud { positions: Vec::new(), rotations: Vec::new(), log_scales: Vec::new(), ..avatar.gaussians.clone() };
    if let Some(s) = placement {
        s.rotate_sh(&mut constant.sh, constant.sh_degree);
    }
    // View-dependent colour turns with each Gaussian: record the (placed) canonical rotations its SH refer to.
    let sh_frame: Option<Vec<[f32; 4]>> = (constant.sh_degree > 0).then(|| {
        let mut rotations = avatar.gaussians.rotations.clone();
        if let Some(s) = placement {
            s.apply_to_geometry(&mut [], &mut rotations, &mut []);
        }
        rotations
    });
    let mut writer = TrackWriter::create_with_sh_frame(
        out,
        meta,
        &constant.sh,
        constant.sh_degree,
        &constant.opacity_logits,
        sh_frame.as_deref(),
        frames,
        motion.fps,
    )?;
    for t in 0..frames {
        let mut frame = avatar.pose_with(&map.rotations(motion, t), DVec3::from(motion.trans[t]));
        if let Some(s) = placement {
            s.apply_to_geometry(&mut frame.means, &mut frame.rotations, &mut frame.log_scales);
        }
        writer.write_frame(&frame)?;
    }
    writer.finish()?;
    Ok(())
}

impl Avatar {
    /// Fit the pose-dependent correction ([`crate::correction::PoseCorrection::fit`]) to `posed` Gaussian centres,
    /// one set per frame of `motion` in the avatar's Gaussian order, with `components` PCA components and ridge
    /// weight `ridge`; the avatar keeps it.
    pub fn fit_correction(
        &mut self,
        motion: &Motion,
        map: &JointMap,
        posed: Vec<Vec<[f32; 3]>>,
        components: usize,
        ridge: f64,
    ) -> Result<(), PoseError> {
        if posed.len() != motion.frame_count() {
            return Err(PoseError::FrameCounts { motion: motion.frame_count(), posed: posed.len() });
        }
        let canonical: Vec<DVec3> = self.gaussians.positions.iter().map(|p| DVec3::from(p.map(f64::from))).collect();
        let mut frames = Vec::with_capacity(posed.len());
        for (t, means) in posed.into_iter().enumerate() {
            if means.len() != self.len() {
                return Err(PoseError::GaussianCount { frame: t, got: means.len(), avatar: self.len() });
            }
            let rotations = map.rotations(motion, t);
            let transforms = crate::body::skinning_transforms(&self.parents, &self.rest_joints, &rotations, DVec3::from(motion.trans[t]));
            frames.push(crate::correction::TrainingFrame {
                blended: self.blended_maps(&transforms),
                rotations,
                posed_means: means.iter().map(|m| DVec3::from(m.map(f64::from))).collect(),
            });
        }
        let c = crate::correction::PoseCorrection::fit(&canonical, &frames, components, ridge)?;
        self.correction = Some(c);
        Ok(())
    }
}
