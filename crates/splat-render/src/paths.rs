//! Camera paths: generated (`orbit`, `follow`) and loaded from files.
//!
//! File conventions (all converted to OpenCV world-to-camera cameras):
//! - **aha JSON** (what `aha render` writes as `cameras.json`): `{"frames": [{"viewmat": 4x4 world-to-camera,
//!   row-major (nested or flat), "K": 3x3 (or "fx", "fy", "cx", "cy"), "width", "height"}, ...]}`, or a bare list of
//!   such frames. OpenCV axes (x right, y down, z forward).
//! - **COLMAP** model folder (`cameras.txt` + `images.txt`, or `cameras.bin` + `images.bin`; `sparse/0` is searched
//!   too): `images` hold world-to-camera `q` (w, x, y, z) and `t`; frames are ordered by image name (a video's frame
//!   order). Pinhole models are used as they are; for the radial/OpenCV models the distortion is ignored (reported
//!   in the notes), and fisheye models are refused.
//! - **nerfstudio** `transforms.json`: `frames[].transform_matrix` is camera-to-world in the OpenGL/Blender
//!   convention (x right, y up, z back), so the y and z camera axes are flipped; intrinsics `fl_x`, `fl_y`, `cx`,
//!   `cy`, `w`, `h` at the top level or per frame (`camera_angle_x` is accepted for Blender-style files). Poses are
//!   taken in the file's world frame; an `applied_transform` (nerfstudio's own re-orientation) is reported, not
//!   applied, so the file must match the frame of the scene it is rendered with.

use crate::RenderError;
use crate::camera::{Camera, Intrinsics};
use glam::{DMat3, DMat4, DQuat, DVec3, DVec4};
use serde_json::Value;
use std::path::{Path, PathBuf};

/// Cameras loaded from a file, with notes on anything that was approximated.
#[derive(Clone, Debug, Default)]
pub struct LoadedPath {
    pub cameras: Vec<Camera>,
    pub names: Vec<String>,
    pub notes: Vec<String>,
}

/// An orbit around a target.
#[derive(Clone, Copy, Debug)]
pub struct Orbit {
    pub target: DVec3,
    pub radius: f64,
    /// Height angle above the plane perpendicular to `up`, degrees.
    pub elevation_deg: f64,
    pub start_azimuth_deg: f64,
    /// Full turns over the path.
    pub turns: f64,
    pub frames: usize,
    pub up: DVec3,
}

fn perpendicular_basis(up: DVec3) -> (DVec3, DVec3) {
    let helper = if up.x.abs() < 0.9 { DVec3::X } else { DVec3::Y };
    let e1 = up.cross(helper).normalize();
    let e2 = up.cross(e1);
    (e1, e2)
}

pub fn orbit(o: &Orbit, k: Intrinsics) -> Result<Vec<Camera>, RenderError> {
    if o.frames == 0 || !(o.radius.is_finite() && o.radius > 0.0) || o.up.length() < 1e-12 || !o.target.is_finite() {
        return Err(RenderError::InvalidCamera(format!(
            "orbit needs frames > 0, a positive radius and an up vector (got {} frames, radius {}, up {})",
            o.frames, o.radius, o.up
        )));
    }
    let up = o.up.normalize();
    let (e1, e2) = perpendicular_basis(up);
    let el = o.elevation_deg.to_radians();
    (0..o.frames)
        .map(|i| {
            let az = o.start_azimuth_deg.to_radians() + std::f64::consts::TAU * o.turns * i as f64 / o.frames as f64;
            let dir = (e1 * az.cos() + e2 * az.sin()) * el.cos() + up * el.sin();
            Camera::look_at(o.target + dir * o.radius, o.target, up, k)
        })
        .collect()
}

/// A camera that follows a moving subject from behind (or the side), smoothed so it does not shake.
#[derive(Clone, Copy, Debug)]
pub struct Follow {
    /// Horizontal distance from the subject.
    pub distance: f64,
    /// Camera height above the subject's centre.
    pub height: f64,
    /// 0 = directly behind the direction of travel, 90 = from the subject's left side, degrees.
    pub side_deg: f64,
    /// Smoothing time constant in seconds (applied forwards and backwards, so without lag).
    pub smoothing_s: f64,
    pub fps: f64,
    pub up: DVec3,
}

