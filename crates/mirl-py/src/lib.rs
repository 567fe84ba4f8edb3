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

use std::path::Path;

use mirl::Config;
use mirl::base::streams::Stream;
use mirl::nn::{ActorCritic, FusedMlp};
use mirl::robot::checkpoint::{self, CheckpointError};
use mirl::robot::policy::{greedy_action, sample_action, uniform_f32};
use mirl_env::planner::Planner;
use mirl_env::render::{Palette, render};
use mirl_env::{Autoreset, EnvError, Layout, Task, TaskSet, VecEnv, WeightRange, WorldConfig};
use numpy::ndarray::{ArrayView1, ArrayView2};
use numpy::{
    PyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyFileNotFoundError, PyOSError, PyTypeError, PyValueError};
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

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

/// N copies of the Fruit-Picking world (a `mirl_env::VecEnv`) and the
/// buffers Python reads its results from.
#[pyclass(module = "mirl._core")]
#[derive(Clone)]
struct Worlds {
    env: VecEnv,
    config: WorldConfig,
    /// Per copy: the last step's reward, as Gymnasium's float64 (the
    /// f32's decimal, [`decimal`]).
    rewards: Vec<f64>,
    /// The rewards' decimals seen lately.
    decimals: Decimals,
    /// Closed by `close`: `step_gym` refuses to step.
    closed: bool,
    /// Per copy: the type picked in the last step, -1 for none.
    pick: Vec<i64>,
    /// Per copy and type: fruits picked so far in the copy's episode.
    picks: Vec<i64>,
    /// The actions handed to the env, one per copy.
    actions: Vec<usize>,
}

impl Worlds {
    /// Copies every copy's last step into the Gymnasium-typed buffers.
    fn refresh(&mut self) {
        for i in 0..self.env.copies() {
            self.refresh_copy(i);
        }
    }

    /// Copies copy `i`'s last step into the buffers.
    fn refresh_copy(&mut self, i: usize) {
        let k = self.config.fruit_type_count();
        let env = &self.env;
        self.rewards[i] = self.decimals.of(env.rewards()[i]);
        self.pick[i] = env.picked()[i].map_or(-1, |kind| kind as i64);
        if let Some(world) = env.world(i) {
            for (out, &n) in self.picks[i * k..(i + 1) * k].iter_mut().zip(world.episode().picks) {
                *out = i64::from(n);
            }
        }
    }

    /// Worlds around an env (its buffers filled from it).
    fn around(env: VecEnv) -> PyResult<Self> {
        let config = env.world(0).ok_or_else(|| env_error(EnvError::NoCopies))?.config().clone();
        let (copies, k) = (env.copies(), config.fruit_type_count());
        let mut worlds = Self {
            env,
            config,
            rewards: vec![0.0; copies],
            decimals: Decimals::default(),
            closed: false,
            pick: vec![-1; copies],
            picks: vec![0; copies * k],
            actions: vec![0; copies],
        };
        worlds.refresh();
        Ok(worlds)
    }

    /// Steps every copy with `actions`.
    fn step_actions(&mut self) -> PyResult<()> {
        self.env.step(&self.actions).map_err(env_error)?;
        // Python reads episodes from the steps; the env's own record of
        // them would only grow (and be pickled).
        self.env.drain_episodes(|_| ());
        Ok(())
    }

    fn copy(&self, i: usize) -> PyResult<&mirl_env::FruitWorld> {
        self.env
            .world(i)
            .ok_or_else(|| env_error(EnvError::NoSuchCopy { copy: i, copies: self.env.copies() }))
    }
}

/// A read-only numpy view of `data`, kept alive by `owner`.
///
/// # Safety
/// `data` must live inside `owner` and never move or be freed while `owner`
/// lives (the `Worlds` buffers are allocated once and never resized).
unsafe fn view<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
    owner: &Bound<'py, Worlds>,
    data: numpy::ndarray::ArrayView<'_, T, D>,
) -> PyResult<Bound<'py, PyArray<T, D>>> {
    // SAFETY: as the caller promises.
    let array = unsafe { PyArray::borrow_from_array(&data, owner.clone().into_any()) };
    array.getattr("flags")?.setattr("writeable", false)?;
    Ok(array)
}

