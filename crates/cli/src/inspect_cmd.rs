//! `aha inspect` and `aha convert`: summaries of scenes and artifacts, and conversion between scene formats.

use anyhow::{Result, bail};
use gs_core::artifact::Artifact;
use gs_core::stats::CloudSummary;
use gs_core::{ReadOptions, Track, read_scene, write_scene};
use std::path::Path;

pub fn inspect(file: &Path, json: bool, drop_invalid: bool) -> Result<()> {
    if gs_core::npz::is_npz_file(file)? {
        let m = gs_core::motion::Motion::read(file, gs_avatar::pose::names_by_count)?;
        let summary = m.summary();
        if json {
            let v = serde_json::json!({"file": file, "kind": "motion", "summary": summary});
            println!("{}", serde_json::to_string_pretty(&v)?);
        } else {
            println!("file:          {}", file.display());
            print!("{summary}");
        }
        return Ok(());
    }
    if gs_core::artifact::is_artifact_file(file)? {
        let a = Artifact::open(file)?;
        let track = if a.format() == Some(gs_core::track::TRACK_FORMAT) { Some(Track::open(file)?) } else { None };
        let frame0 = match &track {
            Some(t) if t.frame_count > 0 => Some(CloudSummary::of(&t.frame_cloud(0)?)),
            _ => None,
        };
        if json {
            let tensors: serde_json::Map<String, serde_json::Value> = a
                .order
                .iter()
                .map(|n| {
                    let t = &a.tensors[n];
                    (n.clone(), serde_json::json!({"dtype": t.dtype.name(), "shape": t.shape}))
                })
                .collect();
            let v = serde_json::json!({"file": file, "kind": "artifact", "metadata": a.metadata, "tensors": tensors, "frame0": frame0});
            println!("{}", serde_json::to_string_pretty(&v)?);
            return Ok(());
        }
        println!("file:          {}", file.display());
        println!(
            "format:        {} (version {})",
            a.format().unwrap_or("(none: plain safetensors)"),
            a.metadata.get("format_version").map_or("?", String::as_str)
        );
        for (k, v) in &a.metadata {
            if k != "format" && k != "format_version" {
                println!("{:<14} {v}", format!("{k}:"));
            }
        }
        println!("tensors:");
        for n in &a.order {
            let t = &a.tensors[n];
            println!("  {n:<24} {} {:?}", t.dtype.name(), t.shape);
        }
        if let Some(s) = frame0 {
            println!("frame 0:");
            for line in s.to_string().lines() {
                println!("  {line}");
            }
        }
        return Ok(());
    }
    let scene = read_scene(file, &ReadOptions { drop_invalid })?;
    let summary = CloudSummary::of(&scene.cloud);
    if json {
        let v = serde_json::json!({"file": file, "kind": "scene", "format": scene.format.to_string(), "dropped_invalid": scene.dropped, "summary": summary});
        println!("{}", serde_json::to_string_pretty(&v)?);
    } else {
        println!("file:          {}", file.display());
        println!("format:        {}", scene.format);
        if scene.dropped > 0 {
            println!("dropped:       {} Gaussians with invalid values", scene.dropped);
        }
        print!("{summary}");
    }
    Ok(())
}

pub fn convert(input: &Path, output: &Path, drop_invalid: bool, frame: Option<usize>, sh_degree: Option<u8>) -> Result<()> {
    let mut cloud = if gs_core::artifact::is_artifact_file(input)? {
        let format = Artifact::open(input)?.format().map(str::to_string);
        if format.as_deref() == Some(gs_avatar::avatar::AVATAR_FORMAT) {
            if frame.is_some() {
                bail!("{} is an avatar (canonical Gaussians); --frame applies to Gaussian tracks", input.display());
            }
            gs_avatar::avatar::Avatar::read(input)?.gaussians
        } else {
            let Some(t) = frame else {
                bail!("{} is an artifact; give --frame T to export one frame of a Gaussian track", input.display());
            };
            Track::open(input)?.frame_cloud(t)?
        }
    } else {
        if frame.is_some() {
            bail!("--frame applies to Gaussian tracks, and {} is a scene file", input.display());
        }
        let scene = read_scene(input, &ReadOptions { drop_invalid })?;
        if scene.dropped > 0 {
            eprintln!("aha: dropped {} Gaussians with invalid values from {}", scene.dropped, input.display());
        }
        scene.cloud
    };
    if let Some(d) = sh_degree {
        cloud.set_sh_degree(d);
    }
    let format = gs_core::WriteFormat::from_path(output)?;
    if format == gs_core::WriteFormat::Splat && cloud.sh_degree > 0 {
        eprintln!("aha: .splat keeps only the base colour; SH degree {} bands are dropped", cloud.sh_degree);
    }
    write_scene(output, &cloud)?;
    eprintln!("aha: wrote {} Gaussians to {}", cloud.len(), output.display());
    Ok(())
}