/// Zero-phase exponential smoothing of a sequence of points.
fn smooth(points: &[DVec3], a: f64) -> Vec<DVec3> {
    let mut out = points.to_vec();
    for i in 1..out.len() {
        out[i] = out[i - 1] + (out[i] - out[i - 1]) * a;
    }
    for i in (0..out.len().saturating_sub(1)).rev() {
        out[i] = out[i + 1] + (out[i] - out[i + 1]) * a;
    }
    out
}

/// Cameras following `centres` (the subject's centre per frame, e.g. the mean of a track's Gaussians).
pub fn follow(f: &Follow, centres: &[DVec3], k: Intrinsics) -> Result<Vec<Camera>, RenderError> {
    if centres.is_empty() || !centres.iter().all(|c| c.is_finite()) {
        return Err(RenderError::InvalidCamera("follow needs a subject with finite positions in at least one frame".into()));
    }
    if !(f.distance > 0.0 && f.fps > 0.0 && f.smoothing_s >= 0.0) || f.up.length() < 1e-12 {
        return Err(RenderError::InvalidCamera(format!("follow needs distance > 0, fps > 0 and smoothing >= 0 (got {f:?})")));
    }
    let up = f.up.normalize();
    let a = if f.smoothing_s == 0.0 { 1.0 } else { 1.0 - (-1.0 / (f.fps * f.smoothing_s)).exp() };
    let target = smooth(centres, a);
    // Heading: smoothed horizontal velocity; kept when the subject stands still.
    let (e1, _) = perpendicular_basis(up);
    let mut headings = Vec::with_capacity(target.len());
    let mut last = None;
    for i in 0..target.len() {
        let (p, q) = (target[i.saturating_sub(1)], target[(i + 1).min(target.len() - 1)]);
        let v = q - p;
        let flat = v - up * v.dot(up);
        if flat.length() > 1e-4 * f.distance {
            last = Some(flat.normalize());
        }
        headings.push(last);
    }
    let first = headings.iter().flatten().next().copied().unwrap_or(e1);
    let mut h: Vec<DVec3> = headings.iter().map(|x| x.unwrap_or(first)).collect();
    for i in 1..h.len() {
        if h[i] == first && headings[i].is_none() {
            h[i] = h[i - 1];
        }
    }
    let h = smooth(&h, a);
    let side = f.side_deg.to_radians();
    target
        .iter()
        .zip(&h)
        .map(|(t, hd)| {
            let hd = if hd.length() > 1e-9 { hd.normalize() } else { first };
            let left = up.cross(hd);
            let back = -(hd * side.cos()) + left * side.sin();
            Camera::look_at(*t + back * f.distance + up * f.height, *t, up, k)
        })
        .collect()
}

fn file_err(path: &Path, why: impl Into<String>) -> RenderError {
    RenderError::CameraFile { path: path.to_path_buf(), why: why.into() }
}

/// Load cameras from a file or COLMAP folder, detecting which kind it is.
pub fn load_camera_file(path: &Path) -> Result<LoadedPath, RenderError> {
    if path.is_dir() {
        return load_colmap(path);
    }
    let text = std::fs::read_to_string(path).map_err(|e| file_err(path, format!("cannot read: {e}")))?;
    let json: Value = serde_json::from_str(&text).map_err(|e| {
        file_err(path, format!("not a camera file: expected JSON (aha cameras or nerfstudio transforms.json) or a COLMAP folder ({e})"))
    })?;
    let frames = match &json {
        Value::Array(a) => a,
        Value::Object(o) => o.get("frames").and_then(Value::as_array).ok_or_else(|| file_err(path, "no `frames` list"))?,
        _ => return Err(file_err(path, "expected a JSON object or list")),
    };
    let out = if frames.iter().any(|f| f.get("transform_matrix").is_some()) {
        load_nerfstudio(path, &json)?
    } else {
        load_aha_json(path, frames)?
    };
    if out.cameras.is_empty() {
        return Err(file_err(path, "holds no cameras"));
    }
    Ok(out)
}

