//! A live session: the robot, the log, and the learner on its own thread.

mod thread;
mod view;

use thread::{FromLearner, Pending, ToLearner, learn, stop_estimator};

use std::path::{Path, PathBuf};
use std::sync::mpsc::{Receiver, Sender, channel};
use std::thread::JoinHandle;
use std::time::Duration;

use mirl_env::{Env, FruitWorld};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;

use super::counts::SessionStats;
use super::learning::SessionLearner;
use super::replay::logged_model;
use super::{Policy, SessionError};
use crate::base::streams::Stream;
use crate::config::Config;
use crate::learn::infer::{Exploration, Posterior};
use crate::learn::learner::Learner;
use crate::learn::stop_estimate::{StopEstimate, StopEstimator};
use crate::robot::Robot;
use crate::robot::checkpoint::write_atomically;
use crate::session::log::{
    FeedbackLog, Header, LOG_FORMAT, LOG_VERSION, LogWriter, Record, file_sha256, sha256_hex,
};

/// How to start a new session.
#[derive(Debug, Clone)]
pub struct SessionOptions {
    /// The session's config (world, preferences' task, learners, credit window).
    pub config: Config,
    /// `a2c`, `tamer` or `infer`.
    pub learner: Learner,
    /// The pre-trained checkpoint.
    pub model_path: PathBuf,
    /// The feedback log to write (must not exist).
    pub log_path: PathBuf,
    /// Where the personalised checkpoint goes.
    pub checkpoint_path: PathBuf,
    /// Seed of the episodes' layouts.
    pub env_seed: u64,
    /// Seed of the learner (and of the robot's action sampling).
    pub learner_seed: u64,
    /// An artificial delay before the learner handles each record: a test
    /// of the promise that a slow learner never holds up the session.
    pub learner_delay: Duration,
    /// Wait at every step for the learner to have learnt from every record
    /// so far, and act by that policy: a session on a scripted clock (a
    /// simulated person) is then deterministic. Off for a person, whose
    /// screen must never wait (the robot acts by the latest policy the
    /// learner has sent, which depends on the threads' timing).
    pub lockstep: bool,
}

/// What [`LiveSession::advance`] put on screen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Shown {
    /// A new episode's first state.
    Episode {
        /// Its index.
        index: u64,
    },
    /// A step's result.
    Step {
        /// Its index.
        index: u64,
        /// The action.
        action: usize,
        /// The fruit type it picked.
        picked: Option<usize>,
        /// Whether it ended the episode.
        done: bool,
    },
}

/// Something the front end should tell the person.
#[derive(Debug, Clone, PartialEq)]
pub enum Notice {
    /// A checkpoint was written.
    Saved {
        /// Where.
        path: PathBuf,
        /// Its SHA-256.
        sha256: String,
    },
    /// The learner could not go on (the log still records everything).
    LearnerFailed(String),
    /// A checkpoint could not be written.
    SaveFailed(String),
    /// Something read back from the log (a torn last line).
    Warning(String),
}

/// How a finished session ended.
#[derive(Debug, Clone, PartialEq)]
pub struct Finished {
    /// The personalised checkpoint.
    pub checkpoint: PathBuf,
    /// Its SHA-256.
    pub sha256: String,
    /// The feedback log.
    pub log: PathBuf,
    /// What the session showed and received.
    pub stats: SessionStats,
    /// Updates the learner made.
    pub updates: u64,
    /// An `infer` learner's final belief: the posterior mean of w (what the
    /// checkpoint tells the robot) and the probability each type is liked.
    pub belief: Option<(Vec<f64>, Vec<f64>)>,
    /// And what it estimated, at the end, the robot reaches for the person.
    pub stop_estimate: Option<StopEstimate>,
}

