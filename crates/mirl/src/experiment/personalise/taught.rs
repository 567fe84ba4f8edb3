//! A robot taught by a simulated person through a session's own loop,
//! measured in the person's signals and minutes at set checkpoints.
//!
//! [`TaughtRun`] is how every row of the `personalise` study is measured:
//! it builds the [`SessionLearner`] that `mirl teach` and `mirl serve`
//! build (`infer`, `a2c` or `tamer`), and [`simulate`] plays a simulated
//! person into it on a scripted clock, one step every `step_seconds`. An
//! `infer` robot acts, episode by episode, for a w drawn from its
//! posterior (Thompson sampling: it tries what it is unsure of) or for the
//! posterior mean (it exploits its guess), and is evaluated told the
//! posterior mean, beside the exact planner told the same mean (what the
//! inference alone is worth, with no robot in the way). `a2c` and `tamer`
//! robots are told the prior's mean throughout: they know nothing of the
//! person. At each checkpoint the robot is evaluated against the oracle of
//! the person's own w; a checkpoint at which the learner has not changed
//! (nor what the person wants) takes the last evaluation as it is.
//!
//! Every draw of a run (the person, the learner, the episodes, the acting,
//! the evaluation) comes from its run seed through [`Stream`]: the study
//! gives each run a seed of its own.

use std::path::Path;

use mirl_env::{EnvError, Task, TaskSet, WorldConfig};
use serde::Serialize;

use crate::base::metrics::total_variation;
use crate::base::streams::Stream;
use crate::config::Config;
use crate::learn::a2c::LrSchedule;
pub use crate::learn::infer::Exploration;
use crate::learn::learner::Learner;
use crate::learn::stop_estimate::{StopEstimate, StopEstimator};
use crate::learn::train_log::TrainError;
use crate::people::person::{PersonError, PersonSeeds, PersonSpec};
use crate::robot::Robot;
use crate::robot::eval::{PolicyMode, evaluate_with_planner, oracle_fraction};
use crate::session::{SessionError, SessionLearner, SimulatedClock, simulate};

