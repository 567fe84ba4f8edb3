//! A2C must solve toy problems with known answers within small budgets.

use mirl::learn::a2c::{A2c, A2cConfig};
use mirl::learn::train_log::TrainOptions;
use mirl::people::teacher::TaskReward;
use mirl::robot::eval::{PolicyMode, evaluate};
use mirl_env::{Action, TaskSet, VecEnv, WorldConfig};

/// A corridor: 1 x 6 cells, one fruit worth 1, a step costs 0.05. The
/// optimal robot walks straight to the fruit and picks it: with the robot
/// and the fruit on distinct random cells the mean distance is 7/3, so the
/// optimal mean return is 1 - 0.05 * (7/3 + 1) = 0.833. A random robot
/// scores far below (it wanders for most of the 30 steps).
pub(crate) fn corridor() -> WorldConfig {
    WorldConfig {
        width: 6,
        height: 1,
        fruit_types: vec!["fruit".into()],
        fruits_per_type: 1,
        max_steps: 30,
        step_reward: -0.05,
        ..WorldConfig::default()
    }
}

#[test]
fn a2c_learns_the_corridor() {
    let world = corridor();
    let tasks = TaskSet::pretraining(&world).unwrap();
    let config = A2cConfig::default();
    let mut env = VecEnv::new(&world, tasks.clone(), config.copies, 1).unwrap();
    let net = config.network(env.observation_len(), Action::COUNT, 2).unwrap();
    let mut eval_net = net.clone();
    let random =
        evaluate(&mut eval_net, &world, &tasks, 16, 400, PolicyMode::Stochastic, 9).unwrap();
    let mut learner = A2c::new(config, net, 3);
    let options = TrainOptions { budget: 150_000, log_every: 10_000, window: 100 };
    let log = learner.train(&mut env, &mut TaskReward, options, &mut |_, _| {}).unwrap();
    assert!(log.diverged.is_none());
    let mut net = learner.into_model();
    let greedy = evaluate(&mut net, &world, &tasks, 16, 400, PolicyMode::Greedy, 9).unwrap();
    eprintln!("random {:.3}, trained greedy {:.3}", random.mean_return, greedy.mean_return);
    assert!(random.mean_return < 0.3, "a random robot should do badly: {}", random.mean_return);
    assert!(
        greedy.mean_return > 0.78,
        "A2C should walk straight to the fruit: {}",
        greedy.mean_return
    );
}

#[test]
fn training_is_deterministic() {
    let world = corridor();
    let tasks = TaskSet::pretraining(&world).unwrap();
    let run = || {
        let config = A2cConfig::default();
        let mut env = VecEnv::new(&world, tasks.clone(), config.copies, 5).unwrap();
        let net = config.network(env.observation_len(), Action::COUNT, 6).unwrap();
        let mut learner = A2c::new(config, net, 7);
        let options = TrainOptions { budget: 8_000, log_every: 800, window: 20 };
        let log = learner.train(&mut env, &mut TaskReward, options, &mut |_, _| {}).unwrap();
        (learner.into_model().parameters().to_vec(), format!("{:?}", log.rows))
    };
    assert_eq!(run(), run());
}

#[test]
fn a_learner_starts_with_fresh_optimiser_state() {
    // A network that has trained carries RMSprop's averages; a learner
    // that takes it over (fine-tuning, the teachers study's pre-trained
    // start) must begin as from a fresh optimiser, or "pre-trained vs
    // scratch" compares optimiser states too.
    use mirl::learn::tamer::{DeepTamer, TamerConfig};
    use mirl::nn::ActorCritic;
    let world = corridor();
    let tasks = TaskSet::pretraining(&world).unwrap();
    let config = A2cConfig::default();
    let mut env = VecEnv::new(&world, tasks.clone(), config.copies, 1).unwrap();
    let net = config.network(env.observation_len(), Action::COUNT, 2).unwrap();
    let options = TrainOptions { budget: 2_000, log_every: 1_000, window: 20 };
    let mut trained = A2c::new(config.clone(), net, 3);
    trained.train(&mut env, &mut TaskReward, options, &mut |_, _| {}).unwrap();
    let used = trained.into_model();
    let mut reset = used.clone();
    reset.reset_optimizer();
    let after = |net: mirl::nn::FusedMlp| {
        let mut env = VecEnv::new(&world, tasks.clone(), config.copies, 5).unwrap();
        let mut a2c = A2c::new(config.clone(), net, 6);
        a2c.train(&mut env, &mut TaskReward, options, &mut |_, _| {}).unwrap();
        a2c.into_model().parameters().to_vec()
    };
    assert!(after(used.clone()) == after(reset.clone()), "A2C kept the optimiser state");
    // Deep TAMER too: one regression step from either start.
    let tamer_step = |net: mirl::nn::FusedMlp| {
        let mut tamer = DeepTamer::new(TamerConfig::default(), net, 7).unwrap();
        let obs = env.observations()[..tamer.network().obs_len()].to_vec();
        tamer.credit_one(&obs, 4, 1.0, 1.0);
        tamer.into_network().parameters().to_vec()
    };
    assert!(tamer_step(used) == tamer_step(reset), "Deep TAMER kept the optimiser state");
}

