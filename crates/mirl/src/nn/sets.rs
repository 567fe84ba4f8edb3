//! A network over a set of entities (Deep Sets; Zaheer et al. 2017): each
//! entity goes through the same small MLP φ, the results are summed, and
//! the sum, beside a context vector, goes through a second MLP ρ to the
//! action logits and a state value. Its input size is the entity's and
//! the context's, whatever the number of entities: so a robot of it acts
//! in a world of any size with any number of fruit types
//! (`mirl_env::entities`).
//!
//! Plain loops, f32, one flat parameter vector (for [`super::Optimizer`]);
//! the backward pass is analytic and checked against finite differences.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// The sizes of a set network.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SetShape {
    /// Numbers per entity.
    pub entity: usize,
    /// Numbers of the context (beside the pooled entities).
    pub context: usize,
    /// φ's layer widths (the last is the pooled size); at least one.
    pub phi: Vec<usize>,
    /// ρ's hidden widths.
    pub rho: Vec<usize>,
    /// Action logits (the value is one more output).
    pub actions: usize,
    /// Pool by the sum and the maximum (each of φ's outputs over the
    /// entities, side by side), not by the sum alone: a maximum can single
    /// out the one fruit to go for, which a sum blurs.
    pub max_pool: bool,
}

/// One dense layer: where its weights (`out x inp`, row-major) and biases sit.
#[derive(Debug, Clone, Copy)]
struct Dense {
    inp: usize,
    out: usize,
    w: usize,
    b: usize,
}

/// A Deep Sets actor-critic.
#[derive(Debug, Clone)]
pub struct SetNet {
    shape: SetShape,
    phi: Vec<Dense>,
    rho: Vec<Dense>,
    /// Every weight and bias.
    pub params: Vec<f32>,
}

/// What a forward pass keeps for its backward pass.
#[derive(Debug, Clone, Default)]
pub struct SetCache {
    /// Per entity, φ's activations layer by layer (input first).
    phi: Vec<Vec<Vec<f32>>>,
    /// ρ's activations layer by layer (its input first: pooled ++ context).
    rho: Vec<Vec<f32>>,
    /// Per pooled output, the entity whose value is the maximum (max pooling).
    argmax: Vec<Option<usize>>,
    /// The outputs: logits then the value.
    pub out: Vec<f32>,
}

impl SetNet {
    /// A network of `shape`, weights drawn from `seed` (uniform in
    /// ±sqrt(6 / (in + out)), biases 0; the output layer's weights a tenth
    /// of that, so the first policy is near uniform).
    pub fn new(shape: SetShape, seed: u64) -> Self {
        assert!(!shape.phi.is_empty(), "phi needs a layer");
        let mut offset = 0;
        let mut layer = |inp: usize, out: usize| {
            let d = Dense { inp, out, w: offset, b: offset + inp * out };
            offset += inp * out + out;
            d
        };
        let mut phi = Vec::new();
        let mut inp = shape.entity;
        for &w in &shape.phi {
            phi.push(layer(inp, w));
            inp = w;
        }
        let mut rho = Vec::new();
        let pooled = shape.phi[shape.phi.len() - 1] * if shape.max_pool { 2 } else { 1 };
        let mut inp = pooled + shape.context;
        for &w in &shape.rho {
            rho.push(layer(inp, w));
            inp = w;
        }
        rho.push(layer(inp, shape.actions + 1));
        let mut params = vec![0.0; offset];
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let last = rho.len() - 1;
        for (i, d) in phi.iter().chain(&rho).enumerate() {
            let scale = (6.0 / (d.inp + d.out) as f32).sqrt()
                * if i == phi.len() + last { 0.1 } else { 1.0 };
            for p in &mut params[d.w..d.w + d.inp * d.out] {
                *p = scale * (2.0 * rng.random::<f32>() - 1.0);
            }
        }
        Self { shape, phi, rho, params }
    }

    /// Its sizes.
    pub fn shape(&self) -> &SetShape {
        &self.shape
    }

