//! The `personalise` study: how many of a person's signals does it take to
//! personalise a robot pre-trained for any preference?
//!
//! Per seed a robot is pre-trained with drawn preferences (or taken from an
//! earlier run, `--pretrained DIR`). Then for each learner (`infer` once per
//! way of acting while it learns: Thompson sampling, exploiting the
//! posterior mean; the paper's `a2c` fine-tuning; Deep TAMER), each
//! simulated person (the presets' faults) and each profile (the spec's
//! `paper`, `dislike`, held-out random ones, and `changes-mind`), one person
//! teaches it and the robot is evaluated against the oracle of the person's
//! weights after set numbers of signals. `infer` runs in
//! [`crate::personalise::personalise`] and is evaluated told the posterior
//! mean; `a2c` and `tamer` learn as in `mirl teach`
//! ([`crate::session::simulate`] feeds a simulated person's records to the
//! session's learner) with the robot told the prior's mean, as it knows
//! nothing of the person. Profiles that like nothing are left out: their
//! optimum is to pick nothing, so % of oracle is undefined.

mod report;

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::phase::{Phase, fresh_network, train_phase, write_phase};
use super::shard::{self, Shard};
use super::{ExperimentError, Progress, parallel_map, write_file};
use crate::a2c::LrSchedule;
use crate::checkpoint;
use crate::config::{Config, PretrainTasks};
use crate::eval::PolicyMode;
use crate::field::FieldError;
use crate::infer::Exploration;
use crate::learner::Learner;
use crate::metrics::{MeanCi, mean_ci};
use crate::nn::FusedMlp;
use crate::person::{PersonSpec, SimulatedPerson};
use crate::personalise::{Checkpoint, InferOptions, Judged, Measured, Schedule, personalise};
use crate::session::{SessionError, SessionLearner, SimulatedClock, simulate};
use crate::streams::Stream;
use crate::teacher::BinaryTeacher;

/// The weights the `changes-mind` person switches to (the spec's example).
pub const CHANGED_MIND: [f32; 3] = [0.1, 0.3, 0.6];

/// How a seed's robot was pre-trained.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Pretraining {
    /// The seed.
    pub seed: u64,
    /// Env steps of pre-training (0 when taken from `--pretrained`).
    pub steps: u64,
    /// Its wall-clock seconds (0 when taken from an earlier run).
    pub seconds: f64,
}

/// A learner a person teaches, and how an `infer` robot acts while it learns.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Method {
    /// The learner.
    pub learner: Learner,
    /// `infer`'s exploration (none for the others).
    pub exploration: Option<Exploration>,
}

impl Method {
    /// Its name in tables and figures.
    pub fn label(&self) -> String {
        match (self.learner, self.exploration) {
            (Learner::Infer, Some(Exploration::Thompson)) => "infer, Thompson".into(),
            (Learner::Infer, Some(Exploration::Exploit)) => "infer, exploit the mean".into(),
            (Learner::Infer, None) => "infer".into(),
            (Learner::A2c, _) => "a2c fine-tuning (paper)".into(),
            (Learner::Tamer, _) => "Deep TAMER".into(),
        }
    }
}

impl Method {
    /// Its name in CSV files: `infer-thompson`, `infer-exploit`, `a2c`, `tamer`.
    pub fn slug(&self) -> String {
        match self.exploration {
            Some(e) if self.learner == Learner::Infer => {
                format!("infer-{}", if e == Exploration::Thompson { "thompson" } else { "exploit" })
            }
            _ => self.learner.name().to_string(),
        }
    }
}

/// The study's methods, in the config's order.
fn methods(config: &Config) -> Vec<Method> {
    let p = &config.personalise;
    let mut out = Vec::new();
    for &learner in &p.learners {
        if learner == Learner::Infer {
            out.extend(p.explorations.iter().map(|&e| Method { learner, exploration: Some(e) }));
        } else {
            out.push(Method { learner, exploration: None });
        }
    }
    out
}

