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
pub mod taught;

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};

use self::measure::{Estimate, THRESHOLD, bootstrap, quantile};
use super::phase::{Phase, fresh_network, train_phase, write_phase};
use super::shard;
use super::runner::{Experiment, Running};
use super::{ExperimentError, Progress, parallel_map, write_file};
use crate::base::field_error::FieldError;
use crate::base::streams::Stream;
use crate::config::{Config, PretrainTasks, Recipe};
use crate::experiment::personalise::taught::{Checkpoint, Judged, Measured, TaughtRun};
use crate::learn::distill;
use crate::learn::infer::Exploration;
use crate::learn::learner::Learner;
use crate::people::person::PersonSpec;
use crate::robot::Robot;
use crate::robot::eval::PolicyMode;
use crate::session::log::{file_sha256, sha256_hex, short_hash};

/// The weights the `changes-mind` person switches to (the spec's example).
pub const CHANGED_MIND: [f32; 3] = [0.1, 0.3, 0.6];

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

/// Records written before set robots were network robots.
fn network_kind() -> String {
    "network".into()
}

/// How a study's record names a robot's kind.
fn robot_kind(robot: &Robot) -> &'static str {
    match robot {
        Robot::Network(_) => "network",
        Robot::Set(_) => "set",
    }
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

fn run_name(method: &Method, person: &str, profile: &str, seed: u64, repeat: usize) -> String {
    format!("{} / {person} / {profile} / seed {seed} / repeat {repeat}", method.slug())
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
fn profile_group(name: &str) -> &str {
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
    fn fraction(&self) -> Option<f64> {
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

/// What one simulated person wants.
#[derive(Debug, Clone)]
struct Profile {
    /// Its place in the full list (before those liking nothing are left
    /// out): what its streams are derived from.
    index: usize,
    name: String,
    weights: Vec<f32>,
    /// After this many signals, these weights instead.
    change: Option<(u64, Vec<f32>)>,
}

/// Every profile of seed `seed`, those that like nothing included.
fn all_profiles(config: &Config, seed: u64) -> Vec<Profile> {
    let p = &config.personalise;
    let k = config.world.fruit_type_count();
    let mut out = Vec::new();
    let mut add = |name: String, weights: Vec<f32>, change| {
        out.push(Profile { index: out.len(), name, weights, change });
    };
    if k == 3 {
        add("paper".into(), vec![0.6, 0.3, 0.1], None);
        add("dislike".into(), vec![0.6, 0.3, -0.5], None);
    }
    for (i, w) in crate::people::profiles::held_out(p.infer.prior, k, p.random_profiles, seed)
        .into_iter()
        .enumerate()
    {
        add(format!("random-{i}"), w, None);
    }
    let weak = crate::people::profiles::weak_like(p.infer.prior, k, p.weak_like_profiles, seed);
    for (i, w) in weak.into_iter().enumerate() {
        add(format!("weak-{i}"), w, None);
    }
    if k == 3 && p.change_after > 0 {
        let change = Some((p.change_after, CHANGED_MIND.to_vec()));
        add("changes-mind".into(), vec![0.6, 0.3, 0.1], change);
    }
    out
}

/// Whether a profile likes something (else its optimum is to pick nothing).
fn likes_something(p: &Profile) -> bool {
    p.weights.iter().any(|&v| v > 0.0)
}

/// The profiles of seed `seed` the study runs.
fn profiles(config: &Config, seed: u64) -> Vec<Profile> {
    all_profiles(config, seed).into_iter().filter(likes_something).collect()
}

/// A seed's robot, and what it is.
struct SeedRobot {
    robot: Robot,
    pretraining: Pretraining,
    sha256: String,
}

impl SeedRobot {
    /// Seed `seed`'s `robot`, pre-trained on `steps` (env steps or labelled
    /// states) in `seconds` (0: an earlier run's), its file's hash `sha256`;
    /// its record names its kind.
    fn new(robot: Robot, seed: u64, steps: u64, seconds: f64, sha256: String) -> Self {
        let kind = robot_kind(&robot).into();
        Self { robot, pretraining: Pretraining { seed, steps, seconds, robot: kind }, sha256 }
    }
}

/// Each seed's robot: pre-trained here, or read from `pretrained/seed-<s>/`
/// (a network robot or a set robot, by what its file says).
fn robots(
    config: &Config,
    dir: &Path,
    seeds: &[u64],
    progress: &dyn Progress,
) -> Result<Vec<SeedRobot>, ExperimentError> {
    let robots = robots_of(config, dir, seeds, progress)?;
    let fine_tunes = config.personalise.learners.iter().find(|&&l| l != Learner::INFER);
    if let (Some(learner), Some(r)) =
        (fine_tunes, robots.iter().find(|r| matches!(r.robot, Robot::Set(_))))
    {
        return Err(ExperimentError::Read {
            path: config.personalise.pretrained.clone().unwrap_or_default(),
            reason: format!(
                "seed {}'s robot is a set robot, which `{learner}` cannot fine-tune: set \
                 personalise.learners = [\"infer\"] for set robots",
                r.pretraining.seed
            ),
        });
    }
    Ok(robots)
}

fn robots_of(
    config: &Config,
    dir: &Path,
    seeds: &[u64],
    progress: &dyn Progress,
) -> Result<Vec<SeedRobot>, ExperimentError> {
    let sha256 = |path: &Path| {
        file_sha256(path)
            .map_err(|e| ExperimentError::Read { path: path.to_path_buf(), reason: e.to_string() })
    };
    if let Some(from) = &config.personalise.pretrained {
        return seeds
            .iter()
            .map(|&seed| {
                let path = from.join(format!("seed-{seed}/pretrain.safetensors"));
                let sha256 = sha256(&path)?;
                let loaded = Robot::load(&path, &config.network_shape(), config.a2c.optimizer)?;
                let steps = match (&loaded.robot, &loaded.meta) {
                    (Robot::Set(robot), _) => robot.experience,
                    (Robot::Network(_), Some(meta)) => {
                        told_its_weights(&path, &meta.config_toml)?;
                        meta.env_steps
                    }
                    (Robot::Network(_), None) => 0,
                };
                Ok(SeedRobot::new(loaded.robot, seed, steps, 0.0, sha256))
            })
            .collect();
    }
    if config.personalise.recipe == Recipe::Distill {
        return parallel_map(seeds, config.personalise.workers, |&seed| {
            let start = Instant::now();
            let (robot, reports) =
                distill::distill(&config.world, &config.distill, seed, config.to_toml(), |_| {})?;
            let seconds = start.elapsed().as_secs_f64();
            let folder = dir.join(format!("seed-{seed}"));
            let model = folder.join("pretrain.safetensors");
            std::fs::create_dir_all(&folder).map_err(|e| ExperimentError::Read {
                path: folder.clone(),
                reason: format!("cannot create it: {e}"),
            })?;
            robot.save(&model)?;
            write_file(&folder.join("pretrain-rounds.csv"), distill::rounds_csv(&reports))?;
            let sha256 = sha256(&model)?;
            progress.seed_finished(seed);
            let steps = robot.experience;
            Ok(SeedRobot::new(robot.into(), seed, steps, seconds, sha256))
        });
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
        let folder = dir.join(format!("seed-{seed}"));
        write_phase(&folder, config, &net, &log, seed, Phase::Pretrain)?;
        let sha256 = sha256(&folder.join("pretrain.safetensors"))?;
        progress.seed_finished(seed);
        Ok(SeedRobot::new(net.into(), seed, log.env_steps, seconds, sha256))
    })
}

/// Refuses a robot that cannot be told a person's weights (pre-trained on
/// the paper's one-hot tasks): the study would measure nothing it means.
fn told_its_weights(path: &Path, config_toml: &str) -> Result<(), ExperimentError> {
    let trained = Config::from_toml(config_toml, path).map_err(|e| ExperimentError::Read {
        path: path.to_path_buf(),
        reason: format!("its stored config does not load: {e}"),
    })?;
    if trained.experiment.pretrain_tasks == PretrainTasks::OneHot {
        return Err(ExperimentError::Read {
            path: path.to_path_buf(),
            reason: "this robot was pre-trained on the paper's one-hot tasks, so it cannot be \
                     told a person's weights; the personalise study needs robots pre-trained \
                     for any preference (configs/personalise.toml, or configs/universal.toml)"
                .into(),
        });
    }
    Ok(())
}

/// The SHA-256 of a config as its run folder holds it.
pub fn config_sha256(config: &Config) -> String {
    sha256_hex(config.to_toml().as_bytes())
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

/// Each seed's robot told each profile's true weights, evaluated as the
/// `infer` rows are (sampling), on episodes of the robot and profile's own.
fn told_truth(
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

fn told_truth_summary(told: &[ToldTruth], config: &Config) -> ToldTruthSummary {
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

fn finite(v: f64) -> Option<f64> {
    v.is_finite().then_some(v)
}

/// A run's values at each point of the grid (its last carried forward),
/// read once so that the bootstrap's resamples only add.
struct RunTable<'a> {
    run: &'a RunResult,
    /// Per grid point: the checkpoint that stands there.
    at: Vec<&'a Checkpoint>,
    /// Per minute checkpoint: likewise.
    at_minutes: Vec<&'a Checkpoint>,
}

impl<'a> RunTable<'a> {
    fn new(run: &'a RunResult, grid: &[u64], minutes: usize) -> Option<Self> {
        let at: Option<Vec<&Checkpoint>> =
            grid.iter().map(|&n| measure::carried(&run.checkpoints, n)).collect();
        let last = run.at_minutes.last().or(run.checkpoints.last());
        let at_minutes: Option<Vec<&Checkpoint>> =
            (0..minutes).map(|j| run.at_minutes.get(j).or(last)).collect();
        Some(Self { run, at: at?, at_minutes: at_minutes? })
    }
}

/// The share of `sample`'s checkpoints at 90 % of the oracle or more (NaN for none).
fn share_at_90(sample: &[&&Checkpoint]) -> f64 {
    let at = sample.iter().filter(|c| c.fraction().is_some_and(|f| f >= THRESHOLD)).count();
    if sample.is_empty() { f64::NAN } else { at as f64 / sample.len() as f64 }
}

/// Statistics of one checkpoint over `clusters` of runs' values there.
fn point_stats(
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
fn median_of(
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

fn rows(config: &Config, runs: &[RunResult]) -> Vec<Row> {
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

#[cfg(test)]
mod tests {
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