#[pymethods]
impl Worlds {
    /// `copies` worlds of the config `world_json` (a JSON object of world
    /// fields), with tasks `tasks`, autoresetting as `autoreset` says
    /// (`next-step`, `same-step` or `never`), seeded 0 until reset.
    #[new]
    #[pyo3(signature = (world_json, copies, autoreset, tasks, weights=None, descriptor=None, low=-1.0, high=1.0))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        world_json: &str,
        copies: usize,
        autoreset: &str,
        tasks: &str,
        weights: Option<Vec<f32>>,
        descriptor: Option<Vec<f32>>,
        low: f32,
        high: f32,
    ) -> PyResult<Self> {
        let config = parse_world(world_json)?;
        let mode = match autoreset {
            "next-step" => Autoreset::NextStep,
            "same-step" => Autoreset::SameStep,
            "never" => Autoreset::Never,
            other => {
                return Err(value_error(format!(
                    "autoreset {other:?}: use \"next-step\", \"same-step\" or \"never\""
                )));
            }
        };
        if copies == 0 {
            return Err(env_error(EnvError::NoCopies));
        }
        let tasks = task_set(&config, tasks, weights, descriptor, (low, high))?;
        let env = VecEnv::new(&config, tasks, copies, 0).map_err(env_error)?.with_autoreset(mode);
        Self::around(env)
    }

    /// The whole state (every copy's world, RNGs and episode, the task
    /// draws, the buffers) as bytes: a header with a checksum, then JSON.
    /// `from_state` reads it back; the env then goes on bit for bit.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        let json = serde_json::to_vec(&self.env).map_err(value_error)?;
        let mut bytes = format!("{STATE_HEADER} {:016x}\n", fnv1a(&json)).into_bytes();
        bytes.extend_from_slice(&json);
        Ok(pyo3::types::PyBytes::new(py, &bytes))
    }

    /// Worlds from `state`'s bytes: refused with a ValueError if they are
    /// not a state, were damaged, or do not fit together.
    #[staticmethod]
    fn from_state(bytes: &[u8]) -> PyResult<Self> {
        let damaged = |why: &str| {
            value_error(format!(
                "this is not a saved mirl env state ({why}); it was damaged or made by \
                 another version of mirl: make the env afresh"
            ))
        };
        let split = bytes.iter().position(|&b| b == b'\n').ok_or_else(|| damaged("no header"))?;
        let (header, json) = (&bytes[..split], &bytes[split + 1..]);
        let header = std::str::from_utf8(header).map_err(|_| damaged("no header"))?;
        let sum = header
            .strip_prefix(STATE_HEADER)
            .and_then(|rest| u64::from_str_radix(rest.trim(), 16).ok())
            .ok_or_else(|| damaged("no header"))?;
        if fnv1a(json) != sum {
            return Err(damaged("its checksum does not match"));
        }
        let env: VecEnv = serde_json::from_slice(json).map_err(|e| damaged(&e.to_string()))?;
        env.check_state().map_err(env_error)?;
        Self::around(env)
    }

    /// Closes it: `step_gym` refuses to step from now on.
    fn close(&mut self) {
        self.closed = true;
    }

    /// A copy with a state of its own (what `copy.deepcopy` makes).
    fn duplicate(&self) -> Self {
        self.clone()
    }

    /// The number of copies.
    #[getter]
    fn copies(&self) -> usize {
        self.env.copies()
    }

    /// The length of one observation.
    #[getter]
    fn observation_len(&self) -> usize {
        self.env.observation_len()
    }

    /// The fruit types' names.
    #[getter]
    fn fruit_types(&self) -> Vec<String> {
        self.config.fruit_types.clone()
    }

    /// The world's config, as JSON (every field, defaults filled in).
    #[getter]
    fn world_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.config).map_err(value_error)
    }

    /// The bounds every descriptor entry lies in (the tasks' weights drawn
    /// or told), widened to contain [0, 1].
    #[getter]
    fn descriptor_bounds(&self) -> (f32, f32) {
        let tasks = self.env.tasks();
        let (mut lo, mut hi) = (0.0f32, 1.0f32);
        if let Some(range) = tasks.drawn_weights() {
            lo = lo.min(range.low);
            hi = hi.max(range.high);
        }
        for d in tasks.tasks().iter().flat_map(|t| &t.descriptor) {
            lo = lo.min(*d);
            hi = hi.max(*d);
        }
        (lo, hi)
    }

    /// All observations, `(copies, observation_len)` float32, read-only,
    /// updated in place by every step and reset.
    fn observations<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let this = slf.borrow();
        let (n, d) = (this.env.copies(), this.env.observation_len());
        let data = ArrayView2::from_shape((n, d), this.env.observations()).map_err(value_error)?;
        // SAFETY: the observation buffer is allocated once by VecEnv::new and never resized.
        unsafe { view(slf, data) }
    }

    /// For copies whose episode ended in the last step (`same-step`
    /// autoreset), their last observation, `(copies, obs_len)` float32,
    /// read-only, updated in place (other rows hold stale data).
    fn final_observations<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let this = slf.borrow();
        let (n, d) = (this.env.copies(), this.env.observation_len());
        let data =
            ArrayView2::from_shape((n, d), this.env.final_observations()).map_err(value_error)?;
        // SAFETY: the final-observation buffer is allocated once by VecEnv::new and never resized.
        unsafe { view(slf, data) }
    }

    /// The last step's rewards, `(copies,)` float64, read-only, updated in place.
    fn rewards<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let this = slf.borrow();
        // SAFETY: allocated once in `new`, never resized.
        unsafe { view(slf, ArrayView1::from(&this.rewards[..])) }
    }

    /// Which copies terminated in the last step, `(copies,)` bool.
    fn terminated<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let this = slf.borrow();
        // SAFETY: VecEnv allocates its flags once and never resizes them.
        unsafe { view(slf, ArrayView1::from(this.env.terminated())) }
    }

    /// Which copies were truncated in the last step, `(copies,)` bool.
    fn truncated<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let this = slf.borrow();
        // SAFETY: as for `terminated`.
        unsafe { view(slf, ArrayView1::from(this.env.truncated())) }
    }

    /// The type each copy picked in the last step, -1 for none, `(copies,)` int64.
    fn pick<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let this = slf.borrow();
        // SAFETY: allocated once in `new`, never resized.
        unsafe { view(slf, ArrayView1::from(&this.pick[..])) }
    }

    /// Fruits picked so far in each copy's episode, per type, `(copies, K)` int64.
    fn picks<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let this = slf.borrow();
        let (n, k) = (this.env.copies(), this.config.fruit_type_count());
        let data = ArrayView2::from_shape((n, k), &this.picks[..]).map_err(value_error)?;
        // SAFETY: allocated once in `new`, never resized.
        unsafe { view(slf, data) }
    }

    /// Starts a new episode in every copy: copy i reseeded with `seeds[i]`
    /// (None: its generators continue), from `layout_json` if given.
    #[pyo3(signature = (seeds, layout_json=None))]
    fn reset(&mut self, seeds: Vec<Option<i128>>, layout_json: Option<&str>) -> PyResult<()> {
        if seeds.len() != self.env.copies() {
            return Err(value_error(format!(
                "{} seeds for {} copies: give one seed (or None) per copy",
                seeds.len(),
                self.env.copies()
            )));
        }
        let seeds = seeds.into_iter().map(check_seed).collect::<PyResult<Vec<_>>>()?;
        let layout = layout_json.map(parse_layout).transpose()?;
        if let Some(layout) = &layout {
            self.copy(0)?.check_layout(layout).map_err(env_error)?;
        }
        for (i, seed) in seeds.into_iter().enumerate() {
            self.env.reset_copy(i, seed, layout.as_ref()).map_err(env_error)?;
        }
        self.refresh();
        Ok(())
    }

    /// Steps every copy; `actions` is int64 `(copies,)`. The results are in
    /// the views.
    fn step(&mut self, actions: PyReadonlyArray1<'_, i64>) -> PyResult<()> {
        let n = self.env.copies();
        if actions.len() != n {
            return Err(env_error(EnvError::ActionsLength { expected: n, got: actions.len() }));
        }
        let slice = actions.as_slice().map_err(|_| {
            PyValueError::new_err(
                "actions must be a contiguous array: pass np.ascontiguousarray(actions)",
            )
        })?;
        for (out, &a) in self.actions.iter_mut().zip(slice) {
            *out = usize::try_from(a).unwrap_or(usize::MAX);
        }
        if let Some(&bad) = slice.iter().find(|&&a| a < 0) {
            return Err(out_of_range(bad));
        }
        self.step_actions()?;
        self.refresh();
        Ok(())
    }

    /// Steps a one-copy env with `action`: (reward, terminated, truncated,
    /// picked type or -1); the observation is in the view.
    fn step_one(&mut self, action: i64) -> PyResult<(f64, bool, bool, i64)> {
        if self.env.copies() != 1 {
            return Err(value_error("step_one is for a one-copy env; use step"));
        }
        self.actions[0] = usize::try_from(action).map_err(|_| out_of_range(action))?;
        self.step_actions()?;
        self.refresh_copy(0);
        Ok((self.rewards[0], self.env.terminated()[0], self.env.truncated()[0], self.pick[0]))
    }

    /// Steps a one-copy env as Gymnasium's `Env.step` does: `(obs, reward,
    /// terminated, truncated, {"pick": type or -1, "picks": per type so
    /// far})`, with new arrays for the observation and the picks. (Built
    /// here rather than in Python: the single env's step costs about a
    /// third less.)
    fn step_gym<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, pyo3::types::PyTuple>> {
        // Checked here, not in Python: the single env's step is the one
        // call whose overhead a Python frame's checks would double.
        if self.closed {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "this env is closed; make a new one (or do not close it) to step again",
            ));
        }
        if action.is_instance_of::<pyo3::types::PyBool>() {
            return Err(PyTypeError::new_err(format!(
                "action={}: {AN_ACTION}, not a bool",
                action.repr().map(|r| r.to_string()).unwrap_or_default()
            )));
        }
        let action: i64 = action.extract().map_err(|_| {
            PyTypeError::new_err(format!(
                "{AN_ACTION}, not {} {}",
                action.get_type().name().map(|n| n.to_string()).unwrap_or_default(),
                action.repr().map(|r| r.to_string()).unwrap_or_default()
            ))
        })?;
        let (reward, terminated, truncated, pick) = self.step_one(action)?;
        let obs = PyArray1::from_slice(py, self.env.observations());
        let info = pyo3::types::PyDict::new(py);
        info.set_item(pyo3::intern!(py, "pick"), pick)?;
        info.set_item(pyo3::intern!(py, "picks"), PyArray1::from_slice(py, &self.picks))?;
        (obs, reward, terminated, truncated, info).into_pyobject(py)
    }

    /// Copy i's layout now, as JSON.
    fn layout(&self, i: usize) -> PyResult<String> {
        serde_json::to_string(&self.copy(i)?.layout()).map_err(value_error)
    }

    /// Copy i's task now: (weights, descriptor).
    fn task(&self, i: usize) -> PyResult<(Vec<f32>, Vec<f32>)> {
        let task = self.copy(i)?.task();
        Ok((task.weights.clone(), task.descriptor.clone()))
    }

    /// Copy i as text (`ansi`: with colours).
    #[pyo3(signature = (i, ansi=false))]
    fn render(&self, i: usize, ansi: bool) -> PyResult<String> {
        Ok(render(self.copy(i)?, if ansi { Palette::Ansi } else { Palette::Plain }))
    }

    /// The oracle of copy i's episode, planned from its start under its
    /// task's weights (or `weights`): (value, picks, steps, terminated).
    /// With `beam_width`, an episode past the oracle's reach is planned by
    /// the beam search of that width instead (as `mirl eval` scores a set
    /// robot there).
    #[pyo3(signature = (i, weights=None, beam_width=None))]
    fn oracle(
        &self,
        i: usize,
        weights: Option<Vec<f32>>,
        beam_width: Option<usize>,
    ) -> PyResult<(f64, Vec<usize>, u32, bool)> {
        let world = self.copy(i)?;
        if world.episode().length > 0 {
            return Err(value_error(
                "the oracle plans an episode from its start: call it right after reset, \
                 before the first step (or use mirl.oracle with the layout)",
            ));
        }
        let weights = weights.unwrap_or_else(|| world.task().weights.clone());
        plan_tuple(world.config(), &weights, &world.layout(), beam_width)
    }
}

