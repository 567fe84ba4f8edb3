//! The `teachers` study: how much human effort does personalisation cost?
//!
//! Learners {a2c, tamer} x start {pre-trained, scratch} x the fault presets
//! of simulated people, several seeds each. Each run personalises a robot
//! from one simulated person per environment copy (the `binary` teacher
//! with the user's preferences, plus the preset's faults) through TAMER's
//! credit assignment, and reports the env steps and the signals it took to
//! reach a return threshold, its final return and its collected
//! distribution. The pre-trained start is the `paper` experiment's
//! pre-training (its own budget here), once per seed; Deep TAMER keeps the
//! pre-trained hidden layers under a fresh head.

mod report;

use std::path::Path;

use mirl_env::{TaskSet, VecEnv};
use serde::{Deserialize, Serialize};

use super::phase::{Phase, evaluate_on, fresh_network, metrics_csv, train_phase};
use super::runner::{Experiment, Running};
use super::shard;
use super::{ExperimentError, Progress, parallel_map, write_file};
use crate::base::field_error::FieldError;
use crate::base::metrics::{MeanCi, intended_distribution, mean_ci, total_variation};
use crate::base::streams::Stream;
use crate::config::{Config, Start};
use crate::learn::a2c::A2c;
use crate::learn::learner::Learner;
use crate::learn::tamer::DeepTamer;
use crate::learn::train_log::{TrainLog, TrainOptions};
use crate::nn::FusedMlp;
use crate::people::person::PersonSeeds;
use crate::people::watching::FeedbackOptions;
use crate::robot::eval::PolicyMode;

pub use report::table;

/// One run's outcome.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RunResult {
    /// The learner.
    pub learner: Learner,
    /// The start.
    pub start: Start,
    /// The people's preset (or custom name).
    pub preset: String,
    /// The seed.
    pub seed: u64,
    /// First env step at the threshold, if reached.
    pub steps_to_threshold: Option<u64>,
    /// Signals given by then.
    pub signals_to_threshold: Option<u64>,
    /// Signals in the whole run.
    pub signals: u64,
    /// Smoothed return at the end of the run.
    pub final_return: Option<f64>,
    /// Collected distribution of the personalised robot (stochastic).
    pub distribution: Vec<f64>,
    /// Its TV distance to the intended distribution.
    pub tv: f64,
    /// Fruits picked per evaluation episode.
    pub picks_per_episode: f64,
    /// Its mean return as a share of the oracle's on the same episodes.
    pub oracle_fraction: Option<f64>,
    /// Why training stopped early, if it did.
    pub diverged: Option<String>,
}

/// One row of the study's table: a combination over its seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The learner.
    pub learner: Learner,
    /// The start.
    pub start: Start,
    /// The people's preset (or custom name).
    pub preset: String,
    /// Seeds that reached the threshold, of all.
    pub reached: (usize, usize),
    /// Signals to threshold over the seeds that reached it.
    pub signals_to_threshold: Option<MeanCi>,
    /// Steps to threshold over the seeds that reached it.
    pub steps_to_threshold: Option<MeanCi>,
    /// Final smoothed return.
    pub final_return: Option<MeanCi>,
    /// TV distance to the intended distribution.
    pub tv: Option<MeanCi>,
    /// Return as a share of the oracle's.
    pub oracle_fraction: Option<MeanCi>,
    /// Mean collected distribution.
    pub distribution: Vec<f64>,
}

/// `teachers.json`.
#[derive(Debug, Clone, Serialize)]
pub struct TeachersResults {
    /// Always "teachers".
    pub experiment: &'static str,
    /// The threshold return.
    pub threshold_return: f64,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// Per combination.
    pub rows: Vec<Row>,
}

#[derive(Debug, Clone, Copy)]
struct Job {
    learner: Learner,
    start: Start,
    /// Index into `teachers.presets`.
    person: usize,
    seed: u64,
}

