//! Sessions with the `infer` learner: replayed bit for bit, an old log as
//! it ran, a robot that cannot infer refused, a resumed belief.

use std::time::Duration;

use mirl::Config;
use mirl::Learner;
use mirl::robot::checkpoint;
use mirl::session::log::{FeedbackLog, Record};
use mirl::session::{LiveSession, SessionError, SessionOptions, logged_model, replay};

use super::*;

/// The smoke config with a robot pre-trained for any preference (what the
/// `infer` learner needs).
fn any_preference_config() -> Config {
    let mut config = config();
    config.experiment.pretrain_tasks =
        mirl::config::PretrainTasks::AnyPreference(mirl_env::WeightRange::default());
    config
}

#[test]
fn replay_reproduces_an_infer_session_bit_for_bit() {
    let dir = tempdir("replay-infer");
    let config = any_preference_config();
    let model = model(&dir, &config, 1);
    let options = SessionOptions {
        config: config.clone(),
        ..options(&dir, Learner::INFER, model.clone(), Duration::ZERO)
    };
    let mut session = LiveSession::start(options).unwrap();
    assert!(session.belief().is_some_and(|b| b.signals() == 0));
    let t = teach(&mut session, 0.0, 400, Some(200));
    let finished = session.finish(t + 1.0).unwrap();
    // The scripted person approves strawberries and disapproves the rest.
    let (mean, liked) = finished.belief.clone().unwrap();
    assert!(liked[0] > liked[1] && liked[0] > liked[2], "{liked:?}");
    assert!(mean[0] > mean[1] && mean[0] > mean[2], "{mean:?}");
    // Every episode's record says what the robot was told, and Thompson
    // sampling told it different things.
    let log = FeedbackLog::load(&finished.log).unwrap();
    // Each pick is judged once: its own signal is evidence, and the
    // person's signals about moves are not read as about a pick their
    // window still holds (each pick is spoken for).
    let picks =
        log.records.iter().filter(|r| matches!(r, Record::Step { picked: Some(_), .. })).count()
            as u64;
    assert!(picks >= 3 && finished.updates == picks, "{} updates, {picks} picks", finished.updates);
    let told: Vec<Vec<f32>> = log
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Episode { told, .. } => Some(told.clone().unwrap()),
            _ => None,
        })
        .collect();
    assert_eq!(told.len() as u64, finished.stats.episodes);
    assert!(told.windows(2).any(|w| w[0] != w[1]), "{told:?}");
    // The checkpoint is the pre-trained network plus the posterior mean,
    // and replay rebuilds it (and the save in the middle) bit for bit.
    let (bytes, saves) = replayed_bytes(&finished.log, &model, None);
    assert_eq!(saves, 2);
    assert!(bytes == std::fs::read(&finished.checkpoint).unwrap());
    let shape = config.network_shape();
    let (start, _) = checkpoint::load(&model, &shape, config.a2c.optimizer).unwrap();
    let (end, meta) = checkpoint::load(&finished.checkpoint, &shape, config.a2c.optimizer).unwrap();
    assert_eq!(start.parameters(), end.parameters());
    assert_eq!(meta.phase, "teach-infer");
    let preference = meta.preference.unwrap();
    assert_eq!(preference, mean.iter().map(|&w| w as f32).collect::<Vec<_>>());
    // The log replays into a2c too (the robot's observations included what it was told).
    let (a2c, _) = replayed_bytes(&finished.log, &model, Some(Learner::A2C));
    assert_ne!(a2c, bytes);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_version_3_infer_log_replays_as_it_ran() {
    // Before version 4 the `infer` learner read every pick in a window by
    // its window credit alone. A session run that way, its log written as
    // version 3 wrote it (no `credit_once` key), replays bit for bit.
    let dir = tempdir("version-3-infer");
    let mut config = any_preference_config();
    config.session.infer.credit_once = false;
    let model = model(&dir, &config, 1);
    let options = SessionOptions {
        config: config.clone(),
        ..options(&dir, Learner::INFER, model.clone(), Duration::ZERO)
    };
    let mut session = LiveSession::start(options).unwrap();
    let t = teach(&mut session, 0.0, 400, None);
    let finished = session.finish(t + 1.0).unwrap();
    let text = std::fs::read_to_string(&finished.log).unwrap();
    let (header, rest) = text.split_once('\n').unwrap();
    let mut header: serde_json::Value = serde_json::from_str(header).unwrap();
    let mut table: toml::Table = header["config_toml"].as_str().unwrap().parse().unwrap();
    let infer = table["session"]["infer"].as_table().unwrap().clone();
    let mut infer = infer;
    assert_eq!(infer.remove("credit_once"), Some(toml::Value::Boolean(false)));
    table["session"].as_table_mut().unwrap().insert("infer".into(), infer.into());
    header["config_toml"] = toml::to_string(&table).unwrap().into();
    header["version"] = 3.into();
    let old = dir.join("old.jsonl");
    std::fs::write(&old, format!("{header}\n{rest}")).unwrap();
    // (The checkpoint's bytes hold the header's config, edited here, so
    // the belief is what is compared.)
    let mut belief = |version: u32| {
        header["version"] = version.into();
        std::fs::write(&old, format!("{header}\n{rest}")).unwrap();
        let log = FeedbackLog::load(&old).unwrap();
        let net = logged_model(&old, &log, Some(&model)).unwrap();
        let (learner, _) = replay(&old, &log, net, None).unwrap();
        learner.belief().unwrap().mean()
    };
    let (mean, _) = finished.belief.clone().unwrap();
    assert_eq!(belief(3), mean, "v3 replay differs");
    // Read as version 4 (each pick judged once), the same log gives another belief.
    assert_ne!(belief(4), mean);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn infer_needs_a_robot_pre_trained_for_any_preference() {
    let dir = tempdir("infer-one-hot");
    let model = model(&dir, &config(), 1);
    let refused = LiveSession::start(options(&dir, Learner::INFER, model, Duration::ZERO));
    let error = refused.err().unwrap();
    assert!(matches!(error, SessionError::InferNeedsAnyPreference), "{error}");
    assert!(error.to_string().contains("any-preference"), "{error}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn an_infer_session_resumes_with_its_belief_and_replays_bit_for_bit() {
    let dir = tempdir("resume-infer");
    let config = any_preference_config();
    let model = model(&dir, &config, 2);
    let options =
        SessionOptions { config, ..options(&dir, Learner::INFER, model.clone(), Duration::ZERO) };
    let mut session = LiveSession::start(options).unwrap();
    let t = teach(&mut session, 0.0, 200, None);
    drop(session); // killed: no end, no save
    let finished_part = FeedbackLog::load(&dir.join("session.jsonl")).unwrap();
    let signals_before = finished_part.signals().count();
    assert!(signals_before > 5, "{signals_before}");
    let log_path = dir.join("session.jsonl");
    let mut session = LiveSession::resume(&log_path, None, None, Duration::ZERO).unwrap();
    // It comes back believing what the records taught it, and goes on.
    let belief = session.belief().unwrap();
    assert!(belief.signals() > 0 && belief.signals() <= signals_before as u64);
    let t = teach(&mut session, t, 200, None);
    let finished = session.finish(t + 1.0).unwrap();
    let log = FeedbackLog::load(&log_path).unwrap();
    let told = log.records.iter().filter(|r| matches!(r, Record::Episode { told: Some(_), .. }));
    assert_eq!(told.count() as u64, finished.stats.episodes);
    let (bytes, _) = replayed_bytes(&log_path, &model, None);
    assert!(bytes == std::fs::read(&finished.checkpoint).unwrap());
    std::fs::remove_dir_all(dir).ok();
}
