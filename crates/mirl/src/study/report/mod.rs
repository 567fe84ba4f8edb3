//! From a study's folder to its results (`mirl study report DIR`): what
//! each participant said they wanted, how close their personalised robot
//! came to it as they taught, and how the conditions compare.
//!
//! A participant's robot is rebuilt from their feedback log (the session
//! is its log: replay gives its checkpoint bit for bit) at each report
//! point: after n signals it is the robot as it was just before their
//! (n + 1)-th signal, so everything it learnt from the first n, and from
//! nothing after, by then; "end" is the robot the session saved. Each is
//! scored as `mirl eval --weights` scores a personalised robot: told what
//! it believed (an `infer` robot its posterior mean; the fine-tuners the
//! config's task), its returns counted by the participant's stated weights
//! (at the end if they gave them, else before), against the oracle on the
//! same episodes.
//!
//! Nobody is dropped: a participant who never consented, never started,
//! left during the session or has a damaged file is a row saying so, and
//! only the rows with a score enter a condition's means.

mod stats;
pub mod twin;
mod write;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use serde::Serialize;

use crate::base::streams::Stream;
use crate::config::Config;
use crate::experiment::ExperimentError;
use crate::experiment::personalise::measure::{Estimate, bootstrap};
use crate::robot::Robot;
use crate::robot::eval::PolicyMode;
use crate::session::log::{FeedbackLog, Record};
use crate::session::{SessionLearner, logged_model};
use crate::study::folder::{DelayReport, Stage, StatedRecord, StudyProgress};

pub use stats::{hedges_g, participants_for, permutation_p, power_curve, rank_correlation};
pub use write::write_report;

/// How the report is made.
#[derive(Debug, Clone)]
pub struct ReportOptions {
    /// Signals after which each robot is scored (and at the end).
    pub at: Vec<u64>,
    /// Evaluation episodes a score (none: as `mirl eval` has it, the
    /// config's `eval_episodes` for a network, 20 for a set robot).
    pub episodes: Option<usize>,
    /// Seed of the evaluation episodes (`mirl eval --seed`).
    pub seed: u64,
    /// Permutations of the test between two conditions.
    pub permutations: usize,
}

impl Default for ReportOptions {
    fn default() -> Self {
        Self { at: vec![0, 10, 20, 40, 80], episodes: None, seed: 0, permutations: 10_000 }
    }
}

/// Episodes `mirl eval` scores a set robot on by default.
pub const SET_ROBOT_EPISODES: usize = 20;

/// Where a participant got to, in words for the table.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// Answered the questionnaire (or the study has none and they finished).
    Finished,
    /// Finished teaching; has not answered the questionnaire.
    NoAnswers,
    /// Left during the session (their log is scored as far as it went).
    LeftDuringSession,
    /// Agreed, never started the robot.
    NeverStarted,
    /// Never agreed (or never opened their link).
    NeverConsented,
    /// A file of theirs does not read (named): what could be read is reported.
    Damaged(String),
}

impl Outcome {
    /// In words.
    pub fn words(&self) -> String {
        match self {
            Outcome::Finished => "finished".into(),
            Outcome::NoAnswers => "finished teaching, no answers".into(),
            Outcome::LeftDuringSession => "left during the session".into(),
            Outcome::NeverStarted => "consented, never started".into(),
            Outcome::NeverConsented => "never consented".into(),
            Outcome::Damaged(why) => format!("damaged: {why}"),
        }
    }
}

/// A robot's score at one report point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Point {
    /// After this many signals (none: at the end).
    pub signals: Option<u64>,
    /// % of the oracle (a fraction) under the stated weights; none when the
    /// participant never gave that many signals, or stated nothing, or
    /// the weights like nothing (no oracle to be a share of).
    pub fraction: Option<f64>,
}

/// One participant's results.
#[derive(Debug, Clone, Serialize)]
pub struct ParticipantResult {
    pub id: String,
    pub condition: Option<String>,
    pub stage: Stage,
    pub outcome: Outcome,
    pub learner: Option<String>,
    pub signals: u64,
    pub steps: u64,
    pub minutes: f64,
    pub signals_per_minute: Option<f64>,
    /// The page's frame round trip and display delay, medians, ms.
    pub round_trip_ms: Option<f64>,
    pub display_ms: Option<f64>,
    pub fruit_types: Vec<String>,
    pub stated_before: Option<Vec<f32>>,
    pub stated_after: Option<Vec<f32>>,
    /// Which stated weights score the robot: `after`, `before` or none.
    pub scored_by: Option<String>,
    pub points: Vec<Point>,
    /// An `infer` robot's posterior mean at the end.
    pub inferred: Option<Vec<f64>>,
    /// Spearman's rank correlation of the inferred and the scored weights
    /// (ties by average ranks; none when either has one value only).
    pub rank_correlation: Option<f64>,
    /// Types stated liked or disliked (not 0) on whose sign the inferred
    /// weights agree, of those.
    pub signs_agree: Option<(usize, usize)>,
    /// Those types (stated liked or disliked) on whose sign they disagree.
    pub signs_disagree: Vec<String>,
    pub answers: BTreeMap<String, String>,
}

