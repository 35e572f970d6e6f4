//! Biovision Hierarchy (BVH) motion files, plain or gzip-compressed: any hierarchy, any channel order per joint,
//! the frame time, and forward kinematics.
//!
//! Conventions (as in the BVH files of CMU, Truebones, Mixamo exports and Blender's importer): a joint's local
//! transform is `T(offset + position channels) · R`, with `R` the product of its rotation channels *in the order they
//! are listed* (`Zrotation Yrotation Xrotation` ⇒ `R = Rz·Ry·Rx`), angles in degrees; global transforms compose from
//! the root. `End Site` offsets are kept as the end points of leaf bones.

use glam::{DMat3, DVec3};
use std::io::Read;
use std::path::{Path, PathBuf};

/// One channel of a joint.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    Xposition,
    Yposition,
    Zposition,
    Xrotation,
    Yrotation,
    Zrotation,
}

impl Channel {
    fn parse(s: &str) -> Option<Channel> {
        Some(match s.to_ascii_lowercase().as_str() {
            "xposition" => Channel::Xposition,
            "yposition" => Channel::Yposition,
            "zposition" => Channel::Zposition,
            "xrotation" => Channel::Xrotation,
            "yrotation" => Channel::Yrotation,
            "zrotation" => Channel::Zrotation,
            _ => return None,
        })
    }
}

#[derive(Clone, Debug, PartialEq)]
pub struct BvhJoint {
    pub name: String,
    pub parent: Option<usize>,
    pub offset: DVec3,
    pub channels: Vec<Channel>,
    /// Index of this joint's first channel in a frame's values.
    pub first_channel: usize,
    /// The `End Site` offset, for leaf joints that have one.
    pub end_site: Option<DVec3>,
}

/// A parsed BVH file.
#[derive(Clone, Debug, PartialEq)]
pub struct Bvh {
    /// Joints in file order (parents before children).
    pub joints: Vec<BvhJoint>,
    pub frame_time: f64,
    /// `frames × channels` values, frame-major.
    pub values: Vec<f64>,
    pub channel_count: usize,
}

#[derive(Debug, thiserror::Error)]
pub enum BvhError {
    #[error("{}: {source}", path.display())]
    Io { path: PathBuf, source: std::io::Error },
    #[error("{}: line {line}: {why}", path.display())]
    Syntax { path: PathBuf, line: usize, why: String },
}

/// Largest frame count accepted before the values are read (a day at 120 fps).
const MAX_FRAMES: usize = 10_368_000;

struct Tokens<'a> {
    words: Vec<(usize, &'a str)>,
    at: usize,
    path: &'a Path,
}

impl<'a> Tokens<'a> {
    fn new(text: &'a str, path: &'a Path) -> Self {
        let words = text.lines().enumerate().flat_map(|(i, l)| l.split_whitespace().map(move |w| (i + 1, w))).collect();
        Tokens { words, at: 0, path }
    }

    fn line(&self) -> usize {
        self.words.get(self.at.min(self.words.len().saturating_sub(1))).map_or(0, |w| w.0)
    }

    fn err(&self, why: impl Into<String>) -> BvhError {
        BvhError::Syntax { path: self.path.to_path_buf(), line: self.line(), why: why.into() }
    }

    fn next(&mut self, what: &str) -> Result<&'a str, BvhError> {
        let w = self.words.get(self.at).map(|w| w.1).ok_or_else(|| self.err(format!("file ends where {what} was expected")))?;
        self.at += 1;
        Ok(w)
    }

    fn peek(&self) -> Option<&'a str> {
        self.words.get(self.at).map(|w| w.1)
    }

    fn keyword(&mut self, word: &str) -> Result<(), BvhError> {
        let w = self.next(&format!("`{word}`"))?;
        if w.eq_ignore_ascii_case(word) {
            Ok(())
        } else {
            self.at -= 1;
            Err(self.err(format!("expected `{word}`, found `{w}`")))
        }
    }

    fn number(&mut self, what: &str) -> Result<f64, BvhError> {
        let w = self.next(what)?;
        match w.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => {
                self.at -= 1;
                Err(self.err(format!("{what}: `{w}` is not a finite number")))
            }
        }
    }

    fn vec3(&mut self, what: &str) -> Result<DVec3, BvhError> {
        Ok(DVec3::new(self.number(what)?, self.number(what)?, self.number(what)?))
    }
}

impl Bvh {
    /// Read a `.bvh` or gzip-compressed `.bvh.gz` (detected from the content).
    pub fn read(path: &Path) -> Result<Bvh, BvhError> {
        let io = |source| BvhError::Io { path: path.to_path_buf(), source };
        let bytes = std::fs::read(path).map_err(io)?;
        let text = if bytes.starts_with(&[0x1f, 0x8b]) {
            let mut s = String::new();
            flate2::read::MultiGzDecoder::new(&bytes[..]).read_to_string(&mut s).map_err(io)?;
            s
        } else {
            String::from_utf8(bytes).map_err(|e| io(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))?
        };
        Bvh::parse(&text, path)
    }

