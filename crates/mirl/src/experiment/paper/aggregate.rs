//! Across seeds: the mean learning curves, the steps each robot takes to
//! reach the baseline's levels, the collected distributions and their
//! intervals.

use super::*;
use crate::base::metrics::{MeanCi, intended_distribution, mean_ci};
use crate::config::Config;
use crate::learn::train_log::TrainLog;

pub(super) fn mean_curve(logs: &[&TrainLog]) -> Vec<CurvePoint> {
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
pub(super) fn first_mean_crossing(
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

pub(super) fn ci_of(values: impl Iterator<Item = Option<f64>>) -> Option<MeanCi> {
    mean_ci(&values.flatten().collect::<Vec<_>>())
}

/// The mean of the distributions of robots that picked anything (a robot
/// that never picks has no distribution; it is named as a failure instead).
pub(super) fn mean_vec(rows: &[&Vec<f64>]) -> Vec<f64> {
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
