//! Deep TAMER (Warnell et al. 2018): learn to predict the person's signal.
//!
//! A network H(s, a) (the actor outputs of a [`FusedMlp`], so it can start
//! from the pre-trained network's hidden layers with a fresh head) predicts
//! the signal a person would give for action a in state s. Each signal,
//! once its time has come, is credited over the window to the steps it may
//! have been about; those (s, a, signal, credit) go into a replay buffer and
//! H takes one weighted-regression step on them at once, and one on a
//! minibatch drawn from the buffer every `replay_every` steps. The robot
//! acts by a softmax over H (greedy as the temperature goes to 0): TAMER is
//! myopic, it does what the person approves of now.

use std::collections::VecDeque;

use mirl_env::VecEnv;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, positive};
use crate::learn::train_log::{RowLogger, TrainError, TrainLog, TrainOptions};
use crate::nn::{ActorCritic, FusedMlp, UpdateStats};
use crate::people::person::Person;
use crate::people::watching::{Audience, FeedbackOptions};
use crate::robot::policy::act;

/// Deep TAMER's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TamerConfig {
    /// Learning rate of H's regression steps.
    pub learning_rate: f32,
    /// Gradient-norm clip of each step.
    pub max_grad_norm: f32,
    /// Credited samples kept for replay.
    pub replay_capacity: usize,
    /// Samples per replay minibatch.
    pub batch_size: usize,
    /// A replay minibatch every this many environment steps (per copy).
    pub replay_every: usize,
    /// Softmax temperature of the policy over H; 0 acts greedily.
    pub temperature: f32,
}

impl Default for TamerConfig {
    fn default() -> Self {
        Self {
            learning_rate: 1e-3,
            max_grad_norm: 1.0,
            replay_capacity: 10_000,
            batch_size: 32,
            replay_every: 10,
            temperature: 0.5,
        }
    }
}

impl TamerConfig {
    /// Checks every field; the error names it within the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        positive("learning_rate", self.learning_rate)?;
        positive("max_grad_norm", self.max_grad_norm)?;
        at_least_one("replay_capacity", self.replay_capacity as u64)?;
        at_least_one("batch_size", self.batch_size as u64)?;
        at_least_one("replay_every", self.replay_every as u64)?;
        if self.replay_capacity > MAX_REPLAY_CAPACITY {
            return Err(FieldError::new(
                "replay_capacity",
                format!("must be at most {MAX_REPLAY_CAPACITY} samples"),
                self.replay_capacity,
            ));
        }
        if self.batch_size > self.replay_capacity {
            return Err(FieldError::new(
                "batch_size",
                format!("must be at most replay_capacity ({})", self.replay_capacity),
                self.batch_size,
            ));
        }
        if !(self.temperature == 0.0
            || (self.temperature >= MIN_TEMPERATURE && self.temperature.is_finite()))
        {
            return Err(FieldError::new(
                "temperature",
                format!("must be 0 (greedy) or a finite number >= {MIN_TEMPERATURE}"),
                self.temperature,
            ));
        }
        Ok(())
    }
}

/// The largest replay buffer (samples) a config may ask for.
pub const MAX_REPLAY_CAPACITY: usize = 10_000_000;

/// The smallest non-zero temperature: below it the policy is greedy in all
/// but name, so ask for 0.
pub const MIN_TEMPERATURE: f32 = 1e-6;

/// Credited samples: observation, action, the signal, its credit.
#[derive(Debug, Clone, Default)]
struct Replay {
    obs_len: usize,
    capacity: usize,
    observations: Vec<f32>,
    actions: Vec<u8>,
    targets: Vec<f32>,
    weights: Vec<f32>,
    next: usize,
}

impl Replay {
    fn len(&self) -> usize {
        self.actions.len()
    }