    /// Parse BVH text; `path` names the file in errors.
    pub fn parse(text: &str, path: &Path) -> Result<Bvh, BvhError> {
        let mut t = Tokens::new(text, path);
        t.keyword("HIERARCHY")?;
        let mut joints: Vec<BvhJoint> = Vec::new();
        let mut channel_count = 0usize;
        // Stack of open blocks: Some(joint) for joints, None for an End Site.
        let mut stack: Vec<Option<usize>> = Vec::new();
        loop {
            let w = t.next("a joint or `MOTION`")?;
            match w.to_ascii_uppercase().as_str() {
                "ROOT" | "JOINT" => {
                    let is_root = w.eq_ignore_ascii_case("ROOT");
                    let parent = stack.last().copied().flatten();
                    if is_root != stack.is_empty() {
                        return Err(t.err(if is_root { "ROOT inside another joint" } else { "JOINT outside any ROOT" }));
                    }
                    if is_root && !joints.is_empty() {
                        return Err(t.err("more than one ROOT (several skeletons in one file are not supported)"));
                    }
                    let name = t.next("a joint name")?.to_string();
                    if joints.iter().any(|j| j.name == name) {
                        return Err(t.err(format!("joint `{name}` is defined twice")));
                    }
                    t.keyword("{")?;
                    t.keyword("OFFSET")?;
                    let offset = t.vec3("OFFSET")?;
                    t.keyword("CHANNELS")?;
                    let n = t.number("the channel count")?;
                    if !((0.0..=6.0).contains(&n) && n.fract() == 0.0) {
                        return Err(t.err(format!("a joint has 0 to 6 channels, not {n}")));
                    }
                    let mut channels = Vec::with_capacity(n as usize);
                    for _ in 0..n as usize {
                        let c = t.next("a channel name")?;
                        let ch = Channel::parse(c).ok_or_else(|| t.err(format!("unknown channel `{c}`")))?;
                        if channels.contains(&ch) {
                            return Err(t.err(format!("channel `{c}` appears twice")));
                        }
                        channels.push(ch);
                    }
                    joints.push(BvhJoint { name, parent, offset, first_channel: channel_count, channels, end_site: None });
                    channel_count += n as usize;
                    stack.push(Some(joints.len() - 1));
                }
                "END" => {
                    t.keyword("Site")?;
                    let owner = stack.last().copied().flatten().ok_or_else(|| t.err("End Site outside a joint"))?;
                    t.keyword("{")?;
                    t.keyword("OFFSET")?;
                    joints[owner].end_site = Some(t.vec3("End Site OFFSET")?);
                    t.keyword("}")?;
                }
                "}" => {
                    if stack.pop().is_none() {
                        return Err(t.err("`}` without an open joint"));
                    }
                }
                "MOTION" => {
                    if !stack.is_empty() {
                        return Err(t.err(format!("{} joint block(s) not closed before MOTION", stack.len())));
                    }
                    break;
                }
                other => return Err(t.err(format!("expected ROOT, JOINT, End Site, `}}` or MOTION, found `{other}`"))),
            }
        }
        if joints.is_empty() {
            return Err(t.err("the hierarchy has no joints"));
        }
        t.keyword("Frames:")?;
        let frames = t.number("the frame count")?;
        if !(frames >= 0.0 && frames.fract() == 0.0) {
            return Err(t.err(format!("frame count {frames} is not a whole number")));
        }
        let frames = frames as usize;
        t.keyword("Frame")?;
        t.keyword("Time:")?;
        let frame_time = t.number("the frame time")?;
        if frame_time <= 0.0 {
            return Err(t.err(format!("frame time {frame_time} s is not positive")));
        }
        let present = t.words.len() - t.at;
        let needed = frames.checked_mul(channel_count).filter(|_| frames <= MAX_FRAMES);
        match needed {
            Some(n) if n <= present => {}
            _ => {
                let whole = present / channel_count.max(1);
                return Err(t.err(format!(
                    "the header says {frames} frames of {channel_count} channels, but the file holds values for {whole} \
                     (truncated?)"
                )));
            }
        }
        let mut values = Vec::with_capacity(frames * channel_count);
        for f in 0..frames {
            for _ in 0..channel_count {
                values.push(t.number(&format!("frame {f}"))?);
            }
        }
        if let Some(extra) = t.peek() {
            return Err(t.err(format!("unexpected `{extra}` after the last frame (more values than the header's frame count)")));
        }
        Ok(Bvh { joints, frame_time, values, channel_count })
    }

    pub fn frame_count(&self) -> usize {
        self.values.len().checked_div(self.channel_count).unwrap_or(0)
    }

    /// Drop the first `n` frames (e.g. an added T-pose frame).
    pub fn drop_frames(&mut self, n: usize) {
        let n = n.min(self.frame_count());
        self.values.drain(..n * self.channel_count);
    }

