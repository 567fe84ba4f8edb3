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

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, probability};
use mirl_env::WeightRange;

/// How the robot acts while it learns.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Exploration {
    /// Each episode, for a w drawn from the posterior.
    #[default]
    Thompson,
    /// Each episode, for the posterior mean.
    Exploit,
    /// Each episode, for each type the posterior's upper `1 - 1/(n + 2)`
    /// quantile of its weight after n signals (Bayes-UCB, Kaufmann, Cappé
    /// and Garivier 2012): a type not yet ruled out is tried until the
    /// evidence rules it out, so a type liked a little keeps being shown
    /// rather than dropped on a few disapprovals.
    Optimistic,
}

impl Exploration {
    /// Its name in configs and CSV files.
    pub fn name(self) -> &'static str {
        match self {
            Exploration::Thompson => "thompson",
            Exploration::Exploit => "exploit",
            Exploration::Optimistic => "optimistic",
        }
    }
}

/// The posterior's settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct InferConfig {
    /// Particles in the cloud.
    pub particles: usize,
    /// The prior: each weight uniform in this range.
    pub prior: WeightRange,
    /// The flip rate the person model assumes (1 - consistency). The
    /// `attentive` preset's is 0.05.
    pub flip: f64,
    /// Learn the person's flip rate instead of assuming `flip`: each
    /// particle also carries a flip rate, uniform in [0, 0.5) a priori, so a
    /// person who is often wrong is recognised as such (their signals then
    /// count for less) rather than read as changing what they like.
    pub learn_flip: bool,
    /// Learn the person's bias to approve: each particle also carries a
    /// bias b, uniform in [0, [`MAX_BIAS`]) a priori, and reads a pick it
    /// would approve with probability q as approved with `q + b (1 - q)`
    /// (a person who approves readily, whatever they think, as people do),
    /// so approvals of a type disliked may be read as the person's
    /// leniency rather than as a liking. Approvals alone cannot tell the
    /// two apart (a lenient person's dislike and a plain one's small like
    /// are approved as often), so which it reads is the prior's doing; in
    /// the people study it lifted the positive-bias person (67.5 % of runs
    /// at 90 % after 160 signals, from 25) and slowed the attentive one
    /// (65 %, from 87.5). Off by default.
    pub learn_bias: bool,
    /// Learn whether the person judges moves too: each particle also
    /// carries whether its person does (even odds a priori). One who does
    /// approves a step toward the nearest fruit of the type they like most
    /// and disapproves one away from it, so a signal is about one of the
    /// picks *or moves* it credits; one who does not judges picks only, and
    /// a signal that credits no pick is a stray press to them. Off, moves
    /// are never evidence (the paper's person judges picks).
    pub learn_moves: bool,
    /// The jitter of a resampled particle, as a share of the prior's width.
    pub jitter: f64,
    /// The chance, at each signal, that the person's preference has changed
    /// since the one before, to a fresh draw from the prior: before each
    /// signal every particle jumps to a prior draw with this probability,
    /// keeping its weight. So evidence older than about 1 / `forget`
    /// signals fades: 0 for a person whose mind is fixed; above 0 lets the
    /// posterior follow a person who changes it, at the price of never
    /// being quite sure.
    pub forget: f64,
    /// The chance that the person's preference changed, to a fresh draw
    /// from the prior, between two resamplings of the cloud. At each
    /// resampling the evidence since the last one weighs the two: as many
    /// of the particles as the posterior chance of such a change start
    /// afresh, drawn from the prior by how well they explain that
    /// evidence; the rest are resampled from the cloud. A person whose mind
    /// is fixed keeps the cloud (it explains their signals better than the
    /// prior does), one who changed it gets a new cloud within a few
    /// signals. 0: never.
    pub refresh: f64,
    /// What a pick that no signal credited says (SABL's reading of silence):
    /// none, nothing; else the probabilities that the person stays silent
    /// about a pick they would approve and one they would disapprove.
    /// Equal probabilities make silence no evidence at all.
    pub silence: Option<Silence>,
    /// A person judges each pick once: a pick an earlier signal was about
    /// counts for a later signal only by the share of it no signal has
    /// taken ([`credit_picks`]). Off, every pick in a window counts by its
    /// window credit alone, as feedback logs before version 4 were read.
    pub credit_once: bool,
}

/// How often a person stays silent, by what they think of a pick.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Silence {
    /// P(silent | they would approve).
    pub after_approval: f64,
    /// P(silent | they would disapprove).
    pub after_disapproval: f64,
}

impl Default for InferConfig {
    fn default() -> Self {
        Self {
            particles: 4096,
            prior: WeightRange::default(),
            flip: 0.05,
            learn_flip: false,
            learn_bias: false,
            learn_moves: false,
            jitter: 0.02,
            forget: 0.0,
            refresh: 0.05,
            silence: None,
            credit_once: true,
        }
    }
}

impl InferConfig {
    /// Checks every field; the error names it within the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_least_one("particles", self.particles as u64)?;
        if self.particles > 1_000_000 {
            return Err(FieldError::new("particles", "must be at most 1000000", self.particles));
        }
        if self.prior.check().is_err() {
            return Err(FieldError::new(
                "prior",
                "must have finite bounds, low <= high",
                self.prior,
            ));
        }
        probability("flip", self.flip)?;
        if self.flip >= 0.5 {
            return Err(FieldError::new(
                "flip",
                "must be below 0.5 (at 0.5 a signal says nothing)",
                self.flip,
            ));
        }
        probability("jitter", self.jitter)?;
        probability("forget", self.forget)?;
        probability("refresh", self.refresh)?;
        if let Some(silence) = self.silence {
            for (field, value) in [
                ("silence.after_approval", silence.after_approval),
                ("silence.after_disapproval", silence.after_disapproval),
            ] {
                probability(field, value)?;
                if value >= 1.0 || value <= 0.0 {
                    return Err(FieldError::new(
                        field,
                        "must be above 0 and below 1 (a person who is always or never silent)",
                        value,
                    ));
                }
            }
        }
        Ok(())
    }
}

/// The largest flip rate a learnt one may take: at 0.5 a signal says nothing.
pub const MAX_FLIP: f64 = 0.5;

/// The largest bias to approve a learnt one may take: at 1 every pick is
/// approved, and an approval says nothing.
pub const MAX_BIAS: f64 = 0.8;

/// A signal that credits nothing its person model judges is a stray press:
/// approval and disapproval alike likely.
const STRAY: f64 = 0.5;

/// How often a person who judges moves is assumed to speak about a move
/// they judge: a move no signal spoke of is then silence that halves the
/// odds that they judge moves, and one spoken of (explained at about
/// 0.95 against a stray press's 0.5) nearly doubles them. So a person who
/// judges picks only is known as such within a few silent moves.
const MOVE_FEEDBACK: f64 = 0.5;

/// One credited move a signal may have been about.
#[derive(Debug, Clone, PartialEq)]
pub struct CreditedMove {
    /// Per fruit type: +1 if the move brought the robot nearer the nearest
    /// fruit of that type (by rows and columns), -1 if further, 0 neither
    /// (or none left).
    pub toward: Vec<i8>,
    /// Its credit.
    pub weight: f64,
}

