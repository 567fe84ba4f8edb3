//! What the paper's experiment writes, as types: the robots compared,
//! each seed's results and record, the curves and the aggregate across
//! seeds (the contract `summary.md`, the figures and `mirl report` read).

use serde::{Deserialize, Serialize};

use crate::base::metrics::MeanCi;
use crate::learn::train_log::TrainLog;
use crate::robot::eval::EvalReport;

/// The robots whose behaviour on the user's task the experiment compares.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
pub enum Robot {
    /// The pre-trained robot, shown d = 0, before any fine-tuning.
    #[serde(rename = "pre-trained (d = 0)")]
    Pretrained,
    /// The pre-trained robot after fine-tuning from the teacher.
    #[serde(rename = "fine-tuned")]
    Finetuned,
    /// A2C from scratch with the same budget.
    #[serde(rename = "baseline")]
    Baseline,
}

impl Robot {
    /// Every robot, in the order tables and figures show them.
    pub const ALL: [Robot; 3] = [Robot::Pretrained, Robot::Finetuned, Robot::Baseline];

    /// Its name in tables, figures and `results.json`.
    pub fn name(self) -> &'static str {
        match self {
            Robot::Pretrained => "pre-trained (d = 0)",
            Robot::Finetuned => "fine-tuned",
            Robot::Baseline => "baseline",
        }
    }

    /// Its evaluations in a seed's results.
    pub fn of(self, seed: &SeedResult) -> &EvalPair {
        match self {
            Robot::Pretrained => &seed.pretrained_on_user,
            Robot::Finetuned => &seed.finetuned,
            Robot::Baseline => &seed.baseline_robot,
        }
    }
}

/// Per robot, in [`Robot::ALL`]'s order.
pub type PerRobot<T> = Vec<(Robot, T)>;

/// The value of `robot` in a per-robot list.
pub fn of_robot<T>(list: &PerRobot<T>, robot: Robot) -> Option<&T> {
    list.iter().find(|(r, _)| *r == robot).map(|(_, v)| v)
}

/// What the paper reports, for comparison.
#[derive(Debug, Clone, Serialize)]
pub struct PaperFigures {
    /// "the same performance with ~8x fewer environment steps".
    pub speedup: f64,
    /// The collected distribution after fine-tuning (51.4 / 27.3 / 21.3 %).
    pub distribution: Vec<f64>,
    /// Its TV distance to the intended distribution, as the spec quotes it.
    pub tv: f64,
}

/// The paper's numbers.
pub fn paper_figures() -> PaperFigures {
    PaperFigures { speedup: 8.0, distribution: vec![0.514, 0.273, 0.213], tv: 0.114 }
}

/// Steps-to-threshold at one level.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LevelSteps {
    /// Fraction of the baseline's final performance.
    pub level: f64,
    /// The return to reach.
    pub threshold: Option<f64>,
    /// Fine-tuning's first env step at the threshold.
    pub finetune_steps: Option<u64>,
    /// The baseline's.
    pub baseline_steps: Option<u64>,
    /// baseline / fine-tuning steps.
    pub ratio: Option<f64>,
    /// baseline / (pre-training + fine-tuning) steps.
    pub ratio_with_pretraining: Option<f64>,
}

/// One training phase's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PhaseResult {
    /// Env steps taken.
    pub env_steps: u64,
    /// Episodes finished.
    pub episodes: u64,
    /// Smoothed return at the end.
    pub final_smoothed_return: Option<f64>,
    /// Mean return over the last `final_fraction` of the run.
    pub final_return: Option<f64>,
    /// Mean return over the `final_fraction` of the run before that: a
    /// curve still rising at its end has `final_return` well above it.
    pub previous_return: Option<f64>,
    /// Why training stopped early, if it did.
    pub diverged: Option<String>,
}

/// Stochastic and greedy evaluations of one robot on one task set.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalPair {
    /// Sampling the policy.
    pub stochastic: EvalReport,
    /// Its most probable action.
    pub greedy: EvalReport,
    /// TV distance of the stochastic distribution to the intended one.
    pub tv_stochastic: f64,
    /// The same for greedy.
    pub tv_greedy: f64,
}

/// Everything one seed produced.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedResult {
    /// The seed.
    pub seed: u64,
    /// Pre-training.
    pub pretrain: PhaseResult,
    /// The pre-trained robot on the pre-training tasks, descriptor shown.
    pub pretrained_on_tasks: EvalPair,
    /// The pre-trained robot on the personalisation task (d = 0), before fine-tuning.
    pub pretrained_on_user: EvalPair,
    /// Fine-tuning.
    pub finetune: PhaseResult,
    /// The fine-tuned robot on the personalisation task.
    pub finetuned: EvalPair,
    /// The baseline.
    pub baseline: PhaseResult,
    /// The baseline robot on the personalisation task.
    pub baseline_robot: EvalPair,
    /// Steps-to-threshold per level (threshold from this seed's baseline).
    pub thresholds: Vec<LevelSteps>,
    /// What went wrong, named.
    pub failures: Vec<String>,
}

