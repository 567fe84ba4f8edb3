//! How a robot chooses its action from its network's outputs: sampling a
//! softmax (at a temperature) with one uniform draw, or the best action.
//! A2C, Deep TAMER, evaluation and live sessions all act through here
//! (a session's robot, of either kind, through `robot::Policy`).

use rand::Rng;

/// A uniform draw in [0, 1) with 24 random bits, as action sampling uses it.
pub fn uniform_f32(rng: &mut impl Rng) -> f32 {
    (rng.next_u32() >> 8) as f32 * (1.0 / (1u32 << 24) as f32)
}

/// Samples an action from logits with one uniform draw (inverse CDF).
pub fn sample_action(logits: &[f32], uniform: f32) -> usize {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    // The exponentials once, where they fit on the stack (the same values
    // either way: `exp` of the same argument).
    const SMALL: usize = 16;
    let mut kept = [0.0f32; SMALL];
    let small = logits.len() <= SMALL;
    if small {
        for (e, z) in kept.iter_mut().zip(logits) {
            *e = (z - max).exp();
        }
    }
    let weight = |j: usize| if small { kept[j] } else { (logits[j] - max).exp() };
    let total: f32 = (0..logits.len()).map(weight).sum();
    let target = uniform * total;
    let mut acc = 0.0;
    for j in 0..logits.len() {
        acc += weight(j);
        if target < acc {
            return j;
        }
    }
    logits.len() - 1
}

/// The most probable action (the first on ties).
pub fn greedy_action(logits: &[f32]) -> usize {
    let mut best = 0;
    for (j, &z) in logits.iter().enumerate() {
        if z > logits[best] {
            best = j;
        }
    }
    best
}

/// An action from `outputs` at `temperature`: the best one at 0, a sample
/// of the softmax of `outputs / temperature` otherwise (one uniform draw).
/// The outputs are shifted by their maximum before the division, so a tiny
/// temperature cannot overflow them: it tends to the best action.
/// `scratch` holds the scaled outputs between calls.
pub fn act(outputs: &[f32], temperature: f32, rng: &mut impl Rng, scratch: &mut Vec<f32>) -> usize {
    if temperature == 0.0 {
        return greedy_action(outputs);
    }
    let u = uniform_f32(rng);
    if temperature == 1.0 {
        return sample_action(outputs, u);
    }
    let max = outputs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    scratch.clear();
    scratch.extend(outputs.iter().map(|v| (v - max) / temperature));
    sample_action(scratch, u)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn sampling_follows_the_softmax() {
        let logits = [0.0, (3.0f32).ln(), f32::NEG_INFINITY];
        // p = [0.25, 0.75, 0]
        assert_eq!(sample_action(&logits, 0.0), 0);
        assert_eq!(sample_action(&logits, 0.24), 0);
        assert_eq!(sample_action(&logits, 0.26), 1);
        assert_eq!(sample_action(&logits, 0.999), 1);
        assert_eq!(greedy_action(&logits), 1);
        assert_eq!(greedy_action(&[1.0, 1.0]), 0);
    }

    #[test]
    fn a_tiny_temperature_acts_greedily_instead_of_overflowing() {
        // H / 1e-38 overflows to infinity: the softmax of infinities is NaN,
        // and the inverse CDF then fell through to the last action.
        let outputs = [0.5, 2.0, 1.0, -1.0, 0.0];
        let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(3);
        let mut scratch = Vec::new();
        for _ in 0..100 {
            assert_eq!(act(&outputs, 1e-38, &mut rng, &mut scratch), 1);
        }
        assert_eq!(act(&outputs, 0.0, &mut rng, &mut scratch), 1);
    }
}