mod from_people {
    use super::corridor;
    use mirl::learn::a2c::{A2c, A2cConfig};
    use mirl::learn::train_log::TrainOptions;
    use mirl::people::credit::CreditWindow;
    use mirl::people::person::{Preset, SimulatedPerson};
    use mirl::people::teacher::BinaryTeacher;
    use mirl::people::watching::FeedbackOptions;
    use mirl::robot::eval::{PolicyMode, evaluate};
    use mirl_env::{Action, TaskSet, VecEnv};

    fn train(window: CreditWindow, budget: u64) -> (f64, u64, Vec<f32>) {
        let world = corridor();
        let tasks = TaskSet::pretraining(&world).unwrap();
        let config = A2cConfig::default();
        let mut env = VecEnv::new(&world, tasks.clone(), config.copies, 1).unwrap();
        let net = config.network(env.observation_len(), Action::COUNT, 2).unwrap();
        let mut people: Vec<_> = (0..config.copies as u64)
            .map(|i| {
                let judge = BinaryTeacher::new(&[1.0], 100 + i);
                SimulatedPerson::new(judge, Preset::Ideal.faults(), 200 + i).unwrap()
            })
            .collect();
        let mut learner = A2c::new(config, net, 3);
        let feedback = FeedbackOptions { window, step_seconds: 0.25 };
        let options = TrainOptions { budget, log_every: 10_000, window: 100 };
        let log = learner
            .train_from_people(&mut env, &mut people, feedback, options, &mut |_| {})
            .unwrap();
        assert!(log.diverged.is_none());
        let mut net = learner.into_model();
        let greedy = evaluate(&mut net, &world, &tasks, 16, 400, PolicyMode::Greedy, 9).unwrap();
        (greedy.mean_return, log.signals, net.parameters().to_vec())
    }

    #[test]
    fn a2c_learns_from_a_held_back_person_whose_delay_the_window_knows() {
        // The ideal person answers 0.3 s after a step appears; a window of
        // 0.05-0.3 s credits exactly that step, so the feedback is the pick
        // reward, only late: A2C must still learn the corridor.
        let (greedy, signals, _) = train(CreditWindow { min_delay: 0.05, max_delay: 0.3 }, 150_000);
        eprintln!("greedy return {greedy:.3} from {signals} signals");
        assert!(signals > 1000, "the person approved the picks: {signals}");
        assert!(greedy > 0.7, "A2C should learn to walk to the fruit and pick it: {greedy}");
    }

    #[test]
    fn learning_from_people_is_deterministic() {
        let window = CreditWindow::default();
        assert_eq!(train(window, 6_000), train(window, 6_000));
    }
}

mod deep_tamer {
    use super::corridor;
    use mirl::learn::a2c::A2cConfig;
    use mirl::learn::tamer::{DeepTamer, TamerConfig};
    use mirl::learn::train_log::TrainOptions;
    use mirl::nn::{ActorCritic, FusedMlp, MlpShape, OptimizerConfig};
    use mirl::people::credit::CreditWindow;
    use mirl::people::person::{Preset, SimulatedPerson};
    use mirl::people::teacher::{Teacher, Transition};
    use mirl::people::watching::FeedbackOptions;
    use mirl_env::{Action, Cell, FruitWorld, Layout, Task, TaskSet, VecEnv};

    /// Approves a pick that finds a fruit, disapproves one that finds none,
    /// says nothing about moves: the known answer is "pick on a fruit".
    struct PickJudge;

    impl Teacher for PickJudge {
        fn name(&self) -> &str {
            "pick-judge"
        }
        fn feedback(&mut self, step: &Transition) -> Option<f32> {
            match (step.action == Action::Pick.index(), step.picked) {
                (true, Some(_)) => Some(1.0),
                (true, None) => Some(-1.0),
                _ => None,
            }
        }
    }

