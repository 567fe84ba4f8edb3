//! The `personalise` study: how many of a person's signals does it take to
//! personalise a robot pre-trained for any preference?
//!
//! Per seed a robot is pre-trained with drawn preferences (or taken from an
//! earlier run: `pretrained` in the config, `--pretrained DIR`): a network
//! robot by A2C, or with `recipe = "distill"` a set robot taught by the
//! planner ([`crate::learn::distill`]; `infer` alone personalises it). Then for
//! each learner (`infer` once per way of acting while it learns: Thompson
//! sampling, exploiting the posterior mean; the paper's `a2c` fine-tuning;
//! Deep TAMER), each simulated person (the presets' faults), each profile
//! (the spec's `paper`, `dislike`, held-out random ones, and
//! `changes-mind`) and each repeat, one person teaches it and the robot is
//! evaluated against the oracle of the person's weights at every
//! checkpoint of the grid (every signal up to 40, then geometric). Every
//! row learns as in `mirl teach`: [`crate::experiment::personalise::taught::TaughtRun`] feeds a
//! simulated person's records to the session's learner on a scripted
//! clock. `infer` is evaluated told the posterior mean, beside the exact
//! planner told the same mean; `a2c` and `tamer` with the robot told the
//! prior's mean, as it knows nothing of the person.
//!
//! Every run draws from a seed of its own ([`Stream::PersonaliseRun`]: the
//! robot, the learner, the person, the profile and the repeat), so no two
//! runs replay each other. What a row reports is in [`measure`]: ratios of
//! means, signals to 90 % sustained, bootstrap intervals over robots, then
//! runs. Every seed's record names the config, the code and the robot that
//! made it, and the report refuses records that do not match. Profiles
//! that like nothing are left out (their optimum is to pick nothing, so %
//! of oracle is undefined) and named in the report, as is any run whose
//! oracle is not positive.

mod calibration;
pub mod measure;
mod report;
mod robots;
mod rows;
pub mod schema;
pub mod taught;

use robots::{Profile, SeedRobot, all_profiles, config_sha256, likes_something, profiles, robots};
use rows::{rows, told_truth, told_truth_summary};
pub use schema::*;

use std::collections::HashMap;
use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use self::measure::THRESHOLD;
use super::runner::{Experiment, Running};
use super::shard;
use super::{ExperimentError, Progress, parallel_map, write_file};
use crate::base::streams::Stream;
use crate::config::Config;
use crate::experiment::personalise::taught::{Measured, TaughtRun};
use crate::learn::infer::Exploration;
use crate::learn::learner::Learner;
use crate::people::person::PersonSpec;
use crate::session::log::short_hash;

/// The weights the `changes-mind` person switches to (the spec's example).
pub const CHANGED_MIND: [f32; 3] = [0.1, 0.3, 0.6];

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
            (Learner::INFER, Some(Exploration::Thompson)) => "infer, Thompson".into(),
            (Learner::INFER, Some(Exploration::Exploit)) => "infer, exploit the mean".into(),
            (Learner::INFER, Some(Exploration::Optimistic)) => "infer, optimistic".into(),
            (Learner::INFER, None) => "infer".into(),
            (Learner::A2C, _) => "a2c fine-tuning (paper)".into(),
            (Learner::TAMER, _) => "Deep TAMER".into(),
            (learner, _) => learner.name().into(),
        }
    }

    /// Its name in CSV files: `infer-thompson`, `infer-exploit`, `a2c`, `tamer`.
    pub fn slug(&self) -> String {
        match self.exploration {
            Some(e) if self.learner == Learner::INFER => {
                format!("infer-{}", e.name())
            }
            _ => self.learner.name().to_string(),
        }
    }

    /// Whether it has a belief a planner can be told (`infer`).
    pub fn infers(&self) -> bool {
        self.learner == Learner::INFER
    }
}

