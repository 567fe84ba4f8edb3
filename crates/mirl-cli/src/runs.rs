//! The long-running commands: `reproduce`, `report`, the single phases,
//! `eval`, the studies (`exp`) and `config`, each with its flags.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use mirl::Config;
use mirl::config::PretrainTasks;
use mirl::experiment::paper;
use mirl::experiment::personalise::Personalise;
use mirl::experiment::phase::{self, Phase};
use mirl::experiment::runner::{self, Experiment, Running};
use mirl::experiment::shard::Shard;
use mirl::experiment::teachers::Teachers;
use mirl::experiment::timestamp;
use mirl::robot::checkpoint;
use mirl::robot::eval::PolicyMode;
use mirl_env::WeightRange;

use crate::progress::Bars;

/// A fresh run folder `out/<name>-<timestamp>` (with a suffix if taken).
pub(crate) fn run_folder(out: &Path, name: &str) -> PathBuf {
    let base = format!("{name}-{}", timestamp(std::time::SystemTime::now()));
    let mut dir = out.join(&base);
    let mut n = 1;
    while dir.exists() {
        n += 1;
        dir = out.join(format!("{base}-{n}"));
    }
    dir
}

/// `I/N` of `--shard`.
pub fn parse_shard(text: &str) -> Result<(usize, usize)> {
    let parsed = text.split_once('/').and_then(|(i, n)| {
        Some((i.trim().parse::<usize>().ok()?, n.trim().parse::<usize>().ok()?))
    });
    parsed.with_context(|| {
        format!("--shard {text:?}: write I/N, the shard's index from 0 and the number of shards (e.g. 0/3)")
    })
}

/// Where a run goes (`--run-dir`, else a new folder under `--out`) and
/// which shard of it this process runs (`--shard`).
pub struct Placement {
    /// The run folder itself.
    pub run_dir: Option<PathBuf>,
    /// `(I, N)`.
    pub shard: Option<(usize, usize)>,
}

impl Placement {
    fn dir(&self, out: &Path, name: &str) -> PathBuf {
        self.run_dir.clone().unwrap_or_else(|| run_folder(out, name))
    }
}

/// `--config`: a run's config.
#[derive(clap::Args)]
pub struct ConfigArg {
    /// The run's TOML config (default: the built-in `paper` config, which
    /// `configs/paper.toml` spells out and `mirl config show` prints).
    #[arg(long, short)]
    pub config: Option<PathBuf>,
}

impl ConfigArg {
    /// The config given, or the built-in default (the spec's `paper`
    /// configuration) so the binary works from any folder.
    pub fn load(&self) -> Result<Config> {
        load_or_default(self.config.as_deref())
    }
}

fn load_or_default(path: Option<&Path>) -> Result<Config> {
    Ok(match path {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    })
}

/// Where a run goes, and which share of its seeds this process runs.
#[derive(clap::Args)]
pub struct ShardArgs {
    /// The run folder itself (instead of a new one under --out); needed with --shard.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Run only shard I of N (0-based: 0/3, 1/3, 2/3): every N-th seed, into
    /// --run-dir, which the shards share; `mirl report` merges them.
    #[arg(long, value_name = "I/N", requires = "run_dir")]
    pub shard: Option<String>,
}

impl ShardArgs {
    fn parse(&self) -> Result<Placement> {
        let shard = self.shard.as_deref().map(parse_shard).transpose()?;
        Ok(Placement { run_dir: self.run_dir.clone(), shard })
    }
}

/// What every long run shares: where it goes, its shard, and its bars.
#[derive(clap::Args)]
pub struct RunArgs {
    /// Folder under which the run folder is made.
    #[arg(long, default_value = "runs")]
    pub out: PathBuf,
    #[command(flatten)]
    pub shard: ShardArgs,
    /// No progress bars.
    #[arg(long)]
    pub quiet: bool,
}

/// `mirl reproduce`.
#[derive(clap::Args)]
pub struct ReproduceArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Run this many seeds instead of the config's.
    #[arg(long)]
    pub seeds: Option<usize>,
    #[command(flatten)]
    pub run: RunArgs,
}

impl ReproduceArgs {
    pub fn run(&self) -> Result<()> {
        let mut config = self.config.load()?;
        if let Some(n) = self.seeds {
            config.experiment.seeds = n;
            config.validate().map_err(|e| anyhow::anyhow!("--seeds: {e}"))?;
        }
        reproduce(&config, &self.run.out, &self.run.shard.parse()?, self.run.quiet)
    }
}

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

