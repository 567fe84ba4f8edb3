//! The spec's metrics: smoothed learning curves, steps-to-threshold, final
//! performance, collected-fruit distributions and their distance to the
//! intended one.

use serde::{Deserialize, Serialize};

/// Every finished episode of a training phase, in finishing order, with the
/// environment step (over all copies) at which it finished.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeCurve {
    finish_steps: Vec<u64>,
    returns: Vec<f64>,
}

impl EpisodeCurve {
    /// Records an episode that finished by env step `step`.
    pub fn push(&mut self, step: u64, episode_return: f64) {
        self.finish_steps.push(step);
        self.returns.push(episode_return);
    }

    /// Episodes recorded.
    pub fn len(&self) -> usize {
        self.returns.len()
    }

    /// Whether none was recorded.
    pub fn is_empty(&self) -> bool {
        self.returns.is_empty()
    }

    /// The smoothed value after the `n` first episodes: the mean return of
    /// the last `window` of them, defined once `window` have finished.
    pub fn smoothed_after(&self, n: usize, window: usize) -> Option<f64> {
        (window > 0 && n >= window && n <= self.len())
            .then(|| self.returns[n - window..n].iter().sum::<f64>() / window as f64)
    }

    /// The smoothed value at env step `step` (the episodes finished by then).
    pub fn smoothed_at(&self, step: u64, window: usize) -> Option<f64> {
        let n = self.finish_steps.partition_point(|&s| s <= step);
        self.smoothed_after(n, window)
    }

    /// The first env step at which the smoothed return reaches `threshold`.
    ///
    /// The curve at step t is the mean of the last `window` episodes
    /// finished *by t*, so it is looked at only once every episode that
    /// finished at a step is in: with many copies, several episodes end on
    /// the same env step, and the window after only some of them is no
    /// value the curve ever takes. (Episodes that end on one step are in
    /// the order the env hands them over, by copy, where a window's edge
    /// falls among them.)
    pub fn steps_to_threshold(&self, threshold: f64, window: usize) -> Option<u64> {
        if window == 0 || self.len() < window {
            return None;
        }
        let mut sum: f64 = self.returns[..window].iter().sum();
        for n in window..=self.len() {
            if n > window {
                sum += self.returns[n - 1] - self.returns[n - 1 - window];
            }
            let last_of_its_step =
                n == self.len() || self.finish_steps[n] != self.finish_steps[n - 1];
            // Recompute exactly at a crossing so rounding in the running sum
            // never decides it.
            if last_of_its_step
                && sum / window as f64 >= threshold - 1e-9
                && self.smoothed_after(n, window).is_some_and(|v| v >= threshold)
            {
                return Some(self.finish_steps[n - 1]);
            }
        }
        None
    }

    /// The mean return of the episodes finished after env step `from`
    /// (the spec's final performance: the last 10 % of a run).
    pub fn mean_return_after(&self, from: u64) -> Option<f64> {
        self.mean_return_between(from, u64::MAX)
    }

    /// The mean return of the episodes finished after step `from` and by step `to`.
    pub fn mean_return_between(&self, from: u64, to: u64) -> Option<f64> {
        let start = self.finish_steps.partition_point(|&s| s <= from);
        let end = self.finish_steps.partition_point(|&s| s <= to);
        let part = &self.returns[start..end.max(start)];
        (!part.is_empty()).then(|| part.iter().sum::<f64>() / part.len() as f64)
    }
}

/// Shares of each type among all fruits picked (NaN-free: all zero when none was picked).
pub fn distribution(picks: &[u64]) -> Vec<f64> {
    let total: u64 = picks.iter().sum();
    picks.iter().map(|&p| if total == 0 { 0.0 } else { p as f64 / total as f64 }).collect()
}

/// Total-variation distance ½ Σ |p - q|.
pub fn total_variation(p: &[f64], q: &[f64]) -> f64 {
    0.5 * p.iter().zip(q).map(|(a, b)| (a - b).abs()).sum::<f64>()
}

/// The intended distribution of a user's preferences: their shares.
pub fn intended_distribution(preferences: &[f32]) -> Vec<f64> {
    let total: f64 = preferences.iter().map(|&p| f64::from(p.max(0.0))).sum();
    preferences
        .iter()
        .map(|&p| if total > 0.0 { f64::from(p.max(0.0)) / total } else { 0.0 })
        .collect()
}

/// Mean and 95 % confidence half-width (Student's t) of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    /// The sample mean.
    pub mean: f64,
    /// Half-width of the 95 % confidence interval (0 for one value).
    pub half_width: f64,
    /// The sample size.
    pub n: usize,
}

