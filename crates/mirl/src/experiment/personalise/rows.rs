//! From runs to rows: each (learner, person, profile group)'s points,
//! signals to 90 % and the told-truth comparison, by [`super::measure`]'s
//! rules.

use super::measure::{Estimate, THRESHOLD, bootstrap, quantile};
use super::taught::{Checkpoint, Judged};
use super::*;
use crate::base::streams::Stream;
use crate::config::Config;
use crate::experiment::{ExperimentError, parallel_map};
use crate::robot::eval::PolicyMode;

/// Each seed's robot told each profile's true weights, evaluated as the
/// `infer` rows are (sampling), on episodes of the robot and profile's own.
pub(super) fn told_truth(
    config: &Config,
    robots: &[SeedRobot],
    seeds: &[u64],
    per_seed: &[Vec<Profile>],
) -> Result<Vec<ToldTruth>, ExperimentError> {
    let p = &config.personalise;
    let jobs: Vec<(usize, usize)> = (0..seeds.len())
        .flat_map(|s| {
            let profiles = &per_seed[s];
            (0..profiles.len()).filter(|&i| profiles[i].change.is_none()).map(move |i| (s, i))
        })
        .collect();
    let evals = parallel_map(&jobs, p.workers, |&(s, i)| {
        let profile = &per_seed[s][i];
        let weights = &profile.weights;
        let judged = Judged {
            world: &config.world,
            weights,
            told: weights,
            mode: PolicyMode::Stochastic,
            episodes: p.eval_episodes,
            copies: config.a2c.copies,
        };
        let mut robot = robots[s].robot.clone();
        let eval_seed = Stream::PersonaliseToldTruth { profile: profile.index }.seed(seeds[s]);
        let c = judged.checkpoint(&mut robot, eval_seed, 0, 0, 0.0)?;
        Ok::<_, ExperimentError>(ProfileEval {
            name: profile.name.clone(),
            robot_return: c.robot_return,
            oracle_return: c.oracle_return,
        })
    })?;
    Ok((0..seeds.len())
        .map(|s| ToldTruth {
            seed: seeds[s],
            profiles: jobs
                .iter()
                .zip(&evals)
                .filter(|((js, _), _)| *js == s)
                .map(|(_, e)| e.clone())
                .collect(),
        })
        .collect())
}

/// Σ robot's mean returns / Σ oracle's over the evaluations whose % of
/// oracle is defined (none when none is): a ratio of means, as the rows'.
pub(super) fn ratio_of_profiles<'a>(
    evals: impl IntoIterator<Item = &'a ProfileEval>,
) -> Option<f64> {
    let (mut top, mut bottom) = (0.0, 0.0);
    for e in evals {
        if e.fraction().is_some()
            && let Some(oracle) = e.oracle_return
        {
            top += e.robot_return;
            bottom += oracle;
        }
    }
    crate::robot::eval::oracle_fraction(top, Some(bottom))
}

pub(super) fn told_truth_summary(told: &[ToldTruth], config: &Config) -> ToldTruthSummary {
    let clusters: Vec<Vec<&ProfileEval>> = told
        .iter()
        .map(|t| t.profiles.iter().filter(|p| p.fraction().is_some()).collect())
        .collect();
    let fractions: Vec<f64> = clusters.iter().flatten().filter_map(|p| p.fraction()).collect();
    let seed = Stream::PersonaliseToldTruthBootstrap.seed(config.personalise.first_seed);
    let ratio = bootstrap(&clusters, seed, |sample| {
        ratio_of_profiles(sample.iter().copied().copied()).unwrap_or(f64::NAN)
    });
    ToldTruthSummary {
        profiles: fractions.len(),
        ratio,
        median: finite(quantile(&fractions, 0.5)),
        p10: finite(quantile(&fractions, 0.1)),
    }
}

pub(super) fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// A run's values at each point of the grid (its last carried forward),
/// read once so that the bootstrap's resamples only add.
pub(super) struct RunTable<'a> {
    pub(super) run: &'a RunResult,
    /// Per grid point: the checkpoint that stands there.
    pub(super) at: Vec<&'a Checkpoint>,
    /// Per minute checkpoint: likewise.
    pub(super) at_minutes: Vec<&'a Checkpoint>,
}

