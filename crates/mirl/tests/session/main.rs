//! Live sessions with scripted time and key presses: the log they write,
//! replay bit for bit, resumption after a kill, a slow learner, bad logs.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use mirl::Learner;
use mirl::nn::FusedMlp;
use mirl::robot::checkpoint;
use mirl::session::log::{FeedbackLog, LogError, Record, file_sha256};
use mirl::session::{LiveSession, SessionError, SessionOptions, Shown, logged_model, replay};
use mirl::{Config, ConfigError};

mod frames;
mod infer;

fn config() -> Config {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/smoke.toml");
    Config::load(&path).unwrap_or_else(|e: ConfigError| panic!("{e}"))
}

fn tempdir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-session-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A "pre-trained" model: a fresh network saved as a checkpoint.
fn model(dir: &Path, config: &Config, seed: u64) -> PathBuf {
    let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, seed).unwrap();
    let meta = config.checkpoint_meta("pretrain", 0, seed);
    let path = dir.join(format!("model-{seed}.safetensors"));
    checkpoint::save(&path, &net, &meta).unwrap();
    path
}

fn options(dir: &Path, learner: Learner, model: PathBuf, delay: Duration) -> SessionOptions {
    SessionOptions {
        config: config(),
        learner,
        model_path: model,
        log_path: dir.join("session.jsonl"),
        checkpoint_path: dir.join("session.safetensors"),
        env_seed: 3,
        learner_seed: 4,
        learner_delay: delay,
        lockstep: false,
    }
}

/// A scripted person: approves a strawberry pick 0.5 s after it appears,
/// disapproves any other pick, and disapproves every 7th move; the robot
/// steps every 0.25 s. Returns the time reached.
fn teach(session: &mut LiveSession, start: f64, steps: u64, save_at: Option<u64>) -> f64 {
    let mut t = start;
    for i in 0..steps {
        t += 0.25;
        let shown = session.advance(t).unwrap();
        session.poll().unwrap();
        if let Shown::Step { picked, action, .. } = shown {
            match picked {
                Some(0) => session.signal(1.0, t + 0.5).unwrap(),
                Some(_) => session.signal(-1.0, t + 0.45).unwrap(),
                None if action != 4 && i % 7 == 0 => session.signal(-1.0, t + 0.3).unwrap(),
                None => {}
            }
        }
        if save_at == Some(i) {
            session.save(t + 0.1).unwrap();
        }
    }
    t
}

fn replayed_bytes(log_path: &Path, model: &Path, learner: Option<Learner>) -> (Vec<u8>, usize) {
    let log = FeedbackLog::load(log_path).unwrap();
    let net = logged_model(log_path, &log, Some(model)).unwrap();
    let other = learner.is_some();
    let (learner, checks) = replay(log_path, &log, net, learner).unwrap();
    // Into its own learner, every save is reproduced; into another, none can be.
    if !other {
        assert!(checks.iter().all(|c| c.matches()), "{checks:?}");
    } else {
        assert!(checks.iter().all(|c| !c.matches()), "{checks:?}");
    }
    (learner.checkpoint_bytes(Path::new("x")).unwrap(), checks.len())
}

fn replay_reproduces_the_session(learner: Learner) {
    let dir = tempdir(&format!("replay-{learner:?}"));
    let config = config();
    let model = model(&dir, &config, 1);
    let mut session =
        LiveSession::start(options(&dir, learner, model.clone(), Duration::ZERO)).unwrap();
    let t = teach(&mut session, 0.0, 300, Some(150));
    // A save after a long pause: its time releases credit before the save.
    session.save(t + 6.0).unwrap();
    let t = teach(&mut session, t + 6.0, 300, None);
    let finished = session.finish(t + 1.0).unwrap();
    assert!(finished.updates > 0, "the learner updated the network");
    assert!(finished.stats.signals() > 20, "{:?}", finished.stats);
    assert_eq!(finished.stats.steps + finished.stats.episodes, 600);
    let saved = std::fs::read(&finished.checkpoint).unwrap();
    assert_eq!(file_sha256(&finished.checkpoint).unwrap(), finished.sha256);
    // The checkpoint changed from the model, and replay gives it bit for
    // bit (and the save in the middle too: `replayed_bytes` checks it).
    let (bytes, saves) = replayed_bytes(&finished.log, &model, None);
    assert_eq!(saves, 3);
    assert!(bytes == saved, "replay differs from the session's checkpoint");
    let (start, _) =
        checkpoint::load(&model, &config.network_shape(), config.a2c.optimizer).unwrap();
    let (end, meta) =
        checkpoint::load(&finished.checkpoint, &config.network_shape(), config.a2c.optimizer)
            .unwrap();
    assert_ne!(start.parameters(), end.parameters());
    assert_eq!(
        meta.phase,
        format!("teach-{}", if learner == Learner::A2C { "a2c" } else { "tamer" })
    );
    // The log holds every step and signal, in time order.
    let log = FeedbackLog::load(&finished.log).unwrap();
    let times: Vec<f64> = log.records.iter().filter_map(Record::time).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]));
    assert_eq!(log.signals().count() as u64, finished.stats.signals());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn replay_reproduces_an_a2c_session_bit_for_bit() {
    replay_reproduces_the_session(Learner::A2C);
}

