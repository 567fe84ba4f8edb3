//! Experiments: one module per study, each `run(config, out_dir)`, listed in
//! [`REGISTRY`]. What they write (CSV, JSON) is the contract; the figures
//! and the summary only read it.

pub mod paper;
pub mod phase;
pub mod teachers;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::checkpoint::CheckpointError;

/// The experiments `mirl exp list` prints.
pub const REGISTRY: &[(&str, &str)] = &[
    (
        "paper",
        "the paper's Figure 2: multi-task pre-training, fine-tuning from the simulated teacher, \
         A2C from scratch; learning curves and collected-fruit distributions across seeds",
    ),
    (
        "teachers",
        "the cost of personalisation: a2c and Deep TAMER, pre-trained and from scratch, \
         taught by simulated people with human faults; signals and steps to threshold",
    ),
];

/// The `[experiment]` section: budgets, seeds and what the results measure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExperimentConfig {
    /// The run folder is `runs/<name>-<timestamp>`.
    pub name: String,
    /// Seeds to run. The spec asks for at least 5 and defaults to 10; 6 is
    /// what fits `mirl reproduce` in 10 minutes on a 2-core machine with the
    /// budgets below (`--seeds 10` runs the spec's number).
    pub seeds: usize,
    /// The first seed; seeds are `first_seed..first_seed + seeds`.
    pub first_seed: u64,
    /// Multi-task pre-training budget, env steps (all copies).
    pub pretrain_steps: u64,
    /// Fine-tuning budget, env steps; the baseline gets the same.
    pub personalise_steps: u64,
    /// Evaluation episodes per robot and policy mode (the paper: 1000).
    pub eval_episodes: usize,
    /// Episodes in the learning-curve smoothing window (the spec: 100).
    pub smoothing_window: usize,
    /// Fractions of the baseline's final performance at which
    /// steps-to-threshold is reported (the spec: 0.5, 0.75, 0.9).
    pub threshold_levels: Vec<f64>,
    /// The level of the headline ratio (the spec: 0.9).
    pub headline_level: f64,
    /// The baseline's final performance is its mean return over this last
    /// fraction of its run (the spec: 0.1).
    pub final_fraction: f64,
    /// A metrics row every this many env steps.
    pub log_every: u64,
    /// A robot picking fewer fruits per episode than this (stochastic
    /// evaluation) "never picks": a failed seed.
    pub min_picks_per_episode: f64,
    /// Seeds run in parallel; 0 means one per core.
    pub workers: usize,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self {
            name: "paper".into(),
            seeds: 6,
            first_seed: 0,
            pretrain_steps: 30_000_000,
            personalise_steps: 6_000_000,
            eval_episodes: 1000,
            smoothing_window: 100,
            threshold_levels: vec![0.5, 0.75, 0.9],
            headline_level: 0.9,
            final_fraction: 0.1,
            log_every: 20_000,
            min_picks_per_episode: 0.1,
            workers: 0,
        }
    }
}

impl ExperimentConfig {
    /// Checks every field; `Err` names the field and the fix.
    pub fn validate(&self) -> Result<(), String> {
        if self.seeds == 0 {
            return Err("experiment.seeds must be at least 1 (the spec asks for 5 or more)".into());
        }
        if self.pretrain_steps == 0 || self.personalise_steps == 0 {
            return Err("experiment.pretrain_steps and personalise_steps must be positive".into());
        }
        if self.eval_episodes == 0 || self.smoothing_window == 0 || self.log_every == 0 {
            return Err(
                "experiment.eval_episodes, smoothing_window and log_every must be positive".into(),
            );
        }
        if !(self.final_fraction > 0.0 && self.final_fraction <= 1.0) {
            return Err(format!(
                "experiment.final_fraction must be in (0, 1] (got {})",
                self.final_fraction
            ));
        }
        for &level in self.threshold_levels.iter().chain([&self.headline_level]) {
            if !(level > 0.0 && level.is_finite()) {
                return Err(format!("experiment threshold levels must be positive (got {level})"));
            }
        }
        if !self.threshold_levels.contains(&self.headline_level) {
            return Err(format!(
                "experiment.headline_level {} must be one of experiment.threshold_levels {:?}",
                self.headline_level, self.threshold_levels
            ));
        }
        if self.name.is_empty() || self.name.contains(['/', '\\']) {
            return Err("experiment.name must be a plain folder name".into());
        }
        Ok(())
    }

    /// The seeds of the run.
    pub fn seed_list(&self) -> Vec<u64> {
        (0..self.seeds as u64).map(|i| self.first_seed + i).collect()
    }
}