/// One credited pick a signal may have been about.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CreditedPick {
    /// The fruit type picked.
    pub kind: usize,
    /// Its credit (the share of the window its display covered).
    pub weight: f64,
}

/// One signal's credit over the picks in its window. Each item is a pick's
/// type, its window credit and the share of it no earlier signal has
/// taken (1 for a pick no signal has spoken about yet). With `once` (a
/// person judges each pick once) a pick counts by its window credit times
/// that share, else by its window credit alone. Either way this signal
/// then takes its part of each pick: the share left is multiplied by
/// 1 - (the pick's weight / all the picks' weights), so a pick that is the
/// only one in a window is spoken for, and later signals are read as about
/// the others.
pub fn credit_picks<'a>(
    once: bool,
    picks: impl IntoIterator<Item = (usize, f64, &'a mut f64)>,
) -> Vec<CreditedPick> {
    let steps = picks.into_iter().map(|(kind, c, left)| (StepKind::Pick(kind), c, left));
    credit_steps(once, steps).0
}

/// What a credited step was.
#[derive(Debug, Clone, Copy)]
pub enum StepKind<'a> {
    /// A pick of this fruit type.
    Pick(usize),
    /// A move, with what it went toward ([`CreditedMove::toward`]).
    Move(&'a [i8]),
}

/// [`credit_picks`] over picks and moves alike (a person who judges moves
/// judges each step once): the credited picks and the credited moves.
pub fn credit_steps<'a>(
    once: bool,
    steps: impl IntoIterator<Item = (StepKind<'a>, f64, &'a mut f64)>,
) -> (Vec<CreditedPick>, Vec<CreditedMove>) {
    let mut steps: Vec<(StepKind<'a>, f64, &mut f64)> = steps.into_iter().collect();
    let weight = |credit: f64, left: f64| if once { credit * left } else { credit };
    let total: f64 = steps.iter().map(|(_, c, left)| weight(*c, **left)).sum();
    let (mut picks, mut moves) = (Vec::new(), Vec::new());
    for (kind, c, left) in &steps {
        let weight = weight(*c, **left);
        // (A NaN credit is no credit.)
        if weight > 0.0 {
            match kind {
                StepKind::Pick(kind) => picks.push(CreditedPick { kind: *kind, weight }),
                StepKind::Move(toward) => {
                    moves.push(CreditedMove { toward: toward.to_vec(), weight })
                }
            }
        }
    }
    if total > 0.0 {
        for (_, c, left) in &mut steps {
            let share = weight(*c, **left) / total;
            **left *= 1.0 - share;
        }
    }
    (picks, moves)
}

/// Per fruit type, whether a robot that moved `from` to `to` went toward
/// the nearest fruit of that type among `fruits` (by rows and columns, the
/// first on ties): +1 nearer, -1 further, 0 neither or none of that type
/// ([`CreditedMove::toward`]).
pub fn toward_types(
    types: usize,
    fruits: impl IntoIterator<Item = (mirl_env::Cell, usize)>,
    from: mirl_env::Cell,
    to: mirl_env::Cell,
) -> Vec<i8> {
    let distance = |a: mirl_env::Cell, b: mirl_env::Cell| a.0.abs_diff(b.0) + a.1.abs_diff(b.1);
    let mut nearest: Vec<Option<(u32, mirl_env::Cell)>> = vec![None; types];
    for (cell, kind) in fruits {
        let d = distance(from, cell);
        if let Some(slot) = nearest.get_mut(kind)
            && slot.is_none_or(|(best, _)| d < best)
        {
            *slot = Some((d, cell));
        }
    }
    nearest
        .iter()
        .map(|n| match n {
            None => 0,
            Some((before, cell)) => match distance(to, *cell).cmp(before) {
                std::cmp::Ordering::Less => 1,
                std::cmp::Ordering::Greater => -1,
                std::cmp::Ordering::Equal => 0,
            },
        })
        .collect()
}

/// The probability that a person with weights `w` approves a pick of `kind`
/// (before slips): `max(w_k, 0) / max_j w_j`, 0 when nothing is liked.
pub fn approval_probability(w: &[f32], kind: usize) -> f64 {
    let best = w.iter().copied().fold(0.0f32, f32::max);
    if best <= 0.0 {
        return 0.0;
    }
    f64::from(w.get(kind).copied().unwrap_or(0.0).max(0.0) / best)
}

/// A weighted particle cloud over preference vectors.
#[derive(Debug, Clone)]
pub struct Posterior {
    config: InferConfig,
    types: usize,
    /// `particles x types` weights, row-major.
    points: Vec<f32>,
    /// Each particle's flip rate (all `config.flip` unless it is learnt).
    flips: Vec<f64>,
    /// Each particle's bias to approve (all 0 unless it is learnt).
    biases: Vec<f64>,
    /// Whether each particle's person judges moves (all false unless it is
    /// learnt).
    judges_moves: Vec<bool>,
    /// Log-weights, one per particle.
    log_weights: Vec<f64>,
    rng: Pcg64Mcg,
    signals: u64,
    silences: u64,
    resamples: u64,
    /// The evidence since the last resampling (kept when `refresh` > 0).
    recent: Vec<Evidence>,
    /// Particles started afresh at resamplings, so far.
    refreshed: u64,
}

/// One piece of evidence, as the posterior read it.
#[derive(Debug, Clone, PartialEq)]
enum Evidence {
    Signal { approve: bool, picks: Vec<CreditedPick>, moves: Vec<CreditedMove> },
    Silence { kind: usize },
}

/// A particle's person: what they like, and how they judge.
#[derive(Debug, Clone, Copy)]
struct Judge<'a> {
    w: &'a [f32],
    flip: f64,
    bias: f64,
    judges_moves: bool,
}

/// The likelihood of a signal (`approve` or not) about one of `picks` or
/// (for a person who judges moves) one of `moves`, by [`Judge`]: each
/// credited item by its credit; a move by whether it went toward the
/// nearest fruit of the type liked most (one that went neither way is not
/// judged). Nothing judged: a stray press ([`STRAY`]).
fn judged_likelihood(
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
fn favourite(w: &[f32]) -> Option<usize> {
    if !w.iter().any(|&v| v > 0.0) {
        return None;
    }
    (0..w.len()).max_by(|&a, &b| w[a].total_cmp(&w[b]).then(b.cmp(&a)))
}

/// The likelihood that a person with weights `w` stayed silent about a pick of `kind`.
fn silence_likelihood(w: &[f32], silence: Silence, kind: usize) -> f64 {
    let q = approval_probability(w, kind);
    q * silence.after_approval + (1.0 - q) * silence.after_disapproval
}

/// `n` persons drawn from the prior over how a person judges: their flip
/// rates, biases to approve and whether they judge moves, each drawn only
/// where `config` learns it (else the assumed value), all the flip rates
/// first, so each draw is what it was before the next trait was added.
fn prior_traits(
    config: &InferConfig,
    n: usize,
    rng: &mut Pcg64Mcg,
) -> (Vec<f64>, Vec<f64>, Vec<bool>) {
    let flips = if config.learn_flip {
        (0..n).map(|_| MAX_FLIP * rng.random::<f64>()).collect()
    } else {
        vec![config.flip; n]
    };
    let biases = if config.learn_bias {
        (0..n).map(|_| MAX_BIAS * rng.random::<f64>()).collect()
    } else {
        vec![0.0; n]
    };
    let judges_moves = if config.learn_moves {
        (0..n).map(|_| rng.random_bool(0.5)).collect()
    } else {
        vec![false; n]
    };
    (flips, biases, judges_moves)
}

/// The `chosen` particles' values of a trait in [0, `max`), each moved by a
/// seeded jitter of `jitter` x `max` either way and kept in range.
fn jittered(
    values: &[f64],
    chosen: &[usize],
    max: f64,
    jitter: f64,
    rng: &mut Pcg64Mcg,
) -> Vec<f64> {
    let scale = max * jitter;
    chosen
        .iter()
        .map(|&j| {
            let noise = (rng.random::<f64>() - 0.5) * 2.0 * scale;
            (values[j] + noise).clamp(0.0, max - 1e-9)
        })
        .collect()
}

/// ln of the mean of `exp(values)`.
fn log_mean_exp(values: &[f64]) -> f64 {
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return max;
    }
    let sum: f64 = values.iter().map(|v| (v - max).exp()).sum();
    max + (sum / values.len() as f64).ln()
}

