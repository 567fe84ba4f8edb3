//! A saved env state (serde) goes on bit for bit, and a damaged one is
//! refused by name: what the Python envs' pickling and copies stand on.

use mirl_env::{
    Autoreset, Cell, EnvError, ObservationKind, TaskSet, VecEnv, WeightRange, WorldConfig,
};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

fn walled(observation: ObservationKind) -> WorldConfig {
    WorldConfig { walls: vec![Cell(2, 2), Cell(3, 2)], observation, ..WorldConfig::default() }
}

/// Steps `a` and `b` with the same random actions, the results equal at
/// every step; returns how many episodes `a` finished.
fn step_alike(a: &mut VecEnv, b: &mut VecEnv, steps: usize, seed: u64) -> u64 {
    let mut rng = Pcg64Mcg::seed_from_u64(seed);
    let mut actions = vec![0; a.copies()];
    for t in 0..steps {
        for action in &mut actions {
            *action = rng.random_range(0..5);
        }
        a.step(&actions).unwrap();
        b.step(&actions).unwrap();
        assert_eq!(a.observations(), b.observations(), "step {t}");
        assert_eq!(a.final_observations(), b.final_observations(), "step {t}");
        assert_eq!(a.rewards(), b.rewards(), "step {t}");
        assert_eq!((a.terminated(), a.truncated()), (b.terminated(), b.truncated()), "step {t}");
        assert_eq!(a.current_tasks(), b.current_tasks(), "step {t}");
    }
    a.total_episodes()
}

#[test]
fn a_saved_env_goes_on_bit_for_bit_across_episode_ends() {
    let cases = [
        (walled(ObservationKind::Grid), Autoreset::NextStep, false),
        (walled(ObservationKind::Egocentric), Autoreset::SameStep, false),
        (walled(ObservationKind::Grid), Autoreset::SameStep, true),
    ];
    for (config, mode, drawn) in cases {
        let tasks = if drawn {
            TaskSet::any_preference(WeightRange { low: -1.0, high: 1.0 }, 3).unwrap()
        } else {
            TaskSet::pretraining(&config).unwrap()
        };
        let mut env = VecEnv::new(&config, tasks, 4, 21).unwrap().with_autoreset(mode);
        let mut twin = env.clone();
        step_alike(&mut env, &mut twin, 137, 1); // part-way through episodes
        let saved = serde_json::to_string(&env).unwrap();
        let mut restored: VecEnv = serde_json::from_str(&saved).unwrap();
        restored.check_state().unwrap();
        let episodes = step_alike(&mut env, &mut restored, 400, 2);
        assert!(
            episodes >= 4 * 8,
            "{episodes} episodes: the replay crossed resets (RNGs included)"
        );
    }
}

/// The state with one field of copy 1's world replaced by `value` (edited
/// as text: serde_json's `Value` cannot hold the RNGs' 128-bit states).
fn damaged(env: &VecEnv, field: &str, value: serde_json::Value) -> VecEnv {
    let text = serde_json::to_string(env).unwrap();
    let key = format!("\"{field}\":");
    let at = text.match_indices(&key).nth(1).map(|(i, _)| i + key.len()).unwrap();
    let rest = &text[at..];
    let end =
        if rest.starts_with('[') { rest.find(']').unwrap() + 1 } else { rest.find(',').unwrap() };
    let edited = format!("{}{}{}", &text[..at], value, &rest[end..]);
    serde_json::from_str(&edited).unwrap()
}

#[test]
fn a_damaged_state_is_refused_by_name_before_it_can_panic() {
    let config = walled(ObservationKind::Grid);
    let tasks = TaskSet::pretraining(&config).unwrap();
    let env = VecEnv::new(&config, tasks, 2, 5).unwrap();
    env.check_state().unwrap();
    let refusals = [
        ("agent", serde_json::json!([2, 2]), "the robot is off the grid or in a wall"),
        ("agent", serde_json::json!([8, 0]), "the robot is off the grid or in a wall"),
        ("remaining", serde_json::json!(3), "fruits are left"),
        ("occupant", serde_json::json!([0, 1]), "the cells' occupants are not one a cell"),
        ("wall", serde_json::json!(vec![false; 64]), "the grid is not its config's"),
        ("picks", serde_json::json!([1, 0, 0]), "the picks per type do not add up"),
        // Summed in u32 this would overflow (a panic in a debug build).
        ("picks", serde_json::json!([u32::MAX, 1, 0]), "the picks per type do not add up"),
        ("steps", serde_json::json!(51), "51 steps is past max_steps"),
    ];
    for (field, value, says) in refusals {
        match damaged(&env, field, value).check_state() {
            Err(e @ EnvError::DamagedState { .. }) => {
                let text = e.to_string();
                assert!(text.contains(says), "{field}: {text}");
                assert!(text.contains("make the env afresh"), "{text}");
            }
            other => panic!("{field}: {other:?}"),
        }
    }
    // A buffer of the env itself.
    let text = serde_json::to_string(&env).unwrap();
    assert_eq!(text.matches("\"rewards\":[0.0,0.0]").count(), 1);
    let short: VecEnv =
        serde_json::from_str(&text.replace("\"rewards\":[0.0,0.0]", "\"rewards\":[0.0]")).unwrap();
    assert!(matches!(short.check_state(), Err(EnvError::DamagedState { .. })));
}
