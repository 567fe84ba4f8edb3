//! Evaluation: run a trained robot for N episodes and count what it picks.
//!
//! The episodes are split evenly over the environment copies (the first
//! `N mod copies` copies run one more), each copy's extra episodes are
//! ignored, and the robot acts either by sampling its policy (stochastic)
//! or by taking its most probable action (greedy). A set robot
//! ([`Robot::Set`]) always takes its most probable action, told each
//! copy's task descriptor.

use mirl_env::{EnvError, TaskSet, VecEnv, WorldConfig};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::metrics::distribution;
use crate::base::streams::Stream;
use crate::nn::ActorCritic;
use crate::robot::Robot;
use crate::robot::policy::{greedy_action, sample_action, uniform_f32};
use crate::robot::set_robot::ActScratch;

/// How the robot chooses its actions in evaluation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PolicyMode {
    /// Sample from the policy.
    Stochastic,
    /// The most probable action.
    Greedy,
}

/// What the robot did on one task.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TaskEval {
    /// The task's name.
    pub task: String,
    /// Episodes run on it.
    pub episodes: u64,
    /// Mean episodic return under the task's weights.
    pub mean_return: f64,
    /// Mean fruits picked per episode.
    pub picks_per_episode: f64,
    /// Fruits picked, per type.
    pub picks: Vec<u64>,
    /// Share of each type among the picks.
    pub distribution: Vec<f64>,
    /// For a one-hot task (pre-training): the target type's share of picks
    /// (none when nothing was picked).
    pub target_share: Option<f64>,
    /// The oracle's mean return on this task's episodes (none if one was
    /// too large to plan exactly).
    pub oracle_return: Option<f64>,
}

impl TaskEval {
    /// The mean return as a share of the oracle's (none unless the oracle's is positive).
    pub fn oracle_fraction(&self) -> Option<f64> {
        oracle_fraction(self.mean_return, self.oracle_return)
    }
}

/// A mean return as a share of the oracle's mean on the same episodes (the
/// spec's "% of oracle", as a fraction): none unless the oracle's mean is
/// known and positive, the one rule for an undefined % everywhere.
pub fn oracle_fraction(mean_return: f64, oracle_return: Option<f64>) -> Option<f64> {
    oracle_return.filter(|&o| o > 0.0).map(|o| mean_return / o)
}

/// The evaluation of one robot.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    /// Stochastic or greedy.
    pub mode: PolicyMode,
    /// Episodes in all.
    pub episodes: u64,
    /// Mean episodic return.
    pub mean_return: f64,
    /// Mean fruits picked per episode.
    pub picks_per_episode: f64,
    /// Fruits picked, per type, over all episodes.
    pub picks: Vec<u64>,
    /// The collected-fruit distribution.
    pub distribution: Vec<f64>,
    /// Per task (in task-set order).
    pub per_task: Vec<TaskEval>,
    /// The oracle on the same episodes: its mean return, its picks'
    /// distribution, and the robot's mean return as a share of the
    /// oracle's (`None` where an episode was too large to plan exactly, or
    /// the oracle's mean is not positive).
    pub oracle: Option<OracleSummary>,
}

/// The oracle ([`mirl_env::oracle`]) on the evaluation's episodes.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OracleSummary {
    /// Mean optimal return over the same episodes.
    pub mean_return: f64,
    /// The share of each type among the fruits the optimal plans pick.
    pub distribution: Vec<f64>,
    /// The robot's mean return / the oracle's (the spec's "% of oracle", as a fraction).
    pub fraction: Option<f64>,
    /// With [`evaluate_with_planner`]: the mean return, under each task's
    /// weights, of the optimal plan for its descriptor (what the robot was
    /// told), on the same episodes: the exact planner in the robot's place,
    /// so what it loses below the oracle is what was told, not the robot.
    #[serde(default)]
    pub told_plan_return: Option<f64>,
}

/// The target of a one-hot descriptor.
fn one_hot_target(descriptor: &[f32]) -> Option<usize> {
    let ones: Vec<usize> = (0..descriptor.len()).filter(|&i| descriptor[i] == 1.0).collect();
    (ones.len() == 1 && descriptor.iter().filter(|&&d| d != 0.0).count() == 1).then(|| ones[0])
}

/// The oracle on one episode, planned from its start.
#[derive(Debug, Clone)]
struct EpisodePlan {
    value: f64,
    picks: Vec<u32>,
    /// The return, under the task's weights, of the plan for its descriptor.
    told: Option<f64>,
}

/// The oracle's plan of copy `i`'s episode (`None` if it has too many
/// fruits to plan exactly), and with `plan_told` the plan for what the
/// robot is told, scored under the task's weights.
fn plan_episode(env: &VecEnv, i: usize, types: usize, plan_told: bool) -> Option<EpisodePlan> {
    let world = env.world(i)?;
    let layout = world.layout();
    let plan = mirl_env::oracle::optimal_plan_of(world).ok()?;
    let told = if plan_told {
        let task = world.task();
        let for_told = mirl_env::oracle::optimal_plan(world.config(), &task.descriptor, &layout);
        Some(for_told.ok()?.value_under(world.config(), &layout, &task.weights))
    } else {
        None
    };
    Some(EpisodePlan { value: plan.value, picks: plan.picks_per_type(&layout, types), told })
}

