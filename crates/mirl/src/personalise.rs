//! Personalising a robot for any preference by inference, against a
//! simulated person, measured in the person's signals and minutes.
//!
//! The robot was pre-trained for any preference it is told
//! (`pretrain_tasks = { any-preference = .. }`). A simulated person with
//! weights w watches it at their pace, one step every `step_seconds`, and
//! signals as the `binary` teacher does, with their preset's faults. Each
//! signal, once its time has come, is credited over the steps on screen in
//! its window, and the picks among them update the [`Posterior`]. The robot
//! acts, episode by episode, for a w drawn from the posterior (Thompson
//! sampling: it tries what it is unsure of) or for the posterior mean (it
//! exploits its guess). At set numbers of signals the robot told the
//! posterior mean is evaluated against the oracle of the person's own w,
//! and so is the exact planner told the same mean (what the inference
//! alone is worth, with no robot in the way). The belief changes only at a
//! signal that credits a pick, so a checkpoint whose posterior mean is the
//! previous one's takes that evaluation as it is.
//!
//! Every draw of a run (the person, the posterior, the episodes, the
//! acting, the evaluation) comes from its run seed through
//! [`Stream`]: the study gives each run a seed of its own.

use std::collections::VecDeque;

use mirl_env::{Env, EnvError, FruitWorld, Task, TaskSet, WorldConfig};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use crate::credit::CreditWindow;
use crate::eval::{PolicyMode, evaluate_with_planner, oracle_fraction};
pub use crate::infer::Exploration;
use crate::infer::{InferConfig, Posterior, credit_picks};
use crate::metrics::total_variation;
use crate::nn::{ActorCritic, FusedMlp};
use crate::person::{HumanFaults, SimulatedPerson};
use crate::policy::act;
use crate::streams::Stream;
use crate::teacher::{BinaryTeacher, Transition};
use crate::train_log::TrainError;

/// The settings of one run.
#[derive(Debug, Clone, PartialEq)]
pub struct InferOptions {
    /// The posterior.
    pub infer: InferConfig,
    /// Which steps a signal is credited to.
    pub window: CreditWindow,
    /// How the robot acts while it learns.
    pub exploration: Exploration,
    /// Signals after which the robot is evaluated (0: before any).
    pub checkpoints: Vec<u64>,
    /// Minutes of the person's time after which it is evaluated too.
    pub minutes: Vec<f64>,
    /// The most steps the person watches.
    pub max_steps: u64,
    /// Evaluation episodes at each checkpoint.
    pub eval_episodes: usize,
    /// Environment copies of the evaluation.
    pub eval_copies: usize,
    /// A person who changes their mind: after this many signals they want
    /// these weights instead (the spec's `changes-mind` profile).
    pub change_of_mind: Option<(u64, Vec<f32>)>,
}

/// The robot at one checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Checkpoint {
    /// Signals the person had given.
    pub signals: u64,
    /// Steps the person had watched.
    pub steps: u64,
    /// The person's minutes by then.
    pub minutes: f64,
    /// The robot's mean return over the evaluation episodes, under the
    /// person's weights (told the posterior mean; the `a2c` and `tamer`
    /// robots told the prior's mean).
    pub robot_return: f64,
    /// The oracle's mean return over the same episodes (none where one had
    /// too many fruits to plan exactly).
    pub oracle_return: Option<f64>,
    /// The mean return, under the person's weights, of the oracle's plan
    /// for what the robot was told: the inference alone, no robot in the way.
    pub planner_return: Option<f64>,
    /// The share of each type among the fruits it collected.
    pub distribution: Vec<f64>,
    /// The total-variation distance from that to the oracle's picks' shares
    /// (none when either picked nothing).
    pub tv_to_oracle: Option<f64>,
    /// The posterior mean of w.
    pub believed: Vec<f64>,
    /// The posterior probability that each type is liked.
    pub liked: Vec<f64>,
}

