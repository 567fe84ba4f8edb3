//! One participant: their session, on a thread of its own.
//!
//! The thread owns the participant's [`LiveSession`] (its log, its learner
//! thread) and is the only code that touches it. Connections hand it what
//! the page sent and receive what to send back; a page that reloads is a
//! new connection to the same thread, so nothing of the session is lost
//! with a socket. Without a connection the robot waits: a dropped page
//! pauses it, and reconnecting goes on from the same frame.
//!
//! In a study the thread also walks the participant through its stages
//! (consent, instructions, session, questionnaire, done): the session, and
//! with it the log, begins only once they agreed and started.

mod inbox;
mod page;
mod status;

pub use status::{Roster, Status, unix_now};

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mirl::session::{LiveSession, Notice, SessionError, SessionOptions, Shown};
use mirl::study::folder::{DelayReport, Spread};
use tokio::sync::mpsc::UnboundedSender;

use super::clock::{PageClock, Stopwatch};
use super::error::ServeError;
use super::protocol::{FromPage, ToPage};
use super::stages;
use mirl::study::design::{
    Condition, DEFAULT_SPEED, Holder, MAX_ANSWER_CHARS, Stage, StatedRecord, Study, StudyProgress,
    balanced, holding,
};

/// What goes to a page's connection.
#[derive(Debug)]
pub enum Outgoing {
    /// A message (JSON text).
    Text(String),
    /// A close frame: the connection ends.
    Close { code: u16, reason: String },
}

/// What a participant's thread is told.
pub enum Inbound {
    /// A page connected; what to send it goes to `out` (dropping it closes
    /// the connection).
    Connected { conn: u64, out: UnboundedSender<Outgoing> },
    /// The page of connection `conn` sent this.
    Message { conn: u64, message: FromPage },
    /// A message of `conn`'s was refused before it got here (too large,
    /// too many, unreadable): tell the page why.
    Refused { conn: u64, why: String },
    /// Connection `conn` closed.
    Disconnected { conn: u64 },
    /// Save the session and stop; answer on `done` when the checkpoint is written.
    Shutdown { done: Sender<Result<(), ServeError>> },
}

/// How the participant's session begins: anew, or from their log.
pub enum Begin {
    /// A new session.
    Start(Box<SessionOptions>),
    /// The log of an earlier run of the server: resumed.
    Resume { log: PathBuf, model: PathBuf, checkpoint: PathBuf },
}

/// How a participant's session is made once they start: for their
/// condition (none without a study), anew or resumed from their log.
pub type Plan = Arc<dyn Fn(Option<usize>) -> Result<(Begin, f64), ServeError> + Send + Sync>;

/// Everything a participant's thread needs.
pub struct Setup {
    pub id: String,
    pub dir: PathBuf,
    pub study: Option<Arc<Study>>,
    /// Every participant, for the balance of conditions.
    pub roster: Arc<Roster>,
    pub plan: Plan,
    pub status: Arc<Mutex<Status>>,
    /// Each condition's fruit types (one entry without a study).
    pub fruit_types: Arc<Vec<Vec<String>>>,
}

/// Runs participant `setup.id` until the server shuts down.
pub fn drive(setup: Setup, inbox: Receiver<Inbound>) {
    let (status, id) = (setup.status.clone(), setup.id.clone());
    let mut driver = match Driver::new(setup) {
        Ok(driver) => driver,
        Err(why) => {
            let why = why.to_string();
            if let Ok(mut status) = status.lock() {
                status.error = Some(why.clone());
            }
            warn!("mirl serve: participant {id}: {why}");
            return refuse_all(&id, &why, &inbox);
        }
    };
    loop {
        match inbox.recv_timeout(driver.wait()) {
            Ok(Inbound::Shutdown { done }) => {
                let _ = done.send(driver.shut_down());
                return;
            }
            Ok(message) => driver.handle(message),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => {
                let _ = driver.shut_down();
                return;
            }
        }
        driver.tick();
        driver.publish();
    }
}

