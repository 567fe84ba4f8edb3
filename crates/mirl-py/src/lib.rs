//! `mirl._core`: the Rust half of the Python package in `python/`.
//!
//! A thin binding, by design: every rule of the world is `mirl-env`'s and
//! every rule of a robot is `mirl`'s; this crate only turns Python values
//! into theirs and back. The Python half (`mirl.FruitPicking`, the vector
//! env, `mirl.Robot`) gives them Gymnasium's shape.
//!
//! Speed comes from not copying: [`Worlds`] keeps a `VecEnv` and the
//! Gymnasium-typed buffers beside it (rewards as float64, picks as int64),
//! and hands Python numpy arrays that *view* them, made once. A step writes
//! into those buffers and returns nothing. The views are read-only: the
//! world patches its observation in place, so nobody else may write to it.
//!
//! Errors: a bad value raises `ValueError`, a value of the wrong kind
//! `TypeError`, a file that cannot be read `OSError`; each carries the Rust
//! error's message, which names the problem and the fix. Nothing a caller
//! passes reaches a panic.
//!
//! [`worlds`] holds the envs' half, [`robots`] the two robots'; here are
//! the conversions of errors and values they share, and the module.

mod robots;
mod worlds;

use robots::{Robot, SetRobot, check_checkpoint, is_set_robot, set_eval_layouts};
use worlds::{Worlds, check_world, config_world, eval_env_seed, oracle, rust_env_bench};

use mirl::robot::checkpoint::CheckpointError;
use mirl_env::{EnvError, Layout, Task, TaskSet, WeightRange, WorldConfig};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;

fn value_error(e: impl std::fmt::Display) -> PyErr {
    PyValueError::new_err(e.to_string())
}

fn env_error(e: EnvError) -> PyErr {
    value_error(e)
}

/// serde's complaint about a JSON value: a value of the wrong type is a
/// `TypeError`, anything else (unknown field, out of range) a `ValueError`.
fn json_error(what: &str, e: serde_json::Error) -> PyErr {
    // Where in mirl's internal JSON it was says nothing to a Python caller.
    let text = e.to_string();
    let text = text.split(" at line ").next().unwrap_or(&text);
    let message = format!("{what}: {text}");
    if message.contains("invalid type") {
        PyTypeError::new_err(message)
    } else {
        PyValueError::new_err(message)
    }
}

/// An f32 as the float64 a Python user reads: the nearest float64 to the
/// f32's shortest decimal, so a reward of 0.6 reads 0.6 and not
/// 0.6000000238418579 (what widening its bits gives).
fn decimal(x: f32) -> f64 {
    // Display writes the shortest decimal that reads back as `x`.
    x.to_string().parse().unwrap_or_else(|_| f64::from(x))
}

/// What an action is, for the errors that refuse one.
const AN_ACTION: &str = "an action is an integer 0-4 (up, down, left, right, pick)";

/// What a saved env state starts with (then its checksum, then JSON).
const STATE_HEADER: &str = "mirl env state v1";

/// FNV-1a, 64 bits: the checksum of a saved env state (against damage,
/// not against forgery: a pickle runs code anyway).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes
        .iter()
        .fold(0xcbf2_9ce4_8422_2325, |h, &b| (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3))
}

/// Each of `xs` by [`decimal`].
fn decimals(xs: &[f32]) -> Vec<f64> {
    xs.iter().copied().map(decimal).collect()
}

/// [`decimal`] for the few values a world's rewards take (the step reward,
/// it plus each type's weight), kept so a step of many copies formats
/// none of them again.
#[derive(Default, Clone)]
struct Decimals {
    recent: [Option<(u32, f64)>; 16],
    next: usize,
}

impl Decimals {
    fn of(&mut self, x: f32) -> f64 {
        let bits = x.to_bits();
        if let Some((_, d)) = self.recent.iter().flatten().find(|(b, _)| *b == bits) {
            return *d;
        }
        let d = decimal(x);
        self.recent[self.next] = Some((bits, d));
        self.next = (self.next + 1) % self.recent.len();
        d
    }
}

fn checkpoint_error(e: CheckpointError) -> PyErr {
    match &e {
        CheckpointError::Io { reason, .. } if reason.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        CheckpointError::Io { .. } => PyOSError::new_err(e.to_string()),
        _ => value_error(e),
    }
}

fn parse_world(world_json: &str) -> PyResult<WorldConfig> {
    let config: WorldConfig =
        serde_json::from_str(world_json).map_err(|e| json_error("world", e))?;
    config.validate().map_err(env_error)?;
    Ok(config)
}

fn parse_layout(layout_json: &str) -> PyResult<Layout> {
    serde_json::from_str(layout_json).map_err(|e| {
        json_error(
            "options[\"layout\"] (write it as {\"agent\": [x, y], \"fruits\": [[[x, y], type], ...]})",
            e,
        )
    })
}

/// The tasks of a world's episodes, as the Python constructor names them.
fn task_set(
    config: &WorldConfig,
    kind: &str,
    weights: Option<Vec<f32>>,
    descriptor: Option<Vec<f32>>,
    range: (f32, f32),
) -> PyResult<TaskSet> {
    let k = config.fruit_type_count();
    match kind {
        "pretraining" => TaskSet::pretraining(config).map_err(env_error),
        "fixed" => {
            let weights = weights.ok_or_else(|| value_error("a fixed task needs weights"))?;
            let descriptor = descriptor.unwrap_or_else(|| vec![0.0; k]);
            let task = Task::new("custom", weights, descriptor, k).map_err(env_error)?;
            TaskSet::single(task, k).map_err(env_error)
        }
        "any" => TaskSet::any_preference(WeightRange { low: range.0, high: range.1 }, k)
            .map_err(env_error),
        other => Err(value_error(format!(
            "tasks = {other:?}: use \"pretraining\" (a one-hot task per episode), \"fixed\" \
             (weights and descriptor given) or \"any\" (weights drawn per episode and told)"
        ))),
    }
}

/// A negative action: the world's own message, which names the valid range.
fn out_of_range(action: i64) -> PyErr {
    value_error(
        EnvError::ActionOutOfRange { action: 0, count: mirl_env::Action::COUNT }
            .to_string()
            .replacen("action 0", &format!("action {action}"), 1),
    )
}

/// A seed as the worlds take it: an integer in [0, 2^64).
fn check_seed(seed: Option<i128>) -> PyResult<Option<u64>> {
    seed.map(|s| {
        u64::try_from(s).map_err(|_| {
            value_error(format!(
                "seed {s} is not in [0, 2**64); give a non-negative integer below 2**64"
            ))
        })
    })
    .transpose()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<Worlds>()?;
    m.add_class::<Robot>()?;
    m.add_class::<SetRobot>()?;
    m.add_function(wrap_pyfunction!(is_set_robot, m)?)?;
    m.add_function(wrap_pyfunction!(set_eval_layouts, m)?)?;
    m.add_function(wrap_pyfunction!(oracle, m)?)?;
    m.add_function(wrap_pyfunction!(eval_env_seed, m)?)?;
    m.add_function(wrap_pyfunction!(check_world, m)?)?;
    m.add_function(wrap_pyfunction!(rust_env_bench, m)?)?;
    m.add_function(wrap_pyfunction!(config_world, m)?)?;
    m.add_function(wrap_pyfunction!(check_checkpoint, m)?)?;
    m.add(
        "DEFAULT_WORLD_JSON",
        serde_json::to_string(&WorldConfig::default()).map_err(value_error)?,
    )?;
    Ok(())
}
