//! The faults of real people, as a simulated person has them: how often
//! they speak, how often they slip, how late they react, when they tire.

use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, positive, probability};
use crate::people::credit::MAX_DELAY_SECONDS;

/// A reaction delay, in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Delay {
    /// Always the same.
    Fixed {
        /// Seconds after the step appeared.
        seconds: f64,
    },
    /// Uniform between two bounds.
    Uniform {
        /// Shortest.
        min: f64,
        /// Longest.
        max: f64,
    },
    /// Log-normal: skewed, as people's reaction times are (most near the
    /// median, a tail of slow ones): `median · e^(sigma · z)`, z standard
    /// normal. With median 0.8 s and sigma 0.6, one reaction in 16 takes
    /// over 2 s and one in 72 over 3 s.
    LogNormal {
        /// Seconds: half the reactions are quicker.
        median: f64,
        /// The spread of the delay's logarithm.
        sigma: f64,
    },
}

/// How a person departs from a perfect teacher.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanFaults {
    /// The probability of giving feedback on a step it would judge (L).
    pub feedback_probability: f64,
    /// The probability that a signal is flipped (1 - C).
    pub flip_probability: f64,
    /// The reaction delay.
    pub delay: Delay,
    /// How long each step is shown to the person (s). mirl's default: 0.25.
    pub step_seconds: f64,
    /// A person who tires: the chance of giving feedback on a step halves
    /// every this many minutes of the session (none: they never tire).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tires_minutes: Option<f64>,
}

impl HumanFaults {
    /// Checks the settings; the error names the field within the faults.
    pub fn validate(&self) -> Result<(), FieldError> {
        probability("feedback_probability", self.feedback_probability)?;
        probability("flip_probability", self.flip_probability)?;
        positive("step_seconds", self.step_seconds)?;
        if let Some(minutes) = self.tires_minutes {
            positive("tires_minutes", minutes)?;
        }
        let fine = match self.delay {
            Delay::Fixed { seconds } => (0.0..=MAX_DELAY_SECONDS).contains(&seconds),
            Delay::Uniform { min, max } => min >= 0.0 && max >= min && max <= MAX_DELAY_SECONDS,
            Delay::LogNormal { median, sigma } => {
                median > 0.0 && median <= MAX_DELAY_SECONDS && (0.0..=3.0).contains(&sigma)
            }
        };
        if fine {
            Ok(())
        } else {
            Err(FieldError::new(
                "delay",
                format!(
                    "must lie in 0..={MAX_DELAY_SECONDS} s, with min <= max (a log-normal's \
                     median above 0, its sigma 0 to 3)"
                ),
                self.delay,
            ))
        }
    }
}
