//! A2C must solve toy problems with known answers within small budgets.

use mirl::a2c::{A2c, A2cConfig, TrainOptions};
use mirl::eval::{PolicyMode, evaluate};
use mirl::teacher::TaskReward;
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
    let log = learner.train(&mut env, &mut TaskReward, options, &mut |_| {}).unwrap();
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
        let log = learner.train(&mut env, &mut TaskReward, options, &mut |_| {}).unwrap();
        (learner.into_model().parameters().to_vec(), format!("{:?}", log.rows))
    };
    assert_eq!(run(), run());
}

mod from_people {
    use super::corridor;
    use mirl::a2c::{A2c, A2cConfig, FeedbackOptions, TrainOptions};
    use mirl::credit::CreditWindow;
    use mirl::eval::{PolicyMode, evaluate};
    use mirl::person::{Preset, SimulatedPerson};
    use mirl::teacher::BinaryTeacher;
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
