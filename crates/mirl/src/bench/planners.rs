//! `mirl bench planners`: the heuristic planners against the exact oracle
//! where it can plan, and against each other past its reach: the value of
//! their plans, the time each takes to plan an episode, and what acting by
//! each (replanning every step) earns and costs a step.
//!
//! Each episode is a layout of the world (from [`Stream::BenchPlannerEpisodes`])
//! and a held-out preference profile; profiles that like nothing are left
//! out (their optimum is to pick nothing). Values are ratios of means:
//! the sum of a planner's plan values over the sum of the reference's, the
//! reference being the oracle when every episode is within its reach, else
//! the better heuristic of each episode. A set robot, if given, acts in
//! the same episodes told the same profiles (a row of acting figures
//! only: it makes no plan), and so does each rollout asked for: the robot
//! proposing its top-scored fruits and a short search on the episode's
//! path costs choosing among them ([`SetRobot::act_rolling_out`]), and
//! the same search over every fruit, without a robot.

use std::time::Instant;

use mirl_env::planner::{Planner, next_action};
use mirl_env::{Env, FruitWorld, Task, WeightRange, WorldConfig};
use serde::Serialize;

use super::BenchError;
use crate::base::streams::Stream;
use crate::robot::set_robot::{ActScratch, SetRobot};

/// One planner over the bench's episodes.
#[derive(Debug, Clone, Serialize)]
pub struct PlannerFigures {
    /// `oracle`, `greedy` or `beam-<width>`.
    pub planner: String,
    /// Σ its plan values / Σ the reference's, in %.
    pub percent_of_reference: f64,
    /// Episodes whose plan is at least the reference's (within 1e-9).
    pub at_reference: usize,
    /// Median microseconds to plan one episode (from its start).
    pub median_micros: f64,
    /// The slowest plan, microseconds.
    pub max_micros: f64,
    /// Acting by it (replanning from the state at every step, as
    /// `planner::next_action` does): Σ the returns earned / Σ the
    /// reference's plan values, in %.
    pub acting_percent_of_reference: f64,
    /// Median microseconds a step when acting by it: what labelling one
    /// visited state costs an imitation learner.
    pub acting_median_micros_per_step: f64,
}

/// The report of `mirl bench planners`.
#[derive(Debug, Clone, Serialize)]
pub struct PlannerBench {
    /// Episodes planned (profiles that like nothing left out).
    pub episodes: usize,
    /// `oracle` or `better heuristic`.
    pub reference: &'static str,
    /// The most fruits worth picking in an episode.
    pub max_relevant_fruits: usize,
    /// Each planner.
    pub planners: Vec<PlannerFigures>,
}

