//! `mirl teach` and `mirl replay`: a person personalises the robot by hand.
//!
//! The terminal loop only reads keys and the clock and draws; everything
//! else is [`app::App`] (testable without a terminal) and the library's
//! [`mirl::session`] (the log, the learner thread, replay).

pub mod app;

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Result, bail};
use mirl::Learner;
use mirl::base::streams::Stream;
use mirl::robot::checkpoint;
use mirl::session::log::FeedbackLog;
use mirl::session::log::short_hash;
use mirl::session::{Finished, LiveSession, SessionOptions};
use ratatui::crossterm::event::{self, Event, KeyEventKind};

use self::app::App;

/// `mirl teach`: its flags.
#[derive(clap::Args)]
pub struct Args {
    /// The pre-trained checkpoint to start from (make one with `mirl pretrain`).
    #[arg(long, required_unless_present = "resume")]
    pub model: Option<PathBuf>,
    /// The session's config (default: the one the checkpoint was trained with).
    #[arg(long, short, conflicts_with = "resume")]
    pub config: Option<PathBuf>,
    /// How the robot learns from you: `infer` (infers what you like, for a robot
    /// pre-trained for any preference, as configs/universal.toml; the default for
    /// such a robot: the personalise study measures it best), `a2c` (fine-tunes the
    /// pre-trained policy, the paper's method; the default for the paper's robots) or
    /// `tamer` (Deep TAMER: learns to predict your signals).
    #[arg(long, conflicts_with = "resume", value_name = "a2c|tamer|infer")]
    pub learner: Option<Learner>,
    /// Steps per second at the start (←/→ change it while running).
    #[arg(long, default_value_t = 4.0)]
    pub speed: f64,
    /// The feedback log to write (default: runs/teach/session-<time>/feedback.jsonl).
    #[arg(long, conflicts_with = "resume")]
    pub log: Option<PathBuf>,
    /// Where the personalised checkpoint goes (default: beside the log).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Seed of the episodes and of the learner.
    #[arg(long, default_value_t = 0, conflicts_with = "resume")]
    pub seed: u64,
    /// Continue the interrupted (or finished) session of this feedback log.
    #[arg(long)]
    pub resume: Option<PathBuf>,
}

/// `mirl replay`: its flags.
#[derive(clap::Args)]
pub struct ReplayArgs {
    /// The feedback log.
    pub log: PathBuf,
    /// The pre-trained checkpoint (default: the path in the log's header; its hash must match).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Replay into this learner instead of the session's.
    #[arg(long, value_name = "a2c|tamer|infer")]
    pub learner: Option<Learner>,
    /// Where the checkpoint goes (default: beside the log, `.replay-<learner>.safetensors`).
    #[arg(long)]
    pub out: Option<PathBuf>,
}

pub fn teach(args: Args) -> Result<()> {
    anyhow::ensure!(
        (app::MIN_SPEED..=app::MAX_SPEED).contains(&args.speed),
        "--speed must be between {} and {} steps per second",
        app::MIN_SPEED,
        app::MAX_SPEED
    );
    if !std::io::stdout().is_terminal() || !std::io::stdin().is_terminal() {
        bail!(
            "mirl teach needs a terminal to show the robot and read your keys: run it in a \
             terminal window, not through a pipe or a redirect"
        );
    }
    let session = match &args.resume {
        Some(log) => {
            LiveSession::resume(log, args.model.as_deref(), args.out.as_deref(), Duration::ZERO)?
        }
        None => {
            let Some(model) = args.model.clone() else {
                bail!(
                    "mirl teach needs --model <pre-trained checkpoint> (make one with \
                     `mirl pretrain`), or --resume <feedback log>"
                );
            };
            let config = crate::runs::config_for(&model, args.config.as_deref())?;
            let learner = match args.learner {
                Some(learner) => learner,
                None => crate::runs::default_learner(&model, &config)?,
            };
            let (log_path, checkpoint_path) = match (&args.log, &args.out) {
                (Some(log), out) => {
                    (log.clone(), out.clone().unwrap_or_else(|| log.with_extension("safetensors")))
                }
                (None, out) => {
                    let dir = crate::runs::run_folder(Path::new("runs/teach"), "session");
                    (
                        dir.join("feedback.jsonl"),
                        out.clone().unwrap_or_else(|| dir.join("personalised.safetensors")),
                    )
                }
            };
            LiveSession::start(SessionOptions {
                config,
                learner,
                model_path: model,
                log_path,
                checkpoint_path,
                env_seed: Stream::SessionEnv.seed(args.seed),
                learner_seed: Stream::SessionLearner.seed(args.seed),
                learner_delay: Duration::ZERO,
                lockstep: false,
            })?
        }
    };
    let learner = session.learner();
    let app = App::new(session, learner.name(), args.speed);
    let (app, elapsed) = run_terminal(app)?;
    let session = app.into_session();
    let names = session.world().config().fruit_types.clone();
    let finished = session.finish(elapsed)?;
    print_finished(&finished, &names);
    Ok(())
}