    #[test]
    fn weighted_regression_fits_known_targets() {
        let shape = MlpShape { obs_len: 4, hidden: vec![16], actions: 3 };
        let adam = OptimizerConfig::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 };
        let mut net = FusedMlp::new(shape, adam, 1).unwrap();
        let obs = [1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0];
        let actions = [0u8, 2, 1];
        let targets = [1.0f32, -1.0, 0.5];
        // A zero weight leaves a sample out of the loss.
        let weights = [1.0f32, 1.0, 0.0];
        let first = net.regression_step(&obs, &actions, &targets, &weights, 1e-2, 10.0);
        let mut last = first;
        for _ in 0..500 {
            last = net.regression_step(&obs, &actions, &targets, &weights, 1e-2, 10.0);
        }
        assert!(last < 1e-3 && last < first / 100.0, "loss {first} -> {last}");
        let (h, _) = net.forward(&obs);
        assert!((h[0] - 1.0).abs() < 0.05 && (h[3 + 2] + 1.0).abs() < 0.05, "{h:?}");
    }

    #[test]
    fn deep_tamer_learns_to_pick_what_the_person_approves() {
        let world = corridor();
        let tasks = TaskSet::pretraining(&world).unwrap();
        let copies = 16;
        let mut env = VecEnv::new(&world, tasks.clone(), copies, 4).unwrap();
        let net = A2cConfig::default().network(env.observation_len(), Action::COUNT, 5).unwrap();
        let untrained = net.clone();
        let mut people: Vec<_> = (0..copies as u64)
            .map(|i| SimulatedPerson::new(PickJudge, Preset::Ideal.faults(), 50 + i).unwrap())
            .collect();
        let mut tamer = DeepTamer::new(TamerConfig::default(), net, 6).unwrap();
        // The ideal person answers 0.3 s after a step appears: this window credits that step.
        let feedback = FeedbackOptions {
            window: CreditWindow { min_delay: 0.05, max_delay: 0.3 },
            step_seconds: 0.25,
        };
        let options = TrainOptions { budget: 48_000, log_every: 8_000, window: 50 };
        let log = tamer.train(&mut env, &mut people, feedback, options, &mut |_| {}).unwrap();
        assert!(log.signals > 100, "{} signals", log.signals);
        let mut net = tamer.into_network();
        let mut untrained = untrained;
        let task: Task = tasks.tasks()[0].clone();
        let mut world_one = FruitWorld::new(&world, &task).unwrap();
        let mut obs = vec![0.0; world.observation_len()];
        let mut picks_trained = 0;
        let mut picks_untrained = 0;
        for x in 0..6u32 {
            let layout = Layout { agent: Cell(x, 0), fruits: vec![(Cell(x, 0), 0)] };
            world_one.reset_to(&layout, &mut obs).unwrap();
            let pick = Action::Pick.index();
            let best = |h: &[f32]| (0..5).max_by(|&a, &b| h[a].total_cmp(&h[b])).unwrap();
            picks_trained += usize::from(best(net.forward(&obs).0) == pick);
            picks_untrained += usize::from(best(untrained.forward(&obs).0) == pick);
        }
        eprintln!(
            "on the fruit, H's best action is pick in {picks_trained}/6 cells (untrained {picks_untrained}/6), {} signals",
            log.signals
        );
        assert_eq!(picks_trained, 6, "H(s, pick) should top every other action on a fruit");
        // Off the fruit a pick was disapproved: H must not prefer it there.
        for x in 0..6u32 {
            let layout = Layout { agent: Cell(x, 0), fruits: vec![(Cell((x + 3) % 6, 0), 0)] };
            world_one.reset_to(&layout, &mut obs).unwrap();
            let h = net.forward(&obs).0.to_vec();
            assert!(h[Action::Pick.index()] < 0.0, "cell {x}: H = {h:?}");
        }
    }

    /// Approves every step: each signal is worth 1, so the credit a
    /// learner receives, over the signals given, is the share of each
    /// signal's window it credited.
    struct ApprovesAll;
    impl mirl::people::teacher::Teacher for ApprovesAll {
        fn name(&self) -> &str {
            "approves-all"
        }
        fn feedback(&mut self, _: &mirl::people::teacher::Transition) -> Option<f32> {
            Some(1.0)
        }
    }

    #[test]
    fn a2c_credits_the_whole_window_of_a_late_signal() {
        // A person 3 s late: the signal about step i comes at 0.25 i + 3 s,
        // and credits steps shown in [0.25 i - 1, 0.25 i + 2.8] s, eleven of
        // which are shown after step i. Entered into the ledger when it was
        // drawn (right after step i), only 1.25 / 3.8 = 33 % of it reached
        // its steps; held until its time, all of it does (but for the
        // session's first and last seconds).
        use mirl::people::person::{Delay, HumanFaults};
        let world = corridor();
        let tasks = TaskSet::pretraining(&world).unwrap();
        let config = A2cConfig { copies: 1, ..A2cConfig::default() };
        let mut env = VecEnv::new(&world, tasks, 1, 1).unwrap();
        let net = config.network(env.observation_len(), Action::COUNT, 2).unwrap();
        let faults = HumanFaults {
            feedback_probability: 1.0,
            flip_probability: 0.0,
            delay: Delay::Fixed { seconds: 3.0 },
            step_seconds: 0.25,
            tires_minutes: None,
        };
        let mut people = vec![SimulatedPerson::new(ApprovesAll, faults, 4).unwrap()];
        let mut learner = mirl::learn::a2c::A2c::new(config, net, 3);
        let feedback = FeedbackOptions { window: CreditWindow::default(), step_seconds: 0.25 };
        let options = TrainOptions { budget: 2_000, log_every: 1_000, window: 100 };
        let log = learner
            .train_from_people(&mut env, &mut people, feedback, options, &mut |_| {})
            .unwrap();
        let share = log.credit_received / log.signals as f64;
        assert_eq!(log.signals, 2_000);
        // 2,000 signals; the last 12 are not yet due and the last 16 steps
        // not yet final at the end, the first 4 lose what falls before 0 s.
        assert!(share > 0.97, "credited {share:.3} of each signal");
    }
}