/// Two-sided 97.5 % quantiles of Student's t for 1..=30 degrees of freedom.
const T975: [f64; 30] = [
    12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228, 2.201, 2.179, 2.160,
    2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086, 2.080, 2.074, 2.069, 2.064, 2.060, 2.056,
    2.052, 2.048, 2.045, 2.042,
];

/// The mean of `values` with a 95 % t-interval.
pub fn mean_ci(values: &[f64]) -> Option<MeanCi> {
    let n = values.len();
    if n == 0 {
        return None;
    }
    let mean = values.iter().sum::<f64>() / n as f64;
    if n == 1 {
        return Some(MeanCi { mean, half_width: 0.0, n });
    }
    let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
    let t = T975.get(n - 2).copied().unwrap_or(1.96);
    Some(MeanCi { mean, half_width: t * (var / n as f64).sqrt(), n })
}

/// The type-7 sample quantile `q` of `values` (+∞: not reached; NaN left
/// out): linear between the two nearest order statistics, +∞ where either
/// is +∞ and the weight on it is not zero; NaN for no values.
pub fn quantile(values: &[f64], q: f64) -> f64 {
    let mut sorted: Vec<f64> = values.iter().copied().filter(|v| !v.is_nan()).collect();
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted.sort_by(f64::total_cmp);
    let h = (sorted.len() - 1) as f64 * q.clamp(0.0, 1.0);
    let (lo, hi) = (h.floor() as usize, h.ceil() as usize);
    let frac = h - lo as f64;
    if frac == 0.0 {
        return sorted[lo];
    }
    if sorted[hi].is_infinite() || sorted[lo].is_infinite() {
        return f64::INFINITY;
    }
    sorted[lo] + frac * (sorted[hi] - sorted[lo])
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn smoothing_and_threshold() {
        let mut c = EpisodeCurve::default();
        for i in 0..10 {
            c.push((i + 1) * 10, i as f64);
        }
        assert_eq!(c.smoothed_after(2, 3), None);
        assert_eq!(c.smoothed_after(3, 3), Some(1.0));
        assert_eq!(c.smoothed_at(55, 3), Some(3.0)); // episodes 0..5 -> mean of 2, 3, 4
        // Mean of the last 3 reaches 6 when episodes 5, 6, 7 are in: step 80.
        assert_eq!(c.steps_to_threshold(6.0, 3), Some(80));
        assert_eq!(c.steps_to_threshold(100.0, 3), None);
        assert_eq!(c.mean_return_after(80), Some(8.5));
        assert_eq!(c.mean_return_between(20, 50), Some(3.0));
    }

    #[test]
    fn the_threshold_is_tested_only_once_a_step_s_episodes_are_all_in() {
        // Three episodes end at step 10, four at 20, three at 30. After the
        // first of step 20's the last three are [0, 0, 6], mean 2; but by
        // step 20 all four are in, and the last three are [0, 0, 0].
        let mut c = EpisodeCurve::default();
        let steps = [10, 10, 10, 20, 20, 20, 20, 30, 30, 30];
        let returns = [0.0, 0.0, 0.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        for (s, r) in steps.iter().zip(returns) {
            c.push(*s, r);
        }
        assert_eq!(c.steps_to_threshold(2.0, 3), None);
        assert_eq!(c.smoothed_at(20, 3), Some(0.0));
        // The same episodes with the 6 last of its step do reach it, at 20.
        let mut d = EpisodeCurve::default();
        let returns = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 6.0, 0.0, 0.0, 0.0];
        for (s, r) in steps.iter().zip(returns) {
            d.push(*s, r);
        }
        assert_eq!(d.steps_to_threshold(2.0, 3), Some(20));
    }

    #[test]
    fn distributions_and_distance() {
        let p = distribution(&[514, 273, 213]);
        let q = intended_distribution(&[0.6, 0.3, 0.1]);
        // The paper's figure: TV 0.114.
        assert!((total_variation(&p, &q) - 0.113).abs() < 1e-3);
        assert_eq!(distribution(&[0, 0]), vec![0.0, 0.0]);
    }

    #[test]
    fn confidence_interval() {
        let ci = mean_ci(&[1.0, 2.0, 3.0]).unwrap();
        assert!((ci.mean - 2.0).abs() < 1e-12);
        assert!((ci.half_width - 4.303 * (1.0f64 / 3.0).sqrt()).abs() < 1e-9);
    }
}
