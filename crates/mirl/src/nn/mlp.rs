//! The fused actor-critic MLP: Stable-Baselines3's default A2C network
//! (separate actor and critic MLPs, tanh, orthogonal init) computed by hand.
//!
//! The actor's and the critic's first layers read the same observation, so
//! they are stored side by side as one `obs_len x 2h` matrix and computed
//! by one matrix product; after that the two branches are separate. All
//! parameters and gradients live in two flat vectors (so clipping and the
//! optimiser are single loops), and every activation buffer is kept between
//! calls, so an update of a batch of the usual size allocates nothing.

use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use super::linalg::{MatMut, MatRef, add_bias, column_sums, gemm, orthogonal, tanh_in_place};
use super::optim::{Optimizer, OptimizerConfig};
use super::{ActorCritic, LossWeights, Tensor, UpdateBatch, UpdateStats};

/// The sizes of an actor-critic MLP.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct MlpShape {
    /// Input length.
    pub obs_len: usize,
    /// Hidden layer widths, the same for actor and critic (SB3: [64, 64]).
    pub hidden: Vec<usize>,
    /// Number of actions (the actor's output).
    pub actions: usize,
}

/// One dense layer: weight `fan_in x fan_out` at `params[w..]`, bias at `params[b..]`.
#[derive(Debug, Clone, Copy)]
struct Dense {
    w: usize,
    b: usize,
    fan_in: usize,
    fan_out: usize,
}

impl Dense {
    fn weight<'a>(&self, params: &'a [f32]) -> MatRef<'a> {
        MatRef::new(&params[self.w..self.w + self.fan_in * self.fan_out], self.fan_in, self.fan_out)
    }
}

/// One branch (actor or critic) after the shared first product.
#[derive(Debug, Clone)]
struct Branch {
    /// Layers after the first; the last is the head (no tanh).
    layers: Vec<Dense>,
    /// Each layer's output (after tanh for hidden layers), `rows x fan_out`.
    outputs: Vec<Vec<f32>>,
    /// The loss gradient with respect to each layer's pre-activation.
    deltas: Vec<Vec<f32>>,
    /// Which columns of the first layer's output feed this branch.
    first_columns: usize,
}

/// The fused actor-critic MLP. See the module documentation.
#[derive(Debug, Clone)]
pub struct FusedMlp {
    shape: MlpShape,
    params: Vec<f32>,
    grads: Vec<f32>,
    first: Dense,
    actor: Branch,
    critic: Branch,
    optimizer: Optimizer,
    rows: usize,
    capacity: usize,
    first_out: Vec<f32>,
    first_delta: Vec<f32>,
}

/// Gains of SB3's orthogonal init.
const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
const POLICY_GAIN: f64 = 0.01;
const VALUE_GAIN: f64 = 1.0;

impl FusedMlp {
    /// A network of `shape` with orthogonal weights drawn from `seed`, zero
    /// biases, and fresh optimiser state. `shape.hidden` must not be empty
    /// and every size must be positive.
    pub fn new(shape: MlpShape, optimizer: OptimizerConfig, seed: u64) -> Result<Self, String> {
        if shape.hidden.is_empty() || shape.hidden.contains(&0) {
            return Err(format!(
                "a2c.hidden must list one or more positive layer widths (got {:?})",
                shape.hidden
            ));
        }
        if shape.obs_len == 0 || shape.actions == 0 {
            return Err("the network needs a non-empty observation and at least one action".into());
        }
        optimizer.validate()?;
        let h0 = shape.hidden[0];
        let mut len = 0;
        let mut dense = |fan_in: usize, fan_out: usize| {
            let d = Dense { w: len, b: len + fan_in * fan_out, fan_in, fan_out };
            len += fan_in * fan_out + fan_out;
            d
        };
        let first = dense(shape.obs_len, 2 * h0);
        let mut branch = |out: usize, first_columns: usize| {
            let mut layers: Vec<Dense> =
                shape.hidden.windows(2).map(|pair| dense(pair[0], pair[1])).collect();
            layers.push(dense(*shape.hidden.last().unwrap_or(&h0), out));
            Branch {
                outputs: vec![Vec::new(); layers.len()],
                deltas: vec![Vec::new(); layers.len()],
                layers,
                first_columns,
            }
        };
        let actor = branch(shape.actions, 0);
        let critic = branch(1, h0);
        let mut net = Self {
            params: vec![0.0; len],
            grads: vec![0.0; len],
            optimizer: Optimizer::new(optimizer, len),
            shape,
            first,
            actor,
            critic,
            rows: 0,
            capacity: 0,
            first_out: Vec::new(),
            first_delta: Vec::new(),
        };
        net.initialise(seed);
        Ok(net)
    }

