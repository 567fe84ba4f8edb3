//! The three ways a copy of `VecEnv` starts its next episode, and resetting
//! one copy alone: the seam the Python binding (Gymnasium's single and
//! vector envs) stands on. Each case is worked out by hand on a tiny world.

use mirl_env::{Autoreset, Cell, EnvError, Layout, TaskSet, VecEnv, WorldConfig};

/// A 3 x 1 corridor with one strawberry: an episode ends at its first pick.
fn corridor() -> WorldConfig {
    WorldConfig {
        width: 3,
        height: 1,
        fruit_types: vec!["strawberry".into()],
        fruits_per_type: 1,
        max_steps: 4,
        ..WorldConfig::default()
    }
}

fn env(copies: usize, mode: Autoreset) -> VecEnv {
    let config = corridor();
    let tasks = TaskSet::pretraining(&config).unwrap();
    VecEnv::new(&config, tasks, copies, 9).unwrap().with_autoreset(mode)
}

/// The robot at x = 0 with the fruit under it.
fn fruit_under_robot() -> Layout {
    Layout { agent: Cell(0, 0), fruits: vec![(Cell(0, 0), 0)] }
}

const PICK: usize = 4;
const RIGHT: usize = 3;

#[test]
fn next_step_autoreset_shows_the_last_observation_then_resets_on_the_next_step() {
    let mut next = env(1, Autoreset::NextStep);
    let mut same = env(1, Autoreset::SameStep);
    for e in [&mut next, &mut same] {
        e.reset_copy(0, Some(5), Some(&fruit_under_robot())).unwrap();
    }
    // Grid view: robot plane [1, 0, 0], fruit plane [1, 0, 0], descriptor [1].
    assert_eq!(next.observations(), &[1.0, 0.0, 0.0, 1.0, 0.0, 0.0, 1.0]);
    next.step(&[PICK]).unwrap();
    same.step(&[PICK]).unwrap();
    // The pick ends the episode: reward 1 (the one task's target), terminated.
    assert_eq!(
        (next.rewards(), next.terminated(), next.truncated()),
        (&[1.0][..], &[true][..], &[false][..])
    );
    assert_eq!(next.picked(), &[Some(0)]);
    // NextStep still shows the ended episode (the fruit is gone) ...
    assert_eq!(next.observations(), &[1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]);
    assert_eq!(next.observations(), same.final_observations());
    // ... and its next step ignores the action and starts the new episode:
    // the one SameStep started at once, from the same generators.
    next.step(&[PICK]).unwrap();
    assert_eq!(
        (next.rewards(), next.terminated(), next.truncated()),
        (&[0.0][..], &[false][..], &[false][..])
    );
    assert_eq!(next.picked(), &[None]);
    assert_eq!(next.observations(), same.observations());
    assert_eq!(next.world(0).unwrap().layout(), same.world(0).unwrap().layout());
    assert_eq!(
        next.world(0).unwrap().episode().length,
        0,
        "the reset step is no step of the episode"
    );
    assert_eq!(next.total_episodes(), 1);
    // From there on both step alike.
    next.step(&[RIGHT]).unwrap();
    same.step(&[RIGHT]).unwrap();
    assert_eq!(next.observations(), same.observations());
}

#[test]
fn never_autoreset_refuses_a_step_after_the_end_until_the_copy_is_reset() {
    let mut one = env(1, Autoreset::Never);
    one.reset_copy(0, Some(1), Some(&fruit_under_robot())).unwrap();
    one.step(&[PICK]).unwrap();
    assert_eq!(one.terminated(), &[true]);
    let before = one.observations().to_vec();
    assert_eq!(one.step(&[RIGHT]), Err(EnvError::NeedsReset));
    assert_eq!(one.observations(), &before[..], "a refused step changes nothing");
    one.reset_copy(0, None, None).unwrap();
    assert_eq!((one.rewards(), one.terminated()), (&[0.0][..], &[false][..]));
    one.step(&[RIGHT]).unwrap();

    let mut two = env(2, Autoreset::Never);
    two.reset_copy(1, None, Some(&fruit_under_robot())).unwrap();
    two.step(&[RIGHT, PICK]).unwrap();
    assert_eq!(two.step(&[RIGHT, RIGHT]), Err(EnvError::CopyNeedsReset { copy: 1 }));
}

#[test]
fn a_copy_reset_with_a_seed_runs_copy_zero_of_an_env_seeded_alike() {
    // Copy 2 of a three-copy env, reset with seed 77, and the single copy
    // of an env built with seed 77: the same episodes, resets included,
    // and with tasks drawn per episode the same tasks.
    let config = WorldConfig::default();
    let tasks = TaskSet::pretraining(&config).unwrap();
    let mut single = VecEnv::new(&config, tasks.clone(), 1, 77).unwrap();
    let mut three = VecEnv::new(&config, tasks, 3, 3).unwrap();
    three.reset_copy(2, Some(77), None).unwrap();
    let n = single.observation_len();
    for step in 0..400 {
        let a = [(step * 7 + 3) % 5];
        single.step(&a).unwrap();
        three.step(&[0, 1, a[0]]).unwrap();
        assert_eq!(single.observations(), &three.observations()[2 * n..3 * n], "step {step}");
        assert_eq!(single.current_tasks()[0], three.current_tasks()[2]);
        assert_eq!(single.rewards()[0], three.rewards()[2]);
    }
    assert!(single.total_episodes() >= 5, "the walk ran through several episodes");
}

#[test]
fn a_bad_layout_or_copy_leaves_the_env_as_it_was() {
    let mut e = env(2, Autoreset::NextStep);
    let before = e.observations().to_vec();
    let outside = Layout { agent: Cell(3, 0), fruits: vec![] };
    assert!(matches!(e.reset_copy(0, Some(1), Some(&outside)), Err(EnvError::OutsideGrid { .. })));
    assert_eq!(e.reset_copy(2, None, None), Err(EnvError::NoSuchCopy { copy: 2, copies: 2 }));
    assert_eq!(e.observations(), &before[..]);
    // And the generators were not reseeded: the env goes on as a twin does.
    let mut twin = env(2, Autoreset::NextStep);
    for _ in 0..20 {
        e.step(&[PICK, RIGHT]).unwrap();
        twin.step(&[PICK, RIGHT]).unwrap();
        assert_eq!(e.observations(), twin.observations());
    }
}
