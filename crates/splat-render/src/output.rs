//! Writing frames: 8-bit PNG (RGB, or RGBA with the render's alpha), EXR (RGBA f32 plus a `Z` depth channel), and
//! MP4 through an installed `ffmpeg`. Every file is written to a temporary name and renamed into place.

use crate::RenderError;
use crate::raster::Frame;
use std::path::{Path, PathBuf};
use std::process::Command;

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0).round() as u8
}

/// Write the frame's colour as an 8-bit PNG (RGBA when `with_alpha`, the alpha being `1 - T`).
pub fn write_png(frame: &Frame, path: &Path, with_alpha: bool) -> Result<(), RenderError> {
    let (w, h) = (frame.width, frame.height);
    let n = (w * h) as usize;
    let channels = if with_alpha { 4 } else { 3 };
    let mut buf = Vec::with_capacity(n * channels);
    for i in 0..n {
        buf.extend(frame.rgb[i * 3..i * 3 + 3].iter().map(|&v| to_u8(v)));
        if with_alpha {
            buf.push(to_u8(frame.alpha[i]));
        }
    }
    let color = if with_alpha { image::ExtendedColorType::Rgba8 } else { image::ExtendedColorType::Rgb8 };
    gs_core::write_atomically(path, |out| {
        let enc = image::codecs::png::PngEncoder::new(out);
        image::ImageEncoder::write_image(enc, &buf, w, h, color).map_err(std::io::Error::other)
    })
    .map_err(RenderError::Write)
}

/// Write an OpenEXR file with channels R, G, B, A and Z (expected depth), all f32.
pub fn write_exr(frame: &Frame, path: &Path) -> Result<(), RenderError> {
    use exr::prelude::*;
    let (w, h) = (frame.width as usize, frame.height as usize);
    let channel = |name: &str, f: &dyn Fn(usize) -> f32| AnyChannel::new(name, FlatSamples::F32((0..w * h).map(f).collect()));
    let channels = AnyChannels::sort(
        vec![
            channel("R", &|i| frame.rgb[i * 3]),
            channel("G", &|i| frame.rgb[i * 3 + 1]),
            channel("B", &|i| frame.rgb[i * 3 + 2]),
            channel("A", &|i| frame.alpha[i]),
            channel("Z", &|i| frame.depth[i]),
        ]
        .into(),
    );
    let layer = Layer::new((w, h), LayerAttributes::named("rgba"), Encoding::SMALL_LOSSLESS, channels);
    let image = Image::from_layer(layer);
    gs_core::write_atomically(path, |out| image.write().to_buffered(out).map_err(std::io::Error::other)).map_err(RenderError::Write)
}

/// The `ffmpeg` executable, if one is on the PATH.
pub fn find_ffmpeg() -> Option<PathBuf> {
    let out = Command::new("ffmpeg").arg("-version").output().ok()?;
    out.status.success().then(|| PathBuf::from("ffmpeg"))
}

/// Encode `frames/%06d.png` (starting at `first`) into an H.264 MP4 with `ffmpeg`.
pub fn encode_video(frames_dir: &Path, first: usize, fps: f64, output: &Path) -> Result<(), RenderError> {
    let ffmpeg = find_ffmpeg().ok_or_else(|| {
        RenderError::Video(
            "ffmpeg is not installed (Debian/Ubuntu: `apt-get install ffmpeg`); the PNG frames are written, only the video is missing"
                .into(),
        )
    })?;
    let name = output.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_else(|| "video.mp4".into());
    let tmp = output.with_file_name(format!(".{name}.partial-{}.mp4", std::process::id()));
    let status = Command::new(ffmpeg)
        .args(["-y", "-loglevel", "error", "-framerate"])
        .arg(format!("{fps}"))
        .arg("-start_number")
        .arg(first.to_string())
        .arg("-i")
        .arg(frames_dir.join("%06d.png"))
        .args(["-c:v", "libx264", "-pix_fmt", "yuv420p", "-vf", "pad=ceil(iw/2)*2:ceil(ih/2)*2"])
        .arg(&tmp)
        .status()
        .map_err(|e| RenderError::Video(format!("cannot run ffmpeg: {e}")))?;
    if !status.success() {
        let _ = std::fs::remove_file(&tmp);
        return Err(RenderError::Video(format!("ffmpeg failed ({status}) while writing {}", output.display())));
    }
    std::fs::rename(&tmp, output).map_err(|e| RenderError::Io { path: output.to_path_buf(), source: e })
}
