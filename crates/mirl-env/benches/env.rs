//! Criterion benchmarks of the world: one env and the vectorised env, random
//! actions, resets included, observation kept current on every step.

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use mirl_env::{Env, FruitWorld, ObservationKind, TaskSet, VecEnv, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

const STEPS: u64 = 10_000;

fn single(c: &mut Criterion, observation: ObservationKind) {
    let config = WorldConfig { observation, ..WorldConfig::default() };
    let tasks = TaskSet::pretraining(&config).unwrap();
    let mut world = FruitWorld::new(&config, &tasks.tasks()[0]).unwrap();
    let mut obs = vec![0.0; world.observation_len()];
    world.reset(Some(0), &mut obs).unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let mut group = c.benchmark_group(format!("single_env_{observation:?}"));
    group.throughput(Throughput::Elements(STEPS));
    group.bench_function("random_steps", |b| {
        b.iter(|| {
            for _ in 0..STEPS {
                let step = world.step(rng.random_range(0..5), &mut obs).unwrap();
                if step.done() {
                    world.reset(None, &mut obs).unwrap();
                }
            }
        })
    });
    group.finish();
}

fn vectorised(c: &mut Criterion) {
    let config = WorldConfig::default();
    let tasks = TaskSet::pretraining(&config).unwrap();
    let mut env = VecEnv::new(&config, tasks, 16, 0).unwrap();
    let mut rng = Pcg64Mcg::seed_from_u64(1);
    let mut actions = vec![0usize; 16];
    let mut group = c.benchmark_group("vec_env_16_grid");
    group.throughput(Throughput::Elements(STEPS));
    group.bench_function("random_steps", |b| {
        b.iter(|| {
            for _ in 0..STEPS / 16 {
                actions.iter_mut().for_each(|a| *a = rng.random_range(0..5));
                env.step(&actions).unwrap();
            }
            env.drain_episodes(|_| {});
        })
    });
    group.finish();
}

fn benches(c: &mut Criterion) {
    single(c, ObservationKind::Grid);
    single(c, ObservationKind::Egocentric);
    vectorised(c);
}

criterion_group!(env_benches, benches);
criterion_main!(env_benches);