/// What a run measured: the robot at each signal checkpoint and at each
/// of the minute checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measured {
    /// At `options.checkpoints` signals (those reached within `max_steps`).
    pub at_signals: Vec<Checkpoint>,
    /// At `options.minutes` of the person's time (those reached).
    pub at_minutes: Vec<Checkpoint>,
}

/// The checkpoints of a run still to come, signals and minutes.
#[derive(Debug)]
pub struct Schedule<'a> {
    options: &'a InferOptions,
    step_seconds: f64,
    next_signal: usize,
    next_minute: usize,
    /// What was measured so far.
    pub measured: Measured,
}

impl<'a> Schedule<'a> {
    /// The schedule of `options` for a person watching a step every `step_seconds`.
    pub fn new(options: &'a InferOptions, step_seconds: f64) -> Self {
        Self {
            options,
            step_seconds,
            next_signal: 0,
            next_minute: 0,
            measured: Measured { at_signals: Vec::new(), at_minutes: Vec::new() },
        }
    }

    /// Whether a checkpoint is still to come.
    pub fn pending(&self) -> bool {
        self.next_signal < self.options.checkpoints.len()
            || self.next_minute < self.options.minutes.len()
    }

    /// Measures (with `measure`) every checkpoint due at `signals` given
    /// and `steps` shown, signal checkpoints first.
    pub fn due<E>(
        &mut self,
        signals: u64,
        steps: u64,
        mut measure: impl FnMut(u64, u64) -> Result<Checkpoint, E>,
    ) -> Result<(), E> {
        let checkpoints = &self.options.checkpoints;
        while self.next_signal < checkpoints.len() && checkpoints[self.next_signal] <= signals {
            self.measured.at_signals.push(measure(signals, steps)?);
            self.next_signal += 1;
        }
        let minutes = &self.options.minutes;
        let watched = steps as f64 * self.step_seconds / 60.0;
        while self.next_minute < minutes.len() && minutes[self.next_minute] <= watched {
            self.measured.at_minutes.push(measure(signals, steps)?);
            self.next_minute += 1;
        }
        Ok(())
    }
}

