//! `mirl`: the command line. Thin by design: it parses flags, loads the
//! config, calls the libraries and prints what they return.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{Context, Result};
use clap::{Args, Parser, Subcommand};
use mirl::Config;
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
    /// The run's TOML config.
    #[arg(long, short, default_value = "configs/paper.toml")]
    config: PathBuf,
}

impl ConfigArg {
    fn load(&self) -> Result<Config> {
        Ok(Config::load(&self.config)?)
    }
}

#[derive(Subcommand)]
enum Command {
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

#[derive(Subcommand)]
enum BenchCommand {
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
        Command::Demo {
            config,
            seed,
            task,
            every_step,
            no_colour,
        } => demo(&config.load()?, seed, &task, every_step, no_colour),
        Command::Bench {
            what:
                BenchCommand::Env {
                    config,
                    copies,
                    seconds,
                    repeats,
                },
        } => {
            anyhow::ensure!(
                seconds > 0.0 && seconds.is_finite(),
                "--seconds must be a positive number of seconds"
            );
            anyhow::ensure!(repeats >= 1, "--repeats must be at least 1");
            let report =
                mirl::bench::env_throughput(&config.load()?.world, copies, seconds, repeats)?;
            println!("{}", serde_json::to_string(&report)?);
            Ok(())
        }
        Command::Config {
            what: ConfigCommand::Check { path },
        } => {
            Config::load(&path)?;
            println!("{}: ok", path.display());
            Ok(())
        }
        Command::Config {
            what: ConfigCommand::Show { config },
        } => {
            print!("{}", config.load()?.to_toml());
            Ok(())
        }
    }
}

fn pick_task(config: &Config, name: &str) -> Result<Task> {
    if name == "personalisation" {
        return Ok(config.tasks.personalisation(&config.world)?);
    }
    let types = &config.world.fruit_types;
    let index = types.iter().position(|t| t == name).with_context(|| {
        format!(
            "no task {name:?}: use `personalisation` or a fruit type ({})",
            types.join(", ")
        )
    })?;
    Ok(TaskSet::pretraining(&config.world)?.tasks()[index].clone())
}

fn demo(config: &Config, seed: u64, task: &str, every_step: bool, no_colour: bool) -> Result<()> {
    let task = pick_task(config, task)?;
    let palette = if no_colour {
        Palette::Plain
    } else {
        Palette::Ansi
    };
    let mut world = FruitWorld::new(&config.world, &task)?;
    let mut obs = vec![0.0; world.observation_len()];
    world.reset(Some(seed), &mut obs)?;
    let mut rng = Pcg64Mcg::seed_from_u64(seed ^ 0xDE70);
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
            let why = if step.terminated {
                "terminated"
            } else {
                "truncated"
            };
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
