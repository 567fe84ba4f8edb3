//! The sparse first layer against the dense one (the reference): the same
//! outputs, gradients and updates up to summation order, and its own bits
//! the same on every run.

use mirl::nn::{
    ActorCritic, FirstLayer, FusedMlp, LossWeights, MlpShape, OptimizerConfig, UpdateBatch,
};

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*state >> 11) as f64) / (1u64 << 53) as f64
}

/// Rows like the world's: a block of mostly-one columns (the egocentric
/// border), a block of mostly-zero ones (fruits), and real-valued columns
/// (the task descriptor, now and then exactly 1).
fn observations(obs_len: usize, rows: usize, seed: u64) -> Vec<f32> {
    let mut s = seed;
    let (ones, zeros) = (obs_len / 3, obs_len - obs_len / 6);
    (0..rows * obs_len)
        .map(|i| {
            let k = i % obs_len;
            let u = lcg(&mut s);
            if k < ones {
                f32::from(u < 0.85)
            } else if k < zeros {
                f32::from(u < 0.08)
            } else if u < 0.2 {
                1.0
            } else {
                (u * 2.0 - 1.0) as f32
            }
        })
        .collect()
}

struct Batch {
    obs: Vec<f32>,
    actions: Vec<u8>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

fn batch(obs_len: usize, rows: usize, seed: u64) -> Batch {
    let mut s = seed ^ 7;
    Batch {
        obs: observations(obs_len, rows, seed),
        actions: (0..rows).map(|_| (lcg(&mut s) * 5.0) as u8).collect(),
        advantages: (0..rows).map(|_| (lcg(&mut s) * 2.0 - 1.0) as f32).collect(),
        returns: (0..rows).map(|_| (lcg(&mut s) * 3.0 - 1.0) as f32).collect(),
    }
}

fn as_update(b: &Batch) -> UpdateBatch<'_> {
    UpdateBatch {
        observations: &b.obs,
        actions: &b.actions,
        advantages: &b.advantages,
        returns: &b.returns,
    }
}

/// `|a - b|_2 / |a|_2`.
fn relative(a: &[f32], b: &[f32]) -> f64 {
    assert_eq!(a.len(), b.len());
    let diff: f64 = a.iter().zip(b).map(|(x, y)| f64::from(x - y).powi(2)).sum();
    let norm: f64 = a.iter().map(|x| f64::from(*x).powi(2)).sum();
    (diff / norm).sqrt()
}

fn pair(shape: &MlpShape, seed: u64) -> (FusedMlp, FusedMlp) {
    let dense = FusedMlp::new(shape.clone(), OptimizerConfig::default(), seed).unwrap();
    let mut sparse = dense.clone();
    sparse.set_first_layer(FirstLayer::Sparse);
    assert_eq!(sparse.first_layer(), FirstLayer::Sparse);
    assert_eq!(dense.first_layer(), FirstLayer::Dense);
    (dense, sparse)
}

const WEIGHTS: LossWeights = LossWeights { ent_coef: 0.01, vf_coef: 0.5, max_grad_norm: 0.5 };

#[test]
fn outputs_and_gradients_are_the_dense_ones() {
    // Widths of a whole block (64), a block and a tail (80), and under one (2 x 20).
    for (hidden, rows, seed) in [(vec![32, 16], 80, 1), (vec![40], 33, 2), (vec![20, 20], 5, 3)] {
        let shape = MlpShape { obs_len: 90, hidden, actions: 5 };
        let (mut dense, mut sparse) = pair(&shape, seed);
        let b = batch(shape.obs_len, rows, seed);
        let (dl, dv) = dense.forward(&b.obs);
        let (dl, dv) = (dl.to_vec(), dv.to_vec());
        let (sl, sv) = sparse.forward(&b.obs);
        assert!(relative(&dl, sl) < 1e-5, "logits {}", relative(&dl, sl));
        assert!(relative(&dv, sv) < 1e-5, "values {}", relative(&dv, sv));
        let ds = dense.compute_gradients(&as_update(&b), &WEIGHTS);
        let ss = sparse.compute_gradients(&as_update(&b), &WEIGHTS);
        let g = relative(dense.gradients(), sparse.gradients());
        assert!(g < 1e-5, "gradients differ by {g:e}");
        assert!((ds.grad_norm - ss.grad_norm).abs() <= 1e-5 * ds.grad_norm);
        // The dense and sparse sums really are different sums (else this
        // test would not see the sparse path at all).
        assert_ne!(dense.gradients(), sparse.gradients());
    }
}

#[test]
fn updates_stay_together_and_each_path_repeats_bit_for_bit() {
    let shape = MlpShape { obs_len: 120, hidden: vec![64, 64], actions: 5 };
    let (mut dense, mut sparse) = pair(&shape, 5);
    let mut again = sparse.clone();
    for round in 0..30 {
        let b = batch(shape.obs_len, 80, 100 + round);
        // The sparse net learns from its rollout's kept activations, as A2C does.
        for t in 0..5 {
            let rows = &b.obs[t * 16 * 120..(t + 1) * 16 * 120];
            sparse.forward_step(t, rows);
            again.forward_step(t, rows);
        }
        dense.update(&as_update(&b), &WEIGHTS, 1e-3);
        sparse.update_rollout(&as_update(&b), &WEIGHTS, 1e-3);
        again.update_rollout(&as_update(&b), &WEIGHTS, 1e-3);
    }
    let start = FusedMlp::new(shape.clone(), OptimizerConfig::default(), 5).unwrap();
    let moved = relative(start.parameters(), dense.parameters());
    let apart = relative(dense.parameters(), sparse.parameters());
    assert!(moved > 1e-3, "30 updates moved the parameters by {moved:e}");
    assert!(apart < 1e-4 * moved.max(1.0), "dense and sparse are {apart:e} apart");
    assert_eq!(sparse.parameters(), again.parameters(), "the sparse path is deterministic");
}

#[test]
fn the_values_alone_are_the_forward_passs_values_bit_for_bit() {
    // Each first layer, widths of whole and partial blocks, one row and many.
    for (hidden, rows, seed) in [(vec![64, 64], 16, 11), (vec![40], 3, 12), (vec![20, 20], 1, 13)] {
        let shape = MlpShape { obs_len: 90, hidden, actions: 5 };
        let (dense, sparse) = pair(&shape, seed);
        for mut net in [dense, sparse] {
            let b = batch(shape.obs_len, rows, seed);
            let full: Vec<u32> = net.forward(&b.obs).1.iter().map(|v| v.to_bits()).collect();
            // A different batch first, so that nothing is left over from it.
            let other = batch(shape.obs_len, rows + 2, seed + 100);
            net.forward(&other.obs);
            let alone: Vec<u32> = net.values(&b.obs).iter().map(|v| v.to_bits()).collect();
            assert_eq!(alone, full, "{:?}, {rows} rows", net.first_layer());
            assert!(alone.iter().any(|&v| v != 0));
        }
    }
}