/// A seed's training logs, kept for the curves.
pub struct SeedLogs {
    /// Fine-tuning.
    pub finetune: TrainLog,
    /// Baseline.
    pub baseline: TrainLog,
}

/// Mean and band of one curve across seeds.
#[derive(Debug, Clone, Serialize)]
pub struct CurvePoint {
    /// Env steps of the phase.
    pub env_steps: u64,
    /// Mean smoothed return across the seeds that have one.
    pub mean: f64,
    /// 95 % confidence half-width.
    pub half_width: f64,
    /// Seeds counted.
    pub n: usize,
}

/// The aggregate over seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Aggregate {
    /// Seeds run.
    pub seeds: usize,
    /// Seeds with at least one failure.
    pub failed_seeds: Vec<u64>,
    /// Steps-to-threshold of the mean curves across seeds (threshold: level
    /// x the mean of the baselines' final performance), at the resolution of
    /// one rollout.
    pub mean_curve_thresholds: Vec<LevelSteps>,
    /// Per level: the per-seed ratios (seeds where both reached), mean and CI.
    pub per_seed_ratio: Vec<(f64, Option<MeanCi>)>,
    /// Final performance of fine-tuning across seeds.
    pub finetune_final_return: Option<MeanCi>,
    /// Final performance of the baseline across seeds.
    pub baseline_final_return: Option<MeanCi>,
    /// The baseline's mean return over the part of its run before the final one.
    pub baseline_previous_return: Option<MeanCi>,
    /// The same for fine-tuning.
    pub finetune_previous_return: Option<MeanCi>,
    /// Mean collected distributions (stochastic policy) of the pre-trained
    /// (d = 0), fine-tuned and baseline robots, over the seeds whose robot
    /// picked anything (the others are named in the failures).
    pub distributions: PerRobot<Vec<f64>>,
    /// The same, greedy policy.
    pub distributions_greedy: PerRobot<Vec<f64>>,
    /// TV distance to the intended distribution (stochastic), per robot.
    pub tv: PerRobot<Option<MeanCi>>,
    /// Fruits picked per episode (stochastic), per robot.
    pub picks_per_episode: PerRobot<Option<MeanCi>>,
    /// Mean return as a share of the oracle's on the same episodes
    /// (stochastic), per robot: `docs/spec/personalisation.md`'s "% of oracle".
    pub oracle_fraction: PerRobot<Option<MeanCi>>,
    /// The oracle's mean return on the evaluation episodes (the same for
    /// every robot of a seed: they see the same episodes).
    pub oracle_return: Option<MeanCi>,
    /// The distribution of the oracle's picks, averaged over the seeds.
    pub oracle_distribution: Vec<f64>,
    /// The pre-trained robot per pre-training task: target-type share of picks.
    pub pretrained_target_share: Vec<(String, Option<MeanCi>)>,
    /// The pre-trained robot per pre-training task: picks per episode.
    pub pretrained_picks_per_episode: Vec<(String, Option<MeanCi>)>,
    /// The intended distribution.
    pub intended: Vec<f64>,
}

/// `results.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Results {
    /// Always "paper".
    pub experiment: &'static str,
    /// The fruit types, in order.
    pub fruit_types: Vec<String>,
    /// Pre-training budget.
    pub pretrain_steps: u64,
    /// Fine-tuning (and baseline) budget.
    pub personalise_steps: u64,
    /// Episodes in the smoothing window of the curves.
    pub smoothing_window: usize,
    /// Evaluation episodes per robot and policy mode.
    pub eval_episodes: usize,
    /// What the paper reports.
    pub paper: PaperFigures,
    /// Per seed.
    pub per_seed: Vec<SeedResult>,
    /// Across seeds.
    pub aggregate: Aggregate,
    /// Mean curves of fine-tuning.
    pub finetune_curve: Vec<CurvePoint>,
    /// Mean curves of the baseline.
    pub baseline_curve: Vec<CurvePoint>,
}

/// What a seed leaves in its folder for the report (`seed-<s>/seed.json`):
/// its results and the parts of its fine-tuning and baseline logs the
/// aggregate reads. Written by every run, so that shards run apart can be
/// merged ([`report`]) into what one process would have written.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRecord {
    /// Everything the seed produced.
    pub result: SeedResult,
    /// Fine-tuning's episodes and metrics rows.
    pub finetune: LogRecord,
    /// The baseline's.
    pub baseline: LogRecord,
}

/// The parts of a [`TrainLog`] the aggregate reads.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LogRecord {
    /// Every finished episode.
    pub curve: crate::base::metrics::EpisodeCurve,
    /// The metrics rows.
    pub rows: Vec<crate::learn::train_log::MetricsRow>,
    /// Environment steps taken.
    pub env_steps: u64,
}

impl LogRecord {
    pub(super) fn of(log: &TrainLog) -> Self {
        Self { curve: log.curve.clone(), rows: log.rows.clone(), env_steps: log.env_steps }
    }

    pub(super) fn into_log(self) -> TrainLog {
        TrainLog {
            curve: self.curve,
            rows: self.rows,
            env_steps: self.env_steps,
            ..TrainLog::default()
        }
    }
}

/// The name of a seed's record in its folder.
pub const RECORD: &str = "seed.json";