/// The people who teach `method`.
fn people(config: &Config, method: Method) -> &[PersonSpec] {
    let p = &config.personalise;
    if method.learner == Learner::Infer { &p.presets } else { &p.fine_tuning_presets }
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
    /// The robot at each signal checkpoint.
    pub checkpoints: Vec<Checkpoint>,
    /// The robot after each of the study's minutes of the person's time.
    pub at_minutes: Vec<Checkpoint>,
    /// Signals until it first reached 90 % of oracle (at checkpoint resolution).
    pub signals_to_90: Option<u64>,
    /// The person's minutes by then.
    pub minutes_to_90: Option<f64>,
    /// For `changes-mind`: signals after the change until it was back at 90 %.
    pub back_after_change: Option<u64>,
}

/// One row of the table: a method and a person over profiles and seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The learner, and how it acted while it learned.
    pub method: Method,
    /// The person.
    pub person: String,
    /// Runs counted (profiles with something liked x seeds, `changes-mind` apart).
    pub runs: usize,
    /// Median signals to 90 % of oracle (none when half never got there).
    pub median_signals_to_90: Option<u64>,
    /// Median minutes of the person's time to 90 % (likewise).
    pub median_minutes_to_90: Option<f64>,
    /// Share of runs at 90 % within 40 signals.
    pub within_40: f64,
    /// Share within 160 signals.
    pub within_160: f64,
    /// Mean % of oracle (as a fraction) at each checkpoint, with its CI.
    pub fraction_at: Vec<(u64, Option<MeanCi>)>,
    /// Mean minutes of the person's time at each checkpoint.
    pub minutes_at: Vec<(u64, Option<f64>)>,
    /// Mean % of oracle (a fraction) after each of the study's minutes.
    pub fraction_at_minutes: Vec<(f64, Option<MeanCi>)>,
    /// Mean total-variation distance of the collected distribution from
    /// the oracle's picks' at each checkpoint.
    pub tv_at: Vec<(u64, Option<MeanCi>)>,
    /// `changes-mind`: signals after the change back to 90 %, per seed.
    pub back_after_change: Vec<Option<u64>>,
}

/// The ceiling of inference: a seed's robot told each person's true
/// weights (what a learner that knew them at once would reach).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Ceiling {
    /// The seed (of the robot).
    pub seed: u64,
    /// % of oracle (a fraction) per profile, `changes-mind` apart, in the
    /// study's order, with the profile's name.
    pub profiles: Vec<(String, Option<f64>)>,
    /// Their mean, with its CI over profiles.
    pub mean: Option<MeanCi>,
}

/// `personalise.json`.
#[derive(Debug, Clone, Serialize)]
pub struct PersonaliseResults {
    /// Always "personalise".
    pub experiment: &'static str,
    /// Each seed's pre-training.
    pub pretraining: Vec<Pretraining>,
    /// Each seed's robot told the truth: the ceiling of every `infer` row.
    pub ceiling: Vec<Ceiling>,
    /// The ceiling over seeds and profiles (mean, CI over all of them).
    pub ceiling_overall: Option<MeanCi>,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// Per exploration and person.
    pub rows: Vec<Row>,
}

#[derive(Debug, Clone)]
struct Job {
    method: Method,
    person: PersonSpec,
    profile: usize,
    seed: u64,
}

/// What one simulated person wants.
#[derive(Debug, Clone)]
struct Profile {
    name: String,
    weights: Vec<f32>,
    /// After this many signals, these weights instead.
    change: Option<(u64, Vec<f32>)>,
}

/// The profiles of seed `seed`.
fn profiles(config: &Config, seed: u64) -> Vec<Profile> {
    let p = &config.personalise;
    let k = config.world.fruit_type_count();
    let profile =
        |name: &str, weights: Vec<f32>, change| Profile { name: name.to_string(), weights, change };
    let mut out = Vec::new();
    if k == 3 {
        out.push(profile("paper", vec![0.6, 0.3, 0.1], None));
        out.push(profile("dislike", vec![0.6, 0.3, -0.5], None));
    }
    for (i, w) in
        crate::profiles::held_out(p.infer.prior, k, p.random_profiles, seed).into_iter().enumerate()
    {
        out.push(profile(&format!("random-{i}"), w, None));
    }
    if k == 3 && p.change_after > 0 {
        let change = Some((p.change_after, CHANGED_MIND.to_vec()));
        out.push(profile("changes-mind", vec![0.6, 0.3, 0.1], change));
    }
    // Nothing liked: nothing to personalise (the optimum picks nothing).
    out.retain(|p| p.weights.iter().any(|&v| v > 0.0));
    out
}