    /// The logits and the value of `entities` (`entity` numbers each, one
    /// after another) beside `context`; `cache` keeps what the backward
    /// pass needs.
    pub fn forward(
        &self,
        entities: &[f32],
        context: &[f32],
        cache: &mut SetCache,
    ) -> (Vec<f32>, f32) {
        let e = self.shape.entity;
        debug_assert_eq!(entities.len() % e, 0);
        debug_assert_eq!(context.len(), self.shape.context);
        let pooled_len = self.shape.phi[self.shape.phi.len() - 1];
        let mut pooled = vec![0.0f32; pooled_len];
        let mut max = vec![0.0f32; pooled_len];
        cache.argmax.clear();
        cache.argmax.resize(pooled_len, None);
        cache.phi.clear();
        for (n, entity) in entities.chunks_exact(e).enumerate() {
            let mut acts = vec![entity.to_vec()];
            for d in &self.phi {
                let next =
                    dense_relu(&self.params, d, acts.last().map_or(&[][..], Vec::as_slice), true);
                acts.push(next);
            }
            let out = acts.last().map_or(&[][..], Vec::as_slice);
            for (j, &v) in out.iter().enumerate() {
                pooled[j] += v;
                // With no entity the maximum is 0, as φ's ReLU outputs' floor.
                if cache.argmax[j].is_none() || v > max[j] {
                    max[j] = v;
                    cache.argmax[j] = Some(n);
                }
            }
            cache.phi.push(acts);
        }
        if self.shape.max_pool {
            pooled.extend_from_slice(&max);
        }
        let mut input = pooled;
        input.extend_from_slice(context);
        cache.rho = vec![input];
        let last = self.rho.len() - 1;
        for (i, d) in self.rho.iter().enumerate() {
            let next = dense_relu(&self.params, d, &cache.rho[cache.rho.len() - 1], i < last);
            cache.rho.push(next);
        }
        let out = cache.rho.pop().unwrap_or_default();
        cache.out.clone_from(&out);
        let actions = self.shape.actions;
        (out[..actions].to_vec(), out[actions])
    }

    /// Adds to `grads` the gradient of a loss whose derivative with
    /// respect to the outputs (logits then value) is `d_out`, through the
    /// forward pass `cache` recorded.
    pub fn backward(&self, cache: &SetCache, d_out: &[f32], grads: &mut [f32]) {
        debug_assert_eq!(grads.len(), self.params.len());
        // ρ, from the top: cache.rho holds each layer's input.
        let mut delta = d_out.to_vec();
        for (i, d) in self.rho.iter().enumerate().rev() {
            let input = &cache.rho[i];
            delta = dense_back(&self.params, d, input, &delta, grads);
            if i > 0 {
                // Through the ReLU that made `input`.
                for (g, &a) in delta.iter_mut().zip(input) {
                    if a <= 0.0 {
                        *g = 0.0;
                    }
                }
            }
        }
        // The pooled part of ρ's input: each entity's φ output got all of
        // the sum's gradient, and the maximum's where it was the maximum.
        let pooled_len = self.shape.phi[self.shape.phi.len() - 1];
        let d_input = delta;
        let d_sum = &d_input[..pooled_len];
        for (n, acts) in cache.phi.iter().enumerate() {
            let mut delta = d_sum.to_vec();
            if self.shape.max_pool {
                let d_max = &d_input[pooled_len..2 * pooled_len];
                for (j, g) in delta.iter_mut().enumerate() {
                    if cache.argmax[j] == Some(n) {
                        *g += d_max[j];
                    }
                }
            }
            for (j, d) in self.phi.iter().enumerate().rev() {
                // φ's layers are all ReLU: acts[j + 1] is this layer's output.
                for (g, &a) in delta.iter_mut().zip(&acts[j + 1]) {
                    if a <= 0.0 {
                        *g = 0.0;
                    }
                }
                delta = dense_back(&self.params, d, &acts[j], &delta, grads);
            }
        }
    }
}

/// `W x + b`, through a ReLU if `relu`.
fn dense_relu(params: &[f32], d: &Dense, x: &[f32], relu: bool) -> Vec<f32> {
    let w = &params[d.w..d.w + d.inp * d.out];
    let b = &params[d.b..d.b + d.out];
    (0..d.out)
        .map(|o| {
            let row = &w[o * d.inp..(o + 1) * d.inp];
            let z = b[o] + row.iter().zip(x).map(|(a, b)| a * b).sum::<f32>();
            if relu { z.max(0.0) } else { z }
        })
        .collect()
}

/// Adds the layer's weight and bias gradients for output gradient `delta`
/// at input `x` to `grads`; returns the gradient at `x`.
fn dense_back(params: &[f32], d: &Dense, x: &[f32], delta: &[f32], grads: &mut [f32]) -> Vec<f32> {
    let w = &params[d.w..d.w + d.inp * d.out];
    let mut dx = vec![0.0f32; d.inp];
    for o in 0..d.out {
        let g = delta[o];
        if g == 0.0 {
            continue;
        }
        grads[d.b + o] += g;
        let row = &w[o * d.inp..(o + 1) * d.inp];
        let grow = &mut grads[d.w + o * d.inp..d.w + (o + 1) * d.inp];
        for ((gw, dxi), (&xi, &wi)) in grow.iter_mut().zip(dx.iter_mut()).zip(x.iter().zip(row)) {
            *gw += g * xi;
            *dxi += g * wi;
        }
    }
    dx
}