fn numbers(v: &Value) -> Option<Vec<f64>> {
    match v {
        Value::Array(a) if a.iter().all(Value::is_number) => a.iter().map(Value::as_f64).collect(),
        Value::Array(a) => a.iter().map(numbers).collect::<Option<Vec<_>>>().map(|rows| rows.concat()),
        _ => None,
    }
}

fn num(v: &Value, key: &str) -> Option<f64> {
    v.get(key).and_then(Value::as_f64)
}

fn dim(path: &Path, i: usize, v: Option<f64>, what: &str) -> Result<u32, RenderError> {
    match v {
        Some(x) if x >= 1.0 && x <= crate::camera::MAX_SIDE as f64 && x.fract() == 0.0 => Ok(x as u32),
        Some(x) => Err(file_err(path, format!("frame {i}: {what} {x} is not an image size"))),
        None => Err(file_err(path, format!("frame {i}: no {what}"))),
    }
}

fn load_aha_json(path: &Path, frames: &[Value]) -> Result<LoadedPath, RenderError> {
    let mut out = LoadedPath::default();
    for (i, f) in frames.iter().enumerate() {
        let vm = f
            .get("viewmat")
            .and_then(numbers)
            .filter(|v| v.len() == 16)
            .ok_or_else(|| file_err(path, format!("frame {i}: `viewmat` must be a 4x4 matrix")))?;
        let (w, h) = (dim(path, i, num(f, "width"), "width")?, dim(path, i, num(f, "height"), "height")?);
        let k = if let Some(k) = f.get("K").and_then(numbers) {
            if k.len() != 9 {
                return Err(file_err(path, format!("frame {i}: `K` must be 3x3")));
            }
            Intrinsics { fx: k[0], fy: k[4], cx: k[2], cy: k[5], width: w, height: h }
        } else {
            let get = |key: &str| num(f, key).ok_or_else(|| file_err(path, format!("frame {i}: needs `K` or `{key}`")));
            Intrinsics { fx: get("fx")?, fy: get("fy")?, cx: get("cx")?, cy: get("cy")?, width: w, height: h }
        };
        let m = DMat4::from_cols_array(&vm.try_into().unwrap_or([0.0; 16])).transpose();
        let cam = Camera::from_matrix(m, k).map_err(|e| file_err(path, format!("frame {i}: {e}")))?;
        out.cameras.push(cam);
        out.names.push(f.get("name").and_then(Value::as_str).map_or_else(|| format!("{i:06}"), str::to_string));
    }
    Ok(out)
}

/// Write cameras in the aha JSON layout (so a render can be repeated, or split across machines exactly).
pub fn cameras_to_json(cameras: &[Camera]) -> Value {
    let frames: Vec<Value> = cameras
        .iter()
        .enumerate()
        .map(|(i, c)| {
            let m = c.world_to_camera.transpose().to_cols_array();
            let rows: Vec<Vec<f64>> = (0..4).map(|r| m[r * 4..r * 4 + 4].to_vec()).collect();
            let k = &c.intrinsics;
            serde_json::json!({
                "name": format!("{i:06}"),
                "viewmat": rows,
                "K": [[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]],
                "width": k.width,
                "height": k.height,
            })
        })
        .collect();
    serde_json::json!({ "convention": "OpenCV world-to-camera, row-major; pixel centres at +0.5", "frames": frames })
}

