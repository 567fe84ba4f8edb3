//! What training costs, counted rather than timed: the FLOPs and bytes of
//! an A2C step, and this core's peak, so that `mirl bench train`'s
//! throughput reads as a fraction of what the machine can do and the next
//! speed-up is aimed at the real bottleneck.
//!
//! The count follows the engine (`nn/mlp.rs`): per environment step one row
//! is forwarded during the rollout (its activations are kept, so the
//! update does not forward again), then the update computes the weight
//! gradients of every layer and the input gradients of every layer but the
//! first (nobody needs the observation's gradient). A multiply-add is two
//! FLOPs. The sparse first layer replaces the dense product by a gather-add
//! over the row's active inputs (one add per active input and output) and
//! its weight gradient by those rows alone (a multiply-add each).
//! Elementwise work (tanh, softmax, the optimiser) is left out of the FLOPs
//! and counted in the bytes.

use std::time::Instant;

use serde::Serialize;

use crate::nn::MlpShape;

/// The arithmetic and memory traffic of one training step.
#[derive(Debug, Clone, Serialize)]
pub struct StepCost {
    /// Parameters of the network (actor and critic).
    pub params: u64,
    /// Multiply-adds of one row's forward pass, every layer.
    pub forward_macs_per_row: u64,
    /// Of which the first layer's (both branches, dense).
    pub first_layer_macs_per_row: u64,
    /// The inputs per observation the sparse first layer reads (those that
    /// differ from their column's majority value), measured on the env.
    pub active_inputs_per_row: f64,
    /// FLOPs of one env step of training with the dense first layer.
    pub flops_per_step_dense: f64,
    /// The same with the sparse first layer.
    pub flops_per_step_sparse: f64,
    /// Bytes read and written per env step: the weights by each rollout
    /// forward (shared by its `copies` rows), then per update the weights,
    /// gradients and optimiser state (shared by its `rows`), and each row's
    /// observation (read twice: forward and weight gradient) and
    /// activations (written, then read twice).
    pub bytes_per_step: f64,
}

/// Counts one training step of a network of `shape` (f32), with rollouts
/// of `copies` rows, updates of `rows` rows, an optimiser keeping
/// `state_copies` values per parameter, and `active` active inputs per row.
pub fn step_cost(
    shape: &MlpShape,
    copies: usize,
    rows: usize,
    state_copies: usize,
    active: f64,
) -> StepCost {
    let d = shape.obs_len as u64;
    let h0 = shape.hidden.first().copied().unwrap_or(0) as u64;
    // One branch after the first layer: hidden to hidden, then to its outputs.
    let branch = |outputs: u64| -> (u64, u64) {
        let mut macs = 0;
        let mut params = 0;
        let widths: Vec<u64> = shape.hidden.iter().map(|&h| h as u64).collect();
        for pair in widths.windows(2) {
            macs += pair[0] * pair[1];
            params += pair[0] * pair[1] + pair[1];
        }
        let last = widths.last().copied().unwrap_or(0);
        (macs + last * outputs, params + last * outputs + outputs)
    };
    let (actor_macs, actor_params) = branch(shape.actions as u64);
    let (critic_macs, critic_params) = branch(1);
    let first = d * 2 * h0;
    let rest = actor_macs + critic_macs;
    let params = first + 2 * h0 + actor_params + critic_params;
    let hidden_width: u64 = 2 * shape.hidden.iter().map(|&h| h as u64).sum::<u64>();
    let f32_bytes = 4.0;
    let weights = params as f64 * f32_bytes;
    // Per update: weights read (backward), gradients written then read
    // (clip, step), weights and optimiser state read and written.
    let update_bytes = weights * (1.0 + 2.0 + 2.0 + 2.0 * state_copies as f64);
    let row_bytes = f32_bytes * (2.0 * d as f64 + 3.0 * hidden_width as f64);
    StepCost {
        params,
        forward_macs_per_row: first + rest,
        first_layer_macs_per_row: first,
        active_inputs_per_row: active,
        flops_per_step_dense: (4 * first + 6 * rest) as f64,
        flops_per_step_sparse: 3.0 * active * (2 * h0) as f64 + (6 * rest) as f64,
        bytes_per_step: weights / copies.max(1) as f64
            + update_bytes / rows.max(1) as f64
            + row_bytes,
    }
}

