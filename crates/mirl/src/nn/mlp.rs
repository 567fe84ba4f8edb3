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

use super::linalg::{MatMut, MatRef, add_bias_tanh, column_sums, orthogonal, through_tanh};
use super::matmul::matmul;
use super::optim::{Optimizer, OptimizerConfig};
use super::sparse::SparseBatch;
use super::{ActorCritic, FirstLayer, LossWeights, Tensor, UpdateBatch, UpdateStats};
use crate::base::field_error::FieldError;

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

/// Layer offsets: the fused first layer, then each branch's layers (the
/// last of a branch is its head, without tanh).
#[derive(Debug, Clone)]
struct Layers {
    first: Dense,
    actor: Vec<Dense>,
    critic: Vec<Dense>,
    h0: usize,
    obs_len: usize,
    /// How the first layer is computed (not part of the model: a setting).
    first_layer: FirstLayer,
}

impl Layers {
    /// A branch's layers and the first-layer columns that feed it.
    fn branch(&self, critic: bool) -> (&[Dense], usize) {
        if critic { (&self.critic, self.h0) } else { (&self.actor, 0) }
    }
}

/// Per-row values of every layer output (after tanh for hidden layers), or
/// the loss gradients with respect to them: `rows x width` buffers.
#[derive(Debug, Clone, Default)]
struct Activations {
    capacity: usize,
    first: Vec<f32>,
    actor: Vec<Vec<f32>>,
    critic: Vec<Vec<f32>>,
    /// The entries of the batch last read into these buffers that differ
    /// from their column's default (the sparse first layer's input).
    sparse: SparseBatch,
    /// The same for each step of a rollout (step t's rows at `t * n..`), so
    /// that the update can build its batch's from them.
    sparse_steps: Vec<SparseBatch>,
}

impl Activations {
    fn ensure(&mut self, layers: &Layers, rows: usize) {
        if rows <= self.capacity {
            return;
        }
        self.capacity = rows;
        self.first.resize(rows * 2 * layers.h0, 0.0);
        for (out, branch) in [(&mut self.actor, &layers.actor), (&mut self.critic, &layers.critic)]
        {
            out.resize(branch.len(), Vec::new());
            for (buffer, layer) in out.iter_mut().zip(branch) {
                buffer.resize(rows * layer.fan_out, 0.0);
            }
        }
    }
}

/// Which outputs a forward pass computes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Outputs {
    /// Logits and values.
    Both,
    /// Values alone: the critic's columns of the first layer and its branch
    /// (the same numbers as [`Outputs::Both`] gives them: every output is
    /// its own sum).
    Values,
}

