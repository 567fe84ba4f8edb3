//! A large fuzz run: `cargo run --release -p mirl --example fuzz -- [N]`
//! feeds N random and adversarial configs (each valid small one through a
//! tiny pre-training) and N damaged checkpoints and feedback logs to mirl,
//! and counts the inputs that panicked. (An abort would end the run: its
//! last line would be missing.)

#[path = "../tests/support/fuzz_inputs.rs"]
mod fuzz_inputs;

use std::panic::{AssertUnwindSafe, catch_unwind};
use std::time::Instant;

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

/// One worker's share: `n` configs and `n` damaged pairs from `seed`.
fn run(n: u64, seed: u64) -> (u64, u64) {
    let dir = std::env::temp_dir().join(format!("mirl-fuzz-{}-{seed}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("a temporary folder");
    let (checkpoint, log) = fuzz_inputs::seeds(&dir);
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let (mut valid, mut crashes) = (0u64, 0u64);
    for i in 0..n {
        let text = fuzz_inputs::random_toml(&mut rng);
        match catch_unwind(|| fuzz_inputs::check_config(&text)) {
            Ok(ok) => valid += u64::from(ok),
            Err(_) => {
                crashes += 1;
                eprintln!("config input {i} of worker {seed} panicked:\n{text}");
            }
        }
        let c = fuzz_inputs::damage(&mut rng, &checkpoint);
        let l = fuzz_inputs::damage(&mut rng, log.as_bytes());
        if catch_unwind(AssertUnwindSafe(|| fuzz_inputs::check_damaged(&dir, &c, &l))).is_err() {
            crashes += 1;
            eprintln!("damaged input pair {i} of worker {seed} panicked");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    (valid, crashes)
}

fn main() {
    let n: u64 = std::env::args().nth(1).and_then(|a| a.parse().ok()).unwrap_or(1_000_000);
    let workers = std::thread::available_parallelism().map_or(1, usize::from) as u64;
    std::panic::set_hook(Box::new(|_| {}));
    let start = Instant::now();
    let shares: Vec<(u64, u64)> = std::thread::scope(|scope| {
        let handles: Vec<_> = (0..workers)
            .map(|w| {
                let share = n / workers + u64::from(w < n % workers);
                scope.spawn(move || run(share, 2026 + w))
            })
            .collect();
        handles.into_iter().map(|h| h.join().unwrap_or((0, 1))).collect()
    });
    let valid: u64 = shares.iter().map(|s| s.0).sum();
    let crashes: u64 = shares.iter().map(|s| s.1).sum();
    println!(
        "{n} configs ({valid} valid, each small one through a tiny pre-training) and {n} damaged \
         checkpoint + feedback-log pairs ({} inputs in all) on {workers} threads in {:.0} s: \
         {crashes} crashes",
        3 * n,
        start.elapsed().as_secs_f64()
    );
    if crashes > 0 {
        std::process::exit(1);
    }
}