/// `mirl eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// The config (default: the one the checkpoint was trained with).
    #[arg(long, short)]
    pub config: Option<PathBuf>,
    /// The checkpoint.
    #[arg(long)]
    pub model: PathBuf,
    /// `personalisation` (d = 0), `pretraining` (each task, descriptor shown) or
    /// `held-out` (random preference profiles the robot is told: for a robot
    /// pre-trained with `pretrain_tasks = { any-preference = ... }`).
    #[arg(long, default_value = "personalisation")]
    pub tasks: String,
    /// Held-out profiles to draw (with `--tasks held-out`).
    #[arg(long, default_value_t = 50)]
    pub profiles: usize,
    /// Episodes (default: the config's eval_episodes). A network robot's
    /// episodes are played on the config's `a2c.copies` env copies at once,
    /// so Python's `Robot.evaluate` (one copy) gives the same numbers only
    /// when `a2c.copies = 1`.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// The most probable action instead of sampling.
    #[arg(long)]
    pub greedy: bool,
    /// Seed of the evaluation episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Score the robot by these weights, one per fruit type (`0,1,0`: a
    /// person who likes only the second type), instead of what it was
    /// taught (a personalised `infer` checkpoint's inferred preference)
    /// or the config's personalisation task.
    #[arg(long, value_name = "W1,W2,...", allow_hyphen_values = true)]
    pub weights: Option<String>,
    /// A set robot acts with a rollout: each step its TOP best-scored
    /// fruits are candidates, each valued by picking it first and going on
    /// greedily (WIDTH 0, the default) or by a beam search of WIDTH on the
    /// episode's path costs (past the exact planner's reach, `3,1`: 100.1 %
    /// of the beam search's plan against 98.1 % alone).
    #[arg(long, value_name = "TOP[,WIDTH]")]
    pub rollout: Option<String>,
}

impl EvalArgs {
    pub fn run(&self) -> Result<()> {
        let weights = self.weights.as_deref().map(parse_weights).transpose()?;
        if checkpoint::is_set_robot(&self.model)? {
            anyhow::ensure!(
                self.tasks == "personalisation" || self.tasks == "held-out",
                "--tasks {}: a set robot is measured on held-out profiles (or --weights)",
                self.tasks
            );
            let options = crate::set_robot::SetEval {
                config: self.config.as_deref(),
                profiles: self.profiles,
                episodes: self.episodes,
                seed: self.seed,
                weights,
                rollout: self.rollout.as_deref().map(parse_rollout).transpose()?,
            };
            return crate::set_robot::eval(&self.model, &options);
        }
        anyhow::ensure!(
            self.rollout.is_none(),
            "--rollout: {} is a network robot, which chooses moves, not fruits; a rollout needs \
             a set robot (mirl pretrain --recipe distill)",
            self.model.display()
        );
        let config = config_for(&self.model, self.config.as_deref())?;
        let options = EvalOptions {
            tasks: self.tasks.clone(),
            profiles: self.profiles,
            episodes: self.episodes,
            greedy: self.greedy,
            seed: self.seed,
            weights,
        };
        eval(&config, &self.model, &options)
    }
}

/// `mirl exp ...`.
#[derive(clap::Subcommand)]
pub enum ExpCommand {
    /// Print the experiments mirl can run, then the learners and the person models
    /// a study's config can name.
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
        #[command(flatten)]
        run: RunArgs,
    },
    /// The cost of personalisation: learners x starts x simulated people.
    Teachers {
        /// The study's config, its [teachers] section (default: the built-in
        /// config, which `configs/teachers.toml` spells out).
        #[arg(long, short)]
        config: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
}