fn load_nerfstudio(path: &Path, json: &Value) -> Result<LoadedPath, RenderError> {
    let mut out = LoadedPath::default();
    if json.get("applied_transform").is_some() {
        out.notes.push("transforms.json has an `applied_transform`; poses are used as stored (in nerfstudio's world frame)".into());
    }
    let frames = json.get("frames").and_then(Value::as_array).ok_or_else(|| file_err(path, "no `frames` list"))?;
    let mut items = Vec::new();
    for (i, f) in frames.iter().enumerate() {
        let pick = |key: &str| num(f, key).or_else(|| num(json, key));
        let (w, h) = (dim(path, i, pick("w"), "w")?, dim(path, i, pick("h"), "h")?);
        let angle_fl = num(json, "camera_angle_x").map(|a| 0.5 * w as f64 / (0.5 * a).tan());
        let fx = pick("fl_x").or(angle_fl).ok_or_else(|| file_err(path, format!("frame {i}: no `fl_x` or `camera_angle_x`")))?;
        let fy = pick("fl_y").unwrap_or(fx);
        let k =
            Intrinsics { fx, fy, cx: pick("cx").unwrap_or(w as f64 / 2.0), cy: pick("cy").unwrap_or(h as f64 / 2.0), width: w, height: h };
        if ["k1", "k2", "p1", "p2"].iter().any(|d| pick(d).is_some_and(|v| v != 0.0)) && out.notes.iter().all(|n| !n.contains("distortion"))
        {
            out.notes.push("lens distortion in transforms.json is ignored (pinhole rendering)".into());
        }
        let m = f
            .get("transform_matrix")
            .and_then(numbers)
            .filter(|v| v.len() == 16)
            .ok_or_else(|| file_err(path, format!("frame {i}: `transform_matrix` must be 4x4")))?;
        let c2w_gl = DMat4::from_cols_array(&m.try_into().unwrap_or([0.0; 16])).transpose();
        // OpenGL camera axes (x right, y up, z back) -> OpenCV (x right, y down, z forward).
        let c2w = c2w_gl * DMat4::from_diagonal(DVec4::new(1.0, -1.0, -1.0, 1.0));
        let rot = DMat3::from_mat4(c2w);
        let centre = c2w.w_axis.truncate();
        let r = rot.transpose();
        let cam = Camera::new(r, -(r * centre), k).map_err(|e| file_err(path, format!("frame {i}: {e}")))?;
        let name = f.get("file_path").and_then(Value::as_str).map_or_else(|| format!("{i:06}"), str::to_string);
        items.push((name, cam));
    }
    items.sort_by(|a, b| a.0.cmp(&b.0));
    for (n, c) in items {
        out.names.push(n);
        out.cameras.push(c);
    }
    Ok(out)
}

/// COLMAP camera models: (name, number of parameters, is fisheye).
fn colmap_model(id: i64) -> Option<(&'static str, usize, bool)> {
    Some(match id {
        0 => ("SIMPLE_PINHOLE", 3, false),
        1 => ("PINHOLE", 4, false),
        2 => ("SIMPLE_RADIAL", 4, false),
        3 => ("RADIAL", 5, false),
        4 => ("OPENCV", 8, false),
        5 => ("OPENCV_FISHEYE", 8, true),
        6 => ("FULL_OPENCV", 12, false),
        7 => ("FOV", 5, true),
        8 => ("SIMPLE_RADIAL_FISHEYE", 4, true),
        9 => ("RADIAL_FISHEYE", 5, true),
        10 => ("THIN_PRISM_FISHEYE", 12, true),
        _ => return None,
    })
}

fn colmap_model_by_name(name: &str) -> Option<i64> {
    (0..=10).find(|&i| colmap_model(i).is_some_and(|m| m.0 == name))
}

struct ColmapCamera {
    model: i64,
    width: u64,
    height: u64,
    params: Vec<f64>,
}

fn colmap_intrinsics(path: &Path, id: i64, c: &ColmapCamera, notes: &mut Vec<String>) -> Result<Intrinsics, RenderError> {
    let (name, _, fisheye) = colmap_model(c.model).ok_or_else(|| file_err(path, format!("camera {id}: unknown model {}", c.model)))?;
    if fisheye {
        return Err(file_err(path, format!("camera {id}: fisheye model {name} cannot be rendered with a pinhole camera")));
    }
    let p = &c.params;
    let (fx, fy, cx, cy) = match c.model {
        0 | 2 | 3 => (p[0], p[0], p[1], p[2]),
        _ => (p[0], p[1], p[2], p[3]),
    };
    if c.model > 1 {
        let note = format!("camera {id}: {name} distortion is ignored (pinhole rendering)");
        if !notes.contains(&note) {
            notes.push(note);
        }
    }
    let too_big = |v: u64| v == 0 || v > crate::camera::MAX_SIDE as u64;
    if too_big(c.width) || too_big(c.height) {
        return Err(RenderError::ImageSize { width: c.width, height: c.height });
    }
    Ok(Intrinsics { fx, fy, cx, cy, width: c.width as u32, height: c.height as u32 })
}

