//! Preference profiles: what a (simulated) person wants, one weight per
//! fruit type (`docs/spec/personalisation.md`'s profiles).

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use mirl_env::WeightRange;

use crate::base::streams::Stream;

/// `n` profiles for `types` fruit types, each weight uniform in `range`,
/// drawn from the run seed `seed` by their own stream: pre-training with
/// drawn weights uses other streams, so it never sees these vectors.
pub fn held_out(range: WeightRange, types: usize, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::HeldOutProfiles.seed(seed));
    (0..n).map(|_| (0..types).map(|_| range.draw(&mut rng)).collect()).collect()
}

/// A type liked "a little": approved by the paper's judge at most this
/// share of the times the favourite is (`w_k <= 0.25 max w`).
pub const LITTLE: f32 = 0.25;

/// And worth at least this share of what every liked type is worth
/// together (`w_k >= 0.1 sum of the positive weights`), so a robot that
/// stops picking it loses a tenth of the optimum or more.
pub const WORTH: f32 = 0.1;

/// Whether profile `w` likes some type a little ([`LITTLE`]) that is worth
/// a tenth of the liked weight or more ([`WORTH`]).
pub fn likes_a_little(w: &[f32]) -> bool {
    let max = w.iter().copied().fold(0.0f32, f32::max);
    let liked: f32 = w.iter().filter(|&&v| v > 0.0).sum();
    w.iter().any(|&v| v > 0.0 && v <= LITTLE * max && v >= WORTH * liked)
}

/// `n` profiles that like some type a little ([`likes_a_little`]): draws
/// of [`held_out`]'s kind, from a stream of their own, kept when they do
/// (about one draw in seven does, in three types on [-1, 1]).
pub fn weak_like(range: WeightRange, types: usize, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::WeakLikeProfiles.seed(seed));
    let mut out = Vec::with_capacity(n);
    // A range or a type count that can never give one stops, short.
    for _ in 0..n.saturating_mul(10_000) {
        if out.len() == n {
            break;
        }
        let w: Vec<f32> = (0..types).map(|_| range.draw(&mut rng)).collect();
        if likes_a_little(&w) {
            out.push(w);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_little_liked_type_is_told_by_hand() {
        // The paper's blueberry: 0.1 <= 0.25 x 0.6, and 0.1 of the 1.0 liked.
        assert!(likes_a_little(&[0.6, 0.3, 0.1]));
        // Liked a little, but worth under a tenth of the liked weight.
        assert!(!likes_a_little(&[0.9, 0.8, 0.1]));
        // Liked, but not a little.
        assert!(!likes_a_little(&[0.6, 0.3, -0.1]));
        assert!(!likes_a_little(&[-0.2, -0.3, -0.1]));
        let range = WeightRange { low: -1.0, high: 1.0 };
        let weak = weak_like(range, 3, 20, 0);
        assert_eq!(weak.len(), 20);
        assert!(weak.iter().all(|w| likes_a_little(w)));
        assert_eq!(weak, weak_like(range, 3, 20, 0));
        assert_ne!(weak[0], held_out(range, 3, 1, 0)[0]);
        // A range of dislikes never gives one, and the draw stops.
        assert!(weak_like(WeightRange { low: -1.0, high: -0.5 }, 3, 2, 0).is_empty());
    }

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
