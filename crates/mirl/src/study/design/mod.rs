//! A study's definition (`mirl serve --study study.toml`) and each
//! participant's progress through it.
//!
//! A participant sees, in order: the consent text (no session exists
//! before they agree), the instructions, the session (its condition's
//! robot, learner, speed and credit window, for at most the time limit), the
//! questionnaire, and thanks. Conditions are assigned in balanced order: a
//! participant who consents gets the condition fewest hold (the first such
//! in the file's order), counting those who finished their session and
//! those still in it, not those who consented and then stayed away longer
//! than `drop_after_minutes` ([`holding`]): a study whose first
//! participants of one condition drop out fills that condition again.
//! Where a participant is is kept in their folder (`progress.json`), so a
//! restarted server puts them back there.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::learn::learner::Learner;
use crate::people::credit::CreditWindow;

/// Why a study's file cannot be run.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum DesignError {
    #[error("could not read the study {path}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("{path} is not a valid study file")]
    Parse { path: PathBuf, source: toml::de::Error },
    /// A field out of range, named with what it must be.
    #[error("{0}")]
    Invalid(String),
    #[error("in {path}")]
    In { path: PathBuf, source: Box<DesignError> },
}

/// Returns a [`DesignError::Invalid`] with the message `format!` makes.
macro_rules! invalid {
    ($($arg:tt)*) => {
        return Err(DesignError::Invalid(format!($($arg)*)))
    };
}

pub use super::folder::{Stage, Stated, StatedRecord, StudyProgress};

/// The robot's speed, steps (moves) a second, as the terminal's `--speed`
/// and the page's slider say it: the slowest.
pub const MIN_SPEED: f64 = 0.2;
/// The fastest.
pub const MAX_SPEED: f64 = 10.0;
/// The speed a session starts at.
pub const DEFAULT_SPEED: f64 = 2.0;

/// The longest answer kept, in characters.
pub const MAX_ANSWER_CHARS: usize = 500;

/// `study.toml`.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct StudyFile {
    /// The study.
    pub study: Study,
}

/// What participants go through.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Study {
    /// Shown at the top of every page.
    pub title: String,
    /// What the participant agrees to; nothing is recorded before they do.
    pub consent: String,
    /// Shown after consent, before the robot starts.
    pub instructions: String,
    /// The session's time limit, minutes of the participant's time.
    pub minutes: f64,
    /// The conditions, assigned in balanced order.
    pub conditions: Vec<Condition>,
    /// Minutes a participant who consented and has not finished their
    /// session may be away (no page connected) and still hold their
    /// condition's place in the balance; after that the next participant
    /// may get it (they keep their condition if they come back).
    #[serde(default = "default_drop_after")]
    pub drop_after_minutes: f64,
    /// Asked at the end; the answers are kept beside the participant's log.
    #[serde(default)]
    pub questions: Vec<Question>,
    /// End an `infer` session early, once the robot estimates it would
    /// reach at least this share of the best it could do for the
    /// participant with 9 chances in 10 (its stop estimate's lower bound,
    /// `[session.stop_estimate]`), for example 0.9. None: only the time
    /// limit ends a session.
    #[serde(default)]
    pub stop_at_estimate: Option<f64>,
    /// Ask each participant, before teaching and again at the end, how
    /// much they like each fruit type (`[study.stated]`): what `mirl study
    /// report` scores their robot against. None: not asked.
    #[serde(default)]
    pub stated: Option<StatedPreferences>,
}

/// The stated-preference question: per fruit type, a point of a scale,
/// each point a weight in [-1, 1] (the study file's rule).
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct StatedPreferences {
    /// The question, above the fruit types.
    #[serde(default = "default_stated_text")]
    pub text: String,
    /// The scale's points, in the order shown.
    #[serde(default = "default_scale")]
    pub scale: Vec<ScalePoint>,
    /// Whether the page shows an `infer` robot's belief (what it thinks
    /// they like, and what it would reach if they stopped) while they
    /// teach. Off by default: what they state at the end is then theirs,
    /// not an echo of the robot's.
    #[serde(default)]
    pub show_belief: bool,
}

/// One point of the stated-preference scale.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ScalePoint {
    /// What the participant reads and picks.
    pub label: String,
    /// The weight it stands for, in [-1, 1].
    pub weight: f32,
}

/// The most points a scale may have.
pub const MAX_SCALE_POINTS: usize = 11;
/// The longest label of a scale point, in characters.
pub const MAX_LABEL_CHARS: usize = 60;

