//! TAMER's credit assignment: which steps a person's signal was about.
//!
//! A person reacts late, so a signal given at time `t` is credited to the
//! steps that were on screen between `t - max_delay` and `t - min_delay`
//! (Deep TAMER, Warnell et al. 2018: 0.2 s to 4 s), each weighted by the
//! share of that window its display interval covers. That is the
//! probability that the signal was about the step, if the person's delay is
//! uniform over the window. The same code serves a live person (real
//! display and key-press times) and a simulated one (step `i` is shown from
//! `i * step_seconds` to `(i + 1) * step_seconds`).

use serde::{Deserialize, Serialize};

/// The window of delays a signal is credited over.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CreditWindow {
    /// The shortest delay between a step and the signal about it (s). Deep TAMER: 0.2.
    pub min_delay: f64,
    /// The longest (s). Deep TAMER: 4.0.
    pub max_delay: f64,
}

impl Default for CreditWindow {
    fn default() -> Self {
        Self { min_delay: 0.2, max_delay: 4.0 }
    }
}

/// One step's credit for a signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Credit {
    /// The step's index.
    pub step: u64,
    /// The share of the window its display covered (all weights sum to at most 1).
    pub weight: f64,
}

impl CreditWindow {
    /// Checks the bounds; `Err` names the field.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.min_delay >= 0.0 && self.max_delay > self.min_delay && self.max_delay.is_finite())
        {
            return Err(format!(
                "credit.min_delay ({}) must be >= 0 and below credit.max_delay ({})",
                self.min_delay, self.max_delay
            ));
        }
        Ok(())
    }

    /// The window's length in seconds.
    pub fn length(&self) -> f64 {
        self.max_delay - self.min_delay
    }

    /// Credit of a signal at `time` over steps shown at the given intervals
    /// (`(step, shown_from, shown_until)`, in seconds): every step whose
    /// display overlaps the window, weighted by the overlap's share.
    pub fn credit_intervals(
        &self,
        time: f64,
        shown: impl IntoIterator<Item = (u64, f64, f64)>,
    ) -> Vec<Credit> {
        let (from, to) = (time - self.max_delay, time - self.min_delay);
        let length = self.length();
        shown
            .into_iter()
            .filter_map(|(step, start, end)| {
                let overlap = end.min(to) - start.max(from);
                (overlap > 0.0).then(|| Credit { step, weight: overlap / length })
            })
            .collect()
    }

    /// Credit of a signal at `time` when step `i` is shown from
    /// `i * step_seconds` for `step_seconds`, over steps `0..steps_shown`.
    pub fn credit_uniform(&self, time: f64, step_seconds: f64, steps_shown: u64) -> Vec<Credit> {
        if step_seconds.is_nan() || step_seconds <= 0.0 {
            return Vec::new();
        }
        let first = ((time - self.max_delay) / step_seconds).floor().max(0.0) as u64;
        let last =
            (((time - self.min_delay) / step_seconds).ceil().max(0.0) as u64).min(steps_shown);
        self.credit_intervals(
            time,
            (first..last).map(|i| (i, i as f64 * step_seconds, (i + 1) as f64 * step_seconds)),
        )
    }

    /// The time after which no later signal can credit a step shown until
    /// `shown_until`: its credit is final then.
    pub fn closes_at(&self, shown_until: f64) -> f64 {
        shown_until + self.max_delay
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn weights(c: &[Credit]) -> Vec<(u64, f64)> {
        c.iter().map(|c| (c.step, (c.weight * 1e9).round() / 1e9)).collect()
    }

    #[test]
    fn a_signal_inside_the_window_by_hand() {
        // Window 0.2..1.2 s (length 1), steps of 0.25 s, signal at 2.0 s:
        // the window covers 0.8..1.8 s: step 3 (0.75..1.0) for 0.2 s, steps 4
        // and 5 fully (0.25 s each), step 6 (1.5..1.75) fully, step 7
        // (1.75..2.0) for 0.05 s.
        let w = CreditWindow { min_delay: 0.2, max_delay: 1.2 };
        let c = w.credit_uniform(2.0, 0.25, 100);
        assert_eq!(weights(&c), vec![(3, 0.2), (4, 0.25), (5, 0.25), (6, 0.25), (7, 0.05)]);
        let total: f64 = c.iter().map(|c| c.weight).sum();
        assert!((total - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_signal_across_the_start_of_the_session() {
        // Signal at 0.7 s with the Deep TAMER window: -3.3..0.5 s; only steps
        // 0 (0..0.25) and 1 (0.25..0.5) were shown: 0.25 / 3.8 each.
        let c = CreditWindow::default().credit_uniform(0.7, 0.25, 100);
        assert_eq!(
            weights(&c),
            vec![
                (0, (0.25f64 / 3.8 * 1e9).round() / 1e9),
                (1, (0.25f64 / 3.8 * 1e9).round() / 1e9)
            ]
        );
    }

    #[test]
    fn a_signal_outside_every_window_credits_nothing() {
        // Too early: 0.1 s after the first step appeared, below min_delay.
        assert!(CreditWindow::default().credit_uniform(0.1, 0.25, 10).is_empty());
        // Long after the last shown step (step 9 ended at 2.5 s; 2.5 + 4 < 7).
        assert!(CreditWindow::default().credit_uniform(7.0, 0.25, 10).is_empty());
        assert_eq!(CreditWindow::default().closes_at(2.5), 6.5);
    }

    #[test]
    fn irregular_display_times_as_a_live_session_has() {
        let w = CreditWindow { min_delay: 0.5, max_delay: 2.5 };
        // A paused session: step 0 shown 0..1 s, step 1 shown 1..4 s.
        let c = w.credit_intervals(4.5, [(0, 0.0, 1.0), (1, 1.0, 4.0)]);
        // Window 2.0..4.0: all in step 1.
        assert_eq!(weights(&c), vec![(1, 1.0)]);
        assert!(CreditWindow { min_delay: 1.0, max_delay: 1.0 }.validate().is_err());
    }
}