impl<'a> RunTable<'a> {
    pub(super) fn new(run: &'a RunResult, grid: &[u64], minutes: usize) -> Option<Self> {
        let at: Option<Vec<&Checkpoint>> =
            grid.iter().map(|&n| measure::carried(&run.checkpoints, n)).collect();
        let last = run.at_minutes.last().or(run.checkpoints.last());
        let at_minutes: Option<Vec<&Checkpoint>> =
            (0..minutes).map(|j| run.at_minutes.get(j).or(last)).collect();
        Some(Self { run, at: at?, at_minutes: at_minutes? })
    }
}

/// The share of `sample`'s checkpoints at 90 % of the oracle or more (NaN for none).
pub(super) fn share_at_90(sample: &[&&Checkpoint]) -> f64 {
    let at = sample.iter().filter(|c| c.fraction().is_some_and(|f| f >= THRESHOLD)).count();
    if sample.is_empty() { f64::NAN } else { at as f64 / sample.len() as f64 }
}

/// Statistics of one checkpoint over `clusters` of runs' values there.
pub(super) fn point_stats(
    clusters: &[Vec<&Checkpoint>],
    signals: u64,
    minutes: Option<f64>,
    reached: usize,
    planner: bool,
    [robot_seed, share_seed, planner_seed]: [u64; 3],
) -> PointStats {
    let fractions: Vec<f64> = clusters.iter().flatten().filter_map(|c| c.fraction()).collect();
    let all: Vec<&Checkpoint> = clusters.iter().flatten().copied().collect();
    let tv: Vec<f64> = all.iter().filter_map(|c| c.tv_to_oracle).collect();
    PointStats {
        signals,
        minutes: minutes.or_else(|| {
            let m: Vec<f64> =
                all.iter().filter(|c| c.signals == signals).map(|c| c.minutes).collect();
            (!m.is_empty()).then(|| m.iter().sum::<f64>() / m.len() as f64)
        }),
        reached,
        robot: bootstrap(clusters, robot_seed, |s| {
            measure::ratio_of_means(s.iter().copied().copied())
        }),
        run_median: finite(quantile(&fractions, 0.5)),
        run_p10: finite(quantile(&fractions, 0.1)),
        share_at_90: bootstrap(clusters, share_seed, share_at_90),
        planner: planner.then(|| {
            bootstrap(clusters, planner_seed, |s| {
                measure::planner_ratio_of_means(s.iter().copied().copied())
            })
        }),
        tv_to_oracle: (!tv.is_empty()).then(|| tv.iter().sum::<f64>() / tv.len() as f64),
    }
}

/// The row's runs' per-run statistic, +∞ where not reached, median with its interval.
pub(super) fn median_of(
    clusters: &[Vec<&RunTable>],
    seed: u64,
    value: impl Fn(&RunResult) -> Option<f64>,
) -> Estimate {
    let values: Vec<Vec<f64>> = clusters
        .iter()
        .map(|c| c.iter().map(|t| value(t.run).unwrap_or(f64::INFINITY)).collect())
        .collect();
    bootstrap(&values, seed, |s| quantile(&s.iter().map(|v| **v).collect::<Vec<_>>(), 0.5))
}

