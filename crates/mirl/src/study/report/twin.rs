//! Teacher twins: from a participant's log and their stated weights, a
//! simulated person like them, as a person spec any study can take
//! (`mirl exp personalise` then teaches a learner a thousand sessions of
//! "participant 7").
//!
//! Each signal is about one of the picks shown in the 5 s before it, by
//! chances the fit learns with the delay (see [`fit`]). Then:
//! - the delay: a log-normal (the median and the spread of the delays'
//!   logarithms);
//! - the share of steps judged: of the picks of a type they like most
//!   (every such pick is one they would approve), those a signal took;
//! - the consistency: of the signals about those picks, the share that
//!   disapproved (a slip: the flip rate);
//! - the bias to approve: from the share of approvals among the signals
//!   about a type they dislike, solved for the `positive-bias` model's
//!   bias b given that flip rate (an approval of a dislike is either the
//!   bias, b, or a slip of a voiced disapproval, (1 - b)^2 of the time);
//! - whether they judge moves: more signals than picks (a person who
//!   judges picks only gives at most one a pick).
//!
//! Types liked less than the favourite are not used: their approval rate
//! is the person's rule, not their faults.

use serde::Serialize;

use crate::people::person::{Delay, HumanFaults, PersonSpec};
use crate::session::log::Record;

/// The longest delay a signal is read as having, seconds.
pub const MAX_DELAY: f64 = 5.0;
/// Below this bias the twin is the paper's judge (`binary`).
pub const BIAS_FLOOR: f64 = 0.05;
/// More signals a pick than this, and they judge moves.
pub const MOVES_RATIO: f64 = 1.25;

/// What the fit found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TwinFit {
    pub picks: usize,
    pub signals: usize,
    /// Signals read as about a pick.
    pub about_picks: usize,
    /// Seconds a step was shown (the median gap between steps).
    pub step_seconds: f64,
    /// The log-normal delay's median and sigma (none without signals).
    pub delay_median: Option<f64>,
    pub delay_sigma: Option<f64>,
    /// The share of the favourite's picks a signal took.
    pub feedback_probability: Option<f64>,
    /// The share of signals about the favourite's picks that disapproved.
    pub flip_probability: Option<f64>,
    /// The bias to approve (none when no disliked type was picked and spoken of).
    pub bias: Option<f64>,
    pub judges_moves: bool,
}

/// The share of approvals among signals about a disliked pick, for bias
/// `b` and flip rate `f` (the `positive-bias` model's).
fn disliked_approval_share(b: f64, f: f64) -> f64 {
    let voiced = (1.0 - b) * (1.0 - b);
    (b * (1.0 - f) + voiced * f) / (b + voiced)
}

/// The bias b in [0, 1) whose share is `share` (bisection: the share
/// rises with b); 0 at or below the share of a plain judge (f).
fn bias_for(share: f64, f: f64) -> f64 {
    if share <= disliked_approval_share(0.0, f) {
        return 0.0;
    }
    let (mut low, mut high) = (0.0, 0.999);
    for _ in 0..60 {
        let mid = (low + high) / 2.0;
        if disliked_approval_share(mid, f) < share {
            low = mid;
        } else {
            high = mid;
        }
    }
    (low + high) / 2.0
}

/// The twin of the participant whose folder is `folder`: their log,
/// scored by their stated weights (at the end if they gave them, else
/// before); none without a log or stated weights.
pub fn fit_folder(
    folder: &std::path::Path,
) -> Result<Option<TwinFit>, crate::experiment::ExperimentError> {
    let log = folder.join("feedback.jsonl");
    let stated = crate::study::folder::StatedRecord::read(folder).map_err(|e| {
        crate::experiment::ExperimentError::Read {
            path: folder.to_path_buf(),
            reason: e.to_string(),
        }
    })?;
    let weights = stated.and_then(|s| s.after.or(s.before)).map(|s| s.weights);
    let (Some(weights), true) = (weights, log.exists()) else { return Ok(None) };
    let log =
        crate::session::log::FeedbackLog::load(&log).map_err(crate::session::SessionError::from)?;
    Ok(Some(fit(&log.records, &weights)))
}

