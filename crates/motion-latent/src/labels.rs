//! The labels file that names a training set (`aha.motion_labels` JSON, e.g. `data/motion/cmu_labels.json`) and
//! the rules that turn a clip's label and segments into one label per frame.
//!
//! ```json
//! {"format": "aha.motion_labels", "format_version": 1, "labels": ["walk", "idle", ...],
//!  "clips": [{"file": "02_01.bvh.gz", "label": "walk", "fps": 120, "drop_first_frame": true,
//!             "segments": [{"start_s": 2.9, "end_s": 4.0, "label": "idle"}], "split": "train" | "heldout"}]}
//! ```

use std::path::Path;

use glam::DVec3;
use gs_core::motion::Motion;

use crate::error::{MotionError, Result};

pub const LABELS_FORMAT: &str = "aha.motion_labels";
pub const LABELS_VERSION: u64 = 1;

/// The labels that move the body across the floor.
pub const LOCOMOTION: [&str; 3] = ["walk", "run", "turn"];

/// The labels a `sit-stand` clip's frames are split into when the labels file lists them: going down, seated, and
/// getting up (see [`frame_labels`]). They are appended to a labels list so a model trained before keeps its
/// label indices.
pub const SIT_SPLIT: [&str; 3] = ["sit down", "seated", "stand up"];

/// The label the [`SIT_SPLIT`] labels are split from.
pub const SIT_PARENT: &str = "sit-stand";

/// Root speed below which a frame counts as standing still (m/s).
pub const STILL_SPEED: f64 = 0.15;

/// A labelled stretch of a clip, in seconds of the clip.
#[derive(Clone, Debug, PartialEq)]
pub struct Segment {
    pub start_s: f64,
    pub end_s: f64,
    pub label: String,
}

/// One clip of the labels file.
#[derive(Clone, Debug, PartialEq)]
pub struct ClipSpec {
    /// The clip's file, relative to the clips folder.
    pub file: String,
    /// The label of every frame no segment covers.
    pub label: String,
    /// The capture's true frame rate (overrides the file's header).
    pub fps: f64,
    /// Whether frame 0 is an added T-pose to drop.
    pub drop_first_frame: bool,
    pub segments: Vec<Segment>,
    /// Held out of training (the evaluation's real reference).
    pub heldout: bool,
}

/// A parsed labels file.
#[derive(Clone, Debug, PartialEq)]
pub struct LabelsFile {
    pub labels: Vec<String>,
    pub clips: Vec<ClipSpec>,
}

impl LabelsFile {
    /// Read and check a labels file: every clip needs a file, a known label and a positive frame rate; every
    /// segment a start, an end and a known label.
    pub fn read(path: &Path) -> Result<LabelsFile> {
        let text = std::fs::read_to_string(path).map_err(|e| MotionError::file(path, e))?;
        LabelsFile::parse(&text).map_err(|e| e.in_file(path))
    }