    /// The network's sizes.
    pub fn shape(&self) -> &MlpShape {
        &self.shape
    }

    /// Number of parameters.
    pub fn parameter_count(&self) -> usize {
        self.params.len()
    }

    /// All parameters, flat (for tests and reference checks).
    pub fn parameters(&self) -> &[f32] {
        &self.params
    }

    /// Overwrites all parameters, flat.
    pub fn set_parameters(&mut self, values: &[f32]) {
        self.params.copy_from_slice(values);
    }

    /// The gradient of the last [`FusedMlp::compute_gradients`] (or update,
    /// before clipping), flat, in the order of [`FusedMlp::parameters`].
    pub fn gradients(&self) -> &[f32] {
        &self.grads
    }

    fn initialise(&mut self, seed: u64) {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut uniform = move || ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        self.params.fill(0.0);
        let h0 = self.shape.hidden[0];
        // The fused first layer: actor columns then critic columns, each its
        // own orthogonal matrix as if they were separate layers.
        for part in 0..2 {
            let w = orthogonal(self.shape.obs_len, h0, HIDDEN_GAIN, &mut uniform);
            for r in 0..self.shape.obs_len {
                let row = self.first.w + r * 2 * h0 + part * h0;
                self.params[row..row + h0].copy_from_slice(&w[r * h0..(r + 1) * h0]);
            }
        }
        for (branch, head_gain) in [(&self.actor, POLICY_GAIN), (&self.critic, VALUE_GAIN)] {
            let last = branch.layers.len() - 1;
            for (i, layer) in branch.layers.iter().enumerate() {
                let gain = if i == last { head_gain } else { HIDDEN_GAIN };
                let w = orthogonal(layer.fan_in, layer.fan_out, gain, &mut uniform);
                self.params[layer.w..layer.w + w.len()].copy_from_slice(&w);
            }
        }
    }

    fn ensure_capacity(&mut self, rows: usize) {
        if rows <= self.capacity {
            return;
        }
        self.capacity = rows;
        let width = 2 * self.shape.hidden[0];
        self.first_out.resize(rows * width, 0.0);
        self.first_delta.resize(rows * width, 0.0);
        for branch in [&mut self.actor, &mut self.critic] {
            for (i, layer) in branch.layers.iter().enumerate() {
                branch.outputs[i].resize(rows * layer.fan_out, 0.0);
                branch.deltas[i].resize(rows * layer.fan_out, 0.0);
            }
        }
    }

    fn run_forward(&mut self, observations: &[f32]) {
        let d = self.shape.obs_len;
        assert_eq!(observations.len() % d, 0, "observation batch is not a whole number of rows");
        let rows = observations.len() / d;
        self.ensure_capacity(rows);
        self.rows = rows;
        let width = 2 * self.shape.hidden[0];
        let params = &self.params;
        let first_out = &mut self.first_out[..rows * width];
        gemm(
            1.0,
            MatRef::new(observations, rows, d),
            self.first.weight(params),
            0.0,
            MatMut::new(first_out, rows, width),
        );
        add_bias(first_out, &params[self.first.b..self.first.b + width]);
        tanh_in_place(first_out);
        let h0 = self.shape.hidden[0];
        for branch in [&mut self.actor, &mut self.critic] {
            let last = branch.layers.len() - 1;
            for i in 0..branch.layers.len() {
                let layer = branch.layers[i];
                let (before, after) = branch.outputs.split_at_mut(i);
                let input = if i == 0 {
                    MatRef { data: first_out, rows, cols: h0, rs: width, cs: 1 }
                        .columns(branch.first_columns, h0)
                } else {
                    MatRef::new(&before[i - 1][..rows * layer.fan_in], rows, layer.fan_in)
                };
                let out = &mut after[0][..rows * layer.fan_out];
                gemm(1.0, input, layer.weight(params), 0.0, MatMut::new(out, rows, layer.fan_out));
                add_bias(out, &params[layer.b..layer.b + layer.fan_out]);
                if i != last {
                    tanh_in_place(out);
                }
            }
        }
    }

    fn logits(&self) -> &[f32] {
        let last = self.actor.outputs.len() - 1;
        &self.actor.outputs[last][..self.rows * self.shape.actions]
    }

    fn values(&self) -> &[f32] {
        let last = self.critic.outputs.len() - 1;
        &self.critic.outputs[last][..self.rows]
    }

