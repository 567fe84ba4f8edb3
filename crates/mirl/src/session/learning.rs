//! The learning of a session as a function of its records alone.

use std::collections::VecDeque;
use std::path::{Path, PathBuf};

use mirl_env::{Env, FruitWorld};

use super::counts::SessionStats;
use super::rules::{self, Rule, ShownStep};
use super::{Policy, SessionError};
use crate::config::{Config, SessionConfig};
use crate::learn::a2c::LrSchedule;
use crate::learn::infer::Posterior;
use crate::learn::learner::Learner;
use crate::learn::rollout::HeldStep;
use crate::nn::FusedMlp;
use crate::people::credit::CreditWindow;
use crate::robot::checkpoint::{self, CheckpointMeta};
use crate::robot::set_robot::SetRobot;
use crate::robot::{Robot, RobotRef};
use crate::session::log::{Header, LOG_VERSION, Record};

/// Feeds a session's records, in order, to its learner.
///
/// Each record is checked against the world it replays (indices, a step's
/// pick, time order), so a log that does not describe what this mirl would
/// do is refused, naming the line. Updates happen at points fixed by the
/// records: `a2c` learns from `n_steps` steps as soon as their credit is
/// final (`max_delay` after their display ended, or at the session's end)
/// and the next step's value is known; `tamer` takes a regression step on
/// each signal's credited steps when it arrives and one on a replay
/// minibatch every `replay_every` steps shown; `infer` updates its
/// posterior over w with each signal whose window credits a pick, and
/// each episode shows the robot told what its record says (`told`).
pub struct SessionLearner {
    path: PathBuf,
    config: Config,
    config_toml: String,
    /// The learner it runs.
    kind: Learner,
    learner_seed: u64,
    world: FruitWorld,
    obs: Vec<f32>,
    window: CreditWindow,
    shown: VecDeque<ShownStep>,
    rule: Box<dyn Rule>,
    now: f64,
    ended: bool,
    records: usize,
    updates: u64,
    stats: SessionStats,
}

impl SessionLearner {
    /// A learner for a new session of `config` (its TOML is `config_toml`)
    /// starting from the pre-trained `robot` (a network or a set robot).
    /// `path` names the log in errors.
    pub fn new(
        path: &Path,
        config: Config,
        config_toml: String,
        kind: Learner,
        learner_seed: u64,
        robot: impl Into<Robot>,
    ) -> Result<Self, SessionError> {
        let robot = robot.into();
        Self::with_rules(path, config, config_toml, kind, learner_seed, robot, LOG_VERSION)
    }

    /// A learner that follows the rules of log format `version` (see
    /// [`LOG_VERSION`]): the config is read as that version wrote it.
    fn with_rules(
        path: &Path,
        config: Config,
        config_toml: String,
        kind: Learner,
        learner_seed: u64,
        robot: Robot,
        version: u32,
    ) -> Result<Self, SessionError> {
        fits(&config, robot.as_ref())?;
        let rule = rules::for_learner(kind, &config, robot, learner_seed, version)?;
        fits(&config, rule.robot())?;
        Self::around(path, config, config_toml, kind, learner_seed, rule)
    }

    fn around(
        path: &Path,
        config: Config,
        config_toml: String,
        kind: Learner,
        learner_seed: u64,
        rule: Box<dyn Rule>,
    ) -> Result<Self, SessionError> {
        let task = config.tasks.personalisation(&config.world)?;
        let world = FruitWorld::new(&config.world, &task)?;
        let obs = vec![0.0; world.observation_len()];
        Ok(Self {
            path: path.to_path_buf(),
            window: config.session.credit,
            stats: SessionStats::new(config.world.fruit_type_count()),
            config,
            config_toml,
            kind,
            learner_seed,
            world,
            obs,
            shown: VecDeque::new(),
            rule,
            now: 0.0,
            ended: false,
            records: 0,
            updates: 0,
        })
    }

