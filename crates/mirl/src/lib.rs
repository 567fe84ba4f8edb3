//! MIRL: multi-task pre-training and personalisation from evaluative
//! feedback, on the Fruit-Picking world of `mirl-env`.
//!
//! This crate owns what a run is made of: its configuration and the
//! measurements of `mirl bench` today; the agents, teachers and experiments
//! as they land. It knows nothing of terminals or HTTP: the `mirl` binary
//! is the only front end.

// Each module uses only those listed above it (tests/layers.rs checks it;
// rustfmt.toml keeps rustfmt from sorting the list).
// Below everything: the parts every layer uses.
pub mod field;
pub mod metrics;
pub mod nn;
pub mod phase;
pub mod policy;
pub mod rollout;
pub mod streams;
pub mod profiles;
pub mod train_log;
// People and their feedback.
pub mod credit;
pub mod teacher;
pub mod person;
pub mod watching;
// The learners, and what they are configured by.
pub mod a2c;
pub mod tamer;
pub mod infer;
pub mod learner;
pub mod checkpoint;
pub mod config;
pub mod eval;
pub mod personalise;
// On top: live sessions and their logs, then the studies (which simulate
// sessions) and benchmarks.
pub mod feedback_log;
pub mod session;
pub mod bench;
pub mod experiment;

pub use config::{Config, ConfigError, ConfigProblem};
pub use field::FieldError;
pub use learner::Learner;
