//! MIRL: multi-task pre-training and personalisation from evaluative
//! feedback, on the Fruit-Picking world of `mirl-env`.
//!
//! This crate owns what a run is made of: its configuration and the
//! measurements of `mirl bench` today; the agents, teachers and experiments
//! as they land. It knows nothing of terminals or HTTP: the `mirl` binary
//! is the only front end.

pub mod a2c;
pub mod bench;
pub mod checkpoint;
pub mod config;
pub mod credit;
pub mod eval;
pub mod experiment;
pub mod feedback_log;
pub mod metrics;
pub mod nn;
pub mod person;
pub mod report;
pub mod rollout;
pub mod session;
pub mod tamer;
pub mod teacher;

pub use config::{Config, ConfigError, ConfigProblem};
