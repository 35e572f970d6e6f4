//! Writing frames: 8-bit PNG (RGB, or RGBA with the render's alpha), EXR (RGBA f32 plus a `Z` depth channel), and
//! videos: MP4 through an installed `ffmpeg`, or an animated PNG (APNG, written here with the `png` crate, so a
//! machine without ffmpeg still gets a video every browser plays). Every file is written to a temporary name and
//! renamed into place.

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

/// How a video is encoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum VideoFormat {
    /// H.264 MP4 through ffmpeg.
    Mp4,
    /// Animated PNG, lossless, pure Rust.
    Apng,
}

impl VideoFormat {
    /// The format an output name asks for: `.png` / `.apng` is an animated PNG, anything else MP4.
    pub fn of(path: &Path) -> VideoFormat {
        match path.extension().and_then(|e| e.to_str()).map(str::to_ascii_lowercase).as_deref() {
            Some("png" | "apng") => VideoFormat::Apng,
            _ => VideoFormat::Mp4,
        }
    }
}

/// Encode the frames `frames_dir/%06d.png` from `first` on into `output`: an animated PNG when its name ends in
/// `.png`/`.apng`; otherwise an MP4 with ffmpeg, or, when ffmpeg is not installed, an animated PNG beside it
/// (`output` with the extension `.apng`). Returns the file written.
pub fn write_video(frames_dir: &Path, first: usize, fps: f64, output: &Path) -> Result<PathBuf, RenderError> {
    match VideoFormat::of(output) {
        VideoFormat::Apng => encode_apng(frames_dir, first, fps, output).map(|_| output.to_path_buf()),
        VideoFormat::Mp4 if find_ffmpeg().is_some() => encode_video(frames_dir, first, fps, output).map(|_| output.to_path_buf()),
        VideoFormat::Mp4 => {
            let apng = output.with_extension("apng");
            encode_apng(frames_dir, first, fps, &apng)?;
            Ok(apng)
        }
    }
}

/// The frame files `frames_dir/%06d.png` from `first` on, up to the first missing number.
fn frame_files(frames_dir: &Path, first: usize) -> Vec<PathBuf> {
    (first..).map(|k| frames_dir.join(format!("{k:06}.png"))).take_while(|p| p.is_file()).collect()
}

/// The frame delay of an APNG at `fps` as the `u16` fraction the format stores (seconds = num / den).
fn apng_delay(fps: f64) -> (u16, u16) {
    if (fps - fps.round()).abs() < 1e-9 && (1.0..=65535.0).contains(&fps) {
        (1, fps.round() as u16)
    } else {
        (100, (fps * 100.0).round().clamp(1.0, 65535.0) as u16)
    }
}

/// Encode `frames_dir/%06d.png` from `first` on into an animated PNG at `fps`, looping. Every frame must have the
/// first one's size; RGB and RGBA frames are both accepted (the video has the first frame's channels).
pub fn encode_apng(frames_dir: &Path, first: usize, fps: f64, output: &Path) -> Result<(), RenderError> {
    if !(fps.is_finite() && fps > 0.0) {
        return Err(RenderError::Video(format!("the frame rate must be a positive number, not {fps}")));
    }
    let files = frame_files(frames_dir, first);
    let Some(head) = files.first() else {
        return Err(RenderError::Video(format!("no frames {}/{first:06}.png onwards to encode", frames_dir.display())));
    };
    let read = |p: &Path| image::open(p).map_err(|e| RenderError::Image { path: p.to_path_buf(), why: e.to_string() });
    let probe = read(head)?;
    let (w, h, alpha) = (probe.width(), probe.height(), probe.color().has_alpha());
    let n = u32::try_from(files.len()).map_err(|_| RenderError::Video(format!("{} frames are too many for an APNG", files.len())))?;
    let (num, den) = apng_delay(fps);
    gs_core::write_atomically(output, |out| {
        let io = |e: png::EncodingError| std::io::Error::other(e);
        let mut enc = png::Encoder::new(std::io::BufWriter::new(out), w, h);
        enc.set_color(if alpha { png::ColorType::Rgba } else { png::ColorType::Rgb });
        enc.set_depth(png::BitDepth::Eight);
        enc.set_compression(png::Compression::Fast);
        enc.set_animated(n, 0).map_err(io)?;
        enc.set_frame_delay(num, den).map_err(io)?;
        let mut writer = enc.write_header().map_err(io)?;
        for p in &files {
            let img = read(p).map_err(std::io::Error::other)?;
            if (img.width(), img.height()) != (w, h) {
                return Err(std::io::Error::other(format!(
                    "{}: the frame is {}x{}, the first frame {w}x{h}",
                    p.display(),
                    img.width(),
                    img.height()
                )));
            }
            let data = if alpha { img.into_rgba8().into_raw() } else { img.into_rgb8().into_raw() };
            writer.write_image_data(&data).map_err(io)?;
        }
        writer.finish().map_err(io)
    })
    .map_err(RenderError::Write)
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn apng_holds_every_frame_at_the_frame_rate() {
        let dir = std::env::temp_dir().join(format!("aha-apng-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        for k in 0..3u8 {
            let img = image::RgbImage::from_fn(4, 2, |x, _| image::Rgb([k * 80, x as u8 * 60, 7]));
            img.save(dir.join(format!("{:06}.png", 5 + k as usize))).unwrap();
        }
        let out = dir.join("clip.png");
        assert_eq!(write_video(&dir, 5, 30.0, &out).unwrap(), out);
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&out).unwrap()));
        let mut reader = dec.read_info().unwrap();
        let info = reader.info();
        let anim = info.animation_control.unwrap();
        assert_eq!((info.width, info.height, anim.num_frames, anim.num_plays), (4, 2, 3, 0));
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        for k in 0..3u8 {
            reader.next_frame(&mut buf).unwrap();
            let fc = reader.info().frame_control.unwrap();
            assert_eq!((fc.delay_num, fc.delay_den), (1, 30));
            assert_eq!(&buf[..6], &[k * 80, 0, 7, k * 80, 60, 7], "frame {k}");
        }
        // A frame of another size is an error naming it, and nothing is left behind.
        image::RgbImage::new(3, 3).save(dir.join("000008.png")).unwrap();
        let bad = dir.join("bad.apng");
        let err = encode_apng(&dir, 5, 30.0, &bad).unwrap_err().to_string();
        assert!(err.contains("000008.png") && err.contains("3x3"), "{err}");
        assert!(!bad.exists());
        assert!(encode_apng(&dir, 50, 30.0, &bad).is_err());
        assert_eq!(apng_delay(29.97), (100, 2997));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
