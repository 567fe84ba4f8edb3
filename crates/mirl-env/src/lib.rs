//! The Fruit-Picking world of the MIRL paper, as `docs/spec/fruit-picking.md`
//! defines it: a gridworld in which a robot picks fruit of K types, the
//! tasks that say what each pick is worth, and a vectorised env for
//! on-policy learners.
//!
//! This crate knows nothing of neural networks or user interfaces; learners
//! and UIs meet it at the [`Env`] trait and the [`VecEnv`] buffers.
//!
//! ```
//! use mirl_env::{Env, FruitWorld, TaskSet, WorldConfig};
//! let config = WorldConfig::default();
//! let tasks = TaskSet::pretraining(&config)?;
//! let mut world = FruitWorld::new(&config, &tasks.tasks()[0])?;
//! let mut obs = vec![0.0; world.observation_len()];
//! world.reset(Some(7), &mut obs)?;
//! let step = world.step(4, &mut obs)?; // pick
//! assert!(!step.done());
//! # Ok::<(), mirl_env::EnvError>(())
//! ```

mod config;
pub mod entities;
mod env;
mod error;
mod observation;
pub mod oracle;
pub mod planner;
pub mod render;
mod task;
mod vec_env;
mod world;

pub use config::{Cell, MAX_CELLS, MAX_FRUIT_TYPES, ObservationKind, WorldConfig};
pub use env::{Action, Env, Layout, Step};
pub use error::EnvError;
pub use task::{Task, TaskSet, TasksConfig, WeightRange};
pub use vec_env::{Autoreset, EpisodeSummary, VecEnv, derive_seed};
pub use world::{EpisodeView, FruitWorld};
