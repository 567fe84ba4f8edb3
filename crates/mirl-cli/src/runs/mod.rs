//! The long-running commands, one file each with its flags: `reproduce`,
//! the single phases (`phases`), `eval`, the experiments (`exp`); here
//! what they share (configs, run folders, shards), `report` and `config`.

mod eval;
mod exp;
mod phases;
mod reproduce;

pub use eval::EvalArgs;
pub use exp::ExpCommand;
use exp::print_personalise;
pub use phases::{PhaseArgs, PretrainArgs};
pub use reproduce::ReproduceArgs;
use reproduce::print_results;

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use mirl::Config;
use mirl::experiment::paper;
use mirl::experiment::personalise::Personalise;
use mirl::experiment::runner::{self, Experiment, Running};
use mirl::experiment::shard::Shard;
use mirl::experiment::teachers::Teachers;
use mirl::experiment::timestamp;
use mirl::robot::checkpoint;

use crate::progress::Bars;
use crate::written::Written;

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
    let written = Written::start();
    let bars = Bars::new(seeds.len() as u64 * steps_per_seed, quiet);
    let done = job(shard, &bars);
    bars.finish();
    done.with_context(|| format!("shard {index}/{count} in {} stopped", dir.display()))?;
    println!("\nShard {index}/{count} done in {:.1} s:", start.elapsed().as_secs_f64());
    // Its own seeds' folders, and the config every shard shares.
    let folders: Vec<String> = seeds.iter().map(|s| format!("seed-{s}")).collect();
    written.print_where(dir, |file| {
        let mut parts = file.components();
        let first = parts.next().and_then(|c| c.as_os_str().to_str()).unwrap_or("");
        parts.next().is_none() || folders.iter().any(|f| f == first)
    });
    println!("When every shard has finished: mirl report {}", dir.display());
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

/// `mirl report RUN_DIR`: the results of a run folder's seeds, merged
/// (the paper experiment's, or a study's).
pub fn report(run_dir: &Path) -> Result<()> {
    use mirl::experiment::{ExperimentKind, experiment_of};
    let written = Written::start();
    match experiment_of(run_dir) {
        ExperimentKind::Paper => {
            let (_, results) = paper::report(run_dir)?;
            println!("Results of {} seeds in {}:", results.per_seed.len(), run_dir.display());
            written.print(run_dir);
            print_results(&results);
        }
        ExperimentKind::Teachers => {
            let (_, results) = runner::report::<Teachers>(run_dir)?;
            println!("The teachers study, {} runs, in {}:", results.runs.len(), run_dir.display());
            written.print(run_dir);
        }
        ExperimentKind::Personalise => {
            let (_, results) = runner::report::<Personalise>(run_dir)?;
            println!(
                "The personalise study, {} runs, in {}:",
                results.runs.len(),
                run_dir.display()
            );
            print_personalise(&results);
            written.print(run_dir);
        }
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
