//! The `[session]` section: how a live teaching session (`mirl teach`, a
//! web page, a replay) learns from a person. Both the sessions and the
//! studies that simulate people read it; neither owns it.

use serde::{Deserialize, Serialize};

use crate::base::field_error::FieldError;
use crate::learn::infer::{Exploration, InferConfig};
use crate::learn::stop_estimate::StopEstimateConfig;
use crate::learn::tamer::TamerConfig;
use crate::people::credit::CreditWindow;

/// The `[session]` section.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SessionConfig {
    /// Which steps a person's signal is credited to (Deep TAMER's 0.2-4 s).
    pub credit: CreditWindow,
    /// Deep TAMER's settings, for `--learner tamer`.
    pub tamer: TamerConfig,
    /// The posterior of `--learner infer`.
    pub infer: InferConfig,
    /// How an `infer` robot acts while it learns: `thompson` (each episode
    /// for a w drawn from the posterior; the study measures it best),
    /// `exploit` (for the posterior mean) or `optimistic` (per type the
    /// posterior's upper quantile, Bayes-UCB).
    pub exploration: Exploration,
    /// How an `infer` robot estimates what it would reach if teaching
    /// stopped now (the teaching panels show it; the studies measure it).
    pub stop_estimate: StopEstimateConfig,
}

impl SessionConfig {
    /// Checks every field; the error names it relative to the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        self.credit.validate().map_err(|e| e.within("credit"))?;
        self.tamer.validate().map_err(|e| e.within("tamer"))?;
        self.infer.validate().map_err(|e| e.within("infer"))?;
        self.stop_estimate.validate().map_err(|e| e.within("stop_estimate"))
    }
}