    /// [`LabelsFile::read`] on the file's text.
    pub fn parse(text: &str) -> Result<LabelsFile> {
        let bad = |why: String| MotionError::Data(why);
        let v: serde_json::Value = serde_json::from_str(text).map_err(|e| bad(format!("not JSON: {e}")))?;
        if v["format"] != LABELS_FORMAT || v["format_version"].as_u64() != Some(LABELS_VERSION) {
            return Err(bad(format!("not an {LABELS_FORMAT} version {LABELS_VERSION} file")));
        }
        let labels: Vec<String> =
            v["labels"].as_array().map(|a| a.iter().filter_map(|x| x.as_str().map(String::from)).collect()).unwrap_or_default();
        if labels.is_empty() {
            return Err(bad("`labels` is empty".into()));
        }
        let known = |l: &str, what: &str| {
            if labels.iter().any(|x| x == l) { Ok(()) } else { Err(bad(format!("{what} `{l}` is not one of {labels:?}"))) }
        };
        let list = v["clips"].as_array().ok_or_else(|| bad("`clips` is missing or not a list".into()))?;
        let mut clips = Vec::with_capacity(list.len());
        for (i, c) in list.iter().enumerate() {
            let clip = |what: &str| bad(format!("clip {i}: {what}"));
            let label = c["label"].as_str().ok_or_else(|| clip("no `label`"))?.to_string();
            known(&label, &format!("clip {i}: label"))?;
            let mut segments = Vec::new();
            for s in c["segments"].as_array().map(Vec::as_slice).unwrap_or_default() {
                let segment = Segment {
                    start_s: s["start_s"].as_f64().ok_or_else(|| clip("segment without start_s"))?,
                    end_s: s["end_s"].as_f64().ok_or_else(|| clip("segment without end_s"))?,
                    label: s["label"].as_str().ok_or_else(|| clip("segment without label"))?.to_string(),
                };
                known(&segment.label, &format!("clip {i}: segment label"))?;
                segments.push(segment);
            }
            clips.push(ClipSpec {
                file: c["file"].as_str().ok_or_else(|| clip("no `file`"))?.to_string(),
                label,
                fps: c["fps"].as_f64().filter(|f| *f > 0.0).ok_or_else(|| clip("no positive `fps`"))?,
                drop_first_frame: c["drop_first_frame"].as_bool().unwrap_or(false),
                segments,
                heldout: c["split"].as_str() == Some("heldout"),
            });
        }
        Ok(LabelsFile { labels, clips })
    }

    /// The index of `label`, if the file has it.
    pub fn index(&self, label: &str) -> Option<usize> {
        self.labels.iter().position(|l| l == label)
    }
}

/// The indices of the locomotion labels among `labels`.
pub fn locomotion_indices(labels: &[String]) -> Vec<usize> {
    LOCOMOTION.iter().filter_map(|l| labels.iter().position(|x| x == l)).collect()
}

/// Horizontal root speed per frame (m/s), central differences.
pub fn root_speed(m: &Motion) -> Vec<f64> {
    let n = m.frame_count();
    (0..n)
        .map(|t| {
            let (a, b) = (t.saturating_sub(1), (t + 1).min(n - 1));
            let d = DVec3::from(m.trans[b]) - DVec3::from(m.trans[a]);
            d.truncate().length() * m.fps / (b - a).max(1) as f64
        })
        .collect()
}

/// Per-frame label indices: the clip label, its segments (idle ones only where the root really stands still), and
/// — in locomotion clips — idle where the root stands still for half a second or more (or until the clip ends),
/// together with the slowing-down that leads into it. A stop thus teaches `idle` (come to rest), and the slow
/// frames of a locomotion label are only ever starts, so from a standing history `walk` means "set off".
/// When `labels` lists [`SIT_SPLIT`], the `sit-stand` frames are split by the pelvis ([`split_sitting`]).
pub fn frame_labels(m: &Motion, spec: &ClipSpec, labels: &[String]) -> Vec<usize> {
    let index = |l: &str| labels.iter().position(|x| x == l).unwrap_or(0);
    let n = m.frame_count();
    let mut out = vec![index(&spec.label); n];
    let speed = root_speed(m);
    for s in &spec.segments {
        let (a, b) = (((s.start_s * m.fps).round() as usize).min(n), ((s.end_s * m.fps).round() as usize).min(n));
        if a < b && (s.label != "idle" || speed[a..b].iter().all(|v| *v < STILL_SPEED)) {
            out[a..b].fill(index(&s.label));
        }
    }
    let moving = locomotion_indices(labels);
    let relabel = LOCOMOTION.contains(&spec.label.as_str()) || spec.segments.iter().any(|s| LOCOMOTION.contains(&s.label.as_str()));
    if relabel && labels.iter().any(|l| l == "idle") {
        let idle = index("idle");
        let mut t = 0;
        while t < n {
            if speed[t] < STILL_SPEED {
                let s = t;
                while t < n && speed[t] < STILL_SPEED {
                    t += 1;
                }
                if ((t - s) as f64 >= 0.5 * m.fps || t == n) && moving.contains(&out[s]) {
                    // Back over the slowing-down: below walking pace and getting slower.
                    let mut b = s;
                    while b > 0 && speed[b - 1] < 0.6 && speed[b - 1] >= speed[b] && moving.contains(&out[b - 1]) {
                        b -= 1;
                    }
                    out[b..t].fill(idle);
                }
            } else {
                t += 1;
            }
        }
    }
    split_sitting(m, labels, &mut out);
    out
}