/// The oracle of an episode of world `world_json` from `layout_json` with
/// pick rewards `weights`: (value, picks, steps, terminated).
/// With `beam_width`, past the oracle's reach the beam search of that width.
#[pyfunction]
#[pyo3(signature = (world_json, weights, layout_json, beam_width=None))]
fn oracle(
    world_json: &str,
    weights: Vec<f32>,
    layout_json: &str,
    beam_width: Option<usize>,
) -> PyResult<(f64, Vec<usize>, u32, bool)> {
    let config = parse_world(world_json)?;
    let layout = parse_layout(layout_json)?;
    plan_tuple(&config, &weights, &layout, beam_width)
}

/// The plan of `layout` by the oracle, or (with `beam_width`) by the oracle
/// where it can plan and the beam search of that width where it cannot.
fn plan_tuple(
    config: &WorldConfig,
    weights: &[f32],
    layout: &Layout,
    beam_width: Option<usize>,
) -> PyResult<(f64, Vec<usize>, u32, bool)> {
    let plan = match beam_width {
        None => mirl_env::oracle::optimal_plan(config, weights, layout),
        Some(0) => return Err(value_error("beam_width is 0; give a width of at least 1")),
        Some(width) => Planner::OracleElseBeam(width).plan(config, weights, layout),
    }
    .map_err(env_error)?;
    // The value as the sum of the rewards Python reads ([`decimal`]), so
    // that it is the return of the plan's episode summed in Python.
    let picking: f64 = plan
        .picks
        .iter()
        .filter_map(|&i| layout.fruits.get(i))
        .map(|&(_, k)| {
            decimal(config.step_reward_with(Some(weights.get(k).copied().unwrap_or(0.0))))
        })
        .sum();
    let other_steps = plan.steps.saturating_sub(plan.picks.len() as u32);
    let value = picking + decimal(config.step_reward_with(None)) * f64::from(other_steps);
    Ok((value, plan.picks, plan.steps, plan.terminated))
}

