//! A session's learning rules: what a learner makes of the steps a person
//! saw and the signals they gave. The session ([`super::SessionLearner`])
//! keeps the steps, when each was on screen and the credit window; a
//! [`Rule`] learns. `a2c`, `tamer` and `infer` are one file each here; a
//! new learner is one more file and one line in [`for_learner`] (or, from
//! outside the crate, a `Box<dyn Rule>` given to
//! [`super::SessionLearner::with_rule`]).

mod a2c;
mod infer;
mod tamer;

use std::collections::VecDeque;

use super::SessionError;
use crate::config::Config;
use crate::credit::Credit;
use crate::infer::Posterior;
use crate::learner::Learner;
use crate::nn::FusedMlp;
use crate::rollout::HeldStep;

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
    /// Its name in logs and checkpoints (`a2c`, `tamer`, `infer`, ...).
    fn name(&self) -> &str;

    /// The value of the state `obs` a step is about to leave (`a2c`
    /// bootstraps from it; the others need none).
    fn value(&mut self, _obs: &[f32]) -> f32 {
        0.0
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

    /// The network as it is now.
    fn network(&self) -> &FusedMlp;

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

/// The rule of a built-in learner for a session of `config`, from the
/// pre-trained `net`, as log format `version` ran it.
pub fn for_learner(
    kind: Learner,
    config: &Config,
    net: FusedMlp,
    learner_seed: u64,
    version: u32,
) -> Result<Box<dyn Rule>, SessionError> {
    Ok(match kind {
        Learner::A2c => Box::new(a2c::A2cRule::new(config, net, learner_seed)),
        Learner::Tamer => Box::new(tamer::TamerRule::new(config, net, learner_seed, version)?),
        Learner::Infer => Box::new(infer::InferRule::new(config, net, learner_seed)?),
    })
}