/// One simulated person teaching `net` by inference, every draw from the
/// run seed `seed`.
pub fn personalise(
    world_config: &WorldConfig,
    net: &mut FusedMlp,
    weights: &[f32],
    faults: HumanFaults,
    options: &InferOptions,
    seed: u64,
) -> Result<Measured, TrainError> {
    let k = world_config.fruit_type_count();
    let step_seconds = faults.step_seconds;
    let reach = options.window.steps_in_reach(step_seconds)? as u64;
    let mut posterior = Posterior::new(options.infer, k, Stream::InferPosterior.seed(seed))?;
    let judge = BinaryTeacher::new(weights, Stream::InferJudge.seed(seed));
    let mut person = SimulatedPerson::new(judge, faults, Stream::InferFaults.seed(seed))?;
    // What the person wants now: `weights`, until they change their mind.
    let mut wants: Vec<f32> = weights.to_vec();
    let mut world = FruitWorld::new(world_config, &person_task(weights, weights.to_vec(), k)?)?;
    let mut obs = vec![0.0; world.observation_len()];
    let env_seed = Stream::InferEnv.seed(seed);
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::InferActing.seed(seed));
    let mut scratch = Vec::new();
    let (mut shown, mut episodes, mut given) = (0u64, 0u64, 0u64);
    // (step, type, the share of it no signal has taken) of the picks a
    // signal may still reach.
    let mut picks: VecDeque<(u64, usize, f64)> = VecDeque::new();
    let mut pending = Vec::new();
    let mut schedule = Schedule::new(options, step_seconds);
    let mut last = LastEvaluation::default();
    let mut measure =
        |given: u64, shown: u64, wants: &[f32], posterior: &Posterior, net: &mut FusedMlp| {
            let mean = posterior.mean();
            last.get_or(mean.clone(), wants, given, shown, step_seconds, || {
                let at = At { seed, signals: given, steps: shown, step_seconds };
                checkpoint(world_config, net, wants, posterior, mean, options, at)
            })
        };
    schedule.due(0, 0, |g, s| measure(g, s, &wants, &posterior, net))?;
    while shown < options.max_steps && schedule.pending() {
        if world.needs_reset() {
            let told: Vec<f32> = match options.exploration {
                Exploration::Thompson => posterior.sample(),
                Exploration::Exploit => posterior.mean().iter().map(|&v| v as f32).collect(),
            };
            world.set_task(&person_task(&wants, told, k)?)?;
            world.reset(Some(Stream::SessionEpisode(episodes).seed(env_seed)), &mut obs)?;
            episodes += 1;
        }
        let (outputs, _) = net.forward(&obs);
        let action = act(outputs, 1.0, &mut rng, &mut scratch);
        let step = world.step(action, &mut obs)?;
        let seen = Transition {
            copy: 0,
            action,
            picked: step.picked,
            env_reward: step.reward,
            moved_to: None,
        };
        if let Some(signal) = person.watch(shown, &seen) {
            pending.push(signal);
        }
        if let Some(kind) = step.picked {
            picks.push_back((shown, kind, 1.0));
        }
        shown += 1;
        let now = shown as f64 * step_seconds;
        let mut due: Vec<_> = pending.iter().copied().filter(|s| s.time <= now).collect();
        pending.retain(|s| s.time > now);
        due.sort_by(|a, b| a.time.total_cmp(&b.time));
        for signal in due {
            let window = options.window.credit_uniform(signal.time, step_seconds, shown);
            let in_window = picks.iter_mut().filter_map(|(step, kind, left)| {
                let c = window.iter().find(|c| c.step == *step)?;
                Some((*kind, c.weight, left))
            });
            let credited = credit_picks(options.infer.credit_once, in_window);
            posterior.observe(signal.value > 0.0, &credited);
            given += 1;
            if let Some((after, new)) = &options.change_of_mind
                && given == *after
            {
                // From now on the person judges by their new weights; the
                // signals already drawn were about the old ones.
                wants.clone_from(new);
                let judge = BinaryTeacher::new(&wants, Stream::InferJudgeChanged.seed(seed));
                person =
                    SimulatedPerson::new(judge, faults, Stream::InferFaultsChanged.seed(seed))?;
            }
            schedule.due(given, shown, |g, s| measure(g, s, &wants, &posterior, net))?;
        }
        schedule.due(given, shown, |g, s| measure(g, s, &wants, &posterior, net))?;
        // Picks no later signal can reach; one that none credited was
        // met with silence (evidence only with a silence model).
        while let Some(&(_, kind, left)) = picks.front().filter(|p| p.0 + reach < shown) {
            if left == 1.0 {
                posterior.observe_silence(kind);
            }
            picks.pop_front();
        }
    }
    Ok(schedule.measured)
}

/// The person's task as the robot is shown it: rewards `weights`, told `descriptor`.
fn person_task(weights: &[f32], descriptor: Vec<f32>, k: usize) -> Result<Task, EnvError> {
    Task::new("person", weights.to_vec(), descriptor, k)
}

impl Checkpoint {
    /// The robot's % of oracle, as a fraction (none unless the oracle's
    /// mean is positive: the one rule for an undefined % everywhere).
    pub fn fraction(&self) -> Option<f64> {
        oracle_fraction(self.robot_return, self.oracle_return)
    }

    /// The planner's (told what the robot was told) % of oracle, likewise.
    pub fn planner_fraction(&self) -> Option<f64> {
        oracle_fraction(self.planner_return?, self.oracle_return)
    }

    /// This evaluation taken again at `signals` and `steps` (the robot and
    /// what it is told unchanged since).
    fn again(&self, signals: u64, steps: u64, step_seconds: f64) -> Checkpoint {
        Checkpoint { signals, steps, minutes: steps as f64 * step_seconds / 60.0, ..self.clone() }
    }
}

