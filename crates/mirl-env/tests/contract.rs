//! Contract tests in the spirit of Gymnasium's env checker: each test is one
//! named promise of `docs/spec/fruit-picking.md` or of the `Env` seam.

use mirl_env::{
    Action, Cell, Env, EnvError, FruitWorld, Layout, ObservationKind, Task, TaskSet, TasksConfig,
    VecEnv, WeightRange, WorldConfig,
};

fn personalisation(config: &WorldConfig) -> Task {
    TasksConfig::default().personalisation(config).unwrap()
}

fn world(config: &WorldConfig) -> (FruitWorld, Vec<f32>) {
    let world = FruitWorld::new(config, &personalisation(config)).unwrap();
    let obs = vec![0.0; world.observation_len()];
    (world, obs)
}

fn small() -> WorldConfig {
    WorldConfig { width: 4, height: 3, fruits_per_type: 1, ..WorldConfig::default() }
}

#[test]
fn same_seed_same_episode_whatever_came_before() {
    let config = WorldConfig::default();
    let (mut a, mut obs_a) = world(&config);
    let (mut b, mut obs_b) = world(&config);
    a.reset(Some(42), &mut obs_a).unwrap();
    // b lives through other episodes first.
    for seed in 0..5 {
        b.reset(Some(seed), &mut obs_b).unwrap();
        b.step(4, &mut obs_b).unwrap();
    }
    b.reset(None, &mut obs_b).unwrap();
    b.reset(Some(42), &mut obs_b).unwrap();
    assert_eq!(a.layout(), b.layout());
    assert_eq!(obs_a, obs_b);
    // Unseeded resets continue the stream identically too.
    a.reset(None, &mut obs_a).unwrap();
    b.reset(None, &mut obs_b).unwrap();
    assert_eq!(a.layout(), b.layout());
}

#[test]
fn seeds_are_portable() {
    // Pinned layout of seed 7: a change here means saved experiments no longer replay.
    let (mut w, mut obs) = world(&WorldConfig::default());
    w.reset(Some(7), &mut obs).unwrap();
    let layout = w.layout();
    let pinned = Layout {
        agent: Cell(5, 4),
        fruits: vec![
            (Cell(0, 1), 0),
            (Cell(3, 3), 0),
            (Cell(2, 3), 0),
            (Cell(0, 0), 1),
            (Cell(0, 3), 1),
            (Cell(3, 2), 1),
            (Cell(6, 3), 2),
            (Cell(4, 2), 2),
            (Cell(2, 7), 2),
        ],
    };
    assert_eq!(layout, pinned, "seed 7 must give the same episode on every machine and build");
    let (mut again, mut obs2) = world(&WorldConfig::default());
    let mut other_seeds = 0;
    for seed in 0..20 {
        again.reset(Some(seed), &mut obs2).unwrap();
        other_seeds += usize::from(again.layout() != layout);
    }
    assert_eq!(other_seeds, 19, "only seed 7 itself should give seed 7's layout");
}

#[test]
fn random_reset_places_everything_as_the_spec_says() {
    let config =
        WorldConfig { walls: vec![Cell(1, 1), Cell(2, 2), Cell(5, 0)], ..WorldConfig::default() };
    let (mut w, mut obs) = world(&config);
    for seed in 0..500 {
        w.reset(Some(seed), &mut obs).unwrap();
        let agent = w.agent();
        assert!(!w.is_wall(agent.0, agent.1));
        let fruits: Vec<_> = w.fruits().collect();
        assert_eq!(fruits.len(), 9);
        for (i, &(cell, kind)) in fruits.iter().enumerate() {
            assert_ne!(cell, agent, "fruit on the robot's cell");
            assert!(!w.is_wall(cell.0, cell.1));
            assert_eq!(kind, i / 3, "first fruits_per_type of type 0, then type 1, ...");
            assert!(fruits[..i].iter().all(|(c, _)| *c != cell), "two fruits on one cell");
        }
    }
}

#[test]
fn random_reset_is_roughly_uniform() {
    // 64 cells, 32,000 resets: each cell is the robot's about 500 times.
    let (mut w, mut obs) = world(&WorldConfig::default());
    let mut counts = [0u32; 64];
    for seed in 0..32_000 {
        w.reset(Some(seed), &mut obs).unwrap();
        let a = w.agent();
        counts[(a.1 * 8 + a.0) as usize] += 1;
    }
    let chi2: f64 = counts.iter().map(|&c| (f64::from(c) - 500.0).powi(2) / 500.0).sum();
    // 63 degrees of freedom: the 99.9th percentile is about 103.
    assert!(chi2 < 103.0, "robot start cells are not uniform: chi2 = {chi2:.1}, {counts:?}");
}