impl ParticipantResult {
    /// The score at the end.
    pub fn end(&self) -> Option<f64> {
        self.points.iter().find(|p| p.signals.is_none()).and_then(|p| p.fraction)
    }
}

/// A condition's summary.
#[derive(Debug, Clone, Serialize)]
pub struct ConditionSummary {
    pub name: String,
    /// Participants assigned it.
    pub participants: usize,
    /// Of them, with a score at the end.
    pub scored: usize,
    /// Mean % of the oracle at each report point, with its 95 % bootstrap
    /// interval over participants (those who reached the point).
    pub at: Vec<(Option<u64>, Estimate, usize)>,
    pub signals: Estimate,
    pub minutes: Estimate,
    pub rank_correlation: Estimate,
}

/// Two conditions' final % of oracle, compared.
#[derive(Debug, Clone, Serialize)]
pub struct Comparison {
    pub a: String,
    pub b: String,
    /// Mean of a minus mean of b.
    pub difference: f64,
    /// Two-sided permutation test of the difference.
    pub p: f64,
    pub permutations: usize,
    /// Hedges' g (a minus b).
    pub hedges_g: Option<f64>,
}

/// The whole report.
#[derive(Debug, Clone, Serialize)]
pub struct StudyReport {
    pub dir: PathBuf,
    pub options_at: Vec<u64>,
    pub participants: Vec<ParticipantResult>,
    pub conditions: Vec<ConditionSummary>,
    pub comparisons: Vec<Comparison>,
    /// Question ids, in the order first seen.
    pub questions: Vec<String>,
}

/// The participants' folders of the study in `dir`: one per participant
/// `participants.json` lists (a participant who never opened their link
/// has none yet, and is still reported), then any other folder under
/// `dir/participants`, by name.
pub fn participant_folders(dir: &Path) -> Result<Vec<PathBuf>, ExperimentError> {
    let root = dir.join("participants");
    let registry = dir.join("participants.json");
    let listed: Vec<String> = match std::fs::read_to_string(&registry) {
        Ok(text) => {
            let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| {
                ExperimentError::Read { path: registry.clone(), reason: e.to_string() }
            })?;
            value["participants"]
                .as_array()
                .map(|ps| ps.iter().filter_map(|p| p["id"].as_str().map(String::from)).collect())
                .unwrap_or_default()
        }
        Err(_) => Vec::new(),
    };
    let mut folders: Vec<PathBuf> = listed.iter().map(|id| root.join(id)).collect();
    let found = match std::fs::read_dir(&root) {
        Ok(read) => read.filter_map(Result::ok).map(|e| e.path()).filter(|p| p.is_dir()).collect(),
        Err(_) if !listed.is_empty() => Vec::new(),
        Err(e) => {
            return Err(ExperimentError::Read {
                path: root,
                reason: format!("{e} (is {} a folder `mirl serve --out` made?)", dir.display()),
            });
        }
    };
    let mut others: Vec<PathBuf> = found.into_iter().filter(|p| !folders.contains(p)).collect();
    others.sort();
    folders.extend(others);
    Ok(folders)
}

/// The participants of the study in `dir` (for a progress bar's length).
pub fn participant_count(dir: &Path) -> Result<usize, ExperimentError> {
    participant_folders(dir).map(|f| f.len())
}

