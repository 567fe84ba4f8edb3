//! The `paper` experiment: the spec's reproduction of the paper's Figure 2.
//!
//! Per seed: pre-train on the K tasks, evaluate the pre-trained robot
//! (per task with its descriptor, and on the personalisation task with
//! d = 0), fine-tune it from the simulated teacher, train the baseline from
//! scratch with the same budget, evaluate both. Seeds run in parallel, one
//! per worker thread; each seed is single-threaded and deterministic.
//! Then everything is aggregated into `results.json`, `curves.csv`,
//! `summary.md` and the two figures.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

mod report;

use super::phase::{Phase, evaluate_on, fresh_network, train_phase, write_phase};
use super::shard::{self, Shard};
use super::{ExperimentError, Progress, write_file};
use crate::base::metrics::{MeanCi, intended_distribution, mean_ci, total_variation};
use crate::config::Config;
use crate::learn::train_log::TrainLog;
use crate::robot::eval::{EvalReport, PolicyMode};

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

fn phase_result(log: &TrainLog, config: &Config, budget: u64) -> PhaseResult {
    let fraction = config.experiment.final_fraction;
    let from = ((1.0 - fraction) * budget as f64) as u64;
    let before = ((1.0 - 2.0 * fraction).max(0.0) * budget as f64) as u64;
    PhaseResult {
        previous_return: log.curve.mean_return_between(before, from),
        env_steps: log.env_steps,
        episodes: log.curve.len() as u64,
        final_smoothed_return: log.rows.last().and_then(|r| r.smoothed_return),
        final_return: log.curve.mean_return_after(from),
        diverged: log.diverged.clone(),
    }
}

fn eval_pair(
    config: &Config,
    net: &mut crate::nn::FusedMlp,
    seed: u64,
    personalisation: bool,
) -> Result<EvalPair, ExperimentError> {
    let intended = intended_distribution(&config.tasks.preferences);
    let stochastic = evaluate_on(config, net, seed, personalisation, PolicyMode::Stochastic)?;
    let greedy = evaluate_on(config, net, seed, personalisation, PolicyMode::Greedy)?;
    Ok(EvalPair {
        tv_stochastic: total_variation(&stochastic.distribution, &intended),
        tv_greedy: total_variation(&greedy.distribution, &intended),
        stochastic,
        greedy,
    })
}