fn default_stated_text() -> String {
    "How much do you like each fruit?".to_string()
}

fn default_scale() -> Vec<ScalePoint> {
    [
        ("dislike a lot", -1.0),
        ("dislike a little", -0.5),
        ("neither like nor dislike", 0.0),
        ("like a little", 0.5),
        ("like a lot", 1.0),
    ]
    .into_iter()
    .map(|(label, weight)| ScalePoint { label: label.to_string(), weight })
    .collect()
}

impl Default for StatedPreferences {
    fn default() -> Self {
        Self { text: default_stated_text(), scale: default_scale(), show_belief: false }
    }
}

impl StatedPreferences {
    /// The scale has 2 to [`MAX_SCALE_POINTS`] points, each with a label
    /// of its own (1 to [`MAX_LABEL_CHARS`] characters) and a weight in
    /// [-1, 1]; the error names the field.
    pub fn check(&self) -> Result<(), DesignError> {
        if self.text.trim().is_empty() {
            invalid!("study.stated.text is empty: give the question participants read");
        }
        if !(2..=MAX_SCALE_POINTS).contains(&self.scale.len()) {
            invalid!(
                "study.stated.scale has {} points: give 2 to {MAX_SCALE_POINTS} (such as 5, from \
                 \"dislike a lot\" to \"like a lot\")",
                self.scale.len()
            );
        }
        for (i, point) in self.scale.iter().enumerate() {
            let chars = point.label.trim().chars().count();
            if chars == 0
                || point.label.chars().count() > MAX_LABEL_CHARS
                || self.scale[..i].iter().any(|o| o.label == point.label)
            {
                invalid!(
                    "study.stated.scale[{i}].label must be unique and 1 to {MAX_LABEL_CHARS} \
                     characters, not {:?}",
                    point.label
                );
            }
            if !(point.weight.is_finite() && (-1.0..=1.0).contains(&point.weight)) {
                invalid!(
                    "study.stated.scale[{i}].weight must be a weight in [-1, 1], not {}",
                    point.weight
                );
            }
        }
        Ok(())
    }

    /// The weight of `label`, none when the scale has no such point.
    pub fn weight_of(&self, label: &str) -> Option<f32> {
        self.scale.iter().find(|p| p.label == label).map(|p| p.weight)
    }

    /// Checks a participant's stated preferences (type name -> scale
    /// label) against the condition's `fruit_types`: every type rated, on
    /// the scale, and nothing else. Returns the weights, in type order.
    pub fn weights(
        &self,
        fruit_types: &[String],
        stated: &std::collections::BTreeMap<String, String>,
    ) -> Result<Vec<f32>, AnswerProblem> {
        if let Some(extra) = stated.keys().find(|k| !fruit_types.contains(k)) {
            return Err(AnswerProblem::NoSuchFruit(extra.clone()));
        }
        fruit_types
            .iter()
            .map(|kind| {
                let label = stated.get(kind).ok_or_else(|| AnswerProblem::Unrated(kind.clone()))?;
                self.weight_of(label).ok_or_else(|| AnswerProblem::OffTheStatedScale {
                    fruit: kind.clone(),
                    answer: label.clone(),
                })
            })
            .collect()
    }
}

/// One condition of the study.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Condition {
    /// Its name in the researcher's page and the participant's folder.
    pub name: String,
    /// The pre-trained checkpoint (relative paths: from the study file's folder).
    pub model: PathBuf,
    /// `infer`, `a2c` or `tamer` (default: `infer` for a robot pre-trained
    /// for any preference, else `a2c`).
    #[serde(default)]
    pub learner: Option<Learner>,
    /// Seconds per step at the start (the participant may change it).
    #[serde(default)]
    pub speed: Option<f64>,
    /// The older spelling: seconds a step (`pace = 0.5` is `speed = 2.0`);
    /// read from study files written before `speed`.
    #[serde(default)]
    pub pace: Option<f64>,
    /// The credit window (default: the model's config's `session.credit`).
    #[serde(default)]
    pub credit: Option<CreditWindow>,
}

fn default_drop_after() -> f64 {
    15.0
}

impl Condition {
    /// Steps a second at the start: `speed`, or `1 / pace`, or the default.
    pub fn speed(&self) -> f64 {
        self.speed.or(self.pace.map(|p| 1.0 / p)).unwrap_or(DEFAULT_SPEED)
    }
}

/// A question of the end questionnaire.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Question {
    /// A short id (letters, digits, `-`, `_`): the answer's key.
    pub id: String,
    /// The question.
    pub text: String,
    /// `scale` (1 to 5) or `text` (free text).
    pub kind: QuestionKind,
}