#[test]
fn grid_observation_layout() {
    let config = small();
    let task = TaskSet::pretraining(&config).unwrap().tasks()[2].clone();
    let mut w = FruitWorld::new(&config, &task).unwrap();
    let mut obs = vec![0.0; w.observation_len()];
    assert_eq!(obs.len(), 4 * 12 + 3);
    let layout = Layout { agent: Cell(1, 2), fruits: vec![(Cell(3, 0), 0), (Cell(0, 1), 2)] };
    w.reset_to(&layout, &mut obs).unwrap();
    let mut expected = vec![0.0; obs.len()];
    expected[2 * 4 + 1] = 1.0; // robot, plane 0
    expected[12 + 3] = 1.0; // strawberry, plane 1
    expected[3 * 12 + 4] = 1.0; // blueberry, plane 3
    expected[48 + 2] = 1.0; // descriptor one_hot(2)
    assert_eq!(obs, expected);
}

#[test]
fn egocentric_observation_layout() {
    let config = WorldConfig {
        observation: ObservationKind::Egocentric,
        walls: vec![Cell(0, 0)],
        ..small()
    };
    let (mut w, mut obs) = world(&config);
    let (ww, hh) = (7, 5);
    assert_eq!(obs.len(), 4 * ww * hh + 3);
    let layout = Layout { agent: Cell(3, 2), fruits: vec![(Cell(2, 2), 1)] };
    w.reset_to(&layout, &mut obs).unwrap();
    // Window cell (u, v) shows grid cell (3 + u - 3, 2 + v - 2) = (u, v): only
    // the columns u >= 4 and rows v >= 3 are outside, plus the wall at (0, 0).
    for v in 0..hh {
        for u in 0..ww {
            let outside = u >= 4 || v >= 3 || (u, v) == (0, 0);
            assert_eq!(obs[v * ww + u], if outside { 1.0 } else { 0.0 }, "cell ({u}, {v})");
        }
    }
    let plane = ww * hh;
    assert_eq!(obs[2 * plane + 2 * ww + 2], 1.0, "apple one cell left of the centre");
    // Move left onto the apple: it is now at the centre.
    w.step(Action::Left.index(), &mut obs).unwrap();
    assert_eq!(obs[2 * plane + 2 * ww + 3], 1.0);
    assert_eq!(obs, w.observation());
}

#[test]
fn terminated_and_truncated_are_apart() {
    let config = WorldConfig { max_steps: 3, ..small() };
    let (mut w, mut obs) = world(&config);
    let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(3, 2), 0)] };
    w.reset_to(&layout, &mut obs).unwrap();
    let steps: Vec<_> = (0..3).map(|_| w.step(Action::Up.index(), &mut obs).unwrap()).collect();
    assert!(steps[..2].iter().all(|s| !s.done()));
    assert!(steps[2].truncated && !steps[2].terminated);
    assert_eq!(w.step(0, &mut obs), Err(EnvError::NeedsReset));

    // The last fruit picked on the last step: terminated wins.
    let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(0, 0), 1)] };
    w.reset_to(&layout, &mut obs).unwrap();
    w.step(0, &mut obs).unwrap();
    w.step(0, &mut obs).unwrap();
    let last = w.step(Action::Pick.index(), &mut obs).unwrap();
    assert!(last.terminated && !last.truncated);
    assert_eq!(last.picked, Some(1));
}

#[test]
fn pick_semantics() {
    let config = WorldConfig { step_reward: -0.01, ..small() };
    let (mut w, mut obs) = world(&config);
    let layout = Layout { agent: Cell(1, 1), fruits: vec![(Cell(1, 1), 0), (Cell(2, 1), 2)] };
    w.reset_to(&layout, &mut obs).unwrap();
    let first = w.step(4, &mut obs).unwrap();
    assert_eq!(first.picked, Some(0));
    assert!((first.reward - (0.6 - 0.01)).abs() < 1e-6);
    assert_eq!(w.fruit_at(1, 1), None);
    let again = w.step(4, &mut obs).unwrap();
    assert_eq!((again.picked, again.reward), (None, -0.01), "a second pick finds nothing");
    assert_eq!(w.fruits_left(), 1);
    assert_eq!(w.episode().picks, &[1, 0, 0]);
    assert!((w.episode().episode_return - (0.59 - 0.01)).abs() < 1e-6);
}

