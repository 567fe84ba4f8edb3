//! The seams a newcomer adds to (issue 25), each shown by a toy of one
//! file in `tests/toys/` and one line that registers it:
//! - a learner of one's own (`toys/tally.rs`, registered by
//!   `rules::register(tally::ENTRY)`): taught by a simulated person through
//!   the session's own loop, run in a live session as `mirl teach` runs
//!   one (its log replays to the same checkpoint, bit for bit), and named
//!   in a study's config;
//! - a person model of one's own (`toys/likes_the_first.rs`, registered by
//!   `likes_the_first::MODEL.register()`): teaching a built-in learner
//!   through the session's loop, and named in a study's config.

#[path = "toys/likes_the_first.rs"]
mod likes_the_first;
#[path = "toys/tally.rs"]
mod tally;

use std::path::{Path, PathBuf};
use std::sync::Once;
use std::time::Duration;

use mirl::Learner;
use mirl::config::Config;
use mirl::experiment::Silent;
use mirl::experiment::personalise::Personalise;
use mirl::experiment::runner::{self, Running};
use mirl::learn::infer::Exploration;
use mirl::nn::FusedMlp;
use mirl::people::person::{PersonSeeds, PersonSpec, Preset, SimulatedPerson};
use mirl::people::teacher::BinaryTeacher;
use mirl::robot::checkpoint;
use mirl::session::log::FeedbackLog;
use mirl::session::{
    LiveSession, SessionLearner, SessionOptions, Shown, SimulatedClock, logged_model, replay,
    rules, simulate,
};

/// The one line each toy takes (once per test process).
fn register_the_toys() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        rules::register(tally::ENTRY).unwrap();
        likes_the_first::MODEL.register().unwrap();
    });
}

fn tally() -> Learner {
    register_the_toys();
    "tally".parse().unwrap()
}

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-seams-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn learner(config: &Config, kind: Learner) -> SessionLearner {
    let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 1).unwrap();
    SessionLearner::new(Path::new("toy"), config.clone(), config.to_toml(), kind, 2, net).unwrap()
}

#[test]
fn a_registered_learner_is_taught_through_the_sessions_loop_and_replays() {
    let config = Config::default();
    let mut taught = learner(&config, tally());
    assert_eq!(taught.kind_name(), "tally");
    assert!(!taught.kind().is_built_in());
    let judge = BinaryTeacher::new(&[0.9, 0.2, -0.6], 3);
    let person = SimulatedPerson::new(judge, Preset::Ideal.faults(), 4).unwrap();
    let clock = SimulatedClock {
        step_seconds: 0.25,
        max_steps: 3_000,
        env_seed: 5,
        acting_seed: 6,
        keep_records: true,
    };
    let mut signals = 0;
    let records = simulate(&mut taught, person, clock, Exploration::Thompson, |_, point| {
        signals = point.signals;
        Ok((point.signals < 30, None))
    })
    .unwrap();
    assert!(signals >= 30, "the person gave {signals} signals");
    assert!(taught.updates() >= 30, "each crediting signal counted: {}", taught.updates());
    // Its records, fed again to a fresh learner of the same name, give the
    // same updates and the same checkpoint, bit for bit.
    let mut replayed = learner(&config, tally());
    for record in &records {
        replayed.feed(record).unwrap();
    }
    assert_eq!(replayed.updates(), taught.updates());
    assert_eq!(replayed.stats(), taught.stats());
    let path = Path::new("toy.safetensors");
    assert_eq!(replayed.checkpoint_bytes(path).unwrap(), taught.checkpoint_bytes(path).unwrap());
}

