//! `aha train-policy` and `aha evaluate-policy`: the command lines of `motion_latent::policy_train` (rooms, PPO
//! run, walk evaluation). Progress lines and tables are printed here.

use std::path::PathBuf;

use anyhow::{Context, Result};
use motion_latent::default_model::Loaded;
use motion_latent::locomotion::EnvConfig;
use motion_latent::policy::Policy;
use motion_latent::policy_train::{Comparison, HELD_OUT_FIRST, TrainOptions, build_rooms, evaluate_policies, room_specs, summary, train};
use motion_latent::ppo::PpoConfig;

#[derive(clap::Args)]
pub struct TrainPolicyArgs {
    /// The motion model the policy drives (a model folder); the embedded default model by default
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// Output folder: checkpoint.safetensors, curve.csv, policy.safetensors. A folder holding a checkpoint of the
    /// same settings is resumed
    #[arg(long, value_name = "DIR")]
    pub out: PathBuf,
    /// PPO iterations (each: every agent rolls out --steps primitives, then --epochs passes of minibatches)
    #[arg(long, default_value_t = 150)]
    pub iterations: usize,
    /// Stop after this many iterations of this run (with a checkpoint); run the same command again to go on
    #[arg(long)]
    pub stop_after: Option<usize>,
    #[arg(long, default_value_t = 64)]
    pub agents: usize,
    /// Primitives per agent per iteration (the episode length)
    #[arg(long, default_value_t = 32)]
    pub steps: usize,
    #[arg(long, default_value_t = 512)]
    pub minibatch: usize,
    #[arg(long, default_value_t = 10)]
    pub epochs: usize,
    #[arg(long, default_value_t = 3e-4)]
    pub lr: f64,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Training rooms: this many, alternately furnished rooms and corridors, seeds from 1000
    #[arg(long, default_value_t = 24)]
    pub rooms: usize,
    /// Hidden width of the policy's encoders and heads
    #[arg(long, default_value_t = 256)]
    pub hidden: usize,
    /// Train without the walkability grid input (the ablation)
    #[arg(long)]
    pub no_grid: bool,
    /// Route lengths at the start of the curriculum (metres), and the farthest, reached half-way
    #[arg(long, default_value_t = 1.0)]
    pub route_min: f64,
    #[arg(long, default_value_t = 4.0)]
    pub route_max: f64,
    #[arg(long, default_value_t = 8.0)]
    pub far: f64,
    /// Weight of the collision reward (DART's env has none)
    #[arg(long, default_value_t = motion_latent::locomotion::RewardWeights::default().collision)]
    pub w_collision: f64,
    /// Weights of the foot-floor and foot-skating rewards (DART: 100 and 100)
    #[arg(long, default_value_t = motion_latent::locomotion::RewardWeights::default().foot_floor)]
    pub w_foot_floor: f64,
    #[arg(long, default_value_t = motion_latent::locomotion::RewardWeights::default().skate)]
    pub w_skate: f64,
    #[arg(long, default_value_t = 5)]
    pub checkpoint_every: usize,
    /// Keep the policy of every N iterations as OUT/policy_iterNNNNN.safetensors (0: never)
    #[arg(long, default_value_t = 0)]
    pub snapshot_every: usize,
}

#[derive(clap::Args)]
pub struct EvaluatePolicyArgs {
    /// The motion model (a model folder); the embedded default model by default
    #[arg(long, value_name = "DIR")]
    pub model: Option<PathBuf>,
    /// The policy (policy.safetensors, or a DART .pth for a DART model)
    #[arg(long, value_name = "FILE")]
    pub policy: PathBuf,
    /// Also evaluate this policy (e.g. the one trained without the grid), named by its file stem (its folder and
    /// stem when the stem is taken)
    #[arg(long, value_name = "FILE")]
    pub also: Vec<PathBuf>,
    /// Held-out rooms: this many, alternately furnished rooms and corridors, seeds from --first
    #[arg(long, default_value_t = 50)]
    pub layouts: usize,
    #[arg(long, default_value_t = HELD_OUT_FIRST)]
    pub first: u64,
    /// Navmaps to evaluate in as well (e.g. a real capture's)
    #[arg(long, value_name = "FILE")]
    pub navmap: Vec<PathBuf>,
    #[arg(long, default_value_t = 3)]
    pub seeds: u64,
    /// A* route lengths of the walks (metres)
    #[arg(long, default_value_t = 3.0)]
    pub route_min: f64,
    #[arg(long, default_value_t = 8.0)]
    pub route_max: f64,
    /// Leave out the optimisation controller (slow) from the comparison
    #[arg(long)]
    pub no_optimise: bool,
    /// Write every walk's figures as JSON
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
}

