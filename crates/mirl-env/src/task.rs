//! Tasks: what a pick is worth, and what the robot is told about it.
//!
//! A task is a reward weight per fruit type (`w`) and a descriptor (`d`)
//! that the observation carries. Multi-task pre-training uses one task per
//! fruit type with a one-hot descriptor; personalisation uses the user's
//! preferences as weights and an all-zero descriptor, because the robot is
//! not told what the user wants.

use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::config::WorldConfig;
use crate::error::EnvError;

/// A reward weight vector and the descriptor the agent sees.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// A short name for logs and results (e.g. `pick-strawberry`).
    pub name: String,
    /// `weights[k]` is the reward of picking a fruit of type k.
    pub weights: Vec<f32>,
    /// What the observation tells the agent about the task.
    pub descriptor: Vec<f32>,
}

impl Task {
    /// A task checked against a world with `types` fruit types: both vectors
    /// have one finite entry per type.
    pub fn new(
        name: impl Into<String>,
        weights: Vec<f32>,
        descriptor: Vec<f32>,
        types: usize,
    ) -> Result<Self, EnvError> {
        let task = Self { name: name.into(), weights, descriptor };
        task.check(types)?;
        Ok(task)
    }

    /// Checks the task against a world with `types` fruit types.
    pub fn check(&self, types: usize) -> Result<(), EnvError> {
        for (what, values) in [("weights", &self.weights), ("descriptor", &self.descriptor)] {
            if values.len() != types {
                return Err(EnvError::TaskLength {
                    what: format!("task {:?} {what}", self.name),
                    expected: types,
                    got: values.len(),
                });
            }
            if let Some((index, &value)) = values.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(EnvError::NonFiniteNumber {
                    field: format!("task {:?} {what}[{index}]", self.name),
                    value,
                });
            }
        }
        Ok(())
    }

    /// Pre-training task `target`: `+target_pick_reward` for the target type,
    /// `wrong_pick_reward` for every other type, descriptor `one_hot(target)`.
    pub fn pretraining(config: &WorldConfig, target: usize) -> Result<Self, EnvError> {
        let k = config.fruit_type_count();
        if target >= k {
            return Err(EnvError::UnknownFruitType { index: target, kind: target, types: k });
        }
        let weights = (0..k)
            .map(|j| if j == target { config.target_pick_reward } else { config.wrong_pick_reward })
            .collect();
        let descriptor = (0..k).map(|j| if j == target { 1.0 } else { 0.0 }).collect();
        Self::new(format!("pick-{}", config.fruit_types[target]), weights, descriptor, k)
    }

    /// The personalisation task: the user's preferences as weights (the
    /// paper's equation 1), descriptor all zero.
    pub fn personalisation(config: &WorldConfig, preferences: &[f32]) -> Result<Self, EnvError> {
        let k = config.fruit_type_count();
        if preferences.len() != k {
            return Err(EnvError::TaskLength {
                what: "tasks.preferences".into(),
                expected: k,
                got: preferences.len(),
            });
        }
        Self::new("personalisation", preferences.to_vec(), vec![0.0; k], k)
    }

    /// The reward of picking a fruit of type `kind`.
    pub fn weight(&self, kind: usize) -> f32 {
        self.weights[kind]
    }
}

/// The tasks of the spec, from configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TasksConfig {
    /// The user's preference (reward) for a pick of each fruit type, in the
    /// order of `world.fruit_types`. Paper: 0.6, 0.3, 0.1.
    pub preferences: Vec<f32>,
}

impl Default for TasksConfig {
    fn default() -> Self {
        Self { preferences: vec![0.6, 0.3, 0.1] }
    }
}

impl TasksConfig {
    /// The personalisation task for this world.
    pub fn personalisation(&self, world: &WorldConfig) -> Result<Task, EnvError> {
        Task::personalisation(world, &self.preferences)
    }

    /// Checks the preferences against the world.
    pub fn validate(&self, world: &WorldConfig) -> Result<(), EnvError> {
        self.personalisation(world).map(drop)
    }
}

/// Weights drawn afresh for every episode: each type's uniformly in
/// `[low, high]`, and the descriptor is the weights themselves (the robot
/// is told what this episode's person wants). Pre-training on it gives a
/// robot for any preference (a universal value function, Schaul et al. 2015).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WeightRange {
    /// The smallest weight drawn.
    pub low: f32,
    /// The largest.
    pub high: f32,
}

impl Default for WeightRange {
    fn default() -> Self {
        Self { low: -1.0, high: 1.0 }
    }
}

impl WeightRange {
    /// Checks the bounds: finite, `low <= high`.
    pub fn check(&self) -> Result<(), EnvError> {
        if self.low.is_finite() && self.high.is_finite() && self.low <= self.high {
            Ok(())
        } else {
            Err(EnvError::BadWeightRange { low: self.low, high: self.high })
        }
    }

    /// A weight drawn uniformly from the range by `rng` (one `f32` draw).
    pub fn draw(&self, rng: &mut impl rand::Rng) -> f32 {
        self.low + (self.high - self.low) * rng.random::<f32>()
    }
}

