//! PPO (Schulman et al. 2017) for the locomotion policy, after cleanRL's `ppo_continuous_action.py` as DART's
//! `train_reach_location_mld.py` uses it (`dart_motion.md` §2.1): rollouts of `steps` primitives for every agent,
//! GAE(γ, λ), advantages normalised per minibatch, the clipped policy loss, the clipped value loss × `vf_coef`,
//! an entropy bonus × `ent_coef`, `epochs` passes over shuffled minibatches, the global gradient norm clipped to
//! `max_grad_norm`, Adam (ε 1e-5) with the learning rate annealed linearly to 0. Gradients are the policy's
//! hand-written reverse mode ([`crate::policy::Policy::backward`]).
//!
//! Determinism and resuming: each iteration draws its episodes, action noise and minibatch order from generators
//! keyed by (seed, iteration) and starts from freshly drawn episodes, so the only state carried from one
//! iteration to the next is the policy, Adam's moments and the log — exactly what a checkpoint holds. A run
//! stopped after any iteration and resumed from its checkpoint ends as one run straight
//! through, weights and Adam moments alike (the log's wall-clock figures aside).

use std::collections::BTreeMap;
use std::path::Path;

use gs_core::linalg::SplitMix64;
use gs_core::{Artifact, ArtifactMeta, ArtifactWriter};

use crate::diffusion::normal;
use crate::error::{MotionError, Result};
use crate::locomotion::{Env, EnvConfig};
use crate::nn::Weights;
use crate::policy::{LOGSTD_RANGE, OutputGrad, Policy, log_prob};
use crate::pt::PtTensor;

/// PPO settings (DART's, except where the budget here asks for less: `agents`, `minibatch`, `iterations`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PpoConfig {
    pub iterations: usize,
    /// Primitives per agent per iteration (also the episode length).
    pub steps: usize,
    pub minibatch: usize,
    pub epochs: usize,
    pub lr: f64,
    pub gamma: f64,
    pub lambda: f64,
    pub clip: f64,
    pub vf_coef: f64,
    pub ent_coef: f64,
    pub max_grad_norm: f64,
    pub seed: u64,
}

impl Default for PpoConfig {
    fn default() -> Self {
        PpoConfig {
            iterations: 100,
            steps: 32,
            minibatch: 512,
            epochs: 10,
            lr: 3e-4,
            gamma: 0.99,
            lambda: 0.95,
            clip: 0.2,
            vf_coef: 0.5,
            ent_coef: 0.0,
            max_grad_norm: 0.1,
            seed: 0,
        }
    }
}

/// Adam with PyTorch's defaults and ε = 1e-5 (cleanRL's), no weight decay.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct PolicyAdam {
    pub m: BTreeMap<String, Vec<f32>>,
    pub v: BTreeMap<String, Vec<f32>>,
    pub t: u64,
}

impl PolicyAdam {
    /// One step of `weights` along `grads` (already clipped).
    pub fn step(&mut self, weights: &mut Weights, grads: &BTreeMap<String, Vec<f32>>, lr: f64) {
        self.t += 1;
        let (b1, b2, eps) = (0.9f64, 0.999f64, 1e-5f64);
        let (c1, c2) = (1.0 - b1.powi(self.t as i32), 1.0 - b2.powi(self.t as i32));
        for (name, g) in grads {
            let Some(w) = weights.get_mut(name) else { continue };
            let m = self.m.entry(name.clone()).or_insert_with(|| vec![0.0; g.len()]);
            let v = self.v.entry(name.clone()).or_insert_with(|| vec![0.0; g.len()]);
            for k in 0..g.len().min(w.data.len()) {
                let gk = g[k] as f64;
                m[k] = (b1 * m[k] as f64 + (1.0 - b1) * gk) as f32;
                v[k] = (b2 * v[k] as f64 + (1.0 - b2) * gk * gk) as f32;
                let step = lr * (m[k] as f64 / c1) / ((v[k] as f64 / c2).sqrt() + eps);
                w.data[k] = (w.data[k] as f64 - step) as f32;
            }
        }
    }
}