/// Runs `model` for `episodes` episodes on `copies` copies of `world`,
/// drawing tasks from `tasks`, seeded from `seed`.
pub fn evaluate(
    model: &mut dyn ActorCritic,
    world: &WorldConfig,
    tasks: &TaskSet,
    copies: usize,
    episodes: usize,
    mode: PolicyMode,
    seed: u64,
) -> Result<EvalReport, EnvError> {
    evaluate_inner(Acting::Network(model), world, tasks, copies, episodes, mode, seed, false)
}

/// [`evaluate`] of a robot of either kind, and the exact planner told what
/// the robot is told (each task's descriptor read as weights) on the same
/// episodes, scored under the task's weights:
/// [`OracleSummary::told_plan_return`].
pub fn evaluate_with_planner(
    robot: &mut Robot,
    world: &WorldConfig,
    tasks: &TaskSet,
    copies: usize,
    episodes: usize,
    mode: PolicyMode,
    seed: u64,
) -> Result<EvalReport, EnvError> {
    let acting = match robot {
        Robot::Network(net) => Acting::Network(net.as_mut()),
        Robot::Set(robot) => Acting::Set(robot),
    };
    evaluate_inner(acting, world, tasks, copies, episodes, mode, seed, true)
}

/// What acts in an evaluation.
enum Acting<'a> {
    /// A network's outputs, sampled or taken at their best.
    Network(&'a mut dyn ActorCritic),
    /// A set robot's choice, told each copy's descriptor.
    Set(&'a crate::robot::set_robot::SetRobot),
}

impl Acting<'_> {
    /// Every copy's next action into `actions`.
    fn act(
        &mut self,
        env: &VecEnv,
        mode: PolicyMode,
        rng: &mut Pcg64Mcg,
        scratch: &mut ActScratch,
        actions: &mut [usize],
    ) {
        match self {
            Acting::Network(model) => {
                let a = model.action_count();
                let (logits, _) = model.forward(env.observations());
                for (i, action) in actions.iter_mut().enumerate() {
                    let row = &logits[i * a..(i + 1) * a];
                    *action = match mode {
                        PolicyMode::Greedy => greedy_action(row),
                        PolicyMode::Stochastic => sample_action(row, uniform_f32(rng)),
                    };
                }
            }
            Acting::Set(robot) => {
                for (i, action) in actions.iter_mut().enumerate() {
                    if let Some(world) = env.world(i) {
                        *action = robot.act(world, &world.task().descriptor, scratch);
                    }
                }
            }
        }
    }
}

