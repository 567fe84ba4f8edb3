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

use crate::base::field_error::FieldError;

/// The longest reaction delay a window may assume (s).
pub const MAX_DELAY_SECONDS: f64 = 600.0;

/// The most steps one signal may reach: a learner keeps each of them (an
/// observation and its action) until its credit is final.
pub const MAX_WINDOW_STEPS: usize = 4096;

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
    /// Checks the bounds; the error names the field within the window.
    pub fn validate(&self) -> Result<(), FieldError> {
        if !(self.min_delay >= 0.0 && self.min_delay < self.max_delay) {
            return Err(FieldError::new(
                "min_delay",
                format!("must be >= 0 and below max_delay ({})", self.max_delay),
                self.min_delay,
            ));
        }
        if self.max_delay.is_nan() || self.max_delay > MAX_DELAY_SECONDS {
            return Err(FieldError::new(
                "max_delay",
                format!(
                    "must be at most {MAX_DELAY_SECONDS} s (a reaction that late is not about \
                     what was on screen)"
                ),
                self.max_delay,
            ));
        }
        Ok(())
    }

    /// How many steps shown `step_seconds` apart one signal can reach (the
    /// steps a learner must keep until their credit is final), or an error
    /// naming `step_seconds` when that is over [`MAX_WINDOW_STEPS`].
    pub fn steps_in_reach(&self, step_seconds: f64) -> Result<usize, FieldError> {
        let steps = (self.max_delay / step_seconds).ceil() + 2.0;
        if step_seconds > 0.0 && steps.is_finite() && steps <= MAX_WINDOW_STEPS as f64 {
            Ok(steps as usize)
        } else {
            Err(FieldError::new(
                "step_seconds",
                format!(
                    "must be long enough that the credit window ({} s) spans at most \
                     {MAX_WINDOW_STEPS} steps (every step in reach of a signal is kept in memory)",
                    self.max_delay
                ),
                step_seconds,
            ))
        }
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

/// Per-step rewards built from timed signals, released only once final.
///
/// Steps are shown one after another, step `i` from `i * step_seconds`.
/// Each signal adds `value x weight` to the steps it credits. A step's
/// reward is final once no later signal can credit it, `max_delay` after
/// its display ended; [`FeedbackLedger::take_final`] hands out only those,
/// so a learner never sees feedback "from the future". Enter a signal when
/// its time has come (as the people-watching loop, `watching::Audience`,
/// hands them over): one entered early credits only the steps shown so far
/// and loses the rest of its window.
#[derive(Debug, Clone)]
pub struct FeedbackLedger {
    window: CreditWindow,
    step_seconds: f64,
    /// Rewards of steps `first..first + pending.len()`.
    pending: std::collections::VecDeque<f64>,
    first: u64,
    signals: u64,
}

impl FeedbackLedger {
    /// An empty ledger.
    pub fn new(window: CreditWindow, step_seconds: f64) -> Self {
        Self { window, step_seconds, pending: Default::default(), first: 0, signals: 0 }
    }

    /// A new step is shown; returns its index.
    pub fn show_step(&mut self) -> u64 {
        self.pending.push_back(0.0);
        self.first + self.pending.len() as u64 - 1
    }

    /// Steps shown so far.
    pub fn steps_shown(&self) -> u64 {
        self.first + self.pending.len() as u64
    }

    /// Signals received so far (the person's effort).
    pub fn signals_received(&self) -> u64 {
        self.signals
    }

    /// Enters a signal of `value` given at `time` (at most the end of the
    /// last step shown). Credit that would fall on steps already handed out
    /// is lost (it cannot arrive that late: see the type's documentation).
    pub fn signal(&mut self, time: f64, value: f64) {
        self.signals += 1;
        for c in self.window.credit_uniform(time, self.step_seconds, self.steps_shown()) {
            if let Some(slot) =
                c.step.checked_sub(self.first).and_then(|i| self.pending.get_mut(i as usize))
            {
                *slot += value * c.weight;
            }
        }
    }

    /// Pops the rewards of the steps that are final at time `now`, oldest first.
    pub fn take_final(&mut self, now: f64) -> Vec<(u64, f64)> {
        let mut out = Vec::new();
        while !self.pending.is_empty() {
            let shown_until = (self.first + 1) as f64 * self.step_seconds;
            if self.window.closes_at(shown_until) > now {
                break;
            }
            let reward = self.pending.pop_front().unwrap_or(0.0);
            out.push((self.first, reward));
            self.first += 1;
        }
        out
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

    #[test]
    fn the_ledger_releases_rewards_only_once_final() {
        // Window 0.2..1.2 s, steps of 0.25 s.
        let w = CreditWindow { min_delay: 0.2, max_delay: 1.2 };
        let mut ledger = FeedbackLedger::new(w, 0.25);
        for _ in 0..8 {
            ledger.show_step();
        }
        // Approve at 2.0 s: weights 0.2, 0.25, 0.25, 0.25, 0.05 on steps 3..=7.
        ledger.signal(2.0, 1.0);
        // Disapprove at 2.1 s: window 0.9..1.9: step 3 0.1, 4-6 0.25, 7 0.15.
        ledger.signal(2.1, -1.0);
        assert_eq!(ledger.signals_received(), 2);
        // At 2.2 s, step 0 (shown until 0.25) closed at 1.45, ..., step 3 (until 1.0) at 2.2.
        let released = ledger.take_final(2.2);
        assert_eq!(released.iter().map(|r| r.0).collect::<Vec<_>>(), vec![0, 1, 2, 3]);
        assert!((released[3].1 - (0.2 - 0.1)).abs() < 1e-12, "{released:?}");
        assert!(released[..3].iter().all(|r| r.1 == 0.0));
        // Nothing more until step 4 closes at 2.45.
        assert!(ledger.take_final(2.4).is_empty());
        let next = ledger.take_final(3.2);
        assert_eq!(next.iter().map(|r| r.0).collect::<Vec<_>>(), vec![4, 5, 6, 7]);
        assert!(next[..3].iter().all(|r| r.1.abs() < 1e-12), "approve and disapprove cancel");
        assert!((next[3].1 - (0.05 - 0.15)).abs() < 1e-12);
    }

    #[test]
    fn an_early_entered_signal_never_changes_a_final_step() {
        let w = CreditWindow::default();
        let mut ledger = FeedbackLedger::new(w, 0.25);
        for _ in 0..40 {
            ledger.show_step();
        }
        let before = ledger.clone().take_final(5.0);
        // A signal at 9 s (in the future of now = 5 s) is entered now.
        ledger.signal(9.0, 1.0);
        assert_eq!(ledger.take_final(5.0), before);
    }
}
