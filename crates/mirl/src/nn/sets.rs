//! A network over a set of entities (Deep Sets; Zaheer et al. 2017): each
//! entity goes through the same small MLP φ, the results are summed, and
//! the sum, beside a context vector, goes through a second MLP ρ to the
//! action logits and a state value. Its input size is the entity's and
//! the context's, whatever the number of entities: so a robot of it acts
//! in a world of any size with any number of fruit types
//! (`mirl_env::entities`).
//!
//! With [`SetHead::Targets`] it scores the entities instead (a pointer
//! network; Vinyals et al. 2015): a third MLP ψ reads each entity's φ
//! output beside ρ's last hidden layer (what the whole set and the context
//! say) and gives that entity's score; ρ gives one more score, for "none",
//! and the value. A robot then chooses a fruit to go for, and steps toward
//! it: the oracle's own choice, a fruit, is what it learns. ψ's first
//! layer is split in two, `φ_i W_a + g W_b`, so the context's half is
//! multiplied once a state, not once an entity.
//!
//! A batch of states runs as one matrix of all their entities through φ
//! and ψ, and one of all their contexts through ρ, by the engine's own
//! product ([`super::matmul`]: the same bits on every CPU). One flat
//! parameter vector (for [`super::Optimizer`]); the backward pass is
//! analytic and checked against finite differences.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use super::linalg::{MatMut, MatRef};
use super::matmul::matmul;

/// The sizes of a set network.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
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
    /// What it outputs.
    pub head: SetHead,
}

/// What a set network outputs.
#[derive(Debug, Clone, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SetHead {
    /// `actions` logits, then the value.
    #[default]
    Actions,
    /// A score per entity, one for none, then the value.
    Targets {
        /// ψ's hidden widths.
        psi: Vec<usize>,
    },
}

/// One dense layer: where its weights (`inp x out`, row-major: `x W`) and
/// biases sit.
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
    /// The entity scorer (empty without [`SetHead::Targets`]).
    psi: Vec<Dense>,
    /// Every weight and bias.
    pub params: Vec<f32>,
}

/// A batch of states: every state's entities one after another, how many
/// each state has, and the contexts one after another.
#[derive(Debug, Clone, Copy)]
pub struct SetBatch<'a> {
    /// `entity` numbers per entity, state after state.
    pub entities: &'a [f32],
    /// Entities per state.
    pub counts: &'a [usize],
    /// `context` numbers per state.
    pub contexts: &'a [f32],
}

/// What a forward pass keeps for its backward pass, and its outputs.
#[derive(Debug, Clone, Default)]
pub struct SetCache {
    /// Entities per state, and where each state's first one is.
    counts: Vec<usize>,
    starts: Vec<usize>,
    /// φ's activations, all entities a matrix a layer (the input first).
    phi: Vec<Vec<f32>>,
    /// Per state and pooled output, the entity (of all) that is the
    /// maximum; `u32::MAX` for a state with none (max pooling).
    argmax: Vec<u32>,
    /// ρ's activations, all states a matrix a layer (its input first:
    /// pooled ++ context; its outputs last).
    rho: Vec<Vec<f32>>,
    /// ψ's outputs layer by layer, all entities a matrix (targets only).
    psi: Vec<Vec<f32>>,
    /// The outputs state after state (logits or scores, then the value),
    /// and where each state's begin.
    out: Vec<f32>,
    offsets: Vec<usize>,
}

impl SetCache {
    /// The states of the last forward pass.
    pub fn states(&self) -> usize {
        self.counts.len()
    }

    /// State `s`'s outputs: its logits (or a score per entity and one for
    /// none), then its value.
    pub fn outputs(&self, s: usize) -> &[f32] {
        &self.out[self.offsets[s]..self.offsets[s + 1]]
    }

    /// Where state `s`'s outputs begin in [`Self::all_outputs`] (and in the
    /// gradient [`SetNet::backward`] reads).
    pub fn offset(&self, s: usize) -> usize {
        self.offsets[s]
    }

    /// Every state's outputs, one after another.
    pub fn all_outputs(&self) -> &[f32] {
        &self.out
    }
}