/// Plans `episodes` episodes of `world` (layouts and profiles from `seed`)
/// with the oracle (if every episode is within its reach), the greedy
/// planner and the beam search of `width`; `robot` acts in them too.
pub fn planners(
    world: &WorldConfig,
    episodes: usize,
    width: usize,
    seed: u64,
    robot: Option<&SetRobot>,
    rollouts: &[(usize, usize)],
) -> Result<PlannerBench, BenchError> {
    let k = world.fruit_type_count();
    let profiles: Vec<Vec<f32>> =
        crate::people::profiles::held_out(WeightRange::default(), k, episodes, seed)
            .into_iter()
            .filter(|w| w.iter().any(|&v| v > 0.0))
            .collect();
    let task = Task::new("bench", vec![1.0; k], vec![0.0; k], k)?;
    let mut env = FruitWorld::new(world, &task)?;
    let mut obs = vec![0.0; env.observation_len()];
    env.reset(Some(Stream::BenchPlannerEpisodes.seed(seed)), &mut obs)?;
    let mut layouts = Vec::with_capacity(profiles.len());
    for _ in &profiles {
        layouts.push(env.layout());
        env.reset(None, &mut obs)?;
    }
    let max_relevant = profiles
        .iter()
        .zip(&layouts)
        .map(|(w, l)| mirl_env::oracle::worth_picking(world, w, l).len())
        .max()
        .unwrap_or(0);
    let within_oracle = max_relevant <= mirl_env::oracle::MAX_ORACLE_FRUITS;
    let mut all: Vec<(String, Planner)> = Vec::new();
    if within_oracle {
        all.push(("oracle".into(), Planner::Oracle));
    }
    all.push(("greedy".into(), Planner::Greedy));
    all.push((format!("beam-{width}"), Planner::Beam(width)));
    // values[p][e], micros[p][e]; acting: returns[p][e], micros a step[p][..]
    let mut values = vec![Vec::new(); all.len()];
    let mut micros = vec![Vec::new(); all.len()];
    let mut returns = vec![Vec::new(); all.len()];
    let mut step_micros = vec![Vec::new(); all.len()];
    for (w, layout) in profiles.iter().zip(&layouts) {
        for (p, &(_, planner)) in all.iter().enumerate() {
            let start = Instant::now();
            let value = planner.plan(world, w, layout)?.value;
            micros[p].push(start.elapsed().as_secs_f64() * 1e6);
            values[p].push(value);
            let earned = play(world, w, layout, &mut step_micros[p], |acting| {
                Ok(next_action(acting, w, planner)?.index())
            })?;
            returns[p].push(earned);
        }
    }
    // The robot: acting only.
    let mut robot_returns = Vec::new();
    let mut robot_micros = Vec::new();
    let mut rolling: Vec<(String, Vec<f64>, Vec<f64>)> = Vec::new();
    let episodes: Vec<(&[f32], &mirl_env::Layout)> =
        profiles.iter().map(Vec::as_slice).zip(&layouts).collect();
    if let Some(robot) = robot {
        let mut scratch = ActScratch::default();
        robot_returns = play_each(world, &episodes, &mut robot_micros, |acting, w| {
            Ok(robot.act(acting, w, &mut scratch))
        })?;
        for &(top, width) in rollouts {
            let mut micros = Vec::new();
            let earned = play_each(world, &episodes, &mut micros, |acting, w| {
                Ok(robot.act_rolling_out(acting, w, top, width, &mut scratch)?)
            })?;
            rolling.push((format!("robot top {top}, {}", rollout_name(width)), earned, micros));
        }
    }
    for &width in rollouts.iter().map(|(_, w)| w).collect::<std::collections::BTreeSet<_>>() {
        // The rollout without a robot: every fruit a candidate.
        let mut micros = Vec::new();
        let earned = play_each(world, &episodes, &mut micros, |acting, w| {
            let moves = mirl_env::planner::Moves::new(acting);
            let all: Vec<usize> = (0..acting.fruits().count()).collect();
            let target = mirl_env::planner::rollout_target(acting, w, &all, width)?;
            Ok(target.map_or(moves.idle(), |t| moves.toward(t)).index())
        })?;
        rolling.push((format!("every fruit, {}", rollout_name(width)), earned, micros));
    }
    let reference: Vec<f64> = (0..profiles.len())
        .map(|e| {
            if within_oracle {
                values[0][e]
            } else {
                values.iter().map(|v| v[e]).fold(f64::NEG_INFINITY, f64::max)
            }
        })
        .collect();
    let total: f64 = reference.iter().sum();
    let mut planners: Vec<PlannerFigures> = all
        .iter()
        .enumerate()
        .map(|(p, (name, _))| {
            let mut times = micros[p].clone();
            times.sort_by(f64::total_cmp);
            let mut per_step = step_micros[p].clone();
            per_step.sort_by(f64::total_cmp);
            PlannerFigures {
                planner: name.clone(),
                percent_of_reference: 100.0 * values[p].iter().sum::<f64>() / total,
                at_reference: (0..reference.len())
                    .filter(|&e| values[p][e] + 1e-9 >= reference[e])
                    .count(),
                median_micros: times.get(times.len() / 2).copied().unwrap_or(f64::NAN),
                max_micros: times.last().copied().unwrap_or(f64::NAN),
                acting_percent_of_reference: 100.0 * returns[p].iter().sum::<f64>() / total,
                acting_median_micros_per_step: per_step
                    .get(per_step.len() / 2)
                    .copied()
                    .unwrap_or(f64::NAN),
            }
        })
        .collect();
    let acting_only = |planner: String, returns: &[f64], micros: &mut Vec<f64>| {
        micros.sort_by(f64::total_cmp);
        PlannerFigures {
            planner,
            percent_of_reference: f64::NAN,
            at_reference: 0,
            median_micros: f64::NAN,
            max_micros: f64::NAN,
            acting_percent_of_reference: 100.0 * returns.iter().sum::<f64>() / total,
            acting_median_micros_per_step: micros
                .get(micros.len() / 2)
                .copied()
                .unwrap_or(f64::NAN),
        }
    };
    if robot.is_some() {
        planners.push(acting_only("set robot".into(), &robot_returns, &mut robot_micros));
    }
    for (name, returns, mut micros) in rolling {
        planners.push(acting_only(name, &returns, &mut micros));
    }
    Ok(PlannerBench {
        episodes: profiles.len(),
        reference: if within_oracle { "oracle" } else { "better heuristic" },
        max_relevant_fruits: max_relevant,
        planners,
    })
}

/// A rollout's base policy, in a row's name.
fn rollout_name(width: usize) -> String {
    if width == 0 { "greedy rollout".into() } else { format!("beam-{width} rollout") }
}

/// [`play`]s each of `episodes` (a profile and its layout) with `choose`,
/// told the episode's profile: the returns earned.
fn play_each(
    world: &WorldConfig,
    episodes: &[(&[f32], &mirl_env::Layout)],
    micros: &mut Vec<f64>,
    mut choose: impl FnMut(&FruitWorld, &[f32]) -> Result<usize, BenchError>,
) -> Result<Vec<f64>, BenchError> {
    episodes
        .iter()
        .map(|&(w, layout)| play(world, w, layout, micros, |acting| choose(acting, w)))
        .collect()
}