/// How a question is answered.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum QuestionKind {
    /// 1 to 5.
    Scale,
    /// Free text, at most [`MAX_ANSWER_CHARS`].
    Text,
}

impl Study {
    /// Reads and checks `path`; condition models are resolved against its folder.
    pub fn load(path: &Path) -> Result<Self, DesignError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| DesignError::Read { path: path.to_path_buf(), source })?;
        let file: StudyFile = toml::from_str(&text)
            .map_err(|source| DesignError::Parse { path: path.to_path_buf(), source })?;
        let mut study = file.study;
        let base = path.parent().unwrap_or(Path::new("."));
        for c in &mut study.conditions {
            if c.model.is_relative() {
                c.model = base.join(&c.model);
            }
        }
        study
            .check()
            .map_err(|e| DesignError::In { path: path.to_path_buf(), source: Box::new(e) })?;
        Ok(study)
    }

    /// Every field in range; the error names it.
    pub fn check(&self) -> Result<(), DesignError> {
        if !(self.minutes.is_finite() && self.minutes > 0.0) {
            invalid!("study.minutes must be a positive number of minutes, not {}", self.minutes);
        }
        if !(self.drop_after_minutes.is_finite() && self.drop_after_minutes > 0.0) {
            invalid!(
                "study.drop_after_minutes must be a positive number of minutes, not {}",
                self.drop_after_minutes
            );
        }
        if let Some(level) = self.stop_at_estimate
            && !(level > 0.0 && level <= 1.0)
        {
            invalid!(
                "study.stop_at_estimate must be a share of the best in (0, 1], such as 0.9, not \
                 {level}"
            );
        }
        if let Some(stated) = &self.stated {
            stated.check()?;
        }
        if self.conditions.is_empty() {
            invalid!("study.conditions is empty: give at least one [[study.conditions]]");
        }
        for (i, c) in self.conditions.iter().enumerate() {
            if c.name.trim().is_empty() || self.conditions[..i].iter().any(|o| o.name == c.name) {
                invalid!(
                    "study.conditions[{i}].name must be non-empty and unique, not {:?}",
                    c.name
                );
            }
            if c.speed.is_some() && c.pace.is_some() {
                invalid!(
                    "study.conditions[{i}] gives both speed and pace: keep speed (steps a \
                     second; pace = 0.5 is speed = 2)"
                );
            }
            if !(MIN_SPEED..=MAX_SPEED).contains(&c.speed()) {
                invalid!(
                    "study.conditions[{i}].speed must be between {MIN_SPEED} and {MAX_SPEED} \
                     steps a second, not {}",
                    c.speed()
                );
            }
            if let Some(w) = &c.credit {
                w.validate().map_err(|e| {
                    DesignError::Invalid(format!("study.conditions[{i}].credit: {e}"))
                })?;
            }
            if !c.model.is_file() {
                invalid!(
                    "study.conditions[{i}].model: no checkpoint at {} (make one with `mirl \
                     pretrain`)",
                    c.model.display()
                );
            }
        }
        for (i, q) in self.questions.iter().enumerate() {
            let ok = !q.id.is_empty()
                && q.id.len() <= 40
                && q.id.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_');
            if !ok || self.questions[..i].iter().any(|o| o.id == q.id) {
                invalid!(
                    "study.questions[{i}].id must be unique letters, digits, - or _, not {:?}",
                    q.id
                );
            }
        }
        Ok(())
    }

    /// The largest answers message a page can send for this study's
    /// questions, in bytes: every text answer at its longest, each
    /// character at its longest in JSON (6 bytes, `\u001f`), a scale answer
    /// at 1 byte, and the JSON around them (64 bytes); with stated
    /// preferences, every fruit type of the condition whose types (of
    /// `fruit_types`, per condition) are longest rated with the longest
    /// label. The server takes a message this large, so answers that pass
    /// the page's limits always arrive.
    pub fn max_answers_bytes(&self, fruit_types: &[Vec<String>]) -> usize {
        let answer = |q: &Question| match q.kind {
            QuestionKind::Scale => 1,
            QuestionKind::Text => 6 * MAX_ANSWER_CHARS,
        };
        let fields: usize = self.questions.iter().map(|q| q.id.len() + answer(q) + 6).sum();
        let stated = self.stated.as_ref().map_or(0, |s| {
            let label = s.scale.iter().map(|p| p.label.chars().count()).max().unwrap_or(0);
            let rated = |types: &Vec<String>| -> usize {
                types.iter().map(|t| 6 * (t.chars().count() + label) + 6).sum()
            };
            16 + fruit_types.iter().map(rated).max().unwrap_or(0)
        });
        64 + fields + stated
    }

    /// The name of condition `condition` (none before one is given, or for
    /// an index the study does not have).
    pub fn condition_name(&self, condition: Option<usize>) -> Option<String> {
        Some(self.conditions.get(condition?)?.name.clone())
    }

    /// Checks the stated preferences a start or the answers carried
    /// against the study (`fruit_types`: the participant's condition's):
    /// the weights, in type order, when the study asks them; none when it
    /// does not and none came.
    pub fn check_stated(
        &self,
        fruit_types: &[String],
        stated: Option<&std::collections::BTreeMap<String, String>>,
    ) -> Result<Option<Vec<f32>>, AnswerProblem> {
        match (&self.stated, stated) {
            (None, None) => Ok(None),
            (None, Some(_)) => Err(AnswerProblem::NotAsked),
            (Some(_), None) => Err(AnswerProblem::StatedMissing),
            (Some(asked), Some(given)) => asked.weights(fruit_types, given).map(Some),
        }
    }

    /// Checks a participant's answers: every question answered, in range.
    pub fn check_answers(
        &self,
        answers: &std::collections::BTreeMap<String, String>,
    ) -> Result<(), AnswerProblem> {
        if let Some(extra) = answers.keys().find(|k| self.questions.iter().all(|q| &q.id != *k)) {
            return Err(AnswerProblem::NoSuchQuestion(extra.clone()));
        }
        for q in &self.questions {
            let Some(a) = answers.get(&q.id) else {
                return Err(AnswerProblem::Unanswered(q.text.clone()));
            };
            match q.kind {
                QuestionKind::Scale if !matches!(a.as_str(), "1" | "2" | "3" | "4" | "5") => {
                    return Err(AnswerProblem::OffTheScale {
                        question: q.text.clone(),
                        answer: a.clone(),
                    });
                }
                QuestionKind::Text if a.chars().count() > MAX_ANSWER_CHARS => {
                    return Err(AnswerProblem::TooLong(q.text.clone()));
                }
                _ => {}
            }
        }
        Ok(())
    }
}

