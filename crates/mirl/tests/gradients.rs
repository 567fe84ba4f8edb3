//! The fused network's analytic gradients against an independent reference:
//! a naive f64 implementation of the same network and A2C loss, written from
//! the named tensors, differentiated by central finite differences.

use mirl::nn::{
    ActorCritic, FirstLayer, FusedMlp, LossWeights, MlpShape, OptimizerConfig, Tensor, UpdateBatch,
};

struct Batch {
    obs: Vec<f32>,
    actions: Vec<u8>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
}

fn lcg(state: &mut u64) -> f64 {
    *state = state.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
    ((*state >> 11) as f64) / (1u64 << 53) as f64
}

fn batch(shape: &MlpShape, rows: usize, seed: u64) -> Batch {
    let mut s = seed;
    Batch {
        // Sparse 0/1 observations like the world's, plus a few fractional entries.
        obs: (0..rows * shape.obs_len)
            .map(|i| {
                if lcg(&mut s) < 0.3 {
                    1.0
                } else if i % 7 == 0 {
                    0.25
                } else {
                    0.0
                }
            })
            .collect(),
        actions: (0..rows).map(|_| (lcg(&mut s) * shape.actions as f64) as u8).collect(),
        advantages: (0..rows).map(|_| (lcg(&mut s) * 2.0 - 1.0) as f32).collect(),
        returns: (0..rows).map(|_| (lcg(&mut s) * 3.0 - 1.0) as f32).collect(),
    }
}

fn get<'a>(tensors: &'a [Tensor], name: &str) -> &'a Tensor {
    tensors.iter().find(|t| t.name == name).unwrap()
}

/// y = x W + b for one row, in f64.
fn dense(x: &[f64], w: &Tensor, b: &Tensor) -> Vec<f64> {
    let (fan_in, fan_out) = (w.shape[0], w.shape[1]);
    assert_eq!(x.len(), fan_in);
    (0..fan_out)
        .map(|j| {
            f64::from(b.data[j])
                + (0..fan_in).map(|i| x[i] * f64::from(w.data[i * fan_out + j])).sum::<f64>()
        })
        .collect()
}

fn branch(x: &[f64], tensors: &[Tensor], prefix: &str, layers: usize) -> Vec<f64> {
    let mut h: Vec<f64> = x.to_vec();
    for l in 0..=layers {
        let w = get(tensors, &format!("{prefix}.{l}.weight"));
        let b = get(tensors, &format!("{prefix}.{l}.bias"));
        h = dense(&h, w, b);
        if l < layers {
            h.iter_mut().for_each(|v| *v = v.tanh());
        }
    }
    h
}

/// The A2C loss of SB3 in f64: policy + ent_coef * (-entropy) + vf_coef * value loss.
fn reference_loss(tensors: &[Tensor], shape: &MlpShape, b: &Batch, w: &LossWeights) -> f64 {
    let rows = b.actions.len();
    let layers = shape.hidden.len();
    let mut total = 0.0;
    for r in 0..rows {
        let x: Vec<f64> = b.obs[r * shape.obs_len..(r + 1) * shape.obs_len]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let logits = branch(&x, tensors, "actor", layers);
        let value = branch(&x, tensors, "critic", layers)[0];
        let max = logits.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let lse = max + logits.iter().map(|z| (z - max).exp()).sum::<f64>().ln();
        let logp: Vec<f64> = logits.iter().map(|z| z - lse).collect();
        let entropy: f64 = -logp.iter().map(|l| l.exp() * l).sum::<f64>();
        let a = b.actions[r] as usize;
        total += -f64::from(b.advantages[r]) * logp[a];
        total += f64::from(w.ent_coef) * -entropy;
        total += f64::from(w.vf_coef) * (f64::from(b.returns[r]) - value).powi(2);
    }
    total / rows as f64
}

fn check(shape: MlpShape, weights: LossWeights, seed: u64) {
    check_with(shape, weights, seed, FirstLayer::Dense);
}

