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

/// A simulated person pressing approve (+1) or disapprove (-1) on picks.
///
/// On a pick of type k it approves with probability `w[k] / max(w)`
/// (clamped to [0, 1]) and disapproves otherwise, so its expected signal,
/// `2 w[k] / max(w) - 1`, keeps the order of the preferences: with 0.6 /
/// 0.3 / 0.1 a strawberry is always approved, an apple half the time, a
/// blueberry one time in six. Moves are not judged (it stays silent); the
/// faults of a real person (silence, mistakes, delay) are added by
/// [`crate::person::SimulatedPerson`].
#[derive(Debug, Clone)]
pub struct BinaryTeacher {
    approve: Vec<f64>,
    rng: rand_pcg::Pcg64Mcg,
}

impl BinaryTeacher {
    /// A teacher with these preferences, drawing its signals from `seed`.
    pub fn new(preferences: &[f32], seed: u64) -> Self {
        use rand::SeedableRng;
        let max = preferences.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        let approve = preferences
            .iter()
            .map(|&w| if max > 0.0 { f64::from(w / max).clamp(0.0, 1.0) } else { 0.0 })
            .collect();
        Self { approve, rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed) }
    }

    /// The probability of approving a pick of each type.
    pub fn approval_probabilities(&self) -> &[f64] {
        &self.approve
    }
}

impl Teacher for BinaryTeacher {
    fn name(&self) -> &str {
        "binary"
    }
    fn feedback(&mut self, step: &Transition) -> Option<f32> {
        use rand::RngExt;
        let kind = step.picked?;
        let p = self.approve.get(kind).copied().unwrap_or(0.0);
        Some(if self.rng.random_bool(p) { 1.0 } else { -1.0 })
    }
}

#[cfg(test)]
mod binary_tests {
    use super::*;

    #[test]
    fn the_expected_signal_keeps_the_preference_order() {
        let mut t = BinaryTeacher::new(&[0.6, 0.3, 0.1], 3);
        let mut means = [0.0f64; 3];
        let n = 20_000;
        for (k, mean) in means.iter_mut().enumerate() {
            for _ in 0..n {
                let step = Transition { copy: 0, action: 4, picked: Some(k), env_reward: 0.0 };
                *mean += f64::from(t.feedback(&step).unwrap()) / f64::from(n);
            }
        }
        // Expected 1, 0, -2/3.
        assert!((means[0] - 1.0).abs() < 1e-12, "{means:?}");
        assert!(means[1].abs() < 0.03, "{means:?}");
        assert!((means[2] + 2.0 / 3.0).abs() < 0.03, "{means:?}");
        assert!(means[0] > means[1] && means[1] > means[2]);
        let silent = Transition { copy: 0, action: 0, picked: None, env_reward: 0.0 };
        assert_eq!(t.feedback(&silent), None, "moves are not judged");
    }

    #[test]
    fn the_same_seed_gives_the_same_signals() {
        let step = Transition { copy: 0, action: 4, picked: Some(1), env_reward: 0.0 };
        let draw = |seed| {
            let mut t = BinaryTeacher::new(&[0.6, 0.3, 0.1], seed);
            (0..64).map(|_| t.feedback(&step).unwrap()).collect::<Vec<_>>()
        };
        assert_eq!(draw(5), draw(5));
        assert_ne!(draw(5), draw(6));
    }
}