/// A run's last evaluation and what it was made for: `K` (the posterior
/// mean the robot was told, or its network's version) and what the person
/// wanted. A checkpoint where both are unchanged takes it again instead of
/// evaluating the same robot on the same episodes.
#[derive(Debug)]
pub struct LastEvaluation<K> {
    last: Option<(K, Vec<f32>, Checkpoint)>,
}

impl<K> Default for LastEvaluation<K> {
    fn default() -> Self {
        Self { last: None }
    }
}

impl<K: PartialEq> LastEvaluation<K> {
    /// The checkpoint at `signals` and `steps` of the robot `key` for a
    /// person who wants `wants`: the last evaluation again if it was of
    /// the same, else `evaluate`'s.
    pub fn get_or<E>(
        &mut self,
        key: K,
        wants: &[f32],
        signals: u64,
        steps: u64,
        step_seconds: f64,
        evaluate: impl FnOnce() -> Result<Checkpoint, E>,
    ) -> Result<Checkpoint, E> {
        if let Some((k, w, c)) = &self.last
            && *k == key
            && w == wants
        {
            return Ok(c.again(signals, steps, step_seconds));
        }
        let c = evaluate()?;
        self.last = Some((key, wants.to_vec(), c.clone()));
        Ok(c)
    }
}

/// Where in a run a checkpoint is: the run seed, the signals given, the
/// steps shown and each step's seconds.
#[derive(Debug, Clone, Copy)]
struct At {
    seed: u64,
    signals: u64,
    steps: u64,
    step_seconds: f64,
}

/// The robot told the posterior mean `believed`, evaluated on the person's
/// own weights.
fn checkpoint(
    world: &WorldConfig,
    net: &mut FusedMlp,
    weights: &[f32],
    posterior: &Posterior,
    believed: Vec<f64>,
    options: &InferOptions,
    at: At,
) -> Result<Checkpoint, TrainError> {
    let told: Vec<f32> = believed.iter().map(|&v| v as f32).collect();
    let judged = Judged { world, weights, told: &told, mode: PolicyMode::Stochastic };
    let mut c = judged.checkpoint(net, options, at.seed, at.signals, at.steps, at.step_seconds)?;
    c.believed = believed;
    c.liked = posterior.liked();
    Ok(c)
}

/// A robot judged on a person's own weights, told `told`.
#[derive(Debug, Clone, Copy)]
pub struct Judged<'a> {
    /// The world.
    pub world: &'a WorldConfig,
    /// The person's weights (the rewards).
    pub weights: &'a [f32],
    /// What the robot is told (its descriptor).
    pub told: &'a [f32],
    /// How it acts.
    pub mode: PolicyMode,
}

