//! What a training run records: metrics rows at the logging interval, the
//! episode curve, throughput, and the signals a person gave. Every learner
//! (A2C, Deep TAMER, a session) writes the same rows.

use mirl_env::EnvError;
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::base::field_error::FieldError;

use crate::base::metrics::EpisodeCurve;
use crate::nn::UpdateStats;

/// An f64 as JSON: a number where it is finite, else `"NaN"`, `"inf"` or
/// `"-inf"` (JSON has no such numbers, and a diverged run has them).
mod any_f64 {
    use serde::{Deserialize, Deserializer, Serializer, de::Error};

    pub fn serialize<S: Serializer>(value: &f64, s: S) -> Result<S::Ok, S::Error> {
        match *value {
            v if v.is_finite() => s.serialize_f64(v),
            v if v.is_nan() => s.serialize_str("NaN"),
            v if v > 0.0 => s.serialize_str("inf"),
            _ => s.serialize_str("-inf"),
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        #[derive(Deserialize)]
        #[serde(untagged)]
        enum Number {
            Finite(f64),
            Named(String),
        }
        match Number::deserialize(d)? {
            Number::Finite(v) => Ok(v),
            Number::Named(name) => match name.as_str() {
                "NaN" => Ok(f64::NAN),
                "inf" => Ok(f64::INFINITY),
                "-inf" => Ok(f64::NEG_INFINITY),
                other => Err(D::Error::custom(format!("{other:?} is not a number"))),
            },
        }
    }
}

/// One row of a phase's metrics (averages over the updates since the last row).
/// (Its losses are written as JSON numbers, or as strings where they are
/// not finite, so that a diverged run's rows read back.)
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MetricsRow {
    /// Environment steps (all copies) so far in this phase.
    pub env_steps: u64,
    /// Episodes finished so far.
    pub episodes: u64,
    /// Mean return of the last `window` episodes, once that many finished.
    pub smoothed_return: Option<f64>,
    /// Mean policy loss.
    #[serde(with = "any_f64")]
    pub policy_loss: f64,
    /// Mean value loss.
    #[serde(with = "any_f64")]
    pub value_loss: f64,
    /// Mean policy entropy.
    #[serde(with = "any_f64")]
    pub entropy: f64,
    /// Mean gradient norm before clipping.
    #[serde(with = "any_f64")]
    pub grad_norm: f64,
}

/// Wall-clock throughput beside a metrics row (kept apart: it is the one
/// thing that differs between two runs of the same seed).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimingRow {
    /// Environment steps so far.
    pub env_steps: u64,
    /// Environment steps per second since the previous row.
    pub steps_per_second: f64,
}

/// What a training phase produced.
#[derive(Debug, Clone, Default)]
pub struct TrainLog {
    /// Every finished episode.
    pub curve: EpisodeCurve,
    /// Metrics rows at the logging interval.
    pub rows: Vec<MetricsRow>,
    /// Throughput rows at the same steps.
    pub timing: Vec<TimingRow>,
    /// Environment steps taken.
    pub env_steps: u64,
    /// Set when training stopped on a non-finite loss.
    pub diverged: Option<String>,
    /// Signals the teacher gave (the human's effort), when it is a person.
    pub signals: u64,
    /// `(env steps, signals so far)` after every step, when it is a person.
    pub signal_curve: Vec<(u64, u64)>,
    /// The sum of the credited feedback handed to the learner (signal
    /// value x credit weight, over every step released): with every
    /// window inside the run, close to the sum of the signals' values.
    pub credit_received: f64,
}

impl TrainLog {
    /// Signals given by env step `step` (0 before the first record).
    pub fn signals_at(&self, step: u64) -> u64 {
        let n = self.signal_curve.partition_point(|&(s, _)| s <= step);
        if n == 0 { 0 } else { self.signal_curve[n - 1].1 }
    }
}

/// Options of one call to [`A2c::train`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrainOptions {
    /// Environment steps (all copies) to take; the last rollout may overshoot.
    pub budget: u64,
    /// A metrics row every this many steps.
    pub log_every: u64,
    /// Episodes in the smoothing window.
    pub window: usize,
}