    /// A learner for the session a log's header describes, with its learner
    /// or `learner` instead.
    pub fn from_header(
        path: &Path,
        header: &Header,
        robot: impl Into<Robot>,
        learner: Option<Learner>,
    ) -> Result<Self, SessionError> {
        let robot = robot.into();
        let config = logged_config(path, header)?;
        let kind = match learner {
            Some(kind) => kind,
            None => header.learner.parse()?,
        };
        let toml = header.config_toml.clone();
        Self::with_rules(path, config, toml, kind, header.learner_seed, robot, header.version)
    }

    fn inconsistent(&self, problem: String) -> SessionError {
        // Line 1 is the header; the first record is line 2.
        SessionError::Inconsistent { path: self.path.clone(), line: self.records + 1, problem }
    }

    /// Feeds one record; returns whether the network changed.
    pub fn feed(&mut self, record: &Record) -> Result<bool, SessionError> {
        self.records += 1;
        let before_break = self.now;
        if let Some(time) = record.time() {
            if !time.is_finite() || time < self.now {
                return Err(self.inconsistent(format!(
                    "its time {time} is before the previous record's ({})",
                    self.now
                )));
            }
            self.now = time;
        }
        let before = self.updates;
        match record {
            Record::Episode { index, time, layout, told } => {
                if *index != self.stats.episodes {
                    return Err(self.inconsistent(format!(
                        "episode {index} where episode {} comes next",
                        self.stats.episodes
                    )));
                }
                if !self.world.needs_reset() {
                    return Err(self.inconsistent(format!(
                        "episode {index} begins while episode {} is still running",
                        self.stats.episodes.saturating_sub(1)
                    )));
                }
                self.end_display(*time);
                self.tell(told.as_deref())?;
                self.world
                    .reset_to(layout, &mut self.obs)
                    .map_err(|e| self.inconsistent(e.to_string()))?;
            }
            Record::Step { index, action, time, picked } => {
                self.step(*index, *action, *time, *picked)?;
            }
            Record::Signal { value, time } => {
                if !value.is_finite() {
                    return Err(self.inconsistent(format!("the signal's value is {value}")));
                }
                self.signal(*value, *time);
            }
            Record::Resumed { .. } => {
                // The last step shown before the break left the screen with
                // the last record before it (a crash leaves no `End`), not
                // when the session came back. A finished session may be
                // continued: later steps wait for their credit again.
                self.end_display(before_break);
                self.ended = false;
            }
            Record::Hidden { time } => self.end_display(*time),
            Record::End { time } => {
                self.end_display(*time);
                self.ended = true;
            }
            Record::Save { .. } | Record::Saved { .. } => {}
        }
        self.stats.count(record);
        self.release();
        Ok(self.updates != before)
    }

    /// Sets what the robot was told it wants this episode, when the record
    /// says (an `infer` session's do): the observation the robot saw. The
    /// other learners' episodes keep the task's descriptor.
    fn tell(&mut self, told: Option<&[f32]>) -> Result<(), SessionError> {
        let Some(told) = told else {
            return Ok(());
        };
        super::tell_world(&mut self.world, told)
            .map_err(|e| self.inconsistent(format!("its `told`: {e}")))
    }

    fn end_display(&mut self, time: f64) {
        if let Some(last) = self.shown.back_mut()
            && last.shown_until.is_none()
        {
            last.shown_until = Some(time);
        }
    }