/// A session that could not start: every page is told why.
fn refuse_all(id: &str, why: &str, inbox: &Receiver<Inbound>) {
    let message = ToPage::Error {
        message: format!("your session could not start ({why}); please tell the researcher"),
    };
    let mut pages: Vec<UnboundedSender<Outgoing>> = Vec::new();
    while let Ok(inbound) = inbox.recv() {
        match inbound {
            Inbound::Connected { out, .. } => {
                let _ = out.send(Outgoing::Text(message.to_text()));
                pages.push(out);
            }
            Inbound::Shutdown { done } => {
                let why = why.to_string();
                let _ = done.send(Err(ServeError::NeverStarted { id: id.to_string(), why }));
                return;
            }
            _ => {}
        }
    }
}

struct Connection {
    id: u64,
    out: UnboundedSender<Outgoing>,
    /// Its page's clock, held to the server's.
    clock: PageClock,
    /// Whether the page has drawn the robot (the time limit's clock runs
    /// from then).
    drawn: bool,
}

struct Driver {
    id: String,
    setup: Setup,
    stage: Stage,
    condition: Option<usize>,
    /// Seconds of teaching used (the time limit's count), from
    /// `progress.json` on.
    clock: Stopwatch,
    /// Where the last reconnection put the session's timeline (a credit
    /// window on). A connection that recorded nothing leaves it there, so
    /// the next skips no further.
    skip: Option<f64>,
    /// Whether the session ended at the time limit.
    time_up: bool,
    /// Whether the session ended at `study.stop_at_estimate`.
    learnt_enough: bool,
    saved_progress_at: Instant,
    session: Option<LiveSession>,
    connection: Option<Connection>,
    credit_gap: f64,
    paused: bool,
    /// Steps a second.
    speed: f64,
    /// The frame sent and not yet drawn, and when it was sent.
    in_flight: Option<(u64, ToPage)>,
    sent_at: Instant,
    /// Per frame drawn: seconds from the server sending it to the page's
    /// `shown` arriving (the round trip, drawing included), and from the
    /// page receiving it to drawing it (the display delay, page clock).
    delays: Delays,
    frames: u64,
    next_due: Instant,
    /// Set once a session error stopped it: every message is answered with it.
    broken: Option<String>,
    finished: Option<ToPage>,
}

impl Driver {
    /// The participant where they left off: a session under way resumes
    /// from its log at once (its learner catches up before they return).
    fn new(setup: Setup) -> Result<Self, ServeError> {
        let id = setup.id.clone();
        let progress = match &setup.study {
            Some(_) => StudyProgress::read(&setup.dir)?,
            None => StudyProgress::at(Stage::Session),
        };
        let mut driver = Self {
            id: id.clone(),
            stage: progress.stage,
            condition: progress.condition,
            clock: Stopwatch::new(progress.used_seconds),
            skip: None,
            time_up: false,
            learnt_enough: false,
            saved_progress_at: Instant::now(),
            setup,
            session: None,
            connection: None,
            credit_gap: 0.0,
            paused: false,
            speed: DEFAULT_SPEED,
            in_flight: None,
            sent_at: Instant::now(),
            delays: Delays::default(),
            frames: 0,
            next_due: Instant::now(),
            broken: None,
            finished: None,
        };
        if let (Some(study), Some(c)) = (&driver.setup.study, driver.condition) {
            driver.speed = study.conditions.get(c).map_or(DEFAULT_SPEED, Condition::speed);
        }
        if driver.stage == Stage::Session {
            driver.begin_session()?;
        }
        driver.publish();
        Ok(driver)
    }

    /// Makes (or resumes) the session of the participant's condition.
    fn begin_session(&mut self) -> Result<(), ServeError> {
        let (begin, gap) = (self.setup.plan)(self.condition)?;
        let session = match begin {
            Begin::Start(options) => LiveSession::start(*options),
            Begin::Resume { log, model, checkpoint } => {
                LiveSession::resume(&log, Some(&model), Some(&checkpoint), Duration::ZERO)
            }
        }
        .map_err(|e| ServeError::Start(Box::new(e)))?;
        self.credit_gap = gap;
        self.session = Some(session);
        Ok(())
    }

    /// Seconds of the session the participant has used.
    fn used(&self) -> f64 {
        self.clock.seconds()
    }

    /// Seconds of the time limit left (none without a study).
    fn time_left(&self) -> Option<f64> {
        let study = self.setup.study.as_ref()?;
        Some((study.minutes * 60.0 - self.used()).max(0.0))
    }