/// Softmax cross-entropy of `logits` for the label `label`, and its
/// gradient with respect to the logits.
pub fn cross_entropy(logits: &[f32], label: usize) -> (f32, Vec<f32>) {
    let max = logits.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let exp: Vec<f32> = logits.iter().map(|&l| (l - max).exp()).collect();
    let sum: f32 = exp.iter().sum();
    let loss = sum.ln() + max - logits[label];
    let grad =
        exp.iter().enumerate().map(|(i, &e)| e / sum - f32::from(u8::from(i == label))).collect();
    (loss, grad)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn net_pooling(max_pool: bool) -> SetNet {
        let shape =
            SetShape { entity: 4, context: 3, phi: vec![6, 5], rho: vec![7], actions: 5, max_pool };
        SetNet::new(shape, 9)
    }

    fn net() -> SetNet {
        net_pooling(true)
    }

    /// A loss of every output: cross-entropy of label 2, plus half the
    /// value squared.
    fn loss(net: &SetNet, entities: &[f32], context: &[f32]) -> (f64, Vec<f32>) {
        let mut cache = SetCache::default();
        let (logits, value) = net.forward(entities, context, &mut cache);
        let (ce, mut d_out) = cross_entropy(&logits, 2);
        d_out.push(value);
        let mut grads = vec![0.0; net.params.len()];
        net.backward(&cache, &d_out, &mut grads);
        (f64::from(ce) + 0.5 * f64::from(value) * f64::from(value), grads)
    }

    #[test]
    fn the_gradient_is_the_finite_difference_of_the_loss() {
        for max_pool in [false, true] {
            gradient_check(net_pooling(max_pool));
        }
    }

    fn gradient_check(mut net: SetNet) {
        // Biases a little positive, so that few ReLUs sit at their kink
        // (a step of 1e-2 crossed one; 1e-3 crosses none here).
        for d in net.phi.clone().iter().chain(net.rho.clone().iter()) {
            for b in &mut net.params[d.b..d.b + d.out] {
                *b = 0.05;
            }
        }
        let entities = [0.5, -0.2, 0.3, 1.0, -0.4, 0.8, 0.1, 0.0, 0.2, 0.2, -0.7, 1.0];
        let context = [1.0, 0.3, -0.5];
        let (_, grads) = loss(&net, &entities, &context);
        let eps = 1e-3f32;
        let mut checked = 0;
        for (i, &analytic) in grads.iter().enumerate() {
            let p = net.params[i];
            net.params[i] = p + eps;
            let up = loss(&net, &entities, &context).0;
            net.params[i] = p - eps;
            let down = loss(&net, &entities, &context).0;
            net.params[i] = p;
            let numeric = (up - down) / (2.0 * f64::from(eps));
            let analytic = f64::from(analytic);
            let tolerance = 2e-3 + 2e-2 * numeric.abs().max(analytic.abs());
            assert!(
                (numeric - analytic).abs() <= tolerance,
                "parameter {i}: analytic {analytic}, numeric {numeric}"
            );
            checked += usize::from(analytic.abs() > 1e-3);
        }
        assert!(checked > net.params.len() / 3, "only {checked} gradients were non-trivial");
    }

    #[test]
    fn the_order_of_the_entities_does_not_matter_and_their_number_may_change() {
        let net = net();
        let mut cache = SetCache::default();
        let (a, va) =
            net.forward(&[0.5, -0.2, 0.3, 1.0, -0.4, 0.8, 0.1, 0.0], &[1.0, 0.3, -0.5], &mut cache);
        let (b, vb) =
            net.forward(&[-0.4, 0.8, 0.1, 0.0, 0.5, -0.2, 0.3, 1.0], &[1.0, 0.3, -0.5], &mut cache);
        for (x, y) in a.iter().zip(&b) {
            assert!((x - y).abs() < 1e-6);
        }
        assert!((va - vb).abs() < 1e-6);
        let (none, _) = net.forward(&[], &[1.0, 0.3, -0.5], &mut cache);
        assert_eq!(none.len(), 5);
    }

    #[test]
    fn cross_entropy_of_equal_logits_is_log_of_the_count() {
        let (loss, grad) = cross_entropy(&[0.0; 5], 1);
        assert!((loss - 5f32.ln()).abs() < 1e-6);
        assert!((grad[1] + 0.8).abs() < 1e-6 && (grad[0] - 0.2).abs() < 1e-6);
    }
}