/// The forward pass of `obs` (whole rows) into rows `offset..` of `acts`;
/// `step`, for a rollout's, keeps its sparse entries apart.
fn forward_rows(
    layers: &Layers,
    params: &[f32],
    acts: &mut Activations,
    obs: &[f32],
    offset: usize,
    step: Option<usize>,
    wanted: Outputs,
) {
    let d = layers.obs_len;
    assert_eq!(obs.len() % d, 0, "observation batch is not a whole number of rows");
    let rows = obs.len() / d;
    let (h0, width) = (layers.h0, 2 * layers.h0);
    acts.ensure(layers, offset + rows);
    let first_out = &mut acts.first[offset * width..(offset + rows) * width];
    let weight = layers.first.weight(params);
    // The first layer's columns this pass needs: all, or the critic's.
    let start = if wanted == Outputs::Values { h0 } else { 0 };
    let columns = width - start;
    match layers.first_layer {
        FirstLayer::Dense => matmul(
            MatRef::new(obs, rows, d),
            weight.columns(start, columns),
            MatMut::strided(first_out, rows, columns, width, start),
        ),
        FirstLayer::Sparse => {
            let sparse = match step {
                Some(t) => {
                    if acts.sparse_steps.len() <= t {
                        acts.sparse_steps.resize_with(t + 1, SparseBatch::default);
                    }
                    &mut acts.sparse_steps[t]
                }
                None => &mut acts.sparse,
            };
            sparse.read(obs, d);
            sparse.forward(weight.data, start..width, &mut first_out[start..], width);
        }
    }
    let bias = &params[layers.first.b + start..layers.first.b + width];
    if start == 0 {
        add_bias_tanh(first_out, bias, true);
    } else {
        for row in first_out.chunks_exact_mut(width) {
            add_bias_tanh(&mut row[start..], bias, true);
        }
    }
    for critic in [false, true] {
        if !critic && wanted == Outputs::Values {
            continue;
        }
        let (branch, columns) = layers.branch(critic);
        let outputs = if critic { &mut acts.critic } else { &mut acts.actor };
        let last = branch.len() - 1;
        for (i, layer) in branch.iter().enumerate() {
            let (before, after) = outputs.split_at_mut(i);
            let input = if i == 0 {
                MatRef { data: &acts.first[offset * width..], rows, cols: width, rs: width, cs: 1 }
                    .columns(columns, h0)
            } else {
                let prev = &before[i - 1][offset * layer.fan_in..(offset + rows) * layer.fan_in];
                MatRef::new(prev, rows, layer.fan_in)
            };
            let out = &mut after[0][offset * layer.fan_out..(offset + rows) * layer.fan_out];
            matmul(input, layer.weight(params), MatMut::new(out, rows, layer.fan_out));
            add_bias_tanh(out, &params[layer.b..layer.b + layer.fan_out], i != last);
        }
    }
}

/// Rows `offset..offset + rows` of the outputs: logits and values.
fn outputs(acts: &Activations, actions: usize, offset: usize, rows: usize) -> (&[f32], &[f32]) {
    let (a, c) = (acts.actor.len() - 1, acts.critic.len() - 1);
    (
        &acts.actor[a][offset * actions..(offset + rows) * actions],
        &acts.critic[c][offset..offset + rows],
    )
}

/// The fused actor-critic MLP. See the module documentation.
#[derive(Debug, Clone)]
pub struct FusedMlp {
    shape: MlpShape,
    params: Vec<f32>,
    grads: Vec<f32>,
    layers: Layers,
    optimizer: Optimizer,
    /// Activations of plain forward passes, and of updates whose batch was
    /// not forwarded step by step.
    scratch: Activations,
    /// Activations of the rollout being collected: step t at rows `t * n..`.
    rollout: Activations,
    /// Rows forwarded for each rollout step since the parameters last changed.
    rollout_steps: Vec<usize>,
    /// Loss gradients with respect to each layer output.
    deltas: Activations,
    /// Ranges of `grads` the last backward pass left at +0 (the rows of
    /// inputs a sparse batch never touched), for the optimiser to skip.
    zero_grads: Vec<std::ops::Range<usize>>,
}

/// Gains of SB3's orthogonal init.
const HIDDEN_GAIN: f64 = std::f64::consts::SQRT_2;
const POLICY_GAIN: f64 = 0.01;
const VALUE_GAIN: f64 = 1.0;

