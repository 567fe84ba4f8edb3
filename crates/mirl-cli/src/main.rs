//! `mirl`: the command line. Thin by design: it parses flags, loads the
//! config, calls the libraries and prints what they return.

mod progress;
mod runs;
mod serve;
mod teach;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use mirl::Config;
use mirl::experiment::phase::Phase;
use mirl_env::render::{Palette, render};
use mirl_env::{Action, Env, FruitWorld, Task, TaskSet};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

#[derive(Parser)]
#[command(
    name = "mirl",
    version,
    about = "Personalise a robot by interactive RL with multi-task pre-training"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Args)]
struct ConfigArg {
    /// The run's TOML config (default: the built-in `paper` config, which
    /// `configs/paper.toml` spells out and `mirl config show` prints).
    #[arg(long, short)]
    config: Option<PathBuf>,
}

impl ConfigArg {
    fn load(&self) -> Result<Config> {
        load_or_default(self.config.as_deref())
    }
}

/// The config at `path`, or the built-in default (the spec's `paper`
/// configuration) so the binary works from any folder.
fn load_or_default(path: Option<&std::path::Path>) -> Result<Config> {
    Ok(match path {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    })
}

#[derive(Subcommand)]
enum Command {
    /// Reproduce the paper's Figure 2: pre-train, fine-tune, baseline, all seeds, plots, summary.
    Reproduce {
        #[command(flatten)]
        config: ConfigArg,
        /// Run this many seeds instead of the config's.
        #[arg(long)]
        seeds: Option<usize>,
        /// Folder under which the run folder is made.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        #[command(flatten)]
        shard: ShardArgs,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
    /// Write a run folder's results, CSVs, summary and figures from its seeds (after
    /// `mirl reproduce --shard`): the same bytes one process would have written.
    Report {
        /// The run folder the shards shared.
        run_dir: PathBuf,
    },
    /// Multi-task pre-training alone: writes <out>/pretrain.{csv,safetensors}.
    Pretrain {
        #[command(flatten)]
        run: PhaseArgs,
    },
    /// Fine-tune a pre-trained checkpoint from the simulated teacher.
    Finetune {
        #[command(flatten)]
        run: PhaseArgs,
        /// The pre-trained checkpoint.
        #[arg(long)]
        model: PathBuf,
    },
    /// The baseline alone: A2C from scratch on the personalisation task.
    Baseline {
        #[command(flatten)]
        run: PhaseArgs,
    },
    /// Evaluate a checkpoint: returns, picks, collected distribution.
    Eval {
        /// The config (default: the one the checkpoint was trained with).
        #[arg(long, short)]
        config: Option<PathBuf>,
        /// The checkpoint.
        #[arg(long)]
        model: PathBuf,
        /// `personalisation` (d = 0), `pretraining` (each task, descriptor shown) or
        /// `held-out` (random preference profiles the robot is told: for a robot
        /// pre-trained with `pretrain_tasks = { any-preference = ... }`).
        #[arg(long, default_value = "personalisation")]
        tasks: String,
        /// Held-out profiles to draw (with `--tasks held-out`).
        #[arg(long, default_value_t = 50)]
        profiles: usize,
        /// Episodes (default: the config's eval_episodes).
        #[arg(long)]
        episodes: Option<usize>,
        /// The most probable action instead of sampling.
        #[arg(long)]
        greedy: bool,
        /// Seed of the evaluation episodes.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Score the robot by these weights, one per fruit type (`0,1,0`: a
        /// person who likes only the second type), instead of what it was
        /// taught (a personalised `infer` checkpoint's inferred preference)
        /// or the config's personalisation task.
        #[arg(long, value_name = "W1,W2,...", allow_hyphen_values = true)]
        weights: Option<String>,
    },
    /// Teach the robot yourself: watch it in the terminal and approve (↑ or y) or disapprove
    /// (↓ or n) what it does; it learns as it goes. Quitting saves the personalised checkpoint.
    Teach {
        /// The pre-trained checkpoint to start from (make one with `mirl pretrain`).
        #[arg(long, required_unless_present = "resume")]
        model: Option<PathBuf>,
        /// The session's config (default: the one the checkpoint was trained with).
        #[arg(long, short, conflicts_with = "resume")]
        config: Option<PathBuf>,
        /// How the robot learns from you: `infer` (infers what you like, for a robot
        /// pre-trained for any preference, as configs/universal.toml; the default for
        /// such a robot: the personalise study measures it best), `a2c` (fine-tunes the
        /// pre-trained policy, the paper's method; the default for the paper's robots) or
        /// `tamer` (Deep TAMER: learns to predict your signals).
        #[arg(long, value_enum, conflicts_with = "resume")]
        learner: Option<LearnerArg>,
        /// Steps per second at the start (←/→ change it while running).
        #[arg(long, default_value_t = 4.0)]
        speed: f64,
        /// The feedback log to write (default: runs/teach/session-<time>/feedback.jsonl).
        #[arg(long, conflicts_with = "resume")]
        log: Option<PathBuf>,
        /// Where the personalised checkpoint goes (default: beside the log).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Seed of the episodes and of the learner.
        #[arg(long, default_value_t = 0, conflicts_with = "resume")]
        seed: u64,
        /// Continue the interrupted (or finished) session of this feedback log.
        #[arg(long)]
        resume: Option<PathBuf>,
    },
    /// Teach in the browser: serve many participants at once, each with an unguessable link,
    /// their own session, log and personalised robot under --out.
    Serve {
        /// The pre-trained checkpoint every participant starts from (without --study).
        #[arg(long, required_unless_present = "study")]
        model: Option<PathBuf>,
        /// A study: consent, instructions, conditions (each with its model), a time limit
        /// and a questionnaire (see the README's example).
        #[arg(long)]
        study: Option<PathBuf>,
        /// The sessions' config (default: the one the checkpoint was trained with).
        #[arg(long, short)]
        config: Option<PathBuf>,
        /// How the robots learn (as for `mirl teach`; default: `infer` for a robot
        /// pre-trained for any preference, else `a2c`).
        #[arg(long, value_enum)]
        learner: Option<LearnerArg>,
        /// The run folder: participants.json (their links) and participants/<id>/.
        /// Serving an existing folder again resumes its sessions.
        #[arg(long, default_value = "runs/serve")]
        out: PathBuf,
        /// The address to listen on. Anything but loopback also needs --allow-remote.
        #[arg(long, default_value = "127.0.0.1")]
        address: std::net::IpAddr,
        /// The port (0: any free one; the links printed say which).
        #[arg(long, default_value_t = 8000)]
        port: u16,
        /// Allow an address other machines can reach.
        #[arg(long)]
        allow_remote: bool,
        /// Participants to make links for (a new run folder only).
        #[arg(long, default_value_t = 1)]
        participants: usize,
        /// Seed of every participant's episodes and learner.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Re-run the learning of a feedback log: rebuilds the session's checkpoint bit for bit,
    /// or feeds the same feedback to another learner.
    Replay {
        /// The feedback log.
        log: PathBuf,
        /// The pre-trained checkpoint (default: the path in the log's header; its hash must match).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Replay into this learner instead of the session's.
        #[arg(long, value_enum)]
        learner: Option<LearnerArg>,
        /// Where the checkpoint goes (default: beside the log, `.replay-<learner>.safetensors`).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// List the experiments.
    Exp {
        #[command(subcommand)]
        what: ExpCommand,
    },
    /// Watch a robot that acts at random for one episode of the world.
    Demo {
        #[command(flatten)]
        config: ConfigArg,
        /// Seed of the episode (the same seed shows the same episode).
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Which task: a fruit type's name for its pre-training task, or
        /// `personalisation` for the user's preferences.
        #[arg(long, default_value = "personalisation")]
        task: String,
        /// Print the grid after every step instead of at the start and end.
        #[arg(long)]
        every_step: bool,
        /// Plain text, no colours.
        #[arg(long)]
        no_colour: bool,
    },
    /// Measure throughput; prints one JSON line.
    Bench {
        #[command(subcommand)]
        what: BenchCommand,
    },
    /// Check a config file, or print it with every default filled in.
    Config {
        #[command(subcommand)]
        what: ConfigCommand,
    },
}

#[derive(Clone, Copy, ValueEnum)]
enum LearnerArg {
    A2c,
    Tamer,
    Infer,
}

impl From<LearnerArg> for mirl::Learner {
    fn from(l: LearnerArg) -> Self {
        match l {
            LearnerArg::A2c => Self::A2c,
            LearnerArg::Tamer => Self::Tamer,
            LearnerArg::Infer => Self::Infer,
        }
    }
}

#[derive(Args)]
struct PhaseArgs {
    #[command(flatten)]
    config: ConfigArg,
    /// The run's seed.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Folder for the metrics CSV and the checkpoint.
    #[arg(long, default_value = "runs/single")]
    out: PathBuf,
}

#[derive(Subcommand)]
enum ExpCommand {
    /// Print the experiments mirl can run.
    List,
    /// Personalising by inference: a robot for any preference learns what a simulated
    /// person likes from their signals (% of oracle against signals and minutes).
    Personalise {
        /// The study's config: its [personalise] section, and pretrain_tasks set to
        /// any-preference (configs/personalise.toml).
        #[arg(long, short)]
        config: PathBuf,
        /// Take each seed's robot from an earlier run (`DIR/seed-<s>/pretrain.safetensors`)
        /// instead of pre-training it (sets the config's `personalise.pretrained`).
        #[arg(long)]
        pretrained: Option<PathBuf>,
        /// Folder under which the run folder is made.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        #[command(flatten)]
        shard: ShardArgs,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
    /// The cost of personalisation: learners x starts x simulated people.
    Teachers {
        /// The study's config, its [teachers] section (default: the built-in
        /// config, which `configs/teachers.toml` spells out).
        #[arg(long, short)]
        config: Option<PathBuf>,
        /// Folder under which the run folder is made.
        #[arg(long, default_value = "runs")]
        out: PathBuf,
        #[command(flatten)]
        shard: ShardArgs,
        /// No progress bars.
        #[arg(long)]
        quiet: bool,
    },
}

/// Where a run goes, and which share of its seeds this process runs.
#[derive(clap::Args)]
struct ShardArgs {
    /// The run folder itself (instead of a new one under --out); needed with --shard.
    #[arg(long)]
    run_dir: Option<PathBuf>,
    /// Run only shard I of N (0-based: 0/3, 1/3, 2/3): every N-th seed, into
    /// --run-dir, which the shards share; `mirl report` merges them.
    #[arg(long, value_name = "I/N", requires = "run_dir")]
    shard: Option<String>,
}

impl ShardArgs {
    fn parse(&self) -> Result<runs::Placement> {
        let shard = self.shard.as_deref().map(runs::parse_shard).transpose()?;
        Ok(runs::Placement { run_dir: self.run_dir.clone(), shard })
    }
}

#[derive(Subcommand)]
enum BenchCommand {
    /// What each session learner computes per record (signal, step, episode), in
    /// microseconds: how long one holds the learner thread.
    Signal {
        #[command(flatten)]
        config: ConfigArg,
        /// Signals of the attentive simulated person in the timed session.
        #[arg(long, default_value_t = 300)]
        signals: u64,
    },
    /// Steps per second of one env (grid and egocentric) and of the vectorised env.
    Env {
        #[command(flatten)]
        config: ConfigArg,
        /// Copies in the vectorised env.
        #[arg(long, default_value_t = 16)]
        copies: usize,
        /// Seconds timed per repeat.
        #[arg(long, default_value_t = 1.0)]
        seconds: f64,
        /// Timed repeats per figure (the median is reported, with min and max).
        #[arg(long, default_value_t = 5)]
        repeats: usize,
    },
    /// Simulated participants against `mirl serve` on loopback: step delivery and signal
    /// acknowledgement latency, signals lost, the server's CPU share; participants double
    /// until a p95 passes 100 ms.
    Serve {
        /// The robot they teach (default: an untrained network of the built-in config).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Participants at the first level.
        #[arg(long, default_value_t = 20)]
        participants: usize,
        /// The most participants tried.
        #[arg(long, default_value_t = 640)]
        max_participants: usize,
        /// Seconds per level.
        #[arg(long, default_value_t = 10.0)]
        seconds: f64,
        /// Participants of the idle level (connect, draw a frame, go; then
        /// the idle server's CPU and `status.json` time); 0 skips it.
        #[arg(long, default_value_t = 300)]
        idle: usize,
    },
    /// Env steps per second of A2C training (one thread), and the time of one update.
    Train {
        #[command(flatten)]
        config: ConfigArg,
        /// The views to measure: `grid`, `egocentric` or `both`.
        #[arg(long, default_value = "both")]
        view: String,
        /// The first layers to measure: `dense`, `sparse` or `both`.
        #[arg(long, default_value = "both")]
        first_layer: String,
        /// Seconds timed per repeat (each trains from the same start, seed 0).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Timed repeats (the median is reported, with min and max).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
}

#[derive(Subcommand)]
enum ConfigCommand {
    /// Say whether a config is valid, and if not, what to fix.
    Check {
        /// The TOML file.
        path: PathBuf,
    },
    /// Print a config with every default filled in.
    Show {
        #[command(flatten)]
        config: ConfigArg,
    },
}

fn main() -> ExitCode {
    match run(Cli::parse()) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Reproduce { config, seeds, out, shard, quiet } => {
            let mut config = config.load()?;
            if let Some(n) = seeds {
                config.experiment.seeds = n;
                config.validate().map_err(|e| anyhow::anyhow!("--seeds: {e}"))?;
            }
            runs::reproduce(&config, &out, &shard.parse()?, quiet)
        }
        Command::Report { run_dir } => runs::report(&run_dir),
        Command::Pretrain { run } => {
            runs::single_phase(&run.config.load()?, Phase::Pretrain, run.seed, &run.out, None)
        }
        Command::Finetune { run, model } => runs::single_phase(
            &run.config.load()?,
            Phase::Finetune,
            run.seed,
            &run.out,
            Some(&model),
        ),
        Command::Baseline { run } => {
            runs::single_phase(&run.config.load()?, Phase::Baseline, run.seed, &run.out, None)
        }
        Command::Eval { config, model, tasks, profiles, episodes, greedy, seed, weights } => {
            let config = runs::config_for(&model, config.as_deref())?;
            let weights = weights.as_deref().map(runs::parse_weights).transpose()?;
            let options = runs::EvalOptions { tasks, profiles, episodes, greedy, seed, weights };
            runs::eval(&config, &model, &options)
        }
        Command::Teach { model, config, learner, speed, log, out, seed, resume } => {
            teach::teach(teach::TeachArgs {
                model,
                config,
                learner: learner.map(Into::into),
                speed,
                log,
                out,
                seed,
                resume,
            })
        }
        Command::Serve {
            model,
            study,
            config,
            learner,
            out,
            address,
            port,
            allow_remote,
            participants,
            seed,
        } => serve::serve(serve::ServeArgs {
            model,
            study,
            config,
            learner: learner.map(Into::into),
            out,
            address,
            port,
            allow_remote,
            participants,
            seed,
        }),
        Command::Replay { log, model, learner, out } => {
            teach::replay(&log, model.as_deref(), learner.map(Into::into), out.as_deref())
        }
        Command::Exp { what: ExpCommand::Teachers { config, out, shard, quiet } } => {
            runs::teachers(&load_or_default(config.as_deref())?, &out, &shard.parse()?, quiet)
        }
        Command::Exp {
            what: ExpCommand::Personalise { config, pretrained, out, shard, quiet },
        } => {
            let mut config = Config::load(&config)?;
            if pretrained.is_some() {
                // Into the run's config.toml: where its robots came from.
                config.personalise.pretrained = pretrained;
            }
            runs::personalise(&config, &out, &shard.parse()?, quiet)
        }
        Command::Exp { what: ExpCommand::List } => {
            for (name, about) in mirl::experiment::REGISTRY {
                println!("{name:<10} {about}");
            }
            Ok(())
        }
        Command::Demo { config, seed, task, every_step, no_colour } => {
            demo(&config.load()?, seed, &task, every_step, no_colour)
        }
        Command::Bench { what: BenchCommand::Env { config, copies, seconds, repeats } } => {
            check_bench_args(seconds, repeats)?;
            let report =
                mirl::bench::env_throughput(&config.load()?.world, copies, seconds, repeats)?;
            println!("{}", serde_json::to_string(&report)?);
            Ok(())
        }
        Command::Bench { what: BenchCommand::Signal { config, signals } } => {
            anyhow::ensure!(signals > 0, "--signals must be at least 1");
            let report = mirl::bench::signal_compute(&config.load()?, signals)?;
            println!("{}", serde_json::to_string(&report)?);
            Ok(())
        }
        Command::Bench {
            what: BenchCommand::Serve { model, participants, max_participants, seconds, idle },
        } => serve::bench::bench_serve(serve::bench::BenchServeArgs {
            model,
            participants,
            max_participants,
            seconds,
            idle,
        }),
        Command::Bench {
            what: BenchCommand::Train { config, view, first_layer, seconds, repeats },
        } => {
            use mirl::nn::FirstLayer;
            use mirl_env::ObservationKind;
            check_bench_args(seconds, repeats)?;
            let config = config.load()?;
            let views = match view.as_str() {
                "grid" => vec![ObservationKind::Grid],
                "egocentric" => vec![ObservationKind::Egocentric],
                "both" => vec![ObservationKind::Grid, ObservationKind::Egocentric],
                other => anyhow::bail!("--view {other:?}: use grid, egocentric or both"),
            };
            let layers = match first_layer.as_str() {
                "dense" => vec![FirstLayer::Dense],
                "sparse" => vec![FirstLayer::Sparse],
                "both" => vec![FirstLayer::Dense, FirstLayer::Sparse],
                other => anyhow::bail!("--first-layer {other:?}: use dense, sparse or both"),
            };
            let report = mirl::bench::train_matrix(
                &config.world,
                &config.a2c,
                &views,
                &layers,
                seconds,
                repeats,
            )
            .map_err(anyhow::Error::msg)?;
            eprint!("{}", report.table());
            println!("{}", serde_json::to_string(&report)?);
            Ok(())
        }
        Command::Config { what: ConfigCommand::Check { path } } => {
            Config::load(&path)?;
            println!("{}: ok", path.display());
            Ok(())
        }
        Command::Config { what: ConfigCommand::Show { config } } => {
            print!("{}", config.load()?.to_toml());
            Ok(())
        }
    }
}

fn check_bench_args(seconds: f64, repeats: usize) -> Result<()> {
    anyhow::ensure!(
        seconds > 0.0 && seconds.is_finite(),
        "--seconds must be a positive number of seconds"
    );
    anyhow::ensure!(repeats >= 1, "--repeats must be at least 1");
    Ok(())
}

fn pick_task(config: &Config, name: &str) -> Result<Task> {
    if name == "personalisation" {
        return Ok(config.tasks.personalisation(&config.world)?);
    }
    let types = &config.world.fruit_types;
    let index = types.iter().position(|t| t == name).with_context(|| {
        format!("no task {name:?}: use `personalisation` or a fruit type ({})", types.join(", "))
    })?;
    Ok(TaskSet::pretraining(&config.world)?.tasks()[index].clone())
}

fn demo(config: &Config, seed: u64, task: &str, every_step: bool, no_colour: bool) -> Result<()> {
    let task = pick_task(config, task)?;
    let palette = if no_colour { Palette::Plain } else { Palette::Ansi };
    let mut world = FruitWorld::new(&config.world, &task)?;
    let mut obs = vec![0.0; world.observation_len()];
    world.reset(Some(seed), &mut obs)?;
    let mut rng = Pcg64Mcg::seed_from_u64(mirl::streams::Stream::DemoActions.seed(seed));
    println!(
        "Task {:?}: pick rewards {:?}. A random robot, seed {seed}:\n",
        task.name, task.weights
    );
    println!("{}\n", render(&world, palette));
    loop {
        let action = Action::from_index(rng.random_range(0..Action::COUNT))?;
        let step = world.step(action.index(), &mut obs)?;
        let n = world.episode().length;
        if let Some(kind) = step.picked {
            println!(
                "step {n:>3}: picked a {} (reward {:+.2})",
                config.world.fruit_types[kind], step.reward
            );
        }
        if every_step {
            println!("step {n:>3}: {action:?}\n{}\n", render(&world, palette));
        }
        if step.done() {
            let why = if step.terminated { "terminated" } else { "truncated" };
            let episode = world.episode();
            println!("\n{}\n", render(&world, palette));
            println!(
                "Episode {why} after {} steps: return {:.2}, picks {}",
                episode.length,
                episode.episode_return,
                config
                    .world
                    .fruit_types
                    .iter()
                    .zip(episode.picks)
                    .map(|(t, n)| format!("{t} {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            return Ok(());
        }
    }
}
