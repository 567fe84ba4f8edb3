//! A set robot that learns from reward alone: PPO with GAE (Schulman et
//! al. 2017; 2016) over the same set network distillation trains (its
//! sizes are `[distill]`'s), with no planner anywhere in its training. It
//! is the recipe for worlds without a planner, and beside distillation it
//! shows what the planner's labels buy (issue 26).
//!
//! The loop is CleanRL's `ppo.py`: `envs` worlds step in lockstep for
//! `horizon` steps (a preference drawn each episode, told to the robot),
//! advantages by GAE(λ) bootstrapped from the value of the state each
//! world is left in, then `epochs` passes of shuffled minibatches of the
//! clipped surrogate, the value's squared error and an entropy bonus,
//! advantages normalised per minibatch, the gradient clipped to a global
//! norm, Adam. An episode's end by time is read as its end: the time left
//! is in the robot's context (an episode's numbers), so the state that
//! ends it is terminal in the robot's own view.
//!
//! The robot chooses a fruit to go for (or none), as a distilled one does,
//! and the policy is the softmax over those scores.

use mirl_env::{Env, EnvError, FruitWorld, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, positive, probability};
use crate::base::streams::Stream;
use crate::learn::distill::{
    DistillConfig, any_preference_episode, measure_told_truth, set_shape, untrained_robot,
};
use crate::nn::sets::{SetBatch, SetCache, SetNet};
use crate::nn::{Optimizer, OptimizerConfig};
use crate::robot::policy::{sample_action, uniform_f32};
use crate::robot::set_robot::{SetRobot, action_of, fill_context};
use mirl_env::entities::Entities;

/// The `[set_ppo]` section: `mirl pretrain --recipe ppo`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SetPpoConfig {
    /// Environment steps in all (over every world).
    pub steps: u64,
    /// Worlds stepped side by side.
    pub envs: usize,
    /// Steps of each world per rollout (a rollout is `envs x horizon` states).
    pub horizon: usize,
    /// Passes over a rollout.
    pub epochs: usize,
    /// States per gradient step.
    pub minibatch: usize,
    /// The discount.
    pub gamma: f32,
    /// GAE's λ.
    pub gae_lambda: f32,
    /// The surrogate's clip, ε.
    pub clip: f32,
    /// The value loss's weight.
    pub vf_coef: f32,
    /// The entropy bonus's weight.
    pub ent_coef: f32,
    /// Adam's learning rate.
    pub lr: f32,
    /// The gradient's largest global norm.
    pub max_grad_norm: f32,
    /// Measure the robot told the truth every this many environment steps
    /// (`[distill]`'s `eval_profiles` x `eval_episodes`; 0: at the end only).
    pub eval_every: u64,
    /// Environment steps at the start in which only the value output's own
    /// weights are trained (the policy, and every layer it shares with the
    /// value, stay as they are): for a run that starts from a distilled
    /// robot (`mirl pretrain --recipe ppo --init`), whose value the
    /// planner's labels never taught, so that its first advantages are not
    /// noise that undoes the policy.
    pub value_warmup: u64,
}

impl Default for SetPpoConfig {
    fn default() -> Self {
        Self {
            steps: 2_000_000,
            envs: 16,
            horizon: 128,
            epochs: 4,
            minibatch: 256,
            gamma: 0.99,
            gae_lambda: 0.95,
            clip: 0.2,
            vf_coef: 0.5,
            ent_coef: 0.01,
            lr: 3e-4,
            max_grad_norm: 0.5,
            eval_every: 200_000,
            value_warmup: 0,
        }
    }
}

impl SetPpoConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), FieldError> {
        for (field, value) in [
            ("steps", self.steps),
            ("envs", self.envs as u64),
            ("horizon", self.horizon as u64),
            ("epochs", self.epochs as u64),
            ("minibatch", self.minibatch as u64),
        ] {
            at_least_one(field, value)?;
        }
        if self.envs > 4096 {
            return Err(FieldError::new("envs", "at most 4096", self.envs));
        }
        probability("gamma", f64::from(self.gamma))?;
        probability("gae_lambda", f64::from(self.gae_lambda))?;
        positive("clip", self.clip)?;
        positive("lr", self.lr)?;
        positive("max_grad_norm", self.max_grad_norm)?;
        for (field, value) in [("vf_coef", self.vf_coef), ("ent_coef", self.ent_coef)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(FieldError::new(field, "must be a finite number, 0 or more", value));
            }
        }
        Ok(())
    }
}

