//! The seam every multi-seed experiment of `mirl exp` fits: its seeds,
//! what each seed leaves (its record), how it runs some seeds, and how it
//! makes its files from the records. Running it whole, running a shard of
//! its seeds and reporting a run folder are written once, here; an
//! experiment is the four things that are its own. (A study with people,
//! as `mirl serve` runs it, is the `study` module.)

use std::path::Path;

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::shard::{self, Shard};
use super::{ExperimentError, Progress};
use crate::config::Config;

/// What an experiment's seeds run with besides the config: the code that runs
/// them (for the records' provenance) and where progress goes.
pub struct Running<'a> {
    /// The build (`mirl-cli`'s `code_version()`).
    pub code: &'a str,
    pub progress: &'a dyn Progress,
}

/// An experiment of `mirl exp`.
pub trait Experiment {
    /// Its name in `mirl exp`, and its run folders' (`<name>-<time>`).
    const NAME: &'static str;
    /// The name of the record each seed's folder holds.
    const RECORD: &'static str;
    /// What a seed leaves for the report.
    type Record: Serialize + DeserializeOwned;
    /// What its files say.
    type Results;

    /// Its seeds, in order.
    fn seeds(config: &Config) -> Vec<u64>;

    /// Runs `seeds` into `dir`, leaving each seed's record; the records,
    /// in the order of `seeds`.
    fn run_seeds(
        config: &Config,
        dir: &Path,
        seeds: &[u64],
        running: &Running,
    ) -> Result<Vec<Self::Record>, ExperimentError>;

    /// Its results, files and figures from every seed's record (in seed
    /// order): what one process writes.
    fn finish(
        config: &Config,
        dir: &Path,
        records: Vec<Self::Record>,
    ) -> Result<Self::Results, ExperimentError>;
}

/// Runs experiment `S` whole into `dir`.
pub fn run<S: Experiment>(
    config: &Config,
    dir: &Path,
    running: &Running,
) -> Result<S::Results, ExperimentError> {
    shard::share_config(dir, config, Shard::ALL)?;
    let records = S::run_seeds(config, dir, &S::seeds(config), running)?;
    S::finish(config, dir, records)
}

/// The seeds of shard `shard` of experiment `S`.
pub fn shard_seeds<S: Experiment>(
    config: &Config,
    shard: Shard,
) -> Result<Vec<u64>, ExperimentError> {
    shard.seeds(&S::seeds(config))
}

/// Runs shard `shard` of experiment `S`'s seeds into `dir`, which the shards
/// share; [`report`] writes the experiment's files once all have finished.
pub fn run_shard<S: Experiment>(
    config: &Config,
    dir: &Path,
    shard: Shard,
    running: &Running,
) -> Result<Vec<u64>, ExperimentError> {
    let seeds = shard_seeds::<S>(config, shard)?;
    shard::share_config(dir, config, shard)?;
    S::run_seeds(config, dir, &seeds, running)?;
    Ok(seeds)
}

/// Merges the seeds' records of a run folder of experiment `S` into the files
/// one process writes, byte for byte.
pub fn report<S: Experiment>(dir: &Path) -> Result<(Config, S::Results), ExperimentError> {
    let config = shard::run_config(dir)?;
    let records = shard::read_records(dir, &S::seeds(&config), S::RECORD)?;
    let results = S::finish(&config, dir, records)?;
    Ok((config, results))
}
