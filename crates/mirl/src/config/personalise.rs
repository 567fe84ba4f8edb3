//! The `[personalise]` section: the study of personalising a robot for any
//! preference by inference, measured in a person's signals
//! (`shared/spec/personalisation.md`).

use serde::{Deserialize, Serialize};

use crate::credit::CreditWindow;
use crate::field::{FieldError, at_least_one, not_empty, seeds_fit};
use crate::infer::{Exploration, InferConfig};
use crate::learner::Learner;
use crate::person::{PersonSpec, Preset, validate_people};

/// The `[personalise]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PersonaliseConfig {
    /// The learners a person teaches: `infer` (once per exploration), and
    /// the paper's `a2c` fine-tuning and Deep TAMER (`tamer`), which learn
    /// as in `mirl teach` (the `[session]` settings) with the robot told
    /// the prior's mean, as it knows nothing of the person.
    pub learners: Vec<Learner>,
    /// How the `infer` robot acts while it learns: `thompson`, `exploit`.
    pub explorations: Vec<Exploration>,
    /// People: preset names or custom faults.
    pub presets: Vec<PersonSpec>,
    /// The people who teach the learners that fine-tune the network (`a2c`,
    /// `tamer`). Those runs watch many more steps for the same signals (a
    /// robot that stops picking is rarely judged), so by default they are
    /// measured with the spec's anchor person alone, to keep the study
    /// within 15 minutes.
    pub fine_tuning_presets: Vec<PersonSpec>,
    /// Held-out random profiles per seed, besides `paper`, `dislike` and `changes-mind`.
    pub random_profiles: usize,
    /// The `changes-mind` person switches from `paper` to (0.1, 0.3, 0.6)
    /// after this many signals (0: no such person).
    pub change_after: u64,
    /// Seeds: each pre-trains its own robot (or takes `seed-<s>` of `--pretrained`).
    pub seeds: usize,
    /// The first seed.
    pub first_seed: u64,
    /// Signals after which the robot is evaluated (0: before any).
    pub checkpoints: Vec<u64>,
    /// Minutes of the person's time after which it is evaluated too.
    pub minutes: Vec<f64>,
    /// The most steps a person watches in one run.
    pub max_steps: u64,
    /// Evaluation episodes at each checkpoint.
    pub eval_episodes: usize,
    /// The posterior.
    pub infer: InferConfig,
    /// Which steps a signal is credited to.
    pub credit: CreditWindow,
    /// Runs in parallel; 0 means one per core.
    pub workers: usize,
}

impl Default for PersonaliseConfig {
    fn default() -> Self {
        Self {
            learners: vec![Learner::Infer, Learner::A2c, Learner::Tamer],
            explorations: vec![Exploration::Thompson, Exploration::Exploit],
            presets: Preset::ALL.iter().map(|&p| PersonSpec::Preset(p)).collect(),
            fine_tuning_presets: vec![PersonSpec::Preset(Preset::Attentive)],
            random_profiles: 20,
            change_after: 80,
            seeds: 5,
            first_seed: 0,
            checkpoints: vec![0, 10, 20, 40, 80, 160, 320],
            minutes: vec![5.0, 15.0],
            max_steps: 40_000,
            eval_episodes: 160,
            infer: InferConfig::default(),
            credit: CreditWindow::default(),
            workers: 0,
        }
    }
}

impl PersonaliseConfig {
    /// Checks every field; the error names it relative to the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        not_empty("learners", &self.learners)?;
        if let Some(i) =
            (1..self.learners.len()).find(|&i| self.learners[..i].contains(&self.learners[i]))
        {
            return Err(FieldError::new(
                format!("learners[{i}]"),
                "each learner once",
                self.learners[i],
            ));
        }
        not_empty("explorations", &self.explorations)?;
        not_empty("presets", &self.presets)?;
        not_empty("checkpoints", &self.checkpoints)?;
        at_least_one("seeds", self.seeds as u64)?;
        at_least_one("max_steps", self.max_steps)?;
        at_least_one("eval_episodes", self.eval_episodes as u64)?;
        if self.random_profiles > 10_000 {
            return Err(FieldError::new(
                "random_profiles",
                "must be at most 10000",
                self.random_profiles,
            ));
        }
        if self.checkpoints.windows(2).any(|w| w[0] >= w[1]) {
            return Err(FieldError::new(
                "checkpoints",
                "must rise strictly, e.g. [0, 10, 20, 40]",
                &self.checkpoints,
            ));
        }
        if self.minutes.iter().any(|m| !m.is_finite() || *m <= 0.0)
            || self.minutes.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(FieldError::new(
                "minutes",
                "must be positive and rise strictly, e.g. [5.0, 15.0]",
                &self.minutes,
            ));
        }
        seeds_fit(self.first_seed, self.seeds)?;
        self.credit.validate().map_err(|e| e.within("credit"))?;
        validate_people(&self.presets, &self.credit)?;
        if self.learners.iter().any(|&l| l != Learner::Infer) {
            not_empty("fine_tuning_presets", &self.fine_tuning_presets)?;
            validate_people(&self.fine_tuning_presets, &self.credit)
                .map_err(|e| rename(e, "presets", "fine_tuning_presets"))?;
        }
        self.infer.validate().map_err(|e| e.within("infer"))
    }
}

/// `e` with its field's leading `from` read as `to`.
fn rename(mut e: FieldError, from: &str, to: &str) -> FieldError {
    if let Some(rest) = e.field.strip_prefix(from) {
        e.field = format!("{to}{rest}");
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_people_are_told_apart() {
        PersonaliseConfig::default().validate().unwrap();
        // Rows are keyed by the person's name: two of one name would merge.
        let twice = vec![PersonSpec::Preset(Preset::Ideal), PersonSpec::Preset(Preset::Ideal)];
        let e = PersonaliseConfig { presets: twice, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "presets[1]");
        let e = PersonaliseConfig { checkpoints: vec![0, 20, 10], ..Default::default() }
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "checkpoints");
    }
}
