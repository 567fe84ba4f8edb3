//! Set robots (issue 26) where network robots went: a live session's
//! `infer` learner tells one what it infers, its personalised file carries
//! the posterior mean and replays bit for bit, a fine-tuning learner
//! refuses one by name, and a simulated person's taught run measures one
//! against the oracle as the personalise study does.

use std::path::{Path, PathBuf};
use std::sync::OnceLock;
use std::time::Duration;

use mirl::Learner;
use mirl::config::Checkpoints;
use mirl::experiment::personalise::taught::TaughtRun;
use mirl::learn::distill::distill;
use mirl::learn::infer::{Exploration, InferConfig};
use mirl::people::person::{PersonSpec, Preset};
use mirl::robot::Robot;
use mirl::robot::set_robot::SetRobot;
use mirl::session::log::FeedbackLog;
use mirl::session::{LiveSession, SessionError, SessionOptions, Shown, logged_model, replay};
use mirl::{Config, nn::MlpShape};
use mirl_env::WorldConfig;

/// `configs/personalise-set-smoke.toml`: a 5x5 world of two fruits a type,
/// for any preference, and a small `[distill]` (the CLI's tests use it too).
fn config() -> Config {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/personalise-set-smoke.toml");
    Config::load(&path).unwrap()
}

/// A small robot distilled there (under a second), once for the file.
fn robot() -> &'static SetRobot {
    static ROBOT: OnceLock<SetRobot> = OnceLock::new();
    ROBOT.get_or_init(|| {
        let config = config();
        distill(&config.world, &config.distill, 1, config.to_toml(), |_| {}).unwrap().0
    })
}

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-set-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn saved_robot(dir: &Path) -> PathBuf {
    let path = dir.join("set.safetensors");
    robot().save(&path).unwrap();
    path
}

fn options(dir: &Path, learner: Learner, model: PathBuf) -> SessionOptions {
    SessionOptions {
        config: config(),
        learner,
        model_path: model,
        log_path: dir.join("session.jsonl"),
        checkpoint_path: dir.join("session.safetensors"),
        env_seed: 3,
        learner_seed: 4,
        learner_delay: Duration::ZERO,
        lockstep: false,
    }
}

#[test]
fn either_kind_of_robot_file_loads_as_a_robot() {
    let dir = tempdir("load");
    let model = saved_robot(&dir);
    let config = config();
    // Any shape: a set robot fits every world.
    let odd = MlpShape { obs_len: 1, hidden: vec![1], actions: 5 };
    let loaded = Robot::load(&model, &odd, config.a2c.optimizer).unwrap();
    assert!(matches!(&loaded.robot, Robot::Set(r) if r.net.params == robot().net.params));
    assert!(loaded.meta.is_none());
    assert_eq!(Robot::stored_config_toml(&model).unwrap(), config.to_toml());
    // Outside its world it says what differs.
    let big = WorldConfig { width: 9, ..config.world.clone() };
    let Robot::Set(set) = &loaded.robot else { unreachable!("loaded as a set robot above") };
    assert_eq!(set.trained_on.outside(&big), vec!["width 9 (trained on 5 to 5)".to_string()]);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_fine_tuning_learner_refuses_a_set_robot_by_name() {
    let dir = tempdir("refuse");
    let model = saved_robot(&dir);
    for learner in [Learner::A2C, Learner::TAMER] {
        let err = LiveSession::start(options(&dir, learner, model.clone())).err().unwrap();
        assert!(matches!(err, SessionError::NeedsNetwork(_)), "{err}");
        let text = err.to_string();
        assert!(text.contains(learner.name()) && text.contains("`infer`"), "{text}");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn an_infer_session_tells_a_set_robot_and_replays_bit_for_bit() {
    let dir = tempdir("infer");
    let model = saved_robot(&dir);
    let mut session = LiveSession::start(options(&dir, Learner::INFER, model.clone())).unwrap();
    // A person who likes strawberries only: approves those picks and
    // disapproves the others, half a second after each.
    let mut t = 0.0;
    for i in 0..400 {
        t += 0.25;
        let shown = session.advance(t).unwrap();
        session.poll().unwrap();
        if let Shown::Step { picked: Some(kind), .. } = shown {
            session.signal(if kind == 0 { 1.0 } else { -1.0 }, t + 0.5).unwrap();
        }
        if i == 200 {
            session.save(t + 0.1).unwrap();
        }
    }
    let finished = session.finish(t + 1.0).unwrap();
    let (mean, liked) = finished.belief.clone().unwrap();
    assert!(finished.stats.signals() > 10, "{:?}", finished.stats);
    assert!(liked[0] > liked[1] && liked[0] > liked[2], "{liked:?}");
    assert!(mean[0] > mean[1] && mean[0] > mean[2], "{mean:?}");
    // Its last word on what the robot now reaches for the person.
    let estimate = finished.stop_estimate.expect("an infer session ends with a stop estimate");
    assert!(estimate.at_least <= estimate.median && estimate.median <= 1.0, "{estimate:?}");
    // The personalised file is the set robot plus the posterior mean.
    let personalised = SetRobot::load(&finished.checkpoint).unwrap();
    assert_eq!(personalised.net.params, robot().net.params);
    let preference: Vec<f32> = mean.iter().map(|&w| w as f32).collect();
    assert_eq!(personalised.preference.as_deref(), Some(preference.as_slice()));
    // The robot acted for what it was told: strawberries, most of all.
    let picks = &finished.stats.picks;
    assert!(picks[0] > picks[1] && picks[0] > picks[2], "{picks:?}");
    // Replay from the log rebuilds both saves, bit for bit.
    let log = FeedbackLog::load(&finished.log).unwrap();
    let start = logged_model(&finished.log, &log, Some(&model)).unwrap();
    assert!(matches!(start, Robot::Set(_)));
    let (learner, checks) = replay(&finished.log, &log, start, None).unwrap();
    assert_eq!(checks.len(), 2);
    assert!(checks.iter().all(|c| c.matches()), "{checks:?}");
    let bytes = learner.checkpoint_bytes(Path::new("x")).unwrap();
    assert!(bytes == std::fs::read(&finished.checkpoint).unwrap());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_taught_run_measures_a_set_robot_against_the_oracle() {
    let mut config = config();
    let study = &mut config.personalise;
    study.infer = InferConfig { particles: 512, ..InferConfig::default() };
    study.checkpoints = Checkpoints::List(vec![0, 10, 40]);
    study.minutes = Vec::new();
    study.max_steps = 20_000;
    study.eval_episodes = 40;
    config.a2c.copies = 4;
    let person = PersonSpec::Preset(Preset::Ideal);
    let weights = [0.9f32, -0.6, 0.3];
    let run = TaughtRun {
        config: &config,
        learner: Learner::INFER,
        weights: &weights,
        person: &person,
        exploration: Exploration::Thompson,
        change_of_mind: None,
    };
    let measured = run.checkpoints(robot().clone(), 11).unwrap();
    let at = &measured.at_signals;
    assert_eq!(at.iter().map(|c| c.signals).collect::<Vec<_>>(), vec![0, 10, 40]);
    let fraction = |i: usize| at[i].fraction().unwrap();
    // Told the prior's mean at first (nothing liked: it wanders), then what
    // 40 signals taught it: most of the oracle, as the planner told the same.
    assert!(fraction(2) > 0.6 && fraction(2) > fraction(0) + 0.2, "{at:?}");
    assert!(at[2].planner_fraction().unwrap() > 0.8, "{at:?}");
    // The same run seed, the same numbers.
    assert_eq!(run.checkpoints(robot().clone(), 11).unwrap(), measured);
}
