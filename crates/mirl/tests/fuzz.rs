//! No config, checkpoint or feedback log a user can write makes mirl
//! panic, abort or fail an allocation: a few thousand random and
//! adversarial inputs here; `cargo run --release -p mirl --example fuzz --
//! 1000000` runs a million.

#[path = "support/fuzz_inputs.rs"]
mod fuzz_inputs;

use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

fn temp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("mirl-fuzz-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

#[test]
fn random_and_adversarial_configs_get_answers() {
    let mut rng = Pcg64Mcg::seed_from_u64(9);
    let mut valid = 0;
    for _ in 0..3_000 {
        valid += usize::from(fuzz_inputs::check_config(&fuzz_inputs::random_toml(&mut rng)));
    }
    // Some of them must be valid, or the tiny pre-training was never tried.
    assert!(valid > 30, "only {valid} valid configs");
}

#[test]
fn the_oversized_configs_of_issue_9_are_refused_by_name() {
    for (text, field) in [
        ("[a2c]\nhidden = [100000000, 100000000]\n", "a2c.hidden"),
        ("[world]\nwidth = 1000\nheight = 1000\n", "tamer.replay_capacity"),
        ("[teachers.tamer]\nreplay_capacity = 10000000\n", "tamer.replay_capacity"),
    ] {
        let err = mirl::Config::from_toml(text, std::path::Path::new("big.toml")).unwrap_err();
        let message = err.to_string();
        assert!(message.contains("GiB") && message.contains(field), "{text}: {message}");
    }
}

#[test]
fn damaged_checkpoints_and_logs_get_answers() {
    let dir = temp_dir("damaged");
    let (checkpoint, log) = fuzz_inputs::seeds(&dir);
    let mut rng = Pcg64Mcg::seed_from_u64(10);
    for _ in 0..2_000 {
        let c = fuzz_inputs::damage(&mut rng, &checkpoint);
        let l = fuzz_inputs::damage(&mut rng, log.as_bytes());
        fuzz_inputs::check_damaged(&dir, &c, &l);
    }
    let _ = std::fs::remove_dir_all(&dir);
}