/// The sparse first layer (the default) and the dense one (the reference)
/// learn alike: over four seeds, the learning curve (mean return in each
/// fifth of the run) is the same within a tenth of what the run learns, and
/// both learn. The task's descriptor (0.7, 0.3) is not 0 or 1, so the two
/// sum differently (on 0/1 inputs they agree to the bit) and each seed's
/// two runs drift apart: only the curves across seeds are compared.
#[test]
fn sparse_and_dense_first_layers_learn_alike_across_seeds() {
    use mirl::nn::FirstLayer;
    let world = WorldConfig {
        width: 4,
        height: 3,
        fruit_types: vec!["a".into(), "b".into()],
        fruits_per_type: 1,
        max_steps: 20,
        step_reward: -0.02,
        ..WorldConfig::default()
    };
    let task = mirl_env::Task::personalisation(&world, &[0.7, 0.3]).unwrap();
    let tasks = TaskSet::single(task, 2).unwrap();
    let budget = 120_000u64;
    let curve = |first_layer: FirstLayer| {
        let mut fifths = vec![0.0; 5];
        for seed in 0..4u64 {
            let config = A2cConfig { first_layer, ..A2cConfig::default() };
            let mut env = VecEnv::new(&world, tasks.clone(), config.copies, 10 + seed).unwrap();
            let net = config.network(env.observation_len(), Action::COUNT, 20 + seed).unwrap();
            let mut learner = A2c::new(config, net, 30 + seed);
            let options = TrainOptions { budget, log_every: 20_000, window: 100 };
            let log = learner.train(&mut env, &mut TaskReward, options, &mut |_, _| {}).unwrap();
            assert!(log.diverged.is_none());
            for (i, fifth) in fifths.iter_mut().enumerate() {
                let (from, to) = (budget * i as u64 / 5, budget * (i as u64 + 1) / 5);
                *fifth += log.curve.mean_return_between(from, to).unwrap() / 4.0;
            }
        }
        fifths
    };
    let (dense, sparse) = (curve(FirstLayer::Dense), curve(FirstLayer::Sparse));
    eprintln!("dense {dense:.3?}\nsparse {sparse:.3?}");
    let learnt = dense[4] - dense[0];
    assert!(learnt > 0.2, "the dense robot should learn: {dense:?}");
    assert!(sparse[4] - sparse[0] > 0.2, "the sparse robot should learn: {sparse:?}");
    assert_ne!(dense, sparse, "the two should sum differently here");
    for (i, (d, s)) in dense.iter().zip(&sparse).enumerate() {
        assert!((d - s).abs() < 0.1 * learnt, "fifth {i}: dense {d:.3}, sparse {s:.3}");
    }
}
