//! The teaching screen with scripted keys and time on ratatui's test
//! backend: what is on screen at each stage, what each key does.

use super::*;
use mirl::Config;
use mirl::Learner;
use mirl::nn::FusedMlp;
use mirl::robot::checkpoint;
use mirl::session::SessionOptions;
use mirl::session::log::{FeedbackLog, Record};
use ratatui::Terminal;
use ratatui::backend::TestBackend;
use ratatui::crossterm::event::KeyEventKind;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn smoke() -> Config {
    Config::load(&Path::new(env!("CARGO_MANIFEST_DIR")).join("../../configs/smoke.toml")).unwrap()
}

fn setup(name: &str, learner: Learner) -> (PathBuf, PathBuf, App) {
    setup_with(name, learner, smoke())
}

fn setup_with(name: &str, learner: Learner, config: Config) -> (PathBuf, PathBuf, App) {
    let dir = std::env::temp_dir().join(format!("mirl-app-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 5).unwrap();
    let model = dir.join("model.safetensors");
    let meta = config.checkpoint_meta("pretrain", 0, 5);
    checkpoint::save(&model, &net, &meta).unwrap();
    let session = LiveSession::start(SessionOptions {
        config,
        learner,
        model_path: model.clone(),
        log_path: dir.join("feedback.jsonl"),
        checkpoint_path: dir.join("personalised.safetensors"),
        env_seed: 1,
        learner_seed: 2,
        learner_delay: Duration::ZERO,
        lockstep: false,
    })
    .unwrap();
    (dir, model, App::new(session, learner.name(), 4.0))
}

fn press(code: KeyCode) -> KeyEvent {
    KeyEvent::new_with_kind(code, KeyModifiers::NONE, KeyEventKind::Press)
}

fn screen(terminal: &Terminal<TestBackend>) -> String {
    let buffer = terminal.backend().buffer();
    let width = buffer.area.width as usize;
    let symbols: Vec<&str> = buffer.content().iter().map(|c| c.symbol()).collect();
    symbols.chunks(width).map(|row| row.concat()).collect::<Vec<_>>().join("\n")
}

/// Runs the screen from `from` to `to` seconds in 10 ms ticks, drawing
/// every 50 ms; returns how many things were shown.
fn run(app: &mut App, terminal: &mut Terminal<TestBackend>, from: f64, to: f64) -> u64 {
    let before = app.session().stats().steps + app.session().stats().episodes;
    let mut t = from;
    let mut frame = 0;
    while t < to - 1e-9 {
        app.tick(t).unwrap();
        if frame % 5 == 0 {
            terminal.draw(|f| app.draw(f, t)).unwrap();
        }
        frame += 1;
        t += 0.01;
    }
    app.session().stats().steps + app.session().stats().episodes - before
}

#[test]
fn a_scripted_person_teaches_through_the_screen() {
    let (dir, model, mut app) = setup("scripted", Learner::A2C);
    let mut terminal = Terminal::new(TestBackend::new(100, 30)).unwrap();
    // 4 steps a second: 8 things shown in the first 2 s.
    assert_eq!(run(&mut app, &mut terminal, 0.0, 2.0), 8);
    let text = screen(&terminal);
    assert!(text.contains("mirl teach") && text.contains("Episode 1"), "{text}");
    assert!(text.contains("approve") && text.contains("quit (saves)"), "{text}");
    assert!(text.contains("strawberry") && text.contains('@'), "{text}");
    // Fruit is drawn in its colour.
    let buffer = terminal.backend().buffer();
    assert!(buffer.content().iter().any(|c| c.symbol() == "s" && c.fg == Color::Red));

    app.key(press(KeyCode::Up), 2.0).unwrap();
    app.key(press(KeyCode::Char('n')), 2.3).unwrap();
    app.key(press(KeyCode::Char('x')), 2.4).unwrap(); // no command: ignored
    assert_eq!(app.session().stats().signals(), 2);
    terminal.draw(|f| app.draw(f, 2.35)).unwrap();
    let text = screen(&terminal);
    assert!(text.contains("Signals 2") && text.contains("+1") && text.contains("-1"), "{text}");
    assert!(text.contains("disapproved"), "the screen flashes the last signal: {text}");

    // Faster: 4 * sqrt(2) steps a second.
    app.key(press(KeyCode::Right), 2.5).unwrap();
    assert!((app.speed() - 4.0 * 2f64.sqrt()).abs() < 1e-9);
    let shown = run(&mut app, &mut terminal, 2.5, 4.5);
    assert!((11..=12).contains(&shown), "{shown} in 2 s at 5.7 steps/s");

    // Paused: nothing moves, and the screen says so; keys still count.
    app.key(press(KeyCode::Char(' ')), 4.5).unwrap();
    assert!(app.paused());
    assert_eq!(run(&mut app, &mut terminal, 4.5, 6.5), 0);
    assert!(screen(&terminal).contains("paused"));
    app.key(press(KeyCode::Char('y')), 6.0).unwrap();
    app.key(press(KeyCode::Char(' ')), 6.5).unwrap();
    assert!(!app.paused());
    assert!(run(&mut app, &mut terminal, 6.5, 7.5) >= 5);

    // Save, then quit: the notice shows, and quitting finishes the session.
    app.key(press(KeyCode::Char('s')), 7.5).unwrap();
    // The learner thread writes it; wait for its notice (a busy machine may be slow).
    let waited = std::time::Instant::now();
    let saved = "saved personalised.safetensors (";
    while !screen(&terminal).contains(saved) && waited.elapsed() < Duration::from_secs(10) {
        std::thread::sleep(Duration::from_millis(20));
        app.tick(7.5).unwrap();
        terminal.draw(|f| app.draw(f, 7.5)).unwrap();
    }
    let text = screen(&terminal);
    assert!(text.contains(saved), "{text}");
    assert!(text.contains("robot …") && text.contains("personalised.safetensors│"), "{text}");
    run(&mut app, &mut terminal, 7.5, 7.6);
    app.key(press(KeyCode::Char('q')), 7.7).unwrap();
    assert!(app.quitting());
    let finished = app.into_session().finish(7.7).unwrap();

    // The log holds the signals at the scripted key times.
    let log = FeedbackLog::load(&finished.log).unwrap();
    let signals: Vec<(f32, f64)> = log.signals().collect();
    assert_eq!(signals, vec![(1.0, 2.0), (-1.0, 2.3), (1.0, 6.0)]);
    assert!(log.records.iter().any(|r| matches!(r, Record::End { .. })));
    // And replay gives the saved checkpoint, bit for bit.
    let net = mirl::session::logged_model(&finished.log, &log, Some(&model)).unwrap();
    let (learner, checks) = mirl::session::replay(&finished.log, &log, net, None).unwrap();
    assert_eq!(checks.len(), 2);
    assert!(checks.iter().all(|c| c.matches()), "{checks:?}");
    let bytes = learner.checkpoint_bytes(Path::new("x")).unwrap();
    assert!(bytes == std::fs::read(&finished.checkpoint).unwrap());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn an_infer_session_shows_what_it_believes_the_person_likes() {
    let mut config = smoke();
    config.experiment.pretrain_tasks =
        mirl::config::PretrainTasks::AnyPreference(mirl_env::WeightRange::default());
    let (dir, _, mut app) = setup_with("infer", Learner::INFER, config);
    let mut terminal = Terminal::new(TestBackend::new(100, 40)).unwrap();
    run(&mut app, &mut terminal, 0.0, 0.5);
    let text = screen(&terminal);
    assert!(text.contains("Learner infer"), "{text}");
    assert!(text.contains("What it believes you like (0 signals used)"), "{text}");
    assert!(text.contains("chance it is liked"), "{text}");
    assert!(text.contains("told this episode: "), "{text}");
    assert!(text.contains("If you stopped now: not known until it has"), "{text}");
    // A scripted person approves each strawberry the robot picks and
    // disapproves any other pick, half a second after it appears.
    let mut t = 0.5;
    let mut picks = app.session().stats().picks.clone();
    while t < 400.0 && app.session().belief().is_some_and(|b| b.signals() < 40) {
        run(&mut app, &mut terminal, t, t + 0.25);
        t += 0.25;
        let now = app.session().stats().picks.clone();
        if let Some(kind) = (0..now.len()).find(|&k| now[k] > picks[k]) {
            let key = if kind == 0 { KeyCode::Char('y') } else { KeyCode::Char('n') };
            app.key(press(key), t + 0.5).unwrap();
        }
        picks = now;
    }
    // The learner thread may lag a frame: wait for its latest belief.
    let waited = std::time::Instant::now();
    while app.session().belief().is_some_and(|b| b.signals() < 40)
        && waited.elapsed() < Duration::from_secs(10)
    {
        std::thread::sleep(Duration::from_millis(20));
        app.tick(t).unwrap();
    }
    terminal.draw(|f| app.draw(f, t)).unwrap();
    let text = screen(&terminal);
    let belief = |l: &&str| l.contains("liked") || l.contains("not sure");
    let line = |name: &str| text.lines().find(|l| l.contains(name) && belief(l));
    let strawberry = line("strawberry").unwrap_or_else(|| panic!("{text}"));
    assert!(strawberry.contains("liked") && !strawberry.contains("disliked"), "{text}");
    assert!(line("apple").is_some_and(|l| l.contains("disliked")), "{text}");
    assert!(text.contains("signals used)"), "{text}");
    // The panel says what the learner estimated for that belief.
    let estimate = *app.session().stop_estimate().unwrap_or_else(|| panic!("{text}"));
    let said = format!("If you stopped now: about {:.0} % of the best", 100.0 * estimate.median);
    assert!(text.contains(&said), "{said:?} in {text}");
    let bound = format!("(at least {:.0} %, 9 chances in 10)", 100.0 * estimate.at_least);
    assert!(text.contains(&bound), "{bound:?} in {text}");
    // Told strawberries are liked and the rest are not, it is sure of most of the best.
    assert!(estimate.median > 0.5 && estimate.at_least <= estimate.median, "{estimate:?}");
    drop(app);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_small_terminal_is_told_what_size_is_needed() {
    let (dir, _, mut app) = setup("small", Learner::A2C);
    let mut terminal = Terminal::new(TestBackend::new(40, 10)).unwrap();
    app.tick(0.0).unwrap();
    terminal.draw(|f| app.draw(f, 0.0)).unwrap();
    let text = screen(&terminal).split_whitespace().collect::<Vec<_>>().join(" ");
    assert!(text.contains("The terminal is 40x10; mirl teach needs"), "{text}");
    // The robot waits while the person cannot see it.
    let shown = app.session().stats().steps + app.session().stats().episodes;
    for i in 1..100 {
        app.tick(f64::from(i) * 0.05).unwrap();
    }
    assert_eq!(app.session().stats().steps + app.session().stats().episodes, shown);
    drop(app);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn long_paths_keep_their_end() {
    assert_eq!(tail("abc", 5), "abc");
    assert_eq!(tail("/a/very/long/path.jsonl", 10), "…ath.jsonl");
}

#[test]
fn keys_map_to_commands() {
    let ctrl = |c| KeyEvent::new(KeyCode::Char(c), KeyModifiers::CONTROL);
    assert_eq!(Command::of(ctrl('c')), Some(Command::Quit));
    assert_eq!(Command::of(ctrl('s')), None);
    assert_eq!(Command::of(press(KeyCode::Esc)), Some(Command::Quit));
    assert_eq!(Command::of(press(KeyCode::Down)), Some(Command::Disapprove));
    assert_eq!(Command::of(press(KeyCode::Left)), Some(Command::Slower));
    assert_eq!(Command::of(press(KeyCode::Char('z'))), None);
}

#[test]
fn the_pace_stays_within_bounds() {
    let (dir, _, mut app) = setup("pace", Learner::TAMER);
    for i in 0..20 {
        app.key(press(KeyCode::Left), f64::from(i) * 0.01).unwrap();
    }
    assert_eq!(app.speed(), MIN_SPEED);
    for i in 0..20 {
        app.key(press(KeyCode::Right), 1.0 + f64::from(i) * 0.01).unwrap();
    }
    assert_eq!(app.speed(), MAX_SPEED);
    drop(app);
    std::fs::remove_dir_all(dir).ok();
}
