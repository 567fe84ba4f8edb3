//! The oracle against exhaustive search over every action sequence on
//! small worlds (the real dynamics, by stepping the world), and against the
//! reference values of `docs/spec/personalisation.md`.

use std::collections::HashMap;

use mirl_env::oracle::{MAX_ORACLE_FRUITS, optimal_plan};
use mirl_env::{Action, Cell, Env, EnvError, FruitWorld, Layout, Task, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// Best returns-to-go by (robot's cell, fruits left, steps taken).
type Memo = HashMap<(Cell, Vec<(Cell, usize)>, u32), f64>;

/// The best return from `world`'s state on, trying every action (memoised
/// on the robot's cell, the fruits left and the steps taken).
fn exhaustive(world: &FruitWorld, memo: &mut Memo) -> f64 {
    let key = (world.agent(), world.fruits().collect::<Vec<_>>(), world.episode().length);
    if let Some(&v) = memo.get(&key) {
        return v;
    }
    let mut best = f64::NEG_INFINITY;
    let mut obs = vec![0.0; world.observation_len()];
    for a in 0..Action::COUNT {
        let mut next = world.clone();
        let step = next.step(a, &mut obs).unwrap();
        let rest = if step.done() { 0.0 } else { exhaustive(&next, memo) };
        best = best.max(f64::from(step.reward) + rest);
    }
    memo.insert(key, best);
    best
}

/// Small random worlds for exhaustive search: 1 to 4 wide, up to two
/// walls, a fruit or two of each type, 1 to 8 steps, sometimes a basket.
struct SmallWorld {
    heights: std::ops::Range<usize>,
    types: std::ops::Range<usize>,
    /// The chance of a basket, and its sizes.
    capacity: (f64, std::ops::Range<u32>),
}

impl SmallWorld {
    fn draw(&self, rng: &mut Pcg64Mcg, step_rewards: [f32; 4]) -> WorldConfig {
        let (width, height) = (rng.random_range(1..5usize), rng.random_range(self.heights.clone()));
        let types = rng.random_range(self.types.clone());
        let walls: Vec<Cell> = (0..rng.random_range(0..3))
            .map(|_| Cell(rng.random_range(0..width as u32), rng.random_range(0..height as u32)))
            .collect();
        WorldConfig {
            width,
            height,
            fruit_types: (0..types).map(|t| format!("f{t}")).collect(),
            fruits_per_type: rng.random_range(1..3),
            max_steps: rng.random_range(1..9),
            capacity: rng
                .random_bool(self.capacity.0)
                .then(|| rng.random_range(self.capacity.1.clone())),
            step_reward: step_rewards[rng.random_range(0..4)],
            walls,
            ..WorldConfig::default()
        }
    }
}

#[test]
fn the_oracle_is_the_best_of_every_action_sequence_on_small_worlds() {
    let mut rng = Pcg64Mcg::seed_from_u64(5);
    let mut cases = 0;
    while cases < 300 {
        let kind = SmallWorld { heights: 1..5, types: 1..4, capacity: (0.3, 1..4) };
        let config = kind.draw(&mut rng, [0.0, 0.0, -0.05, 0.02]);
        let types = config.fruit_type_count();
        let weights: Vec<f32> = (0..types).map(|_| rng.random_range(-1.0..1.0)).collect();
        let task = Task::new("t", weights.clone(), vec![0.0; types], types).unwrap();
        let Ok(mut world) = FruitWorld::new(&config, &task) else { continue };
        let mut obs = vec![0.0; world.observation_len()];
        world.reset(Some(rng.random()), &mut obs).unwrap();
        let layout = world.layout();
        let plan = optimal_plan(&config, &weights, &layout).unwrap();
        let best = exhaustive(&world, &mut HashMap::new());
        assert!(
            (plan.value - best).abs() < 1e-5,
            "{config:?} w {weights:?} {layout:?}: oracle {} search {best}",
            plan.value
        );
        assert!((plan.value_under(&config, &layout, &weights) - plan.value).abs() < 1e-9);
        // Scored under other weights, no plan beats the optimum for those.
        let other: Vec<f32> = (0..types).map(|_| rng.random_range(-1.0..1.0)).collect();
        let best_other = optimal_plan(&config, &other, &layout).unwrap().value;
        assert!(plan.value_under(&config, &layout, &other) <= best_other + 1e-6);
        // The plan, played out in the world, earns its value: walk to each
        // fruit and pick it; a plan that ends the episode later than it must
        // waits (picks on its empty cell) before its last walk.
        let mut legs: Vec<Vec<usize>> = Vec::new();
        let mut at = layout.agent;
        for &i in &plan.picks {
            let mut leg = path(&config, at, layout.fruits[i].0);
            leg.push(Action::Pick.index());
            legs.push(leg);
            at = layout.fruits[i].0;
        }
        let needed: usize = legs.iter().map(Vec::len).sum();
        if plan.terminated && (plan.steps as usize) > needed {
            let wait = vec![Action::Pick.index(); plan.steps as usize - needed];
            let last = legs.len() - 1;
            legs[last].splice(0..0, wait);
        }
        let mut played = world.clone();
        let mut earned = 0.0f64;
        for (leg, &i) in legs.iter().zip(&plan.picks) {
            for (j, &a) in leg.iter().enumerate() {
                let step = played.step(a, &mut obs).unwrap();
                earned += f64::from(step.reward);
                if j + 1 == leg.len() {
                    assert_eq!(step.picked, Some(layout.fruits[i].1));
                } else {
                    assert_eq!(step.picked, None);
                }
            }
        }
        while !played.needs_reset() {
            earned += f64::from(played.step(Action::Pick.index(), &mut obs).unwrap().reward);
        }
        assert!((earned - plan.value).abs() < 1e-5, "played {earned}, planned {}", plan.value);
        cases += 1;
    }
}

#[test]
fn a_robot_on_a_fruit_may_step_off_wait_and_come_back() {
    // Issue 23: a 2x1 grid, 8 steps, a basket of 1, +0.1 a step, the robot
    // on the only fruit (w 0.59). Picking at once ends the episode at 0.69;
    // never picking earns 0.80; waiting (a move into the border does
    // nothing) and picking on the 8th step earns 0.59 + 0.8 = 1.39.
    let config = WorldConfig {
        width: 2,
        height: 1,
        fruit_types: vec!["a".into()],
        fruits_per_type: 1,
        max_steps: 8,
        capacity: Some(1),
        step_reward: 0.1,
        ..WorldConfig::default()
    };
    let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(0, 0), 0)] };
    let plan = optimal_plan(&config, &[0.59], &layout).unwrap();
    assert!((plan.value - 1.39).abs() < 1e-5, "{plan:?}");
    assert_eq!((plan.steps, plan.terminated), (8, true));
    // Where nothing stops a move, the robot steps off and back (two
    // steps): from the middle of a 3x1 row's fruit, with 1 step, it cannot
    // wait at all; with 3 it can end at step 3.
    let row = WorldConfig { width: 3, max_steps: 3, ..config.clone() };
    let middle = Layout { agent: Cell(1, 0), fruits: vec![(Cell(1, 0), 0)] };
    let plan = optimal_plan(&row, &[0.59], &middle).unwrap();
    assert!((plan.value - (0.59 + 0.3)).abs() < 1e-5, "{plan:?}");
}