/// Each seed's robot: pre-trained here, or read from `pretrained/seed-<s>/`.
fn robots(
    config: &Config,
    dir: &Path,
    pretrained: Option<&Path>,
    seeds: &[u64],
    progress: &dyn Progress,
) -> Result<Vec<(FusedMlp, Pretraining)>, ExperimentError> {
    if let Some(from) = pretrained {
        return seeds
            .iter()
            .map(|&seed| {
                let path = from.join(format!("seed-{seed}/pretrain.safetensors"));
                let (net, meta) =
                    checkpoint::load(&path, &config.network_shape(), config.a2c.optimizer)?;
                Ok((net, Pretraining { seed, steps: meta.env_steps, seconds: 0.0 }))
            })
            .collect();
    }
    if config.experiment.pretrain_tasks == PretrainTasks::OneHot {
        return Err(FieldError::new(
            "experiment.pretrain_tasks",
            "must be { any-preference = { low = -1.0, high = 1.0 } } for the personalise study \
             (its robot is told the weights), or pass --pretrained DIR",
            "one-hot",
        )
        .into());
    }
    parallel_map(seeds, config.personalise.workers, |&seed| {
        let start = Instant::now();
        let net = fresh_network(config, seed, Phase::Pretrain)?;
        let (net, log) = train_phase(config, net, seed, Phase::Pretrain, progress)?;
        let seconds = start.elapsed().as_secs_f64();
        write_phase(&dir.join(format!("seed-{seed}")), config, &net, &log, seed, Phase::Pretrain)?;
        progress.seed_finished(seed);
        Ok((net, Pretraining { seed, steps: log.env_steps, seconds }))
    })
}

/// Runs the study into `dir`.
pub fn run(
    config: &Config,
    dir: &Path,
    pretrained: Option<&Path>,
    progress: &dyn Progress,
) -> Result<PersonaliseResults, ExperimentError> {
    write_file(&dir.join("config.toml"), config.to_toml())?;
    let records = run_seeds(config, dir, pretrained, &study_seeds(config), progress)?;
    finish(config, dir, records)
}

/// The name of a seed's record in its folder.
pub const RECORD: &str = "personalise-runs.json";

/// What a seed leaves for the report: its robot's pre-training, its
/// ceiling and its runs (in the study's order).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SeedRecord {
    /// The robot's pre-training.
    pub pretraining: Pretraining,
    /// The robot told each profile's weights.
    pub ceiling: Ceiling,
    /// Its runs.
    pub runs: Vec<RunResult>,
}

fn study_seeds(config: &Config) -> Vec<u64> {
    let p = &config.personalise;
    (0..p.seeds as u64).map(|i| p.first_seed + i).collect()
}

/// The study's runs of `seeds`, in its order: method, person, seed, profile.
fn jobs(config: &Config, seeds: &[u64], per_seed: &[Vec<Profile>]) -> Vec<Job> {
    let mut jobs = Vec::new();
    for method in methods(config) {
        for person in people(config, method) {
            for (s, &seed) in seeds.iter().enumerate() {
                for profile in 0..per_seed[s].len() {
                    jobs.push(Job { method, person: person.clone(), profile, seed });
                }
            }
        }
    }
    jobs
}

/// The seeds of shard `shard` of the study.
pub fn shard_seeds(config: &Config, shard: Shard) -> Result<Vec<u64>, ExperimentError> {
    shard.seeds(&study_seeds(config))
}

/// Runs shard `shard` of the study's seeds into `dir`, which the shards
/// share; `mirl report` writes the study's files once all have finished.
pub fn run_shard(
    config: &Config,
    dir: &Path,
    pretrained: Option<&Path>,
    shard: Shard,
    progress: &dyn Progress,
) -> Result<Vec<u64>, ExperimentError> {
    let seeds = shard_seeds(config, shard)?;
    shard::share_config(dir, config, shard)?;
    run_seeds(config, dir, pretrained, &seeds, progress)?;
    Ok(seeds)
}

/// Merges the seeds' records of a personalise run folder into the files
/// one process writes.
pub fn report(dir: &Path) -> Result<(Config, PersonaliseResults), ExperimentError> {
    let config = shard::run_config(dir)?;
    let records = shard::read_records(dir, &study_seeds(&config), RECORD)?;
    let results = finish(&config, dir, records)?;
    Ok((config, results))
}

