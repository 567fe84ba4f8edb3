//! The rollout buffer of an on-policy learner, and the GAE it computes.
//!
//! As in Stable-Baselines3, generalised advantage estimation belongs to the
//! buffer: it holds `n_steps x copies` transitions (row `t * copies + i`),
//! and `compute_advantages` walks them backwards once the value of the
//! observation after the last step is known. A step whose episode ended
//! (terminated or truncated) does not bootstrap from the next row, which
//! belongs to a new episode; truncation's bootstrap is folded into the
//! reward by the collector (`r + gamma V(final obs)`), as SB3 does.

/// Transitions of one rollout, with their advantages and value targets.
#[derive(Debug, Clone)]
pub struct RolloutBuffer {
    n_steps: usize,
    copies: usize,
    obs_len: usize,
    /// Observations, `rows x obs_len`.
    pub observations: Vec<f32>,
    /// Actions taken.
    pub actions: Vec<u8>,
    /// Rewards received (with truncation bootstraps folded in).
    pub rewards: Vec<f32>,
    /// V(s) at collection time.
    pub values: Vec<f32>,
    /// Whether the episode ended at this step.
    pub dones: Vec<bool>,
    /// GAE advantages.
    pub advantages: Vec<f32>,
    /// Advantages + values: the critic's targets.
    pub returns: Vec<f32>,
}

impl RolloutBuffer {
    /// An empty buffer for `n_steps` steps of `copies` copies.
    pub fn new(n_steps: usize, copies: usize, obs_len: usize) -> Self {
        let rows = n_steps * copies;
        Self {
            n_steps,
            copies,
            obs_len,
            observations: vec![0.0; rows * obs_len],
            actions: vec![0; rows],
            rewards: vec![0.0; rows],
            values: vec![0.0; rows],
            dones: vec![false; rows],
            advantages: vec![0.0; rows],
            returns: vec![0.0; rows],
        }
    }

    /// Steps per rollout.
    pub fn n_steps(&self) -> usize {
        self.n_steps
    }

    /// Rows (`n_steps x copies`).
    pub fn rows(&self) -> usize {
        self.n_steps * self.copies
    }

    /// The observation rows of step `t`, to fill.
    pub fn observations_at(&mut self, t: usize) -> &mut [f32] {
        let n = self.copies * self.obs_len;
        &mut self.observations[t * n..(t + 1) * n]
    }

    /// The range of rows of step `t`.
    pub fn step_rows(&self, t: usize) -> std::ops::Range<usize> {
        t * self.copies..(t + 1) * self.copies
    }

    /// GAE(gamma, lambda) over the buffer, given V of the observations after
    /// the last step (one per copy).
    pub fn compute_advantages(&mut self, last_values: &[f32], gamma: f32, lambda: f32) {
        assert_eq!(last_values.len(), self.copies, "one last value per copy");
        for (i, &last_value) in last_values.iter().enumerate() {
            let mut gae = 0.0f32;
            for t in (0..self.n_steps).rev() {
                let row = t * self.copies + i;
                let next_value =
                    if t + 1 == self.n_steps { last_value } else { self.values[row + self.copies] };
                let not_done = if self.dones[row] { 0.0 } else { 1.0 };
                let delta = self.rewards[row] + gamma * next_value * not_done - self.values[row];
                gae = delta + gamma * lambda * not_done * gae;
                self.advantages[row] = gae;
                self.returns[row] = gae + self.values[row];
            }
        }
    }
}

/// One vectorised step waiting for its feedback to be final (a session's
/// steps have one copy).
#[derive(Debug, Clone)]
pub struct HeldStep {
    /// The observation the step left, per copy.
    pub observations: Vec<f32>,
    /// The action taken, per copy.
    pub actions: Vec<u8>,
    /// The value estimate of the observation, per copy.
    pub values: Vec<f32>,
    /// The reward so far, per copy.
    pub rewards: Vec<f32>,
    /// Whether the episode ended with it, per copy.
    pub dones: Vec<bool>,
    /// Whether its reward is final, per copy.
    pub ready: Vec<bool>,
}

impl HeldStep {
    /// `copies` steps of observations `obs_len` long, all zero.
    pub fn new(copies: usize, obs_len: usize) -> Self {
        Self {
            observations: vec![0.0; copies * obs_len],
            actions: vec![0; copies],
            values: vec![0.0; copies],
            rewards: vec![0.0; copies],
            dones: vec![false; copies],
            ready: vec![false; copies],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_by_hand() {
        // One copy, 3 steps, gamma 0.9, lambda 0.5, no episode end.
        let mut b = RolloutBuffer::new(3, 1, 1);
        b.rewards = vec![1.0, 0.0, 2.0];
        b.values = vec![0.5, 1.0, 1.5];
        b.compute_advantages(&[2.0], 0.9, 0.5);
        // deltas: d2 = 2 + 0.9*2 - 1.5 = 2.3; d1 = 0 + 0.9*1.5 - 1 = 0.35;
        // d0 = 1 + 0.9*1 - 0.5 = 1.4.
        // A2 = 2.3; A1 = 0.35 + 0.45*2.3 = 1.385; A0 = 1.4 + 0.45*1.385 = 2.02325.
        let want = [2.02325, 1.385, 2.3];
        for (a, w) in b.advantages.iter().zip(want) {
            assert!((a - w).abs() < 1e-5, "{:?}", b.advantages);
        }
        assert!((b.returns[0] - 2.52325).abs() < 1e-5);
    }

    #[test]
    fn an_episode_end_cuts_the_bootstrap() {
        // Two copies, 2 steps; copy 0's episode ends at step 0.
        let mut b = RolloutBuffer::new(2, 2, 1);
        b.rewards = vec![1.0, 1.0, 0.0, 0.0];
        b.values = vec![0.0, 0.0, 5.0, 5.0];
        b.dones = vec![true, false, false, false];
        b.compute_advantages(&[10.0, 10.0], 0.5, 1.0);
        // Copy 0, t = 0: ended, so A = r - V = 1 (no 0.5 * 5, no later terms).
        assert!((b.advantages[0] - 1.0).abs() < 1e-6);
        // Copy 1, t = 1: 0 + 0.5 * 10 - 5 = 0; t = 0: 1 + 0.5 * 5 - 0 + 0.5 * 0 = 3.5.
        assert!((b.advantages[3] - 0.0).abs() < 1e-6);
        assert!((b.advantages[1] - 3.5).abs() < 1e-6);
        // lambda 1 => returns are discounted reward sums bootstrapped at the end.
        assert!((b.returns[1] - (1.0 + 0.5 * (0.0 + 0.5 * 10.0))).abs() < 1e-6);
    }
}
