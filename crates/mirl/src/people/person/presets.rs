//! The people a study names: five presets (a judgement with faults), or
//! a table naming a model, its parameters and its faults; checked against
//! the credit window.

use serde::{Deserialize, Serialize};

use super::*;
use crate::base::field_error::FieldError;
use crate::people::credit::CreditWindow;

/// Named people, after what they model. The first five
/// ([`Preset::ALL`]) are the paper's judge with faults: the learner's own
/// model of a person. The others ([`Preset::NOT_THE_MODEL`]) depart from
/// it, each in one way, with the `attentive` person's faults otherwise
/// (issue 27; `docs/spec/personalisation.md`, "People who are not the
/// model").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Preset {
    /// Never silent, never wrong, a steady 0.3 s reaction.
    Ideal,
    /// A careful person: feedback on 80 % of steps, 5 % slips, 0.2-1 s reactions.
    Attentive,
    /// Feedback on 10 % of steps (Griffith et al.'s low feedback likelihood).
    Sparse,
    /// 55 % of signals right (Griffith et al.'s lowest consistency, C = 0.55).
    Inconsistent,
    /// Reactions anywhere in 0.2-4 s (the whole Deep TAMER window).
    Late,
    /// Approves a pick of type k with a probability that rises smoothly
    /// with w_k ([`GRADED`], temperature 0.25): a small like is approved
    /// often, a small dislike sometimes.
    Graded,
    /// Also approves a step toward the fruit they want next and
    /// disapproves one away from it ([`JUDGES_MOVES`]).
    JudgesMoves,
    /// Approves readily and disapproves rarely for the same w
    /// ([`POSITIVE_BIAS`], bias 0.5).
    PositiveBias,
    /// Judges fewer steps as the minutes pass: the share halves every 5
    /// minutes.
    Tiring,
    /// A reaction delay drawn per signal from a log-normal of median 0.8 s
    /// and sigma 0.6 (a tail past 3 s), not one range.
    VariedDelay,
}

impl Preset {
    /// The paper's judge with each preset's faults, in order: the
    /// learner's own model of a person (the studies' default people).
    pub const ALL: [Preset; 5] =
        [Preset::Ideal, Preset::Attentive, Preset::Sparse, Preset::Inconsistent, Preset::Late];

    /// People who are not the learner's model, each in one way.
    pub const NOT_THE_MODEL: [Preset; 5] = [
        Preset::Graded,
        Preset::JudgesMoves,
        Preset::PositiveBias,
        Preset::Tiring,
        Preset::VariedDelay,
    ];

    /// Its person model's name, and that model's settings.
    pub fn model(self) -> (&'static str, toml::Table) {
        let one = |key: &str, value: f64| toml::Table::from_iter([(key.to_string(), value.into())]);
        match self {
            Preset::Graded => (GRADED.name, one("temperature", 0.25)),
            Preset::JudgesMoves => (JUDGES_MOVES.name, toml::Table::new()),
            Preset::PositiveBias => (POSITIVE_BIAS.name, one("bias", 0.5)),
            _ => (BINARY.name, toml::Table::new()),
        }
    }

    /// Its name in configs and results.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Ideal => "ideal",
            Preset::Attentive => "attentive",
            Preset::Sparse => "sparse",
            Preset::Inconsistent => "inconsistent",
            Preset::Late => "late",
            Preset::Graded => "graded",
            Preset::JudgesMoves => "judges-moves",
            Preset::PositiveBias => "positive-bias",
            Preset::Tiring => "tiring",
            Preset::VariedDelay => "varied-delay",
        }
    }

    /// The faults it stands for.
    pub fn faults(self) -> HumanFaults {
        let quick = Delay::Uniform { min: 0.2, max: 1.0 };
        let (feedback_probability, flip_probability, delay) = match self {
            Preset::Ideal => (1.0, 0.0, Delay::Fixed { seconds: 0.3 }),
            Preset::Sparse => (0.1, 0.05, quick),
            Preset::Inconsistent => (0.8, 0.45, quick),
            Preset::Late => (0.8, 0.05, Delay::Uniform { min: 0.2, max: 4.0 }),
            Preset::VariedDelay => (0.8, 0.05, Delay::LogNormal { median: 0.8, sigma: 0.6 }),
            Preset::Attentive
            | Preset::Graded
            | Preset::JudgesMoves
            | Preset::PositiveBias
            | Preset::Tiring => (0.8, 0.05, quick),
        };
        HumanFaults {
            feedback_probability,
            flip_probability,
            delay,
            step_seconds: 0.25,
            tires_minutes: (self == Preset::Tiring).then_some(5.0),
        }
    }
}

