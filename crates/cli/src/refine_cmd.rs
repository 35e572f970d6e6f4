//! `aha refine`: contact refinement of a posed track against its scene (`contact_refine::refine`), or a copy of it
//! with `--off`; `--report` writes the metrics of input and output as JSON.

use anyhow::Result;
use contact_refine::{InputPaths, Inputs, Mode, RefineParams, refine};
use gs_avatar::avatar::Avatar;
use gs_avatar::pose::names_by_count;
use gs_core::motion::Motion;
use gs_core::{ReadOptions, Track, read_scene};
use navmap::NavMap;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct RefineArgs {
    /// The posed track (posed_gaussians.bin)
    #[arg(long, value_name = "FILE")]
    pub track: PathBuf,
    /// The motion the track was posed with (joints for contact detection, or its `contacts`)
    #[arg(long, value_name = "FILE")]
    pub motion: PathBuf,
    /// The avatar the track was posed from (its contact parts)
    #[arg(long, value_name = "FILE")]
    pub avatar: PathBuf,
    /// The scene (any scene format)
    #[arg(long, value_name = "FILE")]
    pub scene: PathBuf,
    /// The scene's navmap (scene_to_nav, floater filters, φ)
    #[arg(long, value_name = "FILE")]
    pub navmap: PathBuf,
    /// Output track (refined_gaussians.bin)
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
    /// `spread` (one translation per part, spread to its neighbours) or `paper` (one per contact Gaussian)
    #[arg(long, value_enum, default_value_t = Mode::Spread)]
    pub mode: Mode,
    /// Copy the track unchanged (refinement off); with --report, the metrics of the posed track
    #[arg(long)]
    pub off: bool,
    /// Write the metrics of the input and output tracks (and the timings) as JSON
    #[arg(long, value_name = "FILE")]
    pub report: Option<PathBuf>,
    /// Write the motion with the contacts used (detected, or its own) as a `contacts` key
    #[arg(long, value_name = "FILE")]
    pub write_contacts: Option<PathBuf>,
    /// β of the soft distance d_β, 1/m
    #[arg(long, default_value_t = 400.0)]
    pub beta: f64,
    /// r: clearance non-contact Gaussians keep from the scene, metres
    #[arg(long, default_value_t = 0.01)]
    pub clearance: f64,
    #[arg(long, default_value_t = 1.0)]
    pub lambda_snap: f64,
    #[arg(long, default_value_t = 1.0)]
    pub lambda_dist: f64,
    #[arg(long, default_value_t = 100.0)]
    pub lambda_pen: f64,
    #[arg(long, default_value_t = 0.01)]
    pub lambda_reg: f64,
    #[arg(long, default_value_t = 1.0)]
    pub lambda_smooth: f64,
    /// τ_v of contact detection, m/s
    #[arg(long, default_value_t = 0.15)]
    pub tau_v: f64,
    /// τ_a of contact detection, m/s²
    #[arg(long, default_value_t = 3.0)]
    pub tau_a: f64,
    /// Height gate of contact detection: metres above the lowest the part gets in the motion
    #[arg(long, default_value_t = 0.05)]
    pub gate: f64,
    /// Contact detection: metres above touching beyond which a part is never in contact
    #[arg(long, default_value_t = 0.15)]
    pub max_contact_height: f64,
    /// Spread falloff radius, metres (spread mode)
    #[arg(long, default_value_t = 0.4)]
    pub spread_radius: f64,
    /// Gaussians per part the spread solve evaluates
    #[arg(long, default_value_t = 64)]
    pub samples: usize,
    #[arg(long, default_value_t = 60)]
    pub max_iterations: usize,
    /// Stop when no frame's translation changes by more than this, metres
    #[arg(long, default_value_t = 1e-4)]
    pub step_tol: f64,
}

impl RefineArgs {
    fn params(&self) -> RefineParams {
        let mut p = RefineParams {
            mode: self.mode,
            beta: self.beta,
            clearance_m: self.clearance,
            lambda_snap: self.lambda_snap,
            lambda_dist: self.lambda_dist,
            lambda_pen: self.lambda_pen,
            spread_radius_m: self.spread_radius,
            samples_per_part: self.samples,
            ..RefineParams::default()
        };
        p.solve.lambda_reg = self.lambda_reg;
        p.solve.lambda_smooth = self.lambda_smooth;
        p.solve.max_iterations = self.max_iterations;
        p.solve.step_tol = self.step_tol;
        p.detect.tau_v = self.tau_v;
        p.detect.tau_a = self.tau_a;
        p.detect.gate_m = self.gate;
        p.detect.max_height_m = self.max_contact_height;
        p
    }
}

pub fn run(args: &RefineArgs) -> Result<()> {
    let params = args.params();
    params.validate()?;
    let track = Track::open(&args.track)?;
    let avatar = Avatar::read(&args.avatar)?;
    let motion = Motion::read(&args.motion, names_by_count)?;
    let scene = read_scene(&args.scene, &ReadOptions::default())?.cloud;
    let navmap = NavMap::read(&args.navmap)?;
    let paths = InputPaths { track: &args.track, motion: &args.motion, avatar: &args.avatar, scene: &args.scene, navmap: &args.navmap };
    let inputs = Inputs { track: &track, avatar: &avatar, motion: &motion, scene: &scene, navmap: &navmap, paths };
    let report = if args.off {
        let metrics = contact_refine::measure(&inputs, &params)?;
        gs_core::link_or_copy_atomically(&args.track, &args.out)?;
        eprintln!("aha: refinement off: {} is {} (linked, or copied where it cannot be)", args.out.display(), args.track.display());
        serde_json::json!({"refinement": "off", "before": metrics, "after": metrics})
    } else {
        let r = refine(&inputs, &params, &args.out)?;
        eprint!("{}", r.summary());
        eprintln!("aha: wrote {} in {:.1} s", args.out.display(), r.timings.total_s);
        serde_json::to_value(&r)?
    };
    if let Some(p) = &args.report {
        gs_core::write_text_atomically(p, &serde_json::to_string_pretty(&report)?)?;
        eprintln!("aha: wrote {}", p.display());
    }
    if let Some(p) = &args.write_contacts {
        let c = contact_refine::refine::contacts_for(&inputs, &params)?;
        let mut m = motion.clone();
        m.contacts = Some(c.to_columns());
        gs_core::write_atomically(p, |w| m.write(w))?;
        eprintln!("aha: wrote {} with `contacts` (left_sole, right_sole, seat, left_palm, right_palm)", p.display());
    }
    Ok(())
}
