//! Advantage actor-critic, as Stable-Baselines3 defines it, with its defaults.
//!
//! One algorithm, top to bottom: collect `n_steps` steps from every copy of
//! a [`VecEnv`] (the reward of each step comes from a [`Teacher`]), fold the
//! value of the final observation into the reward of truncated steps,
//! compute GAE in the rollout buffer, take one gradient step. The network is
//! anything behind the [`ActorCritic`] seam.

use mirl_env::{EnvError, VecEnv};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::metrics::EpisodeCurve;
use crate::nn::{
    ActorCritic, FusedMlp, LossWeights, MlpShape, OptimizerConfig, UpdateBatch, UpdateStats,
};
use crate::rollout::RolloutBuffer;
use crate::teacher::{Teacher, Transition};

/// How the learning rate changes over a phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LrSchedule {
    /// The same rate throughout (SB3's default).
    #[default]
    Constant,
    /// Falls linearly to 0 at the end of the phase.
    Linear,
}

/// A2C's hyper-parameters; defaults are Stable-Baselines3's.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct A2cConfig {
    /// Environment copies stepped together. SB3 default in the spec: 16.
    pub copies: usize,
    /// Hidden layer widths of both the actor and the critic. SB3: [64, 64].
    pub hidden: Vec<usize>,
    /// Learning rate. SB3: 7e-4.
    pub learning_rate: f32,
    /// `constant` (SB3) or `linear` decay to 0 over each phase.
    pub lr_schedule: LrSchedule,
    /// Steps per copy per update. SB3: 5.
    pub n_steps: usize,
    /// Discount. SB3: 0.99.
    pub gamma: f32,
    /// GAE lambda. SB3's A2C: 1.0 (plain n-step returns).
    pub gae_lambda: f32,
    /// Entropy bonus weight. SB3: 0.0.
    pub ent_coef: f32,
    /// Value loss weight. SB3: 0.5.
    pub vf_coef: f32,
    /// Global gradient-norm clip. SB3: 0.5.
    pub max_grad_norm: f32,
    /// Normalise advantages per batch. SB3's A2C: false.
    pub normalize_advantage: bool,
    /// The optimiser. SB3's A2C: RMSprop (alpha 0.99, eps 1e-5).
    pub optimizer: OptimizerConfig,
}

impl Default for A2cConfig {
    fn default() -> Self {
        Self {
            copies: 16,
            hidden: vec![64, 64],
            learning_rate: 7e-4,
            lr_schedule: LrSchedule::Constant,
            n_steps: 5,
            gamma: 0.99,
            gae_lambda: 1.0,
            ent_coef: 0.0,
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            normalize_advantage: false,
            optimizer: OptimizerConfig::default(),
        }
    }
}

impl A2cConfig {
    /// Checks every field; `Err` names the field and the fix.
    pub fn validate(&self) -> Result<(), String> {
        if self.copies == 0 {
            return Err("a2c.copies must be at least 1".into());
        }
        if self.n_steps == 0 {
            return Err("a2c.n_steps must be at least 1".into());
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(format!(
                "a2c.hidden must list positive layer widths, e.g. [64, 64] (got {:?})",
                self.hidden
            ));
        }
        for (name, v) in
            [("learning_rate", self.learning_rate), ("max_grad_norm", self.max_grad_norm)]
        {
            if !(v > 0.0 && v.is_finite()) {
                return Err(format!("a2c.{name} must be a positive number (got {v})"));
            }
        }
        for (name, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(format!("a2c.{name} must be between 0 and 1 (got {v})"));
            }
        }
        for (name, v) in [("ent_coef", self.ent_coef), ("vf_coef", self.vf_coef)] {
            if !(v >= 0.0 && v.is_finite()) {
                return Err(format!("a2c.{name} must be a number >= 0 (got {v})"));
            }
        }
        self.optimizer.validate()
    }

    /// The network of this config for an env with `obs_len` and `actions`.
    pub fn network(&self, obs_len: usize, actions: usize, seed: u64) -> Result<FusedMlp, String> {
        FusedMlp::new(
            MlpShape { obs_len, hidden: self.hidden.clone(), actions },
            self.optimizer,
            seed,
        )
    }

    fn loss_weights(&self) -> LossWeights {
        LossWeights {
            ent_coef: self.ent_coef,
            vf_coef: self.vf_coef,
            max_grad_norm: self.max_grad_norm,
        }
    }
}

/// One row of a phase's metrics (averages over the updates since the last row).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MetricsRow {
    /// Environment steps (all copies) so far in this phase.
    pub env_steps: u64,
    /// Episodes finished so far.
    pub episodes: u64,
    /// Mean return of the last `window` episodes, once that many finished.
    pub smoothed_return: Option<f64>,
    /// Mean policy loss.
    pub policy_loss: f64,
    /// Mean value loss.
    pub value_loss: f64,
    /// Mean policy entropy.
    pub entropy: f64,
    /// Mean gradient norm before clipping.
    pub grad_norm: f64,
}

