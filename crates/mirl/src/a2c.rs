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

use crate::credit::{CreditWindow, FeedbackLedger};
use crate::metrics::EpisodeCurve;
use crate::nn::{
    ActorCritic, FusedMlp, LossWeights, MlpShape, OptimizerConfig, UpdateBatch, UpdateStats,
};
use crate::person::SimulatedPerson;
use crate::rollout::RolloutBuffer;
use crate::teacher::{Teacher, Transition};
use std::collections::VecDeque;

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
    /// Signals the teacher gave (the human's effort), when it is a person.
    pub signals: u64,
    /// `(env steps, signals so far)` after every step, when it is a person.
    pub signal_curve: Vec<(u64, u64)>,
}

impl TrainLog {
    /// Signals given by env step `step` (0 before the first record).
    pub fn signals_at(&self, step: u64) -> u64 {
        let n = self.signal_curve.partition_point(|&(s, _)| s <= step);
        if n == 0 { 0 } else { self.signal_curve[n - 1].1 }
    }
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

/// A uniform draw in [0, 1) with 24 random bits, as action sampling uses it.
pub fn uniform_f32(rng: &mut impl Rng) -> f32 {
    (rng.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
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

    /// Samples an action per copy from `logits` into `self.actions`.
    fn sample_actions(rng: &mut Pcg64Mcg, logits: &[f32], actions_n: usize, out: &mut [usize]) {
        for (i, action) in out.iter_mut().enumerate() {
            let u = uniform_f32(rng);
            *action = sample_action(&logits[i * actions_n..(i + 1) * actions_n], u);
        }
    }

    /// `gamma * V(final observation)` for every copy truncated in the last
    /// step, as `(copy, value)` pairs in `self.final_rows`/`self.last_values`
    /// order: truncation is not the end of the task, so its reward bootstraps.
    fn truncation_bootstraps(&mut self, env: &VecEnv) -> Vec<(usize, f32)> {
        let obs_len = self.model.obs_len();
        self.final_rows.clear();
        self.final_obs.clear();
        for i in 0..env.copies() {
            if env.truncated()[i] {
                self.final_rows.push(i);
                self.final_obs
                    .extend_from_slice(&env.final_observations()[i * obs_len..(i + 1) * obs_len]);
            }
        }
        if self.final_rows.is_empty() {
            return Vec::new();
        }
        let (_, values) = self.model.forward(&self.final_obs);
        self.final_rows.iter().zip(values).map(|(&i, &v)| (i, self.config.gamma * v)).collect()
    }

    /// GAE over the filled buffer (with `self.last_values`) and one update.
    fn learn(&mut self, steps: u64, budget: u64, from_rollout_cache: bool) -> UpdateStats {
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
                let remaining = 1.0 - (steps as f64 / budget as f64).min(1.0);
                (f64::from(self.config.learning_rate) * remaining) as f32
            }
        };
        let batch = UpdateBatch {
            observations: &self.buffer.observations,
            actions: &self.buffer.actions,
            advantages: &self.buffer.advantages,
            returns: &self.buffer.returns,
        };
        let weights = self.config.loss_weights();
        if from_rollout_cache {
            self.model.update_rollout(&batch, &weights, lr)
        } else {
            self.model.update(&batch, &weights, lr)
        }
    }

