//! `aha eval`: how a scripted motion went in its scene (`motion_latent::scene_eval`), and with a Gaussian track the
//! contact figures of issue 9 (`contact_refine::measure`): metrics.json and a short table on stdout.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use contact_refine::{InputPaths, Inputs, RefineParams};
use gs_avatar::avatar::Avatar;
use gs_avatar::pose::names_by_count;
use gs_core::motion::Motion;
use gs_core::{ReadOptions, Track, read_scene};
use navmap::NavMap;

#[derive(clap::Args)]
pub struct EvalArgs {
    /// The motion (motion.npz written by `aha motion --script`)
    #[arg(long, value_name = "FILE")]
    pub motion: PathBuf,
    /// The scene's navmap.bin
    #[arg(long, value_name = "FILE")]
    pub navmap: PathBuf,
    /// A Gaussian track of the motion (posed or refined) for the contact figures; needs --scene and --avatar
    #[arg(long, value_name = "FILE", requires_all = ["scene", "avatar"])]
    pub track: Option<PathBuf>,
    /// The scene the navmap was built from (with --track)
    #[arg(long, value_name = "FILE")]
    pub scene: Option<PathBuf>,
    /// The avatar the track was posed from (with --track)
    #[arg(long, value_name = "FILE")]
    pub avatar: Option<PathBuf>,
    /// Output metrics.json
    #[arg(long, value_name = "FILE")]
    pub out: PathBuf,
}

pub fn run(args: &EvalArgs) -> Result<()> {
    let clock = Instant::now();
    let motion = Motion::read(&args.motion, names_by_count)?;
    let map = NavMap::read(&args.navmap)?;
    let scene_eval = motion_latent::scene_eval::evaluate(&motion, &map).map_err(|e| anyhow::anyhow!("{}: {e}", args.motion.display()))?;
    let mut json = serde_json::json!({
        "motion": args.motion.display().to_string(),
        "navmap": args.navmap.display().to_string(),
        "scene_motion": scene_eval,
    });
    print!("{}", scene_eval.table());
    if let (Some(tp), Some(sp), Some(ap)) = (&args.track, &args.scene, &args.avatar) {
        let track = Track::open(tp)?;
        let avatar = Avatar::read(ap)?;
        let scene = read_scene(sp, &ReadOptions::default())?.cloud;
        let paths = InputPaths { track: tp, motion: &args.motion, avatar: ap, scene: sp, navmap: &args.navmap };
        let inputs = Inputs { track: &track, avatar: &avatar, motion: &motion, scene: &scene, navmap: &map, paths };
        let m = contact_refine::measure(&inputs, &RefineParams::default())?;
        println!(
            "track: penetration share {:.4}, contact distance {:.4} m (median), contact sliding {:.3} m/s (mean)",
            m.penetration_share, m.contact_distance_median_m, m.sliding_speed_mean_m_s
        );
        json["track"] = serde_json::to_value(&m)?;
    }
    json["timings"] = serde_json::json!({ "eval_s": clock.elapsed().as_secs_f64() });
    gs_core::write_text_atomically(&args.out, &serde_json::to_string_pretty(&json)?)?;
    eprintln!("aha: wrote {}", args.out.display());
    Ok(())
}
