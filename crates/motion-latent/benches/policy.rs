//! Locomotion policy benchmark: `cargo bench -p motion-latent --bench policy`.
//!
//! With the embedded default model in a procedural furnished room: one policy step (observation → policy → start
//! noise → 10 guided DDIM steps → decode → placement, rewards) for 1 and 64 agents at once ([`Env::step`] batches
//! every denoiser pass over the agents), the PPO update of one iteration's batch (64 agents × 32 steps, 10 epochs
//! of 512-row minibatches), and for comparison one walking primitive of the optimisation controller (6 Adam
//! iterations through the DDIM chain and the decoder, then the primitive). Prints best and median ms and frames of
//! motion per second.

use std::time::Instant;

use motion_latent::diffusion::{Condition, normal};
use motion_latent::grad::PrimitiveGrad;
use motion_latent::locomotion::{Env, EnvConfig};
use motion_latent::policy::{Policy, PolicyConfig};
use motion_latent::policy_train::{RoomKind, RoomSpec, build_rooms};
use motion_latent::prompts::PromptTable;
use motion_latent::rollout::read_seed;
use motion_latent::store::ModelFiles;

fn stats(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

fn main() {
    let dir = motion_latent::default_model::dir().unwrap();
    let model = ModelFiles::read(&dir).unwrap().build().unwrap();
    let prompts = PromptTable::read(&dir.join("labels.json")).unwrap();
    let seed = read_seed(&dir.join("seed.npz")).unwrap();
    let rooms = build_rooms(&[RoomSpec { kind: RoomKind::Furnished, seed: 1000 }]).unwrap();
    let text = prompts.embedding("walk").unwrap();
    let pc = PolicyConfig { history: 2, nfeats: 276, text_dim: 7, action: 64, hidden: 256, grid: 16 };
    let policy = Policy::init(pc, 1);
    let f = model.vae.cfg.future as f64;
    println!("Locomotion policy benchmark (default model), {} rayon threads", rayon::current_num_threads());
    println!("{:<60} {:>9} {:>10} {:>12}", "case", "best ms", "median ms", "frames/s");
    for agents in [1usize, 64] {
        let cfg = EnvConfig { agents, primitives: 1000, ..EnvConfig::default() };
        let mut env = Env::new(&model, &rooms, &seed, text.clone(), cfg, 3).unwrap();
        let mut rng = gs_core::linalg::SplitMix64::new(5);
        let times: Vec<f64> = (0..if agents == 1 { 20 } else { 6 })
            .map(|_| {
                let t = Instant::now();
                let obs = env.observe(&pc);
                let (out, _) = policy.forward(&obs).unwrap();
                let eps = normal(&mut rng, out.mean.len());
                let acts: Vec<Vec<f32>> =
                    out.mean.iter().zip(&eps).map(|(m, e)| m + e).collect::<Vec<f32>>().chunks(64).map(<[f32]>::to_vec).collect();
                env.step(&acts).unwrap();
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let (b, m) = stats(times);
        println!("{:<60} {b:>9.1} {m:>10.1} {:>12.0}", format!("policy step, {agents} agent(s) at once"), agents as f64 * f * 1e3 / m);
    }
    // The PPO update of one iteration's batch.
    {
        let rows = 64 * 32;
        let mut rng = gs_core::linalg::SplitMix64::new(7);
        let obs = normal(&mut rng, rows * pc.obs_dim());
        let t = Instant::now();
        let mut p = policy.clone();
        let mut adam = motion_latent::ppo::PolicyAdam::default();
        for _ in 0..10 {
            for chunk in obs.chunks(512 * pc.obs_dim()) {
                let (out, tape) = p.forward(chunk).unwrap();
                let d = motion_latent::policy::OutputGrad { mean: out.mean.iter().map(|v| v * 1e-3).collect(), value: out.value.clone() };
                let g = p.backward(&tape, &d, &vec![0.0; pc.action]);
                adam.step(&mut p.weights, &g, 1e-4);
            }
        }
        println!(
            "{:<60} {:>9.1} {:>10} {:>12}",
            "PPO update: 2048 rows x 10 epochs, minibatch 512",
            t.elapsed().as_secs_f64() * 1e3,
            "-",
            "-"
        );
    }
    // One optimised walking primitive (the scene controller's walk: 6 iterations of forward + backward, then the step).
    {
        let pg = PrimitiveGrad::new(&model.denoiser, &model.vae, &model.schedule);
        let env = Env::new(&model, &rooms, &seed, text.clone(), EnvConfig { agents: 1, ..EnvConfig::default() }, 3).unwrap();
        let state = env.agents[0].state.clone();
        let h = model.normalizer.normalize(&state.history);
        let mut rng = gs_core::linalg::SplitMix64::new(9);
        let times: Vec<f64> = (0..10)
            .map(|_| {
                let z = normal(&mut rng, 64);
                let t = Instant::now();
                let c = Condition { history: &h, text: &text, guidance: 5.0 };
                for _ in 0..6 {
                    let (feats, tape) = pg.forward(std::slice::from_ref(&z), std::slice::from_ref(&c));
                    let df: Vec<f32> = feats[0].iter().map(|v| 1e-3 * v).collect();
                    std::hint::black_box(pg.backward(&tape, &[df]));
                }
                let mut s = state.clone();
                model.step(&mut s, &text, &z, 5.0, None, None);
                t.elapsed().as_secs_f64() * 1e3
            })
            .collect();
        let (b, m) = stats(times);
        println!("{:<60} {b:>9.1} {m:>10.1} {:>12.0}", "optimisation controller: one walking primitive (6 iterations)", f * 1e3 / m);
    }
}