    /// The A2C loss gradient of `batch` into [`FusedMlp::gradients`]
    /// (unclipped), with the loss statistics; parameters are unchanged.
    pub fn compute_gradients(
        &mut self,
        batch: &UpdateBatch<'_>,
        weights: &LossWeights,
    ) -> UpdateStats {
        self.run_forward(batch.observations);
        let rows = self.rows;
        assert!(
            batch.actions.len() == rows
                && batch.advantages.len() == rows
                && batch.returns.len() == rows,
            "update batch columns differ in length"
        );
        let a = self.shape.actions;
        let inv = 1.0 / rows as f32;
        let mut stats = UpdateStats::default();
        // Output gradients: actor (logits) and critic (value).
        {
            let last = self.actor.layers.len() - 1;
            let (logits, delta) = (&self.actor.outputs[last], &mut self.actor.deltas[last]);
            for r in 0..rows {
                let z = &logits[r * a..(r + 1) * a];
                let g = &mut delta[r * a..(r + 1) * a];
                let max = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let sum: f32 = z.iter().map(|v| (v - max).exp()).sum();
                let lse = max + sum.ln();
                let mut entropy = 0.0;
                for j in 0..a {
                    let logp = z[j] - lse;
                    g[j] = logp; // temporarily log-probabilities
                    entropy -= logp.exp() * logp;
                }
                let action = batch.actions[r] as usize;
                let adv = batch.advantages[r];
                stats.policy_loss -= adv * g[action] * inv;
                stats.entropy += entropy * inv;
                for (j, gj) in g.iter_mut().enumerate() {
                    let logp = *gj;
                    let p = logp.exp();
                    let onehot = if j == action { 1.0 } else { 0.0 };
                    *gj = -adv * inv * (onehot - p) + weights.ent_coef * inv * p * (logp + entropy);
                }
            }
        }
        {
            let last = self.critic.layers.len() - 1;
            let (values, delta) = (&self.critic.outputs[last], &mut self.critic.deltas[last]);
            for r in 0..rows {
                let err = values[r] - batch.returns[r];
                stats.value_loss += err * err * inv;
                delta[r] = weights.vf_coef * 2.0 * err * inv;
            }
        }
        self.backward(batch.observations);
        let norm_sq: f64 = self.grads.iter().map(|&g| f64::from(g) * f64::from(g)).sum();
        stats.grad_norm = norm_sq.sqrt() as f32;
        stats
    }

    /// Back-propagates the output deltas already in place.
    fn backward(&mut self, observations: &[f32]) {
        let rows = self.rows;
        let h0 = self.shape.hidden[0];
        let width = 2 * h0;
        let (params, grads) = (&self.params, &mut self.grads);
        let first_out = &self.first_out[..rows * width];
        for branch in [&mut self.actor, &mut self.critic] {
            for i in (0..branch.layers.len()).rev() {
                let layer = branch.layers[i];
                let (before, after) = branch.deltas.split_at_mut(i);
                let delta = &after[0][..rows * layer.fan_out];
                let delta_m = MatRef::new(delta, rows, layer.fan_out);
                let input = if i == 0 {
                    MatRef { data: first_out, rows, cols: width, rs: width, cs: 1 }
                        .columns(branch.first_columns, h0)
                } else {
                    MatRef::new(&branch.outputs[i - 1][..rows * layer.fan_in], rows, layer.fan_in)
                };
                let (gw, gb) = grads[layer.w..layer.b + layer.fan_out]
                    .split_at_mut(layer.fan_in * layer.fan_out);
                gemm(1.0, input.t(), delta_m, 0.0, MatMut::new(gw, layer.fan_in, layer.fan_out));
                column_sums(delta, rows, layer.fan_out, gb);
                // Gradient into the layer's input, through its tanh.
                let weight_t = layer.weight(params).t();
                if i == 0 {
                    let out = MatMut::strided(
                        &mut self.first_delta,
                        rows,
                        h0,
                        width,
                        branch.first_columns,
                    );
                    gemm(1.0, delta_m, weight_t, 0.0, out);
                } else {
                    let prev = &mut before[i - 1][..rows * layer.fan_in];
                    gemm(1.0, delta_m, weight_t, 0.0, MatMut::new(prev, rows, layer.fan_in));
                    let h = &branch.outputs[i - 1][..rows * layer.fan_in];
                    for (d, &h) in prev.iter_mut().zip(h) {
                        *d *= 1.0 - h * h;
                    }
                }
            }
        }
        let first_delta = &mut self.first_delta[..rows * width];
        for (d, &h) in first_delta.iter_mut().zip(first_out) {
            *d *= 1.0 - h * h;
        }
        let d = self.shape.obs_len;
        let (gw, gb) = grads[self.first.w..self.first.b + width].split_at_mut(d * width);
        gemm(
            1.0,
            MatRef::new(observations, rows, d).t(),
            MatRef::new(first_delta, rows, width),
            0.0,
            MatMut::new(gw, d, width),
        );
        column_sums(first_delta, rows, width, gb);
    }