fn run_one(
    config: &Config,
    job: Job,
    pretrained: &FusedMlp,
    dir: &Path,
) -> Result<RunResult, ExperimentError> {
    let t = &config.teachers;
    let copies = config.a2c.copies;
    let k = config.world.fruit_type_count();
    let tasks = TaskSet::single(config.tasks.personalisation(&config.world)?, k)?;
    let person = &t.presets[job.person];
    let p = job.person;
    let env_seed = Stream::StudyEnv { person: p }.seed(job.seed);
    let mut env = VecEnv::new(&config.world, tasks, copies, env_seed)?;
    let mut people = (0..copies)
        .map(|copy| {
            let seeds = PersonSeeds {
                judge: Stream::StudyJudge { person: p, copy }.seed(job.seed),
                faults: Stream::StudyFaults { person: p, copy }.seed(job.seed),
                judge_moves: t.judge_moves,
            };
            person.build(&config.tasks.preferences, seeds)
        })
        .collect::<Result<Vec<_>, _>>()?;
    let feedback = FeedbackOptions { window: t.credit, step_seconds: person.faults().step_seconds };
    let options = TrainOptions {
        budget: t.personalise_steps,
        log_every: t.log_every,
        window: t.smoothing_window,
    };
    // Both starts begin personalisation with fresh optimiser state (the
    // learners forget it): only the network differs.
    let mut net = match job.start {
        Start::Pretrained => pretrained.clone(),
        Start::Scratch => fresh_network(config, job.seed, Phase::Baseline)?,
    };
    let learner_seed = Stream::StudyLearner { person: p }.seed(job.seed);
    let (mut net, log): (FusedMlp, TrainLog) = match job.learner {
        Learner::A2C => {
            let mut a2c = A2c::new(config.a2c.clone(), net, learner_seed);
            let log =
                a2c.train_from_people(&mut env, &mut people, feedback, options, &mut |_| {})?;
            (a2c.into_model(), log)
        }
        Learner::TAMER => {
            if job.start == Start::Pretrained {
                let head_seed = Stream::StudyTamerHead { person: p }.seed(job.seed);
                net.reinitialise_actor_head(head_seed, 0.01);
            }
            let mut tamer = DeepTamer::new(t.tamer.clone(), net, learner_seed)?;
            let log = tamer.train(&mut env, &mut people, feedback, options, &mut |_| {})?;
            (tamer.into_network(), log)
        }
        other => {
            // Refused by `TeachersConfig::validate`.
            return Err(FieldError::new("teachers.learners", "a2c or tamer", other).into());
        }
    };
    let name =
        format!("seed-{}/{}-{}-{}.csv", job.seed, job.learner, job.start.name(), person.name());
    write_file(&dir.join(name), metrics_csv(&log))?;
    let mut eval_config = config.clone();
    eval_config.experiment.eval_episodes = t.eval_episodes;
    let eval = evaluate_on(&eval_config, &mut net, job.seed, true, PolicyMode::Stochastic)?;
    let steps = log.curve.steps_to_threshold(t.threshold_return, t.smoothing_window);
    Ok(RunResult {
        learner: job.learner,
        start: job.start,
        preset: person.name().to_string(),
        seed: job.seed,
        steps_to_threshold: steps,
        signals_to_threshold: steps.map(|s| log.signals_at(s)),
        signals: log.signals,
        final_return: log.rows.last().and_then(|r| r.smoothed_return),
        tv: total_variation(&eval.distribution, &intended_distribution(&config.tasks.preferences)),
        distribution: eval.distribution,
        picks_per_episode: eval.picks_per_episode,
        oracle_fraction: eval.oracle.as_ref().and_then(|o| o.fraction),
        diverged: log.diverged,
    })
}

fn ci(values: impl Iterator<Item = Option<f64>>) -> Option<MeanCi> {
    mean_ci(&values.flatten().collect::<Vec<_>>())
}

/// The cost of personalisation (`mirl exp teachers`).
pub struct Teachers;

/// The name of a seed's record in its folder: its runs, in the study's order.
pub const RECORD: &str = "teachers-runs.json";

impl Experiment for Teachers {
    const NAME: &'static str = "teachers";
    const RECORD: &'static str = RECORD;
    type Record = Vec<RunResult>;
    type Results = TeachersResults;

    fn seeds(config: &Config) -> Vec<u64> {
        let t = &config.teachers;
        (0..t.seeds as u64).map(|i| t.first_seed + i).collect()
    }

    fn run_seeds(
        config: &Config,
        dir: &Path,
        seeds: &[u64],
        running: &Running,
    ) -> Result<Vec<Vec<RunResult>>, ExperimentError> {
        run_seeds(config, dir, seeds, running.progress)
    }