/// A session a front end drives: it calls [`LiveSession::advance`] at its
/// pace, [`LiveSession::signal`] on a key press, [`LiveSession::poll`]
/// every frame, [`LiveSession::finish`] at the end. Times are seconds since
/// the front end began (its clock; a test scripts it).
pub struct LiveSession {
    kind: Learner,
    lockstep: bool,
    log: LogWriter,
    world: FruitWorld,
    obs: Vec<f32>,
    policy: Policy,
    rng: Pcg64Mcg,
    /// What an `infer` learner last sent it believes (none for the others).
    belief: Option<Posterior>,
    /// And what it estimated it would reach if teaching stopped then.
    stop_estimate: Option<StopEstimate>,
    exploration: Exploration,
    /// The stream of an `infer` robot's Thompson draws.
    telling: Pcg64Mcg,
    /// What the robot was told it wants this episode (`infer` only).
    told: Option<Vec<f32>>,
    to_learner: Option<Sender<ToLearner>>,
    from_learner: Receiver<FromLearner>,
    thread: Option<JoinHandle<()>>,
    env_seed: u64,
    offset: f64,
    last_time: f64,
    /// Counts what was shown; its counts are the next step's, episode's and save's indices.
    stats: SessionStats,
    checkpoint_path: PathBuf,
    pending_saves: usize,
    learner_failed: Option<String>,
    notices: Vec<Notice>,
    /// What [`LiveSession::prepare`] computed and the person has not yet
    /// been shown: its record waits for the time it is displayed.
    pending: Option<Pending>,
    /// Whether a displayed step (or episode start) is on screen, not yet
    /// ended by [`LiveSession::hidden`].
    on_screen: bool,
}