    /// The layers as (name, dense) pairs in checkpoint order.
    fn named_layers(&self) -> Vec<(String, Dense, Option<usize>)> {
        // The fused first layer appears as two tensors: actor.0 and critic.0,
        // each the `first_columns..+h0` column block.
        let h0 = self.shape.hidden[0];
        let mut out = Vec::new();
        for (prefix, branch) in [("actor", &self.actor), ("critic", &self.critic)] {
            out.push((format!("{prefix}.0"), self.first, Some(branch.first_columns)));
            for (i, layer) in branch.layers.iter().enumerate() {
                out.push((format!("{prefix}.{}", i + 1), *layer, None));
            }
        }
        debug_assert!(out.iter().all(|(_, d, c)| c.is_none() || d.fan_out == 2 * h0));
        out
    }
}

impl ActorCritic for FusedMlp {
    fn obs_len(&self) -> usize {
        self.shape.obs_len
    }

    fn action_count(&self) -> usize {
        self.shape.actions
    }

    fn forward(&mut self, observations: &[f32]) -> (&[f32], &[f32]) {
        self.run_forward(observations);
        (self.logits(), self.values())
    }

    fn update(&mut self, batch: &UpdateBatch<'_>, weights: &LossWeights, lr: f32) -> UpdateStats {
        let stats = self.compute_gradients(batch, weights);
        if weights.max_grad_norm > 0.0 && weights.max_grad_norm.is_finite() {
            // PyTorch's clip_grad_norm_: scale by max / (norm + 1e-6) when below 1.
            let coef = weights.max_grad_norm / (stats.grad_norm + 1e-6);
            if coef < 1.0 {
                self.grads.iter_mut().for_each(|g| *g *= coef);
            }
        }
        self.optimizer.step(&mut self.params, &self.grads, lr);
        stats
    }

    fn reset_optimizer(&mut self) {
        self.optimizer.reset();
    }

    fn tensors(&self) -> Vec<Tensor> {
        let h0 = self.shape.hidden[0];
        let mut out = Vec::new();
        for (name, layer, columns) in self.named_layers() {
            let (fan_out, start, stride) = match columns {
                Some(c) => (h0, c, 2 * h0),
                None => (layer.fan_out, 0, layer.fan_out),
            };
            let mut weight = Vec::with_capacity(layer.fan_in * fan_out);
            for r in 0..layer.fan_in {
                let row = layer.w + r * stride + start;
                weight.extend_from_slice(&self.params[row..row + fan_out]);
            }
            let bias = self.params[layer.b + start..layer.b + start + fan_out].to_vec();
            out.push(Tensor {
                name: format!("{name}.weight"),
                shape: vec![layer.fan_in, fan_out],
                data: weight,
            });
            out.push(Tensor { name: format!("{name}.bias"), shape: vec![fan_out], data: bias });
        }
        out
    }

    fn load_tensors(&mut self, tensors: &[Tensor]) -> Result<(), String> {
        let expected = self.tensors();
        let find = |name: &str| tensors.iter().find(|t| t.name == name);
        for want in &expected {
            let got = find(&want.name).ok_or_else(|| format!("tensor {} is missing", want.name))?;
            if got.shape != want.shape || got.data.len() != want.data.len() {
                return Err(format!(
                    "tensor {} has shape {:?}, this network needs {:?}",
                    want.name, got.shape, want.shape
                ));
            }
        }
        if let Some(extra) = tensors.iter().find(|t| expected.iter().all(|e| e.name != t.name)) {
            return Err(format!("tensor {} does not belong to this network", extra.name));
        }
        let h0 = self.shape.hidden[0];
        for (name, layer, columns) in self.named_layers() {
            let (fan_out, start, stride) = match columns {
                Some(c) => (h0, c, 2 * h0),
                None => (layer.fan_out, 0, layer.fan_out),
            };
            let (Some(weight), Some(bias)) =
                (find(&format!("{name}.weight")), find(&format!("{name}.bias")))
            else {
                return Err(format!("tensors of layer {name} are missing"));
            };
            for r in 0..layer.fan_in {
                let row = layer.w + r * stride + start;
                self.params[row..row + fan_out]
                    .copy_from_slice(&weight.data[r * fan_out..(r + 1) * fan_out]);
            }
            self.params[layer.b + start..layer.b + start + fan_out].copy_from_slice(&bias.data);
        }
        Ok(())
    }
}
