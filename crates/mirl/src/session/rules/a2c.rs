//! `a2c`: the paper's method. The credited feedback is each step's reward;
//! A2C learns from `n_steps` steps as soon as their credit is final and
//! the next step's value is known.

use super::{IsFinal, Rule, RuleEntry, ShownSteps};
use crate::config::Config;
use crate::learn::a2c::{A2c, A2cConfig, LrSchedule};
use crate::learn::rollout::HeldStep;
use crate::nn::{ActorCritic, FusedMlp};
use crate::people::credit::Credit;
use crate::robot::RobotRef;
use crate::session::SessionError;

pub const ENTRY: RuleEntry = RuleEntry {
    name: "a2c",
    about: "A2C whose reward is the credited feedback (the paper's method)",
    build: |seed| {
        // Only a2c fine-tuning reads the schedule (a pre-trained robot's
        // config may say `linear`: the other learners do not care).
        if seed.config.a2c.lr_schedule == LrSchedule::Linear {
            return Err(SessionError::LinearSchedule);
        }
        let net = seed.robot.network_for("a2c")?;
        Ok(Box::new(A2cRule::new(seed.config, net, seed.learner_seed)))
    },
};

pub struct A2cRule(A2c<FusedMlp>);

impl A2cRule {
    pub fn new(config: &Config, net: FusedMlp, learner_seed: u64) -> Self {
        let a2c = A2cConfig { copies: 1, ..config.a2c.clone() };
        Self(A2c::new(a2c, net, learner_seed))
    }
}

impl Rule for A2cRule {
    fn value(&mut self, obs: &[f32]) -> f32 {
        self.0.model_mut().forward(obs).1[0]
    }

    fn stepped(&mut self, _index: u64, held: &mut HeldStep, obs: &[f32], truncated: bool) -> u64 {
        if truncated {
            // Truncation is not the task's end: bootstrap as A2C does.
            let gamma = self.0.config().gamma;
            held.rewards[0] = gamma * self.0.model_mut().forward(obs).1[0];
        }
        0
    }

    fn signal(&mut self, value: f32, credits: &[Credit], shown: &mut ShownSteps) -> u64 {
        let first = shown.front().map_or(0, |s| s.index);
        for c in credits {
            if let Some(s) = shown.get_mut((c.step - first) as usize) {
                s.credited += f64::from(value) * c.weight;
            }
        }
        0
    }

    fn release(&mut self, shown: &mut ShownSteps, is_final: IsFinal, steps: u64) -> u64 {
        for s in shown.iter_mut().filter(|s| !s.held.ready[0]) {
            if !is_final(s) {
                break;
            }
            s.held.rewards[0] += s.credited as f32;
            s.held.ready[0] = true;
        }
        let n = self.0.config().n_steps;
        let mut updates = 0;
        while shown.len() > n && shown.iter().take(n).all(|s| s.held.ready[0]) {
            self.0.learn_from_held(shown.iter().map(|s| &s.held), steps, u64::MAX);
            shown.drain(..n);
            updates += 1;
        }
        updates
    }

    fn robot(&self) -> RobotRef<'_> {
        RobotRef::Network(self.0.model())
    }
}
