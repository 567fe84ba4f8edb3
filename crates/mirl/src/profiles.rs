//! Preference profiles: what a (simulated) person wants, one weight per
//! fruit type (`docs/spec/personalisation.md`'s profiles).

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use mirl_env::WeightRange;

use crate::streams::Stream;

/// `n` profiles for `types` fruit types, each weight uniform in `range`,
/// drawn from the run seed `seed` by their own stream: pre-training with
/// drawn weights uses other streams, so it never sees these vectors.
pub fn held_out(range: WeightRange, types: usize, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::HeldOutProfiles.seed(seed));
    (0..n)
        .map(|_| {
            (0..types).map(|_| range.low + (range.high - range.low) * rng.random::<f32>()).collect()
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn held_out_profiles_are_seeded_and_in_range() {
        let range = WeightRange { low: -1.0, high: 1.0 };
        let a = held_out(range, 3, 50, 0);
        assert_eq!(a.len(), 50);
        assert!(a.iter().flatten().all(|w| (-1.0..=1.0).contains(w)));
        assert_eq!(a, held_out(range, 3, 50, 0));
        assert_ne!(a, held_out(range, 3, 50, 1));
        // Both signs of every weight turn up.
        assert!((0..3).all(|k| a.iter().any(|p| p[k] > 0.0) && a.iter().any(|p| p[k] < 0.0)));
    }
}
