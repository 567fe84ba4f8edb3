//! The network engine behind the learners, and the seam it sits behind.
//!
//! [`ActorCritic`] is what A2C needs from a network: a batched forward pass
//! (action logits and state values) and one gradient step on the A2C loss.
//! The default engine, [`FusedMlp`], is our own: two tanh MLPs (actor and
//! critic) with an analytic backward pass, gradient clipping and the
//! optimiser fused into one allocation-free update, because on networks
//! this small a framework's per-operation overhead costs more than the
//! arithmetic. An autograd backend (say, candle on a GPU for larger
//! networks) can implement the same trait without touching the algorithm.

pub mod linalg;
#[cfg(target_arch = "x86_64")]
mod simd;
mod matmul;
mod mlp;
pub mod optim;
mod sparse;
pub mod sets;

pub use mlp::{FusedMlp, MlpShape};
pub use optim::{Optimizer, OptimizerConfig};

use serde::{Deserialize, Serialize};

/// How a network computes its first layer (`a2c.first_layer`). Both compute
/// the same function and differ only in summation order, so in the last
/// bits; each is deterministic on its own (the same bits on every CPU).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FirstLayer {
    /// One matrix product over every input (the reference).
    Dense,
    /// From the entries that differ from their column's majority value (0
    /// or 1) alone: a gather-add forward and a weight gradient that touches
    /// only their rows (see `nn/sparse.rs`). The observations are mostly one
    /// value (the grid view zeros but for at most 13 of 259, the egocentric
    /// one its blocked border of ones and a few fruits), so this is faster:
    /// the default.
    #[default]
    Sparse,
}

/// One named parameter tensor (row-major), as checkpoints store them.
#[derive(Debug, Clone, PartialEq)]
pub struct Tensor {
    /// A stable name, e.g. `actor.0.weight`.
    pub name: String,
    /// Its shape, e.g. `[259, 64]` (weights are `[fan_in, fan_out]`).
    pub shape: Vec<usize>,
    /// Its values, row-major.
    pub data: Vec<f32>,
}

/// The loss weights of one A2C update (Stable-Baselines3's names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LossWeights {
    /// Weight of the entropy bonus.
    pub ent_coef: f32,
    /// Weight of the value loss.
    pub vf_coef: f32,
    /// Clip the gradient's global L2 norm to this.
    pub max_grad_norm: f32,
}

/// A batch for one A2C update.
#[derive(Debug, Clone, Copy)]
pub struct UpdateBatch<'a> {
    /// Observations, `len x obs_len`.
    pub observations: &'a [f32],
    /// The action taken at each.
    pub actions: &'a [u8],
    /// Advantage estimates.
    pub advantages: &'a [f32],
    /// Value targets (advantages + old values).
    pub returns: &'a [f32],
}

/// What one update measured (before the step).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct UpdateStats {
    /// `-mean(advantage * log pi(a|s))`.
    pub policy_loss: f32,
    /// `mean((return - V(s))^2)`.
    pub value_loss: f32,
    /// Mean policy entropy (nats).
    pub entropy: f32,
    /// Global gradient norm before clipping.
    pub grad_norm: f32,
}

/// What A2C needs from a network.
pub trait ActorCritic: Send {
    /// Observation length.
    fn obs_len(&self) -> usize;
    /// Number of discrete actions.
    fn action_count(&self) -> usize;
    /// Forward pass over `observations.len() / obs_len` rows: the action
    /// logits (`rows x actions`) and state values (`rows`).
    fn forward(&mut self, observations: &[f32]) -> (&[f32], &[f32]);
    /// The state values of `observations`, exactly as
    /// [`ActorCritic::forward`] gives them; an engine may skip the actor.
    fn values(&mut self, observations: &[f32]) -> &[f32] {
        self.forward(observations).1
    }
    /// The forward pass of rollout step `step` (0, 1, ... in order, the same
    /// number of rows each). An engine may keep its activations so that
    /// [`ActorCritic::update_rollout`] need not compute them again; by
    /// default this is [`ActorCritic::forward`].
    fn forward_step(&mut self, step: usize, observations: &[f32]) -> (&[f32], &[f32]) {
        let _ = step;
        self.forward(observations)
    }
    /// One gradient step on the A2C loss, with learning rate `lr`.
    fn update(&mut self, batch: &UpdateBatch<'_>, weights: &LossWeights, lr: f32) -> UpdateStats;
    /// [`ActorCritic::update`] on a batch whose rows are, in order, exactly
    /// the observations given to `forward_step` since the last update. The
    /// result is the same; an engine may reuse the rollout's activations.
    fn update_rollout(
        &mut self,
        batch: &UpdateBatch<'_>,
        weights: &LossWeights,
        lr: f32,
    ) -> UpdateStats {
        self.update(batch, weights, lr)
    }
    /// Forgets the optimiser's state (a new training phase).
    fn reset_optimizer(&mut self);
    /// Chooses how the first layer is computed; an engine with one way
    /// ignores this.
    fn set_first_layer(&mut self, first_layer: FirstLayer) {
        let _ = first_layer;
    }
    /// The parameters as named tensors.
    fn tensors(&self) -> Vec<Tensor>;
    /// Overwrites the parameters from named tensors of the same names and
    /// shapes (as [`ActorCritic::tensors`] gives them).
    fn load_tensors(&mut self, tensors: &[Tensor]) -> Result<(), String>;
}