/// Checks a world config (JSON): the error names the field at fault.
#[pyfunction]
fn check_world(world_json: &str) -> PyResult<()> {
    parse_world(world_json).map(drop)
}

/// The `[world]` table of the mirl config file `path`, as JSON.
#[pyfunction]
fn config_world(path: std::path::PathBuf) -> PyResult<String> {
    let config = Config::load(&path).map_err(|e| match &e {
        mirl::ConfigError::Read { reason, .. } if reason.kind() == std::io::ErrorKind::NotFound => {
            PyFileNotFoundError::new_err(e.to_string())
        }
        _ => value_error(e),
    })?;
    serde_json::to_string(&config.world).map_err(value_error)
}

/// The seed `mirl eval --seed SEED` gives its episodes (its env stream).
#[pyfunction]
#[pyo3(signature = (seed, personalisation, greedy))]
fn eval_env_seed(seed: u64, personalisation: bool, greedy: bool) -> u64 {
    Stream::EvalEnv { personalisation, greedy }.seed(seed)
}

/// `mirl bench env` from Python (Rust alone, no Python in the loop), as
/// its JSON report: the baseline that the Python call cost is measured
/// against.
#[pyfunction]
fn rust_env_bench(
    py: Python<'_>,
    world_json: &str,
    copies: usize,
    seconds: f64,
    repeats: usize,
) -> PyResult<String> {
    let config = parse_world(world_json)?;
    if copies == 0 || repeats == 0 || !(seconds > 0.0 && seconds.is_finite()) {
        return Err(value_error("copies and repeats must be at least 1, seconds positive"));
    }
    let report = py
        .detach(|| mirl::bench::env_throughput(&config, copies, seconds, repeats))
        .map_err(env_error)?;
    serde_json::to_string(&report).map_err(value_error)
}

