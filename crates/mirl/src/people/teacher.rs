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
    /// The robot's cell after the step, when the episode goes on (a teacher
    /// that judges moves compares it with where the robot was).
    pub moved_to: Option<mirl_env::Cell>,
}

impl Transition {
    /// Copy `copy`'s last step in `env`, which took `action`.
    pub fn from_env(env: &mirl_env::VecEnv, copy: usize, action: usize) -> Self {
        let done = env.terminated()[copy] || env.truncated()[copy];
        Self {
            copy,
            action,
            picked: env.picked()[copy],
            env_reward: env.rewards()[copy],
            moved_to: if done { None } else { env.world(copy).map(|w| w.agent()) },
        }
    }
}

/// Gives evaluative feedback on steps.
pub trait Teacher: Send {
    /// A short name for results and logs.
    fn name(&self) -> &str;
    /// The feedback for one step, or `None` for silence.
    fn feedback(&mut self, step: &Transition) -> Option<f32>;
    /// Shown copy `copy`'s world just before its next step (a teacher that
    /// judges moves notes where the robot should go). Does nothing by default.
    fn before_step(&mut self, copy: usize, world: &mirl_env::FruitWorld) {
        let _ = (copy, world);
    }
    /// Whether [`Teacher::before_step`] does anything (so the learning loop
    /// can skip showing worlds to a teacher that does not look).
    fn watches_world(&self) -> bool {
        false
    }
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
        let step =
            |picked| Transition { copy: 0, action: 4, picked, env_reward: -5.0, moved_to: None };
        assert_eq!(t.feedback(&step(Some(0))), Some(0.6));
        assert_eq!(t.feedback(&step(Some(2))), Some(0.1));
        assert_eq!(t.feedback(&step(None)), Some(0.0));
        assert_eq!(TaskReward.feedback(&step(None)), Some(-5.0));
    }
}