/// One measurement of a PPO run.
#[derive(Debug, Clone, Serialize)]
pub struct PpoReport {
    /// Environment steps so far.
    pub steps: u64,
    /// Wall seconds since the start, its measurements included.
    pub seconds: f64,
    /// Of which training (rollouts and updates).
    pub train_seconds: f64,
    /// Mean return of the episodes finished in the last rollouts.
    pub episode_return: f64,
    /// The policy's mean entropy over the last rollout's states.
    pub entropy: f64,
    /// Told the truth on held-out profiles: % of the oracle, pooled.
    pub told_truth: Option<f64>,
    /// The network's matrix-product operations so far: the rollouts'
    /// forward passes ([`SetNet::forward_flops`]) and the updates'
    /// training steps ([`SetNet::training_flops`]); measurements left out.
    pub flops: u64,
}

/// A rollout's state, as the update reads it back.
#[derive(Debug, Clone, Default)]
struct Rollout {
    fruits: Vec<f32>,
    counts: Vec<usize>,
    starts: Vec<usize>,
    contexts: Vec<f32>,
    choices: Vec<usize>,
    logps: Vec<f32>,
    values: Vec<f32>,
    rewards: Vec<f32>,
    dones: Vec<bool>,
}

impl Rollout {
    fn clear(&mut self) {
        self.fruits.clear();
        self.counts.clear();
        self.starts.clear();
        self.contexts.clear();
        self.choices.clear();
        self.logps.clear();
        self.values.clear();
        self.rewards.clear();
        self.dones.clear();
    }
}

/// One of the worlds a rollout steps, with the preference of its episode.
struct Lane {
    env: FruitWorld,
    obs: Vec<f32>,
    weights: Vec<f32>,
    entities: Entities,
    episode_return: f64,
}

/// Every world's state now, as one batch for the network.
#[derive(Debug, Default)]
struct LaneStates {
    fruits: Vec<f32>,
    starts: Vec<usize>,
    counts: Vec<usize>,
    contexts: Vec<f32>,
}

impl LaneStates {
    /// Reads each lane's state as `robot` does (`context` a buffer).
    fn fill(&mut self, robot: &SetRobot, lanes: &mut [Lane], context: &mut Vec<f32>) {
        self.fruits.clear();
        self.starts.clear();
        self.counts.clear();
        self.contexts.clear();
        for lane in lanes {
            robot.view.encode(&lane.env, &lane.weights, &mut lane.entities);
            fill_context(&lane.entities, context);
            self.starts.push(self.fruits.len());
            self.fruits.extend_from_slice(&lane.entities.fruits);
            self.counts.push(lane.entities.fruit_count());
            self.contexts.extend_from_slice(context);
        }
    }

    fn batch(&self) -> SetBatch<'_> {
        SetBatch { entities: &self.fruits, counts: &self.counts, contexts: &self.contexts }
    }
}

/// Log-softmax of `logits` (stable), into `out`.
fn log_softmax(logits: &[f32], out: &mut Vec<f32>) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let total: f32 = logits.iter().map(|z| (z - max).exp()).sum();
    let log_total = total.ln() + max;
    out.clear();
    out.extend(logits.iter().map(|z| z - log_total));
}

