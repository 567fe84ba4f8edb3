//! What a row of the `personalise` study says about its runs: the spec's
//! metrics (`docs/spec/personalisation.md`, "What to report"), each
//! computed one way everywhere.
//!
//! - A run's value after n signals is its checkpoint at n; a run that never
//!   got n signals (its robot stopped picking, or its time ran out) keeps
//!   its last value ([`carried`]).
//! - % of oracle over runs is a ratio of means: every episode's return
//!   over every episode's optimum ([`ratio_of_means`]), so a profile whose
//!   optimum is small weighs no more than its episodes.
//! - Signals to 90 % is *sustained*: the first checkpoint from which every
//!   later one is at 90 % or more ([`sustained_from`]); the first crossing
//!   is reported beside it ([`first_crossing`]).
//! - Medians are interpolated (the sample quantile of Hyndman and Fan's
//!   type 7), "not reached" counting as larger than any number.
//! - Confidence intervals come from a bootstrap over robots (clusters),
//!   then over each drawn robot's runs ([`bootstrap`]): runs of one robot
//!   are not independent of each other.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::experiment::personalise::taught::Checkpoint;

/// The share of the oracle that counts as personalised.
pub const THRESHOLD: f64 = 0.9;

/// Bootstrap resamples per confidence interval.
pub const RESAMPLES: usize = 1000;

/// A run's checkpoint after `n` signals: the one at `n`, or, if the run
/// never got `n` signals, its last one before (its value carried forward).
/// `checkpoints` rise in signals; none before the first.
pub fn carried(checkpoints: &[Checkpoint], n: u64) -> Option<&Checkpoint> {
    checkpoints.iter().take_while(|c| c.signals <= n).last()
}

/// Whether a run got `n` signals (rather than carrying an earlier value).
pub fn reached(checkpoints: &[Checkpoint], n: u64) -> bool {
    checkpoints.iter().any(|c| c.signals >= n)
}

/// The first of `grid` (signal counts, rising) from which the run's value
/// (carried forward past its last checkpoint) stays at `threshold` or above
/// at every later point of the grid; none if its last value is below.
pub fn sustained_from(checkpoints: &[Checkpoint], grid: &[u64], threshold: f64) -> Option<u64> {
    let at = |n: u64| carried(checkpoints, n).and_then(Checkpoint::fraction);
    let mut from = None;
    for &n in grid.iter().rev() {
        if at(n).is_some_and(|f| f >= threshold) {
            from = Some(n);
        } else {
            break;
        }
    }
    from
}

/// The first checkpoint at `threshold` or above, whatever came after.
pub fn first_crossing(checkpoints: &[Checkpoint], threshold: f64) -> Option<u64> {
    checkpoints.iter().find(|c| c.fraction().is_some_and(|f| f >= threshold)).map(|c| c.signals)
}

/// Σ robot's mean returns / Σ oracle's over `points` (each run's episodes
/// are as many, so this is the ratio of the means over all episodes); NaN
/// when the oracle's sum is not positive or nothing is there.
pub fn ratio_of_means<'a>(points: impl IntoIterator<Item = &'a Checkpoint>) -> f64 {
    ratio(points, |c| Some(c.robot_return))
}

/// The planner's ratio of means (told what the robot was told), likewise.
pub fn planner_ratio_of_means<'a>(points: impl IntoIterator<Item = &'a Checkpoint>) -> f64 {
    ratio(points, |c| c.planner_return)
}

fn ratio<'a>(
    points: impl IntoIterator<Item = &'a Checkpoint>,
    numerator: impl Fn(&Checkpoint) -> Option<f64>,
) -> f64 {
    let (mut top, mut bottom) = (0.0, 0.0);
    for c in points {
        match (numerator(c), c.oracle_return) {
            (Some(r), Some(o)) => {
                top += r;
                bottom += o;
            }
            _ => return f64::NAN,
        }
    }
    if bottom > 0.0 { top / bottom } else { f64::NAN }
}

pub use crate::base::metrics::quantile;

