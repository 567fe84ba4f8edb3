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

mod faults;
mod models;
mod presets;

pub use faults::{Delay, HumanFaults};
pub use models::{
    BINARY, GRADED, JUDGES_MOVES, POSITIVE_BIAS, PersonModel, PersonSeed, PersonSeeds,
};
pub use presets::{PersonSpec, Preset, validate_people};

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::FieldError;
use crate::people::credit::MAX_DELAY_SECONDS;
use crate::people::teacher::{Teacher, Transition};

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
    use super::faults::*;
    use super::models::*;
    use super::presets::*;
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