impl ExpCommand {
    pub fn run(&self) -> Result<()> {
        match self {
            ExpCommand::List => {
                for (name, about) in mirl::experiment::REGISTRY {
                    println!("{name:<10} {about}");
                }
                println!("\nLearners (a study's `learners`, `mirl teach --learner`):");
                for learner in mirl::Learner::known() {
                    let about = mirl::session::rules::entry(learner).map_or("", |e| e.about);
                    println!("  {:<8} {about}", learner.name());
                }
                println!("\nPerson models (`model` in a study's person table; docs/people.md):");
                let models = mirl::people::person::PersonModel::known();
                let width = models.iter().map(|m| m.name.len()).max().unwrap_or(8);
                for model in &models {
                    println!("  {:<width$} {}", model.name, model.about);
                }
                println!("\nPresets (a study's `presets`, by name):");
                let presets = mirl::people::person::Preset::ALL
                    .iter()
                    .chain(&mirl::people::person::Preset::NOT_THE_MODEL);
                for preset in presets {
                    println!("  {:<width$} model {}", preset.name(), preset.model().0);
                }
                Ok(())
            }
            ExpCommand::Teachers { config, run } => teachers(
                &load_or_default(config.as_deref())?,
                &run.out,
                &run.shard.parse()?,
                run.quiet,
            ),
            ExpCommand::Personalise { config, pretrained, run } => {
                let mut config = Config::load(config)?;
                if pretrained.is_some() {
                    // Into the run's config.toml: where its robots came from.
                    config.personalise.pretrained.clone_from(pretrained);
                }
                personalise_study(&config, &run.out, &run.shard.parse()?, run.quiet)
            }
        }
    }
}

