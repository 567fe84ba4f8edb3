//! The `[teachers]` section: the study of what personalisation costs a person.

use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, not_empty, seeds_fit};
use crate::learn::learner::Learner;
use crate::learn::tamer::TamerConfig;
use crate::people::credit::CreditWindow;
use crate::people::person::{PersonSpec, Preset, validate_people};

/// Where the robot starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Start {
    /// From multi-task pre-training.
    Pretrained,
    /// From a random network.
    Scratch,
}

impl Start {
    /// Its name in configs and files: `pretrained` or `scratch`.
    pub fn name(self) -> &'static str {
        match self {
            Start::Pretrained => "pretrained",
            Start::Scratch => "scratch",
        }
    }
}

/// The `[teachers]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeachersConfig {
    /// Learners to compare.
    pub learners: Vec<Learner>,
    /// Starts to compare.
    pub starts: Vec<Start>,
    /// People to compare: preset names or custom faults (see [`PersonSpec`]).
    pub presets: Vec<PersonSpec>,
    /// Whether the `binary` teacher also judges moves (towards or away from
    /// the fruit the robot should go for); otherwise it judges picks only.
    pub judge_moves: bool,
    /// Seeds per combination.
    pub seeds: usize,
    /// The first seed.
    pub first_seed: u64,
    /// Pre-training budget of the pre-trained start (env steps).
    pub pretrain_steps: u64,
    /// Personalisation budget of each run (env steps).
    pub personalise_steps: u64,
    /// The return a run must reach (smoothed over `smoothing_window` episodes).
    pub threshold_return: f64,
    /// Episodes in the smoothing window.
    pub smoothing_window: usize,
    /// Evaluation episodes per run (stochastic policy).
    pub eval_episodes: usize,
    /// A metrics row every this many env steps.
    pub log_every: u64,
    /// TAMER's credit window (`[session]`'s unless given here).
    pub credit: CreditWindow,
    /// Deep TAMER's settings (`[session]`'s unless given here).
    pub tamer: TamerConfig,
    /// Runs in parallel; 0 means one per core.
    pub workers: usize,
}

impl Default for TeachersConfig {
    fn default() -> Self {
        Self {
            learners: vec![Learner::A2C, Learner::TAMER],
            starts: vec![Start::Pretrained, Start::Scratch],
            presets: Preset::ALL.iter().map(|&p| PersonSpec::Preset(p)).collect(),
            judge_moves: false,
            seeds: 3,
            first_seed: 0,
            pretrain_steps: 10_000_000,
            personalise_steps: 2_000_000,
            threshold_return: 1.0,
            smoothing_window: 100,
            eval_episodes: 320,
            log_every: 10_000,
            credit: CreditWindow::default(),
            tamer: TamerConfig::default(),
            workers: 0,
        }
    }
}

impl TeachersConfig {
    /// Checks every field; the error names it relative to the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        not_empty("learners", &self.learners)?;
        if self.learners.iter().any(|l| ![Learner::A2C, Learner::TAMER].contains(l)) {
            return Err(FieldError::new(
                "learners",
                "a2c or tamer: this study trains them on many people at once, by loops of their \
                 own; the infer learner (it needs a robot pre-trained for any preference) and \
                 learners registered beside mirl's run in `mirl exp personalise`",
                &self.learners,
            ));
        }
        not_empty("starts", &self.starts)?;
        not_empty("presets", &self.presets)?;
        for (name, value) in [
            ("seeds", self.seeds as u64),
            ("pretrain_steps", self.pretrain_steps),
            ("personalise_steps", self.personalise_steps),
            ("smoothing_window", self.smoothing_window as u64),
            ("eval_episodes", self.eval_episodes as u64),
            ("log_every", self.log_every),
        ] {
            at_least_one(name, value)?;
        }
        seeds_fit(self.first_seed, self.seeds)?;
        self.credit.validate().map_err(|e| e.within("credit"))?;
        validate_people(&self.presets, &self.credit)?;
        self.tamer.validate().map_err(|e| e.within("tamer"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::people::person::{Delay, HumanFaults};

    fn with_person(faults: HumanFaults) -> TeachersConfig {
        let presets = vec![PersonSpec::Custom {
            name: "p".into(),
            model: "binary".into(),
            params: Default::default(),
            faults,
        }];
        TeachersConfig { presets, ..TeachersConfig::default() }
    }

    #[test]
    fn values_that_would_explode_are_refused_by_name() {
        let quick = HumanFaults {
            feedback_probability: 1.0,
            flip_probability: 0.0,
            delay: Delay::Fixed { seconds: 0.3 },
            step_seconds: 1e-6,
            tires_minutes: None,
        };
        // 4 s of window at a step a microsecond: 4M steps kept per copy.
        let e = with_person(quick).validate().unwrap_err();
        assert_eq!(e.field, "presets[0].faults.step_seconds", "{e}");
        let mut t = TeachersConfig::default();
        t.tamer.temperature = 1e-38;
        assert_eq!(t.validate().unwrap_err().field, "tamer.temperature");
        let mut t = TeachersConfig::default();
        t.credit.max_delay = 1e9;
        assert_eq!(t.validate().unwrap_err().field, "credit.max_delay");
        let t = TeachersConfig { seeds: 2, first_seed: u64::MAX, ..TeachersConfig::default() };
        assert_eq!(t.validate().unwrap_err().field, "first_seed");
    }
}