#[test]
fn walls_and_borders_block_moves() {
    let config = WorldConfig { walls: vec![Cell(1, 0)], ..small() };
    let (mut w, mut obs) = world(&config);
    w.reset_to(&Layout { agent: Cell(0, 0), fruits: vec![(Cell(3, 2), 0)] }, &mut obs).unwrap();
    for action in [Action::Up, Action::Left, Action::Right] {
        w.step(action.index(), &mut obs).unwrap();
        assert_eq!(w.agent(), Cell(0, 0), "{action:?} should be blocked");
    }
    w.step(Action::Down.index(), &mut obs).unwrap();
    assert_eq!(w.agent(), Cell(0, 1));
}

#[test]
fn capacity_ends_the_episode() {
    let config = WorldConfig { capacity: Some(1), ..small() };
    let (mut w, mut obs) = world(&config);
    let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(0, 0), 0), (Cell(1, 0), 1)] };
    w.reset_to(&layout, &mut obs).unwrap();
    let step = w.step(4, &mut obs).unwrap();
    assert!(step.terminated && w.fruits_left() == 1);
}

#[test]
fn bad_input_is_a_typed_error_and_changes_nothing() {
    let config = small();
    let (mut w, mut obs) = world(&config);
    assert_eq!(w.step(0, &mut obs), Err(EnvError::NeedsReset), "step before reset");
    w.reset(Some(1), &mut obs).unwrap();
    let before = (w.layout(), obs.clone());
    assert_eq!(w.step(5, &mut obs), Err(EnvError::ActionOutOfRange { action: 5, count: 5 }));
    let mut short = vec![0.0; 3];
    assert!(matches!(w.step(0, &mut short), Err(EnvError::ObservationLength { .. })));
    assert!(matches!(w.reset(None, &mut short), Err(EnvError::ObservationLength { .. })));
    let bad_layouts = [
        (Layout { agent: Cell(4, 0), fruits: vec![] }, "outside"),
        (Layout { agent: Cell(0, 0), fruits: vec![(Cell(1, 1), 3)] }, "type 3"),
        (Layout { agent: Cell(0, 0), fruits: vec![(Cell(1, 1), 0), (Cell(1, 1), 1)] }, "both on"),
        (Layout { agent: Cell(0, 0), fruits: vec![(Cell(0, 9), 0)] }, "fruit 0"),
    ];
    for (layout, needle) in bad_layouts {
        let err = w.reset_to(&layout, &mut obs).unwrap_err().to_string();
        assert!(err.contains(needle), "{err:?} should mention {needle:?}");
    }
    let walled = WorldConfig { walls: vec![Cell(2, 2)], ..small() };
    let (mut wall_world, mut wobs) = world(&walled);
    let err =
        wall_world.reset_to(&Layout { agent: Cell(2, 2), fruits: vec![] }, &mut wobs).unwrap_err();
    assert!(matches!(err, EnvError::LayoutOnWall { .. }));
    assert_eq!((w.layout(), obs), before, "refused input must leave the world as it was");
    assert!(Action::from_index(9).is_err());
}

#[test]
fn vec_env_is_deterministic_and_resets_itself() {
    let config = WorldConfig { max_steps: 7, ..WorldConfig::default() };
    let run = |seed| {
        let mut env =
            VecEnv::new(&config, TaskSet::pretraining(&config).unwrap(), 4, seed).unwrap();
        let mut trace = Vec::new();
        for t in 0..40usize {
            let actions: Vec<usize> = (0..4).map(|i| (t * 7 + i * 3) % 5).collect();
            env.step(&actions).unwrap();
            trace.extend_from_slice(env.observations());
            trace.extend_from_slice(env.rewards());
        }
        let mut episodes = Vec::new();
        env.drain_episodes(|e| episodes.push((e.copy, e.task, e.length, e.truncated)));
        (trace, episodes)
    };
    let (a, ea) = run(3);
    let (b, eb) = run(3);
    assert_eq!(a, b);
    assert_eq!(ea, eb);
    assert_ne!(a, run(4).0, "another seed gives another run");
    // 40 steps with max_steps 7: every copy finished at least 5 episodes.
    for copy in 0..4 {
        assert!(ea.iter().filter(|e| e.0 == copy).count() >= 5);
    }
}

