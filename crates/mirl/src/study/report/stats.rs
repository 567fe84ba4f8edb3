//! The statistics of a study's report, by hand (small, and each tested
//! against a case computed by hand): a mean, Spearman's rank correlation
//! with ties, a permutation test and Hedges' g.

use rand::seq::SliceRandom;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// The mean (NaN when empty).
pub fn mean(values: &[f64]) -> f64 {
    values.iter().sum::<f64>() / values.len() as f64
}

/// Ranks from 1, ties sharing the mean of the ranks they span.
fn ranks(values: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..values.len()).collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut ranks = vec![0.0; values.len()];
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && values[order[j + 1]] == values[order[i]] {
            j += 1;
        }
        let rank = (i + j) as f64 / 2.0 + 1.0;
        for &k in &order[i..=j] {
            ranks[k] = rank;
        }
        i = j + 1;
    }
    ranks
}

/// Spearman's rank correlation of `a` and `b` (the Pearson correlation of
/// their ranks, ties by average ranks); none when they differ in length,
/// have fewer than two values, or either is constant.
pub fn rank_correlation(a: &[f64], b: &[f64]) -> Option<f64> {
    if a.len() != b.len() || a.len() < 2 {
        return None;
    }
    let (ra, rb) = (ranks(a), ranks(b));
    let (ma, mb) = (mean(&ra), mean(&rb));
    let cov: f64 = ra.iter().zip(&rb).map(|(x, y)| (x - ma) * (y - mb)).sum();
    let va: f64 = ra.iter().map(|x| (x - ma).powi(2)).sum();
    let vb: f64 = rb.iter().map(|y| (y - mb).powi(2)).sum();
    (va > 0.0 && vb > 0.0).then(|| cov / (va * vb).sqrt())
}

/// The two-sided permutation test of mean(a) - mean(b): over
/// `permutations` random relabellings of the pooled values (seeded), the
/// share whose difference is at least as large in size, counting the
/// observed labelling once: (1 + as large) / (1 + permutations).
pub fn permutation_p(a: &[f64], b: &[f64], permutations: usize, seed: u64) -> f64 {
    let observed = (mean(a) - mean(b)).abs();
    let mut pooled: Vec<f64> = a.iter().chain(b).copied().collect();
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut as_large = 0usize;
    for _ in 0..permutations {
        pooled.shuffle(&mut rng);
        let (x, y) = pooled.split_at(a.len());
        // A tolerance for the float sums of the same values in another order.
        if (mean(x) - mean(y)).abs() >= observed - 1e-12 {
            as_large += 1;
        }
    }
    (1 + as_large) as f64 / (1 + permutations) as f64
}

/// Hedges' g of a against b: the difference of means over the pooled
/// standard deviation, times the small-sample correction 1 - 3 / (4 (n_a
/// + n_b) - 9); none with fewer than two values a side or no spread.
pub fn hedges_g(a: &[f64], b: &[f64]) -> Option<f64> {
    let (na, nb) = (a.len() as f64, b.len() as f64);
    if a.len() < 2 || b.len() < 2 {
        return None;
    }
    let (ma, mb) = (mean(a), mean(b));
    let ss = |xs: &[f64], m: f64| xs.iter().map(|x| (x - m).powi(2)).sum::<f64>();
    let pooled = ((ss(a, ma) + ss(b, mb)) / (na + nb - 2.0)).sqrt();
    if pooled <= 0.0 {
        return None;
    }
    let correction = 1.0 - 3.0 / (4.0 * (na + nb) - 9.0);
    Some((ma - mb) / pooled * correction)
}

/// Power by resampling: for each size n of `sizes`, the share of `trials`
/// simulated studies (n participants per condition, drawn with
/// replacement from `a` and from `b`) whose permutation test
/// (`permutations` relabellings) finds p at most `alpha`. Seeded.
pub fn power_curve(
    a: &[f64],
    b: &[f64],
    sizes: &[usize],
    alpha: f64,
    trials: usize,
    permutations: usize,
    seed: u64,
) -> Vec<(usize, f64)> {
    if a.is_empty() || b.is_empty() {
        return Vec::new();
    }
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    sizes
        .iter()
        .map(|&n| {
            let mut detected = 0;
            for _ in 0..trials {
                let draw = |xs: &[f64], rng: &mut Pcg64Mcg| -> Vec<f64> {
                    (0..n).map(|_| xs[rng.random_range(0..xs.len())]).collect()
                };
                let (x, y) = (draw(a, &mut rng), draw(b, &mut rng));
                let test_seed = rng.random::<u64>();
                if permutation_p(&x, &y, permutations, test_seed) <= alpha {
                    detected += 1;
                }
            }
            (n, detected as f64 / trials as f64)
        })
        .collect()
}