/// The tasks of a vectorised env's episodes: each episode draws one of a
/// list uniformly at random, or (see [`WeightRange`]) draws its weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskSet {
    tasks: Vec<Task>,
    drawn: Option<WeightRange>,
}

impl TaskSet {
    /// A set of tasks, each checked against a world with `types` fruit types.
    pub fn new(tasks: Vec<Task>, types: usize) -> Result<Self, EnvError> {
        if tasks.is_empty() {
            return Err(EnvError::EmptyTaskSet);
        }
        for task in &tasks {
            task.check(types)?;
        }
        Ok(Self { tasks, drawn: None })
    }

    /// Every episode's weights drawn from `range`, its descriptor equal to
    /// them. Its one listed task, `any-preference`, stands for them all in
    /// per-task statistics.
    pub fn any_preference(range: WeightRange, types: usize) -> Result<Self, EnvError> {
        range.check()?;
        let template = Task::new("any-preference", vec![0.0; types], vec![0.0; types], types)?;
        Ok(Self { tasks: vec![template], drawn: Some(range) })
    }

    /// The range each episode draws its weights from, if it does.
    pub fn drawn_weights(&self) -> Option<WeightRange> {
        self.drawn
    }

    /// Checks every task against a world with `types` fruit types.
    pub fn check(&self, types: usize) -> Result<(), EnvError> {
        if self.tasks.is_empty() {
            return Err(EnvError::EmptyTaskSet);
        }
        self.tasks.iter().try_for_each(|t| t.check(types))?;
        self.drawn.map_or(Ok(()), |r| r.check())
    }

    /// The K pre-training tasks, one per fruit type.
    pub fn pretraining(config: &WorldConfig) -> Result<Self, EnvError> {
        let tasks = (0..config.fruit_type_count())
            .map(|i| Task::pretraining(config, i))
            .collect::<Result<Vec<_>, _>>()?;
        Self::new(tasks, config.fruit_type_count())
    }

    /// A set holding one task (every episode uses it).
    pub fn single(task: Task, types: usize) -> Result<Self, EnvError> {
        Self::new(vec![task], types)
    }

    /// The tasks, in order.
    pub fn tasks(&self) -> &[Task] {
        &self.tasks
    }

    /// How many tasks there are.
    pub fn len(&self) -> usize {
        self.tasks.len()
    }

    /// Always false: a task set is never empty.
    pub fn is_empty(&self) -> bool {
        self.tasks.is_empty()
    }

    /// Task `index`.
    pub fn get(&self, index: usize) -> Option<&Task> {
        self.tasks.get(index)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pretraining_tasks_follow_the_spec() {
        let config = WorldConfig::default();
        let set = TaskSet::pretraining(&config).unwrap();
        assert_eq!(set.len(), 3);
        let apple = &set.tasks()[1];
        assert_eq!(apple.name, "pick-apple");
        assert_eq!(apple.weights, vec![-0.1, 1.0, -0.1]);
        assert_eq!(apple.descriptor, vec![0.0, 1.0, 0.0]);
    }

    #[test]
    fn k_comes_from_the_config() {
        let config = WorldConfig {
            fruit_types: ["a", "b", "c", "d", "e"].map(String::from).to_vec(),
            fruits_per_type: 2,
            ..WorldConfig::default()
        };
        assert_eq!(TaskSet::pretraining(&config).unwrap().len(), 5);
        let err = TasksConfig::default().validate(&config).unwrap_err().to_string();
        assert!(err.contains("tasks.preferences has 3 entries but the world has 5"), "{err}");
    }

    #[test]
    fn personalisation_hides_the_preferences() {
        let config = WorldConfig::default();
        let task = TasksConfig::default().personalisation(&config).unwrap();
        assert_eq!(task.weights, vec![0.6, 0.3, 0.1]);
        assert_eq!(task.descriptor, vec![0.0; 3]);
    }

    #[test]
    fn a_drawn_range_is_checked() {
        let set = TaskSet::any_preference(WeightRange::default(), 3).unwrap();
        assert_eq!(set.len(), 1);
        assert_eq!(set.drawn_weights(), Some(WeightRange { low: -1.0, high: 1.0 }));
        for (low, high) in [(1.0, -1.0), (f32::NAN, 1.0), (0.0, f32::INFINITY)] {
            let err = TaskSet::any_preference(WeightRange { low, high }, 3).unwrap_err();
            assert!(matches!(err, EnvError::BadWeightRange { .. }), "{err}");
        }
    }

    #[test]
    fn bad_tasks_are_refused() {
        let err = Task::new("t", vec![1.0, f32::INFINITY], vec![0.0, 0.0], 2).unwrap_err();
        assert!(err.to_string().contains("weights[1]"), "{err}");
        let err = Task::new("t", vec![1.0], vec![0.0, 0.0], 2).unwrap_err();
        assert!(err.to_string().contains("weights has 1 entries"), "{err}");
        assert_eq!(TaskSet::new(vec![], 3), Err(EnvError::EmptyTaskSet));
    }
}