    /// One update on the first `n_steps` of `held` (which must hold at
    /// least `n_steps + 1`: the next one's values bootstrap the last).
    pub(crate) fn learn_from_held<'a>(
        &mut self,
        held: impl Iterator<Item = &'a HeldStep>,
        steps: u64,
        budget: u64,
    ) -> UpdateStats {
        let mut held = held;
        for (t, h) in held.by_ref().take(self.config.n_steps).enumerate() {
            let rows = self.buffer.step_rows(t);
            self.buffer.observations_at(t).copy_from_slice(&h.observations);
            self.buffer.values[rows.clone()].copy_from_slice(&h.values);
            self.buffer.rewards[rows.clone()].copy_from_slice(&h.rewards);
            self.buffer.dones[rows.clone()].copy_from_slice(&h.dones);
            self.buffer.actions[rows].copy_from_slice(&h.actions);
        }
        if let Some(next) = held.next() {
            self.last_values.copy_from_slice(&next.values);
        }
        self.learn(steps, budget, false)
    }

    /// The config.
    pub fn config(&self) -> &A2cConfig {
        &self.config
    }

    fn check_env(&self, env: &VecEnv) {
        assert_eq!(env.copies(), self.config.copies, "the env has a2c.copies copies");
        assert_eq!(
            env.observation_len(),
            self.model.obs_len(),
            "network and env agree on the observation"
        );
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
        self.check_env(env);
        let copies = self.config.copies;
        let actions_n = self.model.action_count();
        let mut log = TrainLog::default();
        let mut rows_log = RowLogger::new(options);
        let mut steps = 0u64;
        let watches = teacher.watches_world();
        env.drain_episodes(|_| {});
        while steps < options.budget {
            for t in 0..self.config.n_steps {
                self.buffer.observations_at(t).copy_from_slice(env.observations());
                let (logits, values) = self.model.forward_step(t, env.observations());
                let rows = self.buffer.step_rows(t);
                Self::sample_actions(&mut self.rng, logits, actions_n, &mut self.actions);
                self.buffer.values[rows.clone()].copy_from_slice(values);
                for (slot, &a) in self.buffer.actions[rows.clone()].iter_mut().zip(&self.actions) {
                    *slot = a as u8;
                }
                if watches {
                    for i in 0..copies {
                        if let Some(world) = env.world(i) {
                            teacher.before_step(i, world);
                        }
                    }
                }
                env.step(&self.actions)?;
                steps += copies as u64;
                for i in 0..copies {
                    let step = Transition::from_env(env, i, self.actions[i]);
                    let row = rows.start + i;
                    self.buffer.rewards[row] = teacher.feedback(&step).unwrap_or(0.0);
                    self.buffer.dones[row] = env.terminated()[i] || env.truncated()[i];
                }
                for (i, bootstrap) in self.truncation_bootstraps(env) {
                    self.buffer.rewards[rows.start + i] += bootstrap;
                }
                env.drain_episodes(|e| log.curve.push(steps, e.episode_return));
            }
            let (_, last_values) = self.model.forward(env.observations());
            self.last_values.copy_from_slice(last_values);
            let stats = self.learn(steps, options.budget, true);
            progress(steps);
            if !rows_log.record(&stats, steps, &mut log) {
                break;
            }
        }
        log.env_steps = steps;
        Ok(log)
    }

    /// Trains from simulated people, one per copy, through TAMER's credit
    /// assignment: each copy's steps are shown to its person one every
    /// `feedback.step_seconds`, the person's timed signals are credited over
    /// the window, and a step's reward is its credited feedback. A step is
    /// learnt from only once its reward is final (the window has closed), so
    /// rollouts are held back by `max_delay / step_seconds` steps; their
    /// values come from collection time. Counts the signals in the log.
    pub fn train_from_people<T: Teacher>(
        &mut self,
        env: &mut VecEnv,
        people: &mut [SimulatedPerson<T>],
        feedback: FeedbackOptions,
        options: TrainOptions,
        progress: &mut dyn FnMut(u64),
    ) -> Result<TrainLog, EnvError> {
        self.check_env(env);
        let copies = self.config.copies;
        assert_eq!(people.len(), copies, "one person per copy");
        let (actions_n, obs_len, n) =
            (self.model.action_count(), self.model.obs_len(), self.config.n_steps);
        let mut ledgers: Vec<FeedbackLedger> = (0..copies)
            .map(|_| FeedbackLedger::new(feedback.window, feedback.step_seconds))
            .collect();
        let mut held: VecDeque<HeldStep> = VecDeque::new();
        let mut pool: Vec<HeldStep> = Vec::new();
        let (mut base, mut shown) = (0u64, 0u64);
        let mut log = TrainLog::default();
        let mut rows_log = RowLogger::new(options);
        let mut steps = 0u64;
        env.drain_episodes(|_| {});
        'training: while steps < options.budget {
            let mut h = pool.pop().unwrap_or_else(|| HeldStep::new(copies, obs_len));
            h.observations.copy_from_slice(env.observations());
            let (logits, values) = self.model.forward(env.observations());
            Self::sample_actions(&mut self.rng, logits, actions_n, &mut self.actions);
            h.values.copy_from_slice(values);
            crate::person::show_worlds(people, env);
            env.step(&self.actions)?;
            steps += copies as u64;
            for i in 0..copies {
                h.actions[i] = self.actions[i] as u8;
                h.dones[i] = env.terminated()[i] || env.truncated()[i];
                h.rewards[i] = 0.0;
                h.ready[i] = false;
                let step = Transition::from_env(env, i, self.actions[i]);
                let index = ledgers[i].show_step();
                if let Some(signal) = people[i].watch(index, &step) {
                    ledgers[i].signal(signal.time, f64::from(signal.value));
                    log.signals += 1;
                }
            }
            for (i, bootstrap) in self.truncation_bootstraps(env) {
                h.rewards[i] = bootstrap;
            }
            held.push_back(h);
            shown += 1;
            log.signal_curve.push((steps, log.signals));
            env.drain_episodes(|e| log.curve.push(steps, e.episode_return));
            let now = shown as f64 * feedback.step_seconds;
            for (i, ledger) in ledgers.iter_mut().enumerate() {
                for (index, reward) in ledger.take_final(now) {
                    if let Some(step) =
                        index.checked_sub(base).and_then(|k| held.get_mut(k as usize))
                    {
                        step.rewards[i] += reward as f32;
                        step.ready[i] = true;
                    }
                }
            }
            while held.len() > n && held.iter().take(n).all(|h| h.ready.iter().all(|&r| r)) {
                let stats = self.learn_from_held(held.iter(), steps, options.budget);
                for _ in 0..n {
                    if let Some(h) = held.pop_front() {
                        pool.push(h);
                    }
                }
                base += n as u64;
                progress(steps);
                if !rows_log.record(&stats, steps, &mut log) {
                    break 'training;
                }
            }
        }
        log.env_steps = steps;
        Ok(log)
    }
}

