//! Random and adversarial inputs for everything a user hands mirl: config
//! TOML, checkpoints, feedback logs. Shared by the fuzz test (a few
//! thousand cases in CI) and `cargo run --release -p mirl --example fuzz`
//! (a million or more). Every input must give `Ok` or a typed error:
//! never a panic, an abort or an allocation failure.

use std::path::Path;

use mirl::Config;
use mirl::config::memory;
use mirl::experiment::Silent;
use mirl::experiment::phase::{Phase, fresh_network, train_phase};
use mirl::robot::checkpoint;
use mirl::session::log::{FeedbackLog, Header, LOG_FORMAT, LOG_VERSION, LogWriter, Record};
use mirl_env::{Cell, Layout};
use rand::{Rng, RngExt};

/// Fields a config has, with the section they live in.
const FIELDS: &[(&str, &str)] = &[
    ("world", "width"),
    ("world", "height"),
    ("world", "fruits_per_type"),
    ("world", "max_steps"),
    ("world", "capacity"),
    ("world", "fruit_types"),
    ("world", "walls"),
    ("world", "observation"),
    ("world", "step_reward"),
    ("world", "wrong_pick_reward"),
    ("tasks", "preferences"),
    ("a2c", "copies"),
    ("a2c", "hidden"),
    ("a2c", "learning_rate"),
    ("a2c", "n_steps"),
    ("a2c", "gamma"),
    ("a2c", "lr_schedule"),
    ("a2c", "ent_coef"),
    ("a2c", "max_grad_norm"),
    ("a2c.optimizer", "kind"),
    ("a2c.optimizer", "alpha"),
    ("a2c.optimizer", "eps"),
    ("experiment", "seeds"),
    ("experiment", "first_seed"),
    ("experiment", "pretrain_steps"),
    ("experiment", "personalise_steps"),
    ("experiment", "eval_episodes"),
    ("experiment", "smoothing_window"),
    ("experiment", "threshold_levels"),
    ("experiment", "headline_level"),
    ("experiment", "log_every"),
    ("experiment", "workers"),
    ("experiment", "name"),
    ("experiment", "pretrain_tasks"),
    ("teachers", "seeds"),
    ("teachers", "presets"),
    ("teachers", "personalise_steps"),
    ("teachers", "learners"),
    ("teachers.credit", "max_delay"),
    ("teachers.credit", "min_delay"),
    ("teachers.tamer", "replay_capacity"),
    ("teachers.tamer", "temperature"),
    ("session.credit", "max_delay"),
    ("session.tamer", "batch_size"),
    ("session.tamer", "temperature"),
    ("nowhere", "field"),
];

/// A random TOML value: small, huge, negative, NaN, infinite, empty, nested, of any type.
fn value(rng: &mut impl Rng, depth: u32) -> String {
    let pick = rng.random_range(0..22);
    match pick {
        0 => rng.random_range(0..20u64).to_string(),
        1 => rng.random_range(0..100_000u64).to_string(),
        2 => u64::MAX.to_string(),
        3 => i64::MIN.to_string(),
        4 => format!("-{}", rng.random_range(1..1000u64)),
        5 => "nan".into(),
        6 => "inf".into(),
        7 => "-inf".into(),
        8 => format!("{:e}", rng.random::<f64>() * 10f64.powi(rng.random_range(-40..40))),
        9 => "[]".into(),
        10 => "\"\"".into(),
        11 => "\"grid\"".into(),
        12 => "\"rmsprop\"".into(),
        13 => "true".into(),
        14 => "1e308".into(),
        15 | 16 if depth < 4 => {
            let n = rng.random_range(0..4);
            format!("[{}]", (0..n).map(|_| value(rng, depth + 1)).collect::<Vec<_>>().join(", "))
        }
        17 if depth < 4 => format!("{{ x = {} }}", value(rng, depth + 1)),
        18 => format!("[{}, {}]", rng.random_range(0..12), rng.random_range(0..12)),
        19 => [
            "\"ideal\"",
            "\"one-hot\"",
            "{ any-preference = { low = -1.0, high = 1.0 } }",
            "{ any-preference = { low = 1.0, high = -1.0 } }",
            "{ any-preference = { low = nan, high = 1.0 } }",
        ][rng.random_range(0..5)]
        .into(),
        20 => format!("{}.{}", rng.random_range(0..3), rng.random_range(0..99)),
        _ => rng.random_range(1..5u64).to_string(),
    }
}

