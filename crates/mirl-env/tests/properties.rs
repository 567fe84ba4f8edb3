//! Property tests over random worlds and action sequences: whatever the
//! config and the actions, the world keeps its invariants.

use mirl_env::{Cell, Env, FruitWorld, ObservationKind, Task, WorldConfig};
use proptest::prelude::*;

/// A random valid world: small grids, 1-4 types, some walls, optional capacity.
fn world_config() -> impl Strategy<Value = WorldConfig> {
    (1usize..7, 1usize..7, 1usize..5, any::<bool>(), 1u32..40, proptest::option::of(1u32..6))
        .prop_flat_map(|(w, h, k, ego, max_steps, capacity)| {
            let cells = w * h;
            (
                Just((w, h, k, ego, max_steps, capacity)),
                proptest::collection::btree_set(0..cells, 0..=cells / 3),
                1usize..4,
            )
        })
        .prop_filter_map(
            "room for every fruit",
            |((w, h, k, ego, max_steps, capacity), walls, fpt)| {
                let config = WorldConfig {
                    width: w,
                    height: h,
                    fruit_types: (0..k).map(|i| format!("fruit{i}")).collect(),
                    fruits_per_type: fpt,
                    max_steps,
                    capacity,
                    step_reward: -0.01,
                    walls: walls
                        .into_iter()
                        .map(|c| Cell((c % w) as u32, (c / w) as u32))
                        .collect(),
                    observation: if ego {
                        ObservationKind::Egocentric
                    } else {
                        ObservationKind::Grid
                    },
                    ..WorldConfig::default()
                };
                config.validate().is_ok().then_some(config)
            },
        )
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn invariants_hold_on_every_step(
        config in world_config(),
        seed in any::<u64>(),
        actions in proptest::collection::vec(0usize..5, 1..80),
    ) {
        let k = config.fruit_type_count();
        let weights: Vec<f32> = (0..k).map(|i| 0.5 - i as f32 * 0.25).collect();
        let task = Task::new("p", weights.clone(), vec![0.5; k], k).unwrap();
        let mut world = FruitWorld::new(&config, &task).unwrap();
        let mut obs = vec![0.0; world.observation_len()];
        world.reset(Some(seed), &mut obs).unwrap();
        prop_assert_eq!(world.fruits_left(), k * config.fruits_per_type);
        let mut picks_total = 0u32;
        for &action in &actions {
            if world.needs_reset() {
                world.reset(None, &mut obs).unwrap();
                prop_assert_eq!(world.fruits_left(), k * config.fruits_per_type);
                picks_total = 0;
            }
            let before = world.fruits_left();
            let was_at = world.agent();
            let fruit_here = world.fruit_at(was_at.0, was_at.1);
            let step = world.step(action, &mut obs).unwrap();
            let after = world.fruits_left();
            // The fruit count only falls, by exactly one per successful pick.
            match step.picked {
                Some(kind) => {
                    prop_assert_eq!(action, 4);
                    prop_assert_eq!(Some(kind), fruit_here);
                    prop_assert_eq!(after + 1, before);
                    prop_assert!((step.reward - (weights[kind] - 0.01)).abs() < 1e-6);
                    picks_total += 1;
                }
                None => {
                    prop_assert_eq!(after, before);
                    prop_assert!(action != 4 || fruit_here.is_none());
                    prop_assert!((step.reward + 0.01).abs() < 1e-6);
                }
            }
            // The robot moves at most one cell and never onto a wall.
            let now = world.agent();
            prop_assert!(!world.is_wall(now.0, now.1));
            let moved = now.0.abs_diff(was_at.0) + now.1.abs_diff(was_at.1);
            prop_assert!(moved <= 1 && (action != 4 || moved == 0));
            // The observation always agrees with the state.
            prop_assert_eq!(&obs, &world.observation());
            // Termination and truncation, with the spec's precedence.
            let full = config.capacity.is_some_and(|c| picks_total >= c);
            prop_assert_eq!(step.terminated, after == 0 || full);
            prop_assert_eq!(step.truncated, !step.terminated && world.episode().length >= config.max_steps);
            prop_assert!(!(step.terminated && step.truncated));
        }
    }

    #[test]
    fn no_config_makes_construction_panic(
        width in 0usize..12, height in 0usize..12, k in 0usize..4, fpt in 0usize..30,
        max_steps in 0u32..3, capacity in proptest::option::of(0u32..3),
        walls in proptest::collection::vec((0u32..14, 0u32..14), 0..6),
        reward in prop_oneof![Just(f32::NAN), Just(f32::INFINITY), Just(0.5f32)],
    ) {
        let config = WorldConfig {
            width, height, fruits_per_type: fpt, max_steps, capacity,
            fruit_types: (0..k).map(|i| if i == 2 { "fruit0".into() } else { format!("fruit{i}") }).collect(),
            walls: walls.into_iter().map(|(x, y)| Cell(x, y)).collect(),
            wrong_pick_reward: reward,
            ..WorldConfig::default()
        };
        let task = Task { name: "t".into(), weights: vec![1.0; k], descriptor: vec![0.0; k] };
        // Either a world or a typed error with a message; never a panic.
        match FruitWorld::new(&config, &task) {
            Ok(mut world) => {
                let mut obs = vec![0.0; world.observation_len()];
                world.reset(Some(0), &mut obs).unwrap();
            }
            Err(e) => prop_assert!(!e.to_string().is_empty()),
        }
    }
}