/// A batch's logits `(n, actions)` and values `(n,)`.
type LogitsAndValues<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>);

/// A trained robot: a mirl checkpoint's network, acting on observations.
#[pyclass(module = "mirl._core")]
struct Robot {
    net: FusedMlp,
    config: Config,
    phase: String,
    env_steps: u64,
    seed: u64,
    preference: Option<Vec<f32>>,
    rng: Pcg64Mcg,
    /// The sampling of an evaluation (`mirl eval`'s stream, reseeded by
    /// `start_evaluation`), apart from `act`'s.
    eval_rng: Pcg64Mcg,
    told: Vec<f32>,
}

#[pymethods]
impl Robot {
    /// Loads `path`; `seed` seeds the sampling of `act`.
    #[new]
    #[pyo3(signature = (path, seed=0))]
    fn new(path: std::path::PathBuf, seed: u64) -> PyResult<Self> {
        let (meta, _) = checkpoint::read(&path).map_err(checkpoint_error)?;
        let config = Config::from_toml(&meta.config_toml, &path).map_err(value_error)?;
        let (net, meta) = checkpoint::load(&path, &config.network_shape(), config.a2c.optimizer)
            .map_err(checkpoint_error)?;
        Ok(Self {
            net,
            config,
            phase: meta.phase,
            env_steps: meta.env_steps,
            seed: meta.seed,
            preference: meta.preference,
            rng: Pcg64Mcg::seed_from_u64(Stream::PythonActing.seed(seed)),
            eval_rng: Pcg64Mcg::seed_from_u64(Stream::EvalSampling.seed(0)),
            told: Vec::new(),
        })
    }