/// `mirl config ...`.
#[derive(clap::Subcommand)]
pub enum ConfigCommand {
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

impl ConfigCommand {
    pub fn run(&self) -> Result<()> {
        match self {
            ConfigCommand::Check { path } => {
                Config::load(path)?;
                println!("{}: ok", path.display());
            }
            ConfigCommand::Show { config } => print!("{}", config.load()?.to_toml()),
        }
        Ok(())
    }
}

/// Runs one shard of a study (`job` runs its seeds into `dir`, returning
/// them) and says what comes next.
fn run_shard(
    what: &str,
    dir: &Path,
    (index, count): (usize, usize),
    steps_per_seed: u64,
    quiet: bool,
    job: impl FnOnce(Shard, &Bars) -> Result<Vec<u64>, mirl::experiment::ExperimentError>,
    seeds_of: impl FnOnce(Shard) -> Result<Vec<u64>, mirl::experiment::ExperimentError>,
) -> Result<()> {
    let shard = Shard { index, count };
    let seeds = seeds_of(shard)?;
    println!("{what}, shard {index}/{count}: seeds {seeds:?} into {}", dir.display());
    let start = Instant::now();
    let bars = Bars::new(seeds.len() as u64 * steps_per_seed, quiet);
    let done = job(shard, &bars);
    bars.finish();
    done.with_context(|| format!("shard {index}/{count} in {} stopped", dir.display()))?;
    println!(
        "\nShard {index}/{count} done in {:.1} s. When every shard has finished: mirl report {}",
        start.elapsed().as_secs_f64(),
        dir.display()
    );
    Ok(())
}

/// Runs one shard of study `S` (`mirl exp <name> --shard`).
fn run_experiment_shard<S: Experiment>(
    config: &Config,
    dir: &Path,
    shard: (usize, usize),
    steps_per_seed: u64,
    quiet: bool,
) -> Result<()> {
    let code = code_version();
    run_shard(
        &format!("mirl exp {}", S::NAME),
        dir,
        shard,
        steps_per_seed,
        quiet,
        |shard, bars| {
            let running = Running { code: &code, progress: bars };
            runner::run_shard::<S>(config, dir, shard, &running)
        },
        |shard| runner::shard_seeds::<S>(config, shard),
    )
}

pub fn reproduce(config: &Config, out: &Path, placement: &Placement, quiet: bool) -> Result<()> {
    let exp = &config.experiment;
    let dir = placement.dir(out, &exp.name);
    if let Some(shard) = placement.shard {
        return run_shard(
            "mirl reproduce",
            &dir,
            shard,
            exp.pretrain_steps + 2 * exp.personalise_steps,
            quiet,
            |shard, bars| paper::run_shard(config, &dir, shard, bars),
            |shard| paper::shard_seeds(config, shard),
        );
    }
    let start = Instant::now();
    let total = exp.seeds as u64 * (exp.pretrain_steps + 2 * exp.personalise_steps);
    println!(
        "mirl reproduce: {} seeds x (pre-train {} + fine-tune {} + baseline {} env steps) into {}",
        exp.seeds,
        exp.pretrain_steps,
        exp.personalise_steps,
        exp.personalise_steps,
        dir.display()
    );
    let bars = Bars::new(total, quiet);
    let results = paper::run(config, &dir, &bars);
    bars.finish();
    let results = results.with_context(|| format!("the run in {} stopped", dir.display()))?;
    println!("\nDone in {:.1} s. Results in {}:", start.elapsed().as_secs_f64(), dir.display());
    print_results(&dir, &results);
    Ok(())
}

/// `mirl report RUN_DIR`: the results of a run folder's seeds, merged
/// (the paper experiment's, or a study's).
pub fn report(run_dir: &Path) -> Result<()> {
    use mirl::experiment::{ExperimentKind, experiment_of};
    match experiment_of(run_dir) {
        ExperimentKind::Paper => {
            let (_, results) = paper::report(run_dir)?;
            println!("Results of {} seeds in {}:", results.per_seed.len(), run_dir.display());
            print_results(run_dir, &results);
        }
        ExperimentKind::Teachers => {
            let (_, results) = runner::report::<Teachers>(run_dir)?;
            println!("The teachers study, {} runs, in {}:", results.runs.len(), run_dir.display());
            for file in ["teachers.md", "teachers.json", "fig_signals.png"] {
                println!("  {}", run_dir.join(file).display());
            }
        }
        ExperimentKind::Personalise => {
            let (_, results) = runner::report::<Personalise>(run_dir)?;
            println!(
                "The personalise study, {} runs, in {}:",
                results.runs.len(),
                run_dir.display()
            );
            print_personalise(run_dir, &results);
        }
    }
    Ok(())
}

fn print_results(dir: &Path, results: &paper::Results) {
    let a = &results.aggregate;
    for file in
        ["summary.md", "results.json", "fig2a_learning_curves.png", "fig2b_distribution.png"]
    {
        println!("  {}", dir.join(file).display());
    }
    println!();
    for t in &a.mean_curve_thresholds {
        let show =
            |r: Option<f64>| r.map_or_else(|| "not reached".to_string(), |v| format!("{v:.2}x"));
        println!(
            "  steps to {:>3.0} % of the baseline's final return: baseline/fine-tune {} ({} with pre-training counted)",
            100.0 * t.level,
            show(t.ratio),
            show(t.ratio_with_pretraining)
        );
    }
    if let Some(d) = paper::of_robot(&a.distributions, paper::Robot::Finetuned) {
        let shares: Vec<String> = d.iter().map(|v| format!("{:.1}", 100.0 * v)).collect();
        println!(
            "  fine-tuned distribution {} % (paper 51.4 / 27.3 / 21.3, intended 60 / 30 / 10)",
            shares.join(" / ")
        );
    }
    if let Some(Some(f)) = paper::of_robot(&a.oracle_fraction, paper::Robot::Finetuned) {
        println!(
            "  fine-tuned return: {:.1} % of the oracle's (the best return of each episode)",
            100.0 * f.mean
        );
    }
    if !a.failed_seeds.is_empty() {
        println!("  failed seeds (named in summary.md): {:?}", a.failed_seeds);
    }
}

pub fn teachers(config: &Config, out: &Path, placement: &Placement, quiet: bool) -> Result<()> {
    let t = &config.teachers;
    let dir = placement.dir(out, Teachers::NAME);
    if let Some(shard) = placement.shard {
        return run_experiment_shard::<Teachers>(config, &dir, shard, t.pretrain_steps, quiet);
    }
    let runs = t.learners.len() * t.starts.len() * t.presets.len() * t.seeds;
    println!(
        "mirl exp teachers: pre-training {} seeds x {} steps, then {runs} personalisation runs of {} steps into {}",
        t.seeds,
        t.pretrain_steps,
        t.personalise_steps,
        dir.display()
    );
    let start = Instant::now();
    let bars = Bars::new(t.seeds as u64 * t.pretrain_steps, quiet);
    let code = code_version();
    let results = runner::run::<Teachers>(config, &dir, &Running { code: &code, progress: &bars });
    bars.finish();
    let results = results.with_context(|| format!("the study in {} stopped", dir.display()))?;
    println!("\nDone in {:.1} s: {} runs.", start.elapsed().as_secs_f64(), results.runs.len());
    for file in ["teachers.md", "teachers.json", "fig_signals.png"] {
        println!("  {}", dir.join(file).display());
    }
    Ok(())
}

/// What names this build in a study's records: the version, the commit it
/// was built from, and the SHA-256 of the binary itself (the exact build).
pub fn code_version() -> String {
    let binary = std::env::current_exe()
        .and_then(std::fs::read)
        .map_or_else(|_| "unknown".into(), |bytes| mirl::session::log::sha256_hex(&bytes));
    format!(
        "mirl {} ({}), binary sha256 {}",
        env!("CARGO_PKG_VERSION"),
        env!("MIRL_GIT_DESCRIBE"),
        binary.get(..16).unwrap_or(&binary)
    )
}

pub fn personalise_study(
    config: &Config,
    out: &Path,
    placement: &Placement,
    quiet: bool,
) -> Result<()> {
    let p = &config.personalise;
    let dir = placement.dir(out, Personalise::NAME);
    let pretrained = p.pretrained.as_deref();
    // A2C's env steps are what a progress bar counts; a distilled robot's
    // rounds are not steps (each seed says when it is done).
    let distils = p.recipe == mirl::config::Recipe::Distill;
    let steps = if pretrained.is_some() || distils { 0 } else { config.experiment.pretrain_steps };
    if let Some(shard) = placement.shard {
        return run_experiment_shard::<Personalise>(config, &dir, shard, steps, quiet);
    }
    let code = code_version();
    match pretrained {
        Some(from) => println!(
            "mirl exp personalise: {} seeds' robots from {}, into {}",
            p.seeds,
            from.display(),
            dir.display()
        ),
        None if distils => println!(
            "mirl exp personalise: distilling {} seeds' set robots from the planner ({} rounds \
             of {} labelled states), into {}",
            p.seeds,
            config.distill.rounds,
            config.distill.states_per_round,
            dir.display()
        ),
        None => println!(
            "mirl exp personalise: pre-training {} seeds x {} steps for any preference, into {}",
            p.seeds,
            config.experiment.pretrain_steps,
            dir.display()
        ),
    }
    let start = Instant::now();
    let bars = Bars::new(p.seeds as u64 * steps, quiet);
    let results =
        runner::run::<Personalise>(config, &dir, &Running { code: &code, progress: &bars });
    bars.finish();
    let results = results.with_context(|| format!("the study in {} stopped", dir.display()))?;
    println!("\nDone in {:.1} s: {} runs.", start.elapsed().as_secs_f64(), results.runs.len());
    print_personalise(&dir, &results);
    Ok(())
}

/// Each row's headline, in words that say what was measured, and the files.
fn print_personalise(dir: &Path, results: &mirl::experiment::personalise::PersonaliseResults) {
    let signals = |v: Option<f64>| v.map_or_else(|| "not reached".into(), |v| format!("{v:.1}"));
    for row in &results.rows {
        let share = |n: u64| {
            row.at(n).and_then(|p| p.share_at_90.value).map_or_else(
                || "—".to_string(),
                |v| format!("{:.0} % of runs at >= 90 % after {n} signals", 100.0 * v),
            )
        };
        let stays = match row.sustained_90.value {
            Some(n) => format!(
                "half the runs stay at >= 90 % of the oracle from signal {n:.1} (CI {}-{})",
                signals(row.sustained_90.low),
                signals(row.sustained_90.high)
            ),
            None => "fewer than half the runs stay at >= 90 % of the oracle".into(),
        };
        println!(
            "  {}, {} ({} runs): {stays}; {}; {}",
            row.method.label(),
            row.person,
            row.runs,
            share(40),
            share(160)
        );
    }
    for file in [
        "personalise.md",
        "personalise.json",
        "personalise.csv",
        "personalise-runs.csv",
        "fig_personalise.png",
    ] {
        println!("  {}", dir.join(file).display());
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
    println!("wrote {}/{}.csv and {}.safetensors", out.display(), phase.name(), phase.name());
    println!("evaluate it with: mirl eval --model {}/{}.safetensors", out.display(), phase.name());
    Ok(())
}

/// A robot pre-trained for any preference, measured as it learns: every
/// tenth of the budget, told each of 20 held-out profiles (10 episodes
/// each, on the evaluation's own streams: training is not changed), its %
/// of the oracle, printed above the bar.
struct HeldOutWatch<'a> {
    config: Option<Config>,
    profiles: Vec<Vec<f32>>,
    seed: u64,
    every: u64,
    next: u64,
    bars: &'a Bars,
    problem: Option<String>,
}

impl<'a> HeldOutWatch<'a> {
    const PROFILES: usize = 20;