fn find_colmap(dir: &Path) -> Option<(PathBuf, bool)> {
    for d in [dir.to_path_buf(), dir.join("sparse/0"), dir.join("sparse")] {
        if d.join("cameras.bin").is_file() && d.join("images.bin").is_file() {
            return Some((d, true));
        }
        if d.join("cameras.txt").is_file() && d.join("images.txt").is_file() {
            return Some((d, false));
        }
    }
    None
}

fn load_colmap(dir: &Path) -> Result<LoadedPath, RenderError> {
    let (model_dir, binary) = find_colmap(dir).ok_or_else(|| {
        file_err(dir, "a folder, but not a COLMAP model (no cameras.bin/images.bin or cameras.txt/images.txt, also under sparse/0)")
    })?;
    let (cams, images) = if binary { read_colmap_bin(&model_dir)? } else { read_colmap_txt(&model_dir)? };
    let mut out = LoadedPath::default();
    let mut items = Vec::with_capacity(images.len());
    let cam_file = model_dir.join(if binary { "cameras.bin" } else { "cameras.txt" });
    let img_file = model_dir.join(if binary { "images.bin" } else { "images.txt" });
    for (name, q, t, cam_id) in images {
        let c = cams
            .iter()
            .find(|(id, _)| *id == cam_id)
            .map(|(_, c)| c)
            .ok_or_else(|| file_err(&img_file, format!("image {name} uses camera {cam_id}, which is not in {}", cam_file.display())))?;
        let k = colmap_intrinsics(&cam_file, cam_id, c, &mut out.notes)?;
        let rot = DMat3::from_quat(DQuat::from_xyzw(q[1], q[2], q[3], q[0]).normalize());
        let cam = Camera::new(rot, DVec3::from(t), k).map_err(|e| file_err(&img_file, format!("image {name}: {e}")))?;
        items.push((name, cam));
    }
    if items.is_empty() {
        return Err(file_err(&img_file, "holds no images"));
    }
    items.sort_by(|a, b| a.0.cmp(&b.0));
    for (n, c) in items {
        out.names.push(n);
        out.cameras.push(c);
    }
    Ok(out)
}

type ColmapImages = Vec<(String, [f64; 4], [f64; 3], i64)>;

fn read_colmap_txt(dir: &Path) -> Result<(Vec<(i64, ColmapCamera)>, ColmapImages), RenderError> {
    let cam_path = dir.join("cameras.txt");
    let text = std::fs::read_to_string(&cam_path).map_err(|e| file_err(&cam_path, e.to_string()))?;
    let mut cams = Vec::new();
    for (no, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let w: Vec<&str> = line.split_whitespace().collect();
        let bad = |why: &str| file_err(&cam_path, format!("line {}: {why}", no + 1));
        if w.len() < 4 {
            return Err(bad("expected CAMERA_ID MODEL WIDTH HEIGHT PARAMS..."));
        }
        let id: i64 = w[0].parse().map_err(|_| bad("bad camera id"))?;
        let model = colmap_model_by_name(w[1]).ok_or_else(|| bad(&format!("unknown camera model {}", w[1])))?;
        let width: u64 = w[2].parse().map_err(|_| bad("bad width"))?;
        let height: u64 = w[3].parse().map_err(|_| bad("bad height"))?;
        let params: Vec<f64> = w[4..].iter().map(|v| v.parse()).collect::<Result<_, _>>().map_err(|_| bad("bad parameter"))?;
        let need = colmap_model(model).map_or(0, |m| m.1);
        if params.len() != need {
            return Err(bad(&format!("{} takes {need} parameters, {} given", w[1], params.len())));
        }
        cams.push((id, ColmapCamera { model, width, height, params }));
    }
    let img_path = dir.join("images.txt");
    let text = std::fs::read_to_string(&img_path).map_err(|e| file_err(&img_path, e.to_string()))?;
    let mut images = Vec::new();
    let mut lines = text.lines().enumerate().filter(|(_, l)| !l.trim_start().starts_with('#'));
    while let Some((no, line)) = lines.next() {
        let line = line.trim();
        if line.is_empty() {
            continue;
        }
        let w: Vec<&str> = line.split_whitespace().collect();
        let bad = |why: &str| file_err(&img_path, format!("line {}: {why}", no + 1));
        if w.len() < 10 {
            return Err(bad("expected IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME"));
        }
        let f: Vec<f64> = w[1..8].iter().map(|v| v.parse()).collect::<Result<_, _>>().map_err(|_| bad("bad pose value"))?;
        let cam: i64 = w[8].parse().map_err(|_| bad("bad camera id"))?;
        images.push((w[9..].join(" "), [f[0], f[1], f[2], f[3]], [f[4], f[5], f[6]], cam));
        // The 2D points line follows (possibly empty).
        lines.next();
    }
    Ok((cams, images))
}

