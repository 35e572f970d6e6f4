//! `aha scene`: procedural scenes with known geometry, written as PLY (with their truth as JSON).

use std::path::PathBuf;

use anyhow::Result;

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
}

pub fn run(args: &SceneArgs) -> Result<()> {
    let (cloud, truth) = match args.kind {
        SceneKind::Furnished => {
            let (cloud, t) = gs_core::procedural::furnished_room(args.seed);
            let seats: Vec<serde_json::Value> = t
                .seats
                .iter()
                .map(|s| serde_json::json!({"kind": format!("{:?}", s.kind).to_lowercase(), "point": s.point, "height": s.seat_z, "top": s.top, "facing": s.facing}))
                .collect();
            let tables: Vec<serde_json::Value> = t.surfaces.iter().map(|s| serde_json::json!({"top": s.top, "height": s.top_z})).collect();
            let json = serde_json::json!({"interior": t.interior, "door": t.door, "inside_door": t.inside_door, "outside_door": t.outside_door, "seats": seats, "tables": tables});
            eprintln!(
                "aha: furnished room {:.1} x {:.1} m, {} seats, {} tables; inside the door at ({:.2}, {:.2}), outside at ({:.2}, {:.2})",
                t.interior[1] - t.interior[0],
                t.interior[3] - t.interior[2],
                t.seats.len(),
                t.surfaces.len(),
                t.inside_door[0],
                t.inside_door[1],
                t.outside_door[0],
                t.outside_door[1]
            );
            (cloud, json)
        }
        SceneKind::Room => {
            let (cloud, t) = gs_core::procedural::room(300, args.seed);
            (
                cloud,
                serde_json::json!({"interior": t.interior, "door": t.door, "table": [t.table.min, t.table.max], "chair": [t.chair.min, t.chair.max]}),
            )
        }
    };
    gs_core::write_scene(&args.out, &cloud)?;
    if let Some(p) = &args.truth {
        gs_core::write_text_atomically(p, &serde_json::to_string_pretty(&truth)?)?;
    }
    eprintln!("aha: {} Gaussians; wrote {}", cloud.len(), args.out.display());
    Ok(())
}