/// The fewest participants per condition whose power reaches `target`
/// on `curve` (none when no size of it does).
pub fn participants_for(curve: &[(usize, f64)], target: f64) -> Option<usize> {
    curve.iter().find(|(_, power)| *power >= target).map(|(n, _)| *n)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ranks_share_ties_and_the_correlation_is_the_hand_computed_one() {
        assert_eq!(ranks(&[0.5, -1.0, 0.5, 1.0]), [2.5, 1.0, 2.5, 4.0]);
        // Perfect agreement, reversal, and a constant side.
        assert_eq!(rank_correlation(&[0.1, 0.2, 0.9], &[-1.0, 0.0, 1.0]), Some(1.0));
        assert_eq!(rank_correlation(&[0.1, 0.2, 0.9], &[1.0, 0.0, -1.0]), Some(-1.0));
        assert_eq!(rank_correlation(&[0.1, 0.2, 0.9], &[0.5, 0.5, 0.5]), None);
        assert_eq!(rank_correlation(&[0.1], &[0.5]), None);
        // With a tie: ranks (1, 2, 3) against (1.5, 1.5, 3): cov 1.5,
        // variances 2 and 1.5, so 1.5 / sqrt(3) = 0.866.
        let r = rank_correlation(&[0.1, 0.2, 0.9], &[0.0, 0.0, 1.0]).unwrap();
        assert!((r - 1.5 / 3f64.sqrt()).abs() < 1e-12, "{r}");
    }

    #[test]
    fn the_permutation_test_finds_a_clear_difference_and_not_a_null_one() {
        // Every relabelling of (1, 2) against (3, 4) but the observed and
        // its mirror has a smaller difference: p -> 2/6 of the 6 splits.
        let p = permutation_p(&[1.0, 2.0], &[3.0, 4.0], 20_000, 7);
        assert!((p - 1.0 / 3.0).abs() < 0.02, "{p}");
        let same = permutation_p(&[1.0, 2.0, 3.0], &[1.0, 2.0, 3.0], 2_000, 7);
        assert!(same > 0.99, "{same}");
        let clear: Vec<f64> = (0..10).map(f64::from).collect();
        let far: Vec<f64> = (0..10).map(|i| f64::from(i) + 100.0).collect();
        let p = permutation_p(&clear, &far, 5_000, 1);
        assert!((p - 1.0 / 5_001.0).abs() < 1e-12, "no relabelling is as extreme: {p}");
        assert_eq!(permutation_p(&clear, &far, 5_000, 1), p, "seeded");
    }

    #[test]
    fn power_grows_with_participants_and_a_null_difference_stays_near_alpha() {
        // Conditions 0.5 apart with sd about 0.3: a few participants miss
        // it, many find it.
        let a: Vec<f64> = (0..10).map(|i| 0.3 + 0.06 * f64::from(i)).collect();
        let b: Vec<f64> = a.iter().map(|x| x + 0.25).collect();
        let sizes = [2, 4, 8, 16, 32];
        let curve = power_curve(&a, &b, &sizes, 0.05, 200, 199, 3);
        assert_eq!(curve.len(), 5);
        assert!(curve[0].1 < 0.2, "{curve:?}");
        assert!(curve[4].1 > 0.95, "{curve:?}");
        assert!(curve.windows(2).all(|w| w[1].1 >= w[0].1 - 0.08), "{curve:?}");
        let n = participants_for(&curve, 0.8).unwrap();
        assert!((4..=32).contains(&n), "{n} {curve:?}");
        // No difference: about alpha of the studies find one.
        let null = power_curve(&a, &a, &[16], 0.05, 400, 199, 4);
        assert!(null[0].1 < 0.12, "{null:?}");
        assert_eq!(participants_for(&null, 0.8), None);
    }

    #[test]
    fn hedges_g_is_the_hand_computed_one() {
        // Means 2 and 4, each sd 1 (pooled 1): d = -2; J = 1 - 3/(4*6-9) = 0.8.
        let g = hedges_g(&[1.0, 2.0, 3.0], &[3.0, 4.0, 5.0]).unwrap();
        assert!((g - (-2.0 * 0.8)).abs() < 1e-12, "{g}");
        assert_eq!(hedges_g(&[1.0], &[2.0, 3.0]), None);
        assert_eq!(hedges_g(&[1.0, 1.0], &[1.0, 1.0]), None);
    }
}
