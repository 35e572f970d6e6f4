//! Motion in a scene: the issue's script (in at the door, sit on a chair 3 s, stand, reach a point on the table,
//! walk out) in procedural furnished rooms with a motion model, scored per action against the rooms' truth.
//! `AHA_SCENE_MODEL=DIR` picks another model folder; `AHA_SCENE_ROOMS=N` and `AHA_SCENE_SEEDS=K` widen the run.

use std::path::PathBuf;

use gs_core::procedural::{SeatKind, furnished_room};
use motion_latent::prompts::PromptTable;
use motion_latent::rollout::read_seed;
use motion_latent::scene::{SceneOptions, synthesise};
use motion_latent::script::Script;
use motion_latent::store::ModelFiles;
use navmap::{NavParams, RouteOptions};

fn model_dir() -> PathBuf {
    std::env::var_os("AHA_SCENE_MODEL").map(PathBuf::from).unwrap_or_else(|| motion_latent::default_model::dir().unwrap())
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

#[test]
fn the_issue_script_in_furnished_rooms() {
    let dir = model_dir();
    let model = ModelFiles::read(&dir).unwrap().build().unwrap();
    let prompts = PromptTable::read(&dir.join("labels.json")).unwrap();
    let seed = read_seed(&dir.join("seed.npz")).unwrap();
    let rooms = env_usize("AHA_SCENE_ROOMS", 1);
    let seeds = env_usize("AHA_SCENE_SEEDS", 1);
    for room in 0..rooms as u64 {
        let (cloud, truth) = furnished_room(2000 + room);
        let map = navmap::build(&cloud, &NavParams::default()).unwrap();
        let nav = |p: [f64; 3]| map.scene_to_nav.apply_point(glam::DVec3::from_array(p));
        let out = nav([truth.outside_door[0], truth.outside_door[1], 0.0]);
        let chair = truth.seats.iter().find(|s| s.kind == SeatKind::Chair).unwrap();
        let c = nav([chair.point[0], chair.point[1], 0.0]);
        let Some(seat) = map.seats.iter().position(|s| (s.point[0] - c.x).hypot(s.point[1] - c.y) < 0.25) else {
            panic!("room {room}: the chair was not found");
        };
        let text = format!(
            "[start]\nat = [{x}, {y}]\n[[action]]\nsit = \"seat:{seat}\"\n[[action]]\nstay = 3\n[[action]]\nstand = true\n[[action]]\nreach = \"surface:0\"\n[[action]]\nwalk = [{x}, {y}]\n",
            x = out.x,
            y = out.y
        );
        let plan = Script::parse(&text).unwrap().plan(&map, &RouteOptions::default()).unwrap();
        for k in 0..seeds as u64 {
            let o = SceneOptions { seed: k, ..SceneOptions::default() };
            let clock = std::time::Instant::now();
            let m = synthesise(&model, &prompts, &seed, &plan, &map, &o).unwrap();
            let secs = clock.elapsed().as_secs_f64();
            eprintln!(
                "room {room} seed {k}: {} frames ({:.1} s of motion) in {secs:.1} s",
                m.frames.len(),
                m.frames.len() as f64 / model.fps
            );
            for s in &m.outcomes {
                let pz = m.frames[s.frames[1].saturating_sub(1)].joints[0].z;
                eprintln!(
                    "  action {} {:6}: frames {:4}..{:4}, error {:.3} m, pelvis z {:.2}, {:.1} s",
                    s.action, s.verb, s.frames[0], s.frames[1], s.error_m, pz, s.seconds
                );
            }
            let deepest = m
                .frames
                .iter()
                .flat_map(|f| f.joints.iter().filter_map(|j| map.phi(j.to_array()).map(|p| p.0)))
                .fold(f64::INFINITY, f64::min);
            eprintln!("  deepest joint φ {deepest:.3} m");
        }
    }
}