fn check_with(shape: MlpShape, weights: LossWeights, seed: u64, first_layer: FirstLayer) {
    let mut net = FusedMlp::new(shape.clone(), OptimizerConfig::default(), seed).unwrap();
    net.set_first_layer(first_layer);
    // Larger random biases than the init gives, so every path carries gradient.
    let mut s = seed ^ 99;
    let params: Vec<f32> =
        net.parameters().iter().map(|p| p + (lcg(&mut s) as f32 - 0.5) * 0.4).collect();
    net.set_parameters(&params);
    let b = batch(&shape, 9, seed);
    let ub = UpdateBatch {
        observations: &b.obs,
        actions: &b.actions,
        advantages: &b.advantages,
        returns: &b.returns,
    };
    let stats = net.compute_gradients(&ub, &weights);

    // Forward agrees with the reference too.
    let tensors = net.tensors();
    let (logits, values) = net.forward(&b.obs);
    for r in 0..9 {
        let x: Vec<f64> = b.obs[r * shape.obs_len..(r + 1) * shape.obs_len]
            .iter()
            .map(|&v| f64::from(v))
            .collect();
        let reference = branch(&x, &tensors, "actor", shape.hidden.len());
        for (j, want) in reference.iter().enumerate() {
            assert!((f64::from(logits[r * shape.actions + j]) - want).abs() < 1e-5);
        }
        let v = branch(&x, &tensors, "critic", shape.hidden.len())[0];
        assert!((f64::from(values[r]) - v).abs() < 1e-5);
    }

    // The analytic gradient, laid out as named tensors.
    let mut grad_net = net.clone();
    grad_net.set_parameters(net.gradients());
    let grads = grad_net.tensors();
    let loss0 = reference_loss(&tensors, &shape, &b, &weights);
    let expected_stats_loss = f64::from(stats.policy_loss)
        - f64::from(weights.ent_coef) * f64::from(stats.entropy)
        + f64::from(weights.vf_coef) * f64::from(stats.value_loss);
    assert!(
        (loss0 - expected_stats_loss).abs() < 1e-4,
        "loss {loss0} vs stats {expected_stats_loss}"
    );

    let h = 1e-3f32;
    let mut checked = 0;
    let mut worst = 0.0f64;
    for (ti, tensor) in tensors.iter().enumerate() {
        for k in 0..tensor.data.len() {
            let mut plus = tensors.clone();
            plus[ti].data[k] += h;
            let mut minus = tensors.clone();
            minus[ti].data[k] -= h;
            let step = f64::from(plus[ti].data[k]) - f64::from(minus[ti].data[k]);
            let numeric = (reference_loss(&plus, &shape, &b, &weights)
                - reference_loss(&minus, &shape, &b, &weights))
                / step;
            let analytic = f64::from(grads[ti].data[k]);
            let err = (numeric - analytic).abs() / (1e-2 + numeric.abs().max(analytic.abs()));
            worst = worst.max(err);
            assert!(
                err < 2e-3,
                "{}[{k}]: analytic {analytic:.6e} vs numeric {numeric:.6e}",
                tensor.name
            );
            checked += 1;
        }
    }
    assert_eq!(checked, net.parameter_count(), "every parameter was checked");
    eprintln!("checked {checked} parameters, worst relative error {worst:.2e}");
}

#[test]
fn gradients_match_finite_differences_sb3_loss() {
    let shape = MlpShape { obs_len: 7, hidden: vec![6, 5], actions: 5 };
    check(shape, LossWeights { ent_coef: 0.0, vf_coef: 0.5, max_grad_norm: 0.5 }, 1);
}

#[test]
fn the_sparse_first_layer_matches_finite_differences_too() {
    let weights = LossWeights { ent_coef: 0.05, vf_coef: 0.5, max_grad_norm: 0.5 };
    check_with(
        MlpShape { obs_len: 9, hidden: vec![6, 5], actions: 5 },
        weights,
        4,
        FirstLayer::Sparse,
    );
}

#[test]
fn gradients_match_with_entropy_bonus_and_other_depths() {
    let weights = LossWeights { ent_coef: 0.05, vf_coef: 0.25, max_grad_norm: 0.5 };
    check(MlpShape { obs_len: 5, hidden: vec![4], actions: 3 }, weights, 2);
    check(MlpShape { obs_len: 6, hidden: vec![5, 4, 3], actions: 4 }, weights, 3);
}

