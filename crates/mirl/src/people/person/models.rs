//! Kinds of person by name: the built-in models (`binary`, `graded`,
//! `positive-bias`, `judges-moves`) and the registry a new model joins
//! with one line, `MODEL.register()`; each builds its person from seeds
//! of its own.

use serde::Deserialize;

use super::*;
use crate::base::field_error::{FieldError, positive, probability};
use crate::base::registry::{NameTaken, Named, Registry};
use crate::people::teacher::BinaryTeacher;

/// The seeds of a simulated person's draws.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PersonSeeds {
    /// Of their judgement.
    pub judge: u64,
    /// Of their faults (silence, slips, delays).
    pub faults: u64,
    /// Whether they judge moves too (the teachers study's `judge_moves`;
    /// a model that has no moves to judge may ignore it).
    pub judge_moves: bool,
}

/// What a person model builds a person from.
#[derive(Debug, Clone, Copy)]
pub struct PersonSeed<'a> {
    /// What the person wants.
    pub weights: &'a [f32],
    /// Their faults, and the pace steps are shown at.
    pub faults: HumanFaults,
    /// The model's own settings (a person's `params` table; empty for
    /// none: each model has its defaults).
    pub params: &'a toml::Table,
    /// The seeds of their draws.
    pub seeds: PersonSeeds,
}

impl PersonSeed<'_> {
    /// The model's settings as `T`, each missing one at `T`'s default; an
    /// unknown or ill-typed one is named (`params.temperature`).
    pub fn params<T: serde::de::DeserializeOwned>(&self) -> Result<T, FieldError> {
        T::deserialize(toml::Value::Table(self.params.clone())).map_err(|e| {
            FieldError::new(
                "params",
                format!("settings of this person model: {}", e.to_string().trim()),
                self.params,
            )
        })
    }
}

/// A kind of simulated person: how they judge what they see. `binary` is
/// mirl's (the paper's judge with a preset's faults); a model of one's own
/// is a type implementing [`Person`], a `PersonModel` that builds it and
/// one call of [`PersonModel::register`], after which a study's person
/// table may name it (`model = "..."`).
#[derive(Clone, Copy)]
pub struct PersonModel {
    /// Its name in configs.
    pub name: &'static str,
    /// One line on how it judges (`mirl exp list` prints it).
    pub about: &'static str,
    /// A person of it.
    pub build: fn(PersonSeed) -> Result<Box<dyn Person>, FieldError>,
}

impl std::fmt::Debug for PersonModel {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PersonModel").field("name", &self.name).finish_non_exhaustive()
    }
}

/// The paper's judge (the `binary` teacher of the person's weights), with
/// the person's faults.
pub const BINARY: PersonModel = PersonModel {
    name: "binary",
    about: "approves a pick of a type by how much it is liked (the paper's judge), with faults",
    build: |seed| {
        seed.params::<NoParams>()?;
        let judge = BinaryTeacher::new(seed.weights, seed.seeds.judge);
        let judge = if seed.seeds.judge_moves { judge.judging_moves() } else { judge };
        Ok(Box::new(SimulatedPerson::new(judge, seed.faults, seed.seeds.faults)?))
    },
};

/// The settings of a model that has none (any given is refused by name).
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct NoParams {}

/// [`GRADED`]'s settings.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub(super) struct GradedParams {
    /// How sharply approval rises with the weight (lower: more like the
    /// paper's threshold).
    pub(super) temperature: f64,
}

impl Default for GradedParams {
    fn default() -> Self {
        Self { temperature: 0.25 }
    }
}

/// Approves a pick of type k with probability `σ(w_k / max_j |w_j| / T)`
/// (σ the logistic, T the temperature): a type liked at a sixth of the
/// favourite is approved 66 % of the time at T = 0.25 (the paper's judge:
/// 17 %), one disliked as much 34 % (the paper's: never), the favourite
/// 98 %; nothing liked or disliked, half the time.
pub const GRADED: PersonModel = PersonModel {
    name: "graded",
    about: "approves a pick with a probability rising smoothly with how much its type is liked \
            (a logistic; params: temperature), with faults",
    build: |seed| {
        let GradedParams { temperature } = seed.params()?;
        positive("params.temperature", temperature)?;
        let scale = seed.weights.iter().fold(0.0f32, |m, w| m.max(w.abs()));
        let approve = seed
            .weights
            .iter()
            .map(|&w| {
                let x = if scale > 0.0 { f64::from(w / scale) } else { 0.0 };
                1.0 / (1.0 + (-x / temperature).exp())
            })
            .collect();
        let judge = BinaryTeacher::new(seed.weights, seed.seeds.judge).approving(approve);
        Ok(Box::new(SimulatedPerson::new(judge, seed.faults, seed.seeds.faults)?))
    },
};

/// [`POSITIVE_BIAS`]'s settings.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub(super) struct BiasParams {
    /// 0: the paper's judge; 1: approves everything.
    pub(super) bias: f64,
}

impl Default for BiasParams {
    fn default() -> Self {
        Self { bias: 0.5 }
    }
}

/// The paper's judge, biased to approve: a pick it would approve with
/// probability p it approves with `p + b (1 - p)`, and a disapproval it
/// still means it presses only with probability `1 - b` (else silence).
/// At b = 0.5 the paper's blueberry (p = 1/6) is approved 58 % of the
/// time and disapproved 21 %; a disliked type approved half the time.
pub const POSITIVE_BIAS: PersonModel = PersonModel {
    name: "positive-bias",
    about: "approves readily and disapproves rarely for the same weights (params: bias), \
            with faults",
    build: |seed| {
        let BiasParams { bias } = seed.params()?;
        probability("params.bias", bias)?;
        let judge = BinaryTeacher::new(seed.weights, seed.seeds.judge);
        let approve = judge.approval_probabilities().iter().map(|p| p + bias * (1.0 - p)).collect();
        let judge = judge.approving(approve).voicing_disapproval(1.0 - bias);
        Ok(Box::new(SimulatedPerson::new(judge, seed.faults, seed.seeds.faults)?))
    },
};

/// The paper's judge who also judges moves: a step toward the fruit they
/// want next (the nearest of their favourite type left) is approved, one
/// away from it disapproved ([`BinaryTeacher::judging_moves`]).
pub const JUDGES_MOVES: PersonModel = PersonModel {
    name: "judges-moves",
    about: "the paper's judge, who also approves a step toward the fruit they want next \
            and disapproves one away from it, with faults",
    build: |seed| {
        seed.params::<NoParams>()?;
        let judge = BinaryTeacher::new(seed.weights, seed.seeds.judge).judging_moves();
        Ok(Box::new(SimulatedPerson::new(judge, seed.faults, seed.seeds.faults)?))
    },
};

/// The person models: mirl's, then those registered.
pub(super) static MODELS: Registry<PersonModel> =
    Registry::new(&[BINARY, GRADED, POSITIVE_BIAS, JUDGES_MOVES]);

impl Named for PersonModel {
    fn name(&self) -> &'static str {
        self.name
    }
}

impl PersonModel {
    /// Every model this process knows: [`BINARY`], then those registered.
    pub fn known() -> Vec<PersonModel> {
        MODELS.known()
    }

    /// The model named `name`.
    pub fn named(name: &str) -> Result<PersonModel, PersonError> {
        MODELS.find(name).ok_or_else(|| PersonError::UnknownModel {
            name: name.to_string(),
            known: MODELS.names(),
        })
    }

    /// Makes this model known by its name in this process. A name taken
    /// already is refused.
    pub fn register(self) -> Result<(), NameTaken> {
        MODELS.add(self)
    }
}