#[test]
fn the_oracle_is_exact_from_layouts_that_put_the_robot_on_a_fruit() {
    // Random resets never do; an explicit layout may. Against exhaustive
    // search over every action sequence.
    let mut rng = Pcg64Mcg::seed_from_u64(23);
    let mut cases = 0;
    while cases < 300 {
        let kind = SmallWorld { heights: 1..4, types: 1..3, capacity: (0.5, 1..3) };
        let config = kind.draw(&mut rng, [0.0, -0.05, 0.02, 0.1]);
        let (width, height, types) = (config.width, config.height, config.fruit_type_count());
        let weights: Vec<f32> = (0..types).map(|_| rng.random_range(-1.0..1.0)).collect();
        let task = Task::new("t", weights.clone(), vec![0.0; types], types).unwrap();
        let Ok(mut world) = FruitWorld::new(&config, &task) else { continue };
        let free: Vec<Cell> = (0..width as u32)
            .flat_map(|x| (0..height as u32).map(move |y| Cell(x, y)))
            .filter(|c| !config.walls.contains(c))
            .collect();
        let fruits = rng.random_range(1..=free.len().min(types * config.fruits_per_type));
        let mut cells = free.clone();
        for i in (1..cells.len()).rev() {
            cells.swap(i, rng.random_range(0..=i));
        }
        let layout = Layout {
            agent: cells[0],
            fruits: (0..fruits).map(|i| (cells[i], rng.random_range(0..types))).collect(),
        };
        let mut obs = vec![0.0; world.observation_len()];
        if world.reset_to(&layout, &mut obs).is_err() {
            continue;
        }
        let plan = optimal_plan(&config, &weights, &layout).unwrap();
        let best = exhaustive(&world, &mut HashMap::new());
        assert!(
            (plan.value - best).abs() < 1e-5,
            "{config:?} w {weights:?} {layout:?}: oracle {} search {best}",
            plan.value
        );
        cases += 1;
    }
}

