//! A simulated person: a judgement plus the faults of real people.
//!
//! Real people give feedback on few steps, sometimes press the wrong key,
//! and react late. [`HumanFaults`] models the three (after Griffith et al.
//! 2013, *Policy Shaping*, who simulate a teacher by a feedback likelihood L
//! and a consistency C, the probability that a given signal is right; and
//! Warnell et al. 2018, *Deep TAMER*, whose credit window assumes reaction
//! delays between 0.2 and 4 s). [`SimulatedPerson`] wraps any [`Teacher`]:
//! it watches step i when it appears on screen (at `i * step_seconds`) and
//! may answer at `i * step_seconds + delay`.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, positive, probability};
use crate::base::registry::{NameTaken, Named, Registry};
use crate::people::credit::{CreditWindow, MAX_DELAY_SECONDS};
use crate::people::teacher::{BinaryTeacher, Teacher, Transition};

/// A reaction delay, in seconds.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "lowercase", deny_unknown_fields)]
pub enum Delay {
    /// Always the same.
    Fixed {
        /// Seconds after the step appeared.
        seconds: f64,
    },
    /// Uniform between two bounds.
    Uniform {
        /// Shortest.
        min: f64,
        /// Longest.
        max: f64,
    },
    /// Log-normal: skewed, as people's reaction times are (most near the
    /// median, a tail of slow ones): `median · e^(sigma · z)`, z standard
    /// normal. With median 0.8 s and sigma 0.6, one reaction in 16 takes
    /// over 2 s and one in 72 over 3 s.
    LogNormal {
        /// Seconds: half the reactions are quicker.
        median: f64,
        /// The spread of the delay's logarithm.
        sigma: f64,
    },
}

/// How a person departs from a perfect teacher.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct HumanFaults {
    /// The probability of giving feedback on a step it would judge (L).
    pub feedback_probability: f64,
    /// The probability that a signal is flipped (1 - C).
    pub flip_probability: f64,
    /// The reaction delay.
    pub delay: Delay,
    /// How long each step is shown to the person (s). mirl's default: 0.25.
    pub step_seconds: f64,
    /// A person who tires: the chance of giving feedback on a step halves
    /// every this many minutes of the session (none: they never tire).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tires_minutes: Option<f64>,
}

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

fn binary_model() -> String {
    BINARY.name.to_string()
}