/// One iteration's figures.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct IterLog {
    pub iteration: usize,
    /// Mean reward per agent step.
    pub reward: f64,
    /// Episodes finished, and the share that reached the last waypoint.
    pub episodes: usize,
    pub success: f64,
    /// Share of frames in collision over the finished episodes.
    pub collision: f64,
    pub policy_loss: f64,
    pub value_loss: f64,
    pub approx_kl: f64,
    pub clip_frac: f64,
    /// Agent steps (primitives) per second of this iteration's rollout, and the iteration's seconds.
    pub steps_per_s: f64,
    pub seconds: f64,
    /// Mean of the action standard deviations.
    pub std: f64,
    /// Each reward term's weighted contribution per agent step ([`crate::locomotion::TERMS`] order).
    pub terms: [f64; 7],
}

impl IterLog {
    pub const HEADER: &'static str = "iteration,reward,episodes,success,collision,policy_loss,value_loss,approx_kl,clip_frac,steps_per_s,seconds,std,r_progress,r_success,r_collision,r_foot_floor,r_skate,r_facing,r_rotation";

    /// The row of [`IterLog::HEADER`].
    pub fn csv(&self) -> String {
        const DECIMALS: [usize; 19] = [0, 5, 0, 4, 4, 5, 5, 5, 4, 1, 2, 4, 5, 5, 5, 5, 5, 5, 5];
        self.to_array().iter().zip(DECIMALS).map(|(v, d)| format!("{v:.d$}")).collect::<Vec<_>>().join(",")
    }

    fn to_array(self) -> Vec<f64> {
        let mut v = vec![
            self.iteration as f64,
            self.reward,
            self.episodes as f64,
            self.success,
            self.collision,
            self.policy_loss,
            self.value_loss,
            self.approx_kl,
            self.clip_frac,
            self.steps_per_s,
            self.seconds,
            self.std,
        ];
        v.extend(self.terms);
        v
    }

    fn from_array(a: &[f64]) -> IterLog {
        let mut terms = [0.0; 7];
        terms.copy_from_slice(&a[12..19]);
        IterLog {
            iteration: a[0] as usize,
            reward: a[1],
            episodes: a[2] as usize,
            success: a[3],
            collision: a[4],
            policy_loss: a[5],
            value_loss: a[6],
            approx_kl: a[7],
            clip_frac: a[8],
            steps_per_s: a[9],
            seconds: a[10],
            std: a[11],
            terms,
        }
    }
}

/// A training run's state: what a checkpoint holds.
#[derive(Clone, Debug)]
pub struct PpoState {
    pub policy: Policy,
    pub adam: PolicyAdam,
    /// Iterations done.
    pub iteration: usize,
    pub log: Vec<IterLog>,
}

/// The artifact format of a training checkpoint.
pub const PPO_CHECKPOINT_FORMAT: &str = "aha.policy_checkpoint";
pub const PPO_CHECKPOINT_VERSION: u32 = 1;

impl PpoState {
    /// Write the state (atomically); `run` is a description of the run's settings that [`PpoState::load`] checks.
    pub fn save(&self, path: &Path, run: &str) -> Result<()> {
        let mut meta = ArtifactMeta::new(PPO_CHECKPOINT_FORMAT, PPO_CHECKPOINT_VERSION);
        let log: Vec<Vec<f64>> = self.log.iter().map(|l| l.to_array()).collect();
        let log = serde_json::to_string(&log).map_err(|e| MotionError::file(path, format!("cannot serialise the log: {e}")))?;
        meta.set("iteration", self.iteration)
            .set("adam_t", self.adam.t)
            .set("run", run)
            .set("history", self.policy.cfg.history)
            .set("log", log);
        let mut w = ArtifactWriter::with_meta(meta);
        for (k, t) in &self.policy.weights {
            w.f32(&format!("p.{k}"), &t.shape, &t.data);
            if let (Some(m), Some(v)) = (self.adam.m.get(k), self.adam.v.get(k)) {
                w.f32(&format!("m.{k}"), &[m.len()], m).f32(&format!("v.{k}"), &[v.len()], v);
            }
        }
        Ok(w.write(path)?)
    }