/// Opens the terminal, runs the screen until the person quits, restores
/// the terminal (also on an error or a panic).
fn run_terminal(mut app: App) -> Result<(App, f64)> {
    let mut terminal = ratatui::init();
    let start = Instant::now();
    let result = (|| -> Result<()> {
        loop {
            let now = start.elapsed().as_secs_f64();
            app.tick(now)?;
            terminal.draw(|frame| app.draw(frame, now))?;
            if app.quitting() {
                return Ok(());
            }
            // Wait for a key until the next step is due (and redraw at
            // least 20 times a second for the flashes and messages).
            let wait = app.time_to_next_step(now).min(0.05);
            if event::poll(Duration::from_secs_f64(wait))? {
                while event::poll(Duration::ZERO)? {
                    if let Event::Key(key) = event::read()?
                        && key.kind != KeyEventKind::Release
                    {
                        // The key's time is when it was read: the loop never
                        // waits on learning, so that is within a frame.
                        app.key(key, start.elapsed().as_secs_f64())?;
                    }
                }
            }
        }
    })();
    ratatui::restore();
    result?;
    Ok((app, start.elapsed().as_secs_f64()))
}

fn print_finished(finished: &Finished, names: &[String]) {
    let s = &finished.stats;
    println!(
        "Session over: {} steps in {} episodes, {} signals (+{} / -{}), {} updates.",
        s.steps,
        s.episodes,
        s.signals(),
        s.approvals,
        s.disapprovals,
        finished.updates
    );
    if let Some((mean, liked)) = &finished.belief {
        let parts: Vec<String> = mean
            .iter()
            .zip(liked)
            .zip(names)
            .map(|((w, p), name)| format!("{name} w {w:+.2} (liked: {:.0} %)", 100.0 * p))
            .collect();
        println!("What it believes you like: {}.", parts.join("; "));
    }
    if let Some(e) = &finished.stop_estimate {
        println!(
            "It estimates it now does about {:.0} % of the best it could for you (at least {:.0} %, \
             {:.0} chances in 10); `mirl eval --model {} --weights W1,W2,...` with your own weights \
             measures it.",
            100.0 * e.median,
            100.0 * e.at_least,
            10.0 * e.confidence,
            finished.checkpoint.display()
        );
    }
    println!(
        "Saved the personalised robot to {} (sha256 {}).",
        finished.checkpoint.display(),
        finished.sha256
    );
    println!("Every step and signal is in {}.", finished.log.display());
    println!("\nSee how it picks now:\n  mirl eval --model {}", finished.checkpoint.display());
    println!(
        "Go on teaching it:\n  mirl teach --resume {}\nRebuild the checkpoint from the log:\n  mirl replay {}",
        finished.log.display(),
        finished.log.display()
    );
}

/// `mirl replay`: re-runs a log's learning and checks it against the session's saves.
pub fn replay(args: &ReplayArgs) -> Result<()> {
    let (log_path, model, learner, out) =
        (args.log.as_path(), args.model.as_deref(), args.learner, args.out.as_deref());
    let log = FeedbackLog::load(log_path)?;
    for warning in &log.warnings {
        eprintln!("warning: {warning}");
    }
    let net = mirl::session::logged_model(log_path, &log, model)?;
    let other = learner.is_some_and(|l| l.name() != log.header.learner);
    let started = Instant::now();
    let (session, checks) = mirl::session::replay(log_path, &log, net, learner)?;
    let kind = session.kind_name();
    let out = out.map_or_else(
        || log_path.with_extension(format!("replay-{kind}.safetensors")),
        Path::to_path_buf,
    );
    let bytes = session.checkpoint_bytes(&out)?;
    checkpoint::write_atomically(&out, &bytes)?;
    let s = session.stats();
    println!(
        "Replayed {} records ({} steps, {} signals) into the {kind} learner in {:.2} s: {} updates.",
        log.records.len(),
        s.steps,
        s.signals(),
        started.elapsed().as_secs_f64(),
        session.updates()
    );
    println!("Wrote {} (sha256 {}).", out.display(), mirl::session::log::sha256_hex(&bytes));
    if other {
        println!(
            "The session learnt with {}; this replay used {kind}, so its saves are not compared.",
            log.header.learner
        );
        return Ok(());
    }
    let matched = checks.iter().filter(|c| c.matches()).count();
    for c in &checks {
        match &c.logged_sha256 {
            Some(logged) if c.matches() => {
                println!(
                    "  save at {:>8.2} s: reproduced bit for bit ({})",
                    c.time,
                    short_hash(logged)
                )
            }
            Some(logged) => println!(
                "  save at {:>8.2} s: DIFFERS (session {}, replay {})",
                c.time,
                short_hash(logged),
                short_hash(&c.replayed_sha256)
            ),
            None => println!("  save at {:>8.2} s: the session died before writing it", c.time),
        }
    }
    let written = checks.iter().filter(|c| c.logged_sha256.is_some()).count();
    if matched < written {
        bail!(
            "{} of {written} saved checkpoints were not reproduced: this mirl build learns \
             differently from the one that recorded the session",
            written - matched
        );
    }
    Ok(())
}