/// The log-normal density of `d` (its median `median`, spread `sigma`).
fn lognormal(d: f64, median: f64, sigma: f64) -> f64 {
    let z = (d.ln() - median.ln()) / sigma;
    (-0.5 * z * z).exp() / (d * sigma)
}

/// Rounds of the fit's expectation-maximisation.
const ROUNDS: usize = 30;

/// Fits a twin to a session's `records` for a person with `weights`.
///
/// Which pick a signal was about is not known when picks come faster than
/// reactions, so the fit is an expectation-maximisation: each signal is
/// about each pick shown in the [`MAX_DELAY`] s before it with a chance in
/// proportion to the delay's density there (a log-normal, refitted from
/// those chances each round), and every statistic below counts signals by
/// those chances.
pub fn fit(records: &[Record], weights: &[f32]) -> TwinFit {
    let max = weights.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let favourite = |k: usize| max > 0.0 && weights.get(k) == Some(&max);
    let disliked = |k: usize| weights.get(k).is_some_and(|&w| w <= 0.0);
    // (time shown, type) of each pick; (time, approve) of each signal.
    let mut picks: Vec<(f64, usize)> = Vec::new();
    let mut said: Vec<(f64, bool)> = Vec::new();
    let mut last_step: Option<f64> = None;
    let mut gaps: Vec<f64> = Vec::new();
    for record in records {
        match record {
            Record::Episode { .. } => last_step = None,
            Record::Step { time, picked, .. } => {
                if let Some(last) = last_step {
                    gaps.push(time - last);
                }
                last_step = Some(*time);
                if let Some(k) = picked {
                    picks.push((*time, *k));
                }
            }
            Record::Signal { value, time } => said.push((*time, *value > 0.0)),
            _ => {}
        }
    }
    // Each signal's candidate picks: (pick index, delay).
    let candidates: Vec<Vec<(usize, f64)>> = said
        .iter()
        .map(|&(s, _)| {
            picks
                .iter()
                .enumerate()
                .filter(|(_, p)| p.0 <= s && p.0 >= s - MAX_DELAY)
                .map(|(j, p)| (j, (s - p.0).max(1e-3)))
                .collect()
        })
        .collect();
    let favourite_picks = picks.iter().filter(|p| favourite(p.1)).count() as f64;
    // The paper's approval rule: p_k = max(w_k, 0) / max w.
    let rule: Vec<f64> = weights
        .iter()
        .map(|&w| if max > 0.0 { f64::from(w.max(0.0) / max).min(1.0) } else { 0.0 })
        .collect();
    let (mut median, mut sigma) = (0.8f64, 0.6f64);
    let (mut rate, mut flip, mut bias) = (0.8f64, 0.05f64, 0.0f64);
    let mut tallies = ((0.0, 0.0), (0.0, 0.0), 0.0);
    for _ in 0..ROUNDS {
        // How likely a pick of type k draws this signal: spoken of at all
        // (intended approval q, or a disapproval voiced), then the value.
        let likelihood = |k: usize, approve: bool| -> f64 {
            let p = rule.get(k).copied().unwrap_or(0.0);
            let q = p + bias * (1.0 - p);
            let voiced = (1.0 - q) * (1.0 - bias);
            let yes = q * (1.0 - flip) + voiced * flip;
            let no = q * flip + voiced * (1.0 - flip);
            rate * if approve { yes } else { no }
        };
        let chances: Vec<Vec<f64>> = candidates
            .iter()
            .zip(&said)
            .map(|(c, &(_, approve))| {
                let dens: Vec<f64> = c
                    .iter()
                    .map(|&(j, d)| lognormal(d, median, sigma) * likelihood(picks[j].1, approve))
                    .collect();
                let total: f64 = dens.iter().sum();
                dens.iter().map(|x| if total > 0.0 { x / total } else { 0.0 }).collect()
            })
            .collect();
        let (mut w, mut m1) = (0.0, 0.0);
        for (c, r) in candidates.iter().zip(&chances) {
            for (&(_, d), &p) in c.iter().zip(r) {
                w += p;
                m1 += p * d.ln();
            }
        }
        if w <= 0.0 {
            break;
        }
        let mean = m1 / w;
        let mut m2 = 0.0;
        for (c, r) in candidates.iter().zip(&chances) {
            for (&(_, d), &p) in c.iter().zip(r) {
                m2 += p * (d.ln() - mean).powi(2);
            }
        }
        median = mean.exp();
        sigma = (m2 / w).sqrt().max(0.02);
        // Counted by chance: signals about the favourite's picks (approving
        // or not) and about the disliked types'.
        let (mut fav, mut dis) = ((0.0, 0.0), (0.0, 0.0));
        for ((c, r), &(_, approve)) in candidates.iter().zip(&chances).zip(&said) {
            for (&(j, _), &p) in c.iter().zip(r) {
                let kind = picks[j].1;
                let tally = if favourite(kind) {
                    &mut fav
                } else if disliked(kind) {
                    &mut dis
                } else {
                    continue;
                };
                if approve {
                    tally.0 += p;
                } else {
                    tally.1 += p;
                }
            }
        }
        if fav.0 + fav.1 > 0.0 {
            flip = (fav.1 / (fav.0 + fav.1)).min(0.49);
            rate = ((fav.0 + fav.1) / favourite_picks.max(1.0)).clamp(1e-3, 1.0);
        }
        if dis.0 + dis.1 > 0.0 {
            bias = bias_for(dis.0 / (dis.0 + dis.1), flip);
        }
        tallies = (fav, dis, w);
    }
    let (fav, dis, about) = tallies;
    let ratio = |a: f64, b: f64| (b > 0.0).then(|| a / b);
    let flip = ratio(fav.1, fav.0 + fav.1);
    let bias = match (ratio(dis.0, dis.0 + dis.1), flip) {
        (Some(share), Some(f)) => Some(bias_for(share, f.min(0.49))),
        _ => None,
    };
    let spoke = !said.is_empty() && about > 0.0;
    TwinFit {
        picks: picks.len(),
        signals: said.len(),
        about_picks: about.round() as usize,
        step_seconds: crate::base::metrics::quantile(&gaps, 0.5).clamp(0.0, 10.0),
        delay_median: spoke.then_some(median),
        delay_sigma: spoke.then_some(sigma),
        feedback_probability: ratio(fav.0 + fav.1, favourite_picks).map(|p| p.min(1.0)),
        flip_probability: flip,
        bias,
        judges_moves: !picks.is_empty() && said.len() as f64 > MOVES_RATIO * picks.len() as f64,
    }
}

