//! A teaching session with a simulated person instead of a keyboard, at a
//! human pace on a scripted clock: how long would a real person have to
//! teach before the robot's picks change? It drives the same `LiveSession`
//! as `mirl teach` (so it writes a real, replayable feedback log) and then
//! evaluates the personalised checkpoint.
//!
//! cargo run --release -p mirl --example simulated_session -- \
//!     MODEL MINUTES [a2c|tamer|infer] [preset] [moves] [steps_per_second] [min,max] [config.toml]
//!
//! `infer` needs a robot pre-trained for any preference (configs/universal.toml):
//! its personalised checkpoint is the same network told the inferred preference.

use std::path::PathBuf;
use std::time::{Duration, Instant};

use mirl::Config;
use mirl::Learner;
use mirl::base::streams::Stream;
use mirl::experiment::phase::{evaluate_on, evaluate_personalised};
use mirl::people::person::{Preset, SimulatedPerson};
use mirl::people::teacher::{BinaryTeacher, Transition};
use mirl::robot::checkpoint;
use mirl::robot::eval::PolicyMode;
use mirl::session::{LiveSession, SessionOptions, Shown};

/// The session's seed (as `mirl teach --seed`): every stream derives from it.
const SEED: u64 = 0;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let usage = "usage: simulated_session MODEL MINUTES [a2c|tamer|infer] [preset] [moves] [steps/s] [min,max] [config]";
    let model = PathBuf::from(args.first().ok_or(usage)?);
    let minutes: f64 = args.get(1).ok_or(usage)?.parse()?;
    let learner = match args.get(2).map(String::as_str) {
        None | Some("a2c") => Learner::A2C,
        Some("tamer") => Learner::TAMER,
        Some("infer") => Learner::INFER,
        Some(other) => return Err(format!("unknown learner {other}: {usage}").into()),
    };
    let preset = match args.get(3) {
        None => Preset::Attentive,
        Some(name) => *Preset::ALL.iter().find(|p| p.name() == name).ok_or(usage)?,
    };
    let judge_moves = args.get(4).is_some_and(|a| a == "moves");
    let speed: f64 = args.get(5).map_or(Ok(4.0), |s| s.parse())?;

    let (meta, _) = checkpoint::read(&model)?;
    // The checkpoint's config, or a config file (as `mirl teach --config`).
    let mut config = match args.get(7) {
        Some(path) => Config::load(std::path::Path::new(path))?,
        None => Config::from_toml(&meta.config_toml, &model)?,
    };
    // Optional: the credit window as MIN,MAX seconds (default: the config's).
    if let Some(window) = args.get(6) {
        let (min, max) = window.split_once(',').ok_or(usage)?;
        config.session.credit =
            mirl::people::credit::CreditWindow { min_delay: min.parse()?, max_delay: max.parse()? };
        config.session.credit.validate()?;
    }
    let dir = std::env::temp_dir().join(format!("mirl-simulated-{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    let mut session = LiveSession::start(SessionOptions {
        config: config.clone(),
        learner,
        model_path: model.clone(),
        log_path: dir.join("feedback.jsonl"),
        checkpoint_path: dir.join("personalised.safetensors"),
        env_seed: Stream::SessionEnv.seed(SEED),
        learner_seed: Stream::SessionLearner.seed(SEED),
        learner_delay: Duration::ZERO,
        lockstep: true,
    })?;
    let judge = BinaryTeacher::new(&config.tasks.preferences, Stream::SimulatedJudge.seed(SEED));
    let judge = if judge_moves { judge.judging_moves() } else { judge };
    let mut faults = preset.faults();
    faults.step_seconds = 1.0 / speed;
    let mut person = SimulatedPerson::new(judge, faults, Stream::SimulatedFaults.seed(SEED))?;

    let started = Instant::now();
    let period = 1.0 / speed;
    let mut pending: Vec<(f64, f32)> = Vec::new();
    let mut t = 0.0;
    let mut index = 0u64;
    while t < minutes * 60.0 {
        for &(time, value) in pending.iter().filter(|(time, _)| *time <= t) {
            session.signal(value, time)?;
        }
        pending.retain(|(time, _)| *time > t);
        person.before_step(0, session.world());
        if let Shown::Step { action, picked, done, .. } = session.advance(t)? {
            let moved_to = (!done).then(|| session.world().agent());
            let step = Transition { copy: 0, action, picked, env_reward: 0.0, moved_to };
            if let Some(signal) = person.watch(index, &step) {
                // The person's delay, from the moment this step appeared.
                let delay = signal.time - index as f64 * period;
                pending.push((t + delay.max(0.0), signal.value));
                pending.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
            index += 1;
        }
        session.poll()?;
        t += period;
    }
    let finished = session.finish(t)?;
    let (mut before, _) = checkpoint::load(&model, &config.network_shape(), config.a2c.optimizer)?;
    let (mut after, after_meta) =
        checkpoint::load(&finished.checkpoint, &config.network_shape(), config.a2c.optimizer)?;
    let mode = if learner == Learner::TAMER { PolicyMode::Greedy } else { PolicyMode::Stochastic };
    let mut eval_config = config.clone();
    eval_config.experiment.eval_episodes = 2000;
    let (b, a) = match &after_meta.preference {
        // Before: told the prior's mean (it knows nothing); after: the posterior's.
        Some(told) => {
            // Scored by the simulated person's own weights.
            let prior = config.session.infer.prior;
            let nothing = vec![(prior.low + prior.high) / 2.0; told.len()];
            let wants = &config.tasks.preferences;
            (
                evaluate_personalised(&eval_config, &mut before, 0, &nothing, wants, mode)?,
                evaluate_personalised(&eval_config, &mut after, 0, told, wants, mode)?,
            )
        }
        None => (
            evaluate_on(&eval_config, &mut before, 0, true, mode)?,
            evaluate_on(&eval_config, &mut after, 0, true, mode)?,
        ),
    };
    let show = |r: &mirl::robot::eval::EvalReport| {
        let d = &r.distribution;
        let oracle = r.oracle.as_ref().and_then(|o| o.fraction);
        format!(
            "return {:.3} ({} of oracle), {:.2} fruits/episode, distribution {} %",
            r.mean_return,
            oracle.map_or_else(|| "-".to_string(), |f| format!("{:.1} %", 100.0 * f)),
            r.picks_per_episode,
            d.iter().map(|p| format!("{:.1}", 100.0 * p)).collect::<Vec<_>>().join(" / ")
        )
    };
    println!(
        "{minutes} min at {speed} steps/s, {} person{}, {learner:?}: {} steps, {} signals (+{} / -{}), {} updates, {:.1} s of compute",
        preset.name(),
        if judge_moves { " judging moves" } else { "" },
        finished.stats.steps,
        finished.stats.signals(),
        finished.stats.approvals,
        finished.stats.disapprovals,
        finished.updates,
        started.elapsed().as_secs_f64()
    );
    println!("  before ({mode:?}): {}", show(&b));
    println!("  after  ({mode:?}): {}", show(&a));
    if let Some((mean, liked)) = &finished.belief {
        let names = &config.world.fruit_types;
        for ((name, w), p) in names.iter().zip(mean).zip(liked) {
            println!("  believes: {name} w {w:+.2}, liked with {:.0} %", 100.0 * p);
        }
    }
    println!("  log: {}", finished.log.display());
    Ok(())
}
