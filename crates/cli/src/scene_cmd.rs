//! `aha scene`: procedural scenes with known geometry, written as PLY (with their truth as JSON).

use std::path::PathBuf;

use anyhow::{Result, bail};

/// Which procedural scene.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum SceneKind {
    /// A random furnished room: door, tables with chairs, a sofa, sometimes a stool (seeded)
    Furnished,
    /// The fixed test room: walls, a door, a table, a chair and floaters
    Room,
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
    /// Also write the scene's truth (seats, tables, door) as JSON, in the scene's frame (metres, z up)
    #[arg(long, value_name = "FILE")]
    pub truth: Option<PathBuf>,
    /// Furnished rooms: also write the visit script (door -> sofa, sit, stay, stand, reach onto the table) as
    /// script.toml for `aha motion --script`
    #[arg(long, value_name = "FILE")]
    pub script: Option<PathBuf>,
}

/// The scene these options build, without writing it.
pub fn cloud(args: &SceneArgs) -> gs_core::GaussianCloud {
    match args.kind {
        SceneKind::Furnished => gs_core::procedural::furnished_room(args.seed).0,
        SceneKind::Room => gs_core::procedural::room(300, args.seed).0,
    }
}

pub fn run(args: &SceneArgs) -> Result<()> {
    let (cloud, truth) = match args.kind {
        SceneKind::Furnished => {
            let (cloud, t) = gs_core::procedural::furnished_room(args.seed);
            eprintln!("aha: {}", t.summary());
            if let Some(p) = &args.script {
                let Some(text) = motion_latent::visit::visit_script(&t) else {
                    bail!("layout {} has no sofa and table to visit; --script needs one (try another --seed)", args.seed)
                };
                gs_core::write_text_atomically(p, &text)?;
            }
            (cloud, t.to_json())
        }
        SceneKind::Room if args.script.is_some() => bail!("--script is for furnished rooms"),
        SceneKind::Room => {
            let (cloud, t) = gs_core::procedural::room(300, args.seed);
            (cloud, t.to_json())
        }
    };
    gs_core::write_scene(&args.out, &cloud)?;
    if let Some(p) = &args.truth {
        gs_core::write_text_atomically(p, &serde_json::to_string_pretty(&truth)?)?;
    }
    eprintln!("aha: {} Gaussians; wrote {}", cloud.len(), args.out.display());
    Ok(())
}