    /// Runs the time limit's clock while the robot is on a page (drawn
    /// there), going.
    fn run_clock(&mut self) {
        let running = self.stage == Stage::Session
            && self.session.is_some()
            && self.connection.as_ref().is_some_and(|c| c.drawn)
            && !self.paused
            && self.broken.is_none();
        self.clock.run(running);
    }

    /// What `progress.json` says of them at `stage`.
    fn progress(&self, stage: Stage, used_seconds: f64) -> StudyProgress {
        let condition_name = self.condition_name();
        StudyProgress { stage, condition: self.condition, condition_name, used_seconds }
    }

    /// The name of their condition, once they have one.
    fn condition_name(&self) -> Option<String> {
        self.setup.study.as_ref()?.condition_name(self.condition)
    }

    /// Moves to `stage`, on disk first (a restart finds them there).
    fn enter(&mut self, stage: Stage) -> Result<(), ServeError> {
        if self.setup.study.is_some() {
            let used_seconds = self.used();
            self.progress(stage, used_seconds).write(&self.setup.dir)?;
            self.saved_progress_at = Instant::now();
        }
        self.stage = stage;
        self.send_stage();
        Ok(())
    }

    /// The session's time for page time `t` on the current connection,
    /// held to the server's clock and to the log's order; none when it was
    /// refused (the page is told why, and nothing is recorded).
    fn time(&mut self, t: f64) -> Option<f64> {
        let last = self.session.as_ref().map_or(0.0, LiveSession::elapsed);
        let Some(c) = &mut self.connection else { return Some(last) };
        match c.clock.session_time(t, last) {
            Ok(time) => Some(time),
            Err(refused) => {
                self.send(&ToPage::Error { message: refused });
                None
            }
        }
    }

    /// How long the thread may sleep for want of a message: till the next
    /// frame while teaching, a second on other stages, and 5 s with no page
    /// (an idle participant costs no CPU; the learner's news waits).
    fn wait(&self) -> Duration {
        if self.connection.is_none() {
            Duration::from_secs(5)
        } else if self.stage == Stage::Session && self.session.is_some() {
            self.next_due.saturating_duration_since(Instant::now()).min(Duration::from_millis(50))
        } else {
            Duration::from_secs(1)
        }
    }

    fn fail(&mut self, e: &SessionError) {
        let why = e.to_string();
        warn!("mirl serve: participant {}: {why}", self.id);
        self.send(&ToPage::Error {
            message: format!(
                "the session stopped ({why}); everything up to here is kept: please tell the \
                 researcher"
            ),
        });
        self.broken = Some(why);
    }

    /// Writes `delays.json` beside the log: what the page's timing was.
    fn write_delays(&self) {
        let Some(session) = &self.session else { return };
        let Some(dir) = session.log_path().parent() else { return };
        let report = self.delays.report();
        if let Err(e) = report.write(dir) {
            warn!("mirl serve: participant {}: could not write delays.json: {e}", self.id);
        }
    }

    fn finish(&mut self) -> Result<(), SessionError> {
        self.write_delays();
        self.clock.run(false);
        self.skip = None;
        let Some(session) = self.session.take() else { return Ok(()) };
        let elapsed = session.elapsed();
        let estimate = session.stop_estimate().copied();
        let finished = session.finish(elapsed)?;
        let s = &finished.stats;
        let message = ToPage::Finished {
            steps: s.steps,
            episodes: s.episodes,
            signals: s.signals(),
            time_up: self.time_up,
            learnt_enough: self.learnt_enough,
        };
        if let Ok(mut status) = self.setup.status.lock() {
            status.signals = s.signals();
            status.steps = s.steps;
            status.minutes = self.clock.seconds() / 60.0;
            status.stop_estimate = estimate.or(status.stop_estimate);
        }
        self.send(&message);
        self.finished = Some(message);
        let next = stages::after(Stage::Session, self.setup.study.is_some());
        if let Err(e) = self.enter(next) {
            self.send(&ToPage::Error { message: e.to_string() });
        }
        Ok(())
    }