impl LiveSession {
    /// Starts a new session: writes the log's header, loads the model.
    pub fn start(options: SessionOptions) -> Result<Self, SessionError> {
        let config = &options.config;
        let robot =
            Robot::load(&options.model_path, &config.network_shape(), config.a2c.optimizer)?.robot;
        let config_toml = options.config.to_toml();
        let header = Header {
            format: LOG_FORMAT.into(),
            version: LOG_VERSION,
            model_sha256: file_sha256(&options.model_path)?,
            model_path: options.model_path.display().to_string(),
            config_toml: config_toml.clone(),
            env_seed: options.env_seed,
            learner_seed: options.learner_seed,
            learner: options.learner.name().into(),
        };
        let learner = SessionLearner::new(
            &options.log_path,
            options.config,
            config_toml,
            options.learner,
            options.learner_seed,
            robot,
        )?;
        if let Some(dir) = options.log_path.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)
                .map_err(|reason| SessionError::Folder { path: dir.to_path_buf(), reason })?;
        }
        let log = LogWriter::create(&options.log_path, &header)?;
        let lockstep = options.lockstep;
        let mut session = Self::around(
            log,
            learner,
            options.env_seed,
            0.0,
            options.checkpoint_path,
            0,
            options.learner_delay,
        )?;
        session.lockstep = lockstep;
        Ok(session)
    }

    /// Continues the session of the log at `log_path`: replays it to the
    /// learner's state and the world's, then appends to it. The model is
    /// the header's unless `model_path` is given (its hash must match);
    /// the checkpoint goes where the session last saved it unless
    /// `checkpoint_path` is given.
    pub fn resume(
        log_path: &Path,
        model_path: Option<&Path>,
        checkpoint_path: Option<&Path>,
        learner_delay: Duration,
    ) -> Result<Self, SessionError> {
        let read = FeedbackLog::load(log_path)?;
        let net = logged_model(log_path, &read, model_path)?;
        // Check it replays before touching the file.
        let mut learner = SessionLearner::from_header(log_path, &read.header, net, None)?;
        for record in &read.records {
            learner.feed(record)?;
        }
        let log = LogWriter::reopen(log_path, &read)?;
        let resumes = read.records.iter().filter(|r| matches!(r, Record::Resumed { .. })).count();
        let checkpoint_path = checkpoint_path.map(Path::to_path_buf).unwrap_or_else(|| {
            read.records
                .iter()
                .rev()
                .find_map(|r| match r {
                    Record::Save { path, .. } => Some(PathBuf::from(path)),
                    _ => None,
                })
                .unwrap_or_else(|| log_path.with_extension("safetensors"))
        });
        // The clock goes on past every credit window of the earlier part,
        // so no signal from now on can reach a step from before the break.
        let offset = learner.now() + learner.config().session.credit.max_delay;
        let resumed = Record::Resumed { time: offset };
        learner.feed(&resumed)?;
        let env_seed = read.header.env_seed;
        let mut session = Self::around(
            log,
            learner,
            env_seed,
            offset,
            checkpoint_path,
            resumes as u64 + 1,
            learner_delay,
        )?;
        session.log.append(&resumed)?;
        session.notices.extend(read.warnings.into_iter().map(Notice::Warning));
        Ok(session)
    }

    fn around(
        log: LogWriter,
        learner: SessionLearner,
        env_seed: u64,
        offset: f64,
        checkpoint_path: PathBuf,
        part: u64,
        delay: Duration,
    ) -> Result<Self, SessionError> {
        let kind = learner.kind();
        let world = learner.world().clone();
        let obs = world.observation();
        let policy = learner.policy();
        let rng = Pcg64Mcg::seed_from_u64(Stream::SessionActing(part).seed(learner.learner_seed()));
        let telling =
            Pcg64Mcg::seed_from_u64(Stream::SessionTelling(part).seed(learner.learner_seed()));
        let belief = learner.belief().cloned();
        // One estimator, the learner thread's; a resumed session's belief
        // has signals already, so it estimates at once.
        let estimator = stop_estimator(&learner);
        let stop_estimate = belief
            .as_ref()
            .filter(|b| b.signals() > 0)
            .zip(estimator.as_ref())
            .and_then(|(b, e)| e.estimate(b).ok().flatten());
        let exploration = learner.config().session.exploration;
        let told = belief.as_ref().map(|_| world.task().descriptor.clone());
        let stats = learner.stats().clone();
        let (to_learner, inbox) = channel();
        let (outbox, from_learner) = channel();
        let thread = std::thread::Builder::new()
            .name("mirl-learner".into())
            .spawn(move || learn(learner, estimator, inbox, outbox, delay))
            .ok();
        let learner_failed =
            thread.is_none().then(|| "the learner thread could not be started".to_string());
        Ok(Self {
            kind,
            lockstep: false,
            log,
            world,
            obs,
            policy,
            rng,
            belief,
            stop_estimate,
            exploration,
            telling,
            told,
            to_learner: Some(to_learner),
            from_learner,
            thread,
            env_seed,
            offset,
            last_time: offset,
            stats,
            checkpoint_path,
            pending_saves: 0,
            learner_failed,
            notices: Vec::new(),
            pending: None,
            on_screen: false,
        })
    }

    /// The log's time for front-end time `elapsed`: never before the last
    /// one logged, and refused when not a finite time a log can hold.
    fn time(&mut self, elapsed: f64) -> Result<f64, SessionError> {
        let asked = self.offset + elapsed;
        if !(asked.is_finite() && asked <= super::MAX_SESSION_SECONDS) {
            return Err(SessionError::BadTime(asked));
        }
        let t = asked.max(self.last_time);
        self.last_time = t;
        Ok(t)
    }

    /// Writes a record to the log, then hands it to the learner.
    fn record(&mut self, record: Record) -> Result<(), SessionError> {
        self.log.append(&record)?;
        self.stats.count(&record);
        self.send(ToLearner::Record(record));
        Ok(())
    }

    fn send(&mut self, message: ToLearner) {
        let gone = self.to_learner.as_ref().is_none_or(|tx| tx.send(message).is_err());
        if gone && self.learner_failed.is_none() {
            self.learner_failed = Some("the learner thread has stopped".into());
        }
    }

    /// Shows the next thing: a new episode's first state when the last one
    /// is over (or none began), else the robot's next step; it is recorded
    /// as shown at `elapsed`. A front end that draws at once (the terminal)
    /// calls this; one that learns later when the person saw it calls
    /// [`LiveSession::prepare`] and [`LiveSession::displayed`].
    pub fn advance(&mut self, elapsed: f64) -> Result<Shown, SessionError> {
        let shown = self.prepare()?;
        self.displayed(elapsed)?;
        Ok(shown)
    }

    /// Computes the next frame without recording it: the world moves on,
    /// and its record waits for [`LiveSession::displayed`], so that credit
    /// goes by what the person saw, when they saw it. Asked again before
    /// then, it gives the same frame (a page that reconnects draws it again).
    pub fn prepare(&mut self) -> Result<Shown, SessionError> {
        if let Some(pending) = &self.pending {
            return Ok(pending.shown());
        }
        let pending = if self.world.needs_reset() {
            let index = self.stats.episodes;
            let told = self.tell()?;
            let seed = Stream::SessionEpisode(index).seed(self.env_seed);
            self.world.reset(Some(seed), &mut self.obs)?;
            Pending::Episode { index, layout: self.world.layout(), told }
        } else {
            if self.lockstep {
                self.sync()?;
            }
            let action = self.policy.act(&self.world, &self.obs, &mut self.rng);
            let step = self.world.step(action, &mut self.obs)?;
            // One of the world's five actions.
            let action = action as u8;
            Pending::Step {
                index: self.stats.steps,
                action,
                picked: step.picked,
                done: step.done(),
            }
        };
        let shown = pending.shown();
        self.pending = Some(pending);
        Ok(shown)
    }

    /// Records the prepared frame as displayed at `elapsed` (the front
    /// end's clock, like every time here); false when nothing was waiting.
    pub fn displayed(&mut self, elapsed: f64) -> Result<bool, SessionError> {
        let Some(pending) = self.pending.take() else {
            return Ok(false);
        };
        let time = self.time(elapsed)?;
        self.record(pending.record(time))?;
        self.on_screen = true;
        Ok(true)
    }

    /// Records that the front end stopped showing the robot at `elapsed`
    /// (a page's connection ended): the step on screen leaves it then, so
    /// no later signal is credited to it for the time nobody saw it. Does
    /// nothing when nothing is on screen (hidden already, or not begun).
    pub fn hidden(&mut self, elapsed: f64) -> Result<(), SessionError> {
        if !self.on_screen {
            return Ok(());
        }
        let time = self.time(elapsed)?;
        self.on_screen = false;
        self.record(Record::Hidden { time })
    }

    /// What an `infer` robot is told this episode: a draw from the latest
    /// posterior (Thompson) or its mean. None for the other learners.
    fn tell(&mut self) -> Result<Option<Vec<f32>>, SessionError> {
        if self.kind != Learner::INFER {
            return Ok(None);
        }
        if self.lockstep {
            self.sync()?;
        }
        let Some(belief) = &self.belief else {
            return Ok(None);
        };
        let told = belief.told(self.exploration, &mut self.telling);
        super::tell_world(&mut self.world, &told)?;
        self.told = Some(told.clone());
        Ok(Some(told))
    }

    /// Records the person's approval (`value` > 0) or disapproval: it is
    /// on disk when this returns, so the front end may acknowledge it.
    pub fn signal(&mut self, value: f32, elapsed: f64) -> Result<(), SessionError> {
        let time = self.time(elapsed)?;
        self.record(Record::Signal { value, time })
    }

    /// Asks for the personalised checkpoint as it is now; a
    /// [`Notice::Saved`] from [`LiveSession::poll`] says when it is written.
    pub fn save(&mut self, elapsed: f64) -> Result<(), SessionError> {
        let time = self.time(elapsed)?;
        let path = self.checkpoint_path.clone();
        let index = self.stats.saves;
        let record = Record::Save { index, time, path: path.display().to_string() };
        self.log.append(&record)?;
        self.stats.count(&record);
        self.pending_saves += 1;
        self.send(ToLearner::Save(record, index, path));
        Ok(())
    }

    /// Takes what the learner sent back (new policies, written
    /// checkpoints); returns what the person should be told.
    pub fn poll(&mut self) -> Result<Vec<Notice>, SessionError> {
        while let Ok(message) = self.from_learner.try_recv() {
            self.handle(message)?;
        }
        Ok(std::mem::take(&mut self.notices))
    }

    /// Waits until the learner has handled everything sent so far.
    fn sync(&mut self) -> Result<(), SessionError> {
        self.send(ToLearner::Sync);
        loop {
            match self.from_learner.recv() {
                Ok(FromLearner::Synced) => return Ok(()),
                Ok(message) => self.handle(message)?,
                Err(_) => {
                    return Err(SessionError::LearnerGone(
                        self.learner_failed.clone().unwrap_or_else(|| "it stopped".into()),
                    ));
                }
            }
        }
    }

    fn handle(&mut self, message: FromLearner) -> Result<(), SessionError> {
        match message {
            FromLearner::Synced => {}
            FromLearner::Estimate(estimate) => self.stop_estimate = estimate,
            FromLearner::Policy(policy, belief) => {
                self.policy = *policy;
                if let Some(belief) = belief {
                    self.belief = Some(*belief);
                }
            }
            FromLearner::Saved(index, path, result) => {
                self.pending_saves = self.pending_saves.saturating_sub(1);
                match result {
                    Ok(sha256) => {
                        self.log.append(&Record::Saved { index, sha256: sha256.clone() })?;
                        self.notices.push(Notice::Saved { path, sha256 });
                    }
                    Err(e) => self.notices.push(Notice::SaveFailed(e)),
                }
            }
            FromLearner::Failed(e) => {
                self.learner_failed = Some(e.clone());
                self.notices.push(Notice::LearnerFailed(e));
            }
        }
        Ok(())
    }

    /// Ends the session: records the end, saves the checkpoint, waits for
    /// the learner to finish.
    pub fn finish(mut self, elapsed: f64) -> Result<Finished, SessionError> {
        // A frame computed but never shown still happened: the log keeps it
        // (else the world could not be replayed), at the end's time.
        self.displayed(elapsed)?;
        let time = self.time(elapsed)?;
        self.record(Record::End { time })?;
        self.save(elapsed)?;
        let mut saved = None;
        let mut failure = None;
        while self.pending_saves > 0 {
            let Ok(message) = self.from_learner.recv() else {
                break;
            };
            self.handle(message)?;
            for notice in self.notices.drain(..) {
                match notice {
                    Notice::Saved { path, sha256 } => saved = Some((path, sha256)),
                    Notice::SaveFailed(e) | Notice::LearnerFailed(e) => failure = Some(e),
                    Notice::Warning(_) => {}
                }
            }
        }
        self.to_learner = None;
        if let Some(thread) = self.thread.take() {
            let _ = thread.join();
        }
        // Its last estimate, made once nothing was left to learn from.
        while let Ok(message) = self.from_learner.try_recv() {
            self.handle(message)?;
        }
        let Some((checkpoint, sha256)) = saved else {
            let why = failure
                .or(self.learner_failed.clone())
                .unwrap_or_else(|| "the learner thread stopped".into());
            return Err(SessionError::LearnerGone(format!(
                "the checkpoint was not saved ({why}); every signal is in {}: \
                 `mirl replay {}` rebuilds the checkpoint from it",
                self.log.path().display(),
                self.log.path().display()
            )));
        };
        Ok(Finished {
            checkpoint,
            sha256,
            log: self.log.path().to_path_buf(),
            updates: self.policy.version(),
            stats: self.stats.clone(),
            belief: self.belief.as_ref().map(|b| (b.mean(), b.liked())),
            stop_estimate: self.stop_estimate,
        })
    }
}