pub fn train_policy(args: &TrainPolicyArgs) -> Result<()> {
    let mut env =
        EnvConfig { agents: args.agents, primitives: args.steps, route_m: [args.route_min, args.route_max], ..EnvConfig::default() };
    env.weights.collision = args.w_collision;
    env.weights.foot_floor = args.w_foot_floor;
    env.weights.skate = args.w_skate;
    let opts = TrainOptions {
        ppo: PpoConfig {
            iterations: args.iterations,
            steps: args.steps,
            minibatch: args.minibatch,
            epochs: args.epochs,
            lr: args.lr,
            seed: args.seed,
            ..PpoConfig::default()
        },
        env,
        far_m: args.far,
        hidden: args.hidden,
        grid: !args.no_grid,
        checkpoint_every: args.checkpoint_every,
        snapshot_every: args.snapshot_every,
        rooms: room_specs(1000, args.rooms),
    };
    // The settings are checked before the model is loaded and the rooms are built.
    opts.check()?;
    let Loaded { model, prompts, seed, .. } = motion_latent::default_model::load(args.model.as_deref())?;
    let text = prompts.embedding("walk").context("the model has no `walk` label")?;
    let clock = std::time::Instant::now();
    let rooms = build_rooms(&opts.rooms)?;
    eprintln!("aha: {} training rooms (navmaps) in {:.1} s", rooms.len(), clock.elapsed().as_secs_f64());
    let clock = std::time::Instant::now();
    let state = train(&model, &seed, &text, &rooms, &opts, &args.out, args.stop_after, &mut |l, saved| {
        eprintln!(
            "aha: iteration {:>4}: reward {:>7.3}, success {:>5.1}% of {:>3} episodes, collision {:>5.2}%, {:>6.1} steps/s, kl {:.4}, std {:.3}, {:.1} s{}",
            l.iteration,
            l.reward,
            100.0 * l.success,
            l.episodes,
            100.0 * l.collision,
            l.steps_per_s,
            l.approx_kl,
            l.std,
            l.seconds,
            if saved { " (checkpoint)" } else { "" }
        );
    })?;
    if state.iteration < args.iterations {
        eprintln!(
            "aha: stopped after iteration {} ({:.1} s); the same command goes on from {}",
            state.iteration,
            clock.elapsed().as_secs_f64(),
            args.out.join("checkpoint.safetensors").display()
        );
    } else {
        eprintln!(
            "aha: {} iterations ({:.1} s this run); wrote {}",
            state.iteration,
            clock.elapsed().as_secs_f64(),
            args.out.join("policy.safetensors").display()
        );
    }
    Ok(())
}

pub fn evaluate_policy(args: &EvaluatePolicyArgs) -> Result<()> {
    let Loaded { model, prompts, seed, .. } = motion_latent::default_model::load(args.model.as_deref())?;
    let h = model.vae.cfg.history;
    let mut policies = vec![("policy".to_string(), Policy::read(&args.policy, h)?)];
    for p in &args.also {
        let name = motion_latent::policy_train::comparison_name(p, &policies.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>());
        policies.push((name, Policy::read(p, h)?));
    }
    let navmaps = args.navmap.iter().map(|p| Ok((p.display().to_string(), navmap::NavMap::read(p)?))).collect::<Result<_>>()?;
    let seeds: Vec<u64> = (0..args.seeds).collect();
    let c = Comparison {
        policies: &policies,
        optimise: !args.no_optimise,
        rooms: &room_specs(args.first, args.layouts),
        navmaps,
        seeds: &seeds,
        route_m: [args.route_min, args.route_max],
    };
    let (rows, free) = evaluate_policies(&model, &prompts, &seed, c)?;
    print!("{}", summary(&rows));
    println!("free walk (10 s from the standing seed, 3 seeds): skating ratio {free:.3}");
    if let Some(out) = &args.out {
        let text = serde_json::to_string_pretty(&rows)?;
        gs_core::write_atomically(out, |w| std::io::Write::write_all(w, text.as_bytes()))?;
        eprintln!("aha: wrote {}", out.display());
    }
    Ok(())
}