/// Split the `sit-stand` frames of `labels` (per-frame indices into `labels`) by the pelvis height `z` (the root,
/// smoothed over ±5 frames): with `z_up` the clip's 90th percentile and `z_low` its 5th, `u = (z − z_low)/(z_up −
/// z_low)`; `seated` where `u < 0.3`, and between that and `u < 0.9` `sit down` where the pelvis goes down and `stand
/// up` where it goes up (or holds). Frames above stay `sit-stand` (standing about). A clip whose pelvis moves less
/// than 15 cm has no sitting to split. Does nothing unless `labels` lists all of [`SIT_SPLIT`].
pub fn split_sitting(m: &Motion, labels: &[String], out: &mut [usize]) {
    let index = |l: &str| labels.iter().position(|x| x == l);
    let (Some(parent), Some(down), Some(seated), Some(up)) =
        (index(SIT_PARENT), index(SIT_SPLIT[0]), index(SIT_SPLIT[1]), index(SIT_SPLIT[2]))
    else {
        return;
    };
    let n = m.frame_count().min(out.len());
    if n < 3 || !out[..n].contains(&parent) {
        return;
    }
    let z: Vec<f64> = (0..n)
        .map(|t| {
            let (a, b) = (t.saturating_sub(5), (t + 6).min(n));
            m.trans[a..b].iter().map(|p| p[2]).sum::<f64>() / (b - a) as f64
        })
        .collect();
    let mut sorted = z.clone();
    sorted.sort_unstable_by(f64::total_cmp);
    let (z_low, z_up) = (sorted[n / 20], sorted[(n * 9) / 10]);
    if z_up - z_low < 0.15 {
        return;
    }
    for t in 0..n {
        if out[t] != parent {
            continue;
        }
        let u = (z[t] - z_low) / (z_up - z_low);
        let vz = z[(t + 1).min(n - 1)] - z[t.saturating_sub(1)];
        if u < 0.3 {
            out[t] = seated;
        } else if u < 0.9 {
            out[t] = if vz < 0.0 { down } else { up };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sit_stand_clip_splits_into_going_down_seated_and_getting_up() {
        // 1 s standing at 0.9 m, 1 s down to 0.5 m, 2 s seated, 1 s up, 1 s standing; 30 fps.
        let fps = 30.0;
        let z = |t: f64| match t {
            t if t < 1.0 => 0.9,
            t if t < 2.0 => 0.9 - 0.4 * (t - 1.0),
            t if t < 4.0 => 0.5,
            t if t < 5.0 => 0.5 + 0.4 * (t - 4.0),
            _ => 0.9,
        };
        let n = 180;
        let m = Motion {
            fps,
            joint_names: vec!["pelvis".into()],
            parents: None,
            poses: vec![[0.0; 3]; n],
            trans: (0..n).map(|t| [0.0, 0.0, z(t as f64 / fps)]).collect(),
            betas: vec![],
            gender: "neutral".into(),
            joints: None,
            contacts: None,
            actions: None,
            steps: None,
        };
        let mut labels: Vec<String> = ["walk", "sit-stand", "idle"].iter().map(|s| s.to_string()).collect();
        let spec = ClipSpec { file: "x".into(), label: "sit-stand".into(), fps, drop_first_frame: false, segments: vec![], heldout: false };
        assert!(frame_labels(&m, &spec, &labels).iter().all(|&l| l == 1), "no split without the split labels");
        labels.extend(SIT_SPLIT.iter().map(|s| s.to_string()));
        let out = frame_labels(&m, &spec, &labels);
        let name = |t: usize| labels[out[t]].as_str();
        assert_eq!((name(15), name(50), name(90), name(140), name(170)), ("sit-stand", "sit down", "seated", "stand up", "sit-stand"));
        // Seated covers the low plateau and a little of the ramps around it.
        let seated = (0..n).filter(|&t| name(t) == "seated").count();
        assert!((60..=80).contains(&seated), "{seated}");
    }

    fn labels_json(clips: &str) -> String {
        format!(r#"{{"format": "aha.motion_labels", "format_version": 1, "labels": ["walk", "idle", "other"], {clips}}}"#)
    }

    #[test]
    fn a_labels_file_parses_and_its_errors_say_what_is_wrong() {
        let f = LabelsFile::parse(&labels_json(
            r#""clips": [{"file": "a.bvh", "label": "walk", "fps": 120, "segments": [{"start_s": 1, "end_s": 2, "label": "idle"}], "split": "heldout"},
                         {"file": "b.bvh", "label": "other", "fps": 30, "drop_first_frame": true}]"#,
        ))
        .unwrap();
        assert_eq!(f.labels, ["walk", "idle", "other"]);
        assert_eq!(f.clips.len(), 2);
        assert!(f.clips[0].heldout && !f.clips[1].heldout && f.clips[1].drop_first_frame);
        assert_eq!(f.clips[0].segments, [Segment { start_s: 1.0, end_s: 2.0, label: "idle".into() }]);
        assert_eq!(f.index("other"), Some(2));
        // A missing `clips` key is an error, not an empty training set.
        let e = LabelsFile::parse(&labels_json(r#""note": "no clips""#)).unwrap_err().to_string();
        assert!(e.contains("`clips` is missing"), "{e}");
        let e = LabelsFile::parse(&labels_json(r#""clips": [{"file": "a.bvh", "label": "jump", "fps": 30}]"#)).unwrap_err().to_string();
        assert!(e.contains("clip 0: label `jump`"), "{e}");
        let e = LabelsFile::parse(&labels_json(r#""clips": [{"file": "a.bvh", "label": "walk", "fps": 0}]"#)).unwrap_err().to_string();
        assert!(e.contains("positive `fps`"), "{e}");
        let e = LabelsFile::parse(r#"{"format": "aha.motion_labels", "format_version": 2}"#).unwrap_err().to_string();
        assert!(e.contains("version 1"), "{e}");
        let e = LabelsFile::read(Path::new("/nonexistent/labels.json")).unwrap_err().to_string();
        assert!(e.starts_with("/nonexistent/labels.json"), "{e}");
    }

    #[test]
    fn a_stop_in_a_walk_is_idle_back_over_the_slowing_down() {
        // 30 fps: 1 s at 1 m/s, then slowing down over 0.5 s, then standing 1 s.
        let mut x = 0.0;
        let mut trans = Vec::new();
        for t in 0..75 {
            let v = if t < 30 {
                1.0
            } else if t < 45 {
                1.0 - (t - 30) as f64 / 15.0
            } else {
                0.0
            };
            x += v / 30.0;
            trans.push([x, 0.0, 0.9]);
        }
        let m = Motion {
            fps: 30.0,
            joint_names: vec!["pelvis".into()],
            parents: None,
            poses: vec![[0.0; 3]; 75],
            trans,
            betas: vec![],
            gender: "neutral".into(),
            joints: None,
            contacts: None,
            actions: None,
            steps: None,
        };
        let spec =
            ClipSpec { file: "w".into(), label: "walk".into(), fps: 30.0, drop_first_frame: false, segments: vec![], heldout: false };
        let labels: Vec<String> = ["walk", "idle"].iter().map(|s| s.to_string()).collect();
        let l = frame_labels(&m, &spec, &labels);
        assert!(l[..30].iter().all(|&i| i == 0), "walking is walk");
        assert!(l[50..].iter().all(|&i| i == 1), "standing is idle");
        let first_idle = l.iter().position(|&i| i == 1).unwrap();
        assert!((31..45).contains(&first_idle), "the slowing-down below 0.6 m/s is idle too: {first_idle}");
    }
}
