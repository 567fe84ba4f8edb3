//! Shards: a run's seeds split over processes (a cluster's job array, GNU
//! parallel) that share one run folder. Each seed leaves a record in its
//! folder, written whole; the report reads every record and writes what
//! one process would have written, byte for byte. JSON keeps the numbers
//! exactly (serde_json's `float_roundtrip`).

use std::path::{Path, PathBuf};

use serde::Serialize;
use serde::de::DeserializeOwned;

use super::{ExperimentError, write_file};
use crate::config::Config;

/// Shard `index` of `count` (0-based): every `count`-th seed from the `index`-th.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    /// Which shard, from 0.
    pub index: usize,
    /// How many.
    pub count: usize,
}

impl Shard {
    /// The whole run in one process.
    pub const ALL: Shard = Shard { index: 0, count: 1 };

    /// Whether this shard is the whole run.
    pub fn is_all(self) -> bool {
        self.count == 1
    }

    /// This shard's share of `seeds`, checked.
    pub fn seeds(self, seeds: &[u64]) -> Result<Vec<u64>, ExperimentError> {
        let bad = |problem: String| ExperimentError::BadShard {
            index: self.index,
            count: self.count,
            problem,
        };
        if self.count == 0 {
            return Err(bad("N must be at least 1".into()));
        }
        if self.index >= self.count {
            return Err(bad("I counts from 0 and must be below N (e.g. 0/3, 1/3, 2/3)".into()));
        }
        if self.count > seeds.len() {
            return Err(bad(format!(
                "there are only {} seeds to share; use N <= {}",
                seeds.len(),
                seeds.len()
            )));
        }
        Ok(seeds.iter().copied().skip(self.index).step_by(self.count).collect())
    }
}

/// The record `name` of seed `seed` in `run_dir`.
pub fn record_path(run_dir: &Path, seed: u64, name: &str) -> PathBuf {
    run_dir.join(format!("seed-{seed}")).join(name)
}

/// Writes a seed's record whole (a temporary file renamed into place: a
/// shard killed mid-write leaves no half record).
pub fn write_record<T: Serialize>(
    run_dir: &Path,
    seed: u64,
    name: &str,
    record: &T,
) -> Result<(), ExperimentError> {
    let path = record_path(run_dir, seed, name);
    let partial = path.with_extension("json.tmp");
    write_file(&partial, serde_json::to_vec(record)?)?;
    std::fs::rename(&partial, &path).map_err(|reason| ExperimentError::Write { path, reason })
}

/// Writes the run's config, or checks that the one there is the same
/// (every shard of a run must run the same config).
pub fn share_config(run_dir: &Path, config: &Config, shard: Shard) -> Result<(), ExperimentError> {
    let path = run_dir.join("config.toml");
    let text = config.to_toml();
    match std::fs::read_to_string(&path) {
        Ok(existing) if existing != text && shard.is_all() => Err(ExperimentError::Provenance {
            path,
            problem: "holds another config than this run's: a run folder holds one config's \
                      runs; run into a new folder (leave out --run-dir)"
                .into(),
        }),
        Ok(existing) if existing != text => Err(ExperimentError::BadShard {
            index: shard.index,
            count: shard.count,
            problem: format!(
                "{} holds another config than this shard's: every shard of a run must use \
                 the same config (and --seeds)",
                path.display()
            ),
        }),
        Ok(_) => Ok(()),
        Err(_) => {
            // Shards may start at once: each writes the same bytes to a file
            // of its own and renames it into place.
            let partial = run_dir.join(format!("config.toml.{}.tmp", shard.index));
            write_file(&partial, &text)?;
            std::fs::rename(&partial, &path)
                .map_err(|reason| ExperimentError::Write { path, reason })
        }
    }
}

fn read(path: &Path) -> Result<String, ExperimentError> {
    std::fs::read_to_string(path)
        .map_err(|e| ExperimentError::Read { path: path.to_path_buf(), reason: e.to_string() })
}

/// The config a run folder was run with.
pub fn run_config(run_dir: &Path) -> Result<Config, ExperimentError> {
    let path = run_dir.join("config.toml");
    Config::from_toml(&read(&path)?, &path)
        .map_err(|e| ExperimentError::Read { path: path.clone(), reason: e.to_string() })
}

/// Every seed's record `name`, in the order of `seeds`; the seeds without
/// one are named together.
pub fn read_records<T: DeserializeOwned>(
    run_dir: &Path,
    seeds: &[u64],
    name: &str,
) -> Result<Vec<T>, ExperimentError> {
    let missing: Vec<u64> =
        seeds.iter().copied().filter(|&s| !record_path(run_dir, s, name).is_file()).collect();
    if !missing.is_empty() {
        return Err(ExperimentError::MissingSeeds { dir: run_dir.to_path_buf(), seeds: missing });
    }
    seeds
        .iter()
        .map(|&seed| {
            let path = record_path(run_dir, seed, name);
            serde_json::from_str(&read(&path)?).map_err(|e| ExperimentError::Read {
                path: path.clone(),
                reason: format!("not a seed record: {e}"),
            })
        })
        .collect()
}

/// A study's runs in its own order, from each seed's runs (in that order
/// too): `job_seeds` is the seed of each of the study's jobs, in order;
/// `per_seed[i]` holds the runs of `seeds[i]`. A record with fewer runs than
/// its jobs is named (`name` is the records' file name).
pub fn in_study_order<T>(
    run_dir: &Path,
    name: &str,
    seeds: &[u64],
    per_seed: Vec<Vec<T>>,
    job_seeds: impl IntoIterator<Item = u64>,
) -> Result<Vec<T>, ExperimentError> {
    let mut queues: Vec<std::collections::VecDeque<T>> =
        per_seed.into_iter().map(Into::into).collect();
    job_seeds
        .into_iter()
        .map(|seed| {
            let queue = seeds.iter().position(|&x| x == seed).and_then(|s| queues.get_mut(s));
            queue.and_then(|q| q.pop_front()).ok_or_else(|| ExperimentError::Read {
                path: record_path(run_dir, seed, name),
                reason: "holds fewer runs than the config asks for".into(),
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_share_the_seeds_evenly_and_check_their_numbers() {
        let seeds = [4, 5, 6, 7, 8];
        let share = |index, count| Shard { index, count }.seeds(&seeds);
        assert_eq!(share(0, 2).unwrap(), vec![4, 6, 8]);
        assert_eq!(share(1, 2).unwrap(), vec![5, 7]);
        assert_eq!(share(0, 1).unwrap(), seeds.to_vec());
        assert_eq!(share(4, 5).unwrap(), vec![8]);
        assert!(share(2, 2).is_err() && share(0, 0).is_err() && share(0, 6).is_err());
    }

    #[test]
    fn runs_come_back_in_the_study_order() {
        // Jobs by method, then seed: seeds 7 and 9, two methods.
        let per_seed = vec![vec!["a7", "b7"], vec!["a9", "b9"]];
        let order = [7, 9, 7, 9];
        let runs = in_study_order(Path::new("run"), "r.json", &[7, 9], per_seed, order).unwrap();
        assert_eq!(runs, ["a7", "a9", "b7", "b9"]);
        let short = vec![vec!["a7"], vec!["a9", "b9"]];
        let err = in_study_order(Path::new("run"), "r.json", &[7, 9], short, order).unwrap_err();
        assert!(
            err.to_string().contains("seed-7/r.json") && err.to_string().contains("fewer runs")
        );
    }
}