/// GAE(λ) advantages and the value targets (advantage + value) of a
/// rollout laid out step after step, `envs` states a step; `last_values`
/// are the values of the states the worlds are left in. A done step does
/// not bootstrap from the next.
pub fn gae(
    rewards: &[f32],
    values: &[f32],
    dones: &[bool],
    last_values: &[f32],
    gamma: f32,
    lambda: f32,
) -> (Vec<f32>, Vec<f32>) {
    let envs = last_values.len();
    let n = rewards.len();
    let mut advantages = vec![0.0f32; n];
    let mut running = vec![0.0f32; envs];
    for t in (0..n / envs).rev() {
        for e in 0..envs {
            let i = t * envs + e;
            let next_value = if t + 1 == n / envs { last_values[e] } else { values[i + envs] };
            let carry = if dones[i] { 0.0 } else { 1.0 };
            let delta = rewards[i] + gamma * next_value * carry - values[i];
            running[e] = delta + gamma * lambda * carry * running[e];
            advantages[i] = running[e];
        }
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

/// A lane on a fresh episode ([`any_preference_episode`]).
fn new_lane(world: &WorldConfig, d: &DistillConfig, rng: &mut Pcg64Mcg) -> Result<Lane, EnvError> {
    let (env, obs, weights) = any_preference_episode(world, d, "ppo", rng)?;
    Ok(Lane { env, obs, weights, entities: Entities::default(), episode_return: 0.0 })
}

/// Trains a set robot for any preference in `world` (or `[distill.worlds]`)
/// by PPO from reward alone, every draw from `seed`; `progress` hears each
/// measurement. The network's sizes are `distill`'s.
pub fn train(
    world: &WorldConfig,
    distill: &DistillConfig,
    config: &SetPpoConfig,
    seed: u64,
    config_toml: String,
    init: Option<SetRobot>,
    mut progress: impl FnMut(&PpoReport),
) -> Result<(SetRobot, Vec<PpoReport>), EnvError> {
    distill.weights.check()?;
    let start = std::time::Instant::now();
    let mut robot = match init {
        // RL after distillation: the robot's own network and view, and its
        // recipe named after both.
        Some(from) => {
            let recipe = format!("{}+ppo", from.recipe);
            let mut robot = untrained_robot(world, distill, from.net, &recipe, seed, config_toml);
            robot.view = from.view;
            robot
        }
        None => {
            let net = SetNet::new(set_shape(distill), Stream::SetPpoNetwork.seed(seed));
            untrained_robot(world, distill, net, "ppo", seed, config_toml)
        }
    };
    let adam = OptimizerConfig::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-5 };
    let mut optimizer = Optimizer::new(adam, robot.net.params.len());
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::SetPpoEpisodes.seed(seed));
    let mut lanes: Vec<Lane> =
        (0..config.envs).map(|_| new_lane(world, distill, &mut rng)).collect::<Result<_, _>>()?;
    let mut rollout = Rollout::default();
    let mut cache = SetCache::default();
    let mut context = Vec::new();
    let mut logp = Vec::new();
    let mut reports = Vec::new();
    let (mut steps, mut next_eval, mut train_seconds) = (0u64, config.eval_every, 0.0f64);
    let (mut finished_returns, mut finished) = (0.0f64, 0u64);
    let mut flops = 0u64;
    let mut states = LaneStates::default();
    while steps < config.steps {
        let training = std::time::Instant::now();
        rollout.clear();
        let mut entropy_sum = 0.0f64;
        for _ in 0..config.horizon {
            // Every world's state, one batch through the network.
            states.fill(&robot, &mut lanes, &mut context);
            let base = rollout.fruits.len();
            rollout.starts.extend(states.starts.iter().map(|at| base + at));
            rollout.fruits.extend_from_slice(&states.fruits);
            rollout.counts.extend_from_slice(&states.counts);
            rollout.contexts.extend_from_slice(&states.contexts);
            robot.net.forward_batch(states.batch(), &mut cache);
            for (b, lane) in lanes.iter_mut().enumerate() {
                let outputs = cache.outputs(b);
                let (scores, value) = outputs.split_at(outputs.len() - 1);
                let choice = sample_action(scores, uniform_f32(&mut rng));
                log_softmax(scores, &mut logp);
                entropy_sum -= logp.iter().map(|&l| f64::from(l.exp() * l)).sum::<f64>();
                let action = action_of(&robot.net, &lane.entities, choice);
                let step = lane.env.step(action, &mut lane.obs)?;
                lane.episode_return += f64::from(step.reward);
                rollout.choices.push(choice);
                rollout.logps.push(logp[choice]);
                rollout.values.push(value[0]);
                rollout.rewards.push(step.reward);
                rollout.dones.push(step.done());
                if step.done() {
                    finished_returns += lane.episode_return;
                    finished += 1;
                    *lane = new_lane(world, distill, &mut rng)?;
                }
            }
        }
        steps += (config.horizon * config.envs) as u64;
        // The values of the states the worlds are left in.
        states.fill(&robot, &mut lanes, &mut context);
        robot.net.forward_batch(states.batch(), &mut cache);
        let last: Vec<f32> =
            (0..lanes.len()).map(|b| *cache.outputs(b).last().unwrap_or(&0.0)).collect();
        let (advantages, returns) = gae(
            &rollout.rewards,
            &rollout.values,
            &rollout.dones,
            &last,
            config.gamma,
            config.gae_lambda,
        );
        // The rollout's states each went forward once (and the bootstrap's),
        // and each goes forward and back once an epoch.
        let per_state: u64 = rollout.counts.iter().map(|&n| robot.net.forward_flops(n)).sum();
        let bootstrap: u64 = states.counts.iter().map(|&n| robot.net.forward_flops(n)).sum();
        flops += per_state * (1 + 3 * config.epochs as u64) + bootstrap;
        let policy_too = steps > config.value_warmup;
        update(
            &mut robot.net,
            &mut optimizer,
            &rollout,
            (&advantages, &returns),
            policy_too,
            config,
            &mut rng,
        );
        robot.experience = steps;
        train_seconds += training.elapsed().as_secs_f64();
        let entropy = entropy_sum / rollout.choices.len().max(1) as f64;
        let due = (config.eval_every > 0 && steps >= next_eval) || steps >= config.steps;
        if due {
            while config.eval_every > 0 && next_eval <= steps {
                next_eval += config.eval_every;
            }
            let told_truth = if distill.eval_profiles == 0 {
                None
            } else {
                let measured = measure_told_truth(
                    &robot,
                    world,
                    distill.weights,
                    distill.eval_profiles,
                    distill.eval_episodes,
                    distill.beam_width,
                    seed,
                )?;
                Some(measured.pooled)
            };
            let report = PpoReport {
                steps,
                seconds: start.elapsed().as_secs_f64(),
                train_seconds,
                episode_return: if finished > 0 { finished_returns / finished as f64 } else { 0.0 },
                entropy,
                told_truth,
                flops,
            };
            (finished_returns, finished) = (0.0, 0);
            progress(&report);
            reports.push(report);
        }
    }
    Ok((robot, reports))
}