pub(super) fn rows(config: &Config, runs: &[RunResult]) -> Vec<Row> {
    let p = &config.personalise;
    let grid = p.checkpoints.signals();
    let seeds = Personalise::seeds(config);
    let mut rows = Vec::new();
    for method in methods(config) {
        for person in people(config, method) {
            let row = rows.len();
            // Statistic `i` of this row: 3 per grid point, 3 per minute, 3 medians.
            let stat = |statistic: usize| {
                Stream::PersonaliseBootstrap { row, statistic }.seed(p.first_seed)
            };
            let three = |i: usize| [stat(3 * i), stat(3 * i + 1), stat(3 * i + 2)];
            let mine: Vec<&RunResult> =
                runs.iter().filter(|r| r.method == method && r.person == person.name()).collect();
            let (changed, plain): (Vec<&RunResult>, Vec<&RunResult>) =
                mine.iter().partition(|r| r.profile == "changes-mind");
            let tables: Vec<RunTable> = plain
                .iter()
                .filter(|r| r.defined())
                .filter_map(|r| RunTable::new(r, &grid, p.minutes.len()))
                .collect();
            let clusters: Vec<Vec<&RunTable>> = seeds
                .iter()
                .map(|&s| tables.iter().filter(|t| t.run.seed == s).collect())
                .filter(|c: &Vec<&RunTable>| !c.is_empty())
                .collect();
            let at_signals = grid
                .iter()
                .enumerate()
                .map(|(j, &n)| {
                    let points: Vec<Vec<&Checkpoint>> =
                        clusters.iter().map(|c| c.iter().map(|t| t.at[j]).collect()).collect();
                    let reached =
                        tables.iter().filter(|t| measure::reached(&t.run.checkpoints, n)).count();
                    point_stats(&points, n, None, reached, method.infers(), three(j))
                })
                .collect();
            let at_minutes = p
                .minutes
                .iter()
                .enumerate()
                .map(|(j, &m)| {
                    let points: Vec<Vec<&Checkpoint>> = clusters
                        .iter()
                        .map(|c| c.iter().map(|t| t.at_minutes[j]).collect())
                        .collect();
                    let reached = tables.iter().filter(|t| t.run.at_minutes.len() > j).count();
                    let seeds = three(grid.len() + j);
                    point_stats(&points, j as u64, Some(m), reached, method.infers(), seeds)
                })
                .collect();
            let [sustained, first, minutes] = three(grid.len() + p.minutes.len());
            // The share at the report's last share point (160 signals by default).
            let share_at = report::share_points(config).last().copied().unwrap_or(0);
            let share_j = grid.iter().position(|&n| n == share_at);
            let mut groups: Vec<&str> = Vec::new();
            for t in &tables {
                let g = profile_group(&t.run.profile);
                if !groups.contains(&g) {
                    groups.push(g);
                }
            }
            let by_profile = groups
                .iter()
                .enumerate()
                .map(|(g, &name)| {
                    let [median_seed, share_seed, _] = three(grid.len() + p.minutes.len() + 1 + g);
                    let mine: Vec<Vec<&RunTable>> = clusters
                        .iter()
                        .map(|c| {
                            c.iter()
                                .copied()
                                .filter(|t| profile_group(&t.run.profile) == name)
                                .collect()
                        })
                        .filter(|c: &Vec<&RunTable>| !c.is_empty())
                        .collect();
                    // Its runs' checkpoints at `share_at` (none off the grid: undefined).
                    let at_share: Vec<Vec<&Checkpoint>> = match share_j {
                        Some(j) => {
                            mine.iter().map(|c| c.iter().map(|t| t.at[j]).collect()).collect()
                        }
                        None => Vec::new(),
                    };
                    ProfileGroup {
                        profiles: name.to_string(),
                        runs: mine.iter().map(Vec::len).sum(),
                        sustained_90: median_of(&mine, median_seed, |r| {
                            r.sustained_90.map(|n| n as f64)
                        }),
                        at: share_at,
                        share_at_90: bootstrap(&at_share, share_seed, share_at_90),
                    }
                })
                .collect();
            rows.push(Row {
                method,
                person: person.name().to_string(),
                runs: tables.len(),
                robots: clusters.len(),
                sustained_90: median_of(&clusters, sustained, |r| r.sustained_90.map(|n| n as f64)),
                first_90: median_of(&clusters, first, |r| r.first_90.map(|n| n as f64)),
                minutes_sustained_90: median_of(&clusters, minutes, |r| r.minutes_sustained_90),
                at_signals,
                at_minutes,
                back_after_change: changed.iter().map(|r| r.back_after_change).collect(),
                by_profile,
            });
        }
    }
    rows
}
