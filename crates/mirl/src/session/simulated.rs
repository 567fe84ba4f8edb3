//! A session with a simulated person instead of a front end, on a scripted
//! clock and on one thread: the records a live session would write, fed
//! straight to a [`SessionLearner`]. The studies use it to measure the
//! learners a person would meet (`a2c`, `tamer`, `infer`) in signals, by
//! the very code that learns in `mirl teach`.

use mirl_env::Env;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use super::{SessionError, SessionLearner};
use crate::base::streams::Stream;
use crate::learn::infer::Exploration;
use crate::people::person::Person;
use crate::people::teacher::Transition;
use crate::session::log::Record;

/// The clock and seeds of a simulated session.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SimulatedClock {
    /// Seconds each step (and each episode's first state) is on screen.
    pub step_seconds: f64,
    /// The most steps the person watches.
    pub max_steps: u64,
    /// Seed of the episodes' layouts.
    pub env_seed: u64,
    /// Seed of the robot's action sampling and (for `infer`) its draws.
    pub acting_seed: u64,
    /// Return every record fed (`mirl bench signal` times them again).
    pub keep_records: bool,
}

/// Where a simulated session stands after a signal or a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SessionPoint {
    /// Signals given so far.
    pub signals: u64,
    /// Steps shown so far.
    pub steps: u64,
    /// Whether a signal (else a step) just came.
    pub signal: bool,
}

