//! Experiments: one module per experiment of `mirl exp`, each an
//! [`runner::Experiment`] (the paper's has a runner of its own), listed in
//! [`REGISTRY`]. What they write (CSV, JSON) is the contract; the figures
//! and the summary only read it.

pub(crate) mod figure;
pub mod paper;
pub mod personalise;
pub mod phase;
pub mod runner;
pub mod shard;
pub mod teachers;

use std::path::{Path, PathBuf};

use thiserror::Error;

use crate::base::field_error::FieldError;
use crate::learn::train_log::TrainError;
use crate::robot::checkpoint::CheckpointError;

/// The experiments `mirl exp list` prints.
pub const REGISTRY: &[(&str, &str)] = &[
    (
        "paper",
        "the paper's Figure 2: multi-task pre-training, fine-tuning from the simulated teacher, \
         A2C from scratch; learning curves and collected-fruit distributions across seeds",
    ),
    (
        "personalise",
        "personalising by inference: a robot pre-trained for any preference learns what one \
         simulated person likes from their signals; % of oracle against signals and minutes",
    ),
    (
        "teachers",
        "the cost of personalisation: a2c and Deep TAMER, pre-trained and from scratch, \
         taught by simulated people with human faults; signals and steps to threshold",
    ),
];

/// Which experiment a run folder holds, by the records its seeds left.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ExperimentKind {
    /// `mirl reproduce`.
    Paper,
    /// `mirl exp teachers`.
    Teachers,
    /// `mirl exp personalise`.
    Personalise,
}

/// The experiment of `run_dir` (`paper` unless a seed folder holds another's record).
pub fn experiment_of(run_dir: &Path) -> ExperimentKind {
    let has = |name: &str| {
        std::fs::read_dir(run_dir)
            .into_iter()
            .flatten()
            .flatten()
            .any(|e| e.path().join(name).is_file())
    };
    if has(personalise::RECORD) {
        ExperimentKind::Personalise
    } else if has(teachers::RECORD) {
        ExperimentKind::Teachers
    } else {
        ExperimentKind::Paper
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
    #[error(transparent)]
    Invalid(#[from] FieldError),
    #[error(transparent)]
    Train(#[from] TrainError),
    #[error(transparent)]
    Session(#[from] crate::session::SessionError),
    #[error(transparent)]
    Taught(#[from] crate::experiment::personalise::taught::TaughtError),
    #[error(transparent)]
    Person(#[from] crate::people::person::PersonError),
    #[error("cannot write the results as JSON: {0}")]
    Results(#[from] serde_json::Error),
    #[error("cannot draw {path}: {reason}")]
    Figure { path: PathBuf, reason: String },
    #[error("cannot read {path}: {reason}")]
    Read { path: PathBuf, reason: String },
    #[error(
        "{dir} has no results yet for seed(s) {seeds:?}: run the shards that hold them \
         (`mirl reproduce --shard I/N --run-dir {dir}`), then `mirl report {dir}` again"
    )]
    MissingSeeds { dir: PathBuf, seeds: Vec<u64> },
    #[error("--shard {index}/{count}: {problem}")]
    BadShard { index: usize, count: usize, problem: String },
    #[error("{path} {problem}")]
    Provenance { path: PathBuf, problem: String },
    #[error(
        "{dir} lacks {} run(s) its config asks for: {}; run the seeds that hold them again \
         (into this folder, with this config), then `mirl report {dir}`",
        runs.len(),
        name_some(runs)
    )]
    MissingRuns { dir: PathBuf, runs: Vec<String> },
}

/// The first few of `names`, and how many more.
fn name_some(names: &[String]) -> String {
    const SHOWN: usize = 12;
    let mut text = names.iter().take(SHOWN).cloned().collect::<Vec<_>>().join("; ");
    if names.len() > SHOWN {
        text.push_str(&format!("; and {} more", names.len() - SHOWN));
    }
    text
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
    /// A study's runs: `done` of `total` finished.
    fn runs_done(&self, _done: usize, _total: usize) {}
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
}
