//! Advantage actor-critic, as Stable-Baselines3 defines it, with its defaults.
//!
//! One algorithm, top to bottom: collect `n_steps` steps from every copy of
//! a [`VecEnv`] (the reward of each step comes from a [`Teacher`]), fold the
//! value of the final observation into the reward of truncated steps,
//! compute GAE in the rollout buffer, take one gradient step. The network is
//! anything behind the [`ActorCritic`] seam.

use std::collections::VecDeque;

use mirl_env::{EnvError, VecEnv};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, non_negative, positive};
use crate::learn::rollout::{HeldStep, RolloutBuffer};
use crate::learn::train_log::{RowLogger, TrainError, TrainLog, TrainOptions};
use crate::nn::{
    ActorCritic, FirstLayer, FusedMlp, LossWeights, MlpShape, OptimizerConfig, UpdateBatch,
    UpdateStats,
};
use crate::people::credit::FeedbackLedger;
use crate::people::person::Person;
use crate::people::teacher::{Teacher, Transition};
use crate::people::watching::{Audience, FeedbackOptions};
use crate::robot::policy::{sample_action, uniform_f32};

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
    /// How the network's first layer is computed: `sparse` (the default:
    /// from the entries that differ from their column's majority value) or
    /// `dense` (one matrix product, the reference). The same function up to
    /// summation order; sparse is faster.
    pub first_layer: FirstLayer,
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
            first_layer: FirstLayer::Sparse,
        }
    }
}

impl A2cConfig {
    /// Checks every field; the error names it relative to the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_least_one("copies", self.copies as u64)?;
        at_least_one("n_steps", self.n_steps as u64)?;
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return Err(FieldError::new(
                "hidden",
                "must list positive layer widths, e.g. [64, 64]",
                &self.hidden,
            ));
        }
        positive("learning_rate", self.learning_rate)?;
        positive("max_grad_norm", self.max_grad_norm)?;
        for (name, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return Err(FieldError::new(name, "must be between 0 and 1", v));
            }
        }
        non_negative("ent_coef", self.ent_coef)?;
        non_negative("vf_coef", self.vf_coef)?;
        self.optimizer.validate().map_err(|e| e.within("optimizer"))
    }

    /// The network of this config for an env with `obs_len` and `actions`.
    pub fn network(
        &self,
        obs_len: usize,
        actions: usize,
        seed: u64,
    ) -> Result<FusedMlp, FieldError> {
        let mut net = FusedMlp::new(
            MlpShape { obs_len, hidden: self.hidden.clone(), actions },
            self.optimizer,
            seed,
        )?;
        net.set_first_layer(self.first_layer);
        Ok(net)
    }

    fn loss_weights(&self) -> LossWeights {
        LossWeights {
            ent_coef: self.ent_coef,
            vf_coef: self.vf_coef,
            max_grad_norm: self.max_grad_norm,
        }
    }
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

impl<M: ActorCritic> A2c<M> {
    /// A learner around `model`, sampling actions from `seed`. A learner
    /// begins a new phase: the model's optimiser state is forgotten (a
    /// pre-trained network must not bring pre-training's RMSprop averages).
    pub fn new(config: A2cConfig, mut model: M, seed: u64) -> Self {
        model.reset_optimizer();
        model.set_first_layer(config.first_layer);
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
        let values = self.model.values(&self.final_obs);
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
    /// `progress` is told the steps taken so far, and shown the network,
    /// after every update.
    pub fn train(
        &mut self,
        env: &mut VecEnv,
        teacher: &mut dyn Teacher,
        options: TrainOptions,
        progress: &mut dyn FnMut(u64, &M),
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
            let last_values = self.model.values(env.observations());
            self.last_values.copy_from_slice(last_values);
            let stats = self.learn(steps, options.budget, true);
            progress(steps, &self.model);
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
    pub fn train_from_people<P: Person>(
        &mut self,
        env: &mut VecEnv,
        people: &mut [P],
        feedback: FeedbackOptions,
        options: TrainOptions,
        progress: &mut dyn FnMut(u64),
    ) -> Result<TrainLog, TrainError> {
        self.check_env(env);
        let copies = self.config.copies;
        assert_eq!(people.len(), copies, "one person per copy");
        let (actions_n, obs_len, n) =
            (self.model.action_count(), self.model.obs_len(), self.config.n_steps);
        // Steps wait here until their credit is final: bound them.
        feedback.window.steps_in_reach(feedback.step_seconds)?;
        let mut ledgers: Vec<FeedbackLedger> = (0..copies)
            .map(|_| FeedbackLedger::new(feedback.window, feedback.step_seconds))
            .collect();
        let mut audience = Audience::new(people, feedback.step_seconds);
        let mut held: VecDeque<HeldStep> = VecDeque::new();
        let mut pool: Vec<HeldStep> = Vec::new();
        let mut base = 0u64;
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
            audience.before_step(env);
            env.step(&self.actions)?;
            steps += copies as u64;
            for (i, ledger) in ledgers.iter_mut().enumerate() {
                h.actions[i] = self.actions[i] as u8;
                h.dones[i] = env.terminated()[i] || env.truncated()[i];
                h.rewards[i] = 0.0;
                h.ready[i] = false;
                ledger.show_step();
            }
            audience.watch(env, &self.actions);
            for (i, bootstrap) in self.truncation_bootstraps(env) {
                h.rewards[i] = bootstrap;
            }
            held.push_back(h);
            log.signals = audience.signals();
            log.signal_curve.push((steps, log.signals));
            env.drain_episodes(|e| log.curve.push(steps, e.episode_return));
            // A signal is credited when its time comes, not when it is drawn:
            // by then every step of its window has been shown.
            audience.take_due(|i, signal| ledgers[i].signal(signal.time, f64::from(signal.value)));
            let now = audience.now();
            for (i, ledger) in ledgers.iter_mut().enumerate() {
                for (index, reward) in ledger.take_final(now) {
                    log.credit_received += reward;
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
    fn defaults_are_sb3s_and_valid() {
        let c = A2cConfig::default();
        c.validate().unwrap();
        assert_eq!((c.n_steps, c.copies, c.learning_rate, c.gamma), (5, 16, 7e-4, 0.99));
        let bad = A2cConfig { gamma: 1.5, ..A2cConfig::default() };
        assert_eq!(bad.validate().unwrap_err().field, "gamma");
    }
}
