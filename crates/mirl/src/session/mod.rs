//! A person teaching the robot live: the session behind `mirl teach` and
//! `mirl replay`, with no terminal in it (any front end drives it).
//!
//! Three parts, one per file:
//! - [`SessionLearner`] turns the records of a feedback log, in order, into
//!   learning: it replays each episode and step in its own copy of the
//!   world, credits each signal over the steps that were on screen in its
//!   window (real key-press and display times), and updates the `a2c` or
//!   `tamer` learner at points fixed by the records alone. So the same log
//!   always gives the same network, bit for bit, whether it is fed live or
//!   read back later ([`replay`]).
//! - [`LiveSession`] is what a front end holds: it steps the robot when
//!   told (the pace is the front end's), writes every record to the log
//!   (signals synced before it returns) and hands each one to a
//!   [`SessionLearner`] on a background thread, so learning never holds up
//!   a frame or a key press. The robot acts by the latest [`Policy`] the
//!   learner sent back.
//! - [`replay`] re-runs the learning of a log and checks every checkpoint
//!   the session saved against its own.

mod learner;
mod live;

pub use learner::{SaveCheck, SessionLearner, SessionStats, logged_model, replay};
pub use live::{Finished, LiveSession, Notice, SessionOptions, Shown};

use std::path::PathBuf;

use mirl_env::EnvError;
use rand::Rng;
use thiserror::Error;

use crate::a2c::{greedy_action, sample_action, uniform_f32};
use crate::checkpoint::CheckpointError;
use crate::feedback_log::LogError;
use crate::nn::{ActorCritic, FusedMlp};

/// What went wrong in a session or a replay.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum SessionError {
    #[error(transparent)]
    Log(#[from] LogError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("the feedback log's config does not load: {0}")]
    Config(String),
    #[error(
        "{path} line {line} does not replay: {problem}; the log was changed by hand or written \
         by another mirl version"
    )]
    Inconsistent { path: PathBuf, line: usize, problem: String },
    #[error("the session cannot start: {0}")]
    Setup(String),
    #[error("the learner thread stopped: {0}")]
    LearnerGone(String),
}

/// How the robot acts: a softmax over the network's action outputs (the
/// actor's logits for `a2c`, H(s, a) / temperature for `tamer`).
#[derive(Debug, Clone)]
pub struct Policy {
    net: FusedMlp,
    temperature: f32,
    version: u64,
}

impl Policy {
    /// A policy of `net` at `temperature` (1 samples the actor as A2C
    /// does; 0 takes the best action).
    pub fn new(net: FusedMlp, temperature: f32, version: u64) -> Self {
        Self { net, temperature, version }
    }

    /// How many updates the network had when this policy was taken.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Samples an action for one observation.
    pub fn act(&mut self, obs: &[f32], rng: &mut impl Rng) -> usize {
        let temperature = self.temperature;
        let (outputs, _) = self.net.forward(obs);
        if temperature == 0.0 {
            return greedy_action(outputs);
        }
        let u = uniform_f32(rng);
        if temperature == 1.0 {
            sample_action(outputs, u)
        } else {
            let scaled: Vec<f32> = outputs.iter().map(|v| v / temperature).collect();
            sample_action(&scaled, u)
        }
    }
}