    fn push(&mut self, obs: &[f32], action: u8, target: f32, weight: f32) {
        if self.len() < self.capacity {
            self.observations.extend_from_slice(obs);
            self.actions.push(action);
            self.targets.push(target);
            self.weights.push(weight);
        } else {
            let i = self.next;
            self.observations[i * self.obs_len..(i + 1) * self.obs_len].copy_from_slice(obs);
            self.actions[i] = action;
            self.targets[i] = target;
            self.weights[i] = weight;
        }
        self.next = (self.next + 1) % self.capacity;
    }
}

/// A batch being assembled for one regression step.
#[derive(Debug, Clone, Default)]
struct Batch {
    observations: Vec<f32>,
    actions: Vec<u8>,
    targets: Vec<f32>,
    weights: Vec<f32>,
}

impl Batch {
    fn clear(&mut self) {
        self.observations.clear();
        self.actions.clear();
        self.targets.clear();
        self.weights.clear();
    }
}

/// The Deep TAMER learner.
pub struct DeepTamer {
    config: TamerConfig,
    net: FusedMlp,
    rng: Pcg64Mcg,
    replay: Replay,
    batch: Batch,
}

impl DeepTamer {
    /// A learner around `net`, whose actor outputs become H(s, a).
    /// The optimiser state of `net` is forgotten: a new phase begins.
    /// `seed` draws the robot's actions and the replay minibatches.
    pub fn new(config: TamerConfig, mut net: FusedMlp, seed: u64) -> Result<Self, FieldError> {
        config.validate().map_err(|e| e.within("tamer"))?;
        net.reset_optimizer();
        let replay = Replay {
            obs_len: net.obs_len(),
            capacity: config.replay_capacity,
            ..Replay::default()
        };
        Ok(Self {
            config,
            net,
            rng: Pcg64Mcg::seed_from_u64(seed),
            replay,
            batch: Batch::default(),
        })
    }

    /// The settings.
    pub fn config(&self) -> &TamerConfig {
        &self.config
    }

    /// Starts collecting the credited samples of the signals that are due.
    pub(crate) fn begin_credit(&mut self) {
        self.batch.clear();
    }

    /// One credited sample: the step's observation and action, the signal, its credit.
    pub(crate) fn credit(&mut self, obs: &[f32], action: u8, target: f32, weight: f32) {
        self.batch.observations.extend_from_slice(obs);
        self.batch.actions.push(action);
        self.batch.targets.push(target);
        self.batch.weights.push(weight);
        self.replay.push(obs, action, target, weight);
    }

    /// One regression step on the samples credited since
    /// [`DeepTamer::begin_credit`]; the loss, or `None` if there were none.
    pub(crate) fn learn_credited(&mut self) -> Option<f32> {
        (!self.batch.actions.is_empty()).then(|| regress(&mut self.net, &self.config, &self.batch))
    }

    /// One regression step on a minibatch drawn from the replay buffer;
    /// `None` while it is empty.
    pub(crate) fn learn_replay(&mut self) -> Option<f32> {
        let (replay, obs_len) = (&self.replay, self.replay.obs_len);
        if replay.len() == 0 {
            return None;
        }
        self.batch.clear();
        for _ in 0..self.config.batch_size.min(replay.len()) {
            let k = self.rng.random_range(0..replay.len());
            self.batch
                .observations
                .extend_from_slice(&replay.observations[k * obs_len..(k + 1) * obs_len]);
            self.batch.actions.push(replay.actions[k]);
            self.batch.targets.push(replay.targets[k]);
            self.batch.weights.push(replay.weights[k]);
        }
        Some(regress(&mut self.net, &self.config, &self.batch))
    }

    /// One regression step on one credited sample (a test's way in).
    #[doc(hidden)]
    pub fn credit_one(&mut self, obs: &[f32], action: u8, target: f32, weight: f32) -> Option<f32> {
        self.begin_credit();
        self.credit(obs, action, target, weight);
        self.learn_credited()
    }

    /// H's network.
    pub fn network(&self) -> &FusedMlp {
        &self.net
    }