/// A random config: a few fields set to random values, sometimes garbled.
pub fn random_toml(rng: &mut impl Rng) -> String {
    let mut sections: Vec<(&str, Vec<String>)> = Vec::new();
    for _ in 0..rng.random_range(1..6) {
        let (section, field) = FIELDS[rng.random_range(0..FIELDS.len())];
        let line = format!("{field} = {}", value(rng, 0));
        match sections.iter_mut().find(|(s, _)| *s == section) {
            Some((_, lines)) => lines.push(line),
            None => sections.push((section, vec![line])),
        }
    }
    let mut text: String =
        sections.iter().map(|(s, lines)| format!("[{s}]\n{}\n", lines.join("\n"))).collect();
    match rng.random_range(0..12) {
        0 => text.insert_str(rng.random_range(0..=text.len()).min(text.len()), "[[[ ="),
        1 => text = "[a]\n".repeat(rng.random_range(1..50)) + &"[".repeat(rng.random_range(1..300)),
        2 => {
            let bytes: Vec<u8> = (0..rng.random_range(0..64)).map(|_| rng.random()).collect();
            text = String::from_utf8_lossy(&bytes).into_owned();
        }
        _ => {}
    }
    text
}

/// Validates `text` as a config and, if it is valid and small, runs a tiny
/// pre-training with it (one rollout). Returns whether it was valid.
pub fn check_config(text: &str) -> bool {
    let Ok(mut config) = Config::from_toml(text, Path::new("fuzz.toml")) else {
        return false;
    };
    let small = memory::estimate(&config, 1).total() < 64e6
        && config.world.observation_len() * config.a2c.copies < 1_000_000;
    if small {
        config.experiment.pretrain_steps = (config.a2c.copies * config.a2c.n_steps) as u64;
        if let Ok(net) = fresh_network(&config, 0, Phase::Pretrain) {
            let _ = train_phase(&config, net, 0, Phase::Pretrain, &Silent);
        }
    }
    true
}

/// The config of the damaged checkpoints: a small world and network, so a
/// million of them are quick to write and read (the parsing is the same).
pub fn small_config() -> Config {
    let mut config = Config::default();
    config.world.width = 3;
    config.world.height = 3;
    config.world.fruits_per_type = 1;
    config.a2c.hidden = vec![4, 4];
    config
}

/// A valid checkpoint's bytes and a valid log's text, to damage.
pub fn seeds(dir: &Path) -> (Vec<u8>, String) {
    let config = small_config();
    let net = fresh_network(&config, 0, Phase::Pretrain).expect("the default network");
    let meta = config.checkpoint_meta("pretrain", 0, 0);
    let path = dir.join("seed.safetensors");
    let bytes = checkpoint::to_bytes(&path, &net, &meta).expect("checkpoint bytes");
    let log = dir.join("seed.jsonl");
    let _ = std::fs::remove_file(&log);
    let header = Header {
        format: LOG_FORMAT.into(),
        version: LOG_VERSION,
        model_sha256: "0".repeat(64),
        model_path: "m.safetensors".into(),
        config_toml: config.to_toml(),
        env_seed: 1,
        learner_seed: 2,
        learner: "a2c".into(),
    };
    let mut w = LogWriter::create(&log, &header).expect("a log");
    let layout = Layout { agent: Cell(1, 2), fruits: vec![(Cell(3, 3), 0)] };
    for record in [
        Record::Episode { index: 0, time: 0.0, layout, told: None },
        Record::Step { index: 0, action: 3, time: 0.25, picked: None },
        Record::Signal { value: 1.0, time: 0.6 },
        Record::End { time: 1.0 },
    ] {
        w.append(&record).expect("a record");
    }
    drop(w);
    (bytes, std::fs::read_to_string(&log).expect("the log"))
}

/// `original` damaged: bytes flipped, cut, spliced or replaced by noise.
pub fn damage(rng: &mut impl Rng, original: &[u8]) -> Vec<u8> {
    let mut b = original.to_vec();
    match rng.random_range(0..5) {
        0 => {
            for _ in 0..rng.random_range(1..8) {
                if !b.is_empty() {
                    let i = rng.random_range(0..b.len());
                    b[i] = rng.random();
                }
            }
        }
        1 => b.truncate(rng.random_range(0..=b.len())),
        2 => {
            let i = rng.random_range(0..=b.len());
            let noise: Vec<u8> = (0..rng.random_range(1..32)).map(|_| rng.random()).collect();
            b.splice(i..i, noise);
        }
        3 => {
            // The header-length prefix or a JSON number, made huge.
            let i = rng.random_range(0..b.len().clamp(1, 16));
            if i < b.len() {
                b[i] = 0xff;
            }
        }
        _ => b = (0..rng.random_range(0..256)).map(|_| rng.random()).collect(),
    }
    b
}

/// Loads damaged bytes as a checkpoint and as a log (both must answer).
pub fn check_damaged(dir: &Path, checkpoint_bytes: &[u8], log_bytes: &[u8]) {
    let ckpt = dir.join("fuzz.safetensors");
    if std::fs::write(&ckpt, checkpoint_bytes).is_ok() {
        let config = small_config();
        let _ = checkpoint::load(&ckpt, &config.network_shape(), config.a2c.optimizer);
    }
    let log = dir.join("fuzz.jsonl");
    if std::fs::write(&log, log_bytes).is_ok() {
        let _ = FeedbackLog::load(&log);
    }
}