impl TwinFit {
    /// The twin as a person spec named `name`: the `judges-moves` model if
    /// they judge moves, else `positive-bias` with its bias if it is at
    /// least [`BIAS_FLOOR`], else the paper's judge; faults as fitted
    /// (what could not be fitted: the `attentive` person's).
    pub fn spec(&self, name: &str) -> PersonSpec {
        // Four decimals: what the fit can tell, and a file a person reads.
        let round = |v: f64| (v * 1e4).round() / 1e4;
        let attentive = crate::people::person::Preset::Attentive.faults();
        let step_seconds =
            if self.step_seconds > 0.0 { self.step_seconds } else { attentive.step_seconds };
        let delay = match (self.delay_median, self.delay_sigma) {
            (Some(median), Some(sigma)) => {
                Delay::LogNormal { median: round(median), sigma: round(sigma) }
            }
            _ => attentive.delay,
        };
        let faults = HumanFaults {
            feedback_probability: round(
                self.feedback_probability.unwrap_or(attentive.feedback_probability).clamp(0.0, 1.0),
            ),
            flip_probability: round(
                self.flip_probability.unwrap_or(attentive.flip_probability).clamp(0.0, 0.49),
            ),
            delay,
            step_seconds: round(step_seconds),
            tires_minutes: None,
        };
        let mut params = toml::Table::new();
        let model = match self.bias {
            _ if self.judges_moves => "judges-moves",
            Some(b) if b >= BIAS_FLOOR => {
                params.insert("bias".into(), toml::Value::Float((b * 1000.0).round() / 1000.0));
                "positive-bias"
            }
            _ => "binary",
        };
        PersonSpec::Custom { name: name.to_string(), model: model.to_string(), params, faults }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::people::person::PersonSeeds;
    use crate::people::teacher::Transition;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// A session of `steps` steps 0.25 s apart, a pick of a random type a
    /// fifth of them (one every 1.25 s, faster than a slow reaction), judged by `person` (built for `weights`).
    fn session(person: &PersonSpec, weights: &[f32], steps: u64, seed: u64) -> Vec<Record> {
        let seeds = PersonSeeds { judge: seed, faults: seed + 1, judge_moves: false };
        let mut who = person.build(weights, seeds).unwrap();
        let mut rng = Pcg64Mcg::seed_from_u64(seed + 2);
        let mut pending: Vec<(f64, f32)> = Vec::new();
        let mut records = Vec::new();
        let step_seconds = person.faults().step_seconds;
        for i in 0..steps {
            let t = i as f64 * step_seconds;
            pending.sort_by(|a, b| a.0.total_cmp(&b.0));
            while pending.first().is_some_and(|p| p.0 <= t) {
                let (time, value) = pending.remove(0);
                records.push(Record::Signal { value, time });
            }
            let picked = rng.random_bool(0.2).then(|| rng.random_range(0..weights.len()));
            records.push(Record::Step { index: i, action: 4, time: t, picked });
            let step = Transition { copy: 0, action: 4, picked, env_reward: 0.0, moved_to: None };
            if let Some(s) = who.watch(i, &step) {
                pending.push((t + (s.time - t).max(0.0), s.value));
            }
        }
        records
    }

    fn custom(model: &str, bias: Option<f64>, faults: HumanFaults) -> PersonSpec {
        let mut params = toml::Table::new();
        if let Some(b) = bias {
            params.insert("bias".into(), toml::Value::Float(b));
        }
        PersonSpec::Custom { name: "truth".into(), model: model.into(), params, faults }
    }

    #[test]
    fn a_twin_recovers_a_simulated_persons_parameters() {
        let faults = HumanFaults {
            feedback_probability: 0.7,
            flip_probability: 0.1,
            delay: Delay::LogNormal { median: 0.9, sigma: 0.5 },
            step_seconds: 0.25,
            tires_minutes: None,
        };
        let weights = [1.0, 0.5, -1.0];
        // A lenient person (bias 0.3) and a plain one.
        for (model, bias) in [("positive-bias", Some(0.3)), ("binary", None)] {
            let truth = custom(model, bias, faults);
            let fit = fit(&session(&truth, &weights, 12_000, 5), &weights);
            println!("{model}: {fit:?}");
            let near = |got: Option<f64>, want: f64, within: f64| {
                let got = got.unwrap();
                assert!((got - want).abs() <= within, "{model}: {got} against {want}: {fit:?}");
            };
            near(fit.feedback_probability, 0.7, 0.05);
            near(fit.flip_probability, 0.1, 0.04);
            near(fit.delay_median, 0.9, 0.1);
            near(fit.delay_sigma, 0.5, 0.1);
            near(fit.bias, bias.unwrap_or(0.0), 0.08);
            assert!((fit.step_seconds - 0.25).abs() < 1e-9);
            assert!(!fit.judges_moves, "{fit:?}");
            let spec = fit.spec("twin");
            assert_eq!(spec.model_name(), model, "{fit:?}");
            // The spec reads back as a study's person table would.
            let text = toml::to_string(&spec).unwrap();
            let read: PersonSpec = toml::from_str(&text).unwrap();
            assert_eq!(read, spec, "{text}");
        }
    }

    #[test]
    fn the_bias_solves_the_models_approval_share() {
        for b in [0.0, 0.2, 0.5, 0.8] {
            let share = disliked_approval_share(b, 0.05);
            assert!((bias_for(share, 0.05) - b).abs() < 1e-6, "{b}");
        }
        // At b = 0.5 and no slips: approvals 0.5, voiced disapprovals
        // 0.25 of disliked picks, so two thirds of the signals approve.
        assert!((disliked_approval_share(0.5, 0.0) - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(bias_for(0.01, 0.05), 0.0, "fewer approvals than slips explain: no bias");
    }
}