/// Plays `layout` to its end told `weights`, each action `choose`n (its
/// time in microseconds pushed to `micros`); the return earned.
fn play(
    world: &WorldConfig,
    weights: &[f32],
    layout: &mirl_env::Layout,
    micros: &mut Vec<f64>,
    mut choose: impl FnMut(&FruitWorld) -> Result<usize, BenchError>,
) -> Result<f64, BenchError> {
    let k = world.fruit_type_count();
    let task = Task::new("bench", weights.to_vec(), vec![0.0; k], k)?;
    let mut acting = FruitWorld::new(world, &task)?;
    let mut obs = vec![0.0; acting.observation_len()];
    acting.reset_to(layout, &mut obs)?;
    let mut earned = 0.0;
    loop {
        let start = Instant::now();
        let action = choose(&acting)?;
        micros.push(start.elapsed().as_secs_f64() * 1e6);
        let step = acting.step(action, &mut obs)?;
        earned += f64::from(step.reward);
        if step.done() {
            return Ok(earned);
        }
    }
}

impl PlannerBench {
    /// The report as a table for people.
    pub fn table(&self) -> String {
        let mut out = format!(
            "{} episodes (at most {} fruits worth picking), against the {}:\n",
            self.episodes, self.max_relevant_fruits, self.reference
        );
        out.push_str(&format!(
            "{:<10} {:>10} {:>13} {:>11} {:>10} | {:>14} {:>12}\n",
            "planner",
            "% of ref",
            "at reference",
            "median µs",
            "max µs",
            "acting: % ref",
            "µs a step"
        ));
        let or_dash = |v: f64, digits: usize| {
            if v.is_finite() { format!("{v:.digits$}") } else { "—".into() }
        };
        for p in &self.planners {
            // A robot makes no plan: its plan columns are dashes.
            let planned = p.percent_of_reference.is_finite();
            out.push_str(&format!(
                "{:<10} {:>10} {:>13} {:>11} {:>10} | {:>14.2} {:>12.1}\n",
                p.planner,
                or_dash(p.percent_of_reference, 2),
                if planned { p.at_reference.to_string() } else { "—".into() },
                or_dash(p.median_micros, 1),
                or_dash(p.max_micros, 1),
                p.acting_percent_of_reference,
                p.acting_median_micros_per_step
            ));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn against_the_oracle_it_is_the_reference_and_no_heuristic_beats_it() {
        let world = WorldConfig::default();
        let config = crate::learn::distill::DistillConfig {
            rounds: 2,
            states_per_round: 3_000,
            lr: 1e-3,
            eval_profiles: 0,
            ..crate::learn::distill::DistillConfig::default()
        };
        let (robot, _) =
            crate::learn::distill::distill(&world, &config, 2, String::new(), |_| {}).unwrap();
        let bench = planners(&world, 30, 16, 5, Some(&robot), &[(2, 0), (3, 1)]).unwrap();
        // The robot acts in the same episodes, without plans, then the
        // robot rolling out, then the rollouts over every fruit; none
        // beats the oracle.
        let names: Vec<&str> = bench.planners.iter().map(|p| p.planner.as_str()).collect();
        let rows = names.len();
        assert_eq!(
            names[rows - 5..],
            [
                "set robot",
                "robot top 2, greedy rollout",
                "robot top 3, beam-1 rollout",
                "every fruit, greedy rollout",
                "every fruit, beam-1 rollout"
            ]
        );
        for p in &bench.planners[rows - 4..] {
            assert!(p.percent_of_reference.is_nan() && p.acting_median_micros_per_step > 0.0);
            assert!(
                p.acting_percent_of_reference > 80.0
                    && p.acting_percent_of_reference <= 100.0 + 1e-3,
                "{p:?}"
            );
        }
        let row = &bench.planners[rows - 5];
        assert!(row.percent_of_reference.is_nan() && row.acting_median_micros_per_step > 0.0);
        assert!(
            row.acting_percent_of_reference > 50.0
                && row.acting_percent_of_reference <= 100.0 + 1e-3,
            "{row:?}"
        );
        assert!(bench.table().contains("set robot"));
        let bench = planners(&world, 30, 16, 5, None, &[]).unwrap();
        assert_eq!(bench.reference, "oracle");
        let oracle = &bench.planners[0];
        assert_eq!(oracle.planner, "oracle");
        assert!((oracle.percent_of_reference - 100.0).abs() < 1e-9);
        assert_eq!(oracle.at_reference, bench.episodes);
        // Acting by the oracle earns its plans (the world's step reward is 0).
        assert!((oracle.acting_percent_of_reference - 100.0).abs() < 1e-3, "{oracle:?}");
        for p in &bench.planners[1..] {
            assert!(p.percent_of_reference <= 100.0 + 1e-9, "{p:?}");
            assert!(p.percent_of_reference > 50.0, "{p:?}");
            assert!(p.acting_percent_of_reference <= 100.0 + 1e-3, "{p:?}");
            assert!(p.acting_median_micros_per_step > 0.0, "{p:?}");
        }
    }
}