    /// The phase that wrote the checkpoint (`pretrain`, `finetune`, ...).
    #[getter]
    fn phase(&self) -> &str {
        &self.phase
    }

    /// Environment steps of that phase.
    #[getter]
    fn env_steps(&self) -> u64 {
        self.env_steps
    }

    /// The seed of the run that trained it.
    #[getter]
    fn run_seed(&self) -> u64 {
        self.seed
    }

    /// The preference an `infer` session saved with it (told by default).
    #[getter]
    fn preference(&self) -> Option<Vec<f64>> {
        self.preference.as_deref().map(decimals)
    }

    /// The length of the observations it takes.
    #[getter]
    fn observation_len(&self) -> usize {
        self.net.obs_len()
    }

    /// The world it was trained in, as JSON.
    #[getter]
    fn world_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.config.world).map_err(value_error)
    }

    /// The user's preferences of its config (`tasks.preferences`).
    #[getter]
    fn preferences(&self) -> Vec<f64> {
        decimals(&self.config.tasks.preferences)
    }

    /// The run's whole config, as TOML.
    #[getter]
    fn config_toml(&self) -> String {
        self.config.to_toml()
    }

    /// Starts an evaluation whose episodes are seeded `env_seed` (see
    /// `eval_env_seed`): `act_batch(..., evaluation=True)` then samples as
    /// `mirl::robot::eval::evaluate` does (one uniform draw per observation, from
    /// its stream of that seed).
    fn start_evaluation(&mut self, env_seed: u64) {
        self.eval_rng = Pcg64Mcg::seed_from_u64(Stream::EvalSampling.seed(env_seed));
    }

    /// Actions for a batch of observations `(n, observation_len)`: the most
    /// probable (`greedy`) or sampled from its policy; with `w` the
    /// observations' descriptor (their last K entries) is replaced by it.
    #[pyo3(signature = (obs, w=None, greedy=false, evaluation=false))]
    fn act_batch<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        w: Option<Vec<f32>>,
        greedy: bool,
        evaluation: bool,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let (logits, _, a) = self.forward(obs, w)?;
        let rng = if evaluation { &mut self.eval_rng } else { &mut self.rng };
        let actions: Vec<i64> = logits
            .chunks_exact(a)
            .map(|row| {
                if greedy {
                    greedy_action(row) as i64
                } else {
                    sample_action(row, uniform_f32(rng)) as i64
                }
            })
            .collect();
        Ok(PyArray1::from_vec(py, actions))
    }

    /// The policy's logits and the critic's values for a batch.
    #[pyo3(signature = (obs, w=None))]
    fn evaluate_batch<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyReadonlyArray2<'py, f32>,
        w: Option<Vec<f32>>,
    ) -> PyResult<LogitsAndValues<'py>> {
        let rows = obs.shape()[0];
        let (logits, values, a) = self.forward(obs, w)?;
        let logits =
            numpy::ndarray::Array2::from_shape_vec((rows, a), logits).map_err(value_error)?;
        Ok((PyArray2::from_owned_array(py, logits), PyArray1::from_vec(py, values)))
    }
}

