//! `mirl`: the command line. Dispatch only: each command's flags and code
//! live in its own module (`runs`, `set_robot`, `teach`, `serve`, `study`, `demo`, `bench`).

mod bench;
mod demo;
mod progress;
mod runs;
mod serve;
mod set_robot;
mod study;
mod teach;
mod written;

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Result;
use clap::{Parser, Subcommand};
use mirl::experiment::phase::Phase;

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

#[derive(Subcommand)]
enum Command {
    /// Reproduce the paper's Figure 2: pre-train, fine-tune, baseline, all seeds, plots, summary.
    Reproduce(runs::ReproduceArgs),
    /// Write a run folder's results, CSVs, summary and figures from its seeds (after
    /// `mirl reproduce --shard`): the same bytes one process would have written.
    Report {
        /// The run folder the shards shared.
        run_dir: PathBuf,
    },
    /// Pre-train a robot alone: the paper's multi-task A2C (writes
    /// <out>/pretrain.{csv,safetensors}), or `--recipe distill`: a set robot for any
    /// preference, any world size and number of types, taught by the planner, or
    /// `--recipe ppo`: the same set robot by PPO from reward alone.
    Pretrain(runs::PretrainArgs),
    /// Fine-tune a pre-trained checkpoint from the simulated teacher.
    Finetune {
        #[command(flatten)]
        run: runs::PhaseArgs,
        /// The pre-trained checkpoint.
        #[arg(long)]
        model: PathBuf,
    },
    /// The baseline alone: A2C from scratch on the personalisation task.
    Baseline(runs::PhaseArgs),
    /// Evaluate a checkpoint: returns, picks, collected distribution.
    Eval(runs::EvalArgs),
    /// Teach the robot yourself: watch it in the terminal and approve (↑ or y) or disapprove
    /// (↓ or n) what it does; it learns as it goes. Quitting saves the personalised checkpoint.
    Teach(teach::Args),
    /// Teach in the browser: serve many participants at once, each with an unguessable link,
    /// their own session, log and personalised robot under --out.
    Serve(serve::Args),
    /// A study with people, after `mirl serve`: its analysis.
    Study {
        #[command(subcommand)]
        what: study::StudyCommand,
    },
    /// Re-run the learning of a feedback log: rebuilds the session's checkpoint bit for bit,
    /// or feeds the same feedback to another learner.
    Replay(teach::ReplayArgs),
    /// List the experiments.
    Exp {
        #[command(subcommand)]
        what: runs::ExpCommand,
    },
    /// Watch a robot that acts at random for one episode of the world.
    Demo(demo::Args),
    /// Measure throughput; prints one JSON line.
    Bench {
        #[command(subcommand)]
        what: bench::BenchCommand,
    },
    /// Check a config file, or print it with every default filled in.
    Config {
        #[command(subcommand)]
        what: runs::ConfigCommand,
    },
}

#[cfg(unix)]
fn quiet_on_closed_pipe() {
    // SAFETY: restores the default disposition of one signal before any
    // thread starts; no handler runs Rust code.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

#[cfg(not(unix))]
fn quiet_on_closed_pipe() {}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // A reader that stops early (`mirl exp list | head`) ends the command as
    // it ends other Unix tools, by SIGPIPE, where println! would panic. The
    // server is the exception: it outlives a closed pipe (tests/serve).
    if !matches!(cli.command, Command::Serve(..)) {
        quiet_on_closed_pipe();
    }
    match run(cli) {
        Ok(()) => ExitCode::SUCCESS,
        Err(err) => {
            eprintln!("error: {err:#}");
            ExitCode::FAILURE
        }
    }
}

fn run(cli: Cli) -> Result<()> {
    match cli.command {
        Command::Reproduce(args) => args.run(),
        Command::Report { run_dir } => runs::report(&run_dir),
        Command::Pretrain(args) => args.run(),
        Command::Finetune { run, model } => run.run(Phase::Finetune, Some(&model)),
        Command::Baseline(args) => args.run(Phase::Baseline, None),
        Command::Eval(args) => args.run(),
        Command::Teach(args) => teach::teach(args),
        Command::Serve(args) => serve::serve(args),
        Command::Study { what } => what.run(),
        Command::Replay(args) => teach::replay(&args),
        Command::Exp { what } => what.run(),
        Command::Demo(args) => args.run(),
        Command::Bench { what } => what.run(),
        Command::Config { what } => what.run(),
    }
}