impl SetNet {
    /// A network of `shape`, weights drawn from `seed` (uniform in
    /// ±sqrt(6 / (in + out)), biases 0; the output layers' weights a tenth
    /// of that, so the first policy is near uniform).
    pub fn new(shape: SetShape, seed: u64) -> Self {
        assert!(!shape.phi.is_empty(), "phi needs a layer");
        let mut offset = 0;
        let mut layer = |inp: usize, out: usize| {
            let d = Dense { inp, out, w: offset, b: offset + inp * out };
            offset += inp * out + out;
            d
        };
        let pooled_len = shape.phi[shape.phi.len() - 1];
        let mut phi = Vec::new();
        let mut inp = shape.entity;
        for &w in &shape.phi {
            phi.push(layer(inp, w));
            inp = w;
        }
        let mut rho = Vec::new();
        let mut inp = pooled_len * if shape.max_pool { 2 } else { 1 } + shape.context;
        for &w in &shape.rho {
            rho.push(layer(inp, w));
            inp = w;
        }
        let mut psi = Vec::new();
        match &shape.head {
            SetHead::Actions => rho.push(layer(inp, shape.actions + 1)),
            SetHead::Targets { psi: widths } => {
                let global = inp;
                rho.push(layer(inp, 2));
                let mut inp = pooled_len + global;
                for &w in widths {
                    psi.push(layer(inp, w));
                    inp = w;
                }
                psi.push(layer(inp, 1));
            }
        }
        let mut params = vec![0.0; offset];
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let outputs = [rho.len() - 1, rho.len() + psi.len() - 1].map(|i| phi.len() + i);
        for (i, d) in phi.iter().chain(&rho).chain(&psi).enumerate() {
            let scale = (6.0 / (d.inp + d.out) as f32).sqrt()
                * if outputs.contains(&i) { 0.1 } else { 1.0 };
            for p in &mut params[d.w..d.w + d.inp * d.out] {
                *p = scale * (2.0 * rng.random::<f32>() - 1.0);
            }
        }
        Self { shape, phi, rho, psi, params }
    }

    /// Where the value output's own weights and bias sit in
    /// [`Self::params`] (the last column of ρ's last layer): what changes,
    /// and nothing else, when only the value is trained on a fixed policy.
    pub fn value_params(&self) -> Vec<usize> {
        let Some(d) = self.rho.last() else { return Vec::new() };
        (0..d.inp).map(|i| d.w + i * d.out + d.out - 1).chain([d.b + d.out - 1]).collect()
    }

    /// Its sizes.
    pub fn shape(&self) -> &SetShape {
        &self.shape
    }

    /// The floating-point operations of one state's forward pass with
    /// `entities` entities: two a multiply-add of its matrix products
    /// (biases, ReLUs and pooling left out).
    pub fn forward_flops(&self, entities: usize) -> u64 {
        let macs = |d: &Dense| (d.inp * d.out) as u64;
        let n = entities as u64;
        let phi: u64 = self.phi.iter().map(macs).sum();
        let rho: u64 = self.rho.iter().map(macs).sum();
        let psi = match self.psi.split_first() {
            None => 0,
            Some((first, rest)) => {
                // The split first layer: the entity's half a fruit, the state's once.
                let p = self.pooled_len() as u64;
                let own = p * first.out as u64;
                n * own + (macs(first) - own) + n * rest.iter().map(macs).sum::<u64>()
            }
        };
        2 * (n * phi + rho + psi)
    }

    /// A training step's operations for one state (its forward pass, and the
    /// backward's two products a layer: the weights' gradient and the
    /// input's): three times [`Self::forward_flops`].
    pub fn training_flops(&self, entities: usize) -> u64 {
        3 * self.forward_flops(entities)
    }

    fn pooled_len(&self) -> usize {
        self.shape.phi[self.shape.phi.len() - 1]
    }

    /// One state's logits (or scores) and value: `entities` (`entity`
    /// numbers each, one after another) beside `context`; `cache` keeps
    /// what the backward pass needs.
    pub fn forward(
        &self,
        entities: &[f32],
        context: &[f32],
        cache: &mut SetCache,
    ) -> (Vec<f32>, f32) {
        let counts = [entities.len() / self.shape.entity.max(1)];
        self.forward_batch(SetBatch { entities, counts: &counts, contexts: context }, cache);
        let out = cache.outputs(0);
        (out[..out.len() - 1].to_vec(), out[out.len() - 1])
    }