#[test]
fn a_registered_learner_runs_in_a_live_session_and_its_log_replays() {
    // What `mirl teach --learner NAME` runs: a live session of the learner,
    // its log naming it, its checkpoint saved; in lockstep, so that the
    // robot acts by the learner's latest policy at every step.
    let dir = tempdir("live");
    let config = Config::default();
    let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 1).unwrap();
    let model = dir.join("model.safetensors");
    checkpoint::save(&model, &net, &config.checkpoint_meta("pretrain", 0, 1)).unwrap();
    let options = SessionOptions {
        config,
        learner: tally(),
        model_path: model.clone(),
        log_path: dir.join("session.jsonl"),
        checkpoint_path: dir.join("session.safetensors"),
        env_seed: 3,
        learner_seed: 4,
        learner_delay: Duration::ZERO,
        lockstep: true,
    };
    let mut session = LiveSession::start(options).unwrap();
    let mut t = 0.0;
    for i in 0..400 {
        t += 0.25;
        // Approve a strawberry, disapprove other picks and every fifth move.
        match session.advance(t).unwrap() {
            Shown::Step { picked: Some(kind), .. } => {
                session.signal(if kind == 0 { 1.0 } else { -1.0 }, t + 0.5).unwrap();
            }
            Shown::Step { .. } if i % 5 == 0 => session.signal(-1.0, t + 0.4).unwrap(),
            _ => {}
        }
        session.poll().unwrap();
    }
    let finished = session.finish(t + 1.0).unwrap();
    assert!(finished.stats.signals() > 50, "{:?}", finished.stats);
    assert!(finished.updates > 0, "the toy counted its signals");
    let log = FeedbackLog::load(&finished.log).unwrap();
    assert_eq!(log.header.learner, "tally");
    let net = logged_model(&finished.log, &log, Some(&model)).unwrap();
    let (replayed, checks) = replay(&finished.log, &log, net, None).unwrap();
    assert!(checks.iter().all(|c| c.matches()), "{checks:?}");
    let saved = std::fs::read(&finished.checkpoint).unwrap();
    assert_eq!(replayed.checkpoint_bytes(&finished.checkpoint).unwrap(), saved);
    assert_eq!(replayed.updates(), finished.updates);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_person_model_of_ones_own_teaches_a_built_in_learner_through_the_sessions_loop() {
    register_the_toys();
    let mut config = Config::default();
    config.experiment.pretrain_tasks =
        mirl::config::PretrainTasks::AnyPreference(mirl_env::WeightRange::default());
    let mut learner = learner(&config, Learner::INFER);
    let clock = SimulatedClock {
        step_seconds: 0.25,
        max_steps: 20_000,
        env_seed: 5,
        acting_seed: 6,
        keep_records: false,
    };
    // Built as a study builds its people: by the model's name.
    let spec: PersonSpec = toml::from_str::<toml::Value>(
        r#"person = { name = "toy", model = "likes-the-first", faults = { feedback_probability = 1.0,
           flip_probability = 0.0, delay = { kind = "fixed", seconds = 0.5 }, step_seconds = 0.25 } }"#,
    )
    .unwrap()["person"]
        .clone()
        .try_into()
        .unwrap();
    assert_eq!(spec.model_name(), "likes-the-first");
    let seeds = PersonSeeds { judge: 1, faults: 2, judge_moves: false };
    let person = spec.build(&[0.0; 3], seeds).unwrap();
    simulate(&mut learner, person, clock, Exploration::Thompson, |_, point| {
        Ok((point.signals < 40, None))
    })
    .unwrap();
    let stats = learner.stats();
    assert!(stats.approvals > 0 && stats.disapprovals > 0, "{stats:?}");
    assert_eq!(stats.signals(), 40);
    // What it believes is what the toy person does: the first type liked,
    // the others not.
    let mean = learner.belief().unwrap().mean();
    assert!(mean[0] > mean[1] && mean[0] > mean[2], "{mean:?}");
    assert!(mean[0] > 0.0, "{mean:?}");
}

#[test]
fn a_registered_learner_and_person_model_run_in_a_study_by_their_names() {
    register_the_toys();
    // The personalise smoke's world and robots; the toy learner beside
    // infer, each taught by the toy person and by a preset.
    let smoke = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/personalise-smoke.toml");
    let mut value: toml::Value = toml::from_str(&std::fs::read_to_string(&smoke).unwrap()).unwrap();
    let toy: toml::Value = toml::from_str(
        r#"name = "toy"
           model = "likes-the-first"
           faults = { feedback_probability = 1.0, flip_probability = 0.0, delay = { kind = "fixed", seconds = 0.5 }, step_seconds = 0.25 }"#,
    )
    .unwrap();
    let p = value["personalise"].as_table_mut().unwrap();
    p.insert("learners".into(), toml::Value::try_from(["infer", "tally"]).unwrap());
    p.insert("explorations".into(), toml::Value::try_from(["thompson"]).unwrap());
    let people = toml::Value::Array(vec![toy, "ideal".into()]);
    p.insert("presets".into(), people.clone());
    p.insert("fine_tuning_presets".into(), people);
    p.insert("seeds".into(), 1.into());
    p.insert("random_profiles".into(), 1.into());
    let config = Config::from_toml(&toml::to_string(&value).unwrap(), &smoke).unwrap();
    assert!(config.personalise.learners.contains(&tally()));
    let dir = tempdir("study");
    let running = Running { code: "seams test", progress: &Silent };
    let results = runner::run::<Personalise>(&config, &dir, &running).unwrap();
    let rows: Vec<(String, String, usize)> =
        results.rows.iter().map(|r| (r.method.label(), r.person.clone(), r.runs)).collect();
    for (method, person) in [
        ("tally", "toy"),
        ("tally", "ideal"),
        ("infer, Thompson", "toy"),
        ("infer, Thompson", "ideal"),
    ] {
        assert!(
            rows.iter().any(|(m, p, runs)| m == method && p == person && *runs > 0),
            "no row {method} / {person}: {rows:?}"
        );
    }
    // The files name them too.
    let csv = std::fs::read_to_string(dir.join("personalise.csv")).unwrap();
    assert!(csv.contains("tally") && csv.contains("toy"), "{csv}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn an_unknown_learner_or_person_model_is_refused_by_name() {
    register_the_toys();
    let err = "tallies".parse::<Learner>().unwrap_err().to_string();
    assert!(err.contains("\"tallies\"") && err.contains("tally"), "{err}");
    assert!(rules::register(tally::ENTRY).is_err(), "a name is registered once");
    let smoke = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/personalise-smoke.toml");
    let text = std::fs::read_to_string(&smoke).unwrap().replace(
        "presets = [\"ideal\", \"attentive\"]",
        "presets = [{ name = \"x\", model = \"nobody\", faults = { feedback_probability = 1.0, \
         flip_probability = 0.0, delay = { kind = \"fixed\", seconds = 0.5 }, step_seconds = 0.25 } }]",
    );
    let err = Config::from_toml(&text, &smoke).unwrap_err().to_string();
    assert!(err.contains("presets[0].model") && err.contains("likes-the-first"), "{err}");
}