/// Runs every job of `seeds` and their ceilings; leaves and returns each seed's record.
fn run_seeds(
    config: &Config,
    dir: &Path,
    pretrained: Option<&Path>,
    seeds: &[u64],
    progress: &dyn Progress,
) -> Result<Vec<SeedRecord>, ExperimentError> {
    let p = &config.personalise;
    let robots = robots(config, dir, pretrained, seeds, progress)?;
    let per_seed: Vec<_> = seeds.iter().map(|&s| profiles(config, s)).collect();
    let jobs = jobs(config, seeds, &per_seed);
    let runs = parallel_map(&jobs, p.workers, |job| {
        let s = seeds.iter().position(|&x| x == job.seed).unwrap_or(0);
        let Profile { name, weights, change } = &per_seed[s][job.profile];
        let options = InferOptions {
            infer: p.infer,
            window: p.credit,
            exploration: job.method.exploration.unwrap_or_default(),
            checkpoints: p.checkpoints.clone(),
            minutes: p.minutes.clone(),
            max_steps: p.max_steps,
            eval_episodes: p.eval_episodes,
            eval_copies: config.a2c.copies,
            change_of_mind: change.clone(),
        };
        let person = &job.person;
        let mut net = robots[s].0.clone();
        let measured = match job.method.learner {
            Learner::Infer => {
                personalise(&config.world, &mut net, weights, person.faults(), &options, job.seed)?
            }
            learner => {
                let run = SessionRun { config, learner, weights, person, options: &options };
                run.checkpoints(net, job.seed)?
            }
        };
        let reached = |c: &&Checkpoint| c.fraction.is_some_and(|f| f >= 0.9);
        let after = change.as_ref().map(|(n, _)| *n);
        let Measured { at_signals: checkpoints, at_minutes } = measured;
        let first = checkpoints.iter().find(reached);
        Ok(RunResult {
            method: job.method,
            person: person.name().to_string(),
            profile: name.clone(),
            weights: weights.clone(),
            seed: job.seed,
            signals_to_90: first.map(|c| c.signals),
            minutes_to_90: first.map(|c| c.minutes),
            back_after_change: after.and_then(|n| {
                checkpoints.iter().filter(|c| c.signals > n).find(reached).map(|c| c.signals - n)
            }),
            checkpoints,
            at_minutes,
        })
    })?;
    let ceilings = ceilings(config, &robots, seeds, &per_seed)?;
    let records: Vec<SeedRecord> = robots
        .into_iter()
        .zip(ceilings)
        .map(|((_, pretraining), ceiling)| SeedRecord {
            runs: runs.iter().filter(|r| r.seed == pretraining.seed).cloned().collect(),
            pretraining,
            ceiling,
        })
        .collect();
    for record in &records {
        shard::write_record(dir, record.pretraining.seed, RECORD, record)?;
    }
    Ok(records)
}

/// The study's rows, files and figure from its seeds' records (in seed order).
fn finish(
    config: &Config,
    dir: &Path,
    records: Vec<SeedRecord>,
) -> Result<PersonaliseResults, ExperimentError> {
    let seeds: Vec<u64> = records.iter().map(|r| r.pretraining.seed).collect();
    let per_seed: Vec<_> = seeds.iter().map(|&s| profiles(config, s)).collect();
    let mut ceiling = Vec::with_capacity(records.len());
    let mut pretraining = Vec::with_capacity(records.len());
    let mut own = Vec::with_capacity(records.len());
    for record in records {
        ceiling.push(record.ceiling);
        pretraining.push(record.pretraining);
        own.push(record.runs);
    }
    let job_seeds = jobs(config, &seeds, &per_seed).into_iter().map(|j| j.seed);
    let runs = shard::in_study_order(dir, RECORD, &seeds, own, job_seeds)?;
    let rows = rows(config, &runs);
    let all: Vec<f64> =
        ceiling.iter().flat_map(|c| c.profiles.iter().filter_map(|(_, f)| *f)).collect();
    let results = PersonaliseResults {
        experiment: "personalise",
        ceiling_overall: mean_ci(&all),
        ceiling,
        pretraining,
        runs,
        rows,
    };
    write_file(&dir.join("personalise.json"), serde_json::to_string_pretty(&results)?)?;
    write_file(&dir.join("personalise.md"), report::table(&results, config))?;
    write_file(&dir.join("personalise.csv"), report::curves_csv(&results))?;
    report::figure(&results, &dir.join("fig_personalise.png"), &dir.join("fig_personalise.svg"))?;
    Ok(results)
}

