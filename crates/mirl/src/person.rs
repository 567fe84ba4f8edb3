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

use crate::credit::{CreditWindow, MAX_DELAY_SECONDS};
use crate::field::{FieldError, positive, probability};
use crate::registry::{NameTaken, Named, Registry};
use crate::teacher::{BinaryTeacher, Teacher, Transition};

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
}

/// Named fault settings, after what they model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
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
}

impl Preset {
    /// Every preset, in order.
    pub const ALL: [Preset; 5] =
        [Preset::Ideal, Preset::Attentive, Preset::Sparse, Preset::Inconsistent, Preset::Late];

    /// Its name in configs and results.
    pub fn name(self) -> &'static str {
        match self {
            Preset::Ideal => "ideal",
            Preset::Attentive => "attentive",
            Preset::Sparse => "sparse",
            Preset::Inconsistent => "inconsistent",
            Preset::Late => "late",
        }
    }

    /// The faults it stands for.
    pub fn faults(self) -> HumanFaults {
        let quick = Delay::Uniform { min: 0.2, max: 1.0 };
        let (feedback_probability, flip_probability, delay) = match self {
            Preset::Ideal => (1.0, 0.0, Delay::Fixed { seconds: 0.3 }),
            Preset::Attentive => (0.8, 0.05, quick),
            Preset::Sparse => (0.1, 0.05, quick),
            Preset::Inconsistent => (0.8, 0.45, quick),
            Preset::Late => (0.8, 0.05, Delay::Uniform { min: 0.2, max: 4.0 }),
        };
        HumanFaults { feedback_probability, flip_probability, delay, step_seconds: 0.25 }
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

    /// The name of its person model (`binary` for a preset).
    pub fn model_name(&self) -> &str {
        match self {
            PersonSpec::Preset(_) => BINARY.name,
            PersonSpec::Custom { model, .. } => model,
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
        Ok((model.build)(PersonSeed { weights, faults, seeds: seed })?)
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
    /// The seeds of their draws.
    pub seeds: PersonSeeds,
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
        let judge = BinaryTeacher::new(seed.weights, seed.seeds.judge);
        let judge = if seed.seeds.judge_moves { judge.judging_moves() } else { judge };
        Ok(Box::new(SimulatedPerson::new(judge, seed.faults, seed.seeds.faults)?))
    },
};

/// The person models: [`BINARY`], then those registered.
static MODELS: Registry<PersonModel> = Registry::new(&[BINARY]);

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
        let fine = match self.delay {
            Delay::Fixed { seconds } => (0.0..=MAX_DELAY_SECONDS).contains(&seconds),
            Delay::Uniform { min, max } => min >= 0.0 && max >= min && max <= MAX_DELAY_SECONDS,
        };
        if fine {
            Ok(())
        } else {
            Err(FieldError::new(
                "delay",
                format!("must lie in 0..={MAX_DELAY_SECONDS} s, with min <= max"),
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
        if !self.rng.random_bool(self.faults.feedback_probability) {
            return None;
        }
        let flipped = self.rng.random_bool(self.faults.flip_probability);
        let delay = match self.faults.delay {
            Delay::Fixed { seconds } => seconds,
            Delay::Uniform { min, max } => min + (max - min) * self.rng.random::<f64>(),
        };
        Some(Signal {
            value: if flipped { -judged } else { judged },
            time: index as f64 * self.faults.step_seconds + delay,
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
    use crate::teacher::RewardTeacher;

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
            crate::teacher::BinaryTeacher::new(&[0.6, 0.3, 0.1], 1),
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
