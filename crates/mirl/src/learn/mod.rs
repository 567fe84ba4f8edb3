//! How a robot learns: the on-policy rollout buffer and training log that
//! the network learners share, A2C ([`a2c`]), Deep TAMER ([`tamer`]), the
//! posterior over what a person likes ([`infer`]) and the estimate of when
//! it knows enough ([`stop_estimate`]), a set robot distilled from the
//! planner ([`distill`]) or trained by PPO ([`set_ppo`]), and the learners
//! by name ([`learner`]).

pub mod rollout;
pub mod train_log;
pub mod a2c;
pub mod tamer;
pub mod infer;
pub mod stop_estimate;
pub mod learner;
pub mod distill;
pub mod set_ppo;