impl Judged<'_> {
    /// The robot over `options.eval_episodes` episodes (from the evaluation
    /// stream of the run seeded `seed`) against the oracle on the same
    /// episodes, as a checkpoint at `signals` and `steps` (no belief).
    pub fn checkpoint(
        &self,
        net: &mut FusedMlp,
        options: &InferOptions,
        seed: u64,
        signals: u64,
        steps: u64,
        step_seconds: f64,
    ) -> Result<Checkpoint, TrainError> {
        let k = self.world.fruit_type_count();
        let tasks = TaskSet::single(person_task(self.weights, self.told.to_vec(), k)?, k)?;
        let report = evaluate_with_planner(
            net as &mut dyn ActorCritic,
            self.world,
            &tasks,
            options.eval_copies.max(1),
            options.eval_episodes,
            self.mode,
            Stream::InferEval.seed(seed),
        )?;
        let picked = |d: &[f64]| d.iter().sum::<f64>() > 0.0;
        let tv_to_oracle = report
            .oracle
            .as_ref()
            .filter(|o| picked(&o.distribution) && picked(&report.distribution))
            .map(|o| total_variation(&report.distribution, &o.distribution));
        Ok(Checkpoint {
            signals,
            steps,
            minutes: steps as f64 * step_seconds / 60.0,
            robot_return: report.mean_return,
            oracle_return: report.oracle.as_ref().map(|o| o.mean_return),
            planner_return: report.oracle.as_ref().and_then(|o| o.told_plan_return),
            distribution: report.distribution.clone(),
            tv_to_oracle,
            believed: Vec::new(),
            liked: Vec::new(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{MlpShape, OptimizerConfig};
    use crate::person::Preset;

    fn run(w: &[f32], exploration: Exploration) -> Vec<Checkpoint> {
        run_with(w, exploration, None, InferConfig { particles: 512, ..InferConfig::default() })
    }

    fn run_with(
        w: &[f32],
        exploration: Exploration,
        change_of_mind: Option<(u64, Vec<f32>)>,
        infer: InferConfig,
    ) -> Vec<Checkpoint> {
        let world =
            WorldConfig { width: 4, height: 4, fruits_per_type: 1, ..WorldConfig::default() };
        let shape = MlpShape { obs_len: world.observation_len(), hidden: vec![16], actions: 5 };
        let mut net = FusedMlp::new(shape, OptimizerConfig::default(), 3).unwrap();
        let options = InferOptions {
            infer,
            window: CreditWindow::default(),
            exploration,
            checkpoints: if change_of_mind.is_some() { vec![0, 5, 20, 80] } else { vec![0, 5, 20] },
            minutes: vec![0.5],
            max_steps: 40_000,
            eval_episodes: 32,
            eval_copies: 4,
            change_of_mind,
        };
        let measured = personalise(&world, &mut net, w, Preset::Ideal.faults(), &options, 7);
        let Measured { at_signals, at_minutes } = measured.unwrap();
        // Half a minute at 4 steps a second: 120 steps.
        assert_eq!(at_minutes.len(), 1);
        assert_eq!(at_minutes[0].steps, 120);
        assert!(at_signals.iter().all(|c| c.distribution.len() == 3));
        at_signals
    }

    #[test]
    fn a_run_reports_each_checkpoint_and_repeats_bit_for_bit() {
        let w = [0.8, -0.5, 0.3];
        let a = run(&w, Exploration::Thompson);
        assert_eq!(a.iter().map(|c| c.signals).collect::<Vec<_>>(), [0, 5, 20]);
        assert!(a.windows(2).all(|p| p[0].steps <= p[1].steps && p[0].minutes <= p[1].minutes));
        assert!(a.iter().all(|c| c.fraction().is_some() && c.believed.len() == 3));
        // Even a random robot's picks teach the posterior what is liked.
        let last = a.last().unwrap();
        assert!(last.liked[0] > 0.8 && last.liked[1] < 0.3, "{:?}", last.liked);
        assert_eq!(a, run(&w, Exploration::Thompson));
        assert_ne!(a, run(&w, Exploration::Exploit));
    }

    #[test]
    fn a_person_who_changes_their_mind_is_followed_with_forgetting() {
        // Strawberries liked and apples disliked for 20 signals, then the
        // other way round; 60 signals later the posterior has followed.
        let change = Some((20, vec![-0.5, 0.8, 0.3]));
        let infer =
            InferConfig { particles: 1024, forget: 0.05, refresh: 0.05, ..InferConfig::default() };
        let run = run_with(&[0.8, -0.5, 0.3], Exploration::Thompson, change, infer);
        assert_eq!(run.iter().map(|c| c.signals).collect::<Vec<_>>(), [0, 5, 20, 80]);
        let (at_change, last) = (&run[2], &run[3]);
        assert!(at_change.liked[0] > 0.8 && at_change.liked[1] < 0.3, "{:?}", at_change.liked);
        assert!(last.liked[1] > 0.8 && last.liked[0] < 0.3, "{:?}", last.liked);
    }
}
