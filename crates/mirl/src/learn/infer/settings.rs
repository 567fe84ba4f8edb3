//! What `infer` assumes of the person and how the robot acts while it
//! learns: `[session.infer]`, each field checked.

use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, probability};
use mirl_env::WeightRange;

/// How the robot acts while it learns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Exploration {
    /// Each episode, for a w drawn from the posterior.
    #[default]
    Thompson,
    /// Each episode, for the posterior mean.
    Exploit,
    /// Each episode, for each type the posterior's upper `1 - 1/(n + 2)`
    /// quantile of its weight after n signals (Bayes-UCB, Kaufmann, Cappé
    /// and Garivier 2012): a type not yet ruled out is tried until the
    /// evidence rules it out, so a type liked a little keeps being shown
    /// rather than dropped on a few disapprovals.
    Optimistic,
}

impl Exploration {
    /// Its name in configs and CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Exploration::Thompson => "thompson",
            Exploration::Exploit => "exploit",
            Exploration::Optimistic => "optimistic",
        }
    }
}

/// The posterior's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InferConfig {
    /// Particles in the cloud.
    pub particles: usize,
    /// The prior: each weight uniform in this range.
    pub prior: WeightRange,
    /// The flip rate the person model assumes (1 - consistency). The
    /// `attentive` preset's is 0.05.
    pub flip: f64,
    /// Learn the person's flip rate instead of assuming `flip`: each
    /// particle also carries a flip rate, uniform in [0, 0.5) a priori, so a
    /// person who is often wrong is recognised as such (their signals then
    /// count for less) rather than read as changing what they like.
    pub learn_flip: bool,
    /// Learn the person's bias to approve: each particle also carries a
    /// bias b, uniform in [0, [`MAX_BIAS`]) a priori, and reads a pick it
    /// would approve with probability q as approved with `q + b (1 - q)`
    /// (a person who approves readily, whatever they think, as people do),
    /// so approvals of a type disliked may be read as the person's
    /// leniency rather than as a liking. Approvals alone cannot tell the
    /// two apart (a lenient person's dislike and a plain one's small like
    /// are approved as often), so which it reads is the prior's doing; in
    /// the people study it lifted the positive-bias person (67.5 % of runs
    /// at 90 % after 160 signals, from 25) and slowed the attentive one
    /// (65 %, from 87.5). Off by default.
    pub learn_bias: bool,
    /// Learn whether the person judges moves too: each particle also
    /// carries whether its person does (even odds a priori). One who does
    /// approves a step toward the nearest fruit of the type they like most
    /// and disapproves one away from it, so a signal is about one of the
    /// picks *or moves* it credits; one who does not judges picks only, and
    /// a signal that credits no pick is a stray press to them. Off, moves
    /// are never evidence (the paper's person judges picks).
    pub learn_moves: bool,
    /// The jitter of a resampled particle, as a share of the prior's width.
    pub jitter: f64,
    /// The chance, at each signal, that the person's preference has changed
    /// since the one before, to a fresh draw from the prior: before each
    /// signal every particle jumps to a prior draw with this probability,
    /// keeping its weight. So evidence older than about 1 / `forget`
    /// signals fades: 0 for a person whose mind is fixed; above 0 lets the
    /// posterior follow a person who changes it, at the price of never
    /// being quite sure.
    pub forget: f64,
    /// The chance that the person's preference changed, to a fresh draw
    /// from the prior, between two resamplings of the cloud. At each
    /// resampling the evidence since the last one weighs the two: as many
    /// of the particles as the posterior chance of such a change start
    /// afresh, drawn from the prior by how well they explain that
    /// evidence; the rest are resampled from the cloud. A person whose mind
    /// is fixed keeps the cloud (it explains their signals better than the
    /// prior does), one who changed it gets a new cloud within a few
    /// signals. 0: never.
    pub refresh: f64,
    /// What a pick that no signal credited says (SABL's reading of silence):
    /// none, nothing; else the probabilities that the person stays silent
    /// about a pick they would approve and one they would disapprove.
    /// Equal probabilities make silence no evidence at all.
    pub silence: Option<Silence>,
    /// A person judges each pick once: a pick an earlier signal was about
    /// counts for a later signal only by the share of it no signal has
    /// taken ([`credit_picks`]). Off, every pick in a window counts by its
    /// window credit alone, as feedback logs before version 4 were read.
    pub credit_once: bool,
}

/// How often a person stays silent, by what they think of a pick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Silence {
    /// P(silent | they would approve).
    pub after_approval: f64,
    /// P(silent | they would disapprove).
    pub after_disapproval: f64,
}

impl Default for InferConfig {
    fn default() -> Self {
        Self {
            particles: 4096,
            prior: WeightRange::default(),
            flip: 0.05,
            learn_flip: false,
            learn_bias: false,
            learn_moves: false,
            jitter: 0.02,
            forget: 0.0,
            refresh: 0.05,
            silence: None,
            credit_once: true,
        }
    }
}

impl InferConfig {
    /// Checks every field; the error names it within the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_least_one("particles", self.particles as u64)?;
        if self.particles > 1_000_000 {
            return Err(FieldError::new("particles", "must be at most 1000000", self.particles));
        }
        if self.prior.check().is_err() {
            return Err(FieldError::new(
                "prior",
                "must have finite bounds, low <= high",
                self.prior,
            ));
        }
        probability("flip", self.flip)?;
        if self.flip >= 0.5 {
            return Err(FieldError::new(
                "flip",
                "must be below 0.5 (at 0.5 a signal says nothing)",
                self.flip,
            ));
        }
        probability("jitter", self.jitter)?;
        probability("forget", self.forget)?;
        probability("refresh", self.refresh)?;
        if let Some(silence) = self.silence {
            for (field, value) in [
                ("silence.after_approval", silence.after_approval),
                ("silence.after_disapproval", silence.after_disapproval),
            ] {
                probability(field, value)?;
                if value >= 1.0 || value <= 0.0 {
                    return Err(FieldError::new(
                        field,
                        "must be above 0 and below 1 (a person who is always or never silent)",
                        value,
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The largest flip rate a learnt one may take: at 0.5 a signal says nothing.
pub const MAX_FLIP: f64 = 0.5;

/// The largest bias to approve a learnt one may take: at 1 every pick is
/// approved, and an approval says nothing.
pub const MAX_BIAS: f64 = 0.8;