#[allow(clippy::too_many_arguments)]
fn evaluate_inner(
    mut acting: Acting,
    world: &WorldConfig,
    tasks: &TaskSet,
    copies: usize,
    episodes: usize,
    mode: PolicyMode,
    seed: u64,
    plan_told: bool,
) -> Result<EvalReport, EnvError> {
    let copies = copies.max(1).min(episodes.max(1));
    let mut env = VecEnv::new(world, tasks.clone(), copies, seed)?;
    let k = world.fruit_type_count();
    let quota: Vec<usize> =
        (0..copies).map(|i| episodes / copies + usize::from(i < episodes % copies)).collect();
    let mut done = vec![0usize; copies];
    let mut remaining = episodes;
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::EvalSampling.seed(seed));
    let mut actions = vec![0usize; copies];
    let mut scratch = ActScratch::default();
    let t = tasks.len();
    let (mut returns, mut counts) = (vec![0.0f64; t], vec![0u64; t]);
    let mut picks = vec![vec![0u64; k]; t];
    // The oracle of each copy's running episode, planned at its start.
    let mut episode_oracle: Vec<Option<EpisodePlan>> =
        (0..copies).map(|i| plan_episode(&env, i, k, plan_told)).collect();
    let mut oracle_ok = episode_oracle.iter().all(Option::is_some);
    let mut oracle_sums = vec![0.0f64; t];
    let mut told_sum = 0.0f64;
    let mut oracle_picks = vec![0u64; k];
    let mut finished: Vec<usize> = Vec::with_capacity(copies);
    while remaining > 0 {
        acting.act(&env, mode, &mut rng, &mut scratch, &mut actions);
        env.step(&actions)?;
        finished.clear();
        env.drain_episodes(|e| {
            finished.push(e.copy);
            if done[e.copy] < quota[e.copy] {
                done[e.copy] += 1;
                remaining -= 1;
                if let Some(plan) = &episode_oracle[e.copy] {
                    oracle_sums[e.task] += plan.value;
                    told_sum += plan.told.unwrap_or(0.0);
                    for (p, &n) in oracle_picks.iter_mut().zip(&plan.picks) {
                        *p += u64::from(n);
                    }
                }
                returns[e.task] += e.episode_return;
                counts[e.task] += 1;
                for (p, &n) in picks[e.task].iter_mut().zip(e.picks) {
                    *p += u64::from(n);
                }
            }
        });
        // Copies that began a new episode it will count: plan it.
        for &i in &finished {
            if done[i] < quota[i] && oracle_ok {
                episode_oracle[i] = plan_episode(&env, i, k, plan_told);
                oracle_ok = episode_oracle[i].is_some();
            }
        }
    }
    let per_task: Vec<TaskEval> = tasks
        .tasks()
        .iter()
        .enumerate()
        .map(|(j, task)| {
            let n = counts[j].max(1) as f64;
            let total: u64 = picks[j].iter().sum();
            TaskEval {
                task: task.name.clone(),
                episodes: counts[j],
                mean_return: returns[j] / n,
                picks_per_episode: total as f64 / n,
                distribution: distribution(&picks[j]),
                target_share: one_hot_target(&task.descriptor)
                    .filter(|_| total > 0)
                    .map(|target| picks[j][target] as f64 / total as f64),
                picks: picks[j].clone(),
                oracle_return: oracle_ok.then(|| oracle_sums[j] / n),
            }
        })
        .collect();
    let all: Vec<u64> = (0..k).map(|i| picks.iter().map(|p| p[i]).sum()).collect();
    let n = episodes.max(1) as f64;
    let mean_return = returns.iter().sum::<f64>() / n;
    let oracle = oracle_ok.then(|| {
        let oracle_mean = oracle_sums.iter().sum::<f64>() / n;
        OracleSummary {
            mean_return: oracle_mean,
            distribution: distribution(&oracle_picks),
            fraction: oracle_fraction(mean_return, Some(oracle_mean)),
            told_plan_return: plan_told.then(|| told_sum / n),
        }
    });
    Ok(EvalReport {
        mode,
        episodes: episodes as u64,
        mean_return,
        picks_per_episode: all.iter().sum::<u64>() as f64 / n,
        distribution: distribution(&all),
        picks: all,
        per_task,
        oracle,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{FusedMlp, MlpShape, OptimizerConfig};

    #[test]
    fn evaluation_reports_the_oracle_of_the_same_episodes() {
        // On the paper's world every layout's optimum for (0.6, 0.3, 0.1)
        // is 3.0 (pick all nine): so the oracle's mean is 3, and a random
        // robot's share of it is its return over 3.
        let world = WorldConfig::default();
        let task = mirl_env::Task::new("user", vec![0.6, 0.3, 0.1], vec![0.0; 3], 3).unwrap();
        let tasks = TaskSet::single(task, 3).unwrap();
        let shape = MlpShape { obs_len: world.observation_len(), hidden: vec![8], actions: 5 };
        let mut net = FusedMlp::new(shape, OptimizerConfig::default(), 1).unwrap();
        let report = evaluate(&mut net, &world, &tasks, 4, 40, PolicyMode::Stochastic, 2).unwrap();
        let oracle = report.oracle.expect("nine fruits plan exactly");
        assert!((oracle.mean_return - 3.0).abs() < 1e-6, "{oracle:?}");
        let fraction = oracle.fraction.unwrap();
        assert!((fraction - report.mean_return / oracle.mean_return).abs() < 1e-12);
        assert!(fraction < 0.5, "a random robot is far from the optimum: {fraction}");
        // The optimal plans pick every fruit: a third of each type.
        assert!(oracle.distribution.iter().all(|d| (d - 1.0 / 3.0).abs() < 1e-9));
        assert_eq!(oracle.told_plan_return, None);
    }

    #[test]
    fn the_planner_told_a_guess_is_scored_under_the_true_weights() {
        // Told (0.6, 0.3, 0.1) when the person wants (0.6, 0.3, -0.5): the
        // plan picks all nine, 1.8 + 0.9 - 1.5 = 1.2 an episode
        // under the true weights, against the oracle's 2.7. Told the truth,
        // the planner is the oracle.
        let world = WorldConfig::default();
        let shape = MlpShape { obs_len: world.observation_len(), hidden: vec![8], actions: 5 };
        let net = FusedMlp::new(shape, OptimizerConfig::default(), 1).unwrap();
        let planned = |told: Vec<f32>| {
            let task = mirl_env::Task::new("user", vec![0.6, 0.3, -0.5], told, 3).unwrap();
            let tasks = TaskSet::single(task, 3).unwrap();
            let report = evaluate_with_planner(
                &mut Robot::from(net.clone()),
                &world,
                &tasks,
                4,
                40,
                PolicyMode::Greedy,
                2,
            )
            .unwrap();
            report.oracle.unwrap()
        };
        let wrong = planned(vec![0.6, 0.3, 0.1]);
        assert!((wrong.mean_return - 2.7).abs() < 1e-6, "{wrong:?}");
        assert!((wrong.told_plan_return.unwrap() - 1.2).abs() < 1e-5, "{wrong:?}");
        let right = planned(vec![0.6, 0.3, -0.5]);
        assert!((right.told_plan_return.unwrap() - 2.7).abs() < 1e-5, "{right:?}");
    }
}