/// Reads the study in `dir` and makes its report (nothing is written: see
/// [`write_report`]). `progress` is told each participant as they are done.
pub fn analyse(
    dir: &Path,
    options: &ReportOptions,
    progress: &dyn Fn(&str),
) -> Result<StudyReport, ExperimentError> {
    let mut participants = Vec::new();
    for folder in participant_folders(dir)? {
        let result = participant(&folder, options);
        progress(&result.id);
        participants.push(result);
    }
    let mut questions: Vec<String> = Vec::new();
    for p in &participants {
        for q in p.answers.keys() {
            if !questions.contains(q) {
                questions.push(q.clone());
            }
        }
    }
    let mut names: Vec<String> = Vec::new();
    for p in &participants {
        if let Some(c) = &p.condition
            && !names.contains(c)
        {
            names.push(c.clone());
        }
    }
    let conditions: Vec<ConditionSummary> =
        names.iter().enumerate().map(|(i, n)| summarise(i, n, &participants)).collect();
    let mut comparisons = Vec::new();
    let mut pair = 0;
    for (i, a) in names.iter().enumerate() {
        for b in &names[i + 1..] {
            let finals = |name: &str| -> Vec<f64> {
                participants
                    .iter()
                    .filter(|p| p.condition.as_deref() == Some(name))
                    .filter_map(ParticipantResult::end)
                    .collect()
            };
            let (xa, xb) = (finals(a), finals(b));
            if xa.is_empty() || xb.is_empty() {
                continue;
            }
            let seed = Stream::StudyReportPermutation { pair }.seed(options.seed);
            pair += 1;
            comparisons.push(Comparison {
                a: a.clone(),
                b: b.clone(),
                difference: stats::mean(&xa) - stats::mean(&xb),
                p: permutation_p(&xa, &xb, options.permutations, seed),
                permutations: options.permutations,
                hedges_g: hedges_g(&xa, &xb),
            });
        }
    }
    Ok(StudyReport {
        dir: dir.to_path_buf(),
        options_at: options.at.clone(),
        participants,
        conditions,
        comparisons,
        questions,
    })
}

/// Condition `index` named `name`: its participants' means.
fn summarise(index: usize, name: &str, all: &[ParticipantResult]) -> ConditionSummary {
    let mine: Vec<&ParticipantResult> =
        all.iter().filter(|p| p.condition.as_deref() == Some(name)).collect();
    let seed =
        |statistic: usize| Stream::StudyReportBootstrap { condition: index, statistic }.seed(0);
    let mean_of = |values: Vec<f64>, statistic: usize| -> (Estimate, usize) {
        let n = values.len();
        let clusters: Vec<Vec<f64>> = values.into_iter().map(|v| vec![v]).collect();
        let e = bootstrap(&clusters, seed(statistic), |xs| {
            if xs.is_empty() { f64::NAN } else { xs.iter().copied().sum::<f64>() / xs.len() as f64 }
        });
        (e, n)
    };
    let points: Vec<Option<u64>> =
        mine.first().map(|p| p.points.iter().map(|q| q.signals).collect()).unwrap_or_default();
    let at = points
        .iter()
        .enumerate()
        .map(|(j, &signals)| {
            let values = mine
                .iter()
                .filter_map(|p| p.points.iter().find(|q| q.signals == signals)?.fraction)
                .collect();
            let (e, n) = mean_of(values, j);
            (signals, e, n)
        })
        .collect();
    let base = points.len();
    let started: Vec<&&ParticipantResult> = mine.iter().filter(|p| p.steps > 0).collect();
    ConditionSummary {
        name: name.to_string(),
        participants: mine.len(),
        scored: mine.iter().filter(|p| p.end().is_some()).count(),
        at,
        signals: mean_of(started.iter().map(|p| p.signals as f64).collect(), base).0,
        minutes: mean_of(started.iter().map(|p| p.minutes).collect(), base + 1).0,
        rank_correlation: mean_of(
            mine.iter().filter_map(|p| p.rank_correlation).collect(),
            base + 2,
        )
        .0,
    }
}