/// Why a taught run stopped.
#[derive(Debug, thiserror::Error)]
pub enum TaughtError {
    /// The session refused a setting or a record.
    #[error(transparent)]
    Session(#[from] SessionError),
    /// An evaluation failed.
    #[error(transparent)]
    Train(#[from] TrainError),
    /// The simulated person could not be made.
    #[error(transparent)]
    Person(#[from] PersonError),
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
    /// What the robot estimated it would reach if teaching stopped here
    /// ([`crate::learn::stop_estimate`]; `infer` only, none when no draw likes anything).
    #[serde(default)]
    pub stop_estimate: Option<StopEstimate>,
}

/// What a run measured: the robot at each signal checkpoint and at each
/// of the minute checkpoints.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Measured {
    /// At the study's checkpoints, in signals (those reached within `max_steps`).
    pub at_signals: Vec<Checkpoint>,
    /// At the study's minutes of the person's time (those reached).
    pub at_minutes: Vec<Checkpoint>,
}

/// The checkpoints of a run still to come, signals and minutes.
#[derive(Debug)]
struct Schedule {
    signals: Vec<u64>,
    minutes: Vec<f64>,
    step_seconds: f64,
    next_signal: usize,
    next_minute: usize,
    /// What was measured so far.
    measured: Measured,
}

impl Schedule {
    /// Checkpoints after `signals` signals and `minutes` of the person's
    /// time, for a person watching a step every `step_seconds`.
    fn new(signals: Vec<u64>, minutes: Vec<f64>, step_seconds: f64) -> Self {
        Self {
            signals,
            minutes,
            step_seconds,
            next_signal: 0,
            next_minute: 0,
            measured: Measured { at_signals: Vec::new(), at_minutes: Vec::new() },
        }
    }

    /// Whether a checkpoint is still to come.
    fn pending(&self) -> bool {
        self.next_signal < self.signals.len() || self.next_minute < self.minutes.len()
    }

    /// Measures (with `measure`) every checkpoint due at `signals` given
    /// and `steps` shown, signal checkpoints first.
    fn due<E>(
        &mut self,
        signals: u64,
        steps: u64,
        mut measure: impl FnMut(u64, u64) -> Result<Checkpoint, E>,
    ) -> Result<(), E> {
        let checkpoints = &self.signals;
        while self.next_signal < checkpoints.len() && checkpoints[self.next_signal] <= signals {
            self.measured.at_signals.push(measure(signals, steps)?);
            self.next_signal += 1;
        }
        let minutes = &self.minutes;
        let watched = steps as f64 * self.step_seconds / 60.0;
        while self.next_minute < minutes.len() && minutes[self.next_minute] <= watched {
            self.measured.at_minutes.push(measure(signals, steps)?);
            self.next_minute += 1;
        }
        Ok(())
    }
}

/// A simulated person `person` with weights `weights` teaching the
/// learner `learner` of a live session, as `mirl teach` would run it: the
/// config's `[session]` with the study's posterior and credit window
/// (`[personalise]`'s `infer` and `credit`, which are `[session]`'s unless
/// the study overrides them), and a constant learning rate (a session has
/// no end to decay to). The robot is evaluated at `[personalise]`'s
/// checkpoints and minutes, over its `eval_episodes`.
#[derive(Debug, Clone, Copy)]
pub struct TaughtRun<'a> {
    /// The robot's config (its world, network and `[session]`) and the
    /// study's settings (`[personalise]`).
    pub config: &'a Config,
    /// The learner the person teaches.
    pub learner: Learner,
    /// What the person wants (until they change their mind).
    pub weights: &'a [f32],
    /// The person (their model, how they err, their pace).
    pub person: &'a PersonSpec,
    /// How an `infer` robot acts while it learns.
    pub exploration: Exploration,
    /// A person who changes their mind: after this many signals they want
    /// these weights instead (the spec's `changes-mind` profile).
    pub change_of_mind: Option<&'a (u64, Vec<f32>)>,
}

impl TaughtRun<'_> {
    /// The robot `robot` (a network or a set robot) taught, at each of the
    /// checkpoints, every draw from the run seed `seed`.
    pub fn checkpoints(&self, robot: impl Into<Robot>, seed: u64) -> Result<Measured, TaughtError> {
        let study = &self.config.personalise;
        let mut config = self.config.clone();
        config.session.credit = study.credit;
        config.session.infer = study.infer;
        config.a2c.lr_schedule = LrSchedule::Constant;
        config.tasks.preferences = self.weights.to_vec();
        let prior = study.infer.prior;
        let k = config.world.fruit_type_count();
        let prior_mean = vec![(prior.low + prior.high) / 2.0; k];
        let toml = config.to_toml();
        let learner_seed = Stream::InferPosterior.seed(seed);
        let path = Path::new("taught");
        let mut session =
            SessionLearner::new(path, config, toml, self.learner, learner_seed, robot.into())?;
        let faults = self.person.faults();
        let seeds = |judge: Stream, faults: Stream| PersonSeeds {
            judge: judge.seed(seed),
            faults: faults.seed(seed),
            judge_moves: false,
        };
        let first = seeds(Stream::InferJudge, Stream::InferFaults);
        let person = self.person.build(self.weights, first)?;
        let clock = SimulatedClock {
            step_seconds: faults.step_seconds,
            max_steps: study.max_steps,
            env_seed: Stream::InferEnv.seed(seed),
            acting_seed: Stream::InferActing.seed(seed),
            keep_records: false,
        };
        // Deep TAMER's robot takes its best action; the others sample.
        let mode = if self.learner == Learner::TAMER {
            PolicyMode::Greedy
        } else {
            PolicyMode::Stochastic
        };
        let (episodes, copies) = (study.eval_episodes, self.config.a2c.copies);
        let world = &self.config.world;
        let mut wants = self.weights.to_vec();
        let step_seconds = faults.step_seconds;
        let mut last = LastEvaluation::default();
        let estimator = StopEstimator::new(world, self.config.session.stop_estimate, seed)
            .map_err(TrainError::from)?;
        // An `infer` robot is told its belief's mean; the others the prior's.
        let mut measure = |learner: &SessionLearner, wants: &[f32], signals, steps| {
            last.get_or(learner.updates(), wants, signals, steps, step_seconds, || {
                let belief = learner.belief();
                let believed = belief.map(|b| b.mean());
                let told: Vec<f32> = believed
                    .as_ref()
                    .map_or_else(|| prior_mean.clone(), |m| m.iter().map(|&v| v as f32).collect());
                let judged = Judged { world, weights: wants, told: &told, mode, episodes, copies };
                let mut robot = learner.robot().cloned();
                let mut c = judged.checkpoint(&mut robot, seed, signals, steps, step_seconds)?;
                if let (Some(b), Some(m)) = (belief, believed) {
                    c.believed = m;
                    c.liked = b.liked();
                    c.stop_estimate = estimator.estimate(b)?;
                }
                Ok::<_, TrainError>(c)
            })
        };
        let mut schedule =
            Schedule::new(study.checkpoints.signals(), study.minutes.clone(), step_seconds);
        schedule.due(0, 0, |g, s| measure(&session, &wants, g, s))?;
        let mut failed = None;
        simulate(&mut session, person, clock, self.exploration, |learner, point| {
            let mut changed = None;
            if let Some((after, new)) = self.change_of_mind
                && point.signal
                && point.signals == *after
            {
                // From now on the person judges by their new weights; the
                // signals already drawn were about the old ones.
                wants.clone_from(new);
                let changed_seeds = seeds(Stream::InferJudgeChanged, Stream::InferFaultsChanged);
                match self.person.build(&wants, changed_seeds) {
                    Ok(person) => changed = Some(person),
                    Err(e) => {
                        failed = Some(TaughtError::from(e));
                        return Ok((false, None));
                    }
                }
            }
            if let Err(e) =
                schedule.due(point.signals, point.steps, |g, s| measure(learner, &wants, g, s))
            {
                failed = Some(e.into());
                return Ok::<_, SessionError>((false, None));
            }
            Ok((schedule.pending(), changed))
        })?;
        match failed {
            Some(e) => Err(e),
            None => Ok(schedule.measured),
        }
    }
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

/// A run's last evaluation and what it was made for: the learner's
/// version (its updates so far: the network and belief change only with
/// them) and what the person wanted. A checkpoint where both are unchanged
/// takes it again instead of evaluating the same robot on the same
/// episodes.
#[derive(Debug, Default)]
struct LastEvaluation {
    last: Option<(u64, Vec<f32>, Checkpoint)>,
}

impl LastEvaluation {
    /// The checkpoint at `signals` and `steps` of the learner at `version`
    /// for a person who wants `wants`: the last evaluation again if it was
    /// of the same, else `evaluate`'s.
    fn get_or<E>(
        &mut self,
        version: u64,
        wants: &[f32],
        signals: u64,
        steps: u64,
        step_seconds: f64,
        evaluate: impl FnOnce() -> Result<Checkpoint, E>,
    ) -> Result<Checkpoint, E> {
        if let Some((v, w, c)) = &self.last
            && *v == version
            && w == wants
        {
            return Ok(c.again(signals, steps, step_seconds));
        }
        let c = evaluate()?;
        self.last = Some((version, wants.to_vec(), c.clone()));
        Ok(c)
    }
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
    /// Evaluation episodes.
    pub episodes: usize,
    /// Environment copies they are played on.
    pub copies: usize,
}

impl Judged<'_> {
    /// The robot over `episodes` episodes (from the evaluation stream of
    /// the run seeded `seed`) against the oracle on the same episodes, as
    /// a checkpoint at `signals` and `steps` (no belief).
    pub fn checkpoint(
        &self,
        robot: &mut Robot,
        seed: u64,
        signals: u64,
        steps: u64,
        step_seconds: f64,
    ) -> Result<Checkpoint, TrainError> {
        let k = self.world.fruit_type_count();
        let tasks = TaskSet::single(person_task(self.weights, self.told.to_vec(), k)?, k)?;
        let report = evaluate_with_planner(
            robot,
            self.world,
            &tasks,
            self.copies.max(1),
            self.episodes,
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
            stop_estimate: None,
        })
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::config::{Checkpoints, PretrainTasks};
    use crate::learn::infer::InferConfig;
    use crate::nn::{FusedMlp, OptimizerConfig};
    use crate::people::person::Preset;