    fn step(
        &mut self,
        index: u64,
        action: u8,
        time: f64,
        picked: Option<usize>,
    ) -> Result<(), SessionError> {
        if index != self.stats.steps {
            return Err(self
                .inconsistent(format!("step {index} where step {} comes next", self.stats.steps)));
        }
        if self.world.needs_reset() {
            return Err(self.inconsistent(format!("step {index} comes with no episode running")));
        }
        self.end_display(time);
        let mut held = HeldStep::new(1, self.obs.len());
        held.observations.copy_from_slice(&self.obs);
        held.actions[0] = action;
        held.values[0] = self.rule.value(&self.obs);
        let from = self.world.agent();
        // What a move went toward, for a rule that reads it: the fruits
        // before the step.
        let fruits: Vec<(mirl_env::Cell, usize)> = if picked.is_none() && self.rule.reads_moves() {
            self.world.fruits().collect()
        } else {
            Vec::new()
        };
        let step = self
            .world
            .step(usize::from(action), &mut self.obs)
            .map_err(|e| self.inconsistent(e.to_string()))?;
        let to = self.world.agent();
        let toward = if to != from && !fruits.is_empty() {
            crate::learn::infer::toward_types(
                self.world.config().fruit_type_count(),
                fruits,
                from,
                to,
            )
        } else {
            Vec::new()
        };
        if step.picked != picked {
            return Err(self.inconsistent(format!(
                "step {index} picked {:?} here, but {picked:?} in the session",
                step.picked
            )));
        }
        held.dones[0] = step.done();
        self.updates += self.rule.stepped(index, &mut held, &self.obs, step.truncated);
        self.shown.push_back(ShownStep {
            index,
            held,
            picked,
            credited: 0.0,
            unjudged: 1.0,
            toward,
            shown_at: time,
            shown_until: None,
        });
        Ok(())
    }

    fn signal(&mut self, value: f32, time: f64) {
        let credits = self.window.credit_intervals(
            time,
            self.shown.iter().map(|s| (s.index, s.shown_at, s.shown_until.unwrap_or(time))),
        );
        self.updates += self.rule.signal(value, &credits, &mut self.shown);
    }

    /// Marks the steps whose credit is final and learns from them.
    fn release(&mut self) {
        let (now, ended, window) = (self.now, self.ended, self.window);
        let is_final =
            |s: &ShownStep| s.shown_until.is_some_and(|u| ended || now >= window.closes_at(u));
        self.updates += self.rule.release(&mut self.shown, &is_final, self.stats.steps);
    }

    /// The robot as it is now.
    pub fn robot(&self) -> RobotRef<'_> {
        self.rule.robot()
    }

    /// The network as it is now, for a network robot.
    pub fn network(&self) -> Option<&FusedMlp> {
        self.robot().network()
    }

    /// What an `infer` learner believes the person likes; none for the others.
    pub fn belief(&self) -> Option<&Posterior> {
        self.rule.belief()
    }

    /// How the robot acts now.
    pub fn policy(&self) -> Policy {
        Policy::new(self.robot().cloned(), self.rule.temperature(), self.updates)
    }

    /// The personalised checkpoint's bytes (the same state, the same
    /// bytes): a network checkpoint, or a set robot's file, with the
    /// posterior mean as the preference it is to be told (`infer`).
    pub fn checkpoint_bytes(&self, path: &Path) -> Result<Vec<u8>, SessionError> {
        // The posterior mean: what the personalised robot is to be told.
        let preference =
            self.belief().map(|belief| belief.mean().iter().map(|&w| w as f32).collect());
        let net = match self.robot() {
            RobotRef::Network(net) => net,
            RobotRef::Set(robot) => {
                let personalised = SetRobot {
                    // The log's config, as it wrote it: the world it served.
                    config_toml: self.config_toml.clone(),
                    preference,
                    ..robot.clone()
                };
                return Ok(personalised.to_bytes(path)?);
            }
        };
        let phase = format!("teach-{}", self.kind_name());
        let meta = CheckpointMeta {
            shape: net.shape().clone(),
            // The log's config, as it wrote it.
            config_toml: self.config_toml.clone(),
            preference,
            ..self.config.checkpoint_meta(phase, self.stats.steps, self.learner_seed)
        };
        Ok(checkpoint::to_bytes(path, net, &meta)?)
    }

    /// `a2c`, `tamer`, `infer`, or the name of a learner registered.
    pub fn kind_name(&self) -> &str {
        self.kind.name()
    }

    /// The learner it runs.
    pub fn kind(&self) -> Learner {
        self.kind
    }

    /// The world as the records left it.
    pub fn world(&self) -> &FruitWorld {
        &self.world
    }

    /// The session's config.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// The time of the last record.
    pub fn now(&self) -> f64 {
        self.now
    }

    /// Updates of the network so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// What the records showed.
    pub fn stats(&self) -> &SessionStats {
        &self.stats
    }

    /// The seed of the learner.
    pub fn learner_seed(&self) -> u64 {
        self.learner_seed
    }
}

