//! `Worlds`: a `VecEnv` and the Gymnasium-typed buffers beside it, handed
//! to Python as read-only numpy views made once; the oracle and the
//! planner on a world's layout; the world's config checked.

use mirl::Config;
use mirl::base::streams::Stream;
use mirl_env::planner::Planner;
use mirl_env::render::{Palette, render};
use mirl_env::{Autoreset, EnvError, Layout, VecEnv, WorldConfig};
use numpy::ndarray::{ArrayView1, ArrayView2};
use numpy::{PyArray, PyArray1, PyArray2, PyReadonlyArray1, PyUntypedArrayMethods};
use pyo3::exceptions::{PyFileNotFoundError, PyTypeError, PyValueError};
use pyo3::prelude::*;

use super::*;

/// N copies of the Fruit-Picking world (a `mirl_env::VecEnv`) and the
/// buffers Python reads its results from.
#[pyclass(module = "mirl._core")]
#[derive(Clone)]
pub(crate) struct Worlds {
    pub(super) env: VecEnv,
    pub(super) config: WorldConfig,
    /// Per copy: the last step's reward, as Gymnasium's float64 (the
    /// f32's decimal, [`decimal`]).
    pub(super) rewards: Vec<f64>,
    /// The rewards' decimals seen lately.
    pub(super) decimals: Decimals,
    /// Closed by `close`: `step_gym` refuses to step.
    pub(super) closed: bool,
    /// Per copy: the type picked in the last step, -1 for none.
    pub(super) pick: Vec<i64>,
    /// Per copy and type: fruits picked so far in the copy's episode.
    pub(super) picks: Vec<i64>,
    /// The actions handed to the env, one per copy.
    pub(super) actions: Vec<usize>,
}

impl Worlds {
    /// Copies every copy's last step into the Gymnasium-typed buffers.
    pub(super) fn refresh(&mut self) {
        for i in 0..self.env.copies() {
            self.refresh_copy(i);
        }
    }

    /// Copies copy `i`'s last step into the buffers.
    pub(super) fn refresh_copy(&mut self, i: usize) {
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
    pub(super) fn around(env: VecEnv) -> PyResult<Self> {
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
    pub(super) fn step_actions(&mut self) -> PyResult<()> {
        self.env.step(&self.actions).map_err(env_error)?;
        // Python reads episodes from the steps; the env's own record of
        // them would only grow (and be pickled).
        self.env.drain_episodes(|_| ());
        Ok(())
    }

    pub(super) fn copy(&self, i: usize) -> PyResult<&mirl_env::FruitWorld> {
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
pub(crate) unsafe fn view<'py, T: numpy::Element, D: numpy::ndarray::Dimension>(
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
    pub(super) fn new(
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
    pub(super) fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, pyo3::types::PyBytes>> {
        let json = serde_json::to_vec(&self.env).map_err(value_error)?;
        let mut bytes = format!("{STATE_HEADER} {:016x}\n", fnv1a(&json)).into_bytes();
        bytes.extend_from_slice(&json);
        Ok(pyo3::types::PyBytes::new(py, &bytes))
    }

    /// Worlds from `state`'s bytes: refused with a ValueError if they are
    /// not a state, were damaged, or do not fit together.
    #[staticmethod]
    pub(super) fn from_state(bytes: &[u8]) -> PyResult<Self> {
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
    pub(super) fn close(&mut self) {
        self.closed = true;
    }

    /// A copy with a state of its own (what `copy.deepcopy` makes).
    pub(super) fn duplicate(&self) -> Self {
        self.clone()
    }

    /// The number of copies.
    #[getter]
    pub(super) fn copies(&self) -> usize {
        self.env.copies()
    }

    /// The length of one observation.
    #[getter]
    pub(super) fn observation_len(&self) -> usize {
        self.env.observation_len()
    }

    /// The fruit types' names.
    #[getter]
    pub(super) fn fruit_types(&self) -> Vec<String> {
        self.config.fruit_types.clone()
    }

    /// The world's config, as JSON (every field, defaults filled in).
    #[getter]
    pub(super) fn world_json(&self) -> PyResult<String> {
        serde_json::to_string(&self.config).map_err(value_error)
    }

    /// The bounds every descriptor entry lies in (the tasks' weights drawn
    /// or told), widened to contain [0, 1].
    #[getter]
    pub(super) fn descriptor_bounds(&self) -> (f32, f32) {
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
    pub(super) fn observations<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let this = slf.borrow();
        let (n, d) = (this.env.copies(), this.env.observation_len());
        let data = ArrayView2::from_shape((n, d), this.env.observations()).map_err(value_error)?;
        // SAFETY: the observation buffer is allocated once by VecEnv::new and never resized.
        unsafe { view(slf, data) }
    }

    /// For copies whose episode ended in the last step (`same-step`
    /// autoreset), their last observation, `(copies, obs_len)` float32,
    /// read-only, updated in place (other rows hold stale data).
    pub(super) fn final_observations<'py>(
        slf: &Bound<'py, Self>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let this = slf.borrow();
        let (n, d) = (this.env.copies(), this.env.observation_len());
        let data =
            ArrayView2::from_shape((n, d), this.env.final_observations()).map_err(value_error)?;
        // SAFETY: the final-observation buffer is allocated once by VecEnv::new and never resized.
        unsafe { view(slf, data) }
    }

    /// The last step's rewards, `(copies,)` float64, read-only, updated in place.
    pub(super) fn rewards<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let this = slf.borrow();
        // SAFETY: allocated once in `new`, never resized.
        unsafe { view(slf, ArrayView1::from(&this.rewards[..])) }
    }

    /// Which copies terminated in the last step, `(copies,)` bool.
    pub(super) fn terminated<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let this = slf.borrow();
        // SAFETY: VecEnv allocates its flags once and never resizes them.
        unsafe { view(slf, ArrayView1::from(this.env.terminated())) }
    }

    /// Which copies were truncated in the last step, `(copies,)` bool.
    pub(super) fn truncated<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<bool>>> {
        let this = slf.borrow();
        // SAFETY: as for `terminated`.
        unsafe { view(slf, ArrayView1::from(this.env.truncated())) }
    }

    /// The type each copy picked in the last step, -1 for none, `(copies,)` int64.
    pub(super) fn pick<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray1<i64>>> {
        let this = slf.borrow();
        // SAFETY: allocated once in `new`, never resized.
        unsafe { view(slf, ArrayView1::from(&this.pick[..])) }
    }

    /// Fruits picked so far in each copy's episode, per type, `(copies, K)` int64.
    pub(super) fn picks<'py>(slf: &Bound<'py, Self>) -> PyResult<Bound<'py, PyArray2<i64>>> {
        let this = slf.borrow();
        let (n, k) = (this.env.copies(), this.config.fruit_type_count());
        let data = ArrayView2::from_shape((n, k), &this.picks[..]).map_err(value_error)?;
        // SAFETY: allocated once in `new`, never resized.
        unsafe { view(slf, data) }
    }