/// A shortest path of moves from `from` to `to` around the walls.
fn path(config: &WorldConfig, from: Cell, to: Cell) -> Vec<usize> {
    let w = config.width;
    let id = |c: Cell| c.1 as usize * w + c.0 as usize;
    let wall = |c: Cell| config.walls.contains(&c);
    let mut back: HashMap<usize, (usize, usize)> = HashMap::new();
    let mut queue = std::collections::VecDeque::from([from]);
    let mut seen = vec![false; w * config.height];
    seen[id(from)] = true;
    while let Some(c) = queue.pop_front() {
        if c == to {
            break;
        }
        let moves = [
            (0, c.1 > 0, Cell(c.0, c.1.wrapping_sub(1))),
            (1, (c.1 as usize) + 1 < config.height, Cell(c.0, c.1 + 1)),
            (2, c.0 > 0, Cell(c.0.wrapping_sub(1), c.1)),
            (3, (c.0 as usize) + 1 < w, Cell(c.0 + 1, c.1)),
        ];
        for (a, ok, n) in moves {
            if ok && !wall(n) && !seen[id(n)] {
                seen[id(n)] = true;
                back.insert(id(n), (id(c), a));
                queue.push_back(n);
            }
        }
    }
    let mut actions = Vec::new();
    let mut c = id(to);
    while c != id(from) {
        let (prev, a) = back[&c];
        actions.push(a);
        c = prev;
    }
    actions.reverse();
    actions
}

fn mean_oracle(config: &WorldConfig, weights: &[f32], episodes: u64) -> (f64, f64, f64) {
    let k = config.fruit_type_count();
    let task = Task::new("t", weights.to_vec(), vec![0.0; k], k).unwrap();
    let mut world = FruitWorld::new(config, &task).unwrap();
    let mut obs = vec![0.0; world.observation_len()];
    let values: Vec<f64> = (0..episodes)
        .map(|seed| {
            world.reset(Some(seed), &mut obs).unwrap();
            optimal_plan(config, weights, &world.layout()).unwrap().value
        })
        .collect();
    let mean = values.iter().sum::<f64>() / values.len() as f64;
    let (lo, hi) = values.iter().fold((f64::MAX, f64::MIN), |(l, h), &v| (l.min(v), h.max(v)));
    (mean, lo, hi)
}

#[test]
fn the_spec_s_reference_values() {
    // docs/spec/personalisation.md, "The ceiling".
    let paper = WorldConfig::default();
    let every = |w: &[f32], c: &WorldConfig| mean_oracle(c, w, 200);
    let (_, lo, hi) = every(&[0.6, 0.3, 0.1], &paper);
    assert!((lo - 3.0).abs() < 1e-6 && (hi - 3.0).abs() < 1e-6, "{lo} {hi}");
    let (_, lo, hi) = every(&[0.6, 0.3, -0.5], &paper);
    assert!((lo - 2.7).abs() < 1e-6 && (hi - 2.7).abs() < 1e-6, "{lo} {hi}");
    let basket = WorldConfig { capacity: Some(4), ..paper.clone() };
    let (_, lo, hi) = every(&[0.6, 0.3, 0.1], &basket);
    assert!((lo - 2.1).abs() < 1e-6 && (hi - 2.1).abs() < 1e-6, "{lo} {hi}");
    // 12x12, 4 types x 3, 50 steps, all liked: time binds; the reference's
    // mean over its 100 layouts is about 11.2 (ours are other layouts).
    let wide = WorldConfig {
        width: 12,
        height: 12,
        fruit_types: ["a", "b", "c", "d"].map(String::from).to_vec(),
        ..paper
    };
    let (mean, lo, hi) = mean_oracle(&wide, &[1.0; 4], 100);
    eprintln!("12x12, 4 types x 3, all liked: oracle mean {mean:.2} ({lo}..{hi}) over 100 layouts");
    assert!((mean - 11.2).abs() < 0.3 && hi <= 12.0, "mean {mean} ({lo}..{hi})");
}

#[test]
fn too_many_fruits_is_an_error_and_disliked_fruits_are_not_counted() {
    let config = WorldConfig {
        width: 8,
        height: 8,
        fruit_types: vec!["a".into(), "b".into()],
        fruits_per_type: 9,
        ..WorldConfig::default()
    };
    let task = Task::new("t", vec![1.0, 1.0], vec![0.0; 2], 2).unwrap();
    let mut world = FruitWorld::new(&config, &task).unwrap();
    let mut obs = vec![0.0; world.observation_len()];
    world.reset(Some(1), &mut obs).unwrap();
    let layout = world.layout();
    assert!(matches!(
        optimal_plan(&config, &[1.0, 1.0], &layout),
        Err(EnvError::OracleTooManyFruits { fruits: 18, limit: MAX_ORACLE_FRUITS })
    ));
    // Disliked fruit is never worth a step (with no step penalty): 9 to plan.
    let plan = optimal_plan(&config, &[1.0, -1.0], &layout).unwrap();
    assert!(plan.picks.iter().all(|&i| layout.fruits[i].1 == 0));
    // A bad layout is refused, not planned.
    let off = Layout { agent: Cell(40, 0), fruits: vec![] };
    assert!(optimal_plan(&config, &[1.0, 1.0], &off).is_err());
}
