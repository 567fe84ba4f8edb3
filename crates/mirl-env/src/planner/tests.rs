//! The planners against the exact oracle on hand-made and drawn layouts.

use super::*;
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

/// A layout of `fruits` fruits of `k` types on distinct cells, the
/// robot on an empty one.
fn layout(config: &WorldConfig, fruits: usize, rng: &mut Pcg64Mcg) -> Layout {
    let (w, h) = (config.width as u32, config.height as u32);
    let mut cells: Vec<Cell> =
        (0..w * h).map(|i| Cell(i % w, i / w)).filter(|c| !config.walls.contains(c)).collect();
    for i in (1..cells.len()).rev() {
        cells.swap(i, rng.random_range(0..=i));
    }
    let k = config.fruit_type_count();
    Layout { agent: cells[0], fruits: (0..fruits).map(|i| (cells[i + 1], i % k)).collect() }
}

fn worlds() -> Vec<(WorldConfig, usize)> {
    let paper = WorldConfig::default();
    let walled = WorldConfig {
        width: 6,
        height: 6,
        walls: vec![Cell(2, 1), Cell(2, 2), Cell(2, 3), Cell(4, 4)],
        max_steps: 20,
        step_reward: -0.05,
        ..WorldConfig::default()
    };
    let basket = WorldConfig { capacity: Some(3), ..WorldConfig::default() };
    vec![(paper, 9), (walled, 7), (basket, 8)]
}

#[test]
fn neither_heuristic_beats_the_oracle_and_a_wide_beam_equals_it() {
    let mut rng = Pcg64Mcg::seed_from_u64(11);
    for (config, fruits) in worlds() {
        let k = config.fruit_type_count();
        for _ in 0..40 {
            let weights: Vec<f32> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let layout = layout(&config, fruits, &mut rng);
            let exact = optimal_plan(&config, &weights, &layout).unwrap().value;
            let greedy = greedy_plan(&config, &weights, &layout).unwrap();
            let narrow = beam_plan(&config, &weights, &layout, 4).unwrap();
            let wide = beam_plan(&config, &weights, &layout, 1 << 16).unwrap();
            let case = format!("{config:?} {weights:?} {layout:?}");
            assert!(greedy.value <= exact + 1e-9, "greedy beats the oracle: {case}");
            assert!(narrow.value + 1e-9 >= greedy.value, "beam below greedy: {case}");
            assert!(narrow.value <= wide.value + 1e-9, "{case}");
            // Every (set, last) kept: the exact programme's states.
            assert!((wide.value - exact).abs() < 1e-9, "{} vs {exact}: {case}", wide.value);
            // A plan's value is what its picks are worth by the oracle's rule.
            let again = wide.value_under(&config, &layout, &weights);
            assert!((again - wide.value).abs() < 1e-9, "{case}");
        }
    }
}

#[test]
fn the_heuristics_plan_past_the_oracles_reach() {
    // 20x20, 40 fruits of 4 types, a wall: the oracle refuses, they plan.
    let config = WorldConfig {
        width: 20,
        height: 20,
        fruit_types: ["strawberry", "apple", "blueberry", "pear"].map(String::from).to_vec(),
        fruits_per_type: 10,
        max_steps: 120,
        walls: (2..18).map(|y| Cell(10, y)).collect(),
        ..WorldConfig::default()
    };
    let mut rng = Pcg64Mcg::seed_from_u64(3);
    let layout = layout(&config, 40, &mut rng);
    let weights = [1.0, 0.6, 0.3, 0.1];
    assert!(matches!(
        optimal_plan(&config, &weights, &layout),
        Err(EnvError::OracleTooManyFruits { .. })
    ));
    let greedy = greedy_plan(&config, &weights, &layout).unwrap();
    let beam = beam_plan(&config, &weights, &layout, 64).unwrap();
    assert!(greedy.value > 0.0 && !greedy.picks.is_empty());
    assert!(beam.value >= greedy.value, "{} < {}", beam.value, greedy.value);
    // Same input, same plan.
    assert_eq!(beam, beam_plan(&config, &weights, &layout, 64).unwrap());
}

#[test]
fn bad_weights_are_refused_by_name() {
    let config = WorldConfig::default();
    let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(1, 1), 2)] };
    let err = greedy_plan(&config, &[1.0, 0.5], &layout).unwrap_err().to_string();
    assert!(err.contains("2 weights for 3 fruit types"), "{err}");
}

/// The return of acting by `planner` from `world`'s state to the episode's end.
fn act(world: &mut FruitWorld, weights: &[f32], planner: Planner) -> f64 {
    use crate::env::Env;
    let mut obs = vec![0.0; world.observation_len()];
    let mut earned = 0.0f64;
    loop {
        let action = next_action(world, weights, planner).unwrap();
        let step = world.step(action.index(), &mut obs).unwrap();
        earned += f64::from(step.reward);
        if step.done() {
            return earned;
        }
    }
}

