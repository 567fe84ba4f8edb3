//! A session's learning rules: what a learner makes of the steps a person
//! saw and the signals they gave. The session ([`super::SessionLearner`])
//! keeps the steps, when each was on screen and the credit window; a
//! [`Rule`] learns. `a2c`, `tamer` and `infer` are one file each here,
//! listed in [`BUILT_IN`]; a learner of one's own (from outside the crate)
//! is a file with a [`RuleEntry`] and one call of [`register`], after
//! which its name works wherever a learner is named: a session, its log's
//! replay, a study's config.

mod a2c;
mod infer;
mod tamer;

use std::collections::VecDeque;

use super::SessionError;
use crate::base::registry::{NameTaken, Named, Registry};
use crate::config::Config;
use crate::learn::infer::Posterior;
use crate::learn::learner::{Learner, UnknownLearner};
use crate::learn::rollout::HeldStep;
use crate::people::credit::Credit;
use crate::robot::{Robot, RobotRef};

/// A step that was shown, while a signal may still reach it or until its
/// rule lets it go.
#[derive(Debug, Clone)]
pub struct ShownStep {
    /// Its index in the session.
    pub index: u64,
    /// Observation, action, value, reward and done of the step (one copy).
    pub held: HeldStep,
    /// The fruit type it picked.
    pub picked: Option<usize>,
    /// Its credited feedback so far (a rule may keep what it likes here).
    pub credited: f64,
    /// `infer`: the share of its pick no signal has taken (1: none spoke of it).
    pub unjudged: f64,
    /// A move: per fruit type, whether it went toward the nearest fruit of
    /// that type ([`crate::learn::infer::toward_types`]); empty for a pick, a step
    /// that did not move the robot, or a rule that does not read moves
    /// ([`Rule::reads_moves`]).
    pub toward: Vec<i8>,
    /// When it came on screen, and when it left (none: it is still there).
    pub shown_at: f64,
    pub shown_until: Option<f64>,
}

/// The steps on screen or still in reach of a signal, oldest first.
pub type ShownSteps = VecDeque<ShownStep>;

/// Whether a shown step's credit is final (no signal can reach it now).
pub type IsFinal<'a> = &'a dyn Fn(&ShownStep) -> bool;

/// Lets go of the final steps at the front of `shown`, after `each` has
/// seen each of them; the updates `each` made.
pub fn let_go_final(
    shown: &mut ShownSteps,
    is_final: IsFinal,
    mut each: impl FnMut(&ShownStep) -> u64,
) -> u64 {
    let mut updates = 0;
    while let Some(s) = shown.front().filter(|s| is_final(s)) {
        updates += each(s);
        shown.pop_front();
    }
    updates
}

/// What a learner does with a session. Each method says whether (or how
/// often) the network or belief changed, which the session counts as
/// updates (the policy's version).
pub trait Rule: Send {
    /// The value of the state `obs` a step is about to leave (`a2c`
    /// bootstraps from it; the others need none).
    fn value(&mut self, _obs: &[f32]) -> f32 {
        0.0
    }

    /// Whether it reads what each move went toward ([`ShownStep::toward`]);
    /// the session works that out per step only for a rule that does.
    fn reads_moves(&self) -> bool {
        false
    }

    /// Step `index` was shown and the world is now at `obs` (`truncated`:
    /// the episode was cut at its length). `held` is the step as the
    /// session keeps it. Returns the updates made.
    fn stepped(&mut self, index: u64, held: &mut HeldStep, obs: &[f32], truncated: bool) -> u64;

    /// A signal of `value` at the session's time, credited over the shown
    /// steps by `credits` (each names a step of `shown` by its index).
    /// Returns the updates made.
    fn signal(&mut self, value: f32, credits: &[Credit], shown: &mut ShownSteps) -> u64;

    /// Learns from the steps at the front of `shown` whose credit is final
    /// (`is_final`) and lets them go; `steps` shown so far. Returns the
    /// updates made.
    fn release(&mut self, shown: &mut ShownSteps, is_final: IsFinal, steps: u64) -> u64;

    /// The robot as it is now (a learner that fine-tunes holds a network
    /// robot; `infer` holds either kind).
    fn robot(&self) -> RobotRef<'_>;

    /// What it believes the person likes (`infer`'s posterior); none for
    /// a learner that keeps no belief.
    fn belief(&self) -> Option<&Posterior> {
        None
    }

    /// The temperature the robot acts at.
    fn temperature(&self) -> f32 {
        1.0
    }
}

/// What a rule is built from: the session's config, the pre-trained
/// robot, the learner's seed and the log format the session follows.
pub struct RuleSeed<'a> {
    /// The session's config (its `[session]` settings among them).
    pub config: &'a Config,
    /// The pre-trained robot (a network robot's shape is the config's). A
    /// learner that fine-tunes a network takes it by
    /// [`Robot::network_for`], which refuses a set robot by name.
    pub robot: Robot,
    /// The seed every draw of the rule comes from.
    pub learner_seed: u64,
    /// The log format the session follows (see `session::log::LOG_VERSION`).
    pub version: u32,
}

/// A learner: its name and how its rule is built.
#[derive(Clone, Copy)]
pub struct RuleEntry {
    /// Its name in configs, logs and on the command line.
    pub name: &'static str,
    /// One line on what it does (`mirl exp list` prints it).
    pub about: &'static str,
    /// Its rule for a session.
    pub build: fn(RuleSeed) -> Result<Box<dyn Rule>, SessionError>,
}

impl std::fmt::Debug for RuleEntry {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RuleEntry").field("name", &self.name).finish_non_exhaustive()
    }
}

/// The built-in learners' rules, one line each.
pub const BUILT_IN: [RuleEntry; 3] = [a2c::ENTRY, tamer::ENTRY, infer::ENTRY];

/// The learners' rules: the built-in ones, then those registered.
static RULES: Registry<RuleEntry> = Registry::new(&BUILT_IN);

impl Named for RuleEntry {
    fn name(&self) -> &'static str {
        self.name
    }
}

/// Registers a learner of one's own: from now on, in this process, its
/// name is a [`Learner`] (in a config, on a log, in a study) and a session
/// of it learns by its rule. A name taken already is refused.
pub fn register(entry: RuleEntry) -> Result<Learner, NameTaken> {
    let learner = Learner::register(entry.name)?;
    RULES.add(entry)?;
    Ok(learner)
}

/// The entry of the learner `learner`.
pub fn entry(learner: Learner) -> Result<RuleEntry, UnknownLearner> {
    RULES.find(learner.name()).ok_or_else(|| UnknownLearner::new(learner.name()))
}

/// The rule of `learner` for a session of `config`, from the pre-trained
/// `robot`, as log format `version` runs it.
pub fn for_learner(
    learner: Learner,
    config: &Config,
    robot: Robot,
    learner_seed: u64,
    version: u32,
) -> Result<Box<dyn Rule>, SessionError> {
    (entry(learner)?.build)(RuleSeed { config, robot, learner_seed, version })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_built_in_learner_has_its_rule_by_its_name() {
        let names: Vec<&str> = BUILT_IN.iter().map(|e| e.name).collect();
        let learners: Vec<&str> = Learner::BUILT_IN.iter().map(|l| l.name()).collect();
        assert_eq!(names, learners);
        for l in Learner::BUILT_IN {
            assert_eq!(entry(l).unwrap().name, l.name());
        }
    }
}