/// The mean number of entries per row of `obs` (rows of `len`) that differ
/// from their column's majority value, as the sparse first layer reads them.
pub fn active_inputs(obs: &[f32], len: usize) -> f64 {
    let rows = obs.len() / len.max(1);
    if rows == 0 {
        return 0.0;
    }
    let mut active = 0usize;
    for j in 0..len {
        let ones = (0..rows).filter(|&i| obs[i * len + j] == 1.0).count();
        let majority = if 2 * ones > rows { 1.0 } else { 0.0 };
        active += (0..rows).filter(|&i| obs[i * len + j] != majority).count();
    }
    active as f64 / rows as f64
}

/// What one core of this machine can compute, measured.
#[derive(Debug, Clone, Serialize)]
pub struct Peak {
    /// The CPU's model name as the OS gives it (`/proc/cpuinfo`), or
    /// "unknown": a figure in steps per second is one machine's.
    pub cpu: String,
    /// The widest vector units used for `fma_gflops` (`avx512`, `avx2` or `scalar`).
    pub vector: &'static str,
    /// Independent fused multiply-adds on registers: the core's arithmetic peak.
    pub fma_gflops: f64,
    /// `matrixmultiply`'s sgemm (a BLIS-style library kernel) on 256 x 256
    /// matrices: what a tuned product reaches when matrices are large.
    pub sgemm_gflops: f64,
}

/// Measures the peak for about `seconds` each.
pub fn measure_peak(seconds: f64) -> Peak {
    let (vector, fma_gflops) = fma_peak(seconds);
    let cpu = std::fs::read_to_string("/proc/cpuinfo").ok();
    let cpu = cpu.as_deref().and_then(model_name).unwrap_or_else(|| "unknown".to_string());
    Peak { cpu, vector, fma_gflops, sgemm_gflops: sgemm_peak(seconds) }
}

/// The first `model name` of a `/proc/cpuinfo` text.
fn model_name(cpuinfo: &str) -> Option<String> {
    cpuinfo
        .lines()
        .filter_map(|line| line.split_once(':'))
        .find(|(key, _)| key.trim() == "model name")
        .map(|(_, value)| value.trim().to_string())
        .filter(|name| !name.is_empty())
}

fn sgemm_peak(seconds: f64) -> f64 {
    let n = 256;
    let a: Vec<f32> = (0..n * n).map(|i| ((i % 17) as f32) * 0.01).collect();
    let b: Vec<f32> = (0..n * n).map(|i| ((i % 13) as f32) * 0.01).collect();
    let mut c = vec![0.0f32; n * n];
    let start = Instant::now();
    let mut products = 0u64;
    while start.elapsed().as_secs_f64() < seconds || products == 0 {
        // SAFETY: a, b and c hold n x n row-major matrices.
        unsafe {
            matrixmultiply::sgemm(
                n,
                n,
                n,
                1.0,
                a.as_ptr(),
                n as isize,
                1,
                b.as_ptr(),
                n as isize,
                1,
                0.0,
                c.as_mut_ptr(),
                n as isize,
                1,
            );
        }
        products += 1;
    }
    std::hint::black_box(&c);
    products as f64 * 2.0 * (n * n * n) as f64 / start.elapsed().as_secs_f64() / 1e9
}

/// Twelve independent chains of fused multiply-adds, as wide as the core goes.
fn fma_peak(seconds: f64) -> (&'static str, f64) {
    const ROUND: u64 = 1 << 20;
    let timed = |lanes: usize, kernel: &dyn Fn(u64) -> f32| {
        let start = Instant::now();
        let mut rounds = 0u64;
        while start.elapsed().as_secs_f64() < seconds || rounds == 0 {
            std::hint::black_box(kernel(ROUND));
            rounds += 1;
        }
        (rounds * ROUND * 12 * lanes as u64 * 2) as f64 / start.elapsed().as_secs_f64() / 1e9
    };
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F (checked just above).
            return ("avx512", timed(16, &|n| unsafe { x86::fma_avx512(n) }));
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return ("avx2", timed(8, &|n| unsafe { x86::fma_avx2(n) }));
        }
    }
    ("scalar", timed(1, &scalar_fma))
}

