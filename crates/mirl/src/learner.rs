//! The learners that personalise a robot from a person's feedback.

use std::fmt;
use std::str::FromStr;

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Which learner personalises the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Learner {
    /// A2C whose reward is the credited feedback (the paper's method).
    A2c,
    /// Deep TAMER.
    Tamer,
    /// Inference of what the person likes: a posterior over their weights
    /// w, for a robot pre-trained for any preference (issue 10).
    Infer,
}

impl Learner {
    /// Every learner, in order.
    pub const ALL: [Learner; 3] = [Learner::A2c, Learner::Tamer, Learner::Infer];

    /// Its name in configs, logs and files: `a2c`, `tamer` or `infer`.
    pub fn name(self) -> &'static str {
        match self {
            Learner::A2c => "a2c",
            Learner::Tamer => "tamer",
            Learner::Infer => "infer",
        }
    }
}

impl fmt::Display for Learner {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A learner's name this mirl does not know.
#[derive(Debug, Clone, PartialEq, Eq, Error)]
#[error("no learner {name:?}: this mirl knows a2c, tamer and infer")]
pub struct UnknownLearner {
    /// The name given.
    pub name: String,
}

impl FromStr for Learner {
    type Err = UnknownLearner;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Learner::ALL
            .into_iter()
            .find(|l| l.name() == name)
            .ok_or_else(|| UnknownLearner { name: name.to_string() })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_back() {
        for l in Learner::ALL {
            assert_eq!(l.name().parse::<Learner>(), Ok(l));
        }
        assert!(
            "Tamer".parse::<Learner>().unwrap_err().to_string().contains("a2c, tamer and infer")
        );
    }
}