/// How feedback from simulated people is timed and credited.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedbackOptions {
    /// The credit window.
    pub window: CreditWindow,
    /// How long each step is shown (s).
    pub step_seconds: f64,
}

/// One vectorised step waiting for its feedback to be final.
#[derive(Debug, Clone)]
pub(crate) struct HeldStep {
    pub(crate) observations: Vec<f32>,
    pub(crate) actions: Vec<u8>,
    pub(crate) values: Vec<f32>,
    pub(crate) rewards: Vec<f32>,
    pub(crate) dones: Vec<bool>,
    pub(crate) ready: Vec<bool>,
}

impl HeldStep {
    pub(crate) fn new(copies: usize, obs_len: usize) -> Self {
        Self {
            observations: vec![0.0; copies * obs_len],
            actions: vec![0; copies],
            values: vec![0.0; copies],
            rewards: vec![0.0; copies],
            dones: vec![false; copies],
            ready: vec![false; copies],
        }
    }
}

/// Averages update statistics into metrics rows at the logging interval,
/// and stops training on a non-finite loss.
pub(crate) struct RowLogger {
    options: TrainOptions,
    next: u64,
    sums: [f64; 4],
    updates: u32,
    last_time: std::time::Instant,
    last_steps: u64,
}

impl RowLogger {
    pub(crate) fn new(options: TrainOptions) -> Self {
        Self {
            options,
            next: options.log_every.max(1),
            sums: [0.0; 4],
            updates: 0,
            last_time: std::time::Instant::now(),
            last_steps: 0,
        }
    }

    /// Adds one update to the running averages; false if a loss was not finite.
    pub(crate) fn add(&mut self, stats: &UpdateStats) -> bool {
        let values = [stats.policy_loss, stats.value_loss, stats.entropy, stats.grad_norm];
        for (s, v) in self.sums.iter_mut().zip(values) {
            *s += f64::from(v);
        }
        self.updates += 1;
        values.iter().all(|v| v.is_finite())
    }

    /// Writes a metrics row (and a timing row) when the logging interval or
    /// the budget is reached, or when `force`d; returns whether it did.
    pub(crate) fn log_if_due(&mut self, steps: u64, log: &mut TrainLog, force: bool) -> bool {
        if !(steps >= self.next || force || steps >= self.options.budget) {
            return false;
        }
        let n = f64::from(self.updates.max(1));
        log.rows.push(MetricsRow {
            env_steps: steps,
            episodes: log.curve.len() as u64,
            smoothed_return: log.curve.smoothed_after(log.curve.len(), self.options.window),
            policy_loss: self.sums[0] / n,
            value_loss: self.sums[1] / n,
            entropy: self.sums[2] / n,
            grad_norm: self.sums[3] / n,
        });
        let now = std::time::Instant::now();
        let seconds = now.duration_since(self.last_time).as_secs_f64().max(1e-9);
        log.timing.push(TimingRow {
            env_steps: steps,
            steps_per_second: (steps - self.last_steps) as f64 / seconds,
        });
        self.last_time = now;
        self.last_steps = steps;
        self.sums = [0.0; 4];
        self.updates = 0;
        while self.next <= steps {
            self.next += self.options.log_every.max(1);
        }
        true
    }

    /// Records one A2C update; returns false when training must stop (NaN).
    fn record(&mut self, stats: &UpdateStats, steps: u64, log: &mut TrainLog) -> bool {
        let finite = self.add(stats);
        self.log_if_due(steps, log, !finite);
        if !finite {
            log.diverged = Some(format!(
                "non-finite loss at env step {steps} (policy {}, value {}, entropy {}, grad norm {})",
                stats.policy_loss, stats.value_loss, stats.entropy, stats.grad_norm
            ));
        }
        finite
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
