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
    let grid = WorldConfig {
        observation: ObservationKind::Grid,
        ..world.clone()
    };
    let ego = WorldConfig {
        observation: ObservationKind::Egocentric,
        ..world.clone()
    };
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
    fn a_short_bench_measures_something() {
        let report = env_throughput(&WorldConfig::default(), 4, 0.01, 2).unwrap();
        assert!(report.single_grid.median > 1000.0);
        assert!(report.vec_grid.median > 1000.0);
        assert_eq!(report.single_egocentric.repeats.len(), 2);
    }
}
