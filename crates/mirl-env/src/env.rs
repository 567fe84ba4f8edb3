//! The seam between a world and whoever acts in it.
//!
//! Modelled on Gymnasium's contract (`reset(seed) -> obs`, `step(action) ->
//! (reward, terminated, truncated, info)`), reshaped the way fast envs are:
//! the caller owns the observation buffer and the env writes into it, so a
//! step allocates nothing. `terminated` (the episode's own end: no fruit
//! left, basket full) and `truncated` (the time limit) are kept apart,
//! because a learner bootstraps the value on truncation and not on
//! termination.

use serde::{Deserialize, Serialize};

use crate::config::Cell;
use crate::error::EnvError;

/// The five discrete actions of the Fruit-Picking world.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Action {
    /// y - 1.
    Up = 0,
    /// y + 1.
    Down = 1,
    /// x - 1.
    Left = 2,
    /// x + 1.
    Right = 3,
    /// Pick the fruit on the robot's cell, if there is one.
    Pick = 4,
}

impl Action {
    /// The number of actions.
    pub const COUNT: usize = 5;
    /// All actions in index order.
    pub const ALL: [Action; 5] =
        [Action::Up, Action::Down, Action::Left, Action::Right, Action::Pick];

    /// The action with this index, or an error naming the valid range.
    pub fn from_index(action: usize) -> Result<Self, EnvError> {
        Self::ALL
            .get(action)
            .copied()
            .ok_or(EnvError::ActionOutOfRange { action, count: Self::COUNT })
    }

    /// The action's index.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The (dx, dy) of a move; (0, 0) for pick.
    pub fn delta(self) -> (i64, i64) {
        match self {
            Action::Up => (0, -1),
            Action::Down => (0, 1),
            Action::Left => (-1, 0),
            Action::Right => (1, 0),
            Action::Pick => (0, 0),
        }
    }
}

/// What one step did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    /// The task's reward for this step (pick weight plus step reward).
    pub reward: f32,
    /// The episode ended by itself: no fruit left, or the basket is full.
    pub terminated: bool,
    /// The episode hit `max_steps` without terminating.
    pub truncated: bool,
    /// The info of the step: the type of the fruit picked, if any.
    pub picked: Option<usize>,
}

impl Step {
    /// Whether the episode is over, either way.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// An explicit start state: the robot's cell and every fruit as
/// `(cell, type index)`. Used by tests and to replay a recorded episode.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Layout {
    /// The robot's cell.
    pub agent: Cell,
    /// The fruits, as `(cell, type index)`.
    pub fruits: Vec<(Cell, usize)>,
}

/// An environment: a world that writes its observation into a buffer the
/// caller owns.
///
/// `step` updates the buffer in place, so between calls it must hold what
/// this env last wrote (by `reset` or `step`); the vectorised env keeps that
/// promise by owning its buffer.
pub trait Env {
    /// The length of the observation buffer.
    fn observation_len(&self) -> usize;

    /// The number of discrete actions.
    fn action_count(&self) -> usize;

    /// Starts a new episode and writes its first observation. With a seed
    /// the env's generator is reseeded first, so the same seed always gives
    /// the same episode; without one the generator's stream continues.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvError>;

    /// Takes one action and updates the observation.
    fn step(&mut self, action: usize, obs: &mut [f32]) -> Result<Step, EnvError>;
}
