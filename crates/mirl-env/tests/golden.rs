//! Replays every golden trajectory of the spec (written by an independent
//! implementation of `docs/spec/fruit-picking.md`) and matches every field:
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

/// The copies of the spec's golden trajectories kept in the repository
/// (so a clone tests itself with nothing beside it).
fn golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden")
}

/// Where the copies come from: `shared/spec/golden` beside the repository,
/// present in a developer's checkout (and CI's), absent in a plain clone.
fn spec_golden_dir() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../../shared/spec/golden")
}

fn nonzero(obs: &[f32]) -> Vec<usize> {
    obs.iter().enumerate().filter(|(_, v)| **v != 0.0).map(|(i, _)| i).collect()
}

fn replay_file(name: &str) -> usize {
    let path = golden_dir().join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| {
        panic!(
            "cannot read {}: {e}. The golden trajectories are copies of shared/spec/golden kept \
             in crates/mirl-env/tests/golden",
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

/// Where the spec's own folder is at hand, the copies must equal it: a
/// changed spec must not go untested because the repository kept old copies.
#[test]
fn golden_copies_equal_the_spec_where_it_is_present() {
    let spec = spec_golden_dir();
    if !spec.is_dir() {
        // A plain clone has no shared/ beside it: the copies are all there is.
        eprintln!("{} not present: the repository's copies are the reference", spec.display());
        return;
    }
    for name in ["trajectories.jsonl", "trajectories-egocentric.jsonl"] {
        let ours = std::fs::read(golden_dir().join(name)).unwrap();
        let theirs = std::fs::read(spec.join(name)).unwrap();
        assert!(
            ours == theirs,
            "crates/mirl-env/tests/golden/{name} differs from shared/spec/golden/{name}: refresh \
             it with `cp ../shared/spec/golden/*.jsonl crates/mirl-env/tests/golden/` and rerun \
             the golden tests"
        );
    }
}
