//! The posterior itself: a cloud of weighted particles drawn from the
//! prior, updated by each signal's likelihood, resampled with a seeded
//! jitter when it degenerates, and (with `forget`) jumping afresh.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use super::evidence::*;
use super::likelihood::*;
use super::settings::*;
use crate::base::field_error::FieldError;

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
pub(super) enum Evidence {
    Signal { approve: bool, picks: Vec<CreditedPick>, moves: Vec<CreditedMove> },
    Silence { kind: usize },
}

/// `n` persons drawn from the prior over how a person judges: their flip
/// rates, biases to approve and whether they judge moves, each drawn only
/// where `config` learns it (else the assumed value), all the flip rates
/// first, so each draw is what it was before the next trait was added.
pub(super) fn prior_traits(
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
pub(super) fn jittered(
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
pub(super) fn log_mean_exp(values: &[f64]) -> f64 {
    let max = values.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return max;
    }
    let sum: f64 = values.iter().map(|v| (v - max).exp()).sum();
    max + (sum / values.len() as f64).ln()
}

/// `n` indices drawn by systematic resampling from `weights` (normalised),
/// from the offset `start` in [0, 1).
pub(super) fn systematic(weights: &[f64], n: usize, start: f64) -> Vec<usize> {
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

    /// One signal (`approve` or not) about one of the steps it credits,
    /// the whole way down from what was on screen: each step's kind, its
    /// window credit and the share of it no signal has taken yet (which
    /// this signal takes its part of). With `learn_moves` picks and moves
    /// are read ([`credit_steps`], [`Posterior::observe_steps`]); without
    /// it the moves are left out and the picks read alone ([`credit_picks`],
    /// [`Posterior::observe`]). Returns whether it was evidence.
    pub fn observe_credited<'a>(
        &mut self,
        approve: bool,
        steps: impl IntoIterator<Item = (StepKind<'a>, f64, &'a mut f64)>,
    ) -> bool {
        let once = self.config.credit_once;
        if self.config.learn_moves {
            let (picks, moves) = credit_steps(once, steps);
            return self.observe_steps(approve, &picks, &moves);
        }
        let picks = credit_picks(
            once,
            steps.into_iter().filter_map(|(kind, weight, unjudged)| match kind {
                StepKind::Pick(kind) => Some((kind, weight, unjudged)),
                StepKind::Move(_) => None,
            }),
        );
        self.observe(approve, &picks)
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
