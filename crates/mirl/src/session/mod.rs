//! A person teaching the robot live: the session behind `mirl teach` and
//! `mirl replay`, with no terminal in it (any front end drives it).
//!
//! Three parts, one per file:
//! - [`SessionLearner`] turns the records of a feedback log, in order, into
//!   learning: it replays each episode and step in its own copy of the
//!   world, credits each signal over the steps that were on screen in its
//!   window (real key-press and display times), and updates the `a2c` or
//!   `tamer` learner at points fixed by the records alone, or the `infer`
//!   learner's posterior over what the person likes. So the same log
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
//! - [`simulate`] plays a simulated person's session straight into a
//!   [`SessionLearner`] on a scripted clock: how the studies measure the
//!   learners a person would meet.

pub mod log;
mod learning;
pub mod rules;
mod live;
mod replay;
mod simulated;
mod counts;

pub use crate::robot::Policy;
pub use counts::SessionStats;
pub use learning::{SessionLearner, logged_config};
pub use live::{Finished, LiveSession, Notice, SessionOptions, Shown};
pub use replay::{SaveCheck, logged_model, replay};
pub use simulated::{SessionPoint, SimulatedClock, simulate};

use std::path::PathBuf;

use mirl_env::{EnvError, FruitWorld, Task};
use thiserror::Error;

use crate::base::field_error::FieldError;
use crate::config::ConfigError;
use crate::learn::learner::UnknownLearner;
use crate::robot::checkpoint::CheckpointError;
use crate::session::log::LogError;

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
    #[error("the session's config does not load: {0}")]
    Config(#[from] ConfigError),
    #[error("the session's settings cannot be used: {0}")]
    Settings(#[from] FieldError),
    #[error("the feedback log's header names an unknown learner: {0}")]
    UnknownLearner(#[from] UnknownLearner),
    #[error(
        "the model's network is {found} but the config asks for {expected}: start from a \
         checkpoint made with this config"
    )]
    ShapeMismatch { found: String, expected: String },
    #[error(
        "a2c.lr_schedule = \"linear\" has no end to decay to in a teaching session (it has no \
         fixed length): use \"constant\""
    )]
    LinearSchedule,
    #[error("cannot create the folder {path}: {reason}")]
    Folder { path: PathBuf, reason: std::io::Error },
    #[error(
        "{path} line {line} does not replay: {problem}; the log was changed by hand or written \
         by another mirl version"
    )]
    Inconsistent { path: PathBuf, line: usize, problem: String },
    #[error(
        "the infer learner needs a robot pre-trained for any preference (the config's \
         experiment.pretrain_tasks = {{ any-preference = .. }}, as configs/universal.toml): \
         pre-train one, or teach this robot with --learner a2c or tamer"
    )]
    InferNeedsAnyPreference,
    #[error(transparent)]
    NeedsNetwork(#[from] crate::robot::NeedsNetwork),
    #[error("the learner thread stopped: {0}")]
    LearnerGone(String),
    #[error(
        "a time of {0} s cannot be logged: a session's times are finite seconds, 0 to {max:e} \
         (the front end's clock went wrong)",
        max = MAX_SESSION_SECONDS
    )]
    BadTime(f64),
}

/// The largest time a session logs, seconds (about 31 years): beyond it a
/// front end's clock is broken, and the log would lose precision.
pub const MAX_SESSION_SECONDS: f64 = 1e9;

/// Tells the robot in `world` it wants `told` (its descriptor) from the
/// next episode on; the rewards stay the task's.
fn tell_world(world: &mut FruitWorld, told: &[f32]) -> Result<(), EnvError> {
    let weights = world.task().weights.clone();
    let k = weights.len();
    world.set_task(&Task::new("told", weights, told.to_vec(), k)?)
}
