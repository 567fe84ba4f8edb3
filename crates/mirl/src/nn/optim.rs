//! RMSprop and Adam over one flat parameter vector, with PyTorch's update
//! rules (those Stable-Baselines3 runs): RMSprop adds `eps` outside the
//! square root, Adam corrects both moments for bias.

use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, positive};

/// Which optimiser, with its settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum OptimizerConfig {
    /// `v = alpha v + (1 - alpha) g^2; p -= lr g / (sqrt(v) + eps)`.
    /// SB3's A2C default: alpha 0.99, eps 1e-5.
    Rmsprop {
        /// Smoothing constant of the squared-gradient average.
        alpha: f32,
        /// Added to the denominator, outside the square root.
        eps: f32,
    },
    /// Adam with bias correction.
    Adam {
        /// First-moment decay.
        beta1: f32,
        /// Second-moment decay.
        beta2: f32,
        /// Added to the denominator, outside the square root.
        eps: f32,
    },
}

impl Default for OptimizerConfig {
    fn default() -> Self {
        Self::Rmsprop { alpha: 0.99, eps: 1e-5 }
    }
}

impl OptimizerConfig {
    /// Values the optimiser keeps per parameter (RMSprop one, Adam two).
    pub fn state_copies(&self) -> usize {
        match self {
            OptimizerConfig::Rmsprop { .. } => 1,
            OptimizerConfig::Adam { .. } => 2,
        }
    }

    /// Checks the settings; the error names the field within the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        let in_unit = |name: &str, v: f32| {
            if (0.0..1.0).contains(&v) {
                Ok(())
            } else {
                Err(FieldError::new(name, "must be in [0, 1)", v))
            }
        };
        match *self {
            Self::Rmsprop { alpha, eps } => {
                in_unit("alpha", alpha)?;
                positive("eps", eps)
            }
            Self::Adam { beta1, beta2, eps } => {
                in_unit("beta1", beta1)?;
                in_unit("beta2", beta2)?;
                positive("eps", eps)
            }
        }
    }
}

/// Optimiser state for a flat parameter vector.
#[derive(Debug, Clone)]
pub struct Optimizer {
    config: OptimizerConfig,
    first: Vec<f32>,
    second: Vec<f32>,
    steps: u64,
}

impl Optimizer {
    /// Fresh state for `len` parameters.
    pub fn new(config: OptimizerConfig, len: usize) -> Self {
        let first = match config {
            OptimizerConfig::Adam { .. } => vec![0.0; len],
            OptimizerConfig::Rmsprop { .. } => Vec::new(),
        };
        Self { config, first, second: vec![0.0; len], steps: 0 }
    }

    /// Forgets all state (a new training phase starts).
    pub fn reset(&mut self) {
        self.first.fill(0.0);
        self.second.fill(0.0);
        self.steps = 0;
    }

    /// One step: `params -= update(grads)`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32], lr: f32) {
        self.step_with_zeros(params, grads, None, lr, &[]);
    }

    /// [`Optimizer::step`] on the gradient `grads * grad_scale` (each entry
    /// `g * scale`, rounded, as scaling the gradient first would give: the
    /// gradient clip's factor, without a pass over the gradient of its own),
    /// told that `zeros` (ascending, disjoint ranges) are all +0: RMSprop's
    /// rule there is `v = alpha v` and p unchanged (+0 added, +0
    /// subtracted), which is what it then computes, without the square
    /// roots and divisions; Adam's moments still move p, so it takes its
    /// full rule everywhere. The result is the same bits as
    /// [`Optimizer::step`] on the scaled gradient.
    pub fn step_with_zeros(
        &mut self,
        params: &mut [f32],
        grads: &[f32],
        grad_scale: Option<f32>,
        lr: f32,
        zeros: &[std::ops::Range<usize>],
    ) {
        debug_assert!(zeros.iter().all(|z| grads[z.clone()].iter().all(|g| g.to_bits() == 0)));
        debug_assert!(zeros.windows(2).all(|w| w[0].end <= w[1].start));
        self.steps += 1;
        // Elementwise, so the same at every vector width.
        let (config, steps) = (self.config, self.steps);
        let (first, second) = (&mut self.first, &mut self.second);
        let zeros = match config {
            OptimizerConfig::Rmsprop { .. } => zeros,
            OptimizerConfig::Adam { .. } => &[],
        };
        super::linalg::with_vectors(
            #[inline(always)]
            || {
                let mut done = 0;
                for zero in zeros.iter().chain(std::iter::once(&(params.len()..params.len()))) {
                    let live = done..zero.start;
                    let state = State {
                        config,
                        steps,
                        first: first.get_mut(live.clone()).unwrap_or_default(),
                        second: &mut second[live.clone()],
                        params: &mut params[live.clone()],
                        grads: &grads[live],
                        lr,
                    };
                    match grad_scale {
                        Some(scale) => state.apply(
                            #[inline(always)]
                            |g| g * scale,
                        ),
                        None => state.apply(
                            #[inline(always)]
                            |g| g,
                        ),
                    }
                    if let OptimizerConfig::Rmsprop { alpha, .. } = config {
                        second[zero.clone()].iter_mut().for_each(|v| *v *= alpha);
                    }
                    done = zero.end;
                }
            },
        );
    }
}

