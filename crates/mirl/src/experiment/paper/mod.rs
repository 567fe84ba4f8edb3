//! The `paper` experiment: the spec's reproduction of the paper's Figure 2.
//!
//! Per seed: pre-train on the K tasks, evaluate the pre-trained robot
//! (per task with its descriptor, and on the personalisation task with
//! d = 0), fine-tune it from the simulated teacher, train the baseline from
//! scratch with the same budget, evaluate both. Seeds run in parallel, one
//! per worker thread; each seed is single-threaded and deterministic.
//! Then everything is aggregated into `results.json`, `curves.csv`,
//! `summary.md` and the two figures.

mod aggregate;
mod report;
pub mod schema;

pub use schema::*;

use std::path::{Path, PathBuf};

use aggregate::aggregate;

use super::phase::{Phase, evaluate_on, fresh_network, train_phase, write_phase};
use super::shard::{self, Shard};
use super::{ExperimentError, Progress, write_file};
use crate::base::metrics::{intended_distribution, total_variation};
use crate::config::Config;
use crate::learn::train_log::TrainLog;
use crate::robot::eval::PolicyMode;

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
    use super::aggregate::mean_vec;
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