    /// Read a checkpoint of the run described by `run` (another run's checkpoint is an error naming both).
    pub fn load(path: &Path, run: &str) -> Result<PpoState> {
        let a = Artifact::open_as(path, PPO_CHECKPOINT_FORMAT, PPO_CHECKPOINT_VERSION)?;
        let get = |k: &str| a.metadata.get(k).cloned().ok_or_else(|| MotionError::file(path, format!("no `{k}` in the metadata")));
        let number = |k: &str| -> Result<u64> {
            let v = get(k)?;
            v.parse().map_err(|_| MotionError::file(path, format!("`{k}` is `{v}`, not a whole number")))
        };
        let saved = get("run")?;
        if saved != run {
            return Err(MotionError::file(path, format!("the checkpoint is of another run ({saved}); this run is {run}")));
        }
        let raw: Vec<Vec<f64>> = serde_json::from_str(&get("log")?).map_err(|e| MotionError::file(path, format!("the log: {e}")))?;
        if raw.iter().any(|r| r.len() != 19) {
            return Err(MotionError::file(path, "the log rows do not have 19 values"));
        }
        let log = raw.iter().map(|r| IterLog::from_array(r)).collect();
        let mut weights = Weights::new();
        let mut adam = PolicyAdam { t: number("adam_t")?, ..PolicyAdam::default() };
        for (name, info) in &a.tensors {
            let data = a.read_f32(name)?;
            match name.split_once('.') {
                Some(("p", k)) => {
                    weights.insert(k.to_string(), PtTensor { shape: info.shape.clone(), data, dtype: "Float" });
                }
                Some(("m", k)) => {
                    adam.m.insert(k.to_string(), data);
                }
                Some(("v", k)) => {
                    adam.v.insert(k.to_string(), data);
                }
                _ => {}
            }
        }
        let history = number("history")? as usize;
        let cfg = crate::policy::PolicyConfig::infer(&weights, history).map_err(|e| e.in_file(path))?;
        let policy = Policy::new(cfg, weights).map_err(|e| e.in_file(path))?;
        Ok(PpoState { policy, adam, iteration: number("iteration")? as usize, log })
    }
}

/// The curriculum: the environment of iteration `it` of `total` — routes from `base.route_m` growing to
/// `far_m` and start turns from `base.start_turn_deg` to 180° over the first half of the run.
pub fn curriculum(base: &EnvConfig, far_m: f64, it: usize, total: usize) -> EnvConfig {
    let s = (it as f64 / (0.5 * total.max(1) as f64)).min(1.0);
    let mut c = *base;
    c.route_m[1] = base.route_m[1] + s * (far_m - base.route_m[1]).max(0.0);
    c.start_turn_deg = base.start_turn_deg + s * (180.0 - base.start_turn_deg).max(0.0);
    c
}

/// What one rollout of every agent collected.
struct Batch {
    obs: Vec<f32>,
    actions: Vec<f32>,
    logp: Vec<f64>,
    values: Vec<f64>,
    advantages: Vec<f64>,
    returns: Vec<f64>,
}

