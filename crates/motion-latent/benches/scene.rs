//! Motion-in-a-scene benchmark (issue 16's figure): the script — in at the door, around the table to a
//! chair, sit 3 s, stand, reach a point on the table, walk out — in procedural furnished room 2000, with the
//! embedded default model and with DART's full-size architecture (random weights, the default model's feature
//! normalisation and seed). Prints the motion's length, the total time and the time of each phase.
//!
//! `cargo bench -p motion-latent --bench scene [-- default|other|full]` (`other`: the default model with the other
//! transition optimisation, one primitive at a time or a joint snippet, whichever is not the default)

use std::time::Instant;

use gs_core::procedural::{SeatKind, furnished_room};
use motion_latent::config::{denoiser_keys, random_weights, vae_keys};
use motion_latent::diffusion::{Schedule, normal};
use motion_latent::model::{Denoiser, DenoiserConfig, VaeConfig, VaeDecoder};
use motion_latent::prompts::PromptTable;
use motion_latent::rollout::{MotionModel, read_seed};
use motion_latent::scene::{SceneOptions, SnippetLoss, synthesise};
use motion_latent::script::Script;
use motion_latent::store::ModelFiles;
use navmap::{NavParams, RouteOptions};

fn main() {
    let filter = std::env::args().skip(1).find(|a| !a.starts_with("--")).unwrap_or_default();
    let dir = motion_latent::default_model::dir().unwrap();
    let files = ModelFiles::read(&dir).unwrap();
    let default = files.build().unwrap();
    let prompts = PromptTable::read(&dir.join("labels.json")).unwrap();
    let seed = read_seed(&dir.join("seed.npz")).unwrap();

    let (cloud, truth) = furnished_room(2000);
    let map = navmap::build(&cloud, &NavParams::default()).unwrap();
    let nav = |p: [f64; 3]| map.scene_to_nav.apply_point(glam::DVec3::from_array(p));
    let out = nav([truth.outside_door[0], truth.outside_door[1], 0.0]);
    let chair = truth.seats.iter().find(|s| s.kind == SeatKind::Chair).unwrap();
    let c = nav([chair.point[0], chair.point[1], 0.0]);
    let seat = map.seats.iter().position(|s| (s.point[0] - c.x).hypot(s.point[1] - c.y) < 0.25).unwrap();
    let text = format!(
        "[start]\nat = [{x}, {y}]\n[[action]]\nsit = \"seat:{seat}\"\n[[action]]\nstay = 3\n[[action]]\nstand = true\n[[action]]\nreach = \"surface:0\"\n[[action]]\nwalk = [{x}, {y}]\n",
        x = out.x,
        y = out.y
    );
    let plan = Script::parse(&text).unwrap().plan(&map, &RouteOptions::default()).unwrap();
    println!("motion-in-a-scene benchmark, {} rayon threads, room 2000, {} plan steps", rayon::current_num_threads(), plan.steps.len());

    let run = |name: &str, model: &MotionModel, prompts: &PromptTable, o: &SceneOptions| {
        let clock = Instant::now();
        let m = synthesise(model, prompts, &seed, &plan, &map, o).unwrap();
        let total = clock.elapsed().as_secs_f64();
        let phases: Vec<String> = m.outcomes.iter().map(|s| format!("{} {:.1} s", s.verb, s.seconds)).collect();
        println!("{name}: {:.1} s of motion in {total:.1} s ({})", m.frames.len() as f64 / model.fps, phases.join(", "));
    };
    let o = SceneOptions::default();
    if "default".contains(&filter) || filter.is_empty() {
        run("default model", &default, &prompts, &o);
    }
    // The other transition optimisation: one primitive at a time (the joint snippet when that is the default).
    let other = if o.snippet > 1 {
        SceneOptions { snippet: 1, ..o.clone() }
    } else {
        SceneOptions { snippet: 3, snippet_loss: SnippetLoss::EachPrimitive, snippet_iterations: 32, ..o.clone() }
    };
    if "other".contains(&filter) || filter.is_empty() {
        let name = format!("default model, snippet {}", other.snippet);
        run(&name, &default, &prompts, &other);
    }
    if "full".contains(&filter) || filter.is_empty() {
        let (vc, dc) = (VaeConfig::DART, DenoiserConfig::DART);
        let mut vw = random_weights(&vae_keys(&vc), 1);
        vw.insert("latent_std".into(), motion_latent::pt::PtTensor { shape: vec![], data: vec![1.0], dtype: "Float" });
        let full = MotionModel {
            vae: VaeDecoder::load(&vw, vc).unwrap(),
            denoiser: Denoiser::load(&random_weights(&denoiser_keys(&dc), 2), dc).unwrap(),
            schedule: Schedule::cosine(10),
            normalizer: default.normalizer.clone(),
            layout: default.layout,
            pelvis_delta: default.pelvis_delta,
            fps: 30.0,
            seam: None,
        };
        let mut rng = gs_core::linalg::SplitMix64::new(5);
        let mut table = PromptTable { dim: 512, prompts: Default::default() };
        for name in prompts.prompts.keys() {
            table.prompts.insert(name.clone(), normal(&mut rng, 512));
        }
        run("DART full-size architecture (random weights)", &full, &table, &o);
    }
}
