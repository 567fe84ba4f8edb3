//! Replays every golden trajectory of the spec (written by an independent
//! implementation of `shared/spec/fruit-picking.md`) and matches every field:
//! rewards (to 1e-6), terminated, truncated, the type picked, the robot's
//! cell and the non-zero entries of the observation after every step.

use std::path::PathBuf;

use mirl_env::{Cell, Env, FruitWorld, Layout, Task, WorldConfig};
use serde::Deserialize;

#[derive(Deserialize)]
struct GoldenTask {
    w: Vec<f32>,
    d: Vec<f32>,
}

#[derive(Deserialize)]
struct GoldenStep {
    action: usize,
    reward: f64,
    terminated: bool,
    truncated: bool,
    picked: Option<usize>,
    agent: Cell,
    obs_nonzero: Vec<usize>,
}

#[derive(Deserialize)]
struct GoldenCase {
    name: String,
    config: WorldConfig,
    task: GoldenTask,
    layout: Layout,
    initial_obs_nonzero: Vec<usize>,
    steps: Vec<GoldenStep>,
}

/// `shared/` beside the repository (override with `MIRL_SHARED`).
fn golden_dir() -> PathBuf {
    std::env::var_os("MIRL_SHARED")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared"))
        .join("spec/golden")
}

fn nonzero(obs: &[f32]) -> Vec<usize> {
    obs.iter().enumerate().filter(|(_, v)| **v != 0.0).map(|(i, _)| i).collect()
}

fn replay_file(name: &str) -> usize {
    let path = golden_dir().join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "cannot read {}: {e}. The golden trajectories live in shared/spec/golden beside \
             the repository; set MIRL_SHARED to the shared/ folder if it is elsewhere",
            path.display()
        )
    });
    let mut cases = 0;
    for (line_no, line) in text.lines().enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let case: GoldenCase = serde_json::from_str(line)
            .unwrap_or_else(|e| panic!("{name} line {}: {e}", line_no + 1));
        let k = case.config.fruit_type_count();
        let task = Task::new(case.name.clone(), case.task.w, case.task.d, k).unwrap();
        let mut world =
            FruitWorld::new(&case.config, &task).unwrap_or_else(|e| panic!("{}: {e}", case.name));
        let mut obs = vec![0.0; world.observation_len()];
        world.reset_to(&case.layout, &mut obs).unwrap();
        assert_eq!(nonzero(&obs), case.initial_obs_nonzero, "{}: initial observation", case.name);
        for (t, expected) in case.steps.iter().enumerate() {
            let step = world.step(expected.action, &mut obs).unwrap();
            let at = format!("{} ({name}) step {t}", case.name);
            assert!(
                (f64::from(step.reward) - expected.reward).abs() < 1e-6,
                "{at}: reward {} != {}",
                step.reward,
                expected.reward
            );
            assert_eq!(step.terminated, expected.terminated, "{at}: terminated");
            assert_eq!(step.truncated, expected.truncated, "{at}: truncated");
            assert_eq!(step.picked, expected.picked, "{at}: picked");
            assert_eq!(world.agent(), expected.agent, "{at}: agent");
            assert_eq!(nonzero(&obs), expected.obs_nonzero, "{at}: observation");
            // The incrementally kept observation equals a full rewrite.
            assert_eq!(obs, world.observation(), "{at}: incremental vs full observation");
        }
        assert!(
            world.needs_reset() || case.steps.last().is_none_or(|s| !s.terminated && !s.truncated)
        );
        cases += 1;
    }
    cases
}

#[test]
fn golden_grid_trajectories() {
    assert_eq!(replay_file("trajectories.jsonl"), 14);
}

#[test]
fn golden_egocentric_trajectories() {
    assert_eq!(replay_file("trajectories-egocentric.jsonl"), 14);
}