    /// Every state of `batch` at once, into `cache` (its outputs there).
    pub fn forward_batch(&self, batch: SetBatch<'_>, cache: &mut SetCache) {
        let (e, c) = (self.shape.entity, self.shape.context);
        let states = batch.counts.len();
        let n: usize = batch.counts.iter().sum();
        assert_eq!(batch.entities.len(), n * e, "entities do not match their counts");
        assert_eq!(batch.contexts.len(), states * c, "a context a state");
        cache.counts.clear();
        cache.counts.extend_from_slice(batch.counts);
        cache.starts.clear();
        let mut start = 0;
        for &k in batch.counts {
            cache.starts.push(start);
            start += k;
        }
        // φ, all entities at once.
        cache.phi.resize_with(self.phi.len() + 1, Vec::new);
        cache.phi[0].clear();
        cache.phi[0].extend_from_slice(batch.entities);
        for (l, d) in self.phi.iter().enumerate() {
            let (done, next) = cache.phi.split_at_mut(l + 1);
            dense(&self.params, d, &done[l], n, &mut next[0], true);
        }
        // Pool per state: the sum (and the maximum), then the context.
        let p = self.pooled_len();
        let h = &cache.phi[self.phi.len()];
        let pooled = p * if self.shape.max_pool { 2 } else { 1 };
        let width = pooled + c;
        cache.rho.resize_with(self.rho.len() + 1, Vec::new);
        let input = &mut cache.rho[0];
        input.clear();
        input.resize(states * width, 0.0);
        cache.argmax.clear();
        cache.argmax.resize(states * p, u32::MAX);
        for s in 0..states {
            let row = &mut input[s * width..(s + 1) * width];
            let first = cache.starts[s];
            for i in first..first + batch.counts[s] {
                let entity = &h[i * p..(i + 1) * p];
                for (j, &v) in entity.iter().enumerate() {
                    row[j] += v;
                    if self.shape.max_pool {
                        let best = &mut cache.argmax[s * p + j];
                        if *best == u32::MAX || v > row[p + j] {
                            row[p + j] = v;
                            *best = i as u32;
                        }
                    }
                }
            }
            row[pooled..].copy_from_slice(&batch.contexts[s * c..(s + 1) * c]);
        }
        // ρ, all states at once.
        let top = self.rho.len() - 1;
        for (l, d) in self.rho.iter().enumerate() {
            let (done, next) = cache.rho.split_at_mut(l + 1);
            dense(&self.params, d, &done[l], states, &mut next[0], l < top);
        }
        cache.out.clear();
        cache.offsets.clear();
        if self.psi.is_empty() {
            cache.out.extend_from_slice(&cache.rho[top + 1]);
            let per = self.shape.actions + 1;
            cache.offsets.extend((0..=states).map(|s| s * per));
            return;
        }
        self.scores(n, cache);
        let scores = &cache.psi[self.psi.len() - 1];
        let heads = &cache.rho[top + 1];
        cache.offsets.push(0);
        for s in 0..states {
            let first = cache.starts[s];
            cache.out.extend_from_slice(&scores[first..first + batch.counts[s]]);
            cache.out.extend_from_slice(&heads[2 * s..2 * s + 2]);
            cache.offsets.push(cache.out.len());
        }
    }
}

impl SetNet {
    /// ψ over every entity of the last forward pass (into `cache.psi`): its
    /// first layer is `φ_i W_a + g_s W_b + b`, the state's half once a state.
    fn scores(&self, n: usize, cache: &mut SetCache) {
        let p = self.pooled_len();
        let top = self.rho.len() - 1;
        let states = cache.counts.len();
        let global = self.rho[top].inp;
        let d0 = self.psi[0];
        let (wa, wb) = self.params[d0.w..d0.b].split_at(p * d0.out);
        cache.psi.resize_with(self.psi.len(), Vec::new);
        let mut z = std::mem::take(&mut cache.psi[0]);
        let h = &cache.phi[self.phi.len()];
        product(MatRef::new(h, n, p), MatRef::new(wa, p, d0.out), &mut z);
        let mut gz = vec![0.0; states * d0.out];
        product(
            MatRef::new(&cache.rho[top], states, global),
            MatRef::new(wb, global, d0.out),
            &mut gz,
        );
        let bias = &self.params[d0.b..d0.b + d0.out];
        let relu = self.psi.len() > 1;
        for s in 0..states {
            let first = cache.starts[s];
            let g = &gz[s * d0.out..(s + 1) * d0.out];
            for row in
                z[first * d0.out..(first + cache.counts[s]) * d0.out].chunks_exact_mut(d0.out)
            {
                for ((v, &gv), &b) in row.iter_mut().zip(g).zip(bias) {
                    *v += gv + b;
                    if relu {
                        *v = v.max(0.0);
                    }
                }
            }
        }
        cache.psi[0] = z;
        let last = self.psi.len() - 1;
        for (l, d) in self.psi.iter().enumerate().skip(1) {
            let (done, next) = cache.psi.split_at_mut(l);
            dense(&self.params, d, &done[l - 1], n, &mut next[0], l < last);
        }
    }