/// Each seed's robot told each profile's true weights, evaluated as the
/// `infer` rows are (sampling, the same evaluation stream and episodes).
fn ceilings(
    config: &Config,
    robots: &[(FusedMlp, Pretraining)],
    seeds: &[u64],
    per_seed: &[Vec<Profile>],
) -> Result<Vec<Ceiling>, ExperimentError> {
    let p = &config.personalise;
    let options = InferOptions {
        infer: p.infer,
        window: p.credit,
        exploration: Exploration::Exploit,
        checkpoints: Vec::new(),
        minutes: Vec::new(),
        max_steps: 0,
        eval_episodes: p.eval_episodes,
        eval_copies: config.a2c.copies,
        change_of_mind: None,
    };
    let jobs: Vec<(usize, usize)> = (0..seeds.len())
        .flat_map(|s| {
            let profiles = &per_seed[s];
            (0..profiles.len()).filter(|&i| profiles[i].change.is_none()).map(move |i| (s, i))
        })
        .collect();
    let fractions = parallel_map(&jobs, p.workers, |&(s, i)| {
        let weights = &per_seed[s][i].weights;
        let judged =
            Judged { world: &config.world, weights, told: weights, mode: PolicyMode::Stochastic };
        let mut net = robots[s].0.clone();
        let checkpoint = judged.checkpoint(&mut net, &options, seeds[s], 0, 0, 0.0)?;
        Ok::<_, ExperimentError>(checkpoint.fraction)
    })?;
    Ok((0..seeds.len())
        .map(|s| {
            let profiles: Vec<(String, Option<f64>)> = jobs
                .iter()
                .zip(&fractions)
                .filter(|((js, _), _)| *js == s)
                .map(|((_, i), f)| (per_seed[s][*i].name.clone(), *f))
                .collect();
            let known: Vec<f64> = profiles.iter().filter_map(|(_, f)| *f).collect();
            Ceiling { seed: seeds[s], mean: mean_ci(&known), profiles }
        })
        .collect())
}

fn rows(config: &Config, runs: &[RunResult]) -> Vec<Row> {
    let p = &config.personalise;
    let mut rows = Vec::new();
    for method in methods(config) {
        for person in people(config, method) {
            let mine: Vec<&RunResult> =
                runs.iter().filter(|r| r.method == method && r.person == person.name()).collect();
            let (changed, plain): (Vec<&RunResult>, Vec<&RunResult>) =
                mine.iter().partition(|r| r.profile == "changes-mind");
            let mut to_90: Vec<u64> =
                plain.iter().map(|r| r.signals_to_90.unwrap_or(u64::MAX)).collect();
            to_90.sort_unstable();
            let within = |n: u64| {
                plain.iter().filter(|r| r.signals_to_90.is_some_and(|s| s <= n)).count() as f64
                    / plain.len().max(1) as f64
            };
            let at = |j: usize| -> Vec<&Checkpoint> {
                plain.iter().filter_map(|r| r.checkpoints.get(j)).collect()
            };
            let mut minutes_to_90: Vec<f64> =
                plain.iter().map(|r| r.minutes_to_90.unwrap_or(f64::INFINITY)).collect();
            minutes_to_90.sort_by(f64::total_cmp);
            let fraction_at_minutes = p
                .minutes
                .iter()
                .enumerate()
                .map(|(j, &m)| {
                    let f: Vec<f64> = plain
                        .iter()
                        .filter_map(|r| r.at_minutes.get(j).and_then(|c| c.fraction))
                        .collect();
                    (m, mean_ci(&f))
                })
                .collect();
            rows.push(Row {
                method,
                person: person.name().to_string(),
                runs: plain.len(),
                median_signals_to_90: to_90
                    .get(to_90.len() / 2)
                    .copied()
                    .filter(|&s| s != u64::MAX),
                median_minutes_to_90: minutes_to_90
                    .get(minutes_to_90.len() / 2)
                    .copied()
                    .filter(|m| m.is_finite()),
                fraction_at_minutes,
                tv_at: p
                    .checkpoints
                    .iter()
                    .enumerate()
                    .map(|(j, &n)| {
                        let tv: Vec<f64> = at(j).iter().filter_map(|c| c.tv_to_oracle).collect();
                        (n, mean_ci(&tv))
                    })
                    .collect(),
                within_40: within(40),
                within_160: within(160),
                fraction_at: p
                    .checkpoints
                    .iter()
                    .enumerate()
                    .map(|(j, &n)| {
                        let f: Vec<f64> = at(j).iter().filter_map(|c| c.fraction).collect();
                        (n, mean_ci(&f))
                    })
                    .collect(),
                minutes_at: p
                    .checkpoints
                    .iter()
                    .enumerate()
                    .map(|(j, &n)| {
                        let m: Vec<f64> = at(j).iter().map(|c| c.minutes).collect();
                        (n, mean_ci(&m).map(|c| c.mean))
                    })
                    .collect(),
                back_after_change: changed.iter().map(|r| r.back_after_change).collect(),
            });
        }
    }
    rows
}