/// Refuses a network whose shape is not the one `config` asks for (a set
/// robot fits any world).
fn fits(config: &Config, robot: RobotRef) -> Result<(), SessionError> {
    let RobotRef::Network(net) = robot else {
        return Ok(());
    };
    let expected = config.network_shape();
    if *net.shape() == expected {
        return Ok(());
    }
    Err(SessionError::ShapeMismatch {
        found: format!("{:?}", net.shape()),
        expected: format!("{expected:?}"),
    })
}

/// The config a log's session ran with, read by its format version's
/// rules: a version-1 log kept the credit window and Deep TAMER's settings
/// under `[teachers]`, and ran a `linear` learning-rate schedule as
/// constant (a session has no end to decay to); a log before version 4
/// credited every pick in a window by its window credit alone
/// (`credit_once = false`). So each replays as it ran.
pub fn logged_config(path: &Path, header: &Header) -> Result<Config, SessionError> {
    let mut config = Config::from_toml(&header.config_toml, path)?;
    if header.version <= 3 {
        config.session.infer.credit_once = false;
    }
    if header.version == 1 {
        let t = &config.teachers;
        config.session =
            SessionConfig { credit: t.credit, tamer: t.tamer.clone(), ..SessionConfig::default() };
        config.a2c.lr_schedule = LrSchedule::Constant;
    }
    Ok(config)
}

#[cfg(test)]
mod tests {
    use super::*;
    use mirl_env::{Cell, Layout};

