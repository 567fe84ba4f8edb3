//! The seams a newcomer adds to (issue 25), each shown by a toy written
//! here: a learner of one's own (`mirl::session::rules::Rule`), taught by
//! a simulated person through the session's own loop (the one the studies
//! measure with), whose session replays from the records bit for bit; and
//! a person model of one's own (`mirl::person::Person`) teaching a
//! built-in learner through the same loop.

use std::path::Path;

use mirl::config::Config;
use mirl::credit::Credit;
use mirl::infer::Exploration;
use mirl::nn::FusedMlp;
use mirl::person::{Person, Preset, Signal, SimulatedPerson};
use mirl::rollout::HeldStep;
use mirl::session::rules::{IsFinal, Rule, ShownSteps, let_go_final};
use mirl::session::{SessionLearner, SimulatedClock, simulate};
use mirl::teacher::{BinaryTeacher, Transition};

/// A toy learner: it keeps the pre-trained network and a tally of the
/// credit each step got, one update per signal that credited any step and
/// one per step let go with credit.
struct Tally {
    net: FusedMlp,
    credited: f64,
    released: u64,
}

impl Rule for Tally {
    fn name(&self) -> &str {
        "tally"
    }

    fn stepped(&mut self, _: u64, _: &mut HeldStep, _: &[f32], _: bool) -> u64 {
        0
    }

    fn signal(&mut self, value: f32, credits: &[Credit], shown: &mut ShownSteps) -> u64 {
        let first = shown.front().map_or(0, |s| s.index);
        for c in credits {
            if let Some(s) = shown.get_mut((c.step - first) as usize) {
                s.credited += f64::from(value) * c.weight;
            }
        }
        u64::from(!credits.is_empty())
    }

    fn release(&mut self, shown: &mut ShownSteps, is_final: IsFinal, _steps: u64) -> u64 {
        let_go_final(shown, is_final, |s| {
            if s.credited == 0.0 {
                return 0;
            }
            self.credited += s.credited;
            self.released += 1;
            1
        })
    }

    fn network(&self) -> &FusedMlp {
        &self.net
    }
}

fn learner(config: &Config) -> SessionLearner {
    let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 1).unwrap();
    let rule = Tally { net, credited: 0.0, released: 0 };
    SessionLearner::with_rule(Path::new("toy"), config.clone(), config.to_toml(), 2, Box::new(rule))
        .unwrap()
}

#[test]
fn a_learner_of_ones_own_is_taught_through_the_sessions_loop_and_replays() {
    let config = Config::default();
    let mut taught = learner(&config);
    assert_eq!(taught.kind_name(), "tally");
    assert_eq!(taught.kind(), None, "not one of the built-in three");
    let judge = BinaryTeacher::new(&[0.9, 0.2, -0.6], 3);
    let person = SimulatedPerson::new(judge, Preset::Ideal.faults(), 4).unwrap();
    let clock = SimulatedClock {
        step_seconds: 0.25,
        max_steps: 3_000,
        env_seed: 5,
        acting_seed: 6,
        keep_records: true,
    };
    let mut signals = 0;
    let records = simulate(&mut taught, person, clock, Exploration::Thompson, |_, point| {
        signals = point.signals;
        Ok((point.signals < 30, None))
    })
    .unwrap();
    assert!(signals >= 30, "the person gave {signals} signals");
    assert!(
        taught.updates() >= 30,
        "each signal that credited a step counted: {}",
        taught.updates()
    );
    // Its records, fed again to a fresh learner of the same rule, give the
    // same updates and the same checkpoint, bit for bit.
    let mut replayed = learner(&config);
    for record in &records {
        replayed.feed(record).unwrap();
    }
    assert_eq!(replayed.updates(), taught.updates());
    assert_eq!(replayed.stats(), taught.stats());
    let path = Path::new("toy.safetensors");
    assert_eq!(replayed.checkpoint_bytes(path).unwrap(), taught.checkpoint_bytes(path).unwrap());
}

/// A toy person: approves every pick of the first type and disapproves
/// every other pick, half a second after the step (each step on screen a
/// quarter second), and says nothing of moves.
struct LikesTheFirst;

impl Person for LikesTheFirst {
    fn watch(&mut self, index: u64, step: &Transition) -> Option<Signal> {
        let kind = step.picked?;
        let value = if kind == 0 { 1.0 } else { -1.0 };
        Some(Signal { value, time: index as f64 * 0.25 + 0.5, about_step: index })
    }
}

#[test]
fn a_person_model_of_ones_own_teaches_a_built_in_learner_through_the_sessions_loop() {
    let mut config = Config::default();
    config.experiment.pretrain_tasks =
        mirl::config::PretrainTasks::AnyPreference(mirl_env::WeightRange::default());
    let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 1).unwrap();
    let toml = config.to_toml();
    let mut learner =
        SessionLearner::new(Path::new("toy-person"), config, toml, mirl::Learner::Infer, 2, net)
            .unwrap();
    let clock = SimulatedClock {
        step_seconds: 0.25,
        max_steps: 20_000,
        env_seed: 5,
        acting_seed: 6,
        keep_records: false,
    };
    simulate(&mut learner, LikesTheFirst, clock, Exploration::Thompson, |_, point| {
        Ok((point.signals < 40, None))
    })
    .unwrap();
    let stats = learner.stats();
    assert!(stats.approvals > 0 && stats.disapprovals > 0, "{stats:?}");
    assert_eq!(stats.signals(), 40);
    // What it believes is what the toy person does: the first type liked,
    // the others not.
    let mean = learner.belief().unwrap().mean();
    assert!(mean[0] > mean[1] && mean[0] > mean[2], "{mean:?}");
    assert!(mean[0] > 0.0, "{mean:?}");
}