impl FusedMlp {
    /// A network of `shape` with orthogonal weights drawn from `seed`, zero
    /// biases, and fresh optimiser state. `shape.hidden` must not be empty
    /// and every size must be positive.
    pub fn new(shape: MlpShape, optimizer: OptimizerConfig, seed: u64) -> Result<Self, FieldError> {
        if shape.hidden.is_empty() || shape.hidden.contains(&0) {
            return Err(FieldError::new(
                "a2c.hidden",
                "must list one or more positive layer widths",
                &shape.hidden,
            ));
        }
        if shape.obs_len == 0 || shape.actions == 0 {
            return Err(FieldError::new(
                "network shape",
                "needs a non-empty observation and at least one action",
                (shape.obs_len, shape.actions),
            ));
        }
        optimizer.validate().map_err(|e| e.within("a2c.optimizer"))?;
        let h0 = shape.hidden[0];
        let mut len = 0;
        let mut dense = |fan_in: usize, fan_out: usize| {
            let d = Dense { w: len, b: len + fan_in * fan_out, fan_in, fan_out };
            len += fan_in * fan_out + fan_out;
            d
        };
        let first = dense(shape.obs_len, 2 * h0);
        let mut branch = |out: usize| {
            let mut layers: Vec<Dense> =
                shape.hidden.windows(2).map(|pair| dense(pair[0], pair[1])).collect();
            layers.push(dense(*shape.hidden.last().unwrap_or(&h0), out));
            layers
        };
        let actor = branch(shape.actions);
        let critic = branch(1);
        let layers = Layers {
            first,
            actor,
            critic,
            h0,
            obs_len: shape.obs_len,
            first_layer: FirstLayer::Dense,
        };
        let mut net = Self {
            params: vec![0.0; len],
            grads: vec![0.0; len],
            optimizer: Optimizer::new(optimizer, len),
            shape,
            layers,
            scratch: Activations::default(),
            rollout: Activations::default(),
            rollout_steps: Vec::new(),
            deltas: Activations::default(),
            zero_grads: Vec::new(),
        };
        net.initialise(seed);
        Ok(net)
    }

    /// The network's sizes.
    pub fn shape(&self) -> &MlpShape {
        &self.shape
    }

    /// How the first layer is computed.
    pub fn first_layer(&self) -> FirstLayer {
        self.layers.first_layer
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
        self.rollout_steps.clear();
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
        let (h0, d) = (self.layers.h0, self.layers.obs_len);
        // The fused first layer: actor columns then critic columns, each its
        // own orthogonal matrix as if they were separate layers.
        for part in 0..2 {
            let w = orthogonal(d, h0, HIDDEN_GAIN, &mut uniform);
            for r in 0..d {
                let row = self.layers.first.w + r * 2 * h0 + part * h0;
                self.params[row..row + h0].copy_from_slice(&w[r * h0..(r + 1) * h0]);
            }
        }
        for (branch, head_gain) in
            [(&self.layers.actor, POLICY_GAIN), (&self.layers.critic, VALUE_GAIN)]
        {
            let last = branch.len() - 1;
            for (i, layer) in branch.iter().enumerate() {
                let gain = if i == last { head_gain } else { HIDDEN_GAIN };
                let w = orthogonal(layer.fan_in, layer.fan_out, gain, &mut uniform);
                self.params[layer.w..layer.w + w.len()].copy_from_slice(&w);
            }
        }
    }

    /// A plain forward pass (both outputs) into the scratch activations.
    fn forward_scratch(&mut self, observations: &[f32]) {
        let (layers, params) = (&self.layers, &self.params);
        forward_rows(layers, params, &mut self.scratch, observations, 0, None, Outputs::Both);
    }

    /// The A2C loss gradient of `batch` into [`FusedMlp::gradients`]
    /// (unclipped), with the loss statistics; parameters are unchanged.
    pub fn compute_gradients(
        &mut self,
        batch: &UpdateBatch<'_>,
        weights: &LossWeights,
    ) -> UpdateStats {
        self.forward_scratch(batch.observations);
        let acts = std::mem::take(&mut self.scratch);
        let stats = self.gradients_from(&acts, batch, weights, 0);
        self.scratch = acts;
        stats
    }