    fn run(w: &[f32], exploration: Exploration) -> Vec<Checkpoint> {
        let infer = InferConfig { particles: 512, ..InferConfig::default() };
        run_with(w, exploration, None, infer, Preset::Ideal)
    }

    /// A 4x4 world of one fruit a type, a network of 16 hidden units, a
    /// robot for any preference.
    pub(crate) fn tiny_config() -> Config {
        let world =
            WorldConfig { width: 4, height: 4, fruits_per_type: 1, ..WorldConfig::default() };
        let mut config = Config { world, ..Config::default() };
        config.a2c.hidden = vec![16];
        config.experiment.pretrain_tasks =
            PretrainTasks::AnyPreference(mirl_env::WeightRange::default());
        config
    }

    fn run_with(
        w: &[f32],
        exploration: Exploration,
        change_of_mind: Option<(u64, Vec<f32>)>,
        infer: InferConfig,
        person: Preset,
    ) -> Vec<Checkpoint> {
        let mut config = tiny_config();
        let net = FusedMlp::new(config.network_shape(), OptimizerConfig::default(), 3).unwrap();
        let study = &mut config.personalise;
        study.infer = infer;
        study.checkpoints = Checkpoints::List(if change_of_mind.is_some() {
            vec![0, 5, 20, 80]
        } else {
            vec![0, 5, 20]
        });
        study.minutes = vec![0.5];
        study.max_steps = 40_000;
        study.eval_episodes = 32;
        config.a2c.copies = 4;
        let person = PersonSpec::Preset(person);
        let run = TaughtRun {
            config: &config,
            learner: Learner::INFER,
            weights: w,
            person: &person,
            exploration,
            change_of_mind: change_of_mind.as_ref(),
        };
        let measured = run.checkpoints(net, 7);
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
        // (What each way of acting tells the robot is tested with the
        // session's loop: a random network acts alike told either.)
    }

