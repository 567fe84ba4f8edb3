//! The person model's likelihood of a signal or a silence, for one
//! particle's person ([`Judge`]).

use super::evidence::{CreditedMove, CreditedPick};
use super::settings::Silence;

/// A signal that credits nothing its person model judges is a stray press:
/// approval and disapproval alike likely.
pub(super) const STRAY: f64 = 0.5;

/// How often a person who judges moves is assumed to speak about a move
/// they judge: a move no signal spoke of is then silence that halves the
/// odds that they judge moves, and one spoken of (explained at about
/// 0.95 against a stray press's 0.5) nearly doubles them. So a person who
/// judges picks only is known as such within a few silent moves.
pub(super) const MOVE_FEEDBACK: f64 = 0.5;

/// The probability that a person with weights `w` approves a pick of `kind`
/// (before slips): `max(w_k, 0) / max_j w_j`, 0 when nothing is liked.
pub fn approval_probability(w: &[f32], kind: usize) -> f64 {
    let best = w.iter().copied().fold(0.0f32, f32::max);
    if best <= 0.0 {
        return 0.0;
    }
    f64::from(w.get(kind).copied().unwrap_or(0.0).max(0.0) / best)
}

/// A particle's person: what they like, and how they judge.
#[derive(Debug, Clone, Copy)]
pub(super) struct Judge<'a> {
    pub(super) w: &'a [f32],
    pub(super) flip: f64,
    pub(super) bias: f64,
    pub(super) judges_moves: bool,
}

/// The likelihood of a signal (`approve` or not) about one of `picks` or
/// (for a person who judges moves) one of `moves`, by [`Judge`]: each
/// credited item by its credit; a move by whether it went toward the
/// nearest fruit of the type liked most (one that went neither way is not
/// judged). Nothing judged: a stray press ([`STRAY`]).
pub(super) fn judged_likelihood(
    judge: Judge<'_>,
    approve: bool,
    picks: &[CreditedPick],
    moves: &[CreditedMove],
) -> f64 {
    let Judge { w, flip, bias, judges_moves } = judge;
    let favourite = if judges_moves { favourite(w) } else { None };
    // (credit, approval probability before slips) of each item judged.
    let judged = || {
        let judged_moves = moves.iter().filter_map(move |m| {
            let toward = *m.toward.get(favourite?)?;
            (toward != 0).then_some((m.weight, if toward > 0 { 1.0 } else { 0.0 }))
        });
        picks.iter().map(|p| (p.weight, approval_probability(w, p.kind))).chain(judged_moves)
    };
    let total: f64 = judged().map(|(weight, _)| weight).sum();
    if total <= 0.0 {
        return STRAY;
    }
    let approve_p: f64 = judged()
        .map(|(weight, q)| {
            let q = q + bias * (1.0 - q);
            weight / total * ((1.0 - flip) * q + flip * (1.0 - q))
        })
        .sum();
    if approve { approve_p } else { 1.0 - approve_p }
}

/// The type a person with weights `w` likes most (the first on ties), whose
/// nearest fruit a person who judges moves wants the robot to go for; none
/// when nothing is liked.
pub(super) fn favourite(w: &[f32]) -> Option<usize> {
    if !w.iter().any(|&v| v > 0.0) {
        return None;
    }
    (0..w.len()).max_by(|&a, &b| w[a].total_cmp(&w[b]).then(b.cmp(&a)))
}

/// The likelihood that a person with weights `w` stayed silent about a pick of `kind`.
pub(super) fn silence_likelihood(w: &[f32], silence: Silence, kind: usize) -> f64 {
    let q = approval_probability(w, kind);
    q * silence.after_approval + (1.0 - q) * silence.after_disapproval
}
