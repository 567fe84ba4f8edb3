//! What the study writes, as types: each run's result, each row, the
//! results and each seed's record with its provenance (the contract the
//! report and `mirl report`'s merge read).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::measure::Estimate;
use super::taught::Checkpoint;
use super::*;

/// Records written before set robots were network robots.
fn network_kind() -> String {
    "network".into()
}

/// How a seed's robot was pre-trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pretraining {
    /// The seed.
    pub seed: u64,
    /// Env steps of pre-training (as its checkpoint says, when taken from
    /// an earlier run); a set robot's labelled states.
    pub steps: u64,
    /// What robot it is: `network` (A2C) or `set` (distilled), as `robot_kind` names them.
    #[serde(default = "network_kind")]
    pub robot: String,
    /// Its wall-clock seconds (0 when taken from an earlier run).
    pub seconds: f64,
}

/// What made a seed's record: the merge refuses records that differ.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Provenance {
    /// SHA-256 of the run's resolved config (its `config.toml`).
    pub config_sha256: String,
    /// The code that ran it (`mirl --version`'s version, git description
    /// and the binary's own SHA-256, as the binary reports itself).
    pub code: String,
    /// SHA-256 of the robot's checkpoint file.
    pub robot_sha256: String,
}

/// One person teaching one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// The learner, and how it acted while it learned.
    pub method: Method,
    /// The person's preset (or custom name).
    pub person: String,
    /// The profile's name.
    pub profile: String,
    /// Its weights (before a change of mind).
    pub weights: Vec<f32>,
    /// The seed (of the robot).
    pub seed: u64,
    /// Which repeat of (robot, method, person, profile), from 0.
    pub repeat: usize,
    /// The robot at each checkpoint of the grid the run reached.
    pub checkpoints: Vec<Checkpoint>,
    /// The robot after each of the study's minutes of the person's time.
    pub at_minutes: Vec<Checkpoint>,
    /// Signals from which it stayed at 90 % of oracle or more at every later
    /// checkpoint of the grid (its last value carried forward).
    pub sustained_90: Option<u64>,
    /// Signals when it first reached 90 %, whatever came after.
    pub first_90: Option<u64>,
    /// The person's minutes at `sustained_90`.
    pub minutes_sustained_90: Option<f64>,
    /// For `changes-mind`: signals after the change from which it stayed
    /// at 90 % of the new weights' oracle.
    pub back_after_change: Option<u64>,
}

impl RunResult {
    /// The run's name in reports: `infer-thompson / attentive / random-3 / seed 2 / repeat 0`.
    pub fn name(&self) -> String {
        run_name(&self.method, &self.person, &self.profile, self.seed, self.repeat)
    }

    /// Whether its % of oracle is defined at every checkpoint (the oracle's
    /// mean positive): the rule for leaving a run out, everywhere.
    pub fn defined(&self) -> bool {
        self.checkpoints.iter().chain(&self.at_minutes).all(|c| c.fraction().is_some())
    }
}

/// A row at one checkpoint: every statistic over the row's runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PointStats {
    /// Signals (or, in `at_minutes`, the checkpoint's index).
    pub signals: u64,
    /// Minutes of the person's time (for `at_minutes`; else the mean over
    /// the runs that got there).
    pub minutes: Option<f64>,
    /// Runs that got there (the others carry their last value).
    pub reached: usize,
    /// % of oracle (a fraction): the ratio of means over every run's
    /// episodes, with its bootstrap interval.
    pub robot: Estimate,
    /// The runs' own fractions: their median (across profiles and robots).
    pub run_median: Option<f64>,
    /// And their 10th percentile.
    pub run_p10: Option<f64>,
    /// The share of runs at 90 % or more.
    pub share_at_90: Estimate,
    /// The exact planner told what the robot was told (the posterior mean),
    /// scored under the true weights: the inference alone (`infer` only).
    pub planner: Option<Estimate>,
    /// Mean total-variation distance of the collected distribution from the
    /// oracle's picks' (runs where both picked something).
    pub tv_to_oracle: Option<f64>,
}