    /// Starts a new episode in every copy: copy i reseeded with `seeds[i]`
    /// (None: its generators continue), from `layout_json` if given.
    #[pyo3(signature = (seeds, layout_json=None))]
    pub(super) fn reset(
        &mut self,
        seeds: Vec<Option<i128>>,
        layout_json: Option<&str>,
    ) -> PyResult<()> {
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
    pub(super) fn step(&mut self, actions: PyReadonlyArray1<'_, i64>) -> PyResult<()> {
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
    pub(super) fn step_one(&mut self, action: i64) -> PyResult<(f64, bool, bool, i64)> {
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
    pub(super) fn step_gym<'py>(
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
    pub(super) fn layout(&self, i: usize) -> PyResult<String> {
        serde_json::to_string(&self.copy(i)?.layout()).map_err(value_error)
    }

    /// Copy i's task now: (weights, descriptor).
    pub(super) fn task(&self, i: usize) -> PyResult<(Vec<f32>, Vec<f32>)> {
        let task = self.copy(i)?.task();
        Ok((task.weights.clone(), task.descriptor.clone()))
    }

    /// Copy i as text (`ansi`: with colours).
    #[pyo3(signature = (i, ansi=false))]
    pub(super) fn render(&self, i: usize, ansi: bool) -> PyResult<String> {
        Ok(render(self.copy(i)?, if ansi { Palette::Ansi } else { Palette::Plain }))
    }

    /// The oracle of copy i's episode, planned from its start under its
    /// task's weights (or `weights`): (value, picks, steps, terminated).
    /// With `beam_width`, an episode past the oracle's reach is planned by
    /// the beam search of that width instead (as `mirl eval` scores a set
    /// robot there).
    #[pyo3(signature = (i, weights=None, beam_width=None))]
    pub(super) fn oracle(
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
pub(crate) fn oracle(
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
pub(crate) fn plan_tuple(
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
pub(crate) fn check_world(world_json: &str) -> PyResult<()> {
    parse_world(world_json).map(drop)
}

/// The `[world]` table of the mirl config file `path`, as JSON.
#[pyfunction]
pub(crate) fn config_world(path: std::path::PathBuf) -> PyResult<String> {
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
pub(crate) fn eval_env_seed(seed: u64, personalisation: bool, greedy: bool) -> u64 {
    Stream::EvalEnv { personalisation, greedy }.seed(seed)
}

/// `mirl bench env` from Python (Rust alone, no Python in the loop), as
/// its JSON report: the baseline that the Python call cost is measured
/// against.
#[pyfunction]
pub(crate) fn rust_env_bench(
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