    /// Adds to `grads` the gradient of a loss whose derivative with respect
    /// to the last forward pass's outputs is `d_out` (laid out as
    /// [`SetCache::all_outputs`]).
    pub fn backward(&self, cache: &SetCache, d_out: &[f32], grads: &mut [f32]) {
        assert_eq!(grads.len(), self.params.len(), "a gradient a parameter");
        assert_eq!(d_out.len(), cache.out.len(), "a gradient an output");
        let states = cache.counts.len();
        let n: usize = cache.counts.iter().sum();
        let p = self.pooled_len();
        let top = self.rho.len() - 1;
        let global = self.rho[top].inp;
        let mut delta = vec![0.0f32; states * self.rho[top].out];
        let mut d_global = Vec::new();
        let mut d_h = vec![0.0f32; n * p];
        if self.psi.is_empty() {
            delta.copy_from_slice(d_out);
        } else {
            // ψ: from each entity's score down to its φ output and to its
            // state's ρ features.
            let mut dz = vec![0.0f32; n];
            for s in 0..states {
                let (first, k, at) = (cache.starts[s], cache.counts[s], cache.offsets[s]);
                dz[first..first + k].copy_from_slice(&d_out[at..at + k]);
                delta[2 * s..2 * s + 2].copy_from_slice(&d_out[at + k..at + k + 2]);
            }
            for l in (1..self.psi.len()).rev() {
                let x = &cache.psi[l - 1];
                dz = dense_back(&self.params, &self.psi[l], x, n, &dz, grads);
                relu_back(&mut dz, x);
            }
            let d0 = self.psi[0];
            let mut per_state = vec![0.0f32; states * d0.out];
            for s in 0..states {
                let first = cache.starts[s];
                let sum = &mut per_state[s * d0.out..(s + 1) * d0.out];
                for row in
                    dz[first * d0.out..(first + cache.counts[s]) * d0.out].chunks_exact(d0.out)
                {
                    for (t, &v) in sum.iter_mut().zip(row) {
                        *t += v;
                    }
                }
            }
            let (wa, wb) = self.params[d0.w..d0.b].split_at(p * d0.out);
            let h = &cache.phi[self.phi.len()];
            let g = &cache.rho[top];
            let (ga, rest) = grads[d0.w..].split_at_mut(p * d0.out);
            accumulate_product(MatRef::new(h, n, p).t(), MatRef::new(&dz, n, d0.out), ga);
            let (gb, gbias) = rest.split_at_mut(global * d0.out);
            accumulate_product(
                MatRef::new(g, states, global).t(),
                MatRef::new(&per_state, states, d0.out),
                gb,
            );
            add_column_sums(&dz, d0.out, &mut gbias[..d0.out]);
            product(MatRef::new(&dz, n, d0.out), MatRef::new(wa, p, d0.out).t(), &mut d_h);
            d_global = vec![0.0f32; states * global];
            product(
                MatRef::new(&per_state, states, d0.out),
                MatRef::new(wb, global, d0.out).t(),
                &mut d_global,
            );
        }
        // ρ, from the top: cache.rho holds each layer's input.
        for (l, d) in self.rho.iter().enumerate().rev() {
            let input = &cache.rho[l];
            delta = dense_back(&self.params, d, input, states, &delta, grads);
            if l == top {
                for (g, &v) in delta.iter_mut().zip(&d_global) {
                    *g += v;
                }
            }
            if l > 0 {
                // Through the ReLU that made `input`.
                relu_back(&mut delta, input);
            }
        }
        // The pooled part of ρ's input: each entity's φ output got all of
        // its state's sum's gradient, and the maximum's where it was the
        // maximum (and its own score's, with targets).
        let width = self.rho[0].inp;
        for s in 0..states {
            let row = &delta[s * width..(s + 1) * width];
            let first = cache.starts[s];
            for i in first..first + cache.counts[s] {
                for (g, &v) in d_h[i * p..(i + 1) * p].iter_mut().zip(&row[..p]) {
                    *g += v;
                }
            }
            if self.shape.max_pool {
                for j in 0..p {
                    let best = cache.argmax[s * p + j];
                    if best != u32::MAX {
                        d_h[best as usize * p + j] += row[p + j];
                    }
                }
            }
        }
        for (l, d) in self.phi.iter().enumerate().rev() {
            // φ's layers are all ReLU: phi[l + 1] is this layer's output.
            relu_back(&mut d_h, &cache.phi[l + 1]);
            d_h = dense_back(&self.params, d, &cache.phi[l], n, &d_h, grads);
        }
    }
}