    /// The gradient of `batch` given its forward activations in `acts`,
    /// which are those of `rollout_steps` rollout steps (or 0: one forward).
    fn gradients_from(
        &mut self,
        acts: &Activations,
        batch: &UpdateBatch<'_>,
        weights: &LossWeights,
        rollout_steps: usize,
    ) -> UpdateStats {
        let rows = batch.actions.len();
        assert!(
            batch.advantages.len() == rows
                && batch.returns.len() == rows
                && batch.observations.len() == rows * self.layers.obs_len,
            "update batch columns differ in length"
        );
        self.deltas.ensure(&self.layers, rows);
        let a = self.shape.actions;
        let inv = 1.0 / rows as f32;
        let mut stats = UpdateStats::default();
        let (logits, values) = outputs(acts, a, 0, rows);
        let last = self.layers.actor.len() - 1;
        let delta = &mut self.deltas.actor[last];
        let mut probs = vec![0.0f32; a];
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
                probs[j] = logp.exp();
                entropy -= probs[j] * logp;
            }
            let action = batch.actions[r] as usize;
            let adv = batch.advantages[r];
            stats.policy_loss -= adv * g[action] * inv;
            stats.entropy += entropy * inv;
            for (j, gj) in g.iter_mut().enumerate() {
                let logp = *gj;
                let p = probs[j];
                let onehot = if j == action { 1.0 } else { 0.0 };
                *gj = -adv * inv * (onehot - p) + weights.ent_coef * inv * p * (logp + entropy);
            }
        }
        let last = self.layers.critic.len() - 1;
        let delta = &mut self.deltas.critic[last];
        for r in 0..rows {
            let err = values[r] - batch.returns[r];
            stats.value_loss += err * err * inv;
            delta[r] = weights.vf_coef * 2.0 * err * inv;
        }
        self.backward(acts, batch.observations, rows, rollout_steps);
        stats.grad_norm = self.gradient_norm();
        stats
    }

    /// Back-propagates the output deltas already in place; `acts` are of
    /// `rollout_steps` rollout steps (or 0: one forward pass).
    fn backward(
        &mut self,
        acts: &Activations,
        observations: &[f32],
        rows: usize,
        rollout_steps: usize,
    ) {
        let (layers, params, grads, deltas) =
            (&self.layers, &self.params, &mut self.grads, &mut self.deltas);
        self.zero_grads.clear();
        let (h0, width) = (layers.h0, 2 * layers.h0);
        let first_out = &acts.first[..rows * width];
        for critic in [false, true] {
            let (branch, columns) = layers.branch(critic);
            let (outs, branch_deltas) = if critic {
                (&acts.critic, &mut deltas.critic)
            } else {
                (&acts.actor, &mut deltas.actor)
            };
            for i in (0..branch.len()).rev() {
                let layer = branch[i];
                let (before, after) = branch_deltas.split_at_mut(i);
                let delta = &after[0][..rows * layer.fan_out];
                let delta_m = MatRef::new(delta, rows, layer.fan_out);
                let input = if i == 0 {
                    MatRef { data: first_out, rows, cols: width, rs: width, cs: 1 }
                        .columns(columns, h0)
                } else {
                    MatRef::new(&outs[i - 1][..rows * layer.fan_in], rows, layer.fan_in)
                };
                let (gw, gb) = grads[layer.w..layer.b + layer.fan_out]
                    .split_at_mut(layer.fan_in * layer.fan_out);
                matmul(input.t(), delta_m, MatMut::new(gw, layer.fan_in, layer.fan_out));
                column_sums(delta, rows, layer.fan_out, gb);
                // Gradient into the layer's input, through its tanh.
                let weight_t = layer.weight(params).t();
                if i == 0 {
                    let out = MatMut::strided(&mut deltas.first, rows, h0, width, columns);
                    matmul(delta_m, weight_t, out);
                } else {
                    let prev = &mut before[i - 1][..rows * layer.fan_in];
                    matmul(delta_m, weight_t, MatMut::new(prev, rows, layer.fan_in));
                    through_tanh(prev, &outs[i - 1][..rows * layer.fan_in]);
                }
            }
        }
        let first_delta = &mut deltas.first[..rows * width];
        through_tanh(first_delta, first_out);
        let d = layers.obs_len;
        let (gw, gb) = grads[layers.first.w..layers.first.b + width].split_at_mut(d * width);
        let observations = &observations[..rows * d];
        let first_delta = &first_delta[..];
        column_sums(first_delta, rows, width, gb);
        match layers.first_layer {
            FirstLayer::Dense => matmul(
                MatRef::new(observations, rows, d).t(),
                MatRef::new(first_delta, rows, width),
                MatMut::new(gw, d, width),
            ),
            FirstLayer::Sparse => {
                match acts.sparse_steps.get(..rollout_steps) {
                    Some(parts) if rollout_steps > 0 => {
                        deltas.sparse.read_parts(parts, observations, d)
                    }
                    _ => deltas.sparse.read(observations, d),
                }
                deltas.sparse.weight_gradient(first_delta, gb, gw);
                for k in deltas.sparse.untouched_columns() {
                    let span = layers.first.w + k * width..layers.first.w + (k + 1) * width;
                    match self.zero_grads.last_mut() {
                        Some(last) if last.end == span.start => last.end = span.end,
                        _ => self.zero_grads.push(span),
                    }
                }
            }
        }
    }

    /// One step of weighted regression of the actor's outputs: row r's
    /// output for `actions[r]` towards `targets[r]`, with weight
    /// `weights[r]` (loss: sum of w (z - h)^2 / rows). This is how Deep TAMER
    /// trains H(s, a), the network's actor outputs read as predicted human
    /// signals; the critic is left as it is. Returns the loss before the step.
    pub fn regression_step(
        &mut self,
        observations: &[f32],
        actions: &[u8],
        targets: &[f32],
        weights: &[f32],
        lr: f32,
        max_grad_norm: f32,
    ) -> f32 {
        let rows = actions.len();
        assert!(
            targets.len() == rows
                && weights.len() == rows
                && observations.len() == rows * self.layers.obs_len,
            "regression batch columns differ in length"
        );
        if rows == 0 {
            return 0.0;
        }
        self.forward_scratch(observations);
        let acts = std::mem::take(&mut self.scratch);
        self.deltas.ensure(&self.layers, rows);
        let a = self.shape.actions;
        let (outputs, _) = outputs(&acts, a, 0, rows);
        let inv = 1.0 / rows as f32;
        let mut loss = 0.0;
        let last = self.layers.actor.len() - 1;
        let delta = &mut self.deltas.actor[last][..rows * a];
        delta.fill(0.0);
        for r in 0..rows {
            let j = r * a + actions[r] as usize;
            let err = outputs[j] - targets[r];
            loss += weights[r] * err * err * inv;
            delta[j] = 2.0 * weights[r] * err * inv;
        }
        let last = self.layers.critic.len() - 1;
        self.deltas.critic[last][..rows].fill(0.0);
        self.backward(&acts, observations, rows, 0);
        self.scratch = acts;
        let norm = self.gradient_norm();
        let stats = UpdateStats { policy_loss: loss, grad_norm: norm, ..UpdateStats::default() };
        let clip = LossWeights { ent_coef: 0.0, vf_coef: 0.0, max_grad_norm };
        self.apply(&stats, &clip, lr);
        loss
    }

    /// Draws the actor's head afresh (orthogonal, `gain`, zero bias): a new
    /// output layer on top of kept hidden layers.
    pub fn reinitialise_actor_head(&mut self, seed: u64, gain: f64) {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut uniform = move || ((rng.next_u64() >> 11) as f64 + 1.0) / (1u64 << 53) as f64;
        if let Some(head) = self.layers.actor.last().copied() {
            let w = orthogonal(head.fan_in, head.fan_out, gain, &mut uniform);
            self.params[head.w..head.w + w.len()].copy_from_slice(&w);
            self.params[head.b..head.b + head.fan_out].fill(0.0);
        }
        self.rollout_steps.clear();
    }

    /// The L2 norm of the last backward pass's gradient (its known-zero
    /// rows not read).
    fn gradient_norm(&self) -> f32 {
        super::linalg::sum_of_squares_except(&self.grads, &self.zero_grads).sqrt() as f32
    }

    /// Clips the gradient and takes the optimiser step.
    fn apply(&mut self, stats: &UpdateStats, weights: &LossWeights, lr: f32) {
        // PyTorch's clip_grad_norm_: scale by max / (norm + 1e-6) when below
        // 1 (the optimiser scales each entry as it reads it).
        let clip = weights.max_grad_norm / (stats.grad_norm + 1e-6);
        let clips = weights.max_grad_norm > 0.0 && weights.max_grad_norm.is_finite() && clip < 1.0;
        let (grads, zeros) = (&self.grads, &self.zero_grads);
        self.optimizer.step_with_zeros(&mut self.params, grads, clips.then_some(clip), lr, zeros);
        self.rollout_steps.clear();
    }

    /// The layers as (name, dense, first-layer columns) in checkpoint order.
    fn named_layers(&self) -> Vec<(String, Dense, Option<usize>)> {
        // The fused first layer appears as two tensors, actor.0 and critic.0,
        // each its block of h0 columns.
        let mut out = Vec::new();
        for critic in [false, true] {
            let prefix = if critic { "critic" } else { "actor" };
            let (branch, columns) = self.layers.branch(critic);
            out.push((format!("{prefix}.0"), self.layers.first, Some(columns)));
            for (i, layer) in branch.iter().enumerate() {
                out.push((format!("{prefix}.{}", i + 1), *layer, None));
            }
        }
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
        self.forward_scratch(observations);
        outputs(&self.scratch, self.shape.actions, 0, observations.len() / self.layers.obs_len)
    }

    fn values(&mut self, observations: &[f32]) -> &[f32] {
        let (layers, params) = (&self.layers, &self.params);
        forward_rows(layers, params, &mut self.scratch, observations, 0, None, Outputs::Values);
        let rows = observations.len() / self.layers.obs_len;
        outputs(&self.scratch, self.shape.actions, 0, rows).1
    }

    fn forward_step(&mut self, step: usize, observations: &[f32]) -> (&[f32], &[f32]) {
        let rows = observations.len() / self.layers.obs_len;
        if step == 0 {
            self.rollout_steps.clear();
        }
        if self.rollout_steps.len() == step && self.rollout_steps.iter().all(|&r| r == rows) {
            forward_rows(
                &self.layers,
                &self.params,
                &mut self.rollout,
                observations,
                step * rows,
                Some(step),
                Outputs::Both,
            );
            self.rollout_steps.push(rows);
            outputs(&self.rollout, self.shape.actions, step * rows, rows)
        } else {
            // Out of order: forget the rollout and answer like `forward`.
            self.rollout_steps.clear();
            self.rollout_steps.push(usize::MAX);
            self.forward(observations)
        }
    }

    fn update(&mut self, batch: &UpdateBatch<'_>, weights: &LossWeights, lr: f32) -> UpdateStats {
        let stats = self.compute_gradients(batch, weights);
        self.apply(&stats, weights, lr);
        stats
    }

    fn update_rollout(
        &mut self,
        batch: &UpdateBatch<'_>,
        weights: &LossWeights,
        lr: f32,
    ) -> UpdateStats {
        let forwarded: usize = self.rollout_steps.iter().map(|&r| r.min(usize::MAX / 2)).sum();
        let whole = !self.rollout_steps.is_empty()
            && !self.rollout_steps.contains(&usize::MAX)
            && forwarded == batch.actions.len();
        if !whole {
            return self.update(batch, weights, lr);
        }
        let acts = std::mem::take(&mut self.rollout);
        let steps = self.rollout_steps.len();
        let stats = self.gradients_from(&acts, batch, weights, steps);
        self.rollout = acts;
        self.apply(&stats, weights, lr);
        stats
    }

    fn reset_optimizer(&mut self) {
        self.optimizer.reset();
    }

    fn set_first_layer(&mut self, first_layer: FirstLayer) {
        self.layers.first_layer = first_layer;
        // Activations kept from the other path must not meet this one's.
        self.rollout_steps.clear();
    }

    fn tensors(&self) -> Vec<Tensor> {
        let h0 = self.layers.h0;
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
        let h0 = self.layers.h0;
        self.rollout_steps.clear();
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
