//! `aha scene`: procedural scenes with known geometry (with their truth as JSON), and captured objects placed into
//! them or into any scene file (`--place FILE@X,Y,Z[:height=H][:yaw=D][:up=AXIS]`), written as PLY or `.splat`.

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use gs_core::compose::{PlaceSpec, place_all};

/// Which scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SceneKind {
    /// The furnished default room: a generated layout (--seed) built fine and textured (~0.5-0.9 M Gaussians),
    /// with a captured houseplant and a box of tarot cards placed in it (CC-BY-4.0, Marcel Padilla)
    Room,
    /// A random furnished room, plain and light (~50 k Gaussians): door, tables with chairs, a sofa, sometimes a
    /// stool (seeded; the same layout as `room` of the same seed)
    Furnished,
    /// The fixed test room: walls, a door, a table, a chair and floaters
    TestRoom,
    /// A random corridor (seeded): 3-5 legs with corners, 1.1-1.6 m wide, walled, sometimes narrowed by boxes
    Corridor,
    /// The scene file --base, with the --place objects added
    Compose,
}

#[derive(clap::Args)]
pub struct SceneArgs {
    /// The scene to build
    #[arg(value_enum)]
    pub kind: SceneKind,
    /// Output scene (.ply or .splat)
    #[arg(long)]
    pub out: PathBuf,
    /// Layout seed
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// `compose`: the scene file the objects are placed into (any format aha reads)
    #[arg(long, value_name = "FILE")]
    pub base: Option<PathBuf>,
    /// Place a captured object (repeatable): FILE@X,Y,Z puts the centre of its footprint at (X, Y) with its lowest
    /// point at Z (the scene's frame); options :height=H (metres) or :metres-per-unit=M, :yaw=DEG, :up=AXIS (its
    /// up axis in its file, default z; -y for COLMAP-style captures), :keep-ground (keep the ground it was captured
    /// on). It is stood up, levelled and cleaned of floaters first
    #[arg(long, value_name = "FILE@X,Y,Z")]
    pub place: Vec<PlaceSpec>,
    /// Also write the scene's truth (seats, tables, door, placed objects) as JSON, in the scene's frame (metres, z up)
    #[arg(long, value_name = "FILE")]
    pub truth: Option<PathBuf>,
    /// Furnished rooms (`room`, `furnished`): also write the visit script (door -> sofa, sit, stay, stand, reach
    /// onto the table) as script.toml for `aha motion --script`
    #[arg(long, value_name = "FILE")]
    pub script: Option<PathBuf>,
}

/// A built scene: the Gaussians, its truth as JSON, and for furnished rooms the visit script (when it has one).
pub struct Built {
    pub cloud: gs_core::GaussianCloud,
    pub truth: serde_json::Value,
    pub summary: String,
    pub visit: Option<String>,
}

/// The scene these options build, with the --place objects, without writing it.
pub fn build(args: &SceneArgs) -> Result<Built> {
    let furnished = |(cloud, t): (gs_core::GaussianCloud, gs_core::procedural::FurnishedTruth)| Built {
        cloud,
        truth: t.to_json(),
        summary: t.summary(),
        visit: motion_latent::visit::visit_script(&t),
    };
    let mut built = match args.kind {
        SceneKind::Room => furnished(gs_core::procedural::default_room(args.seed)?),
        SceneKind::Furnished => furnished(gs_core::procedural::furnished_room(args.seed)),
        SceneKind::TestRoom => {
            let (cloud, t) = gs_core::procedural::room(300, args.seed);
            Built { cloud, truth: t.to_json(), summary: "the test room".into(), visit: None }
        }
        SceneKind::Corridor => {
            let (cloud, t) = gs_core::procedural::corridor(args.seed);
            Built { cloud, truth: t.to_json(), summary: t.summary(), visit: None }
        }
        SceneKind::Compose => {
            let Some(base) = &args.base else { bail!("`aha scene compose` needs --base FILE") };
            let cloud = gs_core::read_scene(base, &gs_core::ReadOptions::default())?.cloud;
            Built { cloud, truth: serde_json::json!({"base": base}), summary: format!("{}", base.display()), visit: None }
        }
    };
    if args.base.is_some() && args.kind != SceneKind::Compose {
        bail!("--base is for `aha scene compose`");
    }
    place_all(&mut built.cloud, &args.place, &mut built.truth)?;
    Ok(built)
}

pub fn run(args: &SceneArgs) -> Result<()> {
    if args.script.is_some() && !matches!(args.kind, SceneKind::Room | SceneKind::Furnished) {
        bail!("--script is for furnished rooms (`room`, `furnished`)");
    }
    let built = build(args)?;
    eprintln!("aha: {}", built.summary);
    if let Some(list) = built.truth.get("placed").and_then(|v| v.as_array()) {
        for p in list {
            eprintln!("aha: placed {p}");
        }
    }
    if let Some(p) = &args.script {
        let Some(text) = &built.visit else {
            bail!("layout {} has no sofa and table to visit; --script needs one (try another --seed)", args.seed)
        };
        gs_core::write_text_atomically(p, text)?;
    }
    gs_core::write_scene(&args.out, &built.cloud)?;
    if let Some(p) = &args.truth {
        gs_core::write_text_atomically(p, &serde_json::to_string_pretty(&built.truth)?)
            .with_context(|| format!("writing {}", p.display()))?;
    }
    eprintln!("aha: {} Gaussians; wrote {}", built.cloud.len(), args.out.display());
    Ok(())
}