/// Runs a session of `person` teaching `learner`: the robot acts by the
/// learner's latest policy (an `infer` robot told, each episode, a draw
/// from the posterior or its mean, as `exploration` says), the person
/// watches each step and signals after their delay, and each signal is fed
/// when its time comes. After each signal and each step `after` is called;
/// it returns whether to go on, and may hand a new person to judge from
/// then on (a person who changes their mind). Ends the session at the end.
/// Returns the records fed, if the clock says to keep them.
pub fn simulate<P: Person>(
    learner: &mut SessionLearner,
    mut person: P,
    clock: SimulatedClock,
    exploration: Exploration,
    mut after: impl FnMut(&SessionLearner, SessionPoint) -> Result<(bool, Option<P>), SessionError>,
) -> Result<Vec<Record>, SessionError> {
    let mut kept = Vec::new();
    let mut feed = |learner: &mut SessionLearner, record: Record| {
        learner.feed(&record)?;
        if clock.keep_records {
            kept.push(record);
        }
        Ok::<_, SessionError>(())
    };
    let mut world = learner.world().clone();
    let mut obs = world.observation();
    let mut acting = Pcg64Mcg::seed_from_u64(Stream::SessionActing(0).seed(clock.acting_seed));
    let mut telling = Pcg64Mcg::seed_from_u64(Stream::SessionTelling(0).seed(clock.acting_seed));
    let mut policy = learner.policy();
    let mut version = learner.updates();
    let (mut t, mut shown, mut episodes, mut given) = (0.0f64, 0u64, 0u64, 0u64);
    // (time, value) of signals not yet due, in time order.
    let mut pending: Vec<(f64, f32)> = Vec::new();
    let mut going = true;
    while going && shown < clock.max_steps {
        t += clock.step_seconds;
        // Signals due before this frame, in their time order.
        while going && pending.first().is_some_and(|&(time, _)| time <= t) {
            let (time, value) = pending.remove(0);
            feed(learner, Record::Signal { value, time })?;
            given += 1;
            let point = SessionPoint { signals: given, steps: shown, signal: true };
            let (go_on, new_person) = after(learner, point)?;
            going = go_on;
            if let Some(new_person) = new_person {
                person = new_person;
            }
        }
        if !going {
            break;
        }
        if learner.updates() != version {
            policy = learner.policy();
            version = learner.updates();
        }
        if world.needs_reset() {
            let told = learner.belief().map(|belief| belief.told(exploration, &mut telling));
            if let Some(told) = &told {
                super::tell_world(&mut world, told)?;
            }
            let seed = Stream::SessionEpisode(episodes).seed(clock.env_seed);
            world.reset(Some(seed), &mut obs)?;
            let layout = world.layout();
            feed(learner, Record::Episode { index: episodes, time: t, layout, told })?;
            episodes += 1;
            continue;
        }
        person.before_step(0, &world);
        let action = policy.act(&world, &obs, &mut acting);
        let step = world.step(action, &mut obs)?;
        let record =
            Record::Step { index: shown, action: action as u8, time: t, picked: step.picked };
        feed(learner, record)?;
        let moved_to = (!step.done()).then(|| world.agent());
        let seen =
            Transition { copy: 0, action, picked: step.picked, env_reward: step.reward, moved_to };
        if let Some(signal) = person.watch(shown, &seen) {
            // The person's delay, from the moment this step appeared.
            let delay = (signal.time - shown as f64 * clock.step_seconds).max(0.0);
            let at = pending.partition_point(|&(time, _)| time <= t + delay);
            pending.insert(at, (t + delay, signal.value));
        }
        shown += 1;
        let (go_on, new_person) =
            after(learner, SessionPoint { signals: given, steps: shown, signal: false })?;
        going = go_on;
        if let Some(new_person) = new_person {
            person = new_person;
        }
    }
    feed(learner, Record::End { time: t })?;
    Ok(kept)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Config, PretrainTasks};
    use crate::learn::learner::Learner;
    use crate::nn::FusedMlp;
    use crate::people::person::Preset;
    use crate::people::person::SimulatedPerson;
    use crate::people::teacher::BinaryTeacher;
    use std::path::Path;

    fn learner(kind: Learner) -> SessionLearner {
        learner_with(kind, None)
    }

    fn learner_with(
        kind: Learner,
        silence: Option<crate::learn::infer::Silence>,
    ) -> SessionLearner {
        let mut config = Config::default();
        config.session.infer.silence = silence;
        config.experiment.pretrain_tasks =
            PretrainTasks::AnyPreference(mirl_env::WeightRange::default());
        let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 1).unwrap();
        let toml = config.to_toml();
        SessionLearner::new(Path::new("simulated"), config, toml, kind, 2, net).unwrap()
    }

    /// A step every 0.25 s, up to 20,000, fixed seeds.
    fn test_clock() -> SimulatedClock {
        SimulatedClock {
            step_seconds: 0.25,
            max_steps: 20_000,
            env_seed: 5,
            acting_seed: 6,
            keep_records: false,
        }
    }

    fn run(kind: Learner, change: Option<u64>) -> (Vec<SessionPoint>, SessionLearner) {
        let mut l = learner(kind);
        let judge = BinaryTeacher::new(&[0.9, 0.2, -0.6], 3);
        let person = SimulatedPerson::new(judge, Preset::Ideal.faults(), 4).unwrap();
        let clock = test_clock();
        let mut points = Vec::new();
        simulate(&mut l, person, clock, Exploration::Thompson, |_, point| {
            if !point.signal {
                return Ok((true, None));
            }
            points.push(point);
            let changed = (Some(point.signals) == change).then(|| {
                let judge = BinaryTeacher::new(&[-0.6, 0.2, 0.9], 7);
                SimulatedPerson::new(judge, Preset::Ideal.faults(), 8).unwrap()
            });
            Ok((point.signals < 60, changed))
        })
        .unwrap();
        (points, l)
    }

    #[test]
    fn a_simulated_person_teaches_each_learner_through_its_records() {
        for kind in [Learner::A2C, Learner::TAMER, Learner::INFER] {
            let (points, l) = run(kind, None);
            // It stops where told, after signals 1, 2, ..., 60 in order.
            assert_eq!(points.len(), 60, "{kind}");
            assert!(points.iter().enumerate().all(|(i, p)| p.signals == i as u64 + 1));
            assert!(points.windows(2).all(|w| w[0].steps <= w[1].steps));
            assert_eq!(l.stats().signals(), 60);
            assert!(l.updates() > 0, "{kind}");
        }
        // The infer learner has learnt what the person likes.
        let (_, l) = run(Learner::INFER, None);
        let liked = l.belief().unwrap().liked();
        assert!(liked[0] > 0.9 && liked[2] < 0.2, "{liked:?}");
        // Same seeds, same run.
        assert_eq!(run(Learner::A2C, None).0, run(Learner::A2C, None).0);
    }

    #[test]
    fn an_infer_robot_is_told_a_draw_or_the_mean_as_exploration_says() {
        let told = |exploration| {
            let mut l = learner(Learner::INFER);
            let prior_mean: Vec<f32> =
                l.belief().unwrap().mean().iter().map(|&v| v as f32).collect();
            let judge = BinaryTeacher::new(&[0.9, 0.2, -0.6], 3);
            let person = SimulatedPerson::new(judge, Preset::Ideal.faults(), 4).unwrap();
            let clock = SimulatedClock { keep_records: true, ..test_clock() };
            let records =
                simulate(&mut l, person, clock, exploration, |_, p| Ok((p.signals < 30, None)))
                    .unwrap();
            let told: Vec<Vec<f32>> = records
                .iter()
                .filter_map(|r| match r {
                    Record::Episode { told, .. } => told.clone(),
                    _ => None,
                })
                .collect();
            (prior_mean, told)
        };
        let (prior_mean, exploit) = told(Exploration::Exploit);
        let (_, thompson) = told(Exploration::Thompson);
        assert!(exploit.len() > 3 && thompson.len() > 3, "{} {}", exploit.len(), thompson.len());
        // Exploiting, the first episode is told the prior's mean; drawing,
        // a particle, and another one each episode.
        assert_eq!(exploit[0], prior_mean);
        assert_ne!(thompson[0], prior_mean);
        assert!(thompson.windows(2).all(|w| w[0] != w[1]));
    }

    #[test]
    fn a_silence_model_reads_the_picks_no_signal_spoke_about() {
        // The sparse person says nothing about most picks.
        let silence = crate::learn::infer::Silence { after_approval: 0.7, after_disapproval: 0.6 };
        let mut l = learner_with(Learner::INFER, Some(silence));
        let judge = BinaryTeacher::new(&[0.9, 0.2, -0.6], 3);
        let person = SimulatedPerson::new(judge, Preset::Sparse.faults(), 4).unwrap();
        let clock = test_clock();
        simulate(&mut l, person, clock, Exploration::Thompson, |_, p| Ok((p.signals < 30, None)))
            .unwrap();
        let belief = l.belief().unwrap();
        assert!(belief.silences() > 10, "{}", belief.silences());
        // Without the model the same session reads none.
        let (_, plain) = run(Learner::INFER, None);
        assert_eq!(plain.belief().unwrap().silences(), 0);
    }

    #[test]
    fn a_new_person_takes_over_where_asked() {
        let (_, l) = run(Learner::INFER, Some(20));
        let liked = l.belief().unwrap().liked();
        // 20 signals one way, 40 the other: blueberries now look liked
        // more than before, strawberries less.
        let (_, fixed) = run(Learner::INFER, None);
        let before = fixed.belief().unwrap().liked();
        assert!(liked[2] > before[2] && liked[0] < before[0], "{liked:?} vs {before:?}");
    }
}
