//! `aha demo`: the AHA demo as an `aha run` pipeline. In a generated furnished room (layout `--room`, a CC0 scene
//! made by the project's own code) the default avatar enters through the door, walks around the furniture to the
//! sofa, sits on it, stays, stands up, walks to the table and reaches onto it; the motion is refined against the
//! room and rendered with a follow and an orbit camera. The pipeline file is written to OUT/pipeline.toml, so
//! `aha run OUT/pipeline.toml` re-runs it (cached) and a user can copy and edit it.

use std::path::Path;

use anyhow::{Context, Result, bail};
use gs_core::procedural::FurnishedTruth;

/// The demo's pipeline file for layout `room`, motion seed `seed`, image size `size`; its script is `visit.toml`
/// beside it ([`motion_latent::visit`]).
pub fn pipeline(room: u64, seed: u64, size: &str) -> String {
    format!(
        r#"# The aha demo: `aha run pipeline.toml` re-runs it, skipping what is up to date. Edit and re-run.
out = "."

[scene]
generate = "room"               # `aha scene room`: the furnished default room (generated, with two captured objects)
seed = {room}

[motion]
script = "visit.toml"           # door -> sofa, sit, stay, stand, reach onto the table
seed = {seed}
controller = "policy"           # walks by the shipped locomotion policy; "optimise" for latent optimisation

[refine]
off = false

[render]
cameras = ["follow", "orbit"]
size = "{size}"
background = "0.85,0.9,0.97"
up = "z"
follow_side = 35                # the follow camera looks down from 4 m (a room's walls would hide the body)
follow_height = 4.0
follow_distance = 1.2
elevation = 60                  # the orbit camera looks down into the room
"#
    )
}

/// The refinement off | on still ([`splat_render::compare::off_on_still`]) at the seated frame of OUT's motion
/// ([`gs_core::motion::Motion::seated_frame`]), seen from in front of the sofa. `None` when the motion has no sit.
fn refine_still(out: &Path, truth: &FurnishedTruth, still: &Path) -> Result<Option<usize>> {
    let motion = gs_core::motion::Motion::read(&out.join("motion.npz"), |_| None)?;
    let Some(frame) = motion.seated_frame() else { return Ok(None) };
    let posed = gs_core::Track::open(&out.join("posed_gaussians.bin"))?;
    let refined = gs_core::Track::open(&out.join("refined_gaussians.bin"))?;
    let scene = gs_core::read_scene(&out.join("scene.ply"), &gs_core::ReadOptions::default())?.cloud;
    let facing = truth.seats.iter().find(|s| s.kind == gs_core::procedural::SeatKind::Sofa).and_then(|s| s.facing).unwrap_or([0.0, 1.0]);
    let opts = splat_render::RenderOptions { background: [0.85, 0.9, 0.97], ..Default::default() };
    let view = splat_render::compare::StillView {
        facing: glam::DVec3::new(facing[0], facing[1], 0.0),
        up: glam::DVec3::Z,
        size: (640, 480),
        close_up: Default::default(),
    };
    splat_render::compare::off_on_still(&scene, [&posed, &refined], frame, &view, &opts, still)?;
    Ok(Some(frame))
}

/// Write OUT/pipeline.toml and run it with `run_pipeline`.
pub fn run(out: &Path, size: &str, seed: u64, room: u64, run_pipeline: impl Fn(&Path) -> Result<()>) -> Result<()> {
    let Some((room, truth)) = motion_latent::visit::first_visitable(room, 64) else {
        bail!("no furnished layout from {room} to {} has a sofa and a table", room + 63)
    };
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let script = motion_latent::visit::visit_script(&truth).context("the layout has no sofa and table to visit")?;
    let file = out.join("pipeline.toml");
    gs_core::write_text_if_changed(&out.join("visit.toml"), &script)?;
    gs_core::write_text_if_changed(&file, &pipeline(room, seed, size))?;
    eprintln!("aha demo: layout {room}: {}; running {}", truth.summary(), file.display());
    run_pipeline(&file)?;
    let still = out.join("refine_off_on.png");
    match refine_still(out, &truth, &still)? {
        Some(frame) => eprintln!("aha demo: {}: frame {frame} (seated), refinement off | on", still.display()),
        None => eprintln!("aha demo: no seated frame in the motion, so no refinement off | on still"),
    }
    let ext = if splat_render::output::find_ffmpeg().is_some() { "mp4" } else { "apng" };
    eprintln!(
        "aha demo: done; see {} and {}, the figures in {}; `aha run {}` re-runs it",
        out.join(format!("follow.{ext}")).display(),
        out.join(format!("orbit.{ext}")).display(),
        out.join("metrics.json").display(),
        file.display()
    );
    Ok(())
}