/// The study's methods, in the config's order.
fn methods(config: &Config) -> Vec<Method> {
    let p = &config.personalise;
    let mut out = Vec::new();
    for &learner in &p.learners {
        if learner == Learner::INFER {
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
    if method.infers() { &p.presets } else { &p.fine_tuning_presets }
}

fn run_name(method: &Method, person: &str, profile: &str, seed: u64, repeat: usize) -> String {
    format!("{} / {person} / {profile} / seed {seed} / repeat {repeat}", method.slug())
}

#[derive(Debug, Clone)]
struct Job {
    method: Method,
    /// Index into the study's methods.
    method_index: usize,
    person: PersonSpec,
    /// Index into the method's people.
    person_index: usize,
    /// Index into the seed's profiles.
    profile: usize,
    seed: u64,
    /// The seed's place in the seeds the jobs were made for.
    seed_index: usize,
    repeat: usize,
}

impl Job {
    /// The seed every draw of this run comes from.
    fn run_seed(&self, profile_index: usize) -> u64 {
        let stream = Stream::PersonaliseRun {
            method: self.method_index,
            person: self.person_index,
            profile: profile_index,
            repeat: self.repeat,
        };
        stream.seed(self.seed)
    }

    fn name(&self, profiles: &[Profile]) -> String {
        let profile = &profiles[self.profile].name;
        run_name(&self.method, self.person.name(), profile, self.seed, self.repeat)
    }
}

/// Personalising by inference (`mirl exp personalise`).
pub struct Personalise;

impl Experiment for Personalise {
    const NAME: &'static str = "personalise";
    const RECORD: &'static str = RECORD;
    type Record = SeedRecord;
    type Results = PersonaliseResults;

    fn seeds(config: &Config) -> Vec<u64> {
        let p = &config.personalise;
        (0..p.seeds as u64).map(|i| p.first_seed + i).collect()
    }

    fn run_seeds(
        config: &Config,
        dir: &Path,
        seeds: &[u64],
        running: &Running,
    ) -> Result<Vec<SeedRecord>, ExperimentError> {
        run_seeds(config, dir, seeds, running.code, running.progress)
    }

    /// Refuses records made by another config or other code, and names
    /// every run it expected and did not find.
    fn finish(
        config: &Config,
        dir: &Path,
        records: Vec<SeedRecord>,
    ) -> Result<PersonaliseResults, ExperimentError> {
        finish(config, dir, records)
    }
}

/// The study's runs of `seeds`, in its order: method, person, seed,
/// profile, repeat.
fn jobs(config: &Config, seeds: &[u64], per_seed: &[Vec<Profile>]) -> Vec<Job> {
    let mut jobs = Vec::new();
    for (method_index, method) in methods(config).into_iter().enumerate() {
        for (person_index, person) in people(config, method).iter().enumerate() {
            for (s, &seed) in seeds.iter().enumerate() {
                for profile in 0..per_seed[s].len() {
                    for repeat in 0..config.personalise.repeats {
                        jobs.push(Job {
                            method,
                            method_index,
                            person: person.clone(),
                            person_index,
                            profile,
                            seed,
                            seed_index: s,
                            repeat,
                        });
                    }
                }
            }
        }
    }
    jobs
}

/// Runs every job of `seeds` and their robots told the truth; leaves and
/// returns each seed's record.
fn run_seeds(
    config: &Config,
    dir: &Path,
    seeds: &[u64],
    code: &str,
    progress: &dyn Progress,
) -> Result<Vec<SeedRecord>, ExperimentError> {
    let p = &config.personalise;
    let robots = robots(config, dir, seeds, progress)?;
    let per_seed: Vec<_> = seeds.iter().map(|&s| profiles(config, s)).collect();
    let jobs = jobs(config, seeds, &per_seed);
    let grid = p.checkpoints.signals();
    let done = std::sync::atomic::AtomicUsize::new(0);
    let runs = parallel_map(&jobs, p.workers, |job| {
        let s = job.seed_index;
        let profile = &per_seed[s][job.profile];
        let run_seed = job.run_seed(profile.index);
        let run = TaughtRun {
            config,
            learner: job.method.learner,
            weights: &profile.weights,
            person: &job.person,
            exploration: job.method.exploration.unwrap_or_default(),
            change_of_mind: profile.change.as_ref(),
        };
        let measured = run.checkpoints(robots[s].robot.clone(), run_seed)?;
        let result = run_result(job, profile, measured, &grid);
        let finished = done.fetch_add(1, std::sync::atomic::Ordering::SeqCst) + 1;
        progress.runs_done(finished, jobs.len());
        Ok(result)
    })?;
    let told = told_truth(config, &robots, seeds, &per_seed)?;
    let config_sha256 = config_sha256(config);
    let records: Vec<SeedRecord> = robots
        .into_iter()
        .zip(told)
        .map(|(robot, told_truth)| SeedRecord {
            provenance: Provenance {
                config_sha256: config_sha256.clone(),
                code: code.to_string(),
                robot_sha256: robot.sha256,
            },
            runs: runs.iter().filter(|r| r.seed == robot.pretraining.seed).cloned().collect(),
            pretraining: robot.pretraining,
            told_truth,
        })
        .collect();
    for record in &records {
        shard::write_record(dir, record.pretraining.seed, RECORD, record)?;
    }
    Ok(records)
}

/// A job's result from what it measured, with its per-run metrics.
fn run_result(job: &Job, profile: &Profile, measured: Measured, grid: &[u64]) -> RunResult {
    let Measured { at_signals: checkpoints, at_minutes } = measured;
    let sustained_90 = measure::sustained_from(&checkpoints, grid, THRESHOLD);
    let minutes_sustained_90 =
        sustained_90.and_then(|n| checkpoints.iter().find(|c| c.signals == n)).map(|c| c.minutes);
    let back_after_change = profile.change.as_ref().and_then(|(after, _)| {
        let later: Vec<u64> = grid.iter().copied().filter(|n| n > after).collect();
        measure::sustained_from(&checkpoints, &later, THRESHOLD).map(|n| n - after)
    });
    RunResult {
        method: job.method,
        person: job.person.name().to_string(),
        profile: profile.name.clone(),
        weights: profile.weights.clone(),
        seed: job.seed,
        repeat: job.repeat,
        first_90: measure::first_crossing(&checkpoints, THRESHOLD),
        sustained_90,
        minutes_sustained_90,
        back_after_change,
        checkpoints,
        at_minutes,
    }
}

/// Checks that every record was made by `config` (whose hash is
/// `expected_config`) and by one code, and puts their runs in the study's
/// order, naming every run expected and not found.
fn merge(
    config: &Config,
    expected_config: &str,
    dir: &Path,
    seeds: &[u64],
    records: &mut [SeedRecord],
) -> Result<Vec<RunResult>, ExperimentError> {
    let mut code: Option<(u64, &str)> = None;
    for record in records.iter() {
        let seed = record.pretraining.seed;
        let path = shard::record_path(dir, seed, RECORD);
        if record.provenance.config_sha256 != expected_config {
            return Err(ExperimentError::Provenance {
                path,
                problem: format!(
                    "was made by the config with sha256 {}, but the run folder's config.toml \
                     has sha256 {}: the records of two configs cannot be merged; run that \
                     seed again with this config, or report it from its own run folder",
                    short_hash(&record.provenance.config_sha256),
                    short_hash(expected_config)
                ),
            });
        }
        match code {
            Some((first, theirs)) if theirs != record.provenance.code => {
                return Err(ExperimentError::Provenance {
                    path,
                    problem: format!(
                        "was made by code {:?}, but seed {first}'s record by {theirs:?}: \
                         every seed of a study must run the same build; run the seeds again \
                         with one build",
                        record.provenance.code
                    ),
                });
            }
            None => code = Some((seed, &record.provenance.code)),
            _ => {}
        }
    }
    let per_seed: Vec<Vec<Profile>> = seeds.iter().map(|&s| profiles(config, s)).collect();
    let mut found: HashMap<String, RunResult> = HashMap::new();
    for record in records.iter_mut() {
        for run in std::mem::take(&mut record.runs) {
            found.insert(run.name(), run);
        }
    }
    let mut missing = Vec::new();
    let mut runs = Vec::new();
    for job in jobs(config, seeds, &per_seed) {
        let s = job.seed_index;
        let name = job.name(&per_seed[s]);
        match found.remove(&name) {
            Some(run) => runs.push(run),
            None => missing.push(name),
        }
    }
    if !missing.is_empty() {
        return Err(ExperimentError::MissingRuns { dir: dir.to_path_buf(), runs: missing });
    }
    if let Some(extra) = found.keys().min() {
        return Err(ExperimentError::Provenance {
            path: dir.to_path_buf(),
            problem: format!(
                "holds the run {extra:?}, which this config does not ask for ({} such runs)",
                found.len()
            ),
        });
    }
    Ok(runs)
}

/// The study's rows, files and figure from its seeds' records (in seed order).
fn finish(
    config: &Config,
    dir: &Path,
    mut records: Vec<SeedRecord>,
) -> Result<PersonaliseResults, ExperimentError> {
    let seeds: Vec<u64> = records.iter().map(|r| r.pretraining.seed).collect();
    let config_hash = config_sha256(config);
    let runs = merge(config, &config_hash, dir, &seeds, &mut records)?;
    let mut left_out: Vec<LeftOut> = seeds
        .iter()
        .flat_map(|&seed| {
            all_profiles(config, seed).into_iter().filter(|p| !likes_something(p)).map(move |p| {
                LeftOut {
                    what: format!("profile {} of seed {seed} {:?}", p.name, p.weights),
                    why: "likes nothing: its optimum is to pick nothing, so % of oracle is \
                          undefined"
                        .into(),
                }
            })
        })
        .collect();
    left_out.extend(runs.iter().filter(|r| !r.defined()).map(|r| LeftOut {
        what: r.name(),
        why: "the oracle's mean return is not positive (or not planned) at a checkpoint".into(),
    }));
    let rows = rows(config, &runs);
    let estimated: Vec<(Method, String)> =
        rows.iter().filter(|r| r.method.infers()).map(|r| (r.method, r.person.clone())).collect();
    let calibration =
        calibration::calibrations(&runs, &estimated, &seeds, config.personalise.first_seed);
    let told_truth: Vec<ToldTruth> = records.iter().map(|r| r.told_truth.clone()).collect();
    let results = PersonaliseResults {
        experiment: "personalise",
        provenance: ExperimentProvenance {
            config_sha256: config_hash,
            code: records.first().map(|r| r.provenance.code.clone()).unwrap_or_default(),
            robots: records
                .iter()
                .map(|r| (r.pretraining.seed, r.provenance.robot_sha256.clone()))
                .collect(),
            pretrained: config.personalise.pretrained.clone(),
        },
        told_truth_overall: told_truth_summary(&told_truth, config),
        told_truth,
        pretraining: records.into_iter().map(|r| r.pretraining).collect(),
        left_out,
        runs,
        rows,
        calibration,
    };
    write_file(&dir.join("personalise.json"), serde_json::to_string_pretty(&results)?)?;
    write_file(&dir.join("personalise.md"), report::table(&results, config))?;
    write_file(&dir.join("personalise.csv"), report::curves_csv(&results))?;
    write_file(&dir.join("personalise-runs.csv"), report::runs_csv(&results))?;
    report::figure(&results, &dir.join("fig_personalise.png"), &dir.join("fig_personalise.svg"))?;
    if !results.calibration.is_empty() {
        write_file(&dir.join("stop-estimate.csv"), calibration::csv(&results.runs))?;
        calibration::figure(
            &results.runs,
            &dir.join("fig_stop_estimate.png"),
            &dir.join("fig_stop_estimate.svg"),
        )?;
    }
    Ok(results)
}

#[cfg(test)]
mod tests {
    use super::robots::*;

    use super::*;
    use crate::config::Checkpoints;
    use crate::learn::infer::InferConfig;
    use crate::nn::{FusedMlp, OptimizerConfig};
    use crate::people::person::Preset;

    #[test]
    fn profiles_are_grouped_by_kind_and_weak_like_ones_are_drawn_when_asked() {
        assert_eq!(profile_group("random-12"), "random");
        assert_eq!(profile_group("weak-0"), "weak-like");
        assert_eq!(profile_group("paper"), "paper");
        assert_eq!(profile_group("changes-mind"), "changes-mind");
        let mut config = Config::default();
        config.personalise.random_profiles = 2;
        config.personalise.weak_like_profiles = 3;
        let names: Vec<String> = all_profiles(&config, 0).into_iter().map(|p| p.name).collect();
        assert_eq!(
            names,
            [
                "paper",
                "dislike",
                "random-0",
                "random-1",
                "weak-0",
                "weak-1",
                "weak-2",
                "changes-mind"
            ]
        );
        let weak: Vec<Profile> =
            all_profiles(&config, 0).into_iter().filter(|p| p.name.starts_with("weak")).collect();
        assert!(weak.iter().all(|p| crate::people::profiles::likes_a_little(&p.weights)));
        // Without them, the profiles are those of before (the same names, the same draws).
        config.personalise.weak_like_profiles = 0;
        let before: Vec<String> = all_profiles(&config, 0).into_iter().map(|p| p.name).collect();
        assert_eq!(before, ["paper", "dislike", "random-0", "random-1", "changes-mind"]);
    }

    #[test]
    fn two_profiles_a_person_approves_alike_get_runs_of_their_own() {
        // (1, 0.5, -1) and (0.8, 0.4, -0.2): the binary teacher approves a
        // strawberry always, an apple half the time, a blueberry never, for
        // both. Seeded by the robot alone (as before issue 23), their runs
        // are one run twice; seeded by their own streams, they differ.
        let mut config = crate::experiment::personalise::taught::tests::tiny_config();
        let net = FusedMlp::new(config.network_shape(), OptimizerConfig::default(), 3).unwrap();
        let study = &mut config.personalise;
        study.infer = InferConfig { particles: 256, ..InferConfig::default() };
        study.checkpoints = Checkpoints::List((0..=12).collect());
        study.minutes = Vec::new();
        study.max_steps = 20_000;
        study.eval_episodes = 8;
        config.a2c.copies = 4;
        let (a, b) = ([1.0f32, 0.5, -1.0], [0.8f32, 0.4, -0.2]);
        for k in 0..3 {
            let p = |w: &[f32]| crate::learn::infer::approval_probability(w, k);
            assert!((p(&a) - p(&b)).abs() < 1e-6);
        }
        let person = PersonSpec::Preset(Preset::Attentive);
        let run = |w: &[f32], seed: u64| {
            let run = TaughtRun {
                config: &config,
                learner: Learner::INFER,
                weights: w,
                person: &person,
                exploration: Exploration::Thompson,
                change_of_mind: None,
            };
            let measured = run.checkpoints(net.clone(), seed).unwrap();
            // What the person and the posterior did: when each signal came, what it believed.
            let trace: Vec<(u64, Vec<f64>)> =
                measured.at_signals.iter().map(|c| (c.steps, c.believed.clone())).collect();
            assert_eq!(trace.len(), 13);
            trace
        };
        let robot = 4;
        assert_eq!(run(&a, robot), run(&b, robot), "the old seeding replays one run");
        let job = |profile| Job {
            method: Method { learner: Learner::INFER, exploration: Some(Exploration::Thompson) },
            method_index: 0,
            person: PersonSpec::Preset(Preset::Attentive),
            person_index: 1,
            profile,
            seed: robot,
            seed_index: 0,
            repeat: 0,
        };
        let (first, second) = (job(0).run_seed(2), job(1).run_seed(3));
        assert_ne!(first, second);
        assert_ne!(run(&a, first), run(&b, second));
        // A repeat is a run of its own too.
        let again = Job { repeat: 1, ..job(0) }.run_seed(2);
        assert_ne!(run(&a, first), run(&a, again));
    }
}