    fn new(config: &Config, phase: Phase, seed: u64, bars: &'a Bars) -> Self {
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

    fn see(&mut self, steps: u64, net: &mirl::nn::FusedMlp) {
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

/// The config at `config` if one is given, else the one `model` was
/// trained with (stored in the checkpoint).
pub fn config_for(model: &Path, config: Option<&Path>) -> Result<Config> {
    if let Some(path) = config {
        return Ok(Config::load(path)?);
    }
    let stored = mirl::robot::Robot::stored_config_toml(model)?;
    Config::from_toml(&stored, model)
        .with_context(|| format!("the config stored in {} does not load", model.display()))
}

/// The learner a session of the robot at `model` runs unless told: `infer`
/// for a set robot (nothing else teaches one), else the config's default.
pub fn default_learner(model: &Path, config: &Config) -> Result<mirl::Learner> {
    if checkpoint::is_set_robot(model)? {
        return Ok(mirl::Learner::INFER);
    }
    Ok(config.default_learner())
}

/// `--weights W1,W2,...`: one finite weight per fruit type.
pub fn parse_weights(text: &str) -> Result<Vec<f32>> {
    text.split(',')
        .map(|part| {
            let w: f32 = part.trim().parse().with_context(|| {
                format!("--weights {text:?}: {part:?} is not a number; write e.g. 0.6,0.3,-0.5")
            })?;
            anyhow::ensure!(w.is_finite(), "--weights {text:?}: {part:?} is not finite");
            Ok(w)
        })
        .collect()
}

/// `--rollout TOP[,WIDTH]`.
fn parse_rollout(text: &str) -> Result<mirl::robot::set_robot::Rollout> {
    let bad = || {
        anyhow::anyhow!(
            "--rollout {text:?}: write the candidates a step and, if you like, a beam's width \
             (e.g. 3 or 3,1), each a whole number, at least 1 candidate"
        )
    };
    let mut parts = text.split(',').map(|p| p.trim().parse::<usize>().map_err(|_| bad()));
    let top = parts.next().ok_or_else(bad)??;
    let width = parts.next().transpose()?.unwrap_or(0);
    anyhow::ensure!(top > 0 && parts.next().is_none(), bad());
    Ok(mirl::robot::set_robot::Rollout { top, width })
}

/// What `mirl eval` evaluates, as its flags say.
pub struct EvalOptions {
    /// `personalisation`, `pretraining` or `held-out`.
    pub tasks: String,
    /// Held-out profiles to draw.
    pub profiles: usize,
    /// Episodes instead of the config's.
    pub episodes: Option<usize>,
    /// The most probable action.
    pub greedy: bool,
    /// Seed of the episodes.
    pub seed: u64,
    /// `--weights`: a person's own weights to score by.
    pub weights: Option<Vec<f32>>,
}

pub fn eval(config: &Config, model: &Path, options: &EvalOptions) -> Result<()> {
    let EvalOptions { tasks, profiles, episodes, greedy, seed, weights } = options;
    let (profiles, greedy, seed) = (*profiles, *greedy, *seed);
    let personalisation = match tasks.as_str() {
        "personalisation" => true,
        "pretraining" | "held-out" => false,
        other => bail!("--tasks {other:?}: use `personalisation`, `pretraining` or `held-out`"),
    };
    let held_out = tasks == "held-out";
    anyhow::ensure!(!held_out || profiles > 0, "--profiles must be at least 1");
    let k = config.world.fruit_type_count();
    if let Some(w) = weights {
        anyhow::ensure!(
            personalisation,
            "--weights scores the personalisation task; leave out --tasks {tasks}"
        );
        anyhow::ensure!(
            w.len() == k,
            "--weights has {} weights; this world has {k} fruit types ({})",
            w.len(),
            config.world.fruit_types.join(", ")
        );
    }
    let (mut net, meta) = checkpoint::load(model, &config.network_shape(), config.a2c.optimizer)?;
    let mut config = config.clone();
    if let Some(n) = episodes {
        anyhow::ensure!(*n > 0, "--episodes must be at least 1");
        config.experiment.eval_episodes = *n;
    }
    let mode = if greedy { PolicyMode::Greedy } else { PolicyMode::Stochastic };
    let range = match config.experiment.pretrain_tasks {
        PretrainTasks::AnyPreference(range) => range,
        PretrainTasks::OneHot => WeightRange::default(),
    };
    let told = meta.preference.as_deref().filter(|_| personalisation);
    let task = config.tasks.personalisation(&config.world)?;
    // What its returns are counted by, and that said in words.
    let (scored_by, scored_as): (Vec<f32>, String) = match (weights, told) {
        (Some(w), _) => (w.clone(), "your --weights".into()),
        (None, Some(t)) => {
            (t.to_vec(), "the preference it was taught (inferred in its session)".into())
        }
        (None, None) => {
            (task.weights.clone(), "the config's personalisation task (tasks.preferences)".into())
        }
    };
    let report = if held_out {
        let drawn = mirl::people::profiles::held_out(range, k, profiles, seed);
        phase::evaluate_told(&config, &mut net, seed, &drawn, mode)?
    } else if !personalisation {
        phase::evaluate_on(&config, &mut net, seed, false, mode)?
    } else {
        let told = told.map_or_else(|| task.descriptor.clone(), <[f32]>::to_vec);
        phase::evaluate_personalised(&config, &mut net, seed, &told, &scored_by, mode)?
    };
    println!(
        "{} ({} phase, {} steps): {} episodes, {:?} policy",
        model.display(),
        meta.phase,
        meta.env_steps,
        report.episodes,
        mode
    );
    let show = |w: &[f32]| w.iter().map(|w| format!("{w:+.2}")).collect::<Vec<_>>().join(", ");
    if let Some(told) = told {
        println!("  told the preference the session inferred: ({})", show(told));
    }
    if personalisation {
        println!("  scored by {scored_as}: ({})", show(&scored_by));
        if weights.is_none() && told.is_some() {
            println!("  (to score it by what a person wants, pass --weights W1,W2,...)");
        }
    }
    println!(
        "  mean return {:.3}, {:.2} fruits an episode",
        report.mean_return, report.picks_per_episode
    );
    match &report.oracle {
        Some(o) => println!(
            "  oracle (the best return of each of these episodes) {:.3}: the robot reaches {}",
            o.mean_return,
            o.fraction.map_or_else(
                || "— (the oracle's mean is not positive)".into(),
                |f| { format!("{:.1} % of it", 100.0 * f) }
            )
        ),
        None => println!(
            "  oracle: not computed (an episode has more than {} fruits worth picking)",
            mirl_env::oracle::MAX_ORACLE_FRUITS
        ),
    }
    let names = &config.world.fruit_types;
    let shares: Vec<String> = names
        .iter()
        .zip(&report.distribution)
        .map(|(n, d)| format!("{n} {:.1} %", 100.0 * d))
        .collect();
    println!("  collected: {}", shares.join(", "));
    if held_out {
        print_held_out(&report, range);
    } else if !personalisation {
        for t in &report.per_task {
            println!(
                "  {}: {:.2} picks an episode, target share {}",
                t.task,
                t.picks_per_episode,
                t.target_share.map_or_else(|| "—".into(), |s| format!("{:.1} %", 100.0 * s))
            );
        }
    }
    Ok(())
}

/// The robot told each held-out profile: its return as % of the oracle's,
/// per profile (those whose optimum is positive) and pooled.
fn print_held_out(report: &mirl::robot::eval::EvalReport, range: WeightRange) {
    let mut fractions: Vec<f64> =
        report.per_task.iter().filter_map(|t| t.oracle_fraction()).collect();
    fractions.sort_by(f64::total_cmp);
    let skipped = report.per_task.len() - fractions.len();
    println!(
        "  told {} held-out profiles (weights uniform in [{}, {}]); % of oracle per profile, over \
         the {} whose optimum is positive and that ran an episode:",
        report.per_task.len(),
        range.low,
        range.high,
        fractions.len()
    );
    if fractions.is_empty() {
        return;
    }
    let at = |q: f64| fractions[((fractions.len() - 1) as f64 * q).round() as usize] * 100.0;
    let mean = fractions.iter().sum::<f64>() / fractions.len() as f64 * 100.0;
    println!(
        "    mean {mean:.1} %, min {:.1} %, 10th percentile {:.1} %, median {:.1} %, max {:.1} %",
        at(0.0),
        at(0.1),
        at(0.5),
        at(1.0)
    );
    if let Some(f) = report.oracle.as_ref().and_then(|o| o.fraction) {
        println!("    pooled (all episodes' return over all their optima): {:.1} %", 100.0 * f);
    }
    if skipped > 0 {
        println!(
            "    ({skipped} profiles had nothing worth picking or no episode, and are left out)"
        );
    }
}