struct Cursor<'a> {
    b: &'a [u8],
    at: usize,
    path: &'a Path,
}

impl Cursor<'_> {
    fn take(&mut self, n: usize) -> Result<&[u8], RenderError> {
        if self.b.len() - self.at < n {
            return Err(file_err(self.path, format!("truncated at byte {} (needs {n} more)", self.at)));
        }
        let s = &self.b[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u64(&mut self) -> Result<u64, RenderError> {
        self.take(8).map(|s| u64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
    }
    fn i32(&mut self) -> Result<i32, RenderError> {
        self.take(4).map(|s| i32::from_le_bytes(s.try_into().unwrap_or([0; 4])))
    }
    fn f64(&mut self) -> Result<f64, RenderError> {
        self.take(8).map(|s| f64::from_le_bytes(s.try_into().unwrap_or([0; 8])))
    }
    fn count(&mut self, min_record: usize) -> Result<usize, RenderError> {
        let n = self.u64()?;
        let left = (self.b.len() - self.at) as u64;
        if n.saturating_mul(min_record as u64) > left {
            return Err(file_err(self.path, format!("claims {n} records, more than its {left} remaining bytes can hold")));
        }
        Ok(n as usize)
    }
}

fn read_colmap_bin(dir: &Path) -> Result<(Vec<(i64, ColmapCamera)>, ColmapImages), RenderError> {
    let cam_path = dir.join("cameras.bin");
    let bytes = std::fs::read(&cam_path).map_err(|e| file_err(&cam_path, e.to_string()))?;
    let mut c = Cursor { b: &bytes, at: 0, path: &cam_path };
    let n = c.count(24)?;
    let mut cams = Vec::with_capacity(n);
    for _ in 0..n {
        let id = c.i32()? as i64;
        let model = c.i32()? as i64;
        let width = c.u64()?;
        let height = c.u64()?;
        let (_, np, _) = colmap_model(model).ok_or_else(|| file_err(&cam_path, format!("camera {id}: unknown model id {model}")))?;
        let params = (0..np).map(|_| c.f64()).collect::<Result<Vec<_>, _>>()?;
        cams.push((id, ColmapCamera { model, width, height, params }));
    }
    let img_path = dir.join("images.bin");
    let bytes = std::fs::read(&img_path).map_err(|e| file_err(&img_path, e.to_string()))?;
    let mut c = Cursor { b: &bytes, at: 0, path: &img_path };
    let n = c.count(4 + 56 + 4 + 1 + 8)?;
    let mut images = Vec::with_capacity(n);
    for _ in 0..n {
        let _id = c.i32()?;
        let q = [c.f64()?, c.f64()?, c.f64()?, c.f64()?];
        let t = [c.f64()?, c.f64()?, c.f64()?];
        let cam = c.i32()? as i64;
        let rest = &c.b[c.at..];
        let end = rest.iter().position(|&b| b == 0).ok_or_else(|| file_err(&img_path, "unterminated image name"))?;
        let name = String::from_utf8_lossy(&rest[..end]).into_owned();
        c.at += end + 1;
        let points = c.count(24)?;
        c.take(points * 24)?;
        images.push((name, q, t, cam));
    }
    Ok((cams, images))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("splat-render-paths-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn orbit_keeps_radius_and_looks_at_the_target() {
        let k = Intrinsics::from_fov_y(64, 48, 50.0);
        let o = Orbit {
            target: DVec3::new(1.0, 2.0, 3.0),
            radius: 4.0,
            elevation_deg: 30.0,
            start_azimuth_deg: 0.0,
            turns: 1.0,
            frames: 12,
            up: DVec3::Z,
        };
        let cams = orbit(&o, k).unwrap();
        assert_eq!(cams.len(), 12);
        for c in &cams {
            assert!(((c.position() - o.target).length() - 4.0).abs() < 1e-9);
            let (u, v, _) = c.project(o.target).unwrap();
            assert!((u - 32.0).abs() < 1e-9 && (v - 24.0).abs() < 1e-9);
            assert!((c.position().z - 3.0 - 2.0).abs() < 1e-9, "30° elevation at radius 4 is 2 above");
        }
    }

    #[test]
    fn follow_stays_behind_a_walker_and_is_smooth() {
        let k = Intrinsics::from_fov_y(64, 48, 50.0);
        let mut seed = 1u64;
        let centres: Vec<DVec3> = (0..90)
            .map(|i| {
                seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
                let jitter = ((seed >> 33) as f64 / (1u64 << 31) as f64 - 0.5) * 0.02;
                DVec3::new(i as f64 * 0.04, jitter, 1.0)
            })
            .collect();
        let f = Follow { distance: 3.0, height: 1.0, side_deg: 0.0, smoothing_s: 0.5, fps: 30.0, up: DVec3::Z };
        let cams = follow(&f, &centres, k).unwrap();
        for (c, p) in cams.iter().zip(&centres) {
            assert!(c.position().x < p.x - 2.0, "camera behind the walker (walking along +x)");
            assert!(c.project(*p).is_some());
        }
        let max_jump = cams.windows(2).map(|w| (w[1].position() - w[0].position()).length()).fold(0.0, f64::max);
        assert!(max_jump < 0.08, "camera moves smoothly ({max_jump})");
    }

    #[test]
    fn json_round_trip_and_colmap_text_and_binary_agree() {
        let k = Intrinsics::from_fov_y(64, 48, 50.0);
        let o =
            Orbit { target: DVec3::ZERO, radius: 2.0, elevation_deg: 10.0, start_azimuth_deg: 5.0, turns: 0.5, frames: 3, up: DVec3::Z };
        let cams = orbit(&o, k).unwrap();
        let d = tmp("json");
        let p = d.join("cameras.json");
        std::fs::write(&p, cameras_to_json(&cams).to_string()).unwrap();
        let back = load_camera_file(&p).unwrap();
        for (a, b) in cams.iter().zip(&back.cameras) {
            assert!((a.world_to_camera - b.world_to_camera).abs().to_cols_array().iter().all(|v| *v < 1e-12));
            assert_eq!(a.intrinsics, b.intrinsics);
        }

        let txt = tmp("colmap-txt");
        std::fs::write(txt.join("cameras.txt"), "# c\n1 PINHOLE 64 48 50 51 32 24\n2 SIMPLE_RADIAL 64 48 40 30 20 0.1\n").unwrap();
        std::fs::write(
            txt.join("images.txt"),
            "# i\n2 0.9238795 0 0.3826834 0 1 2 3 2 b.png\n\n1 1 0 0 0 0.5 0 4 1 a.png\n10 20 -1 30 40 -1\n",
        )
        .unwrap();
        let t = load_camera_file(&txt).unwrap();
        assert_eq!(t.names, vec!["a.png", "b.png"]);
        assert_eq!(t.cameras[0].intrinsics.fy, 51.0);
        assert_eq!(t.cameras[1].intrinsics.fx, 40.0);
        assert!(t.notes.iter().any(|n| n.contains("SIMPLE_RADIAL")));
        assert!((t.cameras[0].position() - DVec3::new(-0.5, 0.0, -4.0)).length() < 1e-12);

        let bin = tmp("colmap-bin");
        let mut cb = Vec::new();
        cb.extend(2u64.to_le_bytes());
        for (id, model, params) in [(1i32, 1i32, vec![50.0f64, 51.0, 32.0, 24.0]), (2, 2, vec![40.0, 30.0, 20.0, 0.1])] {
            cb.extend(id.to_le_bytes());
            cb.extend(model.to_le_bytes());
            cb.extend(64u64.to_le_bytes());
            cb.extend(48u64.to_le_bytes());
            for p in params {
                cb.extend(p.to_le_bytes());
            }
        }
        std::fs::write(bin.join("cameras.bin"), &cb).unwrap();
        let mut ib = Vec::new();
        ib.extend(2u64.to_le_bytes());
        for (id, q, tr, cam, name) in [
            (2i32, [0.9238795f64, 0.0, 0.3826834, 0.0], [1.0f64, 2.0, 3.0], 2i32, "b.png"),
            (1, [1.0, 0.0, 0.0, 0.0], [0.5, 0.0, 4.0], 1, "a.png"),
        ] {
            ib.extend(id.to_le_bytes());
            for v in q.iter().chain(&tr) {
                ib.extend(v.to_le_bytes());
            }
            ib.extend(cam.to_le_bytes());
            ib.extend(name.as_bytes());
            ib.push(0);
            ib.extend(1u64.to_le_bytes());
            ib.extend(10.0f64.to_le_bytes());
            ib.extend(20.0f64.to_le_bytes());
            ib.extend((-1i64).to_le_bytes());
        }
        std::fs::write(bin.join("images.bin"), &ib).unwrap();
        let b = load_camera_file(&bin).unwrap();
        assert_eq!(b.names, t.names);
        for (x, y) in b.cameras.iter().zip(&t.cameras) {
            assert!((x.world_to_camera - y.world_to_camera).abs().to_cols_array().iter().all(|v| *v < 1e-6));
            assert_eq!(x.intrinsics, y.intrinsics);
        }
        // Truncated and forged binary files are errors.
        std::fs::write(bin.join("images.bin"), &ib[..ib.len() - 5]).unwrap();
        assert!(load_camera_file(&bin).is_err());
        let mut forged = ib.clone();
        forged[..8].copy_from_slice(&u64::MAX.to_le_bytes());
        std::fs::write(bin.join("images.bin"), &forged).unwrap();
        assert!(load_camera_file(&bin).unwrap_err().to_string().contains("claims"));
    }

    #[test]
    fn nerfstudio_poses_flip_to_opencv() {
        let d = tmp("ns");
        let p = d.join("transforms.json");
        // Camera at (0, 0, 5) looking down -z (OpenGL identity rotation): it sees the origin in the image centre.
        std::fs::write(
            &p,
            r#"{"fl_x": 50, "fl_y": 50, "cx": 32, "cy": 24, "w": 64, "h": 48,
                "frames": [{"file_path": "f1.png", "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,5],[0,0,0,1]]}]}"#,
        )
        .unwrap();
        let l = load_camera_file(&p).unwrap();
        let c = &l.cameras[0];
        let (u, v, z) = c.project(DVec3::ZERO).unwrap();
        assert!((u - 32.0).abs() < 1e-9 && (v - 24.0).abs() < 1e-9 && (z - 5.0).abs() < 1e-9);
        let (_, v_up, _) = c.project(DVec3::new(0.0, 1.0, 0.0)).unwrap();
        assert!(v_up < 24.0, "+y (OpenGL up) is up in the image");
    }

    #[test]
    fn unknown_or_broken_camera_files_are_clear_errors() {
        let d = tmp("bad");
        let p = d.join("cams.json");
        std::fs::write(&p, "not json").unwrap();
        assert!(load_camera_file(&p).unwrap_err().to_string().contains("cams.json"));
        std::fs::write(&p, r#"{"frames": [{"viewmat": [1,2,3], "width": 4, "height": 4, "fx": 1, "fy": 1, "cx": 1, "cy": 1}]}"#).unwrap();
        assert!(load_camera_file(&p).unwrap_err().to_string().contains("viewmat"));
        std::fs::write(&p, r#"{"frames": [{"viewmat": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]], "width": 0, "height": 4, "fx": 1, "fy": 1, "cx": 1, "cy": 1}]}"#).unwrap();
        assert!(load_camera_file(&p).unwrap_err().to_string().contains("width"));
        assert!(load_camera_file(&d).unwrap_err().to_string().contains("COLMAP"));
        assert!(load_camera_file(&d.join("missing.json")).is_err());
    }
}
