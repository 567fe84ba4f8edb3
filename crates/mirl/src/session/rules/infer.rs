//! `infer`: the robot stays as pre-trained (a network robot or a set
//! robot, either for any preference); a posterior over the person's weights
//! w learns from each signal whose window credits a pick, and from the
//! silence after a pick no signal spoke of.

use super::{IsFinal, Rule, RuleEntry, ShownSteps};
use crate::base::streams::Stream;
use crate::config::{Config, PretrainTasks};
use crate::learn::infer::{Posterior, StepKind};
use crate::learn::rollout::HeldStep;
use crate::people::credit::Credit;
use crate::robot::{Robot, RobotRef};
use crate::session::SessionError;

pub const ENTRY: RuleEntry = RuleEntry {
    name: "infer",
    about: "a posterior over the person's weights, for a robot pre-trained for any preference",
    build: |seed| Ok(Box::new(InferRule::new(seed.config, seed.robot, seed.learner_seed)?)),
};

pub struct InferRule {
    robot: Robot,
    posterior: Posterior,
}

impl InferRule {
    pub fn new(config: &Config, robot: Robot, learner_seed: u64) -> Result<Self, SessionError> {
        // A set robot is made for any preference whatever the config says;
        // a network robot only if it was pre-trained so.
        let any = matches!(config.experiment.pretrain_tasks, PretrainTasks::AnyPreference(_));
        if !any && matches!(robot, Robot::Network(_)) {
            return Err(SessionError::InferNeedsAnyPreference);
        }
        let k = config.world.fruit_type_count();
        let seed = Stream::SessionPosterior.seed(learner_seed);
        let posterior =
            Posterior::new(config.session.infer, k, seed).map_err(|e| e.within("session.infer"))?;
        Ok(Self { robot, posterior })
    }
}

impl Rule for InferRule {
    fn reads_moves(&self) -> bool {
        self.posterior.config().learn_moves
    }

    fn stepped(&mut self, _: u64, _: &mut HeldStep, _: &[f32], _: bool) -> u64 {
        0
    }

    fn signal(&mut self, value: f32, credits: &[Credit], shown: &mut ShownSteps) -> u64 {
        // Each step on screen the signal credits, marked as spoken about (a
        // silence model reads the others); the posterior reads it from here.
        let steps = shown.iter_mut().filter_map(|s| {
            let c = credits.iter().find(|c| c.step == s.index)?;
            s.credited += c.weight;
            let kind = match s.picked {
                Some(kind) => StepKind::Pick(kind),
                None if !s.toward.is_empty() => StepKind::Move(&s.toward),
                None => return None,
            };
            Some((kind, c.weight, &mut s.unjudged))
        });
        u64::from(self.posterior.observe_credited(value > 0.0, steps))
    }

    fn release(&mut self, shown: &mut ShownSteps, is_final: IsFinal, _steps: u64) -> u64 {
        // A pick no signal spoke about: silence.
        super::let_go_final(shown, is_final, |s| {
            if s.credited != 0.0 {
                return 0;
            }
            match s.picked {
                Some(kind) => u64::from(self.posterior.observe_silence(kind)),
                // A move no signal spoke of (read only with learn_moves).
                None => u64::from(self.posterior.observe_silent_move(&s.toward)),
            }
        })
    }

    fn robot(&self) -> RobotRef<'_> {
        self.robot.as_ref()
    }

    fn belief(&self) -> Option<&Posterior> {
        Some(&self.posterior)
    }
}