#[test]
fn acting_by_the_oracle_step_by_step_returns_its_plan() {
    // The labels an imitation learner is taught: followed from the
    // start, replanning every step, they earn what the oracle planned.
    use crate::env::Env;
    use crate::task::Task;
    let mut rng = Pcg64Mcg::seed_from_u64(17);
    for (config, _) in worlds() {
        let k = config.fruit_type_count();
        for episode in 0..15 {
            let weights: Vec<f32> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let task = Task::new("t", weights.clone(), vec![0.0; k], k).unwrap();
            let mut world = FruitWorld::new(&config, &task).unwrap();
            let mut obs = vec![0.0; world.observation_len()];
            world.reset(Some(episode), &mut obs).unwrap();
            let planned = optimal_plan(&config, &weights, &world.layout()).unwrap().value;
            let earned = act(&mut world, &weights, Planner::Oracle);
            assert!(
                (earned - planned).abs() < 1e-4,
                "{config:?} {weights:?}: earned {earned}, planned {planned}"
            );
            // And the heuristics act too, never above it.
            world.reset(Some(episode), &mut obs).unwrap();
            let greedy = act(&mut world, &weights, Planner::Beam(8));
            assert!(greedy <= planned + 1e-4, "{greedy} > {planned}");
        }
    }
}

#[test]
fn a_rollout_goes_for_the_candidate_whose_plan_is_worth_most() {
    // A row: the robot at x = 3, a half-liked fruit one step left, two
    // liked ones two and three steps right, 5 steps. Left first earns
    // 0.5 (the right ones are then out of time: 2 + 4 > 5); right first
    // earns both liked ones (3 + 2 = 5 steps): 2.0.
    use crate::task::Task;
    let config = WorldConfig { width: 7, height: 2, max_steps: 5, ..WorldConfig::default() };
    let weights = [1.0, 0.5, -1.0];
    let task = Task::new("t", weights.to_vec(), vec![0.0; 3], 3).unwrap();
    let mut world = FruitWorld::new(&config, &task).unwrap();
    let layout = Layout {
        agent: Cell(3, 0),
        fruits: vec![(Cell(2, 0), 1), (Cell(5, 0), 0), (Cell(6, 0), 0), (Cell(3, 1), 2)],
    };
    let mut obs = vec![0.0; crate::env::Env::observation_len(&world)];
    world.reset_to(&layout, &mut obs).unwrap();
    let target =
        |candidates: &[usize], width| rollout_target(&world, &weights, candidates, width).unwrap();
    for width in [0, 1, 4] {
        // The better plan wins though the worse candidate comes first.
        assert_eq!(target(&[0, 1], width), Some(1), "width {width}");
        assert_eq!(target(&[0, 2], width), Some(2), "width {width}: 6 then 5 is worth 2.0 too");
        // Only the candidates count: alone, the half-liked one is chosen.
        assert_eq!(target(&[0], width), Some(0));
        // A disliked fruit is never a candidate worth picking.
        assert_eq!(target(&[3], width), None);
        assert_eq!(target(&[3, 0], width), Some(0));
        // Picking the far one first leaves time for it alone: 1.0 < 2.0.
        assert_eq!(target(&[2, 1], width), Some(1));
    }
    // With time for every liked fruit in any order, the plans are worth
    // the same: the first candidate (the robot's favourite) wins.
    let config = WorldConfig { max_steps: 20, ..config };
    let mut world = FruitWorld::new(&config, &task).unwrap();
    world.reset_to(&layout, &mut obs).unwrap();
    for width in [0, 4] {
        assert_eq!(rollout_target(&world, &weights, &[2, 1, 0], width).unwrap(), Some(2));
        assert_eq!(rollout_target(&world, &weights, &[0, 1], width).unwrap(), Some(0));
    }
}

#[test]
fn a_search_on_from_a_first_pick_plans_orders_that_begin_with_it() {
    // On from a first pick, the beam is worth at least that pick then
    // greedy (beam() on from an empty order is beam_plan, which the
    // tests above check against the oracle).
    let mut rng = Pcg64Mcg::seed_from_u64(5);
    for (config, fruits) in worlds() {
        let k = config.fruit_type_count();
        for _ in 0..20 {
            let weights: Vec<f32> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
            let layout = layout(&config, fruits, &mut rng);
            let problem = checked(&config, &weights, &layout).unwrap();
            for j in 0..problem.relevant.len() {
                let t = problem.to_fruit[j];
                if t > problem.max_steps() {
                    continue;
                }
                let first =
                    Partial { mask: 1 << j, last: j, t, gained: problem.weight(j), picks: vec![j] };
                let greedy = greedy_from(&problem, first.clone());
                let searched = beam(&problem, first.clone(), 4);
                assert!(searched.value + 1e-9 >= greedy.value);
                // A rollout's plans begin with its candidate, even one
                // worth less than picking nothing, and are worth at
                // least the candidate alone.
                assert_eq!(greedy.picks[0], j);
                assert_eq!(searched.picks[0], j);
                assert!(greedy.value + 1e-9 >= Best::of(&problem, &first).value);
            }
        }
    }
}