    /// Shows the next frame when one is due; passes on the learner's news.
    fn tick(&mut self) {
        self.run_clock();
        if self.broken.is_some() {
            return;
        }
        let Some(session) = &mut self.session else { return };
        match session.poll() {
            Ok(notices) => {
                for notice in notices {
                    let text = match notice {
                        Notice::Saved { .. } => continue,
                        Notice::LearnerFailed(e) => {
                            format!("the robot stopped learning ({e}); your signals are still kept")
                        }
                        Notice::SaveFailed(e) => format!("the robot could not be saved: {e}"),
                        Notice::Warning(w) => w,
                    };
                    self.send(&ToPage::Notice { text });
                }
            }
            Err(e) => return self.fail(&e),
        }
        let limit = self.setup.study.as_ref().map(|s| s.minutes * 60.0);
        let used = self.used();
        if limit.is_some() && self.saved_progress_at.elapsed() > Duration::from_secs(10) {
            let progress = self.progress(self.stage, used);
            if let Err(e) = progress.write(&self.setup.dir) {
                warn!("mirl serve: participant {}: {e}", self.id);
            }
            self.saved_progress_at = Instant::now();
        }
        let enough = self.setup.study.as_ref().and_then(|s| s.stop_at_estimate);
        let estimate = self.session.as_ref().and_then(|s| s.stop_estimate());
        self.learnt_enough = enough.zip(estimate).is_some_and(|(level, e)| e.at_least >= level);
        if self.learnt_enough || limit.is_some_and(|limit| used >= limit) {
            self.time_up = !self.learnt_enough;
            // The page shows the estimate that ended it.
            self.send_belief();
            if let Err(e) = self.finish() {
                self.fail(&e);
            }
            return;
        }
        let due = Instant::now() >= self.next_due;
        if self.connection.is_none() || self.paused || self.in_flight.is_some() || !due {
            return;
        }
        if let Err(e) = self.next_frame() {
            self.fail(&e);
        }
    }

    fn next_frame(&mut self) -> Result<(), SessionError> {
        let time_left = self.time_left();
        let Some(session) = &mut self.session else { return Ok(()) };
        let shown = session.prepare()?;
        let (step, picked) = match shown {
            Shown::Episode { .. } => (None, None),
            Shown::Step { index, picked, .. } => (Some(index), picked),
        };
        let world = session.world();
        let agent = world.agent();
        // Counted as the person will see them, the frame's own step included.
        let stats = session.stats_on_screen();
        self.frames += 1;
        let frame = ToPage::Frame {
            frame: self.frames,
            episode: stats.episodes.saturating_sub(1),
            step,
            robot: [agent.x(), agent.y()],
            fruits: world.fruits().map(|(c, k)| [c.x(), c.y(), k as u32]).collect(),
            picked,
            collected: stats.episode_picks.clone(),
            collected_total: stats.picks.clone(),
            signals: stats.signals(),
            time_left,
        };
        self.send(&frame);
        self.in_flight = Some((self.frames, frame));
        self.sent_at = Instant::now();
        Ok(())
    }

    /// Saves the checkpoint (the log is already on disk) and waits for it.
    fn shut_down(&mut self) -> Result<(), ServeError> {
        self.write_delays();
        if self.setup.study.is_some() && self.session.is_some() {
            let used_seconds = self.used();
            let progress = self.progress(self.stage, used_seconds);
            progress.write(&self.setup.dir)?;
        }
        let Some(session) = &mut self.session else { return Ok(()) };
        let elapsed = session.elapsed();
        session.save(elapsed)?;
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            for notice in session.poll()? {
                match notice {
                    Notice::Saved { .. } => {
                        self.send(&ToPage::Notice {
                            text: "the server is stopping: your session is saved".into(),
                        });
                        return Ok(());
                    }
                    Notice::SaveFailed(e) | Notice::LearnerFailed(e) => {
                        return Err(ServeError::Save(e));
                    }
                    Notice::Warning(_) => {}
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Err(ServeError::SaveTimedOut(self.id.clone()))
    }
}

/// The page's timing, frame by frame.
#[derive(Debug, Clone, Default)]
struct Delays {
    round_trip: Vec<f64>,
    display: Vec<f64>,
}

impl Delays {
    fn report(&self) -> DelayReport {
        DelayReport { round_trip: spread(&self.round_trip), display: spread(&self.display) }
    }
}

fn spread(seconds: &[f64]) -> Option<Spread> {
    let (median_ms, p95_ms, max_ms) = super::median_p95_max_ms(seconds)?;
    Some(Spread { frames: seconds.len(), median_ms, p95_ms, max_ms })
}