/// One range of the parameters, for one step.
struct State<'a> {
    config: OptimizerConfig,
    steps: u64,
    first: &'a mut [f32],
    second: &'a mut [f32],
    params: &'a mut [f32],
    grads: &'a [f32],
    lr: f32,
}

impl State<'_> {
    /// The step, on the gradient `gradient(g)` of each stored `g`.
    #[inline(always)]
    fn apply(self, gradient: impl Fn(f32) -> f32) {
        let Self { config, steps, first, second, params, grads, lr } = self;
        match config {
            OptimizerConfig::Rmsprop { alpha, eps } => {
                for ((p, &g), v) in params.iter_mut().zip(grads).zip(second.iter_mut()) {
                    let g = gradient(g);
                    *v = alpha * *v + (1.0 - alpha) * g * g;
                    *p -= lr * g / (v.sqrt() + eps);
                }
            }
            OptimizerConfig::Adam { beta1, beta2, eps } => {
                let t = steps as i32;
                let c1 = 1.0 - beta1.powi(t);
                let c2 = 1.0 - beta2.powi(t);
                let step = lr / c1;
                let c2_sqrt = c2.sqrt();
                for (((p, &g), m), v) in
                    params.iter_mut().zip(grads).zip(first.iter_mut()).zip(second.iter_mut())
                {
                    let g = gradient(g);
                    *m = beta1 * *m + (1.0 - beta1) * g;
                    *v = beta2 * *v + (1.0 - beta2) * g * g;
                    *p -= step * *m / (v.sqrt() / c2_sqrt + eps);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rmsprop_first_step_by_hand() {
        let mut opt = Optimizer::new(OptimizerConfig::default(), 1);
        let mut p = [1.0f32];
        opt.step(&mut p, &[2.0], 0.1);
        // v = 0.01 * 4 = 0.04; p = 1 - 0.1 * 2 / (0.2 + 1e-5)
        let expected = 1.0 - 0.1 * 2.0 / (0.04f32.sqrt() + 1e-5);
        assert!((p[0] - expected).abs() < 1e-6);
    }

    #[test]
    fn rmsprop_is_its_rule_entry_by_entry_at_every_vector_width() {
        // 40 parameters (two vectors of 16 and a tail), zero gradients of
        // both signs among them, against the rule applied one at a time.
        let config = OptimizerConfig::default();
        let OptimizerConfig::Rmsprop { alpha, eps } = config else { unreachable!() };
        let mut opt = Optimizer::new(config, 40);
        let mut p: Vec<f32> =
            (0..40).map(|i| if i == 20 { -0.0 } else { i as f32 * 0.1 }).collect();
        let mut v: Vec<f32> = vec![0.0; 40];
        let first: Vec<f32> = (0..40).map(|i| (i as f32 - 20.0) * 0.03).collect();
        let mut zeros = vec![0.0f32; 40];
        zeros[20] = -0.0;
        for (step, g) in [&first, &zeros].into_iter().enumerate() {
            opt.step(&mut p, g, 0.01);
            for i in 0..40 {
                v[i] = alpha * v[i] + (1.0 - alpha) * g[i] * g[i];
            }
            assert_eq!(opt.second, v, "step {step}");
        }
        let mut by_hand: Vec<f32> =
            (0..40).map(|i| if i == 20 { -0.0 } else { i as f32 * 0.1 }).collect();
        let mut w = [0.0f32; 40];
        for g in [&first, &zeros] {
            for i in 0..40 {
                w[i] = alpha * w[i] + (1.0 - alpha) * g[i] * g[i];
                by_hand[i] -= 0.01 * g[i] / (w[i].sqrt() + eps);
            }
        }
        let bits = |x: &[f32]| x.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&p), bits(&by_hand));
    }

    /// RMSprop (SB3's A2C settings) and Adam (the usual ones).
    fn both_optimizers() -> [OptimizerConfig; 2] {
        [OptimizerConfig::default(), OptimizerConfig::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 }]
    }

    /// 100 gradient entries of both signs, `step` apart, +0 in `zeros`.
    fn gradient_with_zeros(step: f32, zeros: &[std::ops::Range<usize>]) -> Vec<f32> {
        let mut grads: Vec<f32> = (0..100).map(|i| ((i * 37 % 23) as f32 - 11.0) * step).collect();
        for z in zeros {
            grads[z.clone()].fill(0.0);
        }
        grads
    }

    #[test]
    fn a_step_told_of_zero_gradients_is_the_full_step() {
        for config in both_optimizers() {
            let zeros = [0..7, 20..36, 36..40, 99..100];
            let grads = gradient_with_zeros(0.01, &zeros);
            let (mut full, mut told) = (Optimizer::new(config, 100), Optimizer::new(config, 100));
            let start: Vec<f32> = (0..100).map(|i| i as f32 * 0.1 - 3.0).collect();
            let (mut p, mut q) = (start.clone(), start);
            for step in 0..3 {
                // A first step of non-zero gradients everywhere, so that v
                // is not zero where the later steps skip.
                let g: Vec<f32> = if step == 0 { vec![0.5; 100] } else { grads.clone() };
                let z: &[std::ops::Range<usize>] = if step == 0 { &[] } else { &zeros };
                full.step(&mut p, &g, 0.01);
                told.step_with_zeros(&mut q, &g, None, 0.01, z);
                let bits = |x: &[f32]| x.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&p), bits(&q), "{config:?} step {step}");
                assert_eq!(bits(&full.second), bits(&told.second), "{config:?} step {step}");
                assert_eq!(bits(&full.first), bits(&told.first), "{config:?} step {step}");
            }
            assert!(told.second[0] > 0.0, "the skipped state moved");
        }
    }

    #[test]
    fn a_scaled_step_is_the_step_on_the_scaled_gradient() {
        for config in both_optimizers() {
            let zeros = [3..9, 40..64];
            let grads = gradient_with_zeros(0.013, &zeros);
            let scale = 0.371_f32;
            let scaled: Vec<f32> = grads.iter().map(|g| g * scale).collect();
            let (mut by_hand, mut told) =
                (Optimizer::new(config, 100), Optimizer::new(config, 100));
            let start: Vec<f32> = (0..100).map(|i| i as f32 * 0.1 - 3.0).collect();
            let (mut p, mut q) = (start.clone(), start.clone());
            for step in 0..3 {
                by_hand.step(&mut p, &scaled, 0.01);
                told.step_with_zeros(&mut q, &grads, Some(scale), 0.01, &zeros);
                let bits = |x: &[f32]| x.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                assert_eq!(bits(&p), bits(&q), "{config:?} step {step}");
                assert_eq!(bits(&by_hand.second), bits(&told.second), "{config:?} step {step}");
            }
            // The scale was applied: unscaled, the parameters move further.
            let mut unscaled = Optimizer::new(config, 100);
            let mut r = start;
            unscaled.step(&mut r, &grads, 0.01);
            assert_ne!(r, q);
        }
    }

    #[test]
    fn adam_first_step_moves_by_lr() {
        let config = OptimizerConfig::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 };
        let mut opt = Optimizer::new(config, 2);
        let mut p = [0.0f32, 0.0];
        opt.step(&mut p, &[3.0, -0.5], 0.01);
        // Bias-corrected first step is lr * sign(g).
        assert!((p[0] + 0.01).abs() < 1e-6 && (p[1] - 0.01).abs() < 1e-6, "{p:?}");
    }

    #[test]
    fn minimises_a_quadratic() {
        for config in both_optimizers() {
            let mut opt = Optimizer::new(config, 1);
            let mut p = [5.0f32];
            for _ in 0..2000 {
                let g = [2.0 * (p[0] - 1.0)];
                opt.step(&mut p, &g, 0.01);
            }
            assert!((p[0] - 1.0).abs() < 0.05, "{config:?}: {p:?}");
        }
    }
}