/// A person teaching the `a2c` or `tamer` learner of a live session, as
/// `mirl teach` would run it (the `[session]` settings, the study's credit
/// window, a constant learning rate: a session has no end to decay to), the
/// robot told the prior's mean throughout.
struct SessionRun<'a> {
    config: &'a Config,
    learner: Learner,
    weights: &'a [f32],
    person: &'a PersonSpec,
    options: &'a InferOptions,
}

impl SessionRun<'_> {
    /// The robot at each of the study's checkpoints, from the run seed `seed`
    /// (the person's streams are those of the `infer` runs).
    fn checkpoints(&self, net: FusedMlp, seed: u64) -> Result<Measured, ExperimentError> {
        let p = &self.config.personalise;
        let mut config = self.config.clone();
        config.session.credit = p.credit;
        config.a2c.lr_schedule = LrSchedule::Constant;
        config.tasks.preferences = self.weights.to_vec();
        let prior = p.infer.prior;
        let told = vec![(prior.low + prior.high) / 2.0; config.world.fruit_type_count()];
        let toml = config.to_toml();
        let learner_seed = Stream::InferPosterior.seed(seed);
        let path = Path::new("personalise");
        let mut session = SessionLearner::new(path, config, toml, self.learner, learner_seed, net)?;
        let faults = self.person.faults();
        let judge = BinaryTeacher::new(self.weights, Stream::InferJudge.seed(seed));
        let person = SimulatedPerson::new(judge, faults, Stream::InferFaults.seed(seed))?;
        let clock = SimulatedClock {
            step_seconds: faults.step_seconds,
            max_steps: p.max_steps,
            env_seed: Stream::InferEnv.seed(seed),
            acting_seed: Stream::InferActing.seed(seed),
            keep_records: false,
        };
        let mode = if self.learner == Learner::Tamer {
            PolicyMode::Greedy
        } else {
            PolicyMode::Stochastic
        };
        let world = &self.config.world;
        let mut wants = self.weights.to_vec();
        let measure = |net: &FusedMlp, wants: &[f32], signals: u64, steps: u64| {
            let mut net = net.clone();
            let judged = Judged { world, weights: wants, told: &told, mode };
            judged.checkpoint(&mut net, self.options, seed, signals, steps, faults.step_seconds)
        };
        let mut schedule = Schedule::new(self.options, faults.step_seconds);
        schedule.due(0, 0, |g, s| measure(session.network(), &wants, g, s))?;
        let mut failed = None;
        simulate(&mut session, person, clock, Exploration::Thompson, |learner, point| {
            let mut changed = None;
            if let Some((after, new)) = &self.options.change_of_mind
                && point.signal
                && point.signals == *after
            {
                wants.clone_from(new);
                let judge = BinaryTeacher::new(&wants, Stream::InferJudgeChanged.seed(seed));
                let faults_seed = Stream::InferFaultsChanged.seed(seed);
                changed = Some(SimulatedPerson::new(judge, faults, faults_seed)?);
            }
            let network = learner.network();
            if let Err(e) =
                schedule.due(point.signals, point.steps, |g, s| measure(network, &wants, g, s))
            {
                failed = Some(e);
                return Ok::<_, SessionError>((false, None));
            }
            Ok((schedule.pending(), changed))
        })?;
        match failed {
            Some(e) => Err(e.into()),
            None => Ok(schedule.measured),
        }
    }
}