impl Robot {
    /// Runs the network on `obs` (descriptor replaced by `w`, or by the
    /// saved preference): the logits, the values, and the number of actions.
    fn forward(
        &mut self,
        obs: PyReadonlyArray2<'_, f32>,
        w: Option<Vec<f32>>,
    ) -> PyResult<(Vec<f32>, Vec<f32>, usize)> {
        let d = self.net.obs_len();
        let shape = obs.shape();
        if shape[1] != d {
            return Err(value_error(format!(
                "observations have {} entries but this robot takes {d}: make the env with the \
                 robot's world (mirl.FruitPicking(**robot.world))",
                shape[1]
            )));
        }
        let k = self.config.world.fruit_type_count();
        let w = w.or_else(|| self.preference.clone());
        if let Some(w) = &w {
            check_weights("w", w, k)?;
        }
        self.told.clear();
        match obs.as_slice() {
            Ok(slice) => self.told.extend_from_slice(slice),
            Err(_) => self.told.extend(obs.as_array().iter().copied()),
        }
        if let Some(w) = &w {
            for row in self.told.chunks_exact_mut(d) {
                row[d - k..].copy_from_slice(w);
            }
        }
        let a = self.net.action_count();
        let (logits, values) = self.net.forward(&self.told);
        Ok((logits.to_vec(), values.to_vec(), a))
    }
}

/// A robot for any preference that reads the world as entities (a file of
/// `mirl pretrain --recipe distill` or `ppo`): it acts on a world, not on
/// an observation vector, so it takes the env's world itself.
#[pyclass(module = "mirl._core")]
struct SetRobot {
    robot: mirl::robot::set_robot::SetRobot,
    config: Config,
    scratch: mirl::robot::set_robot::ActScratch,
}

#[pymethods]
impl SetRobot {
    /// Loads `path`.
    #[new]
    fn new(path: std::path::PathBuf) -> PyResult<Self> {
        let robot = mirl::robot::set_robot::SetRobot::load(&path).map_err(checkpoint_error)?;
        let config = Config::from_toml(&robot.config_toml, &path).map_err(value_error)?;
        Ok(Self { robot, config, scratch: Default::default() })
    }

    /// The recipe that made it (`distill`, `ppo`, `distill+ppo`, ...).
    #[getter]
    fn recipe(&self) -> &str {
        &self.robot.recipe
    }

    /// The recipe's seed.
    #[getter]
    fn run_seed(&self) -> u64 {
        self.robot.seed
    }

    /// The labelled states (distillation) or env steps (PPO) it learned from.
    #[getter]
    fn experience(&self) -> u64 {
        self.robot.experience
    }

    /// The preference a `teach` session saved with it, or None.
    #[getter]
    fn preference(&self) -> Option<Vec<f64>> {
        self.robot.preference.as_deref().map(decimals)
    }

