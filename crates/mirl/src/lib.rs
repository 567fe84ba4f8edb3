//! MIRL: multi-task pre-training and personalisation from evaluative
//! feedback, on the Fruit-Picking world of `mirl-env`. It knows nothing of
//! terminals or HTTP: the `mirl` binary and the Python package are its
//! front ends.
//!
//! A map, bottom up (as the modules are declared below):
//! - the engine: [`registry`] (the named parts a crate of one's own adds
//!   to), [`nn`] (the actor-critic network and its kernels),
//!   [`rollout`], [`policy`], [`metrics`], [`streams`] (every random
//!   stream, named), [`profiles`];
//! - people: [`credit`] (the TAMER credit window), [`teacher`] (what a
//!   judge makes of a step), [`person`] (the [`person::Person`] seam: when
//!   and how wrongly they say it), [`watching`];
//! - learners: [`a2c`], [`tamer`], [`infer`] (a posterior over the
//!   person's weights), [`enough`] (the stop estimate: what it would reach
//!   if teaching stopped now), [`distill`] (a robot for any preference taught by
//!   the planner, DAgger), [`set_ppo`] (the same network by PPO, from
//!   reward alone), [`robot`] (a session's robot, either kind),
//!   [`learner`] (their names), [`checkpoint`],
//!   [`config`], [`eval`] (and the oracle);
//! - sessions: [`feedback_log`], [`session`] (a session is its log; the
//!   [`session::rules::Rule`] seam is what a learner does with it;
//!   [`session::LiveSession`] is what a front end holds), [`study_folder`]
//!   (a study participant's files, as `mirl serve` writes them), [`taught`] (a
//!   simulated person teaching a session, measured at checkpoints: how the
//!   personalise study measures every row);
//! - on top: [`bench`](mod@bench), and [`experiment`] (the paper's experiment and the
//!   studies, the [`experiment::study::Study`] seam, shards and reports).
//!
//! The contracts it implements are in the repository's `docs/`.

// Each module uses only those listed above it (tests/layers.rs checks it;
// rustfmt.toml keeps rustfmt from sorting the list).
// Below everything: the parts every layer uses.
pub mod field;
pub mod registry;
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
pub mod enough;
pub mod learner;
pub mod checkpoint;
pub mod set_robot;
pub mod robot;
pub mod distill;
pub mod set_ppo;
pub mod config;
pub mod eval;
// On top: live sessions and their logs, then the studies (which simulate
// sessions) and benchmarks.
pub mod feedback_log;
pub mod session;
pub mod study_folder;
pub mod taught;
pub mod bench;
pub mod experiment;

pub use config::{Config, ConfigError, ConfigProblem};
pub use field::FieldError;
pub use learner::Learner;