fn scalar_fma(n: u64) -> f32 {
    let mut acc = [0.0f32; 12];
    for _ in 0..n {
        for (i, x) in acc.iter_mut().enumerate() {
            *x = x.mul_add(1.000_001, i as f32 * 1e-7);
        }
    }
    acc.iter().sum()
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use std::arch::x86_64::*;

    #[target_feature(enable = "avx512f")]
    pub(super) fn fma_avx512(n: u64) -> f32 {
        let a = _mm512_set1_ps(1.000_001);
        let b = _mm512_set1_ps(1e-7);
        let mut acc = [_mm512_setzero_ps(); 12];
        for _ in 0..n {
            for x in &mut acc {
                *x = _mm512_fmadd_ps(*x, a, b);
            }
        }
        acc.iter().map(|&x| _mm512_reduce_add_ps(x)).sum()
    }

    #[target_feature(enable = "avx2,fma")]
    pub(super) fn fma_avx2(n: u64) -> f32 {
        let a = _mm256_set1_ps(1.000_001);
        let b = _mm256_set1_ps(1e-7);
        let mut acc = [_mm256_setzero_ps(); 12];
        for _ in 0..n {
            for x in &mut acc {
                *x = _mm256_fmadd_ps(*x, a, b);
            }
        }
        let mut out = [0.0f32; 8];
        let mut total = 0.0;
        for x in acc {
            // SAFETY: `out` holds 8 floats.
            unsafe { _mm256_storeu_ps(out.as_mut_ptr(), x) };
            total += out.iter().sum::<f32>();
        }
        total
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_cpu_is_named_from_cpuinfo() {
        let two = "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC 7B13\n\n\
                   processor\t: 1\nmodel name\t: AMD EPYC 7B13\n";
        assert_eq!(model_name(two).as_deref(), Some("AMD EPYC 7B13"));
        assert_eq!(model_name("processor\t: 0\nmodel name\t:   \n"), None);
        assert_eq!(model_name("Processor\t: ARMv8\n"), None);
    }

    #[test]
    fn the_paper_network_is_counted_by_hand() {
        // 259 inputs, hidden [64, 64], 5 actions: first layer 259 x 128;
        // each branch 64 x 64, then 64 x 5 (actor) or 64 x 1 (critic).
        let shape = MlpShape { obs_len: 259, hidden: vec![64, 64], actions: 5 };
        let cost = step_cost(&shape, 16, 80, 1, 13.0);
        let first = 259 * 128;
        let rest = 2 * 64 * 64 + 64 * 5 + 64;
        assert_eq!(cost.first_layer_macs_per_row, first);
        assert_eq!(cost.forward_macs_per_row, first + rest);
        assert_eq!(cost.params, first + 128 + 2 * (64 * 64 + 64) + 64 * 5 + 5 + 64 + 1);
        // Forward + weight gradients over all layers, input gradients but the first's.
        assert_eq!(cost.flops_per_step_dense, (2 * (2 * first + 3 * rest)) as f64);
        assert_eq!(cost.flops_per_step_sparse, 3.0 * 13.0 * 128.0 + (6 * rest) as f64);
    }

    #[test]
    fn active_inputs_count_the_entries_off_their_column_majority() {
        // Column 0 mostly 1 (one 0 is active), column 1 mostly 0 (one 1).
        let obs = [1.0, 0.0, 1.0, 1.0, 0.0, 0.0];
        assert_eq!(active_inputs(&obs, 2), 2.0 / 3.0);
        assert_eq!(active_inputs(&[], 2), 0.0);
    }

    #[test]
    fn the_peak_is_measured() {
        let peak = measure_peak(0.01);
        assert!(peak.fma_gflops > 0.1 && peak.sgemm_gflops > 0.1, "{peak:?}");
    }
}