    pub fn joint_index(&self, name: &str) -> Option<usize> {
        self.joints.iter().position(|j| j.name == name)
    }

    /// Local rotation and translation of joint `j` at `frame`.
    pub fn local(&self, frame: usize, j: usize) -> (DMat3, DVec3) {
        let joint = &self.joints[j];
        let vals = &self.values[frame * self.channel_count + joint.first_channel..][..joint.channels.len()];
        let mut r = DMat3::IDENTITY;
        let mut t = joint.offset;
        for (c, &v) in joint.channels.iter().zip(vals) {
            match c {
                Channel::Xposition => t.x += v,
                Channel::Yposition => t.y += v,
                Channel::Zposition => t.z += v,
                Channel::Xrotation => r *= DMat3::from_rotation_x(v.to_radians()),
                Channel::Yrotation => r *= DMat3::from_rotation_y(v.to_radians()),
                Channel::Zrotation => r *= DMat3::from_rotation_z(v.to_radians()),
            }
        }
        (r, t)
    }

    /// Global rotation and position of every joint at `frame` (`None`: the rest pose, all channels zero).
    pub fn forward_kinematics(&self, frame: Option<usize>) -> Vec<(DMat3, DVec3)> {
        let mut out: Vec<(DMat3, DVec3)> = Vec::with_capacity(self.joints.len());
        for (j, joint) in self.joints.iter().enumerate() {
            let (r, t) = match frame {
                Some(f) => self.local(f, j),
                None => (DMat3::IDENTITY, joint.offset),
            };
            out.push(match joint.parent {
                Some(p) => (out[p].0 * r, out[p].0 * t + out[p].1),
                None => (r, t),
            });
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const TWO_BONES: &str = "HIERARCHY\nROOT hips\n{\n OFFSET 0 0 0\n CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation\n JOINT knee\n {\n  OFFSET 0 -2 0\n  CHANNELS 3 Xrotation Zrotation Yrotation\n  End Site\n  {\n   OFFSET 0 -3 0\n  }\n }\n}\nMOTION\nFrames: 2\nFrame Time: 0.0333333\n0 1 0 0 0 0 0 0 0\n1 1 0 90 0 0 90 0 0\n";

    #[test]
    fn channel_order_and_forward_kinematics() {
        let b = Bvh::parse(TWO_BONES, Path::new("t.bvh")).unwrap();
        assert_eq!((b.joints.len(), b.channel_count, b.frame_count()), (2, 9, 2));
        assert_eq!(b.joints[1].end_site, Some(DVec3::new(0.0, -3.0, 0.0)));
        let rest = b.forward_kinematics(Some(0));
        assert!((rest[1].1 - DVec3::new(0.0, -1.0, 0.0)).length() < 1e-12);
        // Frame 1: root at (1,1,0) turned 90° about y; knee bent 90° about its x.
        let f = b.forward_kinematics(Some(1));
        assert!((f[1].1 - DVec3::new(1.0, -1.0, 0.0)).length() < 1e-12);
        let foot = f[1].0 * DVec3::new(0.0, -3.0, 0.0) + f[1].1;
        // Knee x-rotation sends the shin (0,-3,0) to (0,0,-3); the root's y-rotation sends that to (-3,0,0).
        assert!((foot - DVec3::new(-2.0, -1.0, 0.0)).length() < 1e-9, "{foot}");
    }

    #[test]
    fn bad_files_are_clear_errors() {
        let p = Path::new("bad.bvh");
        let truncated = TWO_BONES.replace("1 1 0 90 0 0 90 0 0\n", "1 1 0 90\n");
        let e = Bvh::parse(&truncated, p).unwrap_err().to_string();
        assert!(e.contains("bad.bvh") && e.contains("2 frames") && e.contains("truncated"), "{e}");
        let huge = TWO_BONES.replace("Frames: 2", "Frames: 99999999999999");
        assert!(Bvh::parse(&huge, p).unwrap_err().to_string().contains("truncated"));
        let nan = TWO_BONES.replace("1 1 0 90 0 0 90 0 0", "1 1 0 nan 0 0 90 0 0");
        assert!(Bvh::parse(&nan, p).unwrap_err().to_string().contains("not a finite number"));
        let chan = TWO_BONES.replace("Xrotation Zrotation Yrotation", "Xrotation Wrotation Yrotation");
        assert!(Bvh::parse(&chan, p).unwrap_err().to_string().contains("unknown channel `Wrotation`"));
        let open = TWO_BONES.replace(" }\n}\nMOTION", " }\nMOTION");
        assert!(Bvh::parse(&open, p).unwrap_err().to_string().contains("not closed"));
        assert!(Bvh::parse("", p).unwrap_err().to_string().contains("HIERARCHY"));
        let extra = format!("{TWO_BONES}5\n");
        assert!(Bvh::parse(&extra, p).unwrap_err().to_string().contains("after the last frame"));
    }
}