/// Why an experiment could not run to the end.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ExperimentError {
    #[error("cannot write {path}: {reason}")]
    Write { path: PathBuf, reason: std::io::Error },
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Env(#[from] mirl_env::EnvError),
    #[error("{0}")]
    Config(String),
    #[error("cannot draw {path}: {reason}")]
    Figure { path: PathBuf, reason: String },
}

/// Writes a whole file (creating its folder), naming it in the error.
pub fn write_file(path: &Path, contents: impl AsRef<[u8]>) -> Result<(), ExperimentError> {
    let write = || -> std::io::Result<()> {
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir)?;
        }
        std::fs::write(path, contents)
    };
    write().map_err(|reason| ExperimentError::Write { path: path.to_path_buf(), reason })
}

/// Runs `job` on every item, on `workers` threads (0: one per core), each
/// item on one thread, results in the items' order. The first error stops
/// handing out items and is returned.
pub fn parallel_map<I: Sync, T: Send>(
    items: &[I],
    workers: usize,
    job: impl Fn(&I) -> Result<T, ExperimentError> + Sync,
) -> Result<Vec<T>, ExperimentError> {
    use std::sync::Mutex;
    use std::sync::atomic::{AtomicUsize, Ordering};
    let cores = std::thread::available_parallelism().map(usize::from).unwrap_or(1);
    let workers = if workers == 0 { cores } else { workers }.clamp(1, items.len().max(1));
    let next = AtomicUsize::new(0);
    let slots: Mutex<Vec<Option<Result<T, ExperimentError>>>> =
        Mutex::new((0..items.len()).map(|_| None).collect());
    std::thread::scope(|scope| {
        for _ in 0..workers {
            scope.spawn(|| {
                loop {
                    let i = next.fetch_add(1, Ordering::SeqCst);
                    if i >= items.len() {
                        break;
                    }
                    let outcome = job(&items[i]);
                    let failed = outcome.is_err();
                    if let Ok(mut slots) = slots.lock() {
                        slots[i] = Some(outcome);
                    }
                    if failed {
                        next.store(items.len(), Ordering::SeqCst);
                    }
                }
            });
        }
    });
    let slots = slots.into_inner().unwrap_or_else(|poisoned| poisoned.into_inner());
    slots.into_iter().flatten().collect()
}

/// Hears how a long run is going (the binary draws progress bars).
pub trait Progress: Sync {
    /// A phase of a seed started, with its budget in env steps.
    fn phase_started(&self, seed: u64, phase: phase::Phase, budget: u64);
    /// A phase advanced to `steps`.
    fn advanced(&self, seed: u64, phase: phase::Phase, steps: u64);
    /// A seed is done (all phases and evaluations).
    fn seed_finished(&self, seed: u64);
}

/// Progress that goes nowhere (tests, scripts).
pub struct Silent;

impl Progress for Silent {
    fn phase_started(&self, _: u64, _: phase::Phase, _: u64) {}
    fn advanced(&self, _: u64, _: phase::Phase, _: u64) {}
    fn seed_finished(&self, _: u64) {}
}

/// `YYYYMMDD-HHMMSS` in UTC, for run folder names.
pub fn timestamp(now: std::time::SystemTime) -> String {
    let secs = now.duration_since(std::time::UNIX_EPOCH).map(|d| d.as_secs()).unwrap_or(0);
    let (days, rem) = (secs / 86_400, secs % 86_400);
    // Civil-from-days (Howard Hinnant's algorithm).
    let z = days as i64 + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let day = doy - (153 * mp + 2) / 5 + 1;
    let month = if mp < 10 { mp + 3 } else { mp - 9 };
    let year = yoe + era * 400 + i64::from(month <= 2);
    format!("{year:04}{month:02}{day:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_are_utc_calendar_dates() {
        let t = std::time::UNIX_EPOCH + std::time::Duration::from_secs(1_797_175_052);
        assert_eq!(timestamp(t), "20261213-151732");
        assert_eq!(timestamp(std::time::UNIX_EPOCH), "19700101-000000");
    }

    #[test]
    fn defaults_are_valid_and_mistakes_named() {
        ExperimentConfig::default().validate().unwrap();
        let bad = ExperimentConfig { headline_level: 0.8, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("headline_level"));
        let bad = ExperimentConfig { seeds: 0, ..Default::default() };
        assert!(bad.validate().unwrap_err().contains("experiment.seeds"));
    }
}