fn ratio(baseline: Option<u64>, other: Option<u64>, extra: u64) -> Option<f64> {
    match (baseline, other) {
        (Some(b), Some(f)) => Some(b as f64 / (f + extra).max(1) as f64),
        _ => None,
    }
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
    fn of(log: &TrainLog) -> Self {
        Self { curve: log.curve.clone(), rows: log.rows.clone(), env_steps: log.env_steps }
    }

    fn into_log(self) -> TrainLog {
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

fn write_seed_record(
    run_dir: &Path,
    result: &SeedResult,
    logs: &SeedLogs,
) -> Result<(), ExperimentError> {
    let record = SeedRecord {
        result: result.clone(),
        finetune: LogRecord::of(&logs.finetune),
        baseline: LogRecord::of(&logs.baseline),
    };
    shard::write_record(run_dir, result.seed, RECORD, &record)
}

/// Runs one seed through every phase, writing `seed-<s>/` under `run_dir`.
pub fn run_seed(
    config: &Config,
    seed: u64,
    run_dir: &Path,
    progress: &dyn Progress,
) -> Result<(SeedResult, SeedLogs), ExperimentError> {
    let dir = run_dir.join(format!("seed-{seed}"));
    let exp = &config.experiment;
    let net = fresh_network(config, seed, Phase::Pretrain)?;
    let (mut pretrained, pre_log) = train_phase(config, net, seed, Phase::Pretrain, progress)?;
    write_phase(&dir, config, &pretrained, &pre_log, seed, Phase::Pretrain)?;
    let pretrained_on_tasks = eval_pair(config, &mut pretrained, seed, false)?;
    let pretrained_on_user = eval_pair(config, &mut pretrained, seed, true)?;

    let (mut finetuned, ft_log) = train_phase(config, pretrained, seed, Phase::Finetune, progress)?;
    write_phase(&dir, config, &finetuned, &ft_log, seed, Phase::Finetune)?;
    let finetuned_eval = eval_pair(config, &mut finetuned, seed, true)?;

    let net = fresh_network(config, seed, Phase::Baseline)?;
    let (mut baseline, base_log) = train_phase(config, net, seed, Phase::Baseline, progress)?;
    write_phase(&dir, config, &baseline, &base_log, seed, Phase::Baseline)?;
    let baseline_eval = eval_pair(config, &mut baseline, seed, true)?;

    let pretrain = phase_result(&pre_log, config, exp.pretrain_steps);
    let finetune = phase_result(&ft_log, config, exp.personalise_steps);
    let base = phase_result(&base_log, config, exp.personalise_steps);
    let window = exp.smoothing_window;
    let thresholds: Vec<LevelSteps> = exp
        .threshold_levels
        .iter()
        .map(|&level| {
            let threshold = base.final_return.filter(|v| *v > 0.0).map(|f| level * f);
            let f = threshold.and_then(|t| ft_log.curve.steps_to_threshold(t, window));
            let b = threshold.and_then(|t| base_log.curve.steps_to_threshold(t, window));
            LevelSteps {
                level,
                threshold,
                finetune_steps: f,
                baseline_steps: b,
                ratio: ratio(b, f, 0),
                ratio_with_pretraining: ratio(b, f, pre_log.env_steps),
            }
        })
        .collect();

    let mut failures = Vec::new();
    for (name, phase) in
        [("pre-training", &pretrain), ("fine-tuning", &finetune), ("baseline", &base)]
    {
        if let Some(why) = &phase.diverged {
            failures.push(format!("{name} diverged: {why}"));
        }
    }
    for (name, eval) in [
        ("the pre-trained robot (descriptor shown)", &pretrained_on_tasks),
        ("the pre-trained robot on the user's task (d = 0)", &pretrained_on_user),
        ("the fine-tuned robot", &finetuned_eval),
        ("the baseline robot", &baseline_eval),
    ] {
        let picks = eval.stochastic.picks_per_episode;
        if picks < exp.min_picks_per_episode {
            failures.push(format!("{name} never picks ({picks:.3} fruits an episode)"));
        }
    }
    if base.final_return.is_none_or(|v| v <= 0.0) {
        failures.push("the baseline's final performance is not positive: no threshold".into());
    }
    for t in &thresholds {
        let pct = (t.level * 100.0).round();
        if t.threshold.is_some() && t.finetune_steps.is_none() {
            failures.push(format!(
                "fine-tuning never reached {pct} % of the baseline's final performance"
            ));
        }
        if t.threshold.is_some() && t.baseline_steps.is_none() {
            failures
                .push(format!("the baseline never reached {pct} % of its own final performance"));
        }
    }
    let result = SeedResult {
        seed,
        pretrain,
        pretrained_on_tasks,
        pretrained_on_user,
        finetune,
        finetuned: finetuned_eval,
        baseline: base,
        baseline_robot: baseline_eval,
        thresholds,
        failures,
    };
    let logs = SeedLogs { finetune: ft_log, baseline: base_log };
    write_seed_record(run_dir, &result, &logs)?;
    progress.seed_finished(seed);
    Ok((result, logs))
}

/// Runs `seeds` on `workers` threads (each seed on one).
pub fn run_seeds(
    config: &Config,
    seeds: &[u64],
    run_dir: &Path,
    progress: &dyn Progress,
) -> Result<Vec<(SeedResult, SeedLogs)>, ExperimentError> {
    super::parallel_map(seeds, config.experiment.workers, |&seed| {
        run_seed(config, seed, run_dir, progress)
    })
}

fn mean_curve(logs: &[&TrainLog]) -> Vec<CurvePoint> {
    let longest = logs.iter().map(|l| l.rows.len()).max().unwrap_or(0);
    (0..longest)
        .filter_map(|i| {
            let env_steps = logs.iter().find_map(|l| l.rows.get(i))?.env_steps;
            let values: Vec<f64> = logs
                .iter()
                .filter_map(|l| l.rows.get(i))
                .filter(|r| r.env_steps == env_steps)
                .filter_map(|r| r.smoothed_return)
                .collect();
            let ci = mean_ci(&values)?;
            Some(CurvePoint { env_steps, mean: ci.mean, half_width: ci.half_width, n: ci.n })
        })
        .collect()
}

/// The first step (on the grid of `every` steps up to `max`) at which the
/// mean across seeds of the smoothed return reaches `threshold`, counting
/// only steps where every seed's smoothed return is defined.
fn first_mean_crossing(
    curves: &[&crate::base::metrics::EpisodeCurve],
    window: usize,
    threshold: f64,
    every: u64,
    max: u64,
) -> Option<u64> {
    let every = every.max(1);
    let mut step = every;
    while step <= max {
        let values: Vec<f64> = curves.iter().filter_map(|c| c.smoothed_at(step, window)).collect();
        if !values.is_empty()
            && values.len() == curves.len()
            && values.iter().sum::<f64>() / values.len() as f64 >= threshold
        {
            return Some(step);
        }
        step += every;
    }
    None
}

fn ci_of(values: impl Iterator<Item = Option<f64>>) -> Option<MeanCi> {
    mean_ci(&values.flatten().collect::<Vec<_>>())
}

/// The mean of the distributions of robots that picked anything (a robot
/// that never picks has no distribution; it is named as a failure instead).
fn mean_vec(rows: &[&Vec<f64>]) -> Vec<f64> {
    let k = rows.first().map_or(0, |r| r.len());
    let picked: Vec<&&Vec<f64>> = rows.iter().filter(|r| r.iter().sum::<f64>() > 0.0).collect();
    (0..k).map(|j| picked.iter().map(|r| r[j]).sum::<f64>() / picked.len().max(1) as f64).collect()
}

/// Aggregates per-seed results.
pub fn aggregate(config: &Config, seeds: &[(SeedResult, SeedLogs)]) -> Results {
    let exp = &config.experiment;
    let ft_logs: Vec<&TrainLog> = seeds.iter().map(|(_, l)| &l.finetune).collect();
    let base_logs: Vec<&TrainLog> = seeds.iter().map(|(_, l)| &l.baseline).collect();
    let finetune_curve = mean_curve(&ft_logs);
    let baseline_curve = mean_curve(&base_logs);
    let results: Vec<&SeedResult> = seeds.iter().map(|(r, _)| r).collect();
    let baseline_final = ci_of(results.iter().map(|r| r.baseline.final_return));
    let mean_pretrain =
        mean_ci(&results.iter().map(|r| r.pretrain.env_steps as f64).collect::<Vec<_>>())
            .map_or(0, |c| c.mean as u64);
    let rollout = (config.a2c.copies * config.a2c.n_steps) as u64;
    let mean_curve_thresholds = exp
        .threshold_levels
        .iter()
        .map(|&level| {
            let threshold = baseline_final.filter(|c| c.mean > 0.0).map(|c| level * c.mean);
            let cross = |logs: &[&TrainLog], t: f64| {
                let curves: Vec<_> = logs.iter().map(|l| &l.curve).collect();
                let max = logs.iter().map(|l| l.env_steps).max().unwrap_or(0);
                first_mean_crossing(&curves, exp.smoothing_window, t, rollout, max)
            };
            let f = threshold.and_then(|t| cross(&ft_logs, t));
            let b = threshold.and_then(|t| cross(&base_logs, t));
            LevelSteps {
                level,
                threshold,
                finetune_steps: f,
                baseline_steps: b,
                ratio: ratio(b, f, 0),
                ratio_with_pretraining: ratio(b, f, mean_pretrain),
            }
        })
        .collect();
    let per_seed_ratio = exp
        .threshold_levels
        .iter()
        .enumerate()
        .map(|(i, &level)| (level, ci_of(results.iter().map(|r| r.thresholds[i].ratio))))
        .collect();
    let per_robot = |f: &dyn Fn(Robot) -> Vec<f64>| -> PerRobot<Vec<f64>> {
        Robot::ALL.iter().map(|&robot| (robot, f(robot))).collect()
    };
    let distributions = per_robot(&|robot| {
        let rows: Vec<&Vec<f64>> =
            results.iter().map(|r| &robot.of(r).stochastic.distribution).collect();
        mean_vec(&rows)
    });
    let distributions_greedy = per_robot(&|robot| {
        let rows: Vec<&Vec<f64>> =
            results.iter().map(|r| &robot.of(r).greedy.distribution).collect();
        mean_vec(&rows)
    });
    let tv = Robot::ALL
        .iter()
        .map(|&robot| {
            let picked = results.iter().filter(|r| robot.of(r).stochastic.picks_per_episode > 0.0);
            (robot, ci_of(picked.map(|r| Some(robot.of(r).tv_stochastic))))
        })
        .collect();
    let picks_per_episode = Robot::ALL
        .iter()
        .map(|&robot| {
            let picks = results.iter().map(|r| Some(robot.of(r).stochastic.picks_per_episode));
            (robot, ci_of(picks))
        })
        .collect();
    let oracle_fraction = Robot::ALL
        .iter()
        .map(|&robot| {
            let of = results.iter().map(|r| robot.of(r).stochastic.oracle.as_ref()?.fraction);
            (robot, ci_of(of))
        })
        .collect();
    let oracle_of = |r: &&SeedResult| Robot::Finetuned.of(r).stochastic.oracle.clone();
    let oracle_return = ci_of(results.iter().map(|r| oracle_of(r).map(|o| o.mean_return)));
    let oracle_rows: Vec<Vec<f64>> =
        results.iter().filter_map(|r| oracle_of(r).map(|o| o.distribution)).collect();
    let oracle_distribution = mean_vec(&oracle_rows.iter().collect::<Vec<_>>());
    let k = config.world.fruit_type_count();
    let per_task =
        |f: fn(&crate::robot::eval::TaskEval) -> Option<f64>| -> Vec<(String, Option<MeanCi>)> {
            (0..k)
                .map(|j| {
                    let name = results
                        .first()
                        .and_then(|r| r.pretrained_on_tasks.stochastic.per_task.get(j))
                        .map_or_else(|| format!("task {j}"), |t| t.task.clone());
                    (
                        name,
                        ci_of(
                            results.iter().map(|r| {
                                r.pretrained_on_tasks.stochastic.per_task.get(j).and_then(f)
                            }),
                        ),
                    )
                })
                .collect()
        };
    let aggregate = Aggregate {
        seeds: results.len(),
        failed_seeds: results.iter().filter(|r| !r.failures.is_empty()).map(|r| r.seed).collect(),
        mean_curve_thresholds,
        per_seed_ratio,
        finetune_final_return: ci_of(results.iter().map(|r| r.finetune.final_return)),
        baseline_final_return: baseline_final,
        baseline_previous_return: ci_of(results.iter().map(|r| r.baseline.previous_return)),
        finetune_previous_return: ci_of(results.iter().map(|r| r.finetune.previous_return)),
        distributions,
        distributions_greedy,
        tv,
        picks_per_episode,
        oracle_fraction,
        oracle_return,
        oracle_distribution,
        pretrained_target_share: per_task(|t| t.target_share),
        pretrained_picks_per_episode: per_task(|t| Some(t.picks_per_episode)),
        intended: intended_distribution(&config.tasks.preferences),
    };
    Results {
        experiment: "paper",
        fruit_types: config.world.fruit_types.clone(),
        pretrain_steps: exp.pretrain_steps,
        personalise_steps: exp.personalise_steps,
        smoothing_window: exp.smoothing_window,
        eval_episodes: exp.eval_episodes,
        paper: paper_figures(),
        per_seed: results.into_iter().cloned().collect(),
        aggregate,
        finetune_curve,
        baseline_curve,
    }
}

/// Runs the whole experiment into `run_dir` and returns its results.
pub fn run(
    config: &Config,
    run_dir: &Path,
    progress: &dyn Progress,
) -> Result<Results, ExperimentError> {
    write_file(&run_dir.join("config.toml"), config.to_toml())?;
    let seeds = run_seeds(config, &config.experiment.seed_list(), run_dir, progress)?;
    write_outputs(config, run_dir, &seeds)
}

fn write_outputs(
    config: &Config,
    run_dir: &Path,
    seeds: &[(SeedResult, SeedLogs)],
) -> Result<Results, ExperimentError> {
    let results = aggregate(config, seeds);
    write_file(&run_dir.join("results.json"), serde_json::to_string_pretty(&results)?)?;
    write_file(&run_dir.join("curves.csv"), report::curves_csv(&results))?;
    write_file(&run_dir.join("summary.md"), report::summary_markdown(&results))?;
    report::figures(&results, run_dir)?;
    Ok(results)
}

/// The seeds of shard `shard` of the config's seed list.
pub fn shard_seeds(config: &Config, shard: Shard) -> Result<Vec<u64>, ExperimentError> {
    shard.seeds(&config.experiment.seed_list())
}

/// Runs one shard into `run_dir`, which the shards share: its seeds'
/// folders and the config (every shard writes the same). The results are
/// [`report`]'s to write, once every shard has finished.
pub fn run_shard(
    config: &Config,
    run_dir: &Path,
    shard: Shard,
    progress: &dyn Progress,
) -> Result<Vec<u64>, ExperimentError> {
    let seeds = shard_seeds(config, shard)?;
    shard::share_config(run_dir, config, shard)?;
    run_seeds(config, &seeds, run_dir, progress)?;
    Ok(seeds)
}

/// Merges a run folder's seeds (run by [`run`] or by shards) into the
/// results, CSV, summary and figures one process writes, byte for byte:
/// reads `config.toml` and every seed's record.
pub fn report(run_dir: &Path) -> Result<(Config, Results), ExperimentError> {
    let config = shard::run_config(run_dir)?;
    let seeds = config.experiment.seed_list();
    let records: Vec<SeedRecord> = shard::read_records(run_dir, &seeds, RECORD)?;
    let runs: Vec<(SeedResult, SeedLogs)> = records
        .into_iter()
        .map(|r| {
            let logs =
                SeedLogs { finetune: r.finetune.into_log(), baseline: r.baseline.into_log() };
            (r.result, logs)
        })
        .collect();
    let results = write_outputs(&config, run_dir, &runs)?;
    Ok((config, results))
}

/// The files a finished run folder holds (for tests and for the CLI's last words).
pub fn expected_files(config: &Config) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = [
        "config.toml",
        "results.json",
        "curves.csv",
        "summary.md",
        "fig2a_learning_curves.png",
        "fig2a_learning_curves.svg",
        "fig2b_distribution.png",
        "fig2b_distribution.svg",
    ]
    .iter()
    .map(PathBuf::from)
    .collect();
    for seed in config.experiment.seed_list() {
        files.push(PathBuf::from(format!("seed-{seed}/{RECORD}")));
        for phase in ["pretrain", "finetune", "baseline"] {
            for ext in [".csv", "-timing.csv", ".safetensors"] {
                files.push(PathBuf::from(format!("seed-{seed}/{phase}{ext}")));
            }
        }
    }
    files
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn robots_that_never_pick_do_not_dilute_the_mean_distribution() {
        let picked = vec![0.5, 0.3, 0.2];
        let never = vec![0.0, 0.0, 0.0];
        assert_eq!(mean_vec(&[&picked, &never]), picked);
        assert_eq!(mean_vec(&[&never]), never);
    }

    #[test]
    fn ratios_need_both_runs_to_reach() {
        assert_eq!(ratio(Some(100), Some(10), 0), Some(10.0));
        assert_eq!(ratio(Some(100), Some(10), 40), Some(2.0));
        assert_eq!(ratio(None, Some(10), 0), None);
    }
}