/// Wall-clock throughput beside a metrics row (kept apart: it is the one
/// thing that differs between two runs of the same seed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingRow {
    /// Environment steps so far.
    pub env_steps: u64,
    /// Environment steps per second since the previous row.
    pub steps_per_second: f64,
}

/// What a training phase produced.
#[derive(Debug, Clone, Default)]
pub struct TrainLog {
    /// Every finished episode.
    pub curve: EpisodeCurve,
    /// Metrics rows at the logging interval.
    pub rows: Vec<MetricsRow>,
    /// Throughput rows at the same steps.
    pub timing: Vec<TimingRow>,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Set when training stopped on a non-finite loss.
    pub diverged: Option<String>,
}

/// Options of one call to [`A2c::train`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainOptions {
    /// Environment steps (all copies) to take; the last rollout may overshoot.
    pub budget: u64,
    /// A metrics row every this many steps.
    pub log_every: u64,
    /// Episodes in the smoothing window.
    pub window: usize,
}

/// The A2C learner: a network, its rollout buffer and its sampling stream.
pub struct A2c<M: ActorCritic = FusedMlp> {
    config: A2cConfig,
    model: M,
    buffer: RolloutBuffer,
    rng: Pcg64Mcg,
    actions: Vec<usize>,
    final_obs: Vec<f32>,
    final_rows: Vec<usize>,
    last_values: Vec<f32>,
}

/// Samples an action from logits with one uniform draw (inverse CDF).
pub fn sample_action(logits: &[f32], uniform: f32) -> usize {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let total: f32 = logits.iter().map(|z| (z - max).exp()).sum();
    let target = uniform * total;
    let mut acc = 0.0;
    for (j, z) in logits.iter().enumerate() {
        acc += (z - max).exp();
        if target < acc {
            return j;
        }
    }
    logits.len() - 1
}

/// The most probable action (the first on ties).
pub fn greedy_action(logits: &[f32]) -> usize {
    let mut best = 0;
    for (j, &z) in logits.iter().enumerate() {
        if z > logits[best] {
            best = j;
        }
    }
    best
}

impl<M: ActorCritic> A2c<M> {
    /// A learner around `model`, sampling actions from `seed`.
    pub fn new(config: A2cConfig, model: M, seed: u64) -> Self {
        let (copies, obs_len) = (config.copies, model.obs_len());
        Self {
            buffer: RolloutBuffer::new(config.n_steps, copies, obs_len),
            rng: Pcg64Mcg::seed_from_u64(seed),
            actions: vec![0; copies],
            final_obs: Vec::with_capacity(copies * obs_len),
            final_rows: Vec::with_capacity(copies),
            last_values: vec![0.0; copies],
            config,
            model,
        }
    }

    /// The network.
    pub fn model(&self) -> &M {
        &self.model
    }

    /// The network, mutably.
    pub fn model_mut(&mut self) -> &mut M {
        &mut self.model
    }

    /// Gives the network back.
    pub fn into_model(self) -> M {
        self.model
    }