/// A simulated person pressing approve (+1) or disapprove (-1).
///
/// On a pick of type k it approves with probability `w[k] / max(w)`
/// (clamped to [0, 1]) and disapproves otherwise, so its expected signal,
/// `2 w[k] / max(w) - 1`, keeps the order of the preferences: with 0.6 /
/// 0.3 / 0.1 a strawberry is always approved, an apple half the time, a
/// blueberry one time in six. A pick that finds no fruit gets no signal.
///
/// With [`BinaryTeacher::judging_moves`] it also judges moves: before each
/// step it picks the fruit the robot should go for (the nearest, by
/// Manhattan distance, of the most preferred type still on the grid; the
/// first such on ties) and approves a move that brings the robot closer to
/// it, disapproves one that leads away, and says nothing about a move that
/// was blocked or that ended the episode. Without it, moves get no signal.
/// The faults of a real person (silence, mistakes, delay) are added by
/// [`crate::people::person::SimulatedPerson`].
#[derive(Debug, Clone)]
pub struct BinaryTeacher {
    approve: Vec<f64>,
    /// The chance a disapproval it means is pressed (else it stays silent).
    voiced_disapproval: f64,
    /// Preference rank of each type (0 = most preferred).
    rank: Vec<usize>,
    judge_moves: bool,
    /// Per copy: where the robot was and the fruit it should go for.
    aims: Vec<Option<(mirl_env::Cell, mirl_env::Cell)>>,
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
        let mut order: Vec<usize> = (0..preferences.len()).collect();
        order.sort_by(|&a, &b| preferences[b].total_cmp(&preferences[a]));
        let mut rank = vec![0; preferences.len()];
        for (r, &k) in order.iter().enumerate() {
            rank[k] = r;
        }
        Self {
            approve,
            voiced_disapproval: 1.0,
            rank,
            judge_moves: false,
            aims: Vec::new(),
            rng: rand_pcg::Pcg64Mcg::seed_from_u64(seed),
        }
    }

    /// The same teacher approving a pick of type k with probability
    /// `approve[k]` instead (a person whose judgement is not the paper's
    /// rule: [`crate::people::person::GRADED`], [`crate::people::person::POSITIVE_BIAS`]).
    pub fn approving(mut self, approve: Vec<f64>) -> Self {
        self.approve = approve.into_iter().map(|p| p.clamp(0.0, 1.0)).collect();
        self
    }

    /// The same teacher pressing a disapproval it means only with
    /// probability `rate` (silent otherwise): a person who disapproves
    /// rarely.
    pub fn voicing_disapproval(mut self, rate: f64) -> Self {
        self.voiced_disapproval = rate.clamp(0.0, 1.0);
        self
    }

    /// The same teacher, also judging moves (see the type's documentation).
    pub fn judging_moves(mut self) -> Self {
        self.judge_moves = true;
        self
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
        if let Some(kind) = step.picked {
            let p = self.approve.get(kind).copied().unwrap_or(0.0);
            if self.rng.random_bool(p) {
                return Some(1.0);
            }
            // A draw only for a person who holds disapprovals back, so the
            // paper's judge draws as it always has.
            if self.voiced_disapproval < 1.0 && !self.rng.random_bool(self.voiced_disapproval) {
                return None;
            }
            return Some(-1.0);
        }
        if !self.judge_moves || step.action == mirl_env::Action::Pick.index() {
            return None;
        }
        let (from, fruit) = self.aims.get(step.copy).copied().flatten()?;
        let to = step.moved_to?;
        let distance = |c: mirl_env::Cell| c.0.abs_diff(fruit.0) + c.1.abs_diff(fruit.1);
        match distance(to).cmp(&distance(from)) {
            std::cmp::Ordering::Less => Some(1.0),
            std::cmp::Ordering::Greater => Some(-1.0),
            std::cmp::Ordering::Equal => None,
        }
    }

    fn watches_world(&self) -> bool {
        self.judge_moves
    }

    fn before_step(&mut self, copy: usize, world: &mirl_env::FruitWorld) {
        if !self.judge_moves {
            return;
        }
        if self.aims.len() <= copy {
            self.aims.resize(copy + 1, None);
        }
        let robot = world.agent();
        let distance = |c: mirl_env::Cell| c.0.abs_diff(robot.0) + c.1.abs_diff(robot.1);
        let rank = |k: usize| self.rank.get(k).copied().unwrap_or(usize::MAX);
        let best = world.fruits().min_by_key(|&(cell, kind)| (rank(kind), distance(cell)));
        self.aims[copy] = best.map(|(cell, _)| (robot, cell));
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
                let step = Transition {
                    copy: 0,
                    action: 4,
                    picked: Some(k),
                    env_reward: 0.0,
                    moved_to: None,
                };
                *mean += f64::from(t.feedback(&step).unwrap()) / f64::from(n);
            }
        }
        // Expected 1, 0, -2/3.
        assert!((means[0] - 1.0).abs() < 1e-12, "{means:?}");
        assert!(means[1].abs() < 0.03, "{means:?}");
        assert!((means[2] + 2.0 / 3.0).abs() < 0.03, "{means:?}");
        assert!(means[0] > means[1] && means[1] > means[2]);
        let silent =
            Transition { copy: 0, action: 0, picked: None, env_reward: 0.0, moved_to: None };
        assert_eq!(t.feedback(&silent), None, "moves are not judged");
    }

    #[test]
    fn moves_towards_the_preferred_fruit_are_approved() {
        use mirl_env::{Cell, Env, FruitWorld, Layout, Task, WorldConfig};
        let config =
            WorldConfig { width: 5, height: 1, fruits_per_type: 1, ..WorldConfig::default() };
        let task = Task::new("t", vec![0.6, 0.3, 0.1], vec![0.0; 3], 3).unwrap();
        let mut world = FruitWorld::new(&config, &task).unwrap();
        let mut obs = vec![0.0; world.observation_len()];
        // Apple to the left (closer), strawberry to the right: go right.
        let layout = Layout { agent: Cell(1, 0), fruits: vec![(Cell(4, 0), 0), (Cell(0, 0), 1)] };
        world.reset_to(&layout, &mut obs).unwrap();
        let mut judge = BinaryTeacher::new(&[0.6, 0.3, 0.1], 0).judging_moves();
        let mut plain = BinaryTeacher::new(&[0.6, 0.3, 0.1], 0);
        judge.before_step(0, &world);
        let right = Transition {
            copy: 0,
            action: 3,
            picked: None,
            env_reward: 0.0,
            moved_to: Some(Cell(2, 0)),
        };
        let left = Transition {
            copy: 0,
            action: 2,
            picked: None,
            env_reward: 0.0,
            moved_to: Some(Cell(0, 0)),
        };
        let blocked = Transition {
            copy: 0,
            action: 0,
            picked: None,
            env_reward: 0.0,
            moved_to: Some(Cell(1, 0)),
        };
        let ended =
            Transition { copy: 0, action: 3, picked: None, env_reward: 0.0, moved_to: None };
        assert_eq!(judge.feedback(&right), Some(1.0));
        assert_eq!(judge.feedback(&left), Some(-1.0));
        assert_eq!(judge.feedback(&blocked), None);
        assert_eq!(judge.feedback(&ended), None);
        assert_eq!(plain.feedback(&right), None, "without move judging, moves are silent");
        let empty_pick = Transition {
            copy: 0,
            action: 4,
            picked: None,
            env_reward: 0.0,
            moved_to: Some(Cell(1, 0)),
        };
        assert_eq!(judge.feedback(&empty_pick), None);
    }

    #[test]
    fn the_same_seed_gives_the_same_signals() {
        let step =
            Transition { copy: 0, action: 4, picked: Some(1), env_reward: 0.0, moved_to: None };
        let draw = |seed| {
            let mut t = BinaryTeacher::new(&[0.6, 0.3, 0.1], seed);
            (0..64).map(|_| t.feedback(&step).unwrap()).collect::<Vec<_>>()
        };
        assert_eq!(draw(5), draw(5));
        assert_ne!(draw(5), draw(6));
    }
}
