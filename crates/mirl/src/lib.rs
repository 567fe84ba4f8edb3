//! MIRL: multi-task pre-training and personalisation from evaluative
//! feedback, on the Fruit-Picking world of `mirl-env`. It knows nothing of
//! terminals or HTTP: the `mirl` binary and the Python package are its
//! front ends.
//!
//! One folder per concern, bottom up (as the modules are declared below):
//! - [`base`]: what every layer shares (config field errors, the registry
//!   of named parts, metrics, the phases' names, every random stream);
//! - [`nn`]: the network engine behind the learners;
//! - [`people`]: who teaches and how they err (the credit window, the
//!   judge, the [`people::person::Person`] seam, watching, profiles);
//! - [`robot`]: what acts (a pre-trained robot of either kind, its
//!   checkpoint, its policy, its evaluation against the oracle);
//! - [`learn`]: how it learns (A2C, Deep TAMER, `infer`'s posterior, the
//!   stop estimate, distillation from the planner, set PPO, rollouts, the
//!   learners' names);
//! - [`config`]: one TOML, every field documented and checked;
//! - [`session`]: a person teaching a robot, from any front end (a session
//!   is its log; the [`session::rules::Rule`] seam is what a learner does
//!   with it; [`session::LiveSession`] is what a front end holds);
//! - [`experiment`]: the paper's experiment and the simulated studies (the
//!   [`experiment::runner::Experiment`] seam, shards, reports);
//! - [`study`]: a study with people, as `mirl serve` runs it (its folder,
//!   its report, teacher twins, statistics);
//! - [`bench`](mod@bench): throughput measurements behind `mirl bench`.
//!
//! The contracts it implements are in the repository's `docs/`.

// Each module uses only those listed above it (tests/layers.rs checks it;
// rustfmt.toml keeps rustfmt from sorting the list).
pub mod base;
pub mod nn;
pub mod people;
pub mod robot;
pub mod learn;
pub mod config;
pub mod session;
pub mod experiment;
pub mod study;
pub mod bench;

pub use base::field_error::FieldError;
pub use config::{Config, ConfigError, ConfigProblem};
pub use learn::learner::Learner;
