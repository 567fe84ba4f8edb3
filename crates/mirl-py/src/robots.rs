//! `Robot` (a network checkpoint) and `SetRobot` (a set robot, for any
//! world): loaded, checked, acting on observations Python holds.

use std::path::Path;

use mirl::Config;
use mirl::base::streams::Stream;
use mirl::nn::{ActorCritic, FusedMlp};
use mirl::robot::checkpoint;
use mirl::robot::policy::{greedy_action, sample_action, uniform_f32};
use mirl_env::EnvError;
use numpy::{PyArray1, PyArray2, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use super::*;

/// A batch's logits `(n, actions)` and values `(n,)`.
type LogitsAndValues<'py> = (Bound<'py, PyArray2<f32>>, Bound<'py, PyArray1<f32>>);

/// A trained robot: a mirl checkpoint's network, acting on observations.
#[pyclass(module = "mirl._core")]
pub(crate) struct Robot {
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
pub(crate) struct SetRobot {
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
pub(crate) fn check_weights(what: &str, w: &[f32], k: usize) -> PyResult<()> {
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
pub(crate) fn is_set_robot(path: std::path::PathBuf) -> PyResult<bool> {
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
pub(crate) fn set_eval_layouts(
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
pub(crate) fn check_checkpoint(path: std::path::PathBuf) -> PyResult<()> {
    checkpoint::read(Path::new(&path)).map(drop).map_err(checkpoint_error)
}
