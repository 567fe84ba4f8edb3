//! Simulated people watching a vectorised robot: the loop that A2C and
//! Deep TAMER share when they learn from people instead of a reward.
//!
//! Before each step every person is shown its copy's world; after it, each
//! watches its copy's step and may answer with a timed [`Signal`]. A
//! simulated person's answer is drawn when the step is shown, but it is
//! *given* later (its delay), so the [`Audience`] holds every signal until
//! the session's clock reaches its time, exactly as a live session receives
//! a key press. A learner that takes signals only from
//! [`Audience::take_due`] therefore credits each one over every step that
//! was on screen in its window, and never sees a signal early.

use mirl_env::VecEnv;

use crate::people::credit::CreditWindow;
use crate::people::person::{Person, Signal};
use crate::people::teacher::Transition;

/// How feedback from simulated people is timed and credited.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeedbackOptions {
    /// The credit window.
    pub window: CreditWindow,
    /// How long each step is shown (s).
    pub step_seconds: f64,
}

/// One simulated person per environment copy, and the signals they have
/// drawn that are not yet due.
pub struct Audience<'p, P: Person> {
    people: &'p mut [P],
    step_seconds: f64,
    shown: u64,
    pending: Vec<(usize, Signal)>,
    signals: u64,
}

impl<'p, P: Person> Audience<'p, P> {
    /// `people[i]` watches copy i; each step is on screen for `step_seconds`.
    pub fn new(people: &'p mut [P], step_seconds: f64) -> Self {
        Self { people, step_seconds, shown: 0, pending: Vec::new(), signals: 0 }
    }

    /// Shows every person its copy's world, just before the next step.
    pub fn before_step(&mut self, env: &VecEnv) {
        crate::people::person::show_worlds(self.people, env);
    }

    /// Every person watches the step its copy just took with `actions[i]`
    /// (the step shown as number [`Audience::shown`] before this call).
    pub fn watch(&mut self, env: &VecEnv, actions: &[usize]) {
        for (i, person) in self.people.iter_mut().enumerate() {
            let step = Transition::from_env(env, i, actions[i]);
            if let Some(signal) = person.watch(self.shown, &step) {
                self.pending.push((i, signal));
                self.signals += 1;
            }
        }
        self.shown += 1;
    }

    /// Steps shown to each person so far.
    pub fn shown(&self) -> u64 {
        self.shown
    }

    /// The clock: the end of the last step's display (s).
    pub fn now(&self) -> f64 {
        self.shown as f64 * self.step_seconds
    }

    /// Signals drawn so far (the people's effort), due or not.
    pub fn signals(&self) -> u64 {
        self.signals
    }

    /// Hands over `(copy, signal)` for every signal whose time has come by
    /// [`Audience::now`], in the order they were drawn; keeps the rest.
    pub fn take_due(&mut self, mut receive: impl FnMut(usize, Signal)) {
        let now = self.now();
        self.pending.retain(|&(copy, signal)| {
            if signal.time > now {
                return true;
            }
            receive(copy, signal);
            false
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::people::person::SimulatedPerson;
    use crate::people::person::{Delay, HumanFaults};
    use crate::people::teacher::Teacher;
    use mirl_env::{TaskSet, WorldConfig};

    /// Approves every step.
    struct Always;
    impl Teacher for Always {
        fn name(&self) -> &str {
            "always"
        }
        fn feedback(&mut self, _: &Transition) -> Option<f32> {
            Some(1.0)
        }
    }

    #[test]
    fn a_signal_is_handed_over_only_once_its_time_has_come() {
        let world = WorldConfig::default();
        let tasks = TaskSet::pretraining(&world).unwrap();
        let mut env = VecEnv::new(&world, tasks, 1, 3).unwrap();
        let faults = HumanFaults {
            feedback_probability: 1.0,
            flip_probability: 0.0,
            delay: Delay::Fixed { seconds: 0.6 },
            step_seconds: 0.25,
            tires_minutes: None,
        };
        let mut people = vec![SimulatedPerson::new(Always, faults, 1).unwrap()];
        let mut audience = Audience::new(&mut people, 0.25);
        let mut due = Vec::new();
        for step in 0..6u64 {
            env.step(&[0]).unwrap();
            audience.watch(&env, &[0]);
            audience.take_due(|_, s| due.push((step, s.about_step, s.time)));
        }
        // Step i is shown from 0.25 i; its signal comes at 0.25 i + 0.6.
        // After step j the clock is 0.25 (j + 1): signal i is due at j = i + 2.
        assert_eq!(
            due.iter().map(|d| (d.0, d.1)).collect::<Vec<_>>(),
            [(2, 0), (3, 1), (4, 2), (5, 3)]
        );
        assert!(
            due.iter().all(|&(j, i, t)| t == 0.25 * i as f64 + 0.6 && t <= 0.25 * (j + 1) as f64)
        );
        assert_eq!(audience.signals(), 6, "all six drawn, two not yet due");
    }
}
