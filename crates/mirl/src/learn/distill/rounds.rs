//! What each round reports: the robot told the truth against the oracle,
//! the rounds as CSV, and the distillation's speed.

use mirl_env::planner::Planner;
use mirl_env::{Env, EnvError, FruitWorld, Task, WeightRange, WorldConfig};
use serde::Serialize;

use super::*;
use crate::base::streams::Stream;
use crate::robot::set_robot::{ActScratch, SetRobot};

/// The robot's return told each of `profiles`' true weights, over `episodes`
/// layouts each (from `seed`), against the oracle's (or the beam's past the
/// oracle's reach) on the same layouts: (Σ returns / Σ reference, in %;
/// the per-profile % in order).
pub fn told_truth(
    robot: &SetRobot,
    world: &WorldConfig,
    profiles: &[Vec<f32>],
    episodes: usize,
    beam_width: usize,
    seed: u64,
) -> Result<(f64, Vec<f64>), EnvError> {
    let (mut earned_all, mut best_all) = (0.0, 0.0);
    let mut per_profile = Vec::new();
    for (p, w) in profiles.iter().enumerate() {
        let seed = Stream::DistillEval { profile: p }.seed(seed);
        let (earned, best) = told_scored(robot, world, w, w, episodes, beam_width, seed)?;
        per_profile.push(if best > 0.0 { 100.0 * earned / best } else { f64::NAN });
        earned_all += earned;
        best_all += best;
    }
    Ok((100.0 * earned_all / best_all, per_profile))
}

/// `robot` told `told`, over `episodes` episodes of `world` (the first
/// laid out from `seed`, then on in turn), scored under `weights`: its
/// total return, and the oracle's (past its reach, the beam search's) for
/// `weights` on the same layouts. Told the truth, `told` is `weights`; a
/// personalised robot is told what it inferred.
pub fn told_scored(
    robot: &SetRobot,
    world: &WorldConfig,
    told: &[f32],
    weights: &[f32],
    episodes: usize,
    beam_width: usize,
    seed: u64,
) -> Result<(f64, f64), EnvError> {
    let k = world.fruit_type_count();
    let mut scratch = ActScratch::default();
    let mut env = FruitWorld::new(world, &Task::new("told", weights.to_vec(), told.to_vec(), k)?)?;
    let mut obs = vec![0.0; env.observation_len()];
    let (mut earned, mut best) = (0.0, 0.0);
    for e in 0..episodes {
        env.reset((e == 0).then_some(seed), &mut obs)?;
        let layout = env.layout();
        best += Planner::OracleElseBeam(beam_width).plan(world, weights, &layout)?.value;
        loop {
            let action = robot.act(&env, told, &mut scratch);
            let step = env.step(action, &mut obs)?;
            earned += f64::from(step.reward);
            if step.done() {
                break;
            }
        }
    }
    Ok((earned, best))
}

/// A robot's % of the oracle told the truth, over held-out profiles.
#[derive(Debug, Clone, Serialize)]
pub struct TruthSummary {
    /// The profiles measured (those with a weight above 0: a person who
    /// likes nothing has no oracle return to be a share of).
    pub profiles: usize,
    /// Episodes a profile.
    pub episodes: usize,
    /// Σ returns over Σ the oracle's, in %.
    pub pooled: f64,
    /// The median profile's %.
    pub median: f64,
    /// The mean of the profiles' %.
    pub mean: f64,
    /// The lowest profile's %.
    pub lowest: f64,
}

/// [`told_truth`] over `profiles` held-out profiles of `world`'s types
/// (drawn from `seed`'s own stream, each weight in `weights`), summarised.
pub fn measure_told_truth(
    robot: &SetRobot,
    world: &WorldConfig,
    weights: WeightRange,
    profiles: usize,
    episodes: usize,
    beam_width: usize,
    seed: u64,
) -> Result<TruthSummary, EnvError> {
    let drawn: Vec<Vec<f32>> =
        crate::people::profiles::held_out(weights, world.fruit_type_count(), profiles, seed)
            .into_iter()
            .filter(|w| w.iter().any(|&v| v > 0.0))
            .collect();
    let (pooled, per) = told_truth(robot, world, &drawn, episodes, beam_width, seed)?;
    let measured: Vec<f64> = per.into_iter().filter(|v| v.is_finite()).collect();
    let n = measured.len();
    Ok(TruthSummary {
        profiles: n,
        episodes,
        pooled,
        median: crate::base::metrics::quantile(&measured, 0.5),
        mean: measured.iter().sum::<f64>() / n.max(1) as f64,
        lowest: measured.iter().copied().reduce(f64::min).unwrap_or(f64::NAN),
    })
}

/// The rounds as CSV: `round,states,loss,agreement,told_truth,seconds,
/// label_seconds,train_seconds,state_passes,train_gflop`.
pub fn rounds_csv(reports: &[RoundReport]) -> String {
    let mut out = String::from(
        "round,states,loss,agreement,told_truth,seconds,label_seconds,train_seconds,state_passes,train_gflop\n",
    );
    for r in reports {
        let told = r.told_truth.map_or(String::new(), |t| format!("{t:.3}"));
        out.push_str(&format!(
            "{},{},{:.5},{:.5},{told},{:.2},{:.2},{:.2},{},{:.1}\n",
            r.round,
            r.states,
            r.loss,
            r.agreement,
            r.seconds,
            r.label_seconds,
            r.train_seconds,
            r.state_passes,
            r.train_flops as f64 / 1e9
        ));
    }
    out
}

/// What a distillation's rounds computed, in all: labelled states per
/// second of labelling, state passes per second of training, and the
/// training's operations per second (GFLOP/s of the matrix products).
#[derive(Debug, Clone, Serialize)]
pub struct DistillSpeed {
    /// States labelled.
    pub states: u64,
    /// Seconds labelling them (playing, encoding, the planner).
    pub label_seconds: f64,
    /// Labelled states a second.
    pub states_per_second: f64,
    /// Seconds training.
    pub train_seconds: f64,
    /// States through the network a second in training.
    pub passes_per_second: f64,
    /// GFLOP/s of the training's matrix products.
    pub train_gflops: f64,
}

impl DistillSpeed {
    /// The totals of `reports`.
    pub fn of(reports: &[RoundReport]) -> Self {
        let label_seconds: f64 = reports.iter().map(|r| r.label_seconds).sum();
        let train_seconds: f64 = reports.iter().map(|r| r.train_seconds).sum();
        let states = reports.last().map_or(0, |r| r.states as u64);
        let passes: u64 = reports.iter().map(|r| r.state_passes).sum();
        let flops: u64 = reports.iter().map(|r| r.train_flops).sum();
        Self {
            states,
            label_seconds,
            states_per_second: states as f64 / label_seconds.max(1e-9),
            train_seconds,
            passes_per_second: passes as f64 / train_seconds.max(1e-9),
            train_gflops: flops as f64 / 1e9 / train_seconds.max(1e-9),
        }
    }
}