/// One row of the tables: a method and a person over profiles, robots and repeats.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Row {
    /// The learner, and how it acted while it learned.
    pub method: Method,
    /// The person.
    pub person: String,
    /// Runs counted (`changes-mind` apart, undefined ones left out).
    pub runs: usize,
    /// The robots (seeds) they come from: the bootstrap's clusters.
    pub robots: usize,
    /// Median signals from which the runs stay at 90 % or more (none: not
    /// reached by half), with its interval (an upper bound of none: not
    /// reached in the resamples' upper tail).
    pub sustained_90: Estimate,
    /// Median signals to the first crossing of 90 %.
    pub first_90: Estimate,
    /// Median minutes of the person's time to the sustained 90 %.
    pub minutes_sustained_90: Estimate,
    /// At every checkpoint of the grid.
    pub at_signals: Vec<PointStats>,
    /// After each of the study's minutes.
    pub at_minutes: Vec<PointStats>,
    /// `changes-mind`: signals after the change until it stayed at 90 %, per run.
    pub back_after_change: Vec<Option<u64>>,
    /// The same runs by the kind of profile they taught (`paper`,
    /// `dislike`, `random`, `weak-like`).
    #[serde(default)]
    pub by_profile: Vec<ProfileGroup>,
}

/// A row's runs of one kind of profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileGroup {
    /// `paper`, `dislike`, `random` (held out) or `weak-like`.
    pub profiles: String,
    /// Runs counted.
    pub runs: usize,
    /// Median signals from which they stay at 90 % or more.
    pub sustained_90: Estimate,
    /// Signals after which `share_at_90` is taken.
    pub at: u64,
    /// The share of runs at 90 % or more then.
    pub share_at_90: Estimate,
}

/// The kind of profile a run's profile name is.
pub(super) fn profile_group(name: &str) -> &str {
    match name.split_once('-') {
        Some(("random", _)) => "random",
        Some(("weak", _)) => "weak-like",
        _ => name,
    }
}

impl Row {
    /// The row's statistics after `n` signals, if `n` is on the grid.
    pub fn at(&self, n: u64) -> Option<&PointStats> {
        self.at_signals.iter().find(|p| p.signals == n)
    }
}

/// "The robot": a seed's robot told each profile's true weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToldTruth {
    /// The seed (of the robot).
    pub seed: u64,
    /// Per profile (`changes-mind` apart), in the study's order.
    pub profiles: Vec<ProfileEval>,
}

/// A robot told one profile's weights.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProfileEval {
    /// The profile.
    pub name: String,
    /// Its mean return over the evaluation episodes.
    pub robot_return: f64,
    /// The oracle's on the same episodes.
    pub oracle_return: Option<f64>,
}

impl ProfileEval {
    pub(super) fn fraction(&self) -> Option<f64> {
        crate::robot::eval::oracle_fraction(self.robot_return, self.oracle_return)
    }
}

/// "The robot" over every seed and profile.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToldTruthSummary {
    /// Robot x profile evaluations counted.
    pub profiles: usize,
    /// The ratio of means, with its interval (over robots, then profiles).
    pub ratio: Estimate,
    /// The median robot-profile fraction.
    pub median: Option<f64>,
    /// Their 10th percentile.
    pub p10: Option<f64>,
}

/// Something the study leaves out of its statistics, and why.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LeftOut {
    /// The profile or the run.
    pub what: String,
    /// Why.
    pub why: String,
}

/// What made the study's numbers.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ExperimentProvenance {
    /// SHA-256 of its config.
    pub config_sha256: String,
    /// The code that ran its seeds.
    pub code: String,
    /// Each seed's robot's checkpoint SHA-256.
    pub robots: Vec<(u64, String)>,
    /// Where the robots came from (`pretrained`), if not pre-trained here.
    pub pretrained: Option<PathBuf>,
}

/// `personalise.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PersonaliseResults {
    /// Always "personalise".
    pub experiment: &'static str,
    /// What made these numbers.
    pub provenance: ExperimentProvenance,
    /// Each seed's pre-training.
    pub pretraining: Vec<Pretraining>,
    /// Each seed's robot told the truth ("the robot").
    pub told_truth: Vec<ToldTruth>,
    /// Those over every seed and profile.
    pub told_truth_overall: ToldTruthSummary,
    /// Profiles and runs left out of the statistics, named.
    pub left_out: Vec<LeftOut>,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// Per method and person.
    pub rows: Vec<Row>,
    /// The stop estimate against the truth, per `infer` row and over all.
    pub calibration: Vec<calibration::Calibration>,
}

/// The name of a seed's record in its folder.
pub const RECORD: &str = "personalise-runs.json";

/// What a seed leaves for the report: what made it, its robot's
/// pre-training, the robot told the truth and its runs.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRecord {
    /// The config, code and robot.
    pub provenance: Provenance,
    /// The robot's pre-training.
    pub pretraining: Pretraining,
    /// The robot told each profile's weights.
    pub told_truth: ToldTruth,
    /// Its runs, in the study's order.
    pub runs: Vec<RunResult>,
}
