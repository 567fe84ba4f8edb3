//! What does the person like? A posterior over their preference weights w
//! from their timed approvals and disapprovals (issue 10's `infer`).
//!
//! The robot is pre-trained to act well for any w it is told
//! (`pretrain_tasks = { any-preference = .. }`), so personalisation is
//! inference: each signal is evidence about w through an explicit model of
//! the person, and the robot acts for a w drawn from (or summarising) the
//! posterior.
//!
//! The person model is the `binary` teacher's, with slips: a pick of type k
//! is approved with probability `p_k(w) = max(w_k, 0) / max_j w_j` (never,
//! when nothing is liked), and each signal is flipped with probability
//! `flip`. A signal is credited by the credit window to the steps on screen
//! before it; it is about one of the *picks* among them (a person judging
//! picks says nothing of moves), with probability proportional to their
//! credit. A person judges each pick once, so a pick an earlier signal was
//! about counts for a later one only by the share no signal has taken yet
//! ([`credit_picks`]); otherwise an approval of a liked pick is read as
//! partly about a disliked one shown just before it, and a person who is
//! never wrong can teach the posterior that the disliked type is liked.
//! Its likelihood given w is that mixture; a signal whose window holds no
//! pick carries no evidence.
//!
//! The posterior is a cloud of weighted particles drawn from the prior
//! (uniform on the weight range), so its cost grows with the number of
//! particles and K, not exponentially in K: every update is
//! O(particles x (K + picks credited)). When the weights degenerate
//! (effective sample size below half), the cloud is resampled and each
//! copy moved by a small seeded jitter, so it keeps exploring near what the
//! evidence favours. With `forget` above 0 the person may change their
//! mind: before each signal every particle jumps, with that probability,
//! to a fresh draw from the prior, keeping its weight (a particle filter
//! of weights that may jump), so the posterior forgets old evidence at that
//! rate whatever its resampling did.
//!
//! One file a step down the signal's way: [`settings`] (what is assumed of
//! the person), [`evidence`] (what a signal may be about), [`likelihood`]
//! (how likely it is, for one particle's person), [`posterior`] (the cloud
//! of particles).

pub mod settings;
pub mod evidence;
pub mod likelihood;
pub mod posterior;

pub use evidence::{
    CreditedMove, CreditedPick, StepKind, credit_picks, credit_steps, toward_types,
};
pub use likelihood::approval_probability;
pub use posterior::Posterior;
pub use settings::{Exploration, InferConfig, MAX_BIAS, MAX_FLIP, Silence};

#[cfg(test)]
mod tests;