fn is_binary_model(model: &str) -> bool {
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
struct NoParams {}

/// [`GRADED`]'s settings.
#[derive(Debug, Clone, Copy, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct GradedParams {
    /// How sharply approval rises with the weight (lower: more like the
    /// paper's threshold).
    temperature: f64,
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
struct BiasParams {
    /// 0: the paper's judge; 1: approves everything.
    bias: f64,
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
static MODELS: Registry<PersonModel> =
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

/// A person that could not be made.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PersonError {
    /// The model's name is not known.
    #[error("no person model {name:?}: this mirl knows {known}")]
    UnknownModel {
        /// The name given.
        name: String,
        /// The models known.
        known: String,
    },
    /// The model refused its settings.
    #[error(transparent)]
    Settings(#[from] FieldError),
}

impl<P: Person + ?Sized> Person for Box<P> {
    fn watches_world(&self) -> bool {
        (**self).watches_world()
    }

    fn before_step(&mut self, copy: usize, world: &mirl_env::FruitWorld) {
        (**self).before_step(copy, world);
    }

    fn watch(&mut self, index: u64, step: &Transition) -> Option<Signal> {
        (**self).watch(index, step)
    }
}

impl HumanFaults {
    /// Checks the settings; the error names the field within the faults.
    pub fn validate(&self) -> Result<(), FieldError> {
        probability("feedback_probability", self.feedback_probability)?;
        probability("flip_probability", self.flip_probability)?;
        positive("step_seconds", self.step_seconds)?;
        if let Some(minutes) = self.tires_minutes {
            positive("tires_minutes", minutes)?;
        }
        let fine = match self.delay {
            Delay::Fixed { seconds } => (0.0..=MAX_DELAY_SECONDS).contains(&seconds),
            Delay::Uniform { min, max } => min >= 0.0 && max >= min && max <= MAX_DELAY_SECONDS,
            Delay::LogNormal { median, sigma } => {
                median > 0.0 && median <= MAX_DELAY_SECONDS && (0.0..=3.0).contains(&sigma)
            }
        };
        if fine {
            Ok(())
        } else {
            Err(FieldError::new(
                "delay",
                format!(
                    "must lie in 0..={MAX_DELAY_SECONDS} s, with min <= max (a log-normal's \
                     median above 0, its sigma 0 to 3)"
                ),
                self.delay,
            ))
        }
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

/// A signal a person gave.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Signal {
    /// What was pressed: +1 approve, -1 disapprove (or a scalar reward).
    pub value: f32,
    /// When, in seconds since the session began.
    pub time: f64,
    /// The step the person meant (known only for a simulated person).
    pub about_step: u64,
}

/// A simulated person: how they judge what they see, when they answer and
/// how they err. The learning loops (the session's, A2C's and Deep
/// TAMER's from people, the studies') take any; [`SimulatedPerson`] (a
/// [`Teacher`] with [`HumanFaults`]) is the one the presets make. A new
/// person model is a type that implements this.
pub trait Person {
    /// Whether they look at the world before each step (then
    /// [`Person::before_step`] is called with it).
    fn watches_world(&self) -> bool {
        false
    }

    /// Shows them copy `copy`'s world just before the step they will judge.
    fn before_step(&mut self, _copy: usize, _world: &mirl_env::FruitWorld) {}

    /// They watch step `index` (on screen from `index` × their step's
    /// seconds) and may react to it: the signal, and when it comes.
    fn watch(&mut self, index: u64, step: &Transition) -> Option<Signal>;
}

impl<T: Teacher> Person for SimulatedPerson<T> {
    fn watches_world(&self) -> bool {
        self.judge.watches_world()
    }

    fn before_step(&mut self, copy: usize, world: &mirl_env::FruitWorld) {
        SimulatedPerson::before_step(self, copy, world);
    }

    fn watch(&mut self, index: u64, step: &Transition) -> Option<Signal> {
        SimulatedPerson::watch(self, index, step)
    }
}

/// A [`Teacher`] with human faults: silent, wrong or late at the rates of
/// its [`HumanFaults`], every draw from its own seeded stream.
#[derive(Debug, Clone)]
pub struct SimulatedPerson<T: Teacher> {
    judge: T,
    faults: HumanFaults,
    rng: Pcg64Mcg,
}

impl<T: Teacher> SimulatedPerson<T> {
    /// A person who judges like `judge`, with `faults`, drawing from `seed`.
    pub fn new(judge: T, faults: HumanFaults, seed: u64) -> Result<Self, FieldError> {
        faults.validate()?;
        Ok(Self { judge, faults, rng: Pcg64Mcg::seed_from_u64(seed) })
    }

    /// The faults.
    pub fn faults(&self) -> &HumanFaults {
        &self.faults
    }

    /// Shows the person copy `copy`'s world just before the step it will judge.
    pub fn before_step(&mut self, copy: usize, world: &mirl_env::FruitWorld) {
        self.judge.before_step(copy, world);
    }

    /// The person watches step `index` and may react to it.
    pub fn watch(&mut self, index: u64, step: &Transition) -> Option<Signal> {
        let judged = self.judge.feedback(step)?;
        let shown = index as f64 * self.faults.step_seconds;
        let rate = match self.faults.tires_minutes {
            None => self.faults.feedback_probability,
            Some(minutes) => self.faults.feedback_probability * 0.5f64.powf(shown / 60.0 / minutes),
        };
        if !self.rng.random_bool(rate.clamp(0.0, 1.0)) {
            return None;
        }
        let flipped = self.rng.random_bool(self.faults.flip_probability);
        let delay = match self.faults.delay {
            Delay::Fixed { seconds } => seconds,
            Delay::Uniform { min, max } => min + (max - min) * self.rng.random::<f64>(),
            Delay::LogNormal { median, sigma } => {
                // Box-Muller: a standard normal from two uniforms.
                let u = 1.0 - self.rng.random::<f64>();
                let v = self.rng.random::<f64>();
                let z = (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * v).cos();
                (median * (sigma * z).exp()).min(MAX_DELAY_SECONDS)
            }
        };
        Some(Signal {
            value: if flipped { -judged } else { judged },
            time: shown + delay,
            about_step: index,
        })
    }
}

/// Shows every copy's person its copy's world, just before the next step.
pub fn show_worlds<P: Person>(people: &mut [P], env: &mirl_env::VecEnv) {
    if !people.first().is_some_and(|p| p.watches_world()) {
        return;
    }
    for (i, person) in people.iter_mut().enumerate() {
        if let Some(world) = env.world(i) {
            person.before_step(i, world);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::people::credit::CreditWindow;
    use crate::people::teacher::RewardTeacher;

    fn pick(kind: usize) -> Transition {
        Transition { copy: 0, action: 4, picked: Some(kind), env_reward: 0.0, moved_to: None }
    }

    #[test]
    fn each_preset_shows_its_rates() {
        let n = 40_000u64;
        for preset in Preset::ALL {
            let faults = preset.faults();
            // A judge that always approves, so every negative signal is a flip.
            let judge = RewardTeacher::new(vec![1.0]);
            let mut person = SimulatedPerson::new(judge, faults, 11).unwrap();
            let (mut given, mut flipped, mut delays) = (0u64, 0u64, Vec::new());
            for i in 0..n {
                if let Some(s) = person.watch(i, &pick(0)) {
                    given += 1;
                    flipped += u64::from(s.value < 0.0);
                    delays.push(s.time - i as f64 * faults.step_seconds);
                }
            }
            let rate = given as f64 / n as f64;
            let flips = flipped as f64 / given.max(1) as f64;
            let name = preset.name();
            assert!(
                (rate - faults.feedback_probability).abs() < 0.01,
                "{name}: feedback rate {rate}"
            );
            assert!((flips - faults.flip_probability).abs() < 0.015, "{name}: flip rate {flips}");
            let (lo, hi) = match faults.delay {
                Delay::Fixed { seconds } => (seconds, seconds),
                Delay::Uniform { min, max } => (min, max),
                Delay::LogNormal { .. } => unreachable!("no preset of ALL draws a log-normal"),
            };
            assert!(
                delays.iter().all(|&d| d >= lo - 1e-9 && d <= hi + 1e-9),
                "{name}: delay out of range"
            );
            let mean = delays.iter().sum::<f64>() / delays.len() as f64;
            assert!((mean - (lo + hi) / 2.0).abs() < 0.05, "{name}: mean delay {mean}");
        }
        assert_eq!(Preset::Sparse.faults().feedback_probability, 0.1);
        assert_eq!(1.0 - Preset::Inconsistent.faults().flip_probability, 0.55);
    }

    /// Per type: (approvals, disapprovals, silences) of `n` picks of it.
    fn answers(person: &mut dyn Person, types: usize, n: u64) -> Vec<[u64; 3]> {
        let mut counts = vec![[0u64; 3]; types];
        for i in 0..n * types as u64 {
            let kind = (i % types as u64) as usize;
            let at = match person.watch(i, &pick(kind)) {
                Some(s) if s.value > 0.0 => 0,
                Some(_) => 1,
                None => 2,
            };
            counts[kind][at] += 1;
        }
        counts
    }

    fn faultless(preset: Preset) -> PersonSpec {
        let (model, params) = preset.model();
        let faults =
            HumanFaults { feedback_probability: 1.0, flip_probability: 0.0, ..preset.faults() };
        PersonSpec::Custom { name: preset.name().into(), model: model.into(), params, faults }
    }

    const SEEDS: PersonSeeds = PersonSeeds { judge: 3, faults: 4, judge_moves: false };

    #[test]
    fn a_graded_person_approves_by_a_logistic_in_the_weight() {
        let weights = [0.6, 0.1, -0.1, -0.6];
        let mut person = faultless(Preset::Graded).build(&weights, SEEDS).unwrap();
        let n = 20_000;
        // σ(x / 0.25) of x = 1, 1/6, -1/6, -1: 0.982, 0.661, 0.339, 0.018.
        let expected = [0.982014, 0.660622, 0.339378, 0.017986];
        for (kind, [yes, no, silent]) in answers(&mut *person, 4, n).into_iter().enumerate() {
            assert_eq!((yes + no, silent), (n, 0));
            let rate = yes as f64 / n as f64;
            assert!((rate - expected[kind]).abs() < 0.012, "type {kind}: {rate}");
        }
        // The paper's judge never approves the disliked and approves the
        // small like one time in six.
        let mut paper = faultless(Preset::Attentive).build(&weights, SEEDS).unwrap();
        let counts = answers(&mut *paper, 4, n);
        assert!((counts[1][0] as f64 / n as f64 - 1.0 / 6.0).abs() < 0.012);
        assert_eq!(counts[2][0] + counts[3][0], 0);
    }

    #[test]
    fn a_positive_bias_approves_readily_and_disapproves_rarely() {
        let weights = [0.6, 0.1, -0.5];
        let mut person = faultless(Preset::PositiveBias).build(&weights, SEEDS).unwrap();
        let n = 30_000;
        let counts = answers(&mut *person, 3, n);
        let share = |c: u64| c as f64 / n as f64;
        // p = 1, 1/6, 0 -> approved p + (1 - p) / 2; of the rest, half pressed.
        let expected = [[1.0, 0.0, 0.0], [7.0 / 12.0, 5.0 / 24.0, 5.0 / 24.0], [0.5, 0.25, 0.25]];
        for (kind, (got, want)) in counts.iter().zip(expected).enumerate() {
            for (g, w) in got.iter().zip(want) {
                assert!((share(*g) - w).abs() < 0.012, "type {kind}: {got:?} against {want:?}");
            }
        }
    }

    #[test]
    fn a_tiring_person_judges_half_as_often_every_five_minutes() {
        let weights = [0.6, 0.3, 0.1];
        let mut person = PersonSpec::Preset(Preset::Tiring).build(&weights, SEEDS).unwrap();
        // 0.25 s a step: 240 steps a minute; count signals per 5-minute block.
        let per_block = 1_200u64;
        let mut given = [0u64; 3];
        for i in 0..per_block * 3 {
            if person.watch(i, &pick(0)).is_some() {
                given[(i / per_block) as usize] += 1;
            }
        }
        // The rate 0.8 · 2^(-t / 5 min), averaged over each block: 0.8 ·
        // (1 - 2^-1) / ln 2 = 0.577, then half that, then a quarter.
        let expected = [0.5771, 0.2885, 0.1443];
        for (block, (&g, want)) in given.iter().zip(expected).enumerate() {
            let rate = g as f64 / per_block as f64;
            assert!((rate - want).abs() < 0.04, "block {block}: {rate}");
        }
    }

    #[test]
    fn a_varied_delay_is_log_normal_with_a_tail() {
        let mut person = faultless(Preset::VariedDelay).build(&[1.0], SEEDS).unwrap();
        let mut delays: Vec<f64> = (0..40_000u64)
            .filter_map(|i| person.watch(i, &pick(0)).map(|s| s.time - i as f64 * 0.25))
            .collect();
        delays.sort_by(f64::total_cmp);
        let median = delays[delays.len() / 2];
        let past = |t: f64| delays.iter().filter(|&&d| d > t).count() as f64 / delays.len() as f64;
        assert!((median - 0.8).abs() < 0.02, "median {median}");
        // P(delay > t) = 1 - Φ(ln(t / 0.8) / 0.6): 0.064 past 2 s, 0.014 past 3 s.
        assert!((past(2.0) - 0.064).abs() < 0.006, "{}", past(2.0));
        assert!((past(3.0) - 0.014).abs() < 0.003, "{}", past(3.0));
        assert!(delays[0] > 0.0);
    }

    #[test]
    fn a_person_who_judges_moves_watches_the_world() {
        let person = PersonSpec::Preset(Preset::JudgesMoves).build(&[0.6, 0.3], SEEDS).unwrap();
        assert!(person.watches_world());
        let plain = PersonSpec::Preset(Preset::Attentive).build(&[0.6, 0.3], SEEDS).unwrap();
        assert!(!plain.watches_world());
    }

    #[test]
    fn a_person_models_settings_are_read_and_checked_by_name() {
        #[derive(Deserialize)]
        struct Study {
            people: Vec<PersonSpec>,
        }
        let faults = "faults = { feedback_probability = 0.8, flip_probability = 0.05, delay = \
                      { kind = \"lognormal\", median = 0.8, sigma = 0.6 }, step_seconds = 0.25, \
                      tires_minutes = 5.0 }";
        let text = format!(
            "people = [\"graded\", \"varied-delay\", {{ name = \"warm\", model = \"graded\", \
             params = {{ temperature = 0.5 }}, {faults} }}]"
        );
        let study: Study = toml::from_str(&text).unwrap();
        assert_eq!(study.people[0], PersonSpec::Preset(Preset::Graded));
        assert_eq!(study.people[1].faults().delay, Delay::LogNormal { median: 0.8, sigma: 0.6 });
        assert_eq!(study.people[2].params()["temperature"].as_float(), Some(0.5));
        assert_eq!(study.people[2].faults().tires_minutes, Some(5.0));
        let window = CreditWindow::default();
        validate_people(&study.people, &window).unwrap();
        // An unknown setting, a bad value, a setting for a model without any.
        let bad = |model: &str, params: &str| {
            let text = format!(
                "people = [{{ name = \"p\", model = \"{model}\", params = {{ {params} }}, {faults} }}]"
            );
            let study: Study = toml::from_str(&text).unwrap();
            validate_people(&study.people, &window).unwrap_err().to_string()
        };
        let err = bad("graded", "temp = 0.5");
        assert!(err.contains("presets[0]") && err.contains("unknown field `temp`"), "{err}");
        let err = bad("graded", "temperature = -1.0");
        assert!(err.contains("presets[0].params.temperature"), "{err}");
        let err = bad("positive-bias", "bias = 1.5");
        assert!(err.contains("params.bias"), "{err}");
        let err = bad("binary", "bias = 0.5");
        assert!(err.contains("unknown field `bias`"), "{err}");
        let tired = HumanFaults { tires_minutes: Some(0.0), ..Preset::Tiring.faults() };
        assert_eq!(tired.validate().unwrap_err().field, "tires_minutes");
        let wide = HumanFaults {
            delay: Delay::LogNormal { median: 0.8, sigma: 9.0 },
            ..Preset::Tiring.faults()
        };
        assert_eq!(wide.validate().unwrap_err().field, "delay");
    }

    #[test]
    fn people_are_presets_or_custom_faults_in_toml() {
        #[derive(Deserialize)]
        struct Study {
            people: Vec<PersonSpec>,
        }
        let text = r#"people = ["sparse", { name = "mine", faults = { feedback_probability = 0.3, flip_probability = 0.1, delay = { kind = "uniform", min = 0.2, max = 2.0 }, step_seconds = 0.5 } }]"#;
        let study: Study = toml::from_str(text).unwrap();
        assert_eq!(study.people[0], PersonSpec::Preset(Preset::Sparse));
        assert_eq!(study.people[1].name(), "mine");
        assert_eq!(study.people[1].faults().step_seconds, 0.5);
        assert!(toml::from_str::<Study>("people = [\"sloppy\"]").is_err());
    }

    #[test]
    fn silent_judges_stay_silent_and_seeds_repeat() {
        let mut person = SimulatedPerson::new(
            crate::people::teacher::BinaryTeacher::new(&[0.6, 0.3, 0.1], 1),
            Preset::Ideal.faults(),
            2,
        )
        .unwrap();
        let mv = Transition { copy: 0, action: 0, picked: None, env_reward: 0.0, moved_to: None };
        assert_eq!(person.watch(0, &mv), None);
        let draw = |seed| {
            let mut p = SimulatedPerson::new(
                RewardTeacher::new(vec![0.6, 0.3, 0.1]),
                Preset::Late.faults(),
                seed,
            )
            .unwrap();
            (0..50).map(|i| p.watch(i, &pick((i % 3) as usize))).collect::<Vec<_>>()
        };
        assert_eq!(draw(4), draw(4));
        assert_ne!(draw(4), draw(5));
        let bad = HumanFaults { feedback_probability: 1.5, ..Preset::Ideal.faults() };
        assert!(
            SimulatedPerson::new(RewardTeacher::new(vec![1.0]), bad, 0).unwrap_err().field
                == "feedback_probability"
        );
    }
}
