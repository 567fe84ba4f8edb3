//! Throughput measurements behind `mirl bench`.
//!
//! Each figure is the median of several timed repeats, with the slowest and
//! fastest beside it, so a reader can see how noisy the machine was. The
//! workload is the one the issue names: random actions, resets included,
//! the observation kept current on every step.

use std::time::{Duration, Instant};

use mirl_env::{Env, EnvError, FruitWorld, ObservationKind, TaskSet, VecEnv, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use thiserror::Error;

use crate::base::field_error::FieldError;
use crate::nn::FirstLayer;

pub mod cost;
pub mod planners;

/// Why a benchmark could not run.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum BenchError {
    /// The world refused its config or a step.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// The learner's config cannot be used.
    #[error(transparent)]
    Settings(#[from] FieldError),
}

/// Steps per second over several repeats.
#[derive(Debug, Clone, Serialize)]
pub struct Throughput {
    /// The median over repeats.
    pub median: f64,
    /// The slowest repeat.
    pub min: f64,
    /// The fastest repeat.
    pub max: f64,
    /// The steps per second of every repeat, in order.
    pub repeats: Vec<f64>,
}

impl Throughput {
    fn from_repeats(repeats: Vec<f64>) -> Self {
        let mut sorted = repeats.clone();
        sorted.sort_by(f64::total_cmp);
        let median = match sorted.len() {
            0 => f64::NAN,
            n if n % 2 == 1 => sorted[n / 2],
            n => 0.5 * (sorted[n / 2 - 1] + sorted[n / 2]),
        };
        Self {
            median,
            min: sorted.first().copied().unwrap_or(f64::NAN),
            max: sorted.last().copied().unwrap_or(f64::NAN),
            repeats,
        }
    }
}

/// The report of `mirl bench env`.
#[derive(Debug, Clone, Serialize)]
pub struct EnvBench {
    /// Always "env".
    pub bench: &'static str,
    /// Seconds timed per repeat.
    pub seconds_per_repeat: f64,
    /// One env, `grid` observation: steps per second.
    pub single_grid: Throughput,
    /// One env, `egocentric` observation: steps per second.
    pub single_egocentric: Throughput,
    /// The number of copies of the vectorised env.
    pub vec_copies: usize,
    /// The vectorised env, `grid`: environment steps (all copies) per second.
    pub vec_grid: Throughput,
}

/// Times `body` (which returns how many steps it took) for `seconds`.
fn timed(seconds: f64, mut body: impl FnMut() -> Result<u64, EnvError>) -> Result<f64, EnvError> {
    let budget = Duration::from_secs_f64(seconds);
    let start = Instant::now();
    let mut steps = 0u64;
    while start.elapsed() < budget {
        steps += body()?;
    }
    Ok(steps as f64 / start.elapsed().as_secs_f64())
}

const CHUNK: u64 = 1 << 16;

fn single(world: &WorldConfig, seconds: f64, repeats: usize) -> Result<Throughput, EnvError> {
    let tasks = TaskSet::pretraining(world)?;
    let mut env = FruitWorld::new(world, &tasks.tasks()[0])?;
    let mut obs = vec![0.0; env.observation_len()];
    env.reset(Some(0), &mut obs)?;
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let runs = (0..repeats)
        .map(|_| {
            timed(seconds, || {
                for _ in 0..CHUNK {
                    if env.step(rng.random_range(0..5), &mut obs)?.done() {
                        env.reset(None, &mut obs)?;
                    }
                }
                Ok(CHUNK)
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Throughput::from_repeats(runs))
}

fn vectorised(
    world: &WorldConfig,
    copies: usize,
    seconds: f64,
    repeats: usize,
) -> Result<Throughput, EnvError> {
    let mut env = VecEnv::new(world, TaskSet::pretraining(world)?, copies, 0)?;
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let mut actions = vec![0usize; copies];
    let rounds = (CHUNK / copies as u64).max(1);
    let runs = (0..repeats)
        .map(|_| {
            timed(seconds, || {
                for _ in 0..rounds {
                    actions.iter_mut().for_each(|a| *a = rng.random_range(0..5));
                    env.step(&actions)?;
                }
                env.drain_episodes(|_| {});
                Ok(rounds * copies as u64)
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    Ok(Throughput::from_repeats(runs))
}

/// Measures the world's throughput: one env with each observation, and the
/// vectorised env with `copies` copies, each `repeats` times for `seconds`.
pub fn env_throughput(
    world: &WorldConfig,
    copies: usize,
    seconds: f64,
    repeats: usize,
) -> Result<EnvBench, EnvError> {
    let grid = WorldConfig { observation: ObservationKind::Grid, ..world.clone() };
    let ego = WorldConfig { observation: ObservationKind::Egocentric, ..world.clone() };
    Ok(EnvBench {
        bench: "env",
        seconds_per_repeat: seconds,
        single_grid: single(&grid, seconds, repeats)?,
        single_egocentric: single(&ego, seconds, repeats)?,
        vec_copies: copies,
        vec_grid: vectorised(&grid, copies, seconds, repeats)?,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn median_min_max() {
        let t = Throughput::from_repeats(vec![3.0, 1.0, 2.0, 10.0]);
        assert_eq!((t.median, t.min, t.max), (2.5, 1.0, 10.0));
    }

    #[test]
    fn the_train_matrix_measures_each_view_with_each_first_layer() {
        let world =
            WorldConfig { width: 4, height: 4, fruits_per_type: 1, ..WorldConfig::default() };
        let a2c = crate::learn::a2c::A2cConfig { copies: 2, hidden: vec![8], ..Default::default() };
        let views = [ObservationKind::Grid, ObservationKind::Egocentric];
        let layers = [FirstLayer::Dense, FirstLayer::Sparse];
        let m = train_matrix(&world, &a2c, &views, &layers, 0.01, 1).unwrap();
        assert_eq!(m.rows.len(), 4);
        for (r, (v, l)) in m.rows.iter().zip([(0, 0), (0, 1), (1, 0), (1, 1)]) {
            assert_eq!((r.observation, r.first_layer), (views[v], layers[l]));
            assert!(r.train.median > 0.0 && r.gflops > 0.0);
            // The sparse layer does less arithmetic than the dense one.
            assert!(r.cost.flops_per_step_sparse < r.cost.flops_per_step_dense);
        }
        assert_eq!(m.table().lines().count(), 8, "{}", m.table());
    }

    #[test]
    fn a_short_bench_measures_something() {
        let report = env_throughput(&WorldConfig::default(), 4, 0.01, 2).unwrap();
        assert!(report.single_grid.median > 1000.0);
        assert!(report.vec_grid.median > 1000.0);
        assert_eq!(report.single_egocentric.repeats.len(), 2);
    }
}

/// The report of `mirl bench train`.
#[derive(Debug, Clone, Serialize)]
pub struct TrainBench {
    /// Always "train".
    pub bench: &'static str,
    /// Environment copies.
    pub copies: usize,
    /// Hidden layer widths.
    pub hidden: Vec<usize>,
    /// Observation kind.
    pub observation: ObservationKind,
    /// How the first layer is computed.
    pub first_layer: FirstLayer,
    /// Seconds timed per repeat.
    pub seconds_per_repeat: f64,
    /// A2C training (multi-task pre-training, one thread): env steps per second.
    pub train: Throughput,
    /// One update alone (forward, backward, clip, optimiser step) on a batch
    /// of `n_steps x copies` rows: microseconds, median over repeats.
    pub update_micros: Throughput,
    /// What a step costs, counted.
    pub cost: cost::StepCost,
    /// FLOPs per step (of this first layer) x the median steps per second.
    pub gflops: f64,
}

/// The report of `mirl bench train`: each view with each first layer, and
/// the core's peak they are measured against.
#[derive(Debug, Clone, Serialize)]
pub struct TrainMatrix {
    /// Always "train".
    pub bench: &'static str,
    /// The core's peak.
    pub peak: cost::Peak,
    /// One row per (view, first layer).
    pub rows: Vec<TrainBench>,
}

impl TrainMatrix {
    /// A table for people: steps/s, FLOPs, fractions of the peak.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{}: peak of one core {:.1} GFLOP/s ({} FMA), sgemm 256^3 {:.1} GFLOP/s\n\n\
             | view | first layer | env steps/s (min-max) | update µs | kFLOP/step | active inputs | \
             GFLOP/s | % of FMA peak | % of sgemm | bytes/step |\n\
             |---|---|---:|---:|---:|---:|---:|---:|---:|---:|\n",
            self.peak.cpu, self.peak.fma_gflops, self.peak.vector, self.peak.sgemm_gflops
        );
        for r in &self.rows {
            let flops = match r.first_layer {
                FirstLayer::Dense => r.cost.flops_per_step_dense,
                FirstLayer::Sparse => r.cost.flops_per_step_sparse,
            };
            out.push_str(&format!(
                "| {:?} | {:?} | {:.0}k ({:.0}k-{:.0}k) | {:.0} | {:.1} | {:.1} | {:.1} | {:.1} | {:.1} | {:.0} |\n",
                r.observation,
                r.first_layer,
                r.train.median / 1e3,
                r.train.min / 1e3,
                r.train.max / 1e3,
                r.update_micros.median,
                flops / 1e3,
                r.cost.active_inputs_per_row,
                r.gflops,
                100.0 * r.gflops / self.peak.fma_gflops,
                100.0 * r.gflops / self.peak.sgemm_gflops,
                r.cost.bytes_per_step,
            ));
        }
        out
    }
}

/// `mirl bench train`: [`train_throughput`] for each of `views` with each
/// of `layers`, and the core's peak.
pub fn train_matrix(
    world: &WorldConfig,
    a2c: &crate::learn::a2c::A2cConfig,
    views: &[ObservationKind],
    layers: &[FirstLayer],
    seconds: f64,
    repeats: usize,
) -> Result<TrainMatrix, BenchError> {
    let peak = cost::measure_peak(seconds.clamp(0.01, 1.0));
    let mut rows = Vec::new();
    for &view in views {
        for &first_layer in layers {
            let world = WorldConfig { observation: view, ..world.clone() };
            let a2c = crate::learn::a2c::A2cConfig { first_layer, ..a2c.clone() };
            rows.push(train_throughput(&world, &a2c, seconds, repeats)?);
        }
    }
    Ok(TrainMatrix { bench: "train", peak, rows })
}

/// Measures A2C's training throughput on the pre-training tasks.
pub fn train_throughput(
    world: &WorldConfig,
    a2c: &crate::learn::a2c::A2cConfig,
    seconds: f64,
    repeats: usize,
) -> Result<TrainBench, BenchError> {
    use crate::learn::a2c::A2c;
    use crate::learn::train_log::TrainOptions;
    use crate::nn::{ActorCritic, UpdateBatch};
    use crate::people::teacher::TaskReward;
    let tasks = TaskSet::pretraining(world)?;
    let fresh = || -> Result<_, BenchError> {
        let env = VecEnv::new(world, tasks.clone(), a2c.copies, 0)?;
        let net = a2c.network(env.observation_len(), mirl_env::Action::COUNT, 0)?;
        Ok((env, A2c::new(a2c.clone(), net, 0)))
    };
    let chunk = (a2c.copies * a2c.n_steps * 200) as u64;
    let mut runs = Vec::with_capacity(repeats);
    let (mut env, mut learner) = fresh()?;
    for repeat in 0..repeats {
        // Each repeat trains from the same start (seed 0): the same steps,
        // bit for bit, as far as it gets. A run that went on would time a
        // further-trained agent, and the egocentric view's cost follows
        // where the agent goes.
        if repeat > 0 {
            (env, learner) = fresh()?;
        }
        let start = Instant::now();
        let mut steps = 0u64;
        while start.elapsed().as_secs_f64() < seconds {
            let options = TrainOptions { budget: chunk, log_every: chunk, window: 100 };
            let log = learner.train(&mut env, &mut TaskReward, options, &mut |_, _| {})?;
            steps += log.env_steps;
        }
        runs.push(steps as f64 / start.elapsed().as_secs_f64());
    }
    // The update alone, on a batch like the rollout's.
    let rows = a2c.copies * a2c.n_steps;
    let obs: Vec<f32> =
        env.observations().iter().cycle().take(rows * env.observation_len()).copied().collect();
    let actions: Vec<u8> = (0..rows).map(|i| (i % 5) as u8).collect();
    let adv: Vec<f32> = (0..rows).map(|i| (i as f32 * 0.37).sin()).collect();
    let ret: Vec<f32> = (0..rows).map(|i| (i as f32 * 0.11).cos()).collect();
    let batch =
        UpdateBatch { observations: &obs, actions: &actions, advantages: &adv, returns: &ret };
    let weights = crate::nn::LossWeights {
        ent_coef: a2c.ent_coef,
        vf_coef: a2c.vf_coef,
        max_grad_norm: a2c.max_grad_norm,
    };
    let model = learner.model_mut();
    let mut micros = Vec::with_capacity(repeats);
    for _ in 0..repeats {
        let start = Instant::now();
        let mut n = 0u32;
        while start.elapsed().as_secs_f64() < seconds.min(0.5) || n == 0 {
            model.update(&batch, &weights, 1e-9);
            n += 1;
        }
        micros.push(start.elapsed().as_secs_f64() * 1e6 / f64::from(n));
    }
    let shape = crate::nn::MlpShape {
        obs_len: env.observation_len(),
        hidden: a2c.hidden.clone(),
        actions: mirl_env::Action::COUNT,
    };
    let active = cost::active_inputs(&obs, env.observation_len());
    let cost = cost::step_cost(&shape, a2c.copies, rows, a2c.optimizer.state_copies(), active);
    let train = Throughput::from_repeats(runs);
    let flops = match a2c.first_layer {
        FirstLayer::Dense => cost.flops_per_step_dense,
        FirstLayer::Sparse => cost.flops_per_step_sparse,
    };
    Ok(TrainBench {
        bench: "train",
        copies: a2c.copies,
        hidden: a2c.hidden.clone(),
        observation: world.observation,
        first_layer: a2c.first_layer,
        seconds_per_repeat: seconds,
        gflops: flops * train.median / 1e9,
        train,
        update_micros: Throughput::from_repeats(micros),
        cost,
    })
}

/// How long something took, over many times it happened.
#[derive(Debug, Clone, Serialize)]
pub struct Latency {
    /// How many were timed.
    pub count: usize,
    /// Median microseconds.
    pub median_micros: f64,
    /// 99th percentile, microseconds.
    pub p99_micros: f64,
    /// The slowest, microseconds.
    pub max_micros: f64,
}

impl Latency {
    fn of(mut micros: Vec<f64>) -> Self {
        micros.sort_by(f64::total_cmp);
        let at = |q: f64| {
            micros.get(((micros.len() as f64 - 1.0) * q).round() as usize).copied().unwrap_or(0.0)
        };
        Self {
            count: micros.len(),
            median_micros: at(0.5),
            p99_micros: at(0.99),
            max_micros: micros.last().copied().unwrap_or(0.0),
        }
    }
}

/// One learner's compute in a session, per record it is fed.
#[derive(Debug, Clone, Serialize)]
pub struct LearnerCompute {
    /// `a2c`, `tamer` or `infer`.
    pub learner: &'static str,
    /// Each signal (its credit and any update it makes).
    pub signal: Latency,
    /// Each step shown (and any update it makes: a2c's every n_steps once
    /// credit is final, Deep TAMER's replay).
    pub step: Latency,
    /// Each episode's start.
    pub episode: Latency,
}

/// The report of `mirl bench signal`.
#[derive(Debug, Clone, Serialize)]
pub struct SignalBench {
    /// Always "signal".
    pub bench: &'static str,
    /// Signals in the timed session.
    pub signals: u64,
    /// Per learner.
    pub learners: Vec<LearnerCompute>,
}

/// Times what each learner of a live session computes per record: an
/// `attentive` simulated person teaches it for `signals` signals (the
/// records kept), then a fresh learner is fed the same records one by one,
/// each timed. A session must keep pace with a person: this is how long a
/// record holds the learner thread (the screen never waits on it).
pub fn signal_compute(
    config: &crate::config::Config,
    signals: u64,
) -> Result<SignalBench, crate::session::SessionError> {
    use crate::config::PretrainTasks;
    use crate::learn::infer::Exploration;
    use crate::learn::learner::Learner;
    use crate::nn::FusedMlp;
    use crate::people::person::{Preset, SimulatedPerson};
    use crate::people::teacher::BinaryTeacher;
    use crate::session::log::Record;
    use crate::session::{SessionLearner, SimulatedClock, simulate};
    let mut config = config.clone();
    config.a2c.lr_schedule = crate::learn::a2c::LrSchedule::Constant;
    if config.experiment.pretrain_tasks == PretrainTasks::OneHot {
        // The compute is the same; `infer` only needs to be allowed.
        config.experiment.pretrain_tasks = PretrainTasks::AnyPreference(Default::default());
    }
    let toml = config.to_toml();
    let mut learners = Vec::new();
    for kind in Learner::BUILT_IN {
        let fresh = || -> Result<SessionLearner, crate::session::SessionError> {
            let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 0)?;
            let path = std::path::Path::new("bench");
            SessionLearner::new(path, config.clone(), toml.clone(), kind, 1, net)
        };
        let mut learner = fresh()?;
        let judge = BinaryTeacher::new(&config.tasks.preferences, 2);
        let person = SimulatedPerson::new(judge, Preset::Attentive.faults(), 3)?;
        let clock = SimulatedClock {
            step_seconds: Preset::Attentive.faults().step_seconds,
            max_steps: 1_000_000,
            env_seed: 4,
            acting_seed: 5,
            keep_records: true,
        };
        let records = simulate(&mut learner, person, clock, Exploration::Thompson, |_, p| {
            Ok((p.signals < signals, None))
        })?;
        let mut learner = fresh()?;
        let (mut signal, mut step, mut episode) = (Vec::new(), Vec::new(), Vec::new());
        for record in &records {
            let start = Instant::now();
            learner.feed(record)?;
            let micros = start.elapsed().as_secs_f64() * 1e6;
            match record {
                Record::Signal { .. } => signal.push(micros),
                Record::Step { .. } => step.push(micros),
                Record::Episode { .. } => episode.push(micros),
                _ => {}
            }
        }
        learners.push(LearnerCompute {
            learner: kind.name(),
            signal: Latency::of(signal),
            step: Latency::of(step),
            episode: Latency::of(episode),
        });
    }
    Ok(SignalBench { bench: "signal", signals, learners })
}

#[cfg(test)]
mod signal_tests {
    use super::*;

    #[test]
    fn each_learner_is_timed_on_the_same_session() {
        let mut config = crate::config::Config::default();
        config.a2c.hidden = vec![16];
        let report = signal_compute(&config, 12).unwrap();
        let names: Vec<&str> = report.learners.iter().map(|l| l.learner).collect();
        assert_eq!(names, ["a2c", "tamer", "infer"]);
        for l in &report.learners {
            assert_eq!(l.signal.count, 12, "{}", l.learner);
            assert!(l.step.count > 12 && l.episode.count > 0, "{l:?}");
            assert!(l.signal.median_micros <= l.signal.p99_micros);
            assert!(l.signal.p99_micros <= l.signal.max_micros);
        }
        assert_eq!(Latency::of(vec![3.0, 1.0, 2.0]).median_micros, 2.0);
    }
}