/// A statistic with its 95 % bootstrap interval. `None`: undefined, or for
/// signals and minutes, not reached (the statistic was +∞).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Estimate {
    /// The statistic on every run.
    pub value: Option<f64>,
    /// The 2.5th percentile of the bootstrap's.
    pub low: Option<f64>,
    /// The 97.5th percentile.
    pub high: Option<f64>,
}

/// A fraction as a percentage, `—` for none.
pub fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".into(), |v| format!("{:.1}", 100.0 * v))
}

/// A fraction with its interval: `93.1 (91.0–95.2)`.
pub fn pct_ci(e: &Estimate) -> String {
    match e.value {
        None => "—".into(),
        Some(v) => format!("{:.1} ({}–{})", 100.0 * v, pct(e.low), pct(e.high)),
    }
}

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// `statistic` on every item of `clusters` (a robot's runs each), with a
/// 95 % interval from `RESAMPLES` resamples: each draws as many clusters
/// as there are, with replacement, then in each drawn cluster as many of
/// its items as it has, with replacement. `statistic` may return +∞ (not
/// reached: the percentiles count it as the largest) or NaN (undefined:
/// that resample is left out). Seeded: the same clusters give the same
/// interval.
pub fn bootstrap<T>(clusters: &[Vec<T>], seed: u64, statistic: impl Fn(&[&T]) -> f64) -> Estimate {
    let all: Vec<&T> = clusters.iter().flatten().collect();
    let value = statistic(&all);
    let clusters: Vec<&Vec<T>> = clusters.iter().filter(|c| !c.is_empty()).collect();
    if clusters.is_empty() {
        return Estimate { value: None, low: None, high: None };
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut draws = Vec::with_capacity(RESAMPLES);
    let mut sample: Vec<&T> = Vec::with_capacity(all.len());
    for _ in 0..RESAMPLES {
        sample.clear();
        for _ in 0..clusters.len() {
            let cluster = clusters[rng.random_range(0..clusters.len())];
            for _ in 0..cluster.len() {
                sample.push(&cluster[rng.random_range(0..cluster.len())]);
            }
        }
        let v = statistic(&sample);
        if !v.is_nan() {
            draws.push(v);
        }
    }
    let defined = !value.is_nan();
    Estimate {
        value: finite(value),
        low: defined.then(|| finite(quantile(&draws, 0.025))).flatten(),
        high: defined.then(|| finite(quantile(&draws, 0.975))).flatten(),
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A hand-made run: its % of oracle at each checkpoint (oracle 2.0).
    pub(crate) fn run(points: &[(u64, f64)]) -> Vec<Checkpoint> {
        points
            .iter()
            .map(|&(signals, fraction)| Checkpoint {
                signals,
                steps: 10 * signals,
                minutes: signals as f64 / 10.0,
                robot_return: 2.0 * fraction,
                oracle_return: Some(2.0),
                planner_return: Some(1.8),
                distribution: vec![],
                tv_to_oracle: None,
                believed: vec![],
                liked: vec![],
                stop_estimate: None,
            })
            .collect()
    }

    #[test]
    fn signals_to_90_is_where_the_run_stays_and_a_stopped_run_keeps_its_last_value() {
        let grid = [0, 1, 2, 3, 4, 5, 6, 8, 10];
        // Crosses at 2, falls back at 4, stays from 5 on.
        let a = run(&[
            (0, 0.1),
            (1, 0.5),
            (2, 0.92),
            (3, 0.95),
            (4, 0.85),
            (5, 0.9),
            (6, 0.97),
            (8, 0.93),
            (10, 0.91),
        ]);
        assert_eq!(first_crossing(&a, THRESHOLD), Some(2));
        assert_eq!(sustained_from(&a, &grid, THRESHOLD), Some(5));
        // Falls below at the very end: not reached, though it crossed.
        let b = run(&[
            (0, 0.1),
            (1, 0.95),
            (2, 0.95),
            (3, 0.95),
            (4, 0.95),
            (5, 0.95),
            (6, 0.95),
            (8, 0.95),
            (10, 0.89),
        ]);
        assert_eq!(first_crossing(&b, THRESHOLD), Some(1));
        assert_eq!(sustained_from(&b, &grid, THRESHOLD), None);
        // Got only 3 signals (its robot stopped picking): its 3rd-signal
        // value stands for 4, 5, ... 10, and it counts as sustained from 2.
        let c = run(&[(0, 0.2), (1, 0.4), (2, 0.91), (3, 0.94)]);
        assert_eq!(carried(&c, 10).map(|p| p.signals), Some(3));
        assert!(!reached(&c, 4) && reached(&c, 3));
        assert_eq!(sustained_from(&c, &grid, THRESHOLD), Some(2));
        assert!((ratio_of_means(carried(&c, 8)) - 0.94).abs() < 1e-12);
        // ...and one that stopped below keeps that too.
        let d = run(&[(0, 0.2), (1, 0.95), (2, 0.5)]);
        assert_eq!(sustained_from(&d, &grid, THRESHOLD), None);
        assert_eq!(carried(&d, 100).and_then(Checkpoint::fraction), Some(0.5));
    }

    #[test]
    fn the_ratio_of_means_weighs_episodes_not_runs() {
        // Run 1: 0.1 of an optimum of 0.2; run 2: 2.7 of 3.0. The mean of
        // ratios is (0.5 + 0.9) / 2 = 0.7; the ratio of means 2.8 / 3.2.
        let mut one = run(&[(0, 0.5)]);
        one[0].robot_return = 0.1;
        one[0].oracle_return = Some(0.2);
        let mut two = run(&[(0, 0.9)]);
        two[0].robot_return = 2.7;
        two[0].oracle_return = Some(3.0);
        let both = [&one[0], &two[0]];
        assert!((ratio_of_means(both) - 2.8 / 3.2).abs() < 1e-12);
        assert!((planner_ratio_of_means(both) - 3.6 / 3.2).abs() < 1e-12);
        // An undefined oracle makes the ratio undefined, never a number.
        let mut none = run(&[(0, 0.9)]);
        none[0].oracle_return = None;
        assert!(ratio_of_means([&none[0], &two[0]]).is_nan());
        none[0].oracle_return = Some(0.0);
        assert_eq!(none[0].fraction(), None);
    }

    #[test]
    fn medians_interpolate_and_not_reached_is_largest() {
        assert_eq!(quantile(&[4.0, 1.0, 3.0], 0.5), 3.0);
        assert_eq!(quantile(&[1.0, 2.0, 3.0, 4.0], 0.5), 2.5);
        assert_eq!(quantile(&[1.0, 2.0, f64::INFINITY], 0.5), 2.0);
        assert_eq!(quantile(&[1.0, 2.0, f64::INFINITY, f64::INFINITY], 0.5), f64::INFINITY);
        assert_eq!(quantile(&[10.0, 20.0], 0.1), 11.0);
        assert!(quantile(&[], 0.5).is_nan());
    }

    #[test]
    fn the_bootstrap_is_seeded_and_widens_with_few_robots() {
        // Five robots whose runs sit around their own level: the interval
        // of the mean covers the value and is wider than that of the runs
        // as if each were its own robot.
        let clusters: Vec<Vec<f64>> =
            (0..5).map(|r| (0..8).map(|i| r as f64 + 0.01 * i as f64).collect()).collect();
        let mean = |v: &[&f64]| v.iter().copied().sum::<f64>() / v.len() as f64;
        let e = bootstrap(&clusters, 7, mean);
        assert_eq!(e, bootstrap(&clusters, 7, mean));
        let (lo, hi) = (e.low.unwrap(), e.high.unwrap());
        assert!(lo < e.value.unwrap() && e.value.unwrap() < hi, "{e:?}");
        let flat: Vec<Vec<f64>> = clusters.iter().flatten().map(|&v| vec![v]).collect();
        let f = bootstrap(&flat, 7, mean);
        assert!(hi - lo > 1.5 * (f.high.unwrap() - f.low.unwrap()), "{e:?} {f:?}");
        // A statistic that is +∞ in most resamples has no upper bound.
        let never: Vec<Vec<f64>> = vec![vec![1.0, f64::INFINITY, f64::INFINITY]; 3];
        let median = |v: &[&f64]| quantile(&v.iter().map(|x| **x).collect::<Vec<_>>(), 0.5);
        let m = bootstrap(&never, 1, median);
        assert_eq!((m.value, m.high), (None, None));
    }
}