/// Roll out `steps` primitives of every agent with actions sampled from `policy`.
fn collect(
    policy: &Policy,
    env: &mut Env,
    steps: usize,
    rng: &mut SplitMix64,
    log: &mut IterLog,
    gamma: f64,
    lambda: f64,
) -> Result<Batch> {
    let pc = policy.cfg;
    let (n, dim, act) = (env.agents.len(), pc.obs_dim(), pc.action);
    let std = policy.std();
    let mut b = Batch {
        obs: Vec::with_capacity(steps * n * dim),
        actions: Vec::new(),
        logp: Vec::new(),
        values: Vec::new(),
        advantages: Vec::new(),
        returns: Vec::new(),
    };
    let mut rewards = Vec::with_capacity(steps * n);
    let mut dones = Vec::with_capacity(steps * n);
    let (mut wins, mut coll) = (0usize, 0.0f64);
    let weights = env.cfg.weights.as_array();
    for _ in 0..steps {
        let obs = env.observe(&pc);
        let (out, _) = policy.forward(&obs)?;
        let eps = normal(rng, n * act);
        let actions: Vec<f32> = out.mean.iter().zip(&eps).enumerate().map(|(k, (m, e))| m + std[k % act] * e).collect();
        let lp = log_prob(&actions, &out.mean, &std);
        let rows: Vec<Vec<f32>> = actions.chunks_exact(act).map(<[f32]>::to_vec).collect();
        let r = env.step(&rows)?;
        b.obs.extend_from_slice(&obs);
        b.actions.extend_from_slice(&actions);
        b.logp.extend(lp);
        b.values.extend(out.value.iter().map(|v| *v as f64));
        rewards.extend_from_slice(&r.reward);
        dones.extend(r.done.iter().map(|d| *d as u8 as f64));
        for ((t, s), w) in log.terms.iter_mut().zip(&r.terms).zip(&weights) {
            *t += s * w / (steps * n) as f64;
        }
        for (won, _, _, c) in &r.finished {
            wins += *won as usize;
            coll += c;
            log.episodes += 1;
        }
    }
    if log.episodes > 0 {
        log.success = wins as f64 / log.episodes as f64;
        log.collision = coll / log.episodes as f64;
    }
    log.reward = rewards.iter().sum::<f64>() / rewards.len().max(1) as f64;
    // GAE over time, agents side by side; a done step does not bootstrap from the next (reset) observation.
    let (last, _) = policy.forward(&env.observe(&pc))?;
    let mut next_value: Vec<f64> = last.value.iter().map(|v| *v as f64).collect();
    let mut gae = vec![0.0f64; n];
    b.advantages = vec![0.0; steps * n];
    for t in (0..steps).rev() {
        for i in 0..n {
            let k = t * n + i;
            let keep = 1.0 - dones[k];
            let delta = rewards[k] + gamma * next_value[i] * keep - b.values[k];
            gae[i] = delta + gamma * lambda * keep * gae[i];
            b.advantages[k] = gae[i];
            next_value[i] = b.values[k];
        }
    }
    b.returns = b.advantages.iter().zip(&b.values).map(|(a, v)| a + v).collect();
    Ok(b)
}