    #[test]
    fn a_person_who_changes_their_mind_is_followed_with_forgetting() {
        // Strawberries liked and apples disliked for 20 signals, then the
        // other way round; 60 signals later the posterior has followed.
        let change = Some((20, vec![-0.5, 0.8, 0.3]));
        let infer =
            InferConfig { particles: 1024, forget: 0.05, refresh: 0.05, ..InferConfig::default() };
        let run = run_with(&[0.8, -0.5, 0.3], Exploration::Thompson, change, infer, Preset::Ideal);
        assert_eq!(run.iter().map(|c| c.signals).collect::<Vec<_>>(), [0, 5, 20, 80]);
        let (at_change, last) = (&run[2], &run[3]);
        assert!(at_change.liked[0] > 0.8 && at_change.liked[1] < 0.3, "{:?}", at_change.liked);
        assert!(last.liked[1] > 0.8 && last.liked[0] < 0.3, "{:?}", last.liked);
    }

    #[test]
    fn a_person_who_judges_moves_teaches_by_moves_when_the_learner_reads_them() {
        // Most of a move-judging person's signals are about moves; read
        // (learn_moves), they say which type is the favourite sooner than
        // the picks alone do.
        let w = [0.8, -0.5, 0.3];
        let read = |learn_moves: bool| {
            let infer = InferConfig { particles: 512, learn_moves, ..InferConfig::default() };
            run_with(&w, Exploration::Thompson, None, infer, Preset::JudgesMoves)
        };
        let (moves, picks) = (read(true), read(false));
        let (m, p) = (&moves[1], &picks[1]);
        assert_eq!((m.signals, p.signals), (5, 5));
        let favourite = |c: &Checkpoint| {
            (0..3).max_by(|&a, &b| c.believed[a].total_cmp(&c.believed[b])).unwrap()
        };
        assert_eq!(favourite(m), 0, "after 5 signals, mostly moves: {:?}", m.believed);
        assert!(m.liked[0] > p.liked[0] + 0.1, "{:?} against {:?}", m.liked, p.liked);
    }
}