    fn finish(
        config: &Config,
        dir: &Path,
        per_seed: Vec<Vec<RunResult>>,
    ) -> Result<TeachersResults, ExperimentError> {
        let seeds = Self::seeds(config);
        let job_seeds = jobs(config, &seeds).into_iter().map(|j| j.seed);
        let runs = shard::in_study_order(dir, RECORD, &seeds, per_seed, job_seeds)?;
        finish(config, dir, runs)
    }
}

/// The study's runs, in its order: learner, start, preset, then seed.
fn jobs(config: &Config, seeds: &[u64]) -> Vec<Job> {
    let t = &config.teachers;
    let mut jobs = Vec::new();
    for &learner in &t.learners {
        for &start in &t.starts {
            for person in 0..t.presets.len() {
                for &seed in seeds {
                    jobs.push(Job { learner, start, person, seed });
                }
            }
        }
    }
    jobs
}

/// Runs every job of `seeds` (pre-training them first), leaving each
/// seed's record (its runs, in the study's order); the records.
fn run_seeds(
    config: &Config,
    dir: &Path,
    seeds: &[u64],
    progress: &dyn Progress,
) -> Result<Vec<Vec<RunResult>>, ExperimentError> {
    let t = &config.teachers;
    let needs_pretraining = t.starts.contains(&Start::Pretrained);
    let mut pre_config = config.clone();
    pre_config.experiment.pretrain_steps = t.pretrain_steps;
    let pretrained: Vec<FusedMlp> = parallel_map(seeds, t.workers, |&seed| {
        let net = fresh_network(config, seed, Phase::Pretrain)?;
        if !needs_pretraining {
            return Ok(net);
        }
        let (net, _) = train_phase(&pre_config, net, seed, Phase::Pretrain, progress)?;
        progress.seed_finished(seed);
        Ok(net)
    })?;
    let jobs = jobs(config, seeds);
    let runs = parallel_map(&jobs, t.workers, |job| {
        let index = seeds.iter().position(|s| *s == job.seed).unwrap_or(0);
        run_one(config, *job, &pretrained[index], dir)
    })?;
    let mut records = Vec::with_capacity(seeds.len());
    for &seed in seeds {
        let own: Vec<RunResult> = runs.iter().filter(|r| r.seed == seed).cloned().collect();
        shard::write_record(dir, seed, RECORD, &own)?;
        records.push(own);
    }
    Ok(records)
}

/// The study's rows, files and figure from its runs (in the study's order).
fn finish(
    config: &Config,
    dir: &Path,
    runs: Vec<RunResult>,
) -> Result<TeachersResults, ExperimentError> {
    let t = &config.teachers;
    let seeds = Teachers::seeds(config);
    let jobs = jobs(config, &seeds);
    let rows = jobs
        .chunks(seeds.len())
        .zip(runs.chunks(seeds.len()))
        .map(|(js, rs)| {
            let j = js[0];
            let picked: Vec<&RunResult> = rs.iter().filter(|r| r.picks_per_episode > 0.0).collect();
            let k = rs.first().map_or(0, |r| r.distribution.len());
            Row {
                learner: j.learner,
                start: j.start,
                preset: t.presets[j.person].name().to_string(),
                reached: (rs.iter().filter(|r| r.steps_to_threshold.is_some()).count(), rs.len()),
                signals_to_threshold: ci(rs
                    .iter()
                    .map(|r| r.signals_to_threshold.map(|v| v as f64))),
                steps_to_threshold: ci(rs.iter().map(|r| r.steps_to_threshold.map(|v| v as f64))),
                final_return: ci(rs.iter().map(|r| r.final_return)),
                tv: ci(picked.iter().map(|r| Some(r.tv))),
                oracle_fraction: ci(rs.iter().map(|r| r.oracle_fraction)),
                distribution: (0..k)
                    .map(|i| {
                        picked.iter().map(|r| r.distribution[i]).sum::<f64>()
                            / picked.len().max(1) as f64
                    })
                    .collect(),
            }
        })
        .collect();
    let results = TeachersResults {
        experiment: "teachers",
        threshold_return: t.threshold_return,
        runs,
        rows,
    };
    write_file(&dir.join("teachers.json"), serde_json::to_string_pretty(&results)?)?;
    write_file(&dir.join("teachers.md"), table(&results, config))?;
    report::figure(&results, &dir.join("fig_signals.png"), &dir.join("fig_signals.svg"))?;
    Ok(results)
}
