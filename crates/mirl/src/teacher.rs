//! Teachers: whoever tells the learner how good a step was.
//!
//! The learning loop asks a [`Teacher`] for the reward of every step it
//! takes, so a simulated person and a real one (behind a keyboard or a web
//! page) look the same to it. `None` means the teacher stayed silent.

/// What a teacher sees of one step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// Which environment copy took the step.
    pub copy: usize,
    /// The action taken.
    pub action: usize,
    /// The type of the fruit picked, if any.
    pub picked: Option<usize>,
    /// The reward of the env's own task for this step.
    pub env_reward: f32,
}

/// Gives evaluative feedback on steps.
pub trait Teacher: Send {
    /// A short name for results and logs.
    fn name(&self) -> &str;
    /// The feedback for one step, or `None` for silence.
    fn feedback(&mut self, step: &Transition) -> Option<f32>;
}

/// The env's own task reward: what pre-training learns from.
#[derive(Debug, Clone, Default)]
pub struct TaskReward;

impl Teacher for TaskReward {
    fn name(&self) -> &str {
        "task-reward"
    }
    fn feedback(&mut self, step: &Transition) -> Option<f32> {
        Some(step.env_reward)
    }
}

/// The paper's simulated user (its equation 1): `w[k]` on a pick of type k,
/// 0 on every other step.
#[derive(Debug, Clone, PartialEq)]
pub struct RewardTeacher {
    preferences: Vec<f32>,
}

impl RewardTeacher {
    /// A teacher with these preferences, one per fruit type.
    pub fn new(preferences: Vec<f32>) -> Self {
        Self { preferences }
    }
}

impl Teacher for RewardTeacher {
    fn name(&self) -> &str {
        "reward"
    }
    fn feedback(&mut self, step: &Transition) -> Option<f32> {
        Some(step.picked.and_then(|k| self.preferences.get(k).copied()).unwrap_or(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn equation_one() {
        let mut t = RewardTeacher::new(vec![0.6, 0.3, 0.1]);
        let step = |picked| Transition { copy: 0, action: 4, picked, env_reward: -5.0 };
        assert_eq!(t.feedback(&step(Some(0))), Some(0.6));
        assert_eq!(t.feedback(&step(Some(2))), Some(0.1));
        assert_eq!(t.feedback(&step(None)), Some(0.0));
        assert_eq!(TaskReward.feedback(&step(None)), Some(-5.0));
    }
}