/// `out = a b` (`out` resized to fit).
fn product(a: MatRef<'_>, b: MatRef<'_>, out: &mut Vec<f32>) {
    out.clear();
    out.resize(a.rows * b.cols, 0.0);
    if a.cols == 0 {
        return;
    }
    let (rows, cols) = (a.rows, b.cols);
    matmul(a, b, MatMut::new(out, rows, cols));
}

/// `into += a b` (`into` is `a.rows x b.cols`, row-major).
fn accumulate_product(a: MatRef<'_>, b: MatRef<'_>, into: &mut [f32]) {
    let mut part = Vec::new();
    product(a, b, &mut part);
    for (t, v) in into.iter_mut().zip(part) {
        *t += v;
    }
}

/// Adds the column sums of the row-major `values` (`cols` wide) to `into`.
fn add_column_sums(values: &[f32], cols: usize, into: &mut [f32]) {
    for row in values.chunks_exact(cols) {
        for (t, &v) in into.iter_mut().zip(row) {
            *t += v;
        }
    }
}

/// `out = x W + b` for `rows` rows of `x`, through a ReLU if `relu`.
fn dense(params: &[f32], d: &Dense, x: &[f32], rows: usize, out: &mut Vec<f32>, relu: bool) {
    let w = &params[d.w..d.w + d.inp * d.out];
    product(MatRef::new(x, rows, d.inp), MatRef::new(w, d.inp, d.out), out);
    let b = &params[d.b..d.b + d.out];
    for row in out.chunks_exact_mut(d.out) {
        for (v, &bias) in row.iter_mut().zip(b) {
            *v += bias;
            if relu {
                *v = v.max(0.0);
            }
        }
    }
}

/// Adds the layer's weight and bias gradients for output gradient `delta`
/// at input `x` (`rows` rows) to `grads`; returns the gradient at `x`.
fn dense_back(
    params: &[f32],
    d: &Dense,
    x: &[f32],
    rows: usize,
    delta: &[f32],
    grads: &mut [f32],
) -> Vec<f32> {
    let (gw, gb) = grads[d.w..d.b + d.out].split_at_mut(d.inp * d.out);
    accumulate_product(MatRef::new(x, rows, d.inp).t(), MatRef::new(delta, rows, d.out), gw);
    add_column_sums(delta, d.out, gb);
    let w = &params[d.w..d.w + d.inp * d.out];
    let mut dx = Vec::new();
    product(MatRef::new(delta, rows, d.out), MatRef::new(w, d.inp, d.out).t(), &mut dx);
    dx
}

