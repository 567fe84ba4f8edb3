//! `tamer`: Deep TAMER. A fresh head on the pre-trained layers learns to
//! predict the person's signals: a regression step on each signal's
//! credited steps when it arrives, and one on a replay minibatch every
//! `replay_every` steps shown.

use super::{IsFinal, Rule, RuleEntry, ShownSteps};
use crate::base::streams::Stream;
use crate::config::Config;
use crate::learn::rollout::HeldStep;
use crate::learn::tamer::DeepTamer;
use crate::nn::FusedMlp;
use crate::people::credit::Credit;
use crate::robot::RobotRef;
use crate::session::SessionError;

pub const ENTRY: RuleEntry = RuleEntry {
    name: "tamer",
    about: "Deep TAMER: a fresh head learns to predict the signals; the robot takes its best action",
    build: |seed| {
        let net = seed.robot.network_for("tamer")?;
        let rule = TamerRule::new(seed.config, net, seed.learner_seed, seed.version)?;
        Ok(Box::new(rule))
    },
};

pub struct TamerRule(DeepTamer);

impl TamerRule {
    pub fn new(
        config: &Config,
        mut net: FusedMlp,
        learner_seed: u64,
        version: u32,
    ) -> Result<Self, SessionError> {
        // H(s, a) is a new quantity: a fresh head on the pre-trained layers.
        let head_seed =
            if version == 1 { learner_seed } else { Stream::SessionTamerHead.seed(learner_seed) };
        net.reinitialise_actor_head(head_seed, 0.01);
        let tamer = DeepTamer::new(config.session.tamer.clone(), net, learner_seed)
            .map_err(|e| e.within("session"))?;
        Ok(Self(tamer))
    }
}

impl Rule for TamerRule {
    fn stepped(&mut self, index: u64, _held: &mut HeldStep, _obs: &[f32], _truncated: bool) -> u64 {
        let every = self.0.config().replay_every as u64;
        u64::from((index + 1).is_multiple_of(every) && self.0.learn_replay().is_some())
    }

    fn signal(&mut self, value: f32, credits: &[Credit], shown: &mut ShownSteps) -> u64 {
        let first = shown.front().map_or(0, |s| s.index);
        self.0.begin_credit();
        for c in credits {
            if let Some(s) = shown.get((c.step - first) as usize) {
                self.0.credit(&s.held.observations, s.held.actions[0], value, c.weight as f32);
            }
        }
        u64::from(self.0.learn_credited().is_some())
    }

    fn release(&mut self, shown: &mut ShownSteps, is_final: IsFinal, _steps: u64) -> u64 {
        super::let_go_final(shown, is_final, |_| 0)
    }

    fn robot(&self) -> RobotRef<'_> {
        RobotRef::Network(self.0.network())
    }

    fn temperature(&self) -> f32 {
        self.0.config().temperature
    }
}
