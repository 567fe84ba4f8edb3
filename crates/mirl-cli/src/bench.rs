//! `mirl bench ...`: throughput of the env, the session learners, A2C
//! training and `mirl serve`; each prints JSON lines.

use anyhow::Result;
use clap::ValueEnum;
use mirl::nn::FirstLayer;
use mirl_env::ObservationKind;

use crate::runs::ConfigArg;

/// `mirl bench ...`.
#[derive(clap::Subcommand)]
pub enum BenchCommand {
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
    /// until a p95 passes 100 ms; then a kill -9 and an idle level.
    Serve(crate::serve::bench::Args),
    /// The heuristic planners (greedy by weight per step, beam search over orders of
    /// picks) against the exact oracle where it can plan (the config's world), else
    /// against each other: % of the reference and microseconds to plan an episode.
    Planners {
        #[command(flatten)]
        config: ConfigArg,
        /// Episodes planned (a layout and a held-out profile each).
        #[arg(long, default_value_t = 200)]
        episodes: usize,
        /// Partial orders the beam search keeps at each depth.
        #[arg(long, default_value_t = 64)]
        width: usize,
        /// Seed of the layouts and profiles.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// A set robot (`mirl pretrain --recipe distill`) to act in the same episodes.
        #[arg(long)]
        robot: Option<std::path::PathBuf>,
        /// Also act by a rollout over this many candidate fruits a step (a
        /// comma-separated list): the robot's top-scored ones (with
        /// --robot); and, once for each base width, over every fruit
        /// without a robot.
        #[arg(long, value_delimiter = ',', value_name = "M,...")]
        rollout: Vec<usize>,
        /// The rollouts' base policies: 0 greedy, else the beam search of
        /// this width (a comma-separated list; every pair with --rollout).
        #[arg(long, value_delimiter = ',', value_name = "W,...", default_value = "0")]
        rollout_width: Vec<usize>,
    },
    /// A set robot's distillation (the config's `[distill]`, no evaluation): labelled
    /// states a second, states through the network a second in training, and the
    /// training's GFLOP/s against this core's measured peak.
    Distill {
        #[command(flatten)]
        config: ConfigArg,
        /// Rounds (default: the config's).
        #[arg(long)]
        rounds: Option<usize>,
        /// Labelled states a round (default: the config's).
        #[arg(long)]
        states: Option<usize>,
        /// The distillation's seed.
        #[arg(long, default_value_t = 0)]
        seed: u64,
    },
    /// Env steps per second of A2C training (one thread), and the time of one update.
    Train {
        #[command(flatten)]
        config: ConfigArg,
        /// The views to measure.
        #[arg(long, value_enum, default_value_t = Views::Both)]
        view: Views,
        /// The first layers to measure.
        #[arg(long, value_enum, default_value_t = Layers::Both)]
        first_layer: Layers,
        /// Seconds timed per repeat (each trains from the same start, seed 0).
        #[arg(long, default_value_t = 2.0)]
        seconds: f64,
        /// Timed repeats (the median is reported, with min and max).
        #[arg(long, default_value_t = 3)]
        repeats: usize,
    },
}

/// `--view` of `mirl bench train`.
#[derive(Clone, Copy, ValueEnum)]
pub enum Views {
    Grid,
    Egocentric,
    Both,
}

/// `--first-layer` of `mirl bench train`.
#[derive(Clone, Copy, ValueEnum)]
pub enum Layers {
    Dense,
    Sparse,
    Both,
}

impl Views {
    fn kinds(self) -> Vec<ObservationKind> {
        match self {
            Views::Grid => vec![ObservationKind::Grid],
            Views::Egocentric => vec![ObservationKind::Egocentric],
            Views::Both => vec![ObservationKind::Grid, ObservationKind::Egocentric],
        }
    }
}

impl Layers {
    fn kinds(self) -> Vec<FirstLayer> {
        match self {
            Layers::Dense => vec![FirstLayer::Dense],
            Layers::Sparse => vec![FirstLayer::Sparse],
            Layers::Both => vec![FirstLayer::Dense, FirstLayer::Sparse],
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

impl BenchCommand {
    pub fn run(self) -> Result<()> {
        match self {
            BenchCommand::Env { config, copies, seconds, repeats } => {
                check_bench_args(seconds, repeats)?;
                let report =
                    mirl::bench::env_throughput(&config.load()?.world, copies, seconds, repeats)?;
                println!("{}", serde_json::to_string(&report)?);
            }
            BenchCommand::Signal { config, signals } => {
                anyhow::ensure!(signals > 0, "--signals must be at least 1");
                let report = mirl::bench::signal_compute(&config.load()?, signals)?;
                println!("{}", serde_json::to_string(&report)?);
            }
            BenchCommand::Serve(args) => crate::serve::bench::bench_serve(args)?,
            BenchCommand::Planners {
                config,
                episodes,
                width,
                seed,
                robot,
                rollout,
                rollout_width,
            } => {
                anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
                anyhow::ensure!(width > 0, "--width must be at least 1");
                anyhow::ensure!(
                    rollout.iter().all(|&m| m > 0),
                    "--rollout {rollout:?}: each rollout needs at least 1 candidate"
                );
                let config = config.load()?;
                let robot =
                    robot.as_deref().map(mirl::robot::set_robot::SetRobot::load).transpose()?;
                let report = mirl::bench::planners::planners(
                    &config.world,
                    episodes,
                    width,
                    seed,
                    robot.as_ref(),
                    &rollout
                        .iter()
                        .flat_map(|&m| rollout_width.iter().map(move |&w| (m, w)))
                        .collect::<Vec<_>>(),
                )?;
                eprint!("{}", report.table());
                println!("{}", serde_json::to_string(&report)?);
            }
            BenchCommand::Distill { config, rounds, states, seed } => {
                let mut config = config.load()?;
                let d = &mut config.distill;
                d.rounds = rounds.unwrap_or(d.rounds);
                d.states_per_round = states.unwrap_or(d.states_per_round);
                d.eval_profiles = 0;
                d.validate().map_err(|e| anyhow::anyhow!("--rounds/--states: {e}"))?;
                let (_, reports) = mirl::learn::distill::distill(
                    &config.world,
                    &config.distill,
                    seed,
                    String::new(),
                    |_| {},
                )?;
                let speed = mirl::learn::distill::DistillSpeed::of(&reports);
                let peak = mirl::bench::cost::measure_peak(1.0);
                let share = 100.0 * speed.train_gflops / peak.fma_gflops.max(1e-9);
                let report = serde_json::json!({
                    "speed": speed,
                    "peak": peak,
                    "train_percent_of_fma_peak": share,
                });
                println!("{report}");
            }
            BenchCommand::Train { config, view, first_layer, seconds, repeats } => {
                check_bench_args(seconds, repeats)?;
                let config = config.load()?;
                let report = mirl::bench::train_matrix(
                    &config.world,
                    &config.a2c,
                    &view.kinds(),
                    &first_layer.kinds(),
                    seconds,
                    repeats,
                )
                .map_err(anyhow::Error::msg)?;
                eprint!("{}", report.table());
                println!("{}", serde_json::to_string(&report)?);
            }
        }
        Ok(())
    }
}