#[test]
fn replay_reproduces_a_tamer_session_bit_for_bit() {
    replay_reproduces_the_session(Learner::TAMER);
}

#[test]
fn a_log_replays_into_the_other_learner() {
    let dir = tempdir("other-learner");
    let model = model(&dir, &config(), 1);
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO)).unwrap();
    let t = teach(&mut session, 0.0, 200, None);
    let finished = session.finish(t).unwrap();
    let (a2c, _) = replayed_bytes(&finished.log, &model, None);
    let (tamer, _) = replayed_bytes(&finished.log, &model, Some(Learner::TAMER));
    assert_ne!(a2c, tamer);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_slow_learner_never_holds_up_the_session_or_loses_a_signal() {
    let dir = tempdir("slow");
    let model = model(&dir, &config(), 1);
    // 8 ms per record: the learner falls ~5 s behind over 300 steps.
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::from_millis(8)))
            .unwrap();
    let began = Instant::now();
    let mut worst = Duration::ZERO;
    let mut signal_times = Vec::new();
    let mut t = 0.0;
    for i in 0..300 {
        t += 0.25;
        let call = Instant::now();
        session.advance(t).unwrap();
        let signal = Instant::now();
        session.signal(if i % 2 == 0 { 1.0 } else { -1.0 }, t + 0.1).unwrap();
        signal_times.push(signal.elapsed());
        session.poll().unwrap();
        worst = worst.max(call.elapsed());
    }
    let front_end = began.elapsed();
    signal_times.sort();
    eprintln!(
        "front end: 300 frames in {front_end:?}, worst frame {worst:?}; signal synced in \
         {:?} median, {:?} worst",
        signal_times[150], signal_times[299]
    );
    // 600+ records x 8 ms = 4.8 s of learning; the front end was not held up by it.
    assert!(front_end < Duration::from_secs(3), "the session took {front_end:?}");
    // A frame that waited for the learner would wait for its backlog: seconds.
    assert!(worst < Duration::from_millis(500), "one frame waited {worst:?}");
    // Every signal is on disk already, before the learner caught up.
    let log = FeedbackLog::load(&dir.join("session.jsonl")).unwrap();
    assert_eq!(log.signals().count(), 300);
    let finished = session.finish(t + 1.0).unwrap();
    let (bytes, _) = replayed_bytes(&finished.log, &model, None);
    assert!(bytes == std::fs::read(&finished.checkpoint).unwrap());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_killed_session_resumes_and_still_replays_bit_for_bit() {
    let dir = tempdir("resume");
    let model = model(&dir, &config(), 2);
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO)).unwrap();
    let t = teach(&mut session, 0.0, 130, None);
    session.signal(1.0, t + 0.2).unwrap();
    // Killed: no end, no save; and the process died mid-way through a line.
    drop(session);
    let log_path = dir.join("session.jsonl");
    let mut bytes = std::fs::read(&log_path).unwrap();
    bytes.extend_from_slice(br#"{"kind":"step","index":9999,"act"#);
    std::fs::write(&log_path, &bytes).unwrap();
    let before = FeedbackLog::load(&log_path).unwrap();
    assert_eq!(before.warnings.len(), 1);

    let mut session = LiveSession::resume(&log_path, None, None, Duration::ZERO).unwrap();
    let notices = session.poll().unwrap();
    assert!(
        notices
            .iter()
            .any(|n| matches!(n, mirl::session::Notice::Warning(w) if w.contains("cut off"))),
        "{notices:?}"
    );
    // The world continues where it was; indices go on.
    assert_eq!(session.stats().steps + session.stats().episodes, 130);
    let t = teach(&mut session, 0.0, 200, None);
    let finished = session.finish(t).unwrap();
    assert_eq!(finished.stats.steps + finished.stats.episodes, 330);
    let log = FeedbackLog::load(&log_path).unwrap();
    assert!(log.warnings.is_empty(), "the torn line was cut before appending");
    assert_eq!(log.records.iter().filter(|r| matches!(r, Record::Resumed { .. })).count(), 1);
    let (bytes, _) = replayed_bytes(&log_path, &model, None);
    assert!(bytes == std::fs::read(&finished.checkpoint).unwrap());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn bad_logs_and_other_models_get_clear_errors() {
    let dir = tempdir("bad");
    let config = config();
    let model = model(&dir, &config, 1);
    let other = self::model(&dir, &config, 9);
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO)).unwrap();
    let t = teach(&mut session, 0.0, 60, None);
    let finished = session.finish(t).unwrap();
    let log_path = finished.log.clone();

    // Resuming with another model.
    let err = LiveSession::resume(&log_path, Some(&other), None, Duration::ZERO)
        .err()
        .expect("another model is refused");
    assert!(matches!(err, SessionError::Log(LogError::OtherModel { .. })), "{err}");
    assert!(err.to_string().contains("another model"), "{err}");

    // A new session never overwrites a log.
    let err = LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO))
        .err()
        .expect("an existing log is not overwritten");
    assert!(err.to_string().contains("never overwrites"), "{err}");

    // A log whose steps were edited does not replay, and says which line.
    let text = std::fs::read_to_string(&log_path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let (n, line) = lines
        .iter()
        .enumerate()
        .find(|(_, l)| l.contains(r#""kind":"step""#) && l.contains(r#""picked":null"#))
        .map(|(n, l)| (n, l.clone()))
        .unwrap();
    lines[n] = line.replace(r#""picked":null"#, r#""picked":2"#);
    let edited = dir.join("edited.jsonl");
    std::fs::write(&edited, lines.join("\n") + "\n").unwrap();
    let log = FeedbackLog::load(&edited).unwrap();
    let net = logged_model(&edited, &log, Some(&model)).unwrap();
    let err = replay(&edited, &log, net, None).err().expect("an edited log is refused");
    let message = err.to_string();
    assert!(message.contains(&format!("line {} does not replay", n + 1)), "{message}");

    // Time going backwards.
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let last = lines.len() - 1;
    lines.insert(last, r#"{"kind":"signal","value":1.0,"time":0.0}"#.into());
    std::fs::write(&edited, lines.join("\n") + "\n").unwrap();
    let log = FeedbackLog::load(&edited).unwrap();
    let net = logged_model(&edited, &log, Some(&model)).unwrap();
    let err = replay(&edited, &log, net, None).err().expect("time order is checked");
    assert!(err.to_string().contains("before the previous record"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_lockstep_session_is_deterministic() {
    // Live, the robot acts by whatever policy the learner thread has sent
    // back so far (timing-dependent); in lockstep it waits for it.
    let run = |name: &str, learner: Learner| {
        let dir = tempdir(name);
        let model = model(&dir, &config(), 1);
        let mut options = options(&dir, learner, model, Duration::ZERO);
        options.lockstep = true;
        let mut session = LiveSession::start(options).unwrap();
        let t = teach(&mut session, 0.0, 400, None);
        let finished = session.finish(t).unwrap();
        let log = std::fs::read_to_string(&finished.log).unwrap();
        let body: Vec<&str> = log.lines().skip(1).collect();
        let header = FeedbackLog::load(&finished.log).unwrap().header;
        std::fs::remove_dir_all(dir).ok();
        (header.config_toml, body.join("\n"), finished.sha256, finished.updates)
    };
    for learner in [Learner::A2C, Learner::TAMER] {
        let first = run(&format!("lockstep-a-{learner:?}"), learner);
        let second = run(&format!("lockstep-b-{learner:?}"), learner);
        assert!(first.3 > 0);
        // Paths differ between the two folders, so compare without them.
        let strip = |s: &str| s.replace("lockstep-a", "X").replace("lockstep-b", "X");
        assert_eq!(strip(&first.1), strip(&second.1), "{learner:?}: the logs differ");
        assert_eq!(first.0, second.0);
        assert_eq!(first.3, second.3);
    }
}

#[test]
fn a_version_1_log_still_loads_resumes_and_replays() {
    // Version 1 kept the credit window under [teachers] (no [session]):
    // rewrite a session's log as version 1 wrote it; it replays to the
    // same network (a2c draws no head), and resumes by version 1's rules.
    let dir = tempdir("version-1");
    let config = config();
    let model = model(&dir, &config, 1);
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO)).unwrap();
    let t = teach(&mut session, 0.0, 200, None);
    let finished = session.finish(t + 1.0).unwrap();
    let text = std::fs::read_to_string(&finished.log).unwrap();
    let (header, rest) = text.split_once('\n').unwrap();
    let mut header: serde_json::Value = serde_json::from_str(header).unwrap();
    let mut table: toml::Table = header["config_toml"].as_str().unwrap().parse().unwrap();
    assert!(table.remove("session").is_some());
    header["config_toml"] = toml::to_string(&table).unwrap().into();
    header["version"] = 1.into();
    let old = dir.join("old.jsonl");
    std::fs::write(&old, format!("{header}\n{rest}")).unwrap();
    let log = FeedbackLog::load(&old).unwrap();
    assert_eq!(log.header.version, 1);
    let net = logged_model(&old, &log, Some(&model)).unwrap();
    let (learner, _) = replay(&old, &log, net, None).unwrap();
    let (saved, _) =
        checkpoint::load(&finished.checkpoint, &config.network_shape(), config.a2c.optimizer)
            .unwrap();
    assert!(learner.network().unwrap().parameters() == saved.parameters(), "v1 replay differs");
    // It resumes, appending to the version-1 log.
    let mut resumed = LiveSession::resume(&old, Some(&model), None, Duration::ZERO).unwrap();
    let t = teach(&mut resumed, 0.0, 20, None);
    resumed.finish(t + 1.0).unwrap();
    assert_eq!(FeedbackLog::load(&old).unwrap().header.version, 1);
}
