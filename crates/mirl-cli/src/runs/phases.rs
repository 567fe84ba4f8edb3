//! The phases alone: `mirl pretrain` (every recipe), `finetune` and
//! `baseline`, with a pre-training's held-out watch.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Result, bail};
use mirl::Config;
use mirl::config::PretrainTasks;
use mirl::experiment::phase::{self, Phase};
use mirl::robot::checkpoint;
use mirl::robot::eval::PolicyMode;

use super::*;
use crate::progress::Bars;
use crate::written::Written;

/// `mirl pretrain`, `finetune` and `baseline`.
#[derive(clap::Args)]
pub struct PhaseArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// The run's seed.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Folder for the metrics CSV and the checkpoint.
    #[arg(long, default_value = "runs/single")]
    pub out: PathBuf,
    /// No progress bar.
    #[arg(long)]
    pub quiet: bool,
}

impl PhaseArgs {
    pub fn run(&self, phase: Phase, model: Option<&Path>) -> Result<()> {
        single_phase(&self.config.load()?, phase, self.seed, &self.out, model, self.quiet)
    }
}

/// How `mirl pretrain` makes its robot.
#[derive(Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Recipe {
    /// The paper's multi-task A2C over the config's `pretrain_tasks`.
    A2c,
    /// DAgger from the planner into a set robot (the config's `[distill]`).
    Distill,
    /// PPO from reward alone into the same set network (`[set_ppo]`; its
    /// sizes are `[distill]`'s).
    Ppo,
}

/// `mirl pretrain`.
#[derive(clap::Args)]
pub struct PretrainArgs {
    #[command(flatten)]
    pub phase: PhaseArgs,
    /// `a2c`: the paper's multi-task A2C; `distill`: a set robot taught by the
    /// planner; `ppo`: the same set robot by PPO from reward alone.
    #[arg(long, value_enum, default_value = "a2c")]
    pub recipe: Recipe,
    /// With `--recipe ppo`: start from this set robot (RL after
    /// distillation) instead of an untrained network; `[set_ppo]`'s
    /// `value_warmup` steps train its value alone first.
    #[arg(long)]
    pub init: Option<PathBuf>,
}

impl PretrainArgs {
    pub fn run(&self) -> Result<()> {
        if self.init.is_some() && self.recipe != Recipe::Ppo {
            anyhow::bail!(
                "--init starts PPO from a set robot: use it with --recipe ppo (distillation \
                 and A2C start from an untrained network)"
            );
        }
        match self.recipe {
            Recipe::A2c => self.phase.run(Phase::Pretrain, None),
            Recipe::Distill => crate::set_robot::pretrain(
                &self.phase.config.load()?,
                self.phase.seed,
                &self.phase.out,
                self.phase.quiet,
            ),
            Recipe::Ppo => crate::set_robot::pretrain_ppo(
                &self.phase.config.load()?,
                self.phase.seed,
                &self.phase.out,
                self.init.as_deref(),
                self.phase.quiet,
            ),
        }
    }
}

pub fn single_phase(
    config: &Config,
    phase: Phase,
    seed: u64,
    out: &Path,
    model: Option<&Path>,
    quiet: bool,
) -> Result<()> {
    let net = match (phase, model) {
        (Phase::Finetune, Some(path)) => {
            let (net, meta) =
                checkpoint::load(path, &config.network_shape(), config.a2c.optimizer)?;
            println!(
                "fine-tuning {} ({} after {} steps, seed {})",
                path.display(),
                meta.phase,
                meta.env_steps,
                meta.seed
            );
            net
        }
        (Phase::Finetune, None) => bail!("fine-tuning needs --model <pre-trained checkpoint>"),
        _ => phase::fresh_network(config, seed, phase)?,
    };
    let start = Instant::now();
    let written = Written::start();
    let bars = Bars::new(phase::budget(config, phase), quiet);
    let mut watch = HeldOutWatch::new(config, phase, seed, &bars);
    let trained = phase::train_phase_watched(config, net, seed, phase, &bars, &mut |steps, net| {
        watch.see(steps, net);
    });
    bars.finish();
    if let Some(problem) = watch.problem {
        println!("warning: the held-out evaluation during training stopped: {problem}");
    }
    let (net, log) = trained?;
    phase::write_phase(out, config, &net, &log, seed, phase)?;
    let secs = start.elapsed().as_secs_f64();
    println!(
        "{}: {} env steps in {secs:.1} s ({:.0} steps/s), {} episodes, final smoothed return {}",
        phase.name(),
        log.env_steps,
        log.env_steps as f64 / secs.max(1e-9),
        log.curve.len(),
        log.rows
            .last()
            .and_then(|r| r.smoothed_return)
            .map_or_else(|| "—".into(), |v| format!("{v:.3}"))
    );
    if let Some(why) = &log.diverged {
        println!("warning: training stopped early: {why}");
    }
    println!("wrote:");
    written.print(out);
    println!("evaluate it with: mirl eval --model {}/{}.safetensors", out.display(), phase.name());
    Ok(())
}

/// A robot pre-trained for any preference, measured as it learns: every
/// tenth of the budget, told each of 20 held-out profiles (10 episodes
/// each, on the evaluation's own streams: training is not changed), its %
/// of the oracle, printed above the bar.
pub(super) struct HeldOutWatch<'a> {
    pub(super) config: Option<Config>,
    pub(super) profiles: Vec<Vec<f32>>,
    pub(super) seed: u64,
    pub(super) every: u64,
    pub(super) next: u64,
    pub(super) bars: &'a Bars,
    pub(super) problem: Option<String>,
}

impl<'a> HeldOutWatch<'a> {
    const PROFILES: usize = 20;

    pub(super) fn new(config: &Config, phase: Phase, seed: u64, bars: &'a Bars) -> Self {
        let range = match (phase, config.experiment.pretrain_tasks) {
            (Phase::Pretrain, PretrainTasks::AnyPreference(range)) => Some(range),
            _ => None,
        };
        let k = config.world.fruit_type_count();
        let profiles = range.map_or_else(Vec::new, |r| {
            mirl::people::profiles::held_out(r, k, Self::PROFILES, seed)
        });
        let mut config = range.map(|_| config.clone());
        if let Some(c) = &mut config {
            c.experiment.eval_episodes = 10 * Self::PROFILES;
        }
        let every = (config.as_ref().map_or(0, |c| c.experiment.pretrain_steps) / 10).max(1);
        Self { config, profiles, seed, every, next: every, bars, problem: None }
    }

    pub(super) fn see(&mut self, steps: u64, net: &mirl::nn::FusedMlp) {
        let Some(config) = &self.config else { return };
        if steps < self.next || self.problem.is_some() {
            return;
        }
        while self.next <= steps {
            self.next += self.every;
        }
        let mut net = net.clone();
        let mode = PolicyMode::Stochastic;
        match phase::evaluate_told(config, &mut net, self.seed, &self.profiles, mode) {
            Ok(report) => {
                let share = report.oracle.as_ref().and_then(|o| o.fraction);
                let said = share.map_or_else(
                    || "the oracle's mean is not positive".to_string(),
                    |f| format!("{:.1} % of the oracle", 100.0 * f),
                );
                self.bars.println(&format!(
                    "  at {steps} steps: {said}, told {} held-out profiles (10 episodes each)",
                    self.profiles.len()
                ));
            }
            Err(e) => self.problem = Some(e.to_string()),
        }
    }
}