#[test]
fn vec_env_keeps_the_final_observation_and_draws_tasks_per_copy() {
    let config = WorldConfig { max_steps: 1, ..WorldConfig::default() };
    let tasks = TaskSet::pretraining(&config).unwrap();
    let mut env = VecEnv::new(&config, tasks, 8, 11).unwrap();
    let n = env.observation_len();
    let mut task_counts = [0usize; 3];
    let mut mixed_steps = 0;
    for _ in 0..300 {
        let before: Vec<f32> = env.observations().to_vec();
        env.step(&[0; 8]).unwrap();
        assert!(env.truncated().iter().all(|&t| t));
        let tasks_now = env.current_tasks().to_vec();
        mixed_steps += usize::from(tasks_now.iter().any(|&t| t != tasks_now[0]));
        for i in 0..8 {
            task_counts[tasks_now[i]] += 1;
            // The final observation is the old episode after one "up" step:
            // its fruits and descriptor are unchanged.
            let old = &before[i * n..(i + 1) * n];
            let fin = &env.final_observations()[i * n..(i + 1) * n];
            assert_eq!(&old[64..], &fin[64..]);
            // The new row carries the new task's descriptor.
            let desc = &env.observations()[(i + 1) * n - 3..(i + 1) * n];
            assert_eq!(desc[tasks_now[i]], 1.0);
        }
    }
    assert!(mixed_steps > 250, "copies should draw their tasks independently");
    for count in task_counts {
        assert!((700..=900).contains(&count), "tasks should be drawn uniformly: {task_counts:?}");
    }
    let mut drained = 0;
    env.drain_episodes(|e| {
        drained += 1;
        assert!(e.truncated && e.length == 1 && e.picks.len() == 3);
    });
    assert_eq!(drained, 2400);
    env.drain_episodes(|_| panic!("drained episodes are gone"));
    assert_eq!(env.total_episodes(), 2400);
}

#[test]
fn vec_env_checks_all_actions_before_moving() {
    let config = WorldConfig::default();
    let mut env = VecEnv::new(&config, TaskSet::pretraining(&config).unwrap(), 3, 0).unwrap();
    let before = env.observations().to_vec();
    assert!(matches!(env.step(&[0, 1, 7]), Err(EnvError::ActionOutOfRange { action: 7, .. })));
    assert!(matches!(env.step(&[0, 1]), Err(EnvError::ActionsLength { expected: 3, got: 2 })));
    assert_eq!(env.observations(), &before[..]);
    assert!(matches!(
        VecEnv::new(&config, TaskSet::pretraining(&config).unwrap(), 0, 0),
        Err(EnvError::NoCopies)
    ));
}

#[test]
fn vec_env_draws_each_episode_s_weights_and_tells_them() {
    let config = WorldConfig::default();
    let range = WeightRange { low: -1.0, high: 1.0 };
    let tasks = TaskSet::any_preference(range, 3).unwrap();
    let run = |seed| {
        let mut env = VecEnv::new(&config, tasks.clone(), 4, seed).unwrap();
        let len = env.observation_len();
        let mut seen: Vec<Vec<f32>> = Vec::new();
        let mut rewards = 0.0f64;
        for step in 0..400 {
            for i in 0..4 {
                let world = env.world(i).unwrap();
                let w = world.task().weights.clone();
                assert!(w.iter().all(|v| (-1.0..=1.0).contains(v)), "{w:?}");
                assert_eq!(world.task().descriptor, w, "the robot is told the weights");
                // The descriptor is the observation's last K entries.
                assert_eq!(&env.observations()[(i + 1) * len - 3..(i + 1) * len], &w[..]);
                if !seen.contains(&w) {
                    seen.push(w);
                }
            }
            let before: Vec<Vec<f32>> =
                (0..4).map(|i| env.world(i).unwrap().task().weights.clone()).collect();
            env.step(&[step % 5, 4, (step + 2) % 5, 4]).unwrap();
            for (i, weights) in before.iter().enumerate() {
                if let Some(k) = env.picked()[i] {
                    assert_eq!(env.rewards()[i], weights[k], "a pick earns its episode's weight");
                    rewards += f64::from(env.rewards()[i]);
                }
            }
        }
        (seen, rewards)
    };
    let (seen, rewards) = run(7);
    // 400 steps of 50-step episodes on 4 copies: each copy drew 8 or 9 vectors.
    assert!(seen.len() >= 4 * 8, "{} weight vectors", seen.len());
    assert_eq!(run(7), (seen.clone(), rewards), "the same seed draws the same weights");
    assert_ne!(run(8).0, seen);
}