/// One participant's folder, read and scored; what fails is named in its
/// outcome, never raised.
fn participant(folder: &Path, options: &ReportOptions) -> ParticipantResult {
    let id = folder.file_name().map_or_else(String::new, |n| n.to_string_lossy().into_owned());
    let mut damaged: Vec<String> = Vec::new();
    let progress = StudyProgress::read(folder).unwrap_or_else(|e| {
        damaged.push(e.to_string());
        StudyProgress::at(Stage::Consent)
    });
    let stated = StatedRecord::read(folder).unwrap_or_else(|e| {
        damaged.push(e.to_string());
        None
    });
    let delays = DelayReport::read(folder).unwrap_or_else(|e| {
        damaged.push(e.to_string());
        None
    });
    let answers: BTreeMap<String, String> =
        match std::fs::read_to_string(folder.join("answers.json")) {
            Ok(text) => serde_json::from_str(&text).unwrap_or_else(|e| {
                damaged
                    .push(format!("{} does not read: {e}", folder.join("answers.json").display()));
                BTreeMap::new()
            }),
            Err(_) => BTreeMap::new(),
        };
    let before = stated.as_ref().and_then(|s| s.before.as_ref()).map(|s| s.weights.clone());
    let after = stated.as_ref().and_then(|s| s.after.as_ref()).map(|s| s.weights.clone());
    let (scored_by, weights) = match (&after, &before) {
        (Some(w), _) => (Some("after".to_string()), Some(w.clone())),
        (None, Some(w)) => (Some("before".to_string()), Some(w.clone())),
        _ => (None, None),
    };
    let mut result = ParticipantResult {
        id,
        condition: progress.condition_name.clone(),
        stage: progress.stage,
        outcome: Outcome::NeverConsented,
        learner: None,
        signals: 0,
        steps: 0,
        minutes: progress.used_seconds / 60.0,
        signals_per_minute: None,
        round_trip_ms: delays.as_ref().and_then(|d| d.round_trip.as_ref()).map(|s| s.median_ms),
        display_ms: delays.as_ref().and_then(|d| d.display.as_ref()).map(|s| s.median_ms),
        fruit_types: stated.as_ref().map(|s| s.fruit_types.clone()).unwrap_or_default(),
        stated_before: before,
        stated_after: after,
        scored_by,
        points: Vec::new(),
        inferred: None,
        rank_correlation: None,
        signs_agree: None,
        signs_disagree: Vec::new(),
        answers,
    };
    let log = folder.join("feedback.jsonl");
    if log.exists()
        && let Err(e) = score(&log, weights.as_deref(), options, &mut result)
    {
        damaged.push(e.to_string());
    }
    if result.minutes > 0.0 {
        result.signals_per_minute = Some(result.signals as f64 / result.minutes);
    }
    result.outcome = match (damaged.first(), progress.stage) {
        (Some(why), _) => Outcome::Damaged(why.clone()),
        (None, Stage::Done) => Outcome::Finished,
        (None, Stage::Questionnaire) => Outcome::NoAnswers,
        (None, Stage::Session) => Outcome::LeftDuringSession,
        (None, Stage::Instructions) => Outcome::NeverStarted,
        (None, Stage::Consent) => Outcome::NeverConsented,
    };
    result
}

/// Replays the log at `path`, scoring its robot at each report point under
/// `weights` (none: nothing to score by; the counts are still read).
fn score(
    path: &Path,
    weights: Option<&[f32]>,
    options: &ReportOptions,
    result: &mut ParticipantResult,
) -> Result<(), ExperimentError> {
    let log = FeedbackLog::load(path).map_err(crate::session::SessionError::from)?;
    let robot = logged_model(path, &log, None)?;
    let mut session = SessionLearner::from_header(path, &log.header, robot, None)?;
    result.learner = Some(session.kind_name().to_string());
    if result.fruit_types.is_empty() {
        result.fruit_types = session.config().world.fruit_types.clone();
    }
    let mut at: Vec<u64> = options.at.clone();
    at.sort_unstable();
    at.dedup();
    // (signals, robot, told) at each point reached, then the end.
    let mut snapshots: Vec<(Option<u64>, Robot, Vec<f32>)> = Vec::new();
    let mut next = 0;
    // The robot at each point due now: `at[next..]` that equal the signals so far.
    let mut due = |session: &SessionLearner, next: &mut usize| -> Result<(), ExperimentError> {
        while *next < at.len() && at[*next] == session.stats().signals() {
            let (robot, told) = snapshot(session)?;
            snapshots.push((Some(at[*next]), robot, told));
            *next += 1;
        }
        Ok(())
    };
    for record in &log.records {
        if matches!(record, Record::Signal { .. }) {
            due(&session, &mut next)?;
        }
        session.feed(record)?;
    }
    due(&session, &mut next)?;
    let total = session.stats().signals();
    let (robot, told) = snapshot(&session)?;
    snapshots.push((None, robot, told));
    result.signals = total;
    result.steps = session.stats().steps;
    let config = session.config().clone();
    let k = config.world.fruit_type_count();
    if let Some(belief) = session.belief() {
        result.inferred = Some(belief.mean());
    }
    let Some(weights) = weights.filter(|w| w.len() == k) else {
        result.points = at
            .iter()
            .map(|&s| Point { signals: Some(s), fraction: None })
            .chain([Point { signals: None, fraction: None }])
            .collect();
        return Ok(());
    };
    if let Some(inferred) = &result.inferred {
        let stated: Vec<f64> = weights.iter().map(|&w| f64::from(w)).collect();
        result.rank_correlation = rank_correlation(inferred, &stated);
        let (agree, disagree) = signs(inferred, &stated, &result.fruit_types);
        result.signs_agree = Some(agree);
        result.signs_disagree = disagree;
    }
    let mut points = Vec::new();
    for &s in &at {
        let fraction = match snapshots.iter_mut().find(|(n, ..)| *n == Some(s)) {
            Some((_, robot, told)) => score_told(robot, &config, told, weights, options)?,
            None => None,
        };
        points.push(Point { signals: Some(s), fraction });
    }
    if let Some((_, robot, told)) = snapshots.iter_mut().find(|(n, ..)| n.is_none()) {
        let fraction = score_told(robot, &config, told, weights, options)?;
        points.push(Point { signals: None, fraction });
    }
    result.points = points;
    Ok(())
}