/// Zeroes the gradient where the ReLU's output `a` was not positive.
fn relu_back(delta: &mut [f32], a: &[f32]) {
    for (g, &a) in delta.iter_mut().zip(a) {
        if a <= 0.0 {
            *g = 0.0;
        }
    }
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

    fn net_with(max_pool: bool, head: SetHead) -> SetNet {
        let shape = SetShape {
            entity: 4,
            context: 3,
            phi: vec![6, 5],
            rho: vec![7],
            actions: 5,
            max_pool,
            head,
        };
        SetNet::new(shape, 9)
    }

    fn net_pooling(max_pool: bool) -> SetNet {
        net_with(max_pool, SetHead::Actions)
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
            gradient_check(net_with(max_pool, SetHead::Targets { psi: vec![4] }));
        }
    }

    #[test]
    fn a_batch_is_its_states_one_by_one() {
        for head in [SetHead::Actions, SetHead::Targets { psi: vec![4] }] {
            let net = net_with(true, head);
            let states: [(&[f32], [f32; 3]); 3] = [
                (&[0.5, -0.2, 0.3, 1.0, -0.4, 0.8, 0.1, 0.0], [1.0, 0.3, -0.5]),
                (&[], [0.2, 0.0, 0.9]),
                (&[0.1, 0.0, 0.2, 0.2, -0.7, 1.0, 0.6, 0.4, 0.3, 0.3, 0.3, 0.3], [0.0, 1.0, 0.0]),
            ];
            let entities: Vec<f32> = states.iter().flat_map(|s| s.0.iter().copied()).collect();
            let counts: Vec<usize> = states.iter().map(|s| s.0.len() / 4).collect();
            let contexts: Vec<f32> = states.iter().flat_map(|s| s.1).collect();
            let mut batch = SetCache::default();
            net.forward_batch(
                SetBatch { entities: &entities, counts: &counts, contexts: &contexts },
                &mut batch,
            );
            assert_eq!(batch.states(), 3);
            // A gradient on every output, the same one batched or alone.
            let d_out: Vec<f32> =
                (0..batch.all_outputs().len()).map(|i| 0.1 * (i as f32 - 3.0)).collect();
            let mut batched = vec![0.0; net.params.len()];
            net.backward(&batch, &d_out, &mut batched);
            let mut alone = vec![0.0; net.params.len()];
            let mut one = SetCache::default();
            for (s, (e, c)) in states.iter().enumerate() {
                let (out, value) = net.forward(e, c, &mut one);
                let mut expected = out.clone();
                expected.push(value);
                // Each output is its own chain of products: the same bits.
                assert_eq!(batch.outputs(s), &expected[..], "state {s}");
                let at = batch.offset(s);
                net.backward(&one, &d_out[at..at + expected.len()], &mut alone);
            }
            for (i, (a, b)) in batched.iter().zip(&alone).enumerate() {
                assert!((a - b).abs() <= 1e-5 * (1.0 + a.abs()), "parameter {i}: {a} against {b}");
            }
        }
    }

    #[test]
    fn its_operations_are_counted_by_hand() {
        // Two entities. φ: 4x6 + 6x5 = 54 a fruit; ρ: (5 + 3) x 7 + 7 x 2
        // = 70; ψ: 5 x 4 a fruit, 7 x 4 once, 4 x 1 a fruit: 2 x 20 + 28 + 2
        // x 4 = 76. 2 x 54 + 70 + 76 = 254 multiply-adds.
        let net = net_with(false, SetHead::Targets { psi: vec![4] });
        assert_eq!(net.forward_flops(2), 2 * 254);
        assert_eq!(net.training_flops(2), 6 * 254);
        // Action logits: ρ's top is 7 x 6 and no ψ: 2 x 54 + 56 + 42 = 206.
        assert_eq!(net_pooling(false).forward_flops(2), 2 * 206);
    }

    #[test]
    fn a_target_head_scores_each_entity_and_none() {
        let net = net_with(false, SetHead::Targets { psi: vec![4] });
        let mut cache = SetCache::default();
        let a = [0.5, -0.2, 0.3, 1.0];
        let b = [-0.4, 0.8, 0.1, 0.0];
        let context = [1.0, 0.3, -0.5];
        let ab: Vec<f32> = a.iter().chain(&b).copied().collect();
        let ba: Vec<f32> = b.iter().chain(&a).copied().collect();
        let (scores, value) = net.forward(&ab, &context, &mut cache);
        assert_eq!(scores.len(), 3, "two entities and none");
        // Swapping the entities swaps their scores; none and the value stay.
        let (swapped, again) = net.forward(&ba, &context, &mut cache);
        for (x, y) in [(scores[0], swapped[1]), (scores[1], swapped[0]), (scores[2], swapped[2])] {
            assert!((x - y).abs() < 1e-6);
        }
        assert!((value - again).abs() < 1e-6);
        // No entity: none alone.
        assert_eq!(net.forward(&[], &context, &mut cache).0.len(), 1);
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