/// The PPO update over one batch; returns (policy loss, value loss, approx KL, clip fraction) averaged over the
/// minibatches.
fn update(state: &mut PpoState, b: &Batch, c: &PpoConfig, lr: f64, rng: &mut SplitMix64) -> Result<[f64; 4]> {
    let pc = state.policy.cfg;
    let (dim, act) = (pc.obs_dim(), pc.action);
    let rows = b.values.len();
    let mb = c.minibatch.clamp(1, rows.max(1));
    let mut order: Vec<usize> = (0..rows).collect();
    let mut sums = [0.0f64; 4];
    let mut count = 0usize;
    for _ in 0..c.epochs {
        for k in (1..rows).rev() {
            order.swap(k, rng.below(k + 1));
        }
        for chunk in order.chunks(mb) {
            let m = chunk.len();
            let mut obs = Vec::with_capacity(m * dim);
            for &r in chunk {
                obs.extend_from_slice(&b.obs[r * dim..(r + 1) * dim]);
            }
            let std = state.policy.std();
            let (out, tape) = state.policy.forward(&obs)?;
            let adv: Vec<f64> = chunk.iter().map(|&r| b.advantages[r]).collect();
            let mean_a = adv.iter().sum::<f64>() / m as f64;
            // torch.std: the unbiased estimate.
            let sd = (adv.iter().map(|a| (a - mean_a).powi(2)).sum::<f64>() / (m.max(2) - 1) as f64).sqrt();
            let mut d_mean = vec![0.0f32; m * act];
            let mut d_value = vec![0.0f32; m];
            let mut d_logstd = vec![0.0f64; act];
            let (mut pl, mut vl, mut kl, mut cf) = (0.0, 0.0, 0.0, 0.0);
            for (i, &r) in chunk.iter().enumerate() {
                let a = &b.actions[r * act..(r + 1) * act];
                let mu = &out.mean[i * act..(i + 1) * act];
                let lp = log_prob(a, mu, &std)[0];
                let log_ratio = lp - b.logp[r];
                let ratio = log_ratio.exp();
                let an = (adv[i] - mean_a) / (sd + 1e-8);
                let (l1, l2) = (-an * ratio, -an * ratio.clamp(1.0 - c.clip, 1.0 + c.clip));
                pl += l1.max(l2);
                kl += (ratio - 1.0) - log_ratio;
                cf += ((ratio - 1.0).abs() > c.clip) as u8 as f64;
                // ∂(policy loss)/∂logp: −A·ratio where the unclipped term is the larger, else 0 (the clipped term
                // is flat in the parameters).
                let g_lp = if l1 >= l2 { -an * ratio / m as f64 } else { 0.0 };
                for j in 0..act {
                    let s = std[j] as f64;
                    let z = (a[j] - mu[j]) as f64 / s;
                    d_mean[i * act + j] = (g_lp * z / s) as f32;
                    d_logstd[j] += g_lp * (z * z - 1.0);
                }
                let (v, v_old, ret) = (out.value[i] as f64, b.values[r], b.returns[r]);
                let vc = v_old + (v - v_old).clamp(-c.clip, c.clip);
                let (lu, lc) = ((v - ret).powi(2), (vc - ret).powi(2));
                vl += 0.5 * lu.max(lc);
                let g_v = if lu >= lc {
                    v - ret
                } else if (v - v_old).abs() < c.clip {
                    vc - ret
                } else {
                    0.0
                };
                d_value[i] = (c.vf_coef * g_v / m as f64) as f32;
            }
            // Entropy Σ log σ + const: its bonus pushes every log σ up by ent_coef.
            let d_logstd: Vec<f32> = d_logstd.iter().map(|g| (g - c.ent_coef) as f32).collect();
            let mut grads = state.policy.backward(&tape, &OutputGrad { mean: d_mean, value: d_value }, &d_logstd);
            let norm = grads.values().flatten().map(|g| (*g as f64).powi(2)).sum::<f64>().sqrt();
            if !norm.is_finite() {
                return Err(MotionError::NotFinite("a PPO gradient is not finite".into()));
            }
            if norm > c.max_grad_norm {
                let s = (c.max_grad_norm / norm) as f32;
                grads.values_mut().flatten().for_each(|g| *g *= s);
            }
            state.adam.step(&mut state.policy.weights, &grads, lr);
            if let Some(t) = state.policy.weights.get_mut("actor_logstd") {
                // Keep the parameter where its clamp is live (outside it the gradient is 0 for good).
                t.data.iter_mut().for_each(|v| *v = v.clamp(LOGSTD_RANGE[0] + 1e-3, LOGSTD_RANGE[1] - 1e-3));
            }
            for (s, v) in sums.iter_mut().zip([pl / m as f64, vl / m as f64, kl / m as f64, cf / m as f64]) {
                *s += v;
            }
            count += 1;
        }
    }
    Ok(sums.map(|s| s / count.max(1) as f64))
}

/// One PPO iteration: fresh episodes (drawn by `make_env` with this iteration's seed), a rollout, the update.
pub fn iterate<'a>(state: &mut PpoState, c: &PpoConfig, make_env: &dyn Fn(usize, u64) -> Result<Env<'a>>) -> Result<IterLog> {
    let it = state.iteration;
    let clock = std::time::Instant::now();
    let mut env = make_env(it, SplitMix64::keyed(&[c.seed, it as u64, 0]).next_u64())?;
    let mut log = IterLog { iteration: it + 1, ..IterLog::default() };
    let mut rng = SplitMix64::keyed(&[c.seed, it as u64, 1]);
    let batch = collect(&state.policy, &mut env, c.steps, &mut rng, &mut log, c.gamma, c.lambda)?;
    let rollout_s = clock.elapsed().as_secs_f64();
    log.steps_per_s = (c.steps * env.agents.len()) as f64 / rollout_s.max(1e-9);
    let lr = c.lr * (1.0 - it as f64 / c.iterations.max(1) as f64);
    let mut rng = SplitMix64::keyed(&[c.seed, it as u64, 2]);
    let [pl, vl, kl, cf] = update(state, &batch, c, lr, &mut rng)?;
    (log.policy_loss, log.value_loss, log.approx_kl, log.clip_frac) = (pl, vl, kl, cf);
    log.std = state.policy.std().iter().map(|s| *s as f64).sum::<f64>() / state.policy.cfg.action as f64;
    log.seconds = clock.elapsed().as_secs_f64();
    state.iteration += 1;
    state.log.push(log);
    Ok(log)
}