    /// Trains for `options.budget` env steps on `env`, rewarded by `teacher`.
    /// `progress` is told the steps taken so far after every update.
    pub fn train(
        &mut self,
        env: &mut VecEnv,
        teacher: &mut dyn Teacher,
        options: TrainOptions,
        progress: &mut dyn FnMut(u64),
    ) -> Result<TrainLog, EnvError> {
        assert_eq!(env.copies(), self.config.copies, "the env has a2c.copies copies");
        assert_eq!(
            env.observation_len(),
            self.model.obs_len(),
            "network and env agree on the observation"
        );
        let copies = self.config.copies;
        let obs_len = self.model.obs_len();
        let actions_n = self.model.action_count();
        let weights = self.config.loss_weights();
        let mut log = TrainLog::default();
        let mut steps = 0u64;
        let mut next_log = options.log_every.max(1);
        let mut sums = [0.0f64; 4];
        let mut updates_since = 0u32;
        let mut last_time = std::time::Instant::now();
        let mut last_log_steps = 0u64;
        env.drain_episodes(|_| {});
        while steps < options.budget {
            for t in 0..self.config.n_steps {
                self.buffer.observations_at(t).copy_from_slice(env.observations());
                let (logits, values) = self.model.forward_step(t, env.observations());
                let rows = self.buffer.step_rows(t);
                for i in 0..copies {
                    let u: f32 = (self.rng.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32);
                    let a = sample_action(&logits[i * actions_n..(i + 1) * actions_n], u);
                    self.actions[i] = a;
                    self.buffer.actions[rows.start + i] = a as u8;
                    self.buffer.values[rows.start + i] = values[i];
                }
                env.step(&self.actions)?;
                steps += copies as u64;
                self.final_rows.clear();
                self.final_obs.clear();
                for i in 0..copies {
                    let step = Transition {
                        copy: i,
                        action: self.actions[i],
                        picked: env.picked()[i],
                        env_reward: env.rewards()[i],
                    };
                    let row = rows.start + i;
                    self.buffer.rewards[row] = teacher.feedback(&step).unwrap_or(0.0);
                    self.buffer.dones[row] = env.terminated()[i] || env.truncated()[i];
                    if env.truncated()[i] {
                        self.final_rows.push(row);
                        self.final_obs.extend_from_slice(
                            &env.final_observations()[i * obs_len..(i + 1) * obs_len],
                        );
                    }
                }
                if !self.final_rows.is_empty() {
                    // Truncation is not the end of the task: bootstrap from V(final obs).
                    let (_, final_values) = self.model.forward(&self.final_obs);
                    for (k, &row) in self.final_rows.iter().enumerate() {
                        self.buffer.rewards[row] += self.config.gamma * final_values[k];
                    }
                }
                env.drain_episodes(|e| log.curve.push(steps, e.episode_return));
            }
            let (_, last_values) = self.model.forward(env.observations());
            self.last_values.copy_from_slice(last_values);
            self.buffer.compute_advantages(
                &self.last_values,
                self.config.gamma,
                self.config.gae_lambda,
            );
            if self.config.normalize_advantage {
                normalise(&mut self.buffer.advantages);
            }
            let lr = match self.config.lr_schedule {
                LrSchedule::Constant => self.config.learning_rate,
                LrSchedule::Linear => {
                    let remaining = 1.0 - (steps as f64 / options.budget as f64).min(1.0);
                    (f64::from(self.config.learning_rate) * remaining) as f32
                }
            };
            let batch = UpdateBatch {
                observations: &self.buffer.observations,
                actions: &self.buffer.actions,
                advantages: &self.buffer.advantages,
                returns: &self.buffer.returns,
            };
            let stats: UpdateStats = self.model.update_rollout(&batch, &weights, lr);
            let finite = [stats.policy_loss, stats.value_loss, stats.entropy, stats.grad_norm]
                .iter()
                .all(|v| v.is_finite());
            for (s, v) in sums.iter_mut().zip([
                stats.policy_loss,
                stats.value_loss,
                stats.entropy,
                stats.grad_norm,
            ]) {
                *s += f64::from(v);
            }
            updates_since += 1;
            progress(steps);
            let stop = !finite || steps >= options.budget;
            if steps >= next_log || stop {
                let n = f64::from(updates_since.max(1));
                log.rows.push(MetricsRow {
                    env_steps: steps,
                    episodes: log.curve.len() as u64,
                    smoothed_return: log.curve.smoothed_after(log.curve.len(), options.window),
                    policy_loss: sums[0] / n,
                    value_loss: sums[1] / n,
                    entropy: sums[2] / n,
                    grad_norm: sums[3] / n,
                });
                let now = std::time::Instant::now();
                let seconds = now.duration_since(last_time).as_secs_f64().max(1e-9);
                log.timing.push(TimingRow {
                    env_steps: steps,
                    steps_per_second: (steps - last_log_steps) as f64 / seconds,
                });
                last_time = now;
                last_log_steps = steps;
                sums = [0.0; 4];
                updates_since = 0;
                while next_log <= steps {
                    next_log += options.log_every.max(1);
                }
            }
            if !finite {
                log.diverged = Some(format!(
                    "non-finite loss at env step {steps} (policy {}, value {}, entropy {}, grad norm {})",
                    stats.policy_loss, stats.value_loss, stats.entropy, stats.grad_norm
                ));
                break;
            }
        }
        log.env_steps = steps;
        Ok(log)
    }
}

fn normalise(values: &mut [f32]) {
    let n = values.len() as f64;
    let mean = values.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var =
        values.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / (n - 1.0).max(1.0);
    let sd = var.sqrt() + 1e-8;
    for v in values {
        *v = ((f64::from(*v) - mean) / sd) as f32;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sampling_follows_the_softmax() {
        let logits = [0.0, (3.0f32).ln(), f32::NEG_INFINITY];
        // p = [0.25, 0.75, 0]
        assert_eq!(sample_action(&logits, 0.0), 0);
        assert_eq!(sample_action(&logits, 0.24), 0);
        assert_eq!(sample_action(&logits, 0.26), 1);
        assert_eq!(sample_action(&logits, 0.999), 1);
        assert_eq!(greedy_action(&logits), 1);
        assert_eq!(greedy_action(&[1.0, 1.0]), 0);
    }

    #[test]
    fn defaults_are_sb3s_and_valid() {
        let c = A2cConfig::default();
        c.validate().unwrap();
        assert_eq!((c.n_steps, c.copies, c.learning_rate, c.gamma), (5, 16, 7e-4, 0.99));
        let bad = A2cConfig { gamma: 1.5, ..A2cConfig::default() };
        assert!(bad.validate().unwrap_err().contains("a2c.gamma"));
    }
}