/// Of the types `stated` liked or disliked (not 0): on how many the sign
/// of `inferred` agrees, of how many, and the names (from `fruit_types`,
/// else the index) of those on which it does not.
fn signs(
    inferred: &[f64],
    stated: &[f64],
    fruit_types: &[String],
) -> ((usize, usize), Vec<String>) {
    let signed: Vec<(usize, f64, f64)> = inferred
        .iter()
        .zip(stated)
        .enumerate()
        .filter(|(_, (_, s))| **s != 0.0)
        .map(|(k, (i, s))| (k, *i, *s))
        .collect();
    let disagree: Vec<String> = signed
        .iter()
        .filter(|(_, i, s)| (*i > 0.0) != (*s > 0.0))
        .map(|(k, ..)| fruit_types.get(*k).cloned().unwrap_or_else(|| k.to_string()))
        .collect();
    ((signed.len() - disagree.len(), signed.len()), disagree)
}

/// The session's robot now and what it is told: an `infer` robot its
/// posterior mean, the others the config's task.
fn snapshot(session: &SessionLearner) -> Result<(Robot, Vec<f32>), ExperimentError> {
    let told = match session.belief() {
        Some(belief) => belief.mean().iter().map(|&w| w as f32).collect(),
        None => session.config().tasks.personalisation(&session.config().world)?.descriptor,
    };
    Ok((session.robot().cloned(), told))
}

/// `robot` told `told`, scored under `weights` as `mirl eval --weights`
/// scores it: its % of the oracle on the same episodes (none when the
/// oracle's return is not positive).
pub fn score_told(
    robot: &mut Robot,
    config: &Config,
    told: &[f32],
    weights: &[f32],
    options: &ReportOptions,
) -> Result<Option<f64>, ExperimentError> {
    match robot {
        Robot::Network(net) => {
            let mut config = config.clone();
            if let Some(n) = options.episodes {
                config.experiment.eval_episodes = n;
            }
            let report = crate::experiment::phase::evaluate_personalised(
                &config,
                net,
                options.seed,
                told,
                weights,
                PolicyMode::Stochastic,
            )?;
            Ok(report.oracle.and_then(|o| o.fraction))
        }
        Robot::Set(set) => {
            let episodes = options.episodes.unwrap_or(SET_ROBOT_EPISODES);
            let beam = config.distill.beam_width;
            let (earned, best) = crate::learn::distill::told_scored(
                set,
                &config.world,
                told,
                weights,
                episodes,
                beam,
                options.seed,
            )?;
            Ok((best > 0.0).then(|| earned / best))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_signs_are_counted_over_the_types_stated_liked_or_disliked_and_the_others_named() {
        let names: Vec<String> =
            ["strawberry", "apple", "blueberry", "banana"].map(String::from).to_vec();
        // Strawberry agrees, apple (stated 0) is neither, blueberry and
        // banana disagree (a dislike read as a like, a like read as one).
        let (agree, disagree) = signs(&[0.5, 0.3, 0.2, -0.1], &[1.0, 0.0, -0.5, 0.5], &names);
        assert_eq!(agree, (1, 3));
        assert_eq!(disagree, ["blueberry", "banana"]);
        // Nothing stated either way: nothing to agree on.
        assert_eq!(signs(&[0.5, -0.5], &[0.0, 0.0], &names), ((0, 0), vec![]));
        // A type the names do not cover is named by its index.
        assert_eq!(signs(&[-1.0], &[1.0], &[]).1, ["0"]);
    }
}