    fn learner() -> SessionLearner {
        let config = Config::default();
        let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 1).unwrap();
        let toml = config.to_toml();
        SessionLearner::new(Path::new("t.jsonl"), config, toml, Learner::A2C, 2, net).unwrap()
    }

    fn ready(l: &SessionLearner) -> Vec<bool> {
        l.shown.iter().map(|s| s.held.ready[0]).collect()
    }

    #[test]
    fn credit_becomes_final_only_when_no_signal_can_reach_it() {
        let mut l = learner();
        let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(5, 5), 0)] };
        l.feed(&Record::Episode { index: 0, time: 0.0, layout, told: None }).unwrap();
        for i in 0..3u64 {
            let time = 0.25 * (i + 1) as f64;
            l.feed(&Record::Step { index: i, action: 1, time, picked: None }).unwrap();
        }
        // Step 0 was shown 0.25..0.5 s: final at 4.5 s, not before.
        l.feed(&Record::Signal { value: 1.0, time: 4.49 }).unwrap();
        assert_eq!(ready(&l), [false, false, false]);
        l.feed(&Record::Signal { value: 1.0, time: 4.5 }).unwrap();
        assert_eq!(ready(&l), [true, false, false]);
        // The end makes everything final; the last step's display ends there.
        l.feed(&Record::End { time: 4.6 }).unwrap();
        assert_eq!(ready(&l), [true, true, true]);
        // Continuing a finished session: new steps wait for their window again.
        l.feed(&Record::Resumed { time: 8.6 }).unwrap();
        l.feed(&Record::Step { index: 3, action: 1, time: 8.7, picked: None }).unwrap();
        l.feed(&Record::Step { index: 4, action: 1, time: 8.9, picked: None }).unwrap();
        assert_eq!(ready(&l), [true, true, true, false, false]);
        let before = l.shown[3].credited;
        l.feed(&Record::Signal { value: -1.0, time: 9.2 }).unwrap();
        assert!(l.shown[3].credited < before, "the signal reached the step after the restart");
    }

    #[test]
    fn a_page_that_dropped_ends_the_display_of_the_step_it_showed() {
        // Issue 23: a pick shown at 10.0 s, the page reloads at 10.2 s, the
        // next frame is drawn at 14.5 s and a signal comes at 15.5 s
        // (window 11.5..15.3 s). Kept on screen until 14.5 s, the pick took
        // 3.0 / 3.8 = 79 % of that signal; closed at 10.2 s, none of it.
        let credit = |hidden: bool| {
            let mut l = learner();
            let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(5, 5), 0)] };
            l.feed(&Record::Episode { index: 0, time: 9.75, layout, told: None }).unwrap();
            l.feed(&Record::Step { index: 0, action: 1, time: 10.0, picked: None }).unwrap();
            if hidden {
                l.feed(&Record::Hidden { time: 10.2 }).unwrap();
            }
            l.feed(&Record::Step { index: 1, action: 1, time: 14.5, picked: None }).unwrap();
            l.feed(&Record::Signal { value: 1.0, time: 15.5 }).unwrap();
            (l.shown[0].credited, l.shown[1].credited)
        };
        let (before_reload, after) = credit(false);
        assert!((before_reload - 3.0 / 3.8).abs() < 1e-9, "{before_reload}");
        assert!((after - 0.8 / 3.8).abs() < 1e-9, "{after}");
        let (before_reload, after_hidden) = credit(true);
        assert_eq!((before_reload, after_hidden), (0.0, after));
    }

    #[test]
    fn a_crash_closes_the_last_step_at_the_last_record_before_it() {
        // Steps shown at 0.25, 0.5, 0.75 s; the session dies with no `End`
        // and is resumed at 0.75 + 4 s (past every window of the first part).
        let mut l = learner();
        let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(5, 5), 0)] };
        l.feed(&Record::Episode { index: 0, time: 0.0, layout, told: None }).unwrap();
        for i in 0..3u64 {
            let time = 0.25 * (i + 1) as f64;
            l.feed(&Record::Step { index: i, action: 1, time, picked: None }).unwrap();
        }
        l.feed(&Record::Resumed { time: 4.75 }).unwrap();
        // Step 2 left the screen at 0.75 s, so its credit was final at 4.75 s.
        assert_eq!(ready(&l), [true, true, true]);
        // A signal 0.5 s after the resume (window 1.25..5.05 s) is about
        // nothing from before the break. Kept open until 4.75 s, step 2
        // took 3.5 / 3.8 = 92 % of it.
        l.feed(&Record::Signal { value: 1.0, time: 5.25 }).unwrap();
        assert_eq!(l.shown[2].credited, 0.0);
    }

    #[test]
    fn a_version_1_log_reads_its_session_settings_from_teachers() {
        // Version 1 kept the window under [teachers] and had no [session].
        let mut config = Config::default();
        config.teachers.credit = CreditWindow { min_delay: 0.1, max_delay: 2.0 };
        config.teachers.tamer.temperature = 0.25;
        config.a2c.lr_schedule = LrSchedule::Linear;
        let mut table: toml::Table = config.to_toml().parse().unwrap();
        table.remove("session");
        let header = Header {
            format: crate::session::log::LOG_FORMAT.into(),
            version: 1,
            model_sha256: String::new(),
            model_path: String::new(),
            config_toml: toml::to_string(&table).unwrap(),
            env_seed: 0,
            learner_seed: 0,
            learner: "a2c".into(),
        };
        let read = logged_config(Path::new("old.jsonl"), &header).unwrap();
        assert_eq!(read.session.credit, config.teachers.credit);
        assert_eq!(read.session.tamer.temperature, 0.25);
        // It ran constant (a session has no budget to decay over): so it replays.
        assert_eq!(read.a2c.lr_schedule, LrSchedule::Constant);
        // A new session refuses `linear` outright.
        let net = FusedMlp::new(config.network_shape(), config.a2c.optimizer, 1).unwrap();
        let toml = config.to_toml();
        let refused = SessionLearner::new(Path::new("n.jsonl"), config, toml, Learner::A2C, 2, net);
        assert!(matches!(refused, Err(SessionError::LinearSchedule)));
    }
}