#[test]
fn tensors_round_trip_and_mismatches_are_named() {
    let shape = MlpShape { obs_len: 6, hidden: vec![4, 4], actions: 5 };
    let a = FusedMlp::new(shape.clone(), OptimizerConfig::default(), 1).unwrap();
    let mut b = FusedMlp::new(shape, OptimizerConfig::default(), 2).unwrap();
    assert_ne!(a.parameters(), b.parameters());
    b.load_tensors(&a.tensors()).unwrap();
    assert_eq!(a.parameters(), b.parameters());
    let mut wrong = a.tensors();
    wrong[0].shape = vec![7, 4];
    wrong[0].data.push(0.0);
    let err = b.load_tensors(&wrong).unwrap_err();
    assert!(err.contains("actor.0.weight") && err.contains("[7, 4]"), "{err}");
    let mut missing = a.tensors();
    missing.pop();
    assert!(b.load_tensors(&missing).unwrap_err().contains("missing"));
}

#[test]
fn orthogonal_init_follows_sb3_gains() {
    let shape = MlpShape { obs_len: 259, hidden: vec![64, 64], actions: 5 };
    let net = FusedMlp::new(shape, OptimizerConfig::default(), 0).unwrap();
    let t = net.tensors();
    // A fan_in x fan_out orthogonal matrix with fan_in >= fan_out has columns of norm = gain.
    let column_norm = |name: &str| {
        let w = get(&t, name);
        let (fi, fo) = (w.shape[0], w.shape[1]);
        ((0..fi).map(|i| f64::from(w.data[i * fo]).powi(2)).sum::<f64>()).sqrt()
    };
    assert!((column_norm("actor.0.weight") - 2f64.sqrt()).abs() < 1e-4);
    assert!((column_norm("critic.1.weight") - 2f64.sqrt()).abs() < 1e-4);
    assert!((column_norm("actor.2.weight") - 0.01).abs() < 1e-6);
    assert!((column_norm("critic.2.weight") - 1.0).abs() < 1e-5);
    assert!(get(&t, "actor.0.bias").data.iter().all(|&b| b == 0.0));
}

#[test]
fn an_update_from_the_rollout_cache_equals_a_plain_update() {
    let shape = MlpShape { obs_len: 12, hidden: vec![8, 6], actions: 5 };
    let weights = LossWeights { ent_coef: 0.01, vf_coef: 0.5, max_grad_norm: 0.5 };
    let b = batch(&shape, 12, 5); // 4 steps of 3 copies
    let ub = UpdateBatch {
        observations: &b.obs,
        actions: &b.actions,
        advantages: &b.advantages,
        returns: &b.returns,
    };
    let mut plain = FusedMlp::new(shape.clone(), OptimizerConfig::default(), 9).unwrap();
    let mut cached = plain.clone();
    let mut interrupted = plain.clone();
    for round in 0..3 {
        let plain_stats = plain.update(&ub, &weights, 1e-2);
        for t in 0..4 {
            let rows = &b.obs[t * 3 * 12..(t + 1) * 3 * 12];
            let via_step: Vec<f32> = cached.forward_step(t, rows).0.to_vec();
            // Unrelated forward passes between steps (bootstraps) do not disturb the cache.
            cached.forward(&b.obs[..12]);
            assert_eq!(via_step.len(), 15);
            // Steps out of order make the cache fall back to a full forward pass.
            interrupted.forward_step(if t == 2 { 3 } else { t }, rows);
        }
        let cached_stats = cached.update_rollout(&ub, &weights, 1e-2);
        let interrupted_stats = interrupted.update_rollout(&ub, &weights, 1e-2);
        assert_eq!(plain_stats, cached_stats, "round {round}");
        assert_eq!(plain_stats, interrupted_stats, "round {round}");
        assert_eq!(plain.parameters(), cached.parameters(), "round {round}");
        assert_eq!(plain.parameters(), interrupted.parameters(), "round {round}");
    }
}