/// A simulated person of a study: a named preset, or faults of your own
/// (and, if you like, a person model other than the binary judge).
///
/// In TOML either a preset's name, `"sparse"`, or a table:
/// `{ name = "mine", faults = { feedback_probability = 0.3, flip_probability = 0.1,
/// delay = { kind = "uniform", min = 0.2, max = 2.0 }, step_seconds = 0.25 } }`,
/// with `model = "..."` for a [`PersonModel`] registered beside mirl's
/// (`binary`, the default, is the paper's judge with those faults).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PersonSpec {
    /// A named preset.
    Preset(Preset),
    /// Faults of your own, under a name.
    Custom {
        /// The name in results.
        name: String,
        /// The person model (how they judge what they see).
        #[serde(default = "binary_model", skip_serializing_if = "is_binary_model")]
        model: String,
        /// The model's own settings (`graded`: `temperature`;
        /// `positive-bias`: `bias`), each with a default.
        #[serde(default, skip_serializing_if = "toml::Table::is_empty")]
        params: toml::Table,
        /// The faults.
        faults: HumanFaults,
    },
}

pub(super) fn binary_model() -> String {
    BINARY.name.to_string()
}

pub(super) fn is_binary_model(model: &str) -> bool {
    model == BINARY.name
}

impl PersonSpec {
    /// The name in results.
    pub fn name(&self) -> &str {
        match self {
            PersonSpec::Preset(p) => p.name(),
            PersonSpec::Custom { name, .. } => name,
        }
    }

    /// The faults.
    pub fn faults(&self) -> HumanFaults {
        match self {
            PersonSpec::Preset(p) => p.faults(),
            PersonSpec::Custom { faults, .. } => *faults,
        }
    }

    /// The name of its person model.
    pub fn model_name(&self) -> &str {
        match self {
            PersonSpec::Preset(p) => p.model().0,
            PersonSpec::Custom { model, .. } => model,
        }
    }

    /// Its model's settings.
    pub fn params(&self) -> toml::Table {
        match self {
            PersonSpec::Preset(p) => p.model().1,
            PersonSpec::Custom { params, .. } => params.clone(),
        }
    }

    /// This person, wanting `weights`, every draw from the seeds of `seed`.
    pub fn build(
        &self,
        weights: &[f32],
        seed: PersonSeeds,
    ) -> Result<Box<dyn Person>, PersonError> {
        let model = PersonModel::named(self.model_name())?;
        let faults = self.faults();
        let params = self.params();
        Ok((model.build)(PersonSeed { weights, faults, params: &params, seeds: seed })?)
    }
}

/// Checks a study's `presets`: every person's faults, a credit window that
/// spans few enough of their steps for the learners to keep them all, and a
/// name of its own (results are keyed by it).
pub fn validate_people(people: &[PersonSpec], credit: &CreditWindow) -> Result<(), FieldError> {
    for (i, person) in people.iter().enumerate() {
        let field = format!("presets[{i}]");
        person.faults().validate().map_err(|e| e.within(&field))?;
        credit
            .steps_in_reach(person.faults().step_seconds)
            .map_err(|e| e.within(&format!("{field}.faults")))?;
        if let Err(e) = PersonModel::named(person.model_name()) {
            return Err(FieldError::new(
                format!("{field}.model"),
                e.to_string(),
                person.model_name(),
            ));
        }
        // The model's settings, checked by making one such person.
        let seeds = PersonSeeds { judge: 0, faults: 0, judge_moves: false };
        if let Err(PersonError::Settings(e)) = person.build(&[1.0, 0.5], seeds) {
            return Err(e.within(&field));
        }
        if people[..i].iter().any(|p| p.name() == person.name()) {
            return Err(FieldError::new(
                field,
                "repeats an earlier person's name; give every person its own name",
                person.name(),
            ));
        }
    }
    Ok(())
}