/// `n` indices drawn by systematic resampling from `weights` (normalised),
/// from the offset `start` in [0, 1).
fn systematic(weights: &[f64], n: usize, start: f64) -> Vec<usize> {
    let mut chosen = Vec::with_capacity(n);
    if weights.is_empty() {
        return chosen;
    }
    let (mut acc, mut j) = (weights[0], 0);
    for i in 0..n {
        let u = (start + i as f64) / n as f64;
        while u > acc && j + 1 < weights.len() {
            j += 1;
            acc += weights[j];
        }
        chosen.push(j);
    }
    chosen
}

impl Posterior {
    /// The prior over `types` weights, its particles drawn from `seed`.
    pub fn new(config: InferConfig, types: usize, seed: u64) -> Result<Self, FieldError> {
        config.validate()?;
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let range = config.prior;
        let points = (0..config.particles * types).map(|_| range.draw(&mut rng)).collect();
        // Drawn after the weights, so the weights are those of an assumed flip.
        let (flips, biases, judges_moves) = prior_traits(&config, config.particles, &mut rng);
        Ok(Self {
            log_weights: vec![0.0; config.particles],
            config,
            types,
            points,
            flips,
            biases,
            judges_moves,
            rng,
            signals: 0,
            silences: 0,
            resamples: 0,
            recent: Vec::new(),
            refreshed: 0,
        })
    }

    /// Particle `i`'s weights.
    fn point(&self, i: usize) -> &[f32] {
        &self.points[i * self.types..(i + 1) * self.types]
    }