/// `config.epochs` passes of shuffled minibatches of PPO's loss over the
/// rollout (the value's alone unless `policy_too`).
fn update(
    net: &mut SetNet,
    optimizer: &mut Optimizer,
    rollout: &Rollout,
    (advantages, returns): (&[f32], &[f32]),
    policy_too: bool,
    config: &SetPpoConfig,
    rng: &mut Pcg64Mcg,
) {
    let ent_coef = if policy_too { config.ent_coef } else { 0.0 };
    // Before the policy trains, the value output's own weights alone move
    // (the layers it shares with the policy stay as they are).
    let value_only: Vec<usize> = if policy_too { Vec::new() } else { net.value_params() };
    let mut kept = Vec::new();
    let n = rollout.choices.len();
    let mut order: Vec<usize> = (0..n).collect();
    let mut grads = vec![0.0f32; net.params.len()];
    let mut cache = SetCache::default();
    let (mut fruits, mut counts, mut contexts) = (Vec::new(), Vec::new(), Vec::new());
    let mut d_out = Vec::new();
    let mut logp = Vec::new();
    let context_len = net.shape().context;
    let per_fruit = net.shape().entity;
    for _ in 0..config.epochs {
        for i in (1..n).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        for batch in order.chunks(config.minibatch) {
            fruits.clear();
            counts.clear();
            contexts.clear();
            for &i in batch {
                let at = rollout.starts[i];
                fruits.extend_from_slice(&rollout.fruits[at..at + rollout.counts[i] * per_fruit]);
                counts.push(rollout.counts[i]);
                contexts
                    .extend_from_slice(&rollout.contexts[i * context_len..(i + 1) * context_len]);
            }
            net.forward_batch(
                SetBatch { entities: &fruits, counts: &counts, contexts: &contexts },
                &mut cache,
            );
            // Advantages normalised over the minibatch.
            let m = batch.len() as f32;
            let mean = batch.iter().map(|&i| advantages[i]).sum::<f32>() / m;
            let var = batch.iter().map(|&i| (advantages[i] - mean).powi(2)).sum::<f32>()
                / (m - 1.0).max(1.0);
            let std = var.sqrt() + 1e-8;
            let scale = 1.0 / m;
            d_out.clear();
            for (b, &i) in batch.iter().enumerate() {
                let outputs = cache.outputs(b);
                let (scores, value) = outputs.split_at(outputs.len() - 1);
                log_softmax(scores, &mut logp);
                let adv = (advantages[i] - mean) / std;
                let choice = rollout.choices[i];
                let ratio = (logp[choice] - rollout.logps[i]).exp();
                // The clipped surrogate's gradient flows only where the
                // unclipped term is the smaller one.
                let active = !((adv > 0.0 && ratio > 1.0 + config.clip)
                    || (adv < 0.0 && ratio < 1.0 - config.clip));
                let g = if active && policy_too { -ratio * adv } else { 0.0 };
                let entropy: f32 = -logp.iter().map(|&l| l.exp() * l).sum::<f32>();
                for (j, &l) in logp.iter().enumerate() {
                    let p = l.exp();
                    // d(-r A)/dz = -r A (1[j = choice] - p); d(-c H)/dz = c p (log p + H).
                    let policy = g * (f32::from(u8::from(j == choice)) - p);
                    let bonus = ent_coef * p * (l + entropy);
                    d_out.push((policy + bonus) * scale);
                }
                d_out.push(config.vf_coef * (value[0] - returns[i]) * scale);
            }
            grads.fill(0.0);
            net.backward(&cache, &d_out, &mut grads);
            if !policy_too {
                kept.clear();
                kept.extend(value_only.iter().map(|&i| grads[i]));
                grads.fill(0.0);
                for (&i, &g) in value_only.iter().zip(&kept) {
                    grads[i] = g;
                }
            }
            let norm = grads.iter().map(|g| g * g).sum::<f32>().sqrt();
            if norm > config.max_grad_norm {
                let s = config.max_grad_norm / norm;
                grads.iter_mut().for_each(|g| *g *= s);
            }
            optimizer.step(&mut net.params, &grads, config.lr);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_matches_a_hand_computed_rollout() {
        // Two worlds, three steps; world 1's episode ends at step 1.
        // γ = 0.5, λ = 0.5.
        let rewards = [1.0, 0.0, 0.0, 2.0, 1.0, 0.0];
        let values = [0.5, 1.0, 0.25, 0.5, 0.0, 1.0];
        let dones = [false, false, false, true, false, false];
        let last = [2.0, 4.0];
        let (adv, ret) = gae(&rewards, &values, &dones, &last, 0.5, 0.5);
        // World 0: δ2 = 1 + 0.5·2 − 0 = 2; δ1 = 0 + 0.5·0 − 0.25 = −0.25;
        // δ0 = 1 + 0.5·0.25 − 0.5 = 0.625.
        // A2 = 2; A1 = −0.25 + 0.25·2 = 0.25; A0 = 0.625 + 0.25·0.25 = 0.6875.
        // World 1: δ2 = 0 + 0.5·4 − 1 = 1; step 1 is done: δ1 = 2 − 0.5 = 1.5,
        // A1 = 1.5 (no carry); δ0 = 0 + 0.5·0.5 − 1 = −0.75, A0 = −0.75 + 0.25·1.5.
        let expected = [0.6875, -0.375, 0.25, 1.5, 2.0, 1.0];
        for (a, e) in adv.iter().zip(expected) {
            assert!((a - e).abs() < 1e-6, "{adv:?}");
        }
        for i in 0..6 {
            assert!((ret[i] - (adv[i] + values[i])).abs() < 1e-6);
        }
    }

    /// Rollouts of 16 worlds x 64 steps, minibatches of 256.
    fn small_ppo(steps: u64) -> SetPpoConfig {
        SetPpoConfig { steps, envs: 16, horizon: 64, minibatch: 256, ..SetPpoConfig::default() }
    }

    #[test]
    fn ppo_learns_from_reward_alone_and_repeats_bit_for_bit() {
        let (world, distill) = crate::learn::distill::tests::small();
        let distill = DistillConfig { eval_profiles: 8, eval_episodes: 5, ..distill };
        let config = SetPpoConfig { eval_every: 20_480, ..small_ppo(40_960) };
        let (robot, reports) =
            train(&world, &distill, &config, 3, String::new(), None, |_| {}).unwrap();
        assert_eq!(reports.len(), 2);
        assert_eq!(robot.experience, 40_960);
        // Each state forward once and forward-and-back once an epoch: at
        // least 13 forward passes of a state with no fruit left, at most of
        // one with all 6 fruits, per env step (the bootstraps beside them).
        let per_step = reports[1].flops as f64 / reports[1].steps as f64;
        let pass = |n| robot.net.forward_flops(n) as f64;
        assert!(per_step > 13.0 * pass(0) && per_step < 14.0 * pass(6), "{per_step}");
        assert!(reports[1].flops > reports[0].flops);
        let untrained =
            SetRobot { net: SetNet::new(robot.net.shape().clone(), 99), ..robot.clone() };
        let before =
            measure_told_truth(&untrained, &world, distill.weights, 8, 5, 16, 3).unwrap().pooled;
        let after = reports[1].told_truth.unwrap();
        assert!(after > before + 15.0, "PPO {after} % against untrained {before} %");
        let (again, _) = train(&world, &distill, &config, 3, String::new(), None, |_| {}).unwrap();
        assert_eq!(again.net.params, robot.net.params);
    }

    #[test]
    fn ppo_after_distillation_warms_the_value_alone_then_trains_the_policy() {
        let (world, distill) = crate::learn::distill::tests::small();
        let distill =
            DistillConfig { rounds: 2, states_per_round: 2_000, eval_profiles: 0, ..distill };
        let (taught, _) =
            crate::learn::distill::distill(&world, &distill, 5, String::new(), |_| {}).unwrap();
        // Warm-up only: the value's own weights move, nothing else.
        let warm = SetPpoConfig { eval_every: 0, value_warmup: 2_048, ..small_ppo(2_048) };
        let (warmed, _) =
            train(&world, &distill, &warm, 5, String::new(), Some(taught.clone()), |_| {}).unwrap();
        assert_eq!(warmed.recipe, "distill+ppo");
        let value = taught.net.value_params();
        let moved: Vec<usize> = (0..taught.net.params.len())
            .filter(|&i| taught.net.params[i] != warmed.net.params[i])
            .collect();
        assert!(!moved.is_empty() && moved.iter().all(|i| value.contains(i)), "{moved:?}");
        // Past the warm-up the policy trains too (its layers move).
        let on = SetPpoConfig { steps: 4_096, ..warm };
        let (tuned, _) =
            train(&world, &distill, &on, 5, String::new(), Some(taught.clone()), |_| {}).unwrap();
        let policy_moved = (0..taught.net.params.len())
            .any(|i| !value.contains(&i) && taught.net.params[i] != tuned.net.params[i]);
        assert!(policy_moved);
        assert_eq!(tuned.view, taught.view);
    }

    #[test]
    fn a_bad_section_names_its_field() {
        let bad = |c: SetPpoConfig| c.validate().unwrap_err().to_string();
        let base = SetPpoConfig::default();
        assert!(bad(SetPpoConfig { envs: 0, ..base.clone() }).contains("envs"));
        assert!(bad(SetPpoConfig { gamma: 1.5, ..base.clone() }).contains("gamma"));
        assert!(bad(SetPpoConfig { ent_coef: -1.0, ..base.clone() }).contains("ent_coef"));
        base.validate().unwrap();
    }
}