/// What is wrong with a participant's answers, in words for them.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AnswerProblem {
    #[error("there is no question {0:?}")]
    NoSuchQuestion(String),
    #[error("please answer \"{0}\"")]
    Unanswered(String),
    #[error("\"{question}\" is answered 1 to 5, not {answer:?}")]
    OffTheScale { question: String, answer: String },
    #[error("the answer to \"{0}\" is longer than {MAX_ANSWER_CHARS} characters")]
    TooLong(String),
    #[error("please say how much you like {0}")]
    Unrated(String),
    #[error("there is no fruit {0:?} here")]
    NoSuchFruit(String),
    #[error("how much you like {fruit} is one of the choices shown, not {answer:?}")]
    OffTheStatedScale { fruit: String, answer: String },
    #[error("this study asks nothing of how much you like each fruit")]
    NotAsked,
    #[error("please say how much you like each fruit")]
    StatedMissing,
}

/// A participant who has a condition, as the balance sees them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Holder {
    /// Their condition.
    pub condition: usize,
    /// Where they are.
    pub stage: Stage,
    /// How long no page of theirs has been connected (none: one is now).
    pub away: Option<std::time::Duration>,
}

/// Participants per condition (`conditions` of them) who hold a place in
/// the balance: those whose session is over (questionnaire, done), and
/// those in consent, instructions or the session who are connected or have
/// been away less than `drop_after`. Those away longer dropped out.
pub fn holding(
    holders: &[Holder],
    conditions: usize,
    drop_after: std::time::Duration,
) -> Vec<usize> {
    let mut counts = vec![0; conditions];
    for h in holders {
        let finished = matches!(h.stage, Stage::Questionnaire | Stage::Done);
        let here = h.away.is_none_or(|away| away < drop_after);
        if (finished || here)
            && let Some(c) = counts.get_mut(h.condition)
        {
            *c += 1;
        }
    }
    counts
}

/// The condition a newly consenting participant gets: the one fewest hold
/// (ties: the first), given how many each holds.
pub fn balanced(counts: &[usize]) -> usize {
    let fewest = counts.iter().copied().min().unwrap_or(0);
    counts.iter().position(|&c| c == fewest).unwrap_or(0)
}

#[cfg(test)]
mod tests;