    /// Gives the network back.
    pub fn into_network(self) -> FusedMlp {
        self.net
    }

    /// Learns from one simulated person per copy for `options.budget` env steps.
    pub fn train<P: Person>(
        &mut self,
        env: &mut VecEnv,
        people: &mut [P],
        feedback: FeedbackOptions,
        options: TrainOptions,
        progress: &mut dyn FnMut(u64),
    ) -> Result<TrainLog, TrainError> {
        let copies = env.copies();
        assert_eq!(people.len(), copies, "one person per copy");
        let (obs_len, actions_n) = (self.net.obs_len(), self.net.action_count());
        // Steps a signal can still reach: the window's length plus one display.
        let keep = feedback.window.steps_in_reach(feedback.step_seconds)?;
        let mut history: Vec<VecDeque<(Vec<f32>, u8)>> =
            vec![VecDeque::with_capacity(keep + 1); copies];
        let mut audience = Audience::new(people, feedback.step_seconds);
        let mut actions = vec![0usize; copies];
        let mut scratch: Vec<f32> = Vec::with_capacity(actions_n);
        let mut log = TrainLog::default();
        let mut steps = 0u64;
        let mut rows = RowLogger::new(options);
        env.drain_episodes(|_| {});
        while steps < options.budget {
            let (h, _) = self.net.forward(env.observations());
            for (i, action) in actions.iter_mut().enumerate() {
                let row = &h[i * actions_n..(i + 1) * actions_n];
                *action = act(row, self.config.temperature, &mut self.rng, &mut scratch);
            }
            for (i, past) in history.iter_mut().enumerate() {
                // Reuse the oldest entry's memory once the history is full.
                let mut obs = if past.len() == keep { past.pop_front().map(|e| e.0) } else { None }
                    .unwrap_or_default();
                obs.clear();
                obs.extend_from_slice(&env.observations()[i * obs_len..(i + 1) * obs_len]);
                past.push_back((obs, actions[i] as u8));
            }
            audience.before_step(env);
            env.step(&actions)?;
            steps += copies as u64;
            audience.watch(env, &actions);
            let shown = audience.shown();
            log.signals = audience.signals();
            log.signal_curve.push((steps, log.signals));
            env.drain_episodes(|e| log.curve.push(steps, e.episode_return));
            // Signals whose time has come: credit them and learn at once.
            self.begin_credit();
            let mut due = Vec::new();
            audience.take_due(|i, signal| due.push((i, signal)));
            for (i, signal) in due {
                let first_kept = shown - history[i].len() as u64;
                for c in feedback.window.credit_uniform(signal.time, feedback.step_seconds, shown) {
                    if let Some((obs, action)) =
                        c.step.checked_sub(first_kept).and_then(|k| history[i].get(k as usize))
                    {
                        log.credit_received += f64::from(signal.value) * c.weight;
                        self.credit(obs, *action, signal.value, c.weight as f32);
                    }
                }
            }
            if let Some(loss) = self.learn_credited() {
                rows.add(&UpdateStats { policy_loss: loss, ..UpdateStats::default() });
            }
            if shown.is_multiple_of(self.config.replay_every as u64)
                && let Some(loss) = self.learn_replay()
            {
                rows.add(&UpdateStats { policy_loss: loss, ..UpdateStats::default() });
            }
            if rows.log_if_due(steps, &mut log, false) {
                progress(steps);
                if log.rows.last().is_some_and(|r| !r.policy_loss.is_finite()) {
                    log.diverged = Some(format!("non-finite regression loss at env step {steps}"));
                    break;
                }
            }
        }
        log.env_steps = steps;
        Ok(log)
    }
}

fn regress(net: &mut FusedMlp, config: &TamerConfig, batch: &Batch) -> f32 {
    net.regression_step(
        &batch.observations,
        &batch.actions,
        &batch.targets,
        &batch.weights,
        config.learning_rate,
        config.max_grad_norm,
    )
}
