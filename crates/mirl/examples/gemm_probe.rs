use mirl::nn::linalg::{MatMut, MatRef, gemm};
use std::time::Instant;
fn time(name: &str, m: usize, k: usize, n: usize, ta: bool) {
    let a = vec![0.5f32; m * k];
    let b = vec![0.25f32; k * n];
    let mut c = vec![0.0f32; m * n];
    let iters = 2000;
    let start = Instant::now();
    for _ in 0..iters {
        let av = if ta { MatRef::new(&a, k, m).t() } else { MatRef::new(&a, m, k) };
        gemm(1.0, av, MatRef::new(&b, k, n), 0.0, MatMut::new(&mut c, m, n));
    }
    let s = start.elapsed().as_secs_f64() / iters as f64;
    println!(
        "{name}: {m}x{k}x{n} {:.1} us  {:.1} GFLOP/s",
        s * 1e6,
        2.0 * (m * k * n) as f64 / s / 1e9
    );
}
fn main() {
    time("fwd1 update", 80, 259, 128, false);
    time("dW1", 259, 80, 128, true);
    time("fwd1 rollout", 16, 259, 128, false);
    time("fwd2", 80, 64, 64, false);
    time("fwd2 rollout", 16, 64, 64, false);
    time("head", 80, 64, 5, false);
}
#[allow(dead_code)]
fn probe_update() {}