/// Averages update statistics into metrics rows at the logging interval,
/// and stops training on a non-finite loss.
pub(crate) struct RowLogger {
    options: TrainOptions,
    next: u64,
    sums: [f64; 4],
    updates: u32,
    last_time: std::time::Instant,
    last_steps: u64,
}

impl RowLogger {
    pub(crate) fn new(options: TrainOptions) -> Self {
        Self {
            options,
            next: options.log_every.max(1),
            sums: [0.0; 4],
            updates: 0,
            last_time: std::time::Instant::now(),
            last_steps: 0,
        }
    }

    /// Adds one update to the running averages; false if a loss was not finite.
    pub(crate) fn add(&mut self, stats: &UpdateStats) -> bool {
        let values = [stats.policy_loss, stats.value_loss, stats.entropy, stats.grad_norm];
        for (s, v) in self.sums.iter_mut().zip(values) {
            *s += f64::from(v);
        }
        self.updates += 1;
        values.iter().all(|v| v.is_finite())
    }

    /// Writes a metrics row (and a timing row) when the logging interval or
    /// the budget is reached, or when `force`d; returns whether it did.
    pub(crate) fn log_if_due(&mut self, steps: u64, log: &mut TrainLog, force: bool) -> bool {
        if !(steps >= self.next || force || steps >= self.options.budget) {
            return false;
        }
        let n = f64::from(self.updates.max(1));
        log.rows.push(MetricsRow {
            env_steps: steps,
            episodes: log.curve.len() as u64,
            smoothed_return: log.curve.smoothed_after(log.curve.len(), self.options.window),
            policy_loss: self.sums[0] / n,
            value_loss: self.sums[1] / n,
            entropy: self.sums[2] / n,
            grad_norm: self.sums[3] / n,
        });
        let now = std::time::Instant::now();
        let seconds = now.duration_since(self.last_time).as_secs_f64().max(1e-9);
        log.timing.push(TimingRow {
            env_steps: steps,
            steps_per_second: (steps - self.last_steps) as f64 / seconds,
        });
        self.last_time = now;
        self.last_steps = steps;
        self.sums = [0.0; 4];
        self.updates = 0;
        while self.next <= steps {
            self.next += self.options.log_every.max(1);
        }
        true
    }

    /// Records one A2C update; returns false when training must stop (NaN).
    pub(crate) fn record(&mut self, stats: &UpdateStats, steps: u64, log: &mut TrainLog) -> bool {
        let finite = self.add(stats);
        self.log_if_due(steps, log, !finite);
        if !finite {
            log.diverged = Some(format!(
                "non-finite loss at env step {steps} (policy {}, value {}, entropy {}, grad norm {})",
                stats.policy_loss, stats.value_loss, stats.entropy, stats.grad_norm
            ));
        }
        finite
    }
}

/// Why a learner could not train from people.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum TrainError {
    /// The world refused a step.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The settings would make the learner keep too much (the field is named).
    #[error(transparent)]
    Settings(#[from] FieldError),
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_diverged_row_reads_back_from_json() {
        let row = MetricsRow {
            env_steps: 10,
            episodes: 1,
            smoothed_return: None,
            policy_loss: f64::NAN,
            value_loss: f64::INFINITY,
            entropy: f64::NEG_INFINITY,
            grad_norm: 0.1 + 0.2,
        };
        let text = serde_json::to_string(&row).unwrap();
        assert!(
            text.contains("\"policy_loss\":\"NaN\"") && text.contains("\"value_loss\":\"inf\""),
            "{text}"
        );
        let back: MetricsRow = serde_json::from_str(&text).unwrap();
        assert!(back.policy_loss.is_nan());
        assert_eq!((back.value_loss, back.entropy), (f64::INFINITY, f64::NEG_INFINITY));
        assert_eq!(back.grad_norm.to_bits(), (0.1f64 + 0.2).to_bits(), "finite values exactly");
        let bad = text.replace("\"NaN\"", "\"lots\"");
        assert!(
            serde_json::from_str::<MetricsRow>(&bad)
                .unwrap_err()
                .to_string()
                .contains("\"lots\" is not a number")
        );
    }
}