    /// Particle `i`'s person.
    fn judge(&self, i: usize) -> Judge<'_> {
        Judge {
            w: self.point(i),
            flip: self.flips[i],
            bias: self.biases[i],
            judges_moves: self.judges_moves[i],
        }
    }

    /// One signal (`approve` or not) about one of `picks` (credited
    /// picks in its window). Returns whether it was evidence (a pick was
    /// credited).
    pub fn observe(&mut self, approve: bool, picks: &[CreditedPick]) -> bool {
        self.observe_steps(approve, picks, &[])
    }

    /// One signal about one of `picks` or `moves` (the credited steps in
    /// its window). Without `learn_moves` the moves are not read; with it a
    /// signal that credits a move is evidence, a pick or not. Returns
    /// whether it was evidence.
    pub fn observe_steps(
        &mut self,
        approve: bool,
        picks: &[CreditedPick],
        moves: &[CreditedMove],
    ) -> bool {
        let moves = if self.config.learn_moves { moves } else { &[] };
        let total: f64 = picks.iter().map(|p| p.weight).sum::<f64>()
            + moves.iter().map(|m| m.weight).sum::<f64>();
        if total.is_nan() || total <= 0.0 {
            return false;
        }
        self.jump();
        for i in 0..self.config.particles {
            let likelihood = judged_likelihood(self.judge(i), approve, picks, moves);
            self.log_weights[i] += likelihood.max(1e-300).ln();
        }
        if self.config.refresh > 0.0 {
            let (picks, moves) = (picks.to_vec(), moves.to_vec());
            self.recent.push(Evidence::Signal { approve, picks, moves });
        }
        self.signals += 1;
        if self.effective_size() < self.config.particles as f64 / 2.0 {
            self.resample();
        }
        true
    }

    /// A pick of `kind` that no signal credited, once no signal can: with a
    /// `silence` model, evidence by how often the person is silent about
    /// what they would approve and what they would not. Returns whether it
    /// was evidence.
    pub fn observe_silence(&mut self, kind: usize) -> bool {
        let Some(silence) = self.config.silence else {
            return false;
        };
        for i in 0..self.config.particles {
            let likelihood = silence_likelihood(self.point(i), silence, kind);
            self.log_weights[i] += likelihood.max(1e-300).ln();
        }
        if self.config.refresh > 0.0 {
            self.recent.push(Evidence::Silence { kind });
        }
        self.silences += 1;
        if self.effective_size() < self.config.particles as f64 / 2.0 {
            self.resample();
        }
        true
    }

    /// A move that no signal credited, once no signal can: with
    /// `learn_moves`, silence a person who judges moves (and would judge
    /// this one: it went toward or away from their favourite's nearest
    /// fruit) keeps with probability 1 - [`MOVE_FEEDBACK`]; to one who
    /// judges picks only it is no news. Returns whether it was evidence.
    pub fn observe_silent_move(&mut self, toward: &[i8]) -> bool {
        if !self.config.learn_moves || toward.iter().all(|&t| t == 0) {
            return false;
        }
        let silent = (1.0 - MOVE_FEEDBACK).ln();
        for i in 0..self.config.particles {
            let judged = self.judges_moves[i]
                && favourite(self.point(i)).is_some_and(|f| toward.get(f).is_some_and(|&t| t != 0));
            if judged {
                self.log_weights[i] += silent;
            }
        }
        if self.effective_size() < self.config.particles as f64 / 2.0 {
            self.resample();
        }
        true
    }

    /// A change of mind before a signal: every particle, with probability
    /// `forget`, jumps to a fresh draw from the prior (and, with
    /// `learn_flip`, a fresh flip rate), keeping its weight.
    fn jump(&mut self) {
        let forget = self.config.forget;
        if forget <= 0.0 {
            return;
        }
        let range = self.config.prior;
        for i in 0..self.config.particles {
            if self.rng.random::<f64>() >= forget {
                continue;
            }
            for k in 0..self.types {
                self.points[i * self.types + k] = range.draw(&mut self.rng);
            }
            if self.config.learn_flip {
                self.flips[i] = MAX_FLIP * self.rng.random::<f64>();
            }
            if self.config.learn_bias {
                self.biases[i] = MAX_BIAS * self.rng.random::<f64>();
            }
            if self.config.learn_moves {
                self.judges_moves[i] = self.rng.random_bool(0.5);
            }
        }
    }

    /// Silent picks that were evidence so far.
    pub fn silences(&self) -> u64 {
        self.silences
    }

    /// Normalised weights of the particles.
    fn weights(&self) -> Vec<f64> {
        let max = self.log_weights.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let raw: Vec<f64> = self.log_weights.iter().map(|l| (l - max).exp()).collect();
        let sum: f64 = raw.iter().sum();
        raw.into_iter().map(|r| r / sum).collect()
    }

    /// The effective sample size, 1 / sum of squared normalised weights.
    pub fn effective_size(&self) -> f64 {
        1.0 / self.weights().iter().map(|w| w * w).sum::<f64>()
    }

    /// Systematic resampling, then a seeded jitter of every copy (kept in
    /// the prior's range); with `refresh`, some particles start afresh
    /// instead ([`Posterior::fresh_start`]).
    fn resample(&mut self) {
        let n = self.config.particles;
        let (fresh_points, fresh_flips, fresh_biases, fresh_moves) = self.fresh_start();
        let fresh = fresh_flips.len();
        let start = self.rng.random::<f64>();
        let chosen = systematic(&self.weights(), n - fresh, start);
        let range = self.config.prior;
        let scale = (range.high - range.low) as f64 * self.config.jitter;
        let mut points = Vec::with_capacity(self.points.len());
        for &j in &chosen {
            for k in 0..self.types {
                let noise = (self.rng.random::<f64>() - 0.5) * 2.0 * scale;
                let v = f64::from(self.points[j * self.types + k]) + noise;
                points.push(v.clamp(f64::from(range.low), f64::from(range.high)) as f32);
            }
        }
        points.extend(fresh_points);
        self.points = points;
        let jitter = self.config.jitter;
        if self.config.learn_flip {
            self.flips = jittered(&self.flips, &chosen, MAX_FLIP, jitter, &mut self.rng);
            self.flips.extend(fresh_flips);
        }
        if self.config.learn_bias {
            self.biases = jittered(&self.biases, &chosen, MAX_BIAS, jitter, &mut self.rng);
            self.biases.extend(fresh_biases);
        }
        if self.config.learn_moves {
            let mut judges: Vec<bool> = chosen.iter().map(|&j| self.judges_moves[j]).collect();
            judges.extend(fresh_moves);
            self.judges_moves = judges;
        }
        self.log_weights.fill(0.0);
        self.recent.clear();
        self.resamples += 1;
        self.refreshed += fresh as u64;
    }

    /// With `refresh` = h > 0: whether the person changed their mind since
    /// the last resampling, weighed by the evidence E since then. Z_cloud,
    /// the mean likelihood of E over the cloud, says how well "no change"
    /// explains it; Z_prior, its mean over fresh draws from the prior, how
    /// well "changed to a fresh draw" does. Of the n particles, round(n x
    /// h Z_prior / (h Z_prior + (1 - h) Z_cloud)) start afresh, drawn from
    /// the prior draws by their likelihood of E. Returns their weights
    /// (row-major), flip rates and biases.
    fn fresh_start(&mut self) -> (Vec<f32>, Vec<f64>, Vec<f64>, Vec<bool>) {
        let h = self.config.refresh;
        let n = self.config.particles;
        if h <= 0.0 || self.recent.is_empty() {
            return Default::default();
        }
        let range = self.config.prior;
        let candidates: Vec<f32> = (0..n * self.types).map(|_| range.draw(&mut self.rng)).collect();
        let (flips, biases, judges) = prior_traits(&self.config, n, &mut self.rng);
        let log_likelihood: Vec<f64> = (0..n)
            .map(|i| {
                let w = &candidates[i * self.types..(i + 1) * self.types];
                self.recent
                    .iter()
                    .map(|e| match e {
                        Evidence::Signal { approve, picks, moves } => {
                            let judge = Judge {
                                w,
                                flip: flips[i],
                                bias: biases[i],
                                judges_moves: judges[i],
                            };
                            judged_likelihood(judge, *approve, picks, moves)
                        }
                        Evidence::Silence { kind } => match self.config.silence {
                            Some(silence) => silence_likelihood(w, silence, *kind),
                            None => 1.0,
                        },
                    })
                    .map(|l| l.max(1e-300).ln())
                    .sum()
            })
            .collect();
        let z_prior = log_mean_exp(&log_likelihood);
        let z_cloud = log_mean_exp(&self.log_weights);
        // P(change | E) = h Zp / (h Zp + (1 - h) Zc) = 1 / (1 + exp(-x)).
        let x = (h.ln() + z_prior) - ((1.0 - h).ln() + z_cloud);
        let changed = 1.0 / (1.0 + (-x).exp());
        let fresh = if changed.is_finite() { (changed * n as f64).round() as usize } else { 0 };
        if fresh == 0 {
            return Default::default();
        }
        let max = log_likelihood.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let raw: Vec<f64> = log_likelihood.iter().map(|l| (l - max).exp()).collect();
        let sum: f64 = raw.iter().sum();
        let weights: Vec<f64> = raw.iter().map(|r| r / sum).collect();
        let chosen = systematic(&weights, fresh, self.rng.random::<f64>());
        let points =
            chosen.iter().flat_map(|&j| candidates[j * self.types..(j + 1) * self.types].to_vec());
        (
            points.collect(),
            chosen.iter().map(|&j| flips[j]).collect(),
            chosen.iter().map(|&j| biases[j]).collect(),
            chosen.iter().map(|&j| judges[j]).collect(),
        )
    }

    /// Particles started afresh at resamplings so far (a changed mind, as
    /// `refresh` reads the evidence).
    pub fn refreshed(&self) -> u64 {
        self.refreshed
    }

    /// The posterior expectation of `f(w, k)` for each type k.
    fn expect(&self, f: impl Fn(&[f32], usize) -> f64) -> Vec<f64> {
        let weights = self.weights();
        (0..self.types)
            .map(|k| weights.iter().enumerate().map(|(i, w)| w * f(self.point(i), k)).sum())
            .collect()
    }

    /// The posterior mean of the person's flip rate (the assumed one
    /// unless it is learnt).
    pub fn flip(&self) -> f64 {
        self.weights().iter().zip(&self.flips).map(|(w, f)| w * f).sum()
    }

    /// The posterior mean of the person's bias to approve (0 unless it is
    /// learnt).
    pub fn bias(&self) -> f64 {
        self.weights().iter().zip(&self.biases).map(|(w, b)| w * b).sum()
    }

    /// The posterior probability that the person judges moves (0 unless
    /// it is learnt).
    pub fn judges_moves(&self) -> f64 {
        self.weights().iter().zip(&self.judges_moves).map(|(w, &m)| if m { *w } else { 0.0 }).sum()
    }

    /// The posterior mean of w.
    pub fn mean(&self) -> Vec<f64> {
        self.expect(|w, k| f64::from(w[k]))
    }

    /// The posterior probability that type k is liked (w_k > 0), per type.
    pub fn liked(&self) -> Vec<f64> {
        self.expect(|w, k| if w[k] > 0.0 { 1.0 } else { 0.0 })
    }

    /// The posterior mean of each type's approval probability `p_k(w)`:
    /// what the signals identify (they cannot tell w from 2w, nor one
    /// dislike from a stronger one).
    pub fn approval(&self) -> Vec<f64> {
        self.expect(approval_probability)
    }

    /// A w drawn from the posterior (Thompson sampling): one particle, by
    /// weight, drawn from the posterior's own stream.
    pub fn sample(&mut self) -> Vec<f32> {
        let u = self.rng.random::<f64>();
        self.particle_at(u)
    }

    /// A w drawn from the posterior by the caller's `rng` (a live session
    /// draws from a copy of the posterior with a stream of its own, so the
    /// learner's posterior is a function of the signals alone).
    pub fn sample_with(&self, rng: &mut impl rand::Rng) -> Vec<f32> {
        self.particle_at(rng.random::<f64>())
    }

    /// `m` w drawn from the posterior by `rng`, systematically: one
    /// uniform offset, then evenly spaced points of the cumulative weight
    /// (less variance than `m` independent draws, the same expectation).
    pub fn draws(&self, m: usize, rng: &mut impl rand::Rng) -> Vec<Vec<f32>> {
        let weights = self.weights();
        let offset = rng.random::<f64>();
        let mut out = Vec::with_capacity(m);
        let (mut i, mut acc) = (0, weights.first().copied().unwrap_or(0.0));
        for j in 0..m {
            let u = (j as f64 + offset) / m as f64;
            while u >= acc && i + 1 < weights.len() {
                i += 1;
                acc += weights[i];
            }
            out.push(self.point(i).to_vec());
        }
        out
    }

    /// What the robot is told to want this episode: a draw by `rng`
    /// (Thompson) or the posterior mean (exploit).
    pub fn told(&self, exploration: Exploration, rng: &mut impl rand::Rng) -> Vec<f32> {
        match exploration {
            Exploration::Thompson => self.sample_with(rng),
            Exploration::Exploit => self.mean().iter().map(|&w| w as f32).collect(),
            Exploration::Optimistic => {
                let level = 1.0 - 1.0 / (self.signals as f64 + 2.0);
                self.upper_quantiles(level)
            }
        }
    }

    /// Per type, the posterior's `level` quantile of its weight: the least
    /// particle value whose cumulative weight reaches `level`.
    pub fn upper_quantiles(&self, level: f64) -> Vec<f32> {
        let weights = self.weights();
        (0..self.types)
            .map(|k| {
                let mut values: Vec<(f32, f64)> =
                    weights.iter().enumerate().map(|(i, &w)| (self.point(i)[k], w)).collect();
                values.sort_by(|a, b| a.0.total_cmp(&b.0));
                let mut acc = 0.0;
                values
                    .iter()
                    .find(|(_, w)| {
                        acc += w;
                        acc >= level
                    })
                    .or(values.last())
                    .map_or(0.0, |v| v.0)
            })
            .collect()
    }

    /// The particle at cumulative weight `u` in [0, 1).
    fn particle_at(&self, u: f64) -> Vec<f32> {
        let weights = self.weights();
        let mut acc = 0.0;
        let i = weights
            .iter()
            .position(|w| {
                acc += w;
                u < acc
            })
            .unwrap_or(weights.len() - 1);
        self.point(i).to_vec()
    }

    /// The number of fruit types.
    pub fn types(&self) -> usize {
        self.types
    }

    /// The settings.
    pub fn config(&self) -> &InferConfig {
        &self.config
    }

    /// Signals that were evidence so far.
    pub fn signals(&self) -> u64 {
        self.signals
    }

    /// Times the cloud was resampled.
    pub fn resamples(&self) -> u64 {
        self.resamples
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::people::credit::CreditWindow;

    /// An ideal person with weights `w` signals about `n` picks of random
    /// types (the binary teacher: approve with probability p_k(w)).
    fn teach(w: &[f32], n: usize, seed: u64) -> Posterior {
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let config = InferConfig { flip: 0.01, ..InferConfig::default() };
        let mut posterior = Posterior::new(config, w.len(), seed + 1).unwrap();
        for _ in 0..n {
            let kind = rng.random_range(0..w.len());
            let approve = rng.random_bool(approval_probability(w, kind));
            posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
        }
        posterior
    }

    #[test]
    fn optimism_tells_each_type_its_upper_quantile() {
        let config = InferConfig { particles: 4096, ..InferConfig::default() };
        let belief = Posterior::new(config, 3, 4).unwrap();
        // The prior is uniform on [-1, 1]: its 0.95 quantile is 0.9, its median 0.
        let high = belief.upper_quantiles(0.95);
        assert!(high.iter().all(|&q| (q - 0.9).abs() < 0.03), "{high:?}");
        let mut rng = Pcg64Mcg::seed_from_u64(0);
        // No signal yet: the level is 1 - 1/2, the median.
        let told = belief.told(Exploration::Optimistic, &mut rng);
        assert!(told.iter().all(|&q| q.abs() < 0.05), "{told:?}");
        assert_eq!(Exploration::Optimistic.name(), "optimistic");
    }

    #[test]
    fn a_learnt_bias_reads_a_lenient_persons_approvals_of_a_dislike_as_leniency() {
        // The positive-bias person (bias 0.5): a pick of a type whose
        // approval probability is p is approved with p + 0.5 (1 - p), and
        // a disapproval voiced half the time; so of the signals, a disliked
        // type (p = 0) draws 2/3 approvals, the favourite all.
        let w = [1.0f32, 0.4, -0.8];
        let signal_about = |kind: usize, rng: &mut Pcg64Mcg| -> Option<bool> {
            let p = approval_probability(&w, kind);
            if rng.random_bool(p + 0.5 * (1.0 - p)) {
                Some(true)
            } else {
                rng.random_bool(0.5).then_some(false)
            }
        };
        let read = |learn_bias: bool, seed: u64| {
            let config = InferConfig { learn_bias, ..InferConfig::default() };
            let mut posterior = Posterior::new(config, 3, seed).unwrap();
            let mut rng = Pcg64Mcg::seed_from_u64(seed + 100);
            while posterior.signals() < 200 {
                let kind = rng.random_range(0..3);
                if let Some(approve) = signal_about(kind, &mut rng) {
                    posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
                }
            }
            posterior
        };
        for seed in 0..3 {
            let lenient = read(true, seed);
            let strict = read(false, seed);
            // Without a bias the dislike is read as liked (about 2/3 of the
            // favourite); with one it is read as disliked, and the bias is
            // learnt near what the signals show (approval floor 2/3).
            assert!(strict.liked()[2] > 0.8, "seed {seed}: {:?}", strict.liked());
            assert!(lenient.liked()[2] < 0.5, "seed {seed}: {:?}", lenient.liked());
            assert!((lenient.bias() - 2.0 / 3.0).abs() < 0.15, "seed {seed}: {}", lenient.bias());
            assert!(lenient.mean()[0] > lenient.mean()[2] + 0.5, "{:?}", lenient.mean());
            assert_eq!(strict.bias(), 0.0);
        }
        // An unbiased person is read as one: the bias stays small.
        let mut posterior =
            Posterior::new(InferConfig { learn_bias: true, ..InferConfig::default() }, 3, 9)
                .unwrap();
        let mut rng = Pcg64Mcg::seed_from_u64(7);
        for _ in 0..200 {
            let kind = rng.random_range(0..3);
            let approve = rng.random_bool(approval_probability(&w, kind));
            posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
        }
        assert!(posterior.bias() < 0.1, "{}", posterior.bias());
        assert!(posterior.liked()[2] < 0.2, "{:?}", posterior.liked());
    }

    #[test]
    fn a_move_goes_toward_a_type_by_its_nearest_fruit() {
        use mirl_env::Cell;
        // Robot (2, 2) -> (3, 2). Type 0: nearest (4, 2) (2 away; (0, 0)
        // is 4), now 1 away: +1. Type 1: only (0, 2), 2 away, now 3: -1.
        // Type 2: (3, 0) and (3, 4) tie at 3 (the first is nearest), both
        // now 2: +1. Type 3: none left: 0. Type 4: (2, 4), 2 away, now 3: -1.
        let fruits = [
            (Cell(0, 0), 0),
            (Cell(4, 2), 0),
            (Cell(0, 2), 1),
            (Cell(3, 0), 2),
            (Cell(3, 4), 2),
            (Cell(2, 4), 4),
        ];
        assert_eq!(toward_types(5, fruits, Cell(2, 2), Cell(3, 2)), vec![1, -1, 1, 0, -1]);
        // Sideways of a fruit straight ahead is further: (2, 2) -> (2, 1)
        // from (4, 2) is 3 against 2.
        assert_eq!(toward_types(1, [(Cell(4, 2), 0)], Cell(2, 2), Cell(2, 1)), vec![-1]);
    }

    #[test]
    fn each_step_is_judged_once_moves_and_picks_alike() {
        // Two steps, a move and a pick, credited 0.25 and 0.75. The first
        // signal takes its shares; a second one is read as about what is
        // left: 0.25 x 0.75 of the move and 0.75 x 0.25 of the pick.
        let toward = [1i8, -1];
        let (mut move_left, mut pick_left) = (1.0, 1.0);
        let (picks, moves) = credit_steps(
            true,
            [
                (StepKind::Move(&toward), 0.25, &mut move_left),
                (StepKind::Pick(1), 0.75, &mut pick_left),
            ],
        );
        assert_eq!(picks, vec![CreditedPick { kind: 1, weight: 0.75 }]);
        assert_eq!(moves, vec![CreditedMove { toward: vec![1, -1], weight: 0.25 }]);
        assert!((move_left - 0.75).abs() < 1e-12 && (pick_left - 0.25).abs() < 1e-12);
        let (picks, moves) = credit_steps(
            true,
            [
                (StepKind::Move(&toward), 0.25, &mut move_left),
                (StepKind::Pick(1), 0.75, &mut pick_left),
            ],
        );
        assert!(
            (picks[0].weight - 0.1875).abs() < 1e-12 && (moves[0].weight - 0.1875).abs() < 1e-12
        );
    }

    #[test]
    fn a_person_who_judges_moves_is_learnt_from_their_moves() {
        // The person likes type 1 most and judges moves: toward the
        // nearest type-1 fruit approved, away disapproved. Only moves are
        // credited, each toward some types and away from others at random.
        let read = |learn_moves: bool| {
            let config = InferConfig { learn_moves, ..InferConfig::default() };
            let mut posterior = Posterior::new(config, 3, 4).unwrap();
            let mut rng = Pcg64Mcg::seed_from_u64(5);
            let mut evidence = 0;
            for _ in 0..60 {
                let toward: Vec<i8> =
                    (0..3).map(|_| if rng.random_bool(0.5) { 1 } else { -1 }).collect();
                let approve = toward[1] > 0;
                let moves = [CreditedMove { toward, weight: 1.0 }];
                evidence += usize::from(posterior.observe_steps(approve, &[], &moves));
            }
            (posterior, evidence)
        };
        let (learnt, evidence) = read(true);
        assert_eq!(evidence, 60);
        assert!(learnt.judges_moves() > 0.95, "{}", learnt.judges_moves());
        let mean = learnt.mean();
        assert!(mean[1] > mean[0] && mean[1] > mean[2], "type 1 is the favourite: {mean:?}");
        // Moves no signal spoke of say the person judges picks only: ten
        // of them take the odds of every move-judging particle that likes
        // something down 2^10; those that like nothing (1 in 8 of the
        // prior) judge no move, so about 0.5/8 / (0.5/8 + 0.5) = 0.11 is
        // left.
        let config = InferConfig { learn_moves: true, ..InferConfig::default() };
        let mut quiet = Posterior::new(config, 3, 4).unwrap();
        assert!((quiet.judges_moves() - 0.5).abs() < 0.05);
        for _ in 0..10 {
            assert!(quiet.observe_silent_move(&[1, -1, 1]));
        }
        assert!((quiet.judges_moves() - 0.11).abs() < 0.02, "{}", quiet.judges_moves());
        assert!(!quiet.observe_silent_move(&[0, 0, 0]), "a move toward nothing says nothing");
        // Without learn_moves, moves are no evidence at all.
        let (blind, evidence) = read(false);
        assert_eq!((evidence, blind.signals()), (0, 0));
        let mut blind = blind;
        assert!(!blind.observe_silent_move(&[1, -1, 1]));
        assert_eq!(blind.judges_moves(), 0.0);
    }

    #[test]
    fn approval_follows_the_binary_teacher() {
        assert_eq!(approval_probability(&[0.6, 0.3, 0.1], 0), 1.0);
        assert!((approval_probability(&[0.6, 0.3, 0.1], 1) - 0.5).abs() < 1e-6);
        assert_eq!(approval_probability(&[0.6, 0.3, -0.5], 2), 0.0);
        assert_eq!(approval_probability(&[-0.6, -0.3], 0), 0.0);
    }

    #[test]
    fn the_posterior_concentrates_on_what_an_ideal_person_likes() {
        // A seeded property test over random w: after 300 signals the
        // posterior knows which types are liked and how much, relative to
        // the best (what binary approvals identify).
        let mut rng = Pcg64Mcg::seed_from_u64(42);
        for case in 0..20u64 {
            let w: Vec<f32> = (0..3).map(|_| rng.random_range(-1.0..1.0)).collect();
            let truth: Vec<f64> = (0..3).map(|k| approval_probability(&w, k)).collect();
            let posterior = teach(&w, 300, case);
            let approval = posterior.approval();
            let liked = posterior.liked();
            for k in 0..3 {
                assert!(
                    (approval[k] - truth[k]).abs() < 0.12,
                    "w {w:?}: p_{k} {} against {}",
                    approval[k],
                    truth[k]
                );
                // A clear like or dislike is known as such.
                if truth[k] > 0.25 {
                    assert!(liked[k] > 0.9, "w {w:?}: type {k} liked with {}", liked[k]);
                }
                if w[k] < 0.0 && truth.iter().any(|&t| t > 0.0) {
                    assert!(liked[k] < 0.2, "w {w:?}: type {k} liked with {}", liked[k]);
                }
            }
        }
    }

    #[test]
    fn inference_holds_when_the_delay_is_the_credit_window_s() {
        // Steps shown every 0.25 s, a pick every 4 to 12 steps; the person
        // answers each pick 0.2-4 s later (the whole window), so a signal's
        // window often holds two or three picks. Credited through the
        // window, the posterior still finds the ordering of the likes.
        let w = [0.9f32, 0.2, -0.6];
        let window = CreditWindow::default();
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let mut posterior = Posterior::new(InferConfig::default(), 3, 4).unwrap();
        let mut picks: Vec<(u64, usize)> = Vec::new();
        let mut pending: Vec<(f64, bool)> = Vec::new();
        let mut step = 0u64;
        for _ in 0..600 {
            step += rng.random_range(4..13);
            let kind = rng.random_range(0..3);
            picks.push((step, kind));
            let approve = rng.random_bool(approval_probability(&w, kind) * 0.95 + 0.025);
            pending.push((step as f64 * 0.25 + rng.random_range(0.2..4.0), approve));
        }
        pending.sort_by(|a, b| a.0.total_cmp(&b.0));
        for (time, approve) in pending {
            let credited: Vec<CreditedPick> = window
                .credit_uniform(time, 0.25, step + 1)
                .into_iter()
                .filter_map(|c| {
                    picks
                        .iter()
                        .find(|(s, _)| *s == c.step)
                        .map(|&(_, kind)| CreditedPick { kind, weight: c.weight })
                })
                .collect();
            posterior.observe(approve, &credited);
        }
        let approval = posterior.approval();
        let liked = posterior.liked();
        assert!(approval[0] > approval[1] && approval[1] > approval[2], "{approval:?}");
        assert!(liked[0] > 0.9 && liked[2] < 0.3, "{liked:?}");
        assert!(posterior.signals() > 500);
    }

    /// An ideal person who likes `before` for `n` signals, then `after`;
    /// returns the signals after the change until the posterior knows the
    /// new likes (blueberry liked, strawberry not, both at 0.9), if it does
    /// within `n`.
    fn teach_a_change(config: InferConfig, n: usize, seed: u64) -> Option<usize> {
        let (before, after) = ([0.9f32, 0.2, -0.6], [-0.6f32, 0.2, 0.9]);
        let mut rng = Pcg64Mcg::seed_from_u64(seed);
        let mut posterior = Posterior::new(config, 3, seed + 1).unwrap();
        for i in 0..2 * n {
            let w = if i < n { &before } else { &after };
            let kind = rng.random_range(0..3);
            let approve = rng.random_bool(approval_probability(w, kind));
            posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
            let liked = posterior.liked();
            if i >= n && liked[2] > 0.9 && liked[0] < 0.1 {
                return Some(i + 1 - n);
            }
        }
        None
    }

    #[test]
    fn forgetting_follows_a_person_who_changes_their_mind() {
        // 200 signals liking strawberries and disliking blueberries, then
        // up to 200 the other way round: how many until it knows? `forget`
        // alone, without `refresh` (issue 23: it used to touch only the
        // evidence since the last resampling, and recovered 3 of 8).
        let tracking =
            InferConfig { forget: 0.05, refresh: 0.0, flip: 0.01, ..InferConfig::default() };
        let fixed = InferConfig { forget: 0.0, refresh: 0.0, flip: 0.01, ..InferConfig::default() };
        for seed in 0..8 {
            let quick = teach_a_change(tracking, 200, seed);
            assert!(quick.is_some_and(|n| n <= 40), "seed {seed}, forgetting: {quick:?}");
            let slow = teach_a_change(fixed, 200, seed);
            assert!(slow.is_none_or(|n| n > 100), "seed {seed}, fixed: {slow:?}");
        }
        // The defaults (`refresh`: a change weighed at each resampling)
        // recover too.
        for seed in 0..8 {
            let default = InferConfig { flip: 0.01, ..InferConfig::default() };
            let n = teach_a_change(default, 200, seed);
            assert!(n.is_some_and(|n| n <= 60), "seed {seed}, defaults: {n:?}");
        }
        let bad = InferConfig { forget: 1.5, ..InferConfig::default() };
        assert_eq!(Posterior::new(bad, 3, 0).unwrap_err().field, "forget");
    }

    #[test]
    fn refresh_starts_particles_afresh_for_a_changed_mind_not_a_fixed_one() {
        // 200 signals of one person, then 200 more of the same person, or
        // of one who changed their mind. Over the last 200 the fixed mind's
        // evidence is explained by the cloud: its beliefs hold at every
        // signal, and few particles start afresh; the changed one's cloud
        // is replaced many times over.
        let config = InferConfig { flip: 0.01, ..InferConfig::default() };
        assert_eq!(config.refresh, 0.05);
        let (w, other) = ([0.9f32, 0.2, -0.6], [-0.6f32, 0.2, 0.9]);
        for seed in 0..6 {
            let mut rng = Pcg64Mcg::seed_from_u64(seed);
            let mut fixed = Posterior::new(config, 3, seed + 1).unwrap();
            let mut changed = Posterior::new(config, 3, seed + 2).unwrap();
            let mut before = (0, 0);
            for i in 0..400 {
                let kind = rng.random_range(0..3);
                let picks = [CreditedPick { kind, weight: 1.0 }];
                if i == 200 {
                    before = (fixed.refreshed(), changed.refreshed());
                }
                fixed.observe(rng.random_bool(approval_probability(&w, kind)), &picks);
                let wants = if i < 200 { &w } else { &other };
                changed.observe(rng.random_bool(approval_probability(wants, kind)), &picks);
                let liked = fixed.liked();
                assert!(
                    i < 200 || (liked[0] > 0.9 && liked[2] < 0.1),
                    "seed {seed}, signal {i}: the fixed mind's posterior moved: {liked:?}"
                );
            }
            let fixed_after = fixed.refreshed() - before.0;
            let changed_after = changed.refreshed() - before.1;
            assert!(
                changed_after > 4 * fixed_after.max(1) && changed_after > 2048,
                "seed {seed}: {fixed_after} refreshed for the fixed mind, {changed_after} for the changed"
            );
        }
    }

    #[test]
    fn credit_once_gives_a_pick_an_earlier_signal_spoke_for_no_more_weight() {
        // Two picks in a window: a blueberry a second ago, which a signal
        // of its own was about (its only pick), and a strawberry just now.
        let (mut blueberry, mut strawberry) = (1.0, 1.0);
        let first = credit_picks(true, [(2, 0.1, &mut blueberry)]);
        assert_eq!(first, [CreditedPick { kind: 2, weight: 0.1 }]);
        assert_eq!(blueberry, 0.0);
        let second = credit_picks(true, [(2, 0.25, &mut blueberry), (0, 0.1, &mut strawberry)]);
        assert_eq!(second, [CreditedPick { kind: 0, weight: 0.1 }]);
        assert_eq!(strawberry, 0.0);
        // Without it the blueberry takes most of the second signal.
        let (mut b, mut s) = (0.0, 1.0);
        let plain = credit_picks(false, [(2, 0.25, &mut b), (0, 0.1, &mut s)]);
        assert_eq!(plain.len(), 2);
        assert_eq!(plain[0], CreditedPick { kind: 2, weight: 0.25 });
        // Two fresh picks share a signal by their credit, and keep the rest.
        let (mut a, mut c) = (1.0, 1.0);
        let shared = credit_picks(true, [(0, 0.3, &mut a), (1, 0.1, &mut c)]);
        assert_eq!(shared.len(), 2);
        assert!((a - 0.25).abs() < 1e-12 && (c - 0.75).abs() < 1e-12, "{a} {c}");
    }

    /// An ideal person (every pick judged, never wrong, 0.3 s late) watching
    /// a robot that picks every 1 to 8 steps of 0.25 s, mostly liked fruit
    /// and a disliked one now and then; returns the posterior's P(liked) of
    /// the disliked type after each signal past the first 40.
    fn ideal_watching(w: [f32; 3], once: bool, seed: u64, signals: usize) -> Vec<f64> {
        let window = CreditWindow::default();
        let config = InferConfig { credit_once: once, ..InferConfig::default() };
        let mut posterior = Posterior::new(config, 3, derive(seed, 1)).unwrap();
        let mut rng = Pcg64Mcg::seed_from_u64(derive(seed, 2));
        let step = 0.25;
        let (mut now, mut shown) = (0u64, 0u64);
        let mut picks: Vec<(u64, usize, f64)> = Vec::new();
        let mut liked = Vec::new();
        while liked.len() < signals {
            now += rng.random_range(1..9);
            let kind = [0, 0, 0, 1, 1, 1, 2][rng.random_range(0..7)];
            picks.push((now, kind, 1.0));
            shown = shown.max(now + 1);
            // The signal about this pick, 0.3 s after it appeared.
            let time = now as f64 * step + 0.3;
            let approve = rng.random_bool(approval_probability(&w, kind));
            let credits = window.credit_uniform(time, step, shown);
            let in_window = picks.iter_mut().filter_map(|(at, kind, left)| {
                let c = credits.iter().find(|c| c.step == *at)?;
                Some((*kind, c.weight, left))
            });
            let credited = credit_picks(once, in_window);
            posterior.observe(approve, &credited);
            picks.retain(|&(at, _, _)| (at as f64 + 1.0) * step + window.max_delay > time);
            if posterior.signals() > 40 {
                liked.push(posterior.liked()[2]);
            }
        }
        liked
    }

    fn derive(seed: u64, part: u64) -> u64 {
        mirl_env::derive_seed(seed, part)
    }

    #[test]
    fn an_ideal_person_never_teaches_that_a_disliked_type_is_liked() {
        // Issue 23: profile (1, 0.9, -1), the ideal person; the posterior
        // came to believe blueberries liked (0.91-0.96) after ~250 signals,
        // as approvals of the strawberries and apples picked after a
        // blueberry were read as partly about it. Scanned over seeds, with
        // each pick judged once it never leans to "liked".
        let w = [1.0f32, 0.9, -1.0];
        let mut worst = 0.0f64;
        for seed in 0..12 {
            let liked = ideal_watching(w, true, seed, 300);
            worst = liked.iter().copied().fold(worst, f64::max);
        }
        assert!(worst < 0.5, "P(blueberry liked) reached {worst}");
        // Reading every pick in a window by its credit alone drifts.
        let drifted = (0..12)
            .map(|seed| ideal_watching(w, false, seed, 300).into_iter().fold(0.0, f64::max))
            .fold(0.0f64, f64::max);
        assert!(drifted > 0.5, "without credit_once the worst was {drifted}");
    }

    #[test]
    fn silence_is_evidence_only_when_it_depends_on_the_judgement() {
        // A person who says nothing about a pick they like half the time
        // and nearly always speaks up about one they do not.
        let w = [0.9f32, -0.6, 0.4];
        let silence = Silence { after_approval: 0.5, after_disapproval: 0.05 };
        let config = InferConfig { silence: Some(silence), ..InferConfig::default() };
        let mut rng = Pcg64Mcg::seed_from_u64(1);
        let mut p = Posterior::new(config, 3, 2).unwrap();
        for _ in 0..300 {
            let kind = rng.random_range(0..3);
            let approve = rng.random_bool(approval_probability(&w, kind));
            let silent = rng.random_bool(if approve { 0.5 } else { 0.05 });
            if silent {
                assert!(p.observe_silence(kind));
            } else {
                p.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
            }
        }
        let liked = p.liked();
        assert!(liked[0] > 0.9 && liked[1] < 0.2, "{liked:?}");
        assert!(p.silences() > 50);
        // Equal rates: silence moves nothing.
        let flat = Silence { after_approval: 0.3, after_disapproval: 0.3 };
        let config = InferConfig { silence: Some(flat), ..InferConfig::default() };
        let mut p = Posterior::new(config, 3, 2).unwrap();
        let before = p.liked();
        for _ in 0..50 {
            p.observe_silence(0);
        }
        let after = p.liked();
        assert!(before.iter().zip(&after).all(|(a, b)| (a - b).abs() < 1e-9), "{after:?}");
        // Without a model, silence is no evidence; a bad model is refused.
        assert!(!Posterior::new(InferConfig::default(), 3, 0).unwrap().observe_silence(0));
        let bad = Silence { after_approval: 1.0, after_disapproval: 0.3 };
        let bad = InferConfig { silence: Some(bad), ..InferConfig::default() };
        assert_eq!(bad.validate().unwrap_err().field, "silence.after_approval");
    }

    #[test]
    fn a_learnt_flip_rate_finds_an_inconsistent_person() {
        // A person right 55 % of the time (flip 0.45) about random picks.
        let w = [0.9f32, -0.6, 0.4];
        let teach = |config: InferConfig, seed: u64| {
            let mut rng = Pcg64Mcg::seed_from_u64(seed);
            let mut posterior = Posterior::new(config, 3, seed + 1).unwrap();
            for _ in 0..600 {
                let kind = rng.random_range(0..3);
                let approve =
                    rng.random_bool(approval_probability(&w, kind)) != rng.random_bool(0.45);
                posterior.observe(approve, &[CreditedPick { kind, weight: 1.0 }]);
            }
            posterior
        };
        // A person whose mind is fixed, and a posterior told so (`refresh`
        // would read a person this noisy as one who keeps changing it).
        let learnt = InferConfig { learn_flip: true, refresh: 0.0, ..InferConfig::default() };
        let assumed = InferConfig { refresh: 0.0, ..InferConfig::default() };
        for seed in 0..4 {
            let p = teach(learnt, seed);
            // It learns that the person is mostly noise...
            assert!(p.flip() > 0.35, "seed {seed}: flip {}", p.flip());
            // ...and still, from 600 signals, which type is liked most.
            let liked = p.liked();
            assert!(liked[0] > 0.7 && liked[0] > liked[1], "seed {seed}: {liked:?}");
        }
        // Assumed 5 %, the posterior's flip is 0.05 whatever the person does.
        assert!((teach(assumed, 0).flip() - 0.05).abs() < 1e-9);
    }

    #[test]
    fn it_scales_to_eight_types_and_refuses_bad_settings() {
        let w = [0.9f32, -0.5, 0.4, 0.1, -0.9, 0.7, -0.2, 0.3];
        let posterior = teach(&w, 400, 9);
        let liked = posterior.liked();
        assert!(liked[0] > 0.8 && liked[5] > 0.8, "{liked:?}");
        assert!(liked[1] < 0.3 && liked[4] < 0.3, "{liked:?}");
        assert!(posterior.resamples() > 0);
        let bad = InferConfig { flip: 0.5, ..InferConfig::default() };
        assert_eq!(Posterior::new(bad, 3, 0).unwrap_err().field, "flip");
        // A signal with no pick in its window is no evidence.
        let mut p = Posterior::new(InferConfig::default(), 3, 0).unwrap();
        assert!(!p.observe(true, &[]));
        assert_eq!(p.signals(), 0);
    }
}