    /// The world of the config it was made from, as JSON.
    #[getter]
    fn world_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.config.world).map_err(value_error)
    }

    /// The worlds it was trained on, as JSON (each number's range).
    #[getter]
    fn trained_on_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.robot.trained_on).map_err(value_error)
    }

    /// The beam's width its config scores it with past the oracle's reach.
    #[getter]
    fn beam_width(&self) -> usize {
        self.config.distill.beam_width
    }

    /// Its config, as TOML.
    #[getter]
    fn config_toml(&self) -> &str {
        &self.robot.config_toml
    }

    /// How it acts: None alone, or `(top, width)`, a rollout over its
    /// `top` best-scored fruits going on greedily (width 0) or by a beam.
    #[getter]
    fn rollout(&self) -> Option<(usize, usize)> {
        self.robot.rollout.map(|r| (r.top, r.width))
    }

    #[setter]
    fn set_rollout(&mut self, rollout: Option<(usize, usize)>) -> PyResult<()> {
        self.robot.rollout = match rollout {
            None => None,
            Some((0, _)) => {
                return Err(value_error(
                    "rollout (0, width): a rollout needs at least 1 candidate, e.g. (3, 1)",
                ));
            }
            Some((top, width)) => Some(mirl::robot::set_robot::Rollout { top, width }),
        };
        Ok(())
    }

    /// What of the world `world_json` lies outside the worlds it was
    /// trained on (empty: one of them).
    fn outside(&self, world_json: &str) -> PyResult<Vec<String>> {
        Ok(self.robot.trained_on.outside(&parse_world(world_json)?))
    }

    /// Its action in each copy of `worlds` (or in copy `i` alone), told
    /// the person wants `w` (default: the preference saved with it, else
    /// each copy's descriptor).
    #[pyo3(signature = (worlds, w=None, i=None))]
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        worlds: PyRef<'py, Worlds>,
        w: Option<Vec<f32>>,
        i: Option<usize>,
    ) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let k = worlds.config.fruit_type_count();
        let w = w.or_else(|| self.robot.preference.clone());
        if let Some(w) = &w {
            check_weights("w", w, k)?;
        }
        let copies = match i {
            Some(i) => i..i + 1,
            None => 0..worlds.env.copies(),
        };
        let mut actions = Vec::with_capacity(copies.len());
        for c in copies {
            let world = worlds.copy(c)?;
            let told = w.as_deref().unwrap_or(&world.task().descriptor);
            actions.push(self.robot.act(world, told, &mut self.scratch) as i64);
        }
        Ok(PyArray1::from_vec(py, actions))
    }
}

/// Checks that `w` has one finite number per fruit type (`k`).
fn check_weights(what: &str, w: &[f32], k: usize) -> PyResult<()> {
    if w.len() != k {
        return Err(env_error(EnvError::TaskLength {
            what: what.into(),
            expected: k,
            got: w.len(),
        }));
    }
    match w.iter().find(|v| !v.is_finite()) {
        Some(bad) => Err(env_error(EnvError::NonFiniteNumber { field: what.into(), value: *bad })),
        None => Ok(()),
    }
}

/// Whether `path` is a set robot's file (else a network robot's, or an
/// error naming why it is neither).
#[pyfunction]
fn is_set_robot(path: std::path::PathBuf) -> PyResult<bool> {
    checkpoint::is_set_robot(&path).map_err(checkpoint_error)
}

/// The starting layouts (as JSON) of the `episodes` episodes `mirl eval
/// --seed SEED` scores a set robot on in the world `world_json` (with
/// `--weights`, or its `profile`-th held-out profile): one world whose
/// first episode is seeded from its stream, the rest following on. Only a
/// reset draws from a world's generator, so these are the episodes
/// whatever the robot does in them.
#[pyfunction]
#[pyo3(signature = (world_json, seed, episodes, profile=0))]
fn set_eval_layouts(
    world_json: &str,
    seed: u64,
    episodes: usize,
    profile: usize,
) -> PyResult<Vec<String>> {
    let config = parse_world(world_json)?;
    let seed = Stream::DistillEval { profile }.seed(seed);
    mirl_env::FruitWorld::starting_layouts(&config, seed, episodes)
        .map_err(env_error)?
        .iter()
        .map(|layout| serde_json::to_string(layout).map_err(value_error))
        .collect()
}

/// Whether `path` is a mirl checkpoint that loads (the error's message if not).
#[pyfunction]
fn check_checkpoint(path: std::path::PathBuf) -> PyResult<()> {
    checkpoint::read(Path::new(&path)).map(drop).map_err(checkpoint_error)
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
