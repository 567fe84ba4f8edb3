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

use std::path::PathBuf;
use std::sync::mpsc::{Receiver, RecvTimeoutError, Sender};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use mirl::session::{LiveSession, Notice, SessionError, SessionOptions, Shown};
use mirl::study::folder::{DelayReport, Spread};
use tokio::sync::mpsc::UnboundedSender;

use super::clock::{PageClock, Stopwatch};
use super::error::ServeError;
use super::protocol::{FromPage, OUT_OF_ORDER_TOLERANCE, StatedForm, ToPage};
use super::stages;
use super::study::{
    DEFAULT_SPEED, Holder, Stage, Stated, StatedRecord, Study, StudyProgress, balanced, holding,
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

/// What the researcher's page shows of a participant, kept current by
/// their thread; at the server's start, read from their folder.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Status {
    pub stage: Option<Stage>,
    pub condition: Option<String>,
    pub connected: bool,
    pub signals: u64,
    pub steps: u64,
    /// Minutes of teaching so far (the time limit's count).
    pub minutes: f64,
    /// When they were last active (a page of theirs connected), Unix
    /// seconds; at the start, their log's last change.
    pub last_active: Option<u64>,
    /// What went wrong with their session, if anything did.
    pub error: Option<String>,
    /// An `infer` robot's latest stop estimate: what it would reach if
    /// teaching stopped now (none before its first, or for the others).
    pub stop_estimate: Option<mirl::learn::stop_estimate::StopEstimate>,
    /// Their questionnaire's answers, once sent.
    pub answers: Option<std::collections::BTreeMap<String, String>>,
    /// How much they said they like each fruit type, once they did.
    pub stated: Option<StatedRecord>,
    /// Their condition's index (for the balance).
    #[serde(skip)]
    pub condition_index: Option<usize>,
    /// When a page of theirs was last connected (the server's start for
    /// one not seen since).
    #[serde(skip)]
    pub last_seen: Option<Instant>,
}

/// Seconds since the Unix epoch, now.
pub fn unix_now() -> u64 {
    std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_secs())
}

impl Status {
    /// What a participant's folder says of them: their progress, their
    /// log's counts and their answers (a restarted server shows them at
    /// once, not when they come back). A file that does not read is named
    /// in `error`.
    pub fn from_folder(
        dir: &std::path::Path,
        progress: &StudyProgress,
        study: Option<&Study>,
    ) -> Self {
        let mut status = Status {
            stage: Some(progress.stage),
            condition_index: progress.condition,
            condition: study.and_then(|s| s.condition_name(progress.condition)),
            minutes: progress.used_seconds / 60.0,
            ..Status::default()
        };
        let log = dir.join("feedback.jsonl");
        if log.exists() {
            match mirl::session::log::FeedbackLog::load(&log) {
                Ok(read) => {
                    let mut stats = mirl::session::SessionStats::default();
                    read.records.iter().for_each(|r| stats.count(r));
                    (status.signals, status.steps) = (stats.signals(), stats.steps);
                }
                Err(e) => status.error = Some(format!("the log does not read: {e}")),
            }
            status.last_active = std::fs::metadata(&log)
                .and_then(|m| m.modified())
                .ok()
                .and_then(|t| t.duration_since(std::time::UNIX_EPOCH).ok())
                .map(|d| d.as_secs());
        }
        let answers = dir.join("answers.json");
        if let Ok(text) = std::fs::read_to_string(&answers) {
            match serde_json::from_str(&text) {
                Ok(read) => status.answers = Some(read),
                Err(e) => status.error = Some(format!("{} does not read: {e}", answers.display())),
            }
        }
        match StatedRecord::read(dir) {
            Ok(stated) => status.stated = stated,
            Err(e) => status.error = Some(e.to_string()),
        }
        status
    }

    /// How the balance sees them (none before they have a condition).
    pub fn holder(&self) -> Option<Holder> {
        Some(Holder {
            condition: self.condition_index?,
            stage: self.stage?,
            away: (!self.connected).then(|| self.last_seen.map_or(Duration::MAX, |t| t.elapsed())),
        })
    }
}

/// Every participant's status, and the lock under which one consents at a
/// time (each sees the others' conditions as they are).
pub struct Roster {
    pub statuses: Vec<Arc<Mutex<Status>>>,
    pub consenting: Mutex<()>,
}

impl Roster {
    /// Participants per condition who hold a place in the balance now.
    pub fn holding(&self, study: &Study) -> Vec<usize> {
        let holders: Vec<Holder> =
            self.statuses.iter().filter_map(|s| s.lock().ok().and_then(|s| s.holder())).collect();
        let drop_after = Duration::from_secs_f64(study.drop_after_minutes * 60.0);
        holding(&holders, study.conditions.len(), drop_after)
    }

    /// Participants per condition who were given it, dropped out or not.
    pub fn assigned(&self, conditions: usize) -> Vec<usize> {
        let mut counts = vec![0; conditions];
        for s in &self.statuses {
            if let Some(c) = s.lock().ok().and_then(|s| s.condition_index)
                && let Some(n) = counts.get_mut(c)
            {
                *n += 1;
            }
        }
        counts
    }
}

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
            driver.speed =
                study.conditions.get(c).map_or(DEFAULT_SPEED, super::study::Condition::speed);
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

    fn send_stage(&self) {
        let Some(study) = &self.setup.study else { return };
        let limit = study.minutes * 60.0;
        self.send(&ToPage::Stage {
            stage: self.stage,
            title: study.title.clone(),
            consent: (self.stage == Stage::Consent).then(|| study.consent.clone()),
            instructions: (self.stage == Stage::Instructions).then(|| study.instructions.clone()),
            questions: if self.stage == Stage::Questionnaire {
                study.questions.clone()
            } else {
                Vec::new()
            },
            stated: self.stated_form(study),
            limit_seconds: Some(limit),
            remaining_seconds: self.time_left(),
            max_answer_chars: super::study::MAX_ANSWER_CHARS,
            max_answers_bytes: super::protocol::answers_limit(study, &self.setup.fruit_types),
            time_up: self.time_up,
            learnt_enough: self.learnt_enough,
        });
    }

    /// Their condition's fruit types (none before they have one).
    fn fruit_types(&self) -> Option<&[String]> {
        self.setup.fruit_types.get(self.condition?).map(Vec::as_slice)
    }

    /// The stated-preference question, at the stages that ask it (the
    /// instructions and the questionnaire) when the study does.
    fn stated_form(&self, study: &Study) -> Option<StatedForm> {
        let stated = study.stated.as_ref()?;
        if !matches!(self.stage, Stage::Instructions | Stage::Questionnaire) {
            return None;
        }
        let fruit_types = self.fruit_types()?.to_vec();
        Some(StatedForm {
            text: stated.text.clone(),
            colours: (0..fruit_types.len()).map(css_colour).collect(),
            fruit_types,
            labels: stated.scale.iter().map(|p| p.label.clone()).collect(),
        })
    }

    /// Checks the stated preferences a start (`after` false) or the
    /// answers (`after` true) carried and keeps them in `stated.json`
    /// before anything else moves on; false when they were refused or
    /// could not be kept (the page is told why, and the stage stays).
    fn keep_stated(
        &mut self,
        stated: Option<&std::collections::BTreeMap<String, String>>,
        after: bool,
    ) -> bool {
        let Some(study) = self.setup.study.clone() else { return true };
        let types = self.fruit_types().map(<[String]>::to_vec).unwrap_or_default();
        let weights = match study.check_stated(&types, stated) {
            Ok(None) => return true,
            Ok(Some(weights)) => weights,
            Err(e) => {
                self.send(&ToPage::Error { message: e.to_string() });
                return false;
            }
        };
        let labels =
            types.iter().map(|t| stated.and_then(|s| s.get(t)).cloned().unwrap_or_default());
        let given = Stated { labels: labels.collect(), weights };
        let mut record = match StatedRecord::read(&self.setup.dir) {
            Ok(Some(record)) if record.fruit_types == types => record,
            Ok(_) => StatedRecord { fruit_types: types, before: None, after: None },
            Err(e) => {
                self.send(&ToPage::Error {
                    message: format!("your answers could not be saved: {e}"),
                });
                return false;
            }
        };
        if after {
            record.after = Some(given);
        } else {
            record.before = Some(given);
        }
        if let Err(e) = record.write(&self.setup.dir) {
            self.send(&ToPage::Error { message: format!("your answers could not be saved: {e}") });
            return false;
        }
        if let Ok(mut status) = self.setup.status.lock() {
            status.stated = Some(record);
        }
        true
    }

    /// Tells the researcher's page where this participant is.
    fn publish(&self) {
        let Ok(mut status) = self.setup.status.lock() else { return };
        status.stage = Some(self.stage);
        status.condition = self.condition_name();
        status.connected = self.connection.is_some();
        status.condition_index = self.condition;
        if status.connected {
            status.last_seen = Some(Instant::now());
            status.last_active = Some(unix_now());
        }
        if let Some(why) = &self.broken {
            status.error = Some(why.clone());
        }
        if let Some(session) = &self.session {
            status.signals = session.stats().signals();
            status.steps = session.stats().steps;
            status.minutes = self.used() / 60.0;
            status.stop_estimate = session.stop_estimate().copied().or(status.stop_estimate);
        }
    }

    fn send(&self, message: &ToPage) {
        if let Some(c) = &self.connection {
            let _ = c.out.send(Outgoing::Text(message.to_text()));
        }
    }

    fn send_to(&self, conn: u64, message: &ToPage) {
        if let Some(c) = self.connection.as_ref().filter(|c| c.id == conn) {
            let _ = c.out.send(Outgoing::Text(message.to_text()));
        }
    }

    /// The session's time for page time `t` on the current connection,
    /// held to the server's clock and to the log's order; none when it was
    /// refused (the page is told why, and nothing is recorded).
    fn time(&mut self, t: f64) -> Option<f64> {
        let last = self.session.as_ref().map_or(0.0, LiveSession::elapsed);
        let Some(c) = &mut self.connection else { return Some(last) };
        let refused = match c.clock.held(t) {
            Ok(time) if time >= last - OUT_OF_ORDER_TOLERANCE => return Some(time),
            Ok(time) => format!(
                "a time of {t:.3} s on the page's clock comes {:.3} s before the last one \
                 recorded: times go forward, so it was not recorded",
                last - time
            ),
            Err(why) => why,
        };
        self.send(&ToPage::Error { message: refused });
        None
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

    fn handle(&mut self, inbound: Inbound) {
        match inbound {
            Inbound::Connected { conn, out } => self.connected(conn, out),
            Inbound::Disconnected { conn } => {
                if let Some(c) = self.connection.take_if(|c| c.id == conn) {
                    // The page stopped showing the robot now: the step on
                    // its screen leaves it (no credit through the gap).
                    let now = c.clock.now();
                    if let (Some(session), Some(now)) = (&mut self.session, now)
                        && let Err(e) = session.hidden(now)
                    {
                        self.fail(&e);
                    }
                }
            }
            Inbound::Refused { conn, why } => self.send_to(conn, &ToPage::Error { message: why }),
            Inbound::Message { conn, message } => {
                if self.connection.as_ref().is_some_and(|c| c.id == conn)
                    && let Err(e) = self.message(message)
                {
                    self.fail(&e);
                }
            }
            Inbound::Shutdown { .. } => {}
        }
    }

    fn connected(&mut self, conn: u64, out: UnboundedSender<Outgoing>) {
        // A later connection replaces an earlier one (the page reloaded, or
        // opened twice: the newest wins, the older one hears no more).
        // Its timeline goes on a credit window later (no signal of the new
        // page reaches a step of the old), once: a connection that recorded
        // nothing leaves the timeline where the last skip put it.
        let elapsed = self.session.as_ref().map_or(0.0, LiveSession::elapsed);
        let base = match self.skip {
            Some(to) if elapsed < to => to,
            _ => {
                let gap = if self.session.is_some() { self.credit_gap } else { 0.0 };
                self.skip = self.session.is_some().then_some(elapsed + gap);
                elapsed + gap
            }
        };
        let connection = Connection { id: conn, out, clock: PageClock::new(base), drawn: false };
        if let Some(old) = self.connection.replace(connection) {
            // The older page is told, then closed (dropping its sender).
            let message = "This study is now open in another tab or window, so this page has \
                           stopped. Go on there, or reload this page to go on here."
                .to_string();
            let _ = old.out.send(Outgoing::Text(ToPage::Replaced { message }.to_text()));
        }
        if let Some(finished) = &self.finished {
            self.send(finished);
            self.send_stage();
            return;
        }
        if let Some(why) = &self.broken {
            let message = format!("the session stopped ({why}); please tell the researcher");
            self.send(&ToPage::Error { message });
            return;
        }
        self.send_stage();
        self.send_welcome();
    }

    /// The world's fixed parts and the frame on its way, in the session stage.
    fn send_welcome(&self) {
        let Some(session) = self.session.as_ref().filter(|_| self.stage == Stage::Session) else {
            return;
        };
        let world = session.world();
        let config = world.config();
        let walls = config.walls.iter().map(|c| [c.x(), c.y()]).collect();
        self.send(&ToPage::Welcome {
            participant: self.id.clone(),
            learner: session.learner().name().to_string(),
            width: config.width,
            height: config.height,
            walls,
            fruit_types: config.fruit_types.clone(),
            colours: (0..config.fruit_types.len()).map(css_colour).collect(),
            speed: self.speed,
            paused: self.paused,
        });
        self.send_belief();
        // The frame that was on its way is drawn again, under the same id.
        if let Some((_, frame)) = &self.in_flight {
            self.send(frame);
        }
    }

    fn message(&mut self, message: FromPage) -> Result<(), SessionError> {
        if self.broken.is_some() {
            let message = "this session is over; nothing more is recorded".to_string();
            self.send(&ToPage::Error { message });
            return Ok(());
        }
        if let Err(words) = stages::admits(self.stage, self.session.is_some(), &message) {
            self.send(&ToPage::Error { message: words.to_string() });
            return Ok(());
        }
        match message {
            FromPage::Consent { agree } => self.consent(agree),
            FromPage::Start { stated } => {
                if !self.keep_stated(stated.as_ref(), false) {
                    return Ok(());
                }
                if let Err(e) =
                    self.begin_session().and_then(|()| self.enter(stages::after(self.stage, true)))
                {
                    self.send(&ToPage::Error { message: e.to_string() });
                } else {
                    // The session's timeline starts with the first time the page gives.
                    let base = self.session.as_ref().map_or(0.0, LiveSession::elapsed);
                    if let Some(c) = &mut self.connection {
                        c.clock = PageClock::new(base);
                    }
                    self.send_welcome();
                }
            }
            FromPage::Answers { answers, stated } => self.answers(&answers, stated.as_ref()),
            FromPage::Hello { t } => {
                if let Err(message) = self.connection.as_mut().map_or(Ok(0.0), |c| c.clock.held(t))
                {
                    self.send(&ToPage::Error { message });
                }
            }
            FromPage::Shown { frame, t, received } => {
                if self.in_flight.as_ref().is_some_and(|(id, _)| *id == frame) {
                    let Some(time) = self.time(t) else { return Ok(()) };
                    self.delays.round_trip.push(self.sent_at.elapsed().as_secs_f64());
                    if let Some(r) = received {
                        self.delays.display.push((t - r).max(0.0));
                    }
                    if let Some(session) = &mut self.session {
                        session.displayed(time)?;
                    }
                    self.in_flight = None;
                    if let Some(c) = &mut self.connection {
                        c.drawn = true;
                    }
                    self.next_due = Instant::now() + Duration::from_secs_f64(1.0 / self.speed);
                    self.send_belief();
                }
            }
            FromPage::Signal { value, t } => {
                let Some(time) = self.time(t) else { return Ok(()) };
                if let Some(session) = &mut self.session {
                    session.signal(f32::from(value), time)?;
                    // On disk now: the page may count it as kept.
                    let signal = session.stats().signals();
                    self.send(&ToPage::Ack { signal });
                }
            }
            FromPage::Speed { steps_per_second } => {
                self.speed = steps_per_second;
                self.send_state();
            }
            FromPage::Pause { paused } => {
                self.paused = paused;
                self.run_clock();
                self.send_state();
            }
            FromPage::Finish => self.finish()?,
        }
        Ok(())
    }

    fn send_state(&self) {
        let (speed, paused, time_left) = (self.speed, self.paused, self.time_left());
        self.send(&ToPage::State { speed, paused, time_left });
    }

    fn consent(&mut self, agree: bool) {
        if !agree {
            self.send(&ToPage::Notice {
                text: "You did not agree, so nothing is recorded. You can close this page.".into(),
            });
            return;
        }
        let Some(study) = self.setup.study.clone() else { return };
        let roster = self.setup.roster.clone();
        // One at a time, each seeing the conditions the others hold.
        let Ok(_turn) = roster.consenting.lock() else { return };
        let condition = balanced(&roster.holding(&study));
        self.condition = Some(condition);
        if let Some(c) = study.conditions.get(condition) {
            self.speed = c.speed();
        }
        match self.enter(stages::after(Stage::Consent, true)) {
            Ok(()) => self.publish(),
            Err(e) => {
                self.condition = None;
                self.send(&ToPage::Error { message: e.to_string() });
            }
        }
    }

    fn answers(
        &mut self,
        answers: &std::collections::BTreeMap<String, String>,
        stated: Option<&std::collections::BTreeMap<String, String>>,
    ) {
        let Some(study) = self.setup.study.clone() else { return };
        if let Err(e) = study.check_answers(answers) {
            self.send(&ToPage::Error { message: e.to_string() });
            return;
        }
        if !self.keep_stated(stated, true) {
            return;
        }
        let text = serde_json::to_string_pretty(answers).unwrap_or_default();
        let path = self.setup.dir.join("answers.json");
        if let Err(e) = mirl::robot::checkpoint::write_atomically(&path, text.as_bytes()) {
            self.send(&ToPage::Error { message: format!("your answers could not be saved: {e}") });
            return;
        }
        if let Ok(mut status) = self.setup.status.lock() {
            status.answers = Some(answers.clone());
        }
        if let Err(e) = self.enter(stages::after(Stage::Questionnaire, true)) {
            self.send(&ToPage::Error { message: e.to_string() });
        }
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

    fn send_belief(&self) {
        let Some(session) = &self.session else { return };
        // A study that asks what they like keeps the robot's guess from them.
        let stated = self.setup.study.as_ref().and_then(|s| s.stated.as_ref());
        if stated.is_some_and(|s| !s.show_belief) {
            return;
        }
        if let Some(belief) = session.belief() {
            let told = session.told().map(<[f32]>::to_vec);
            let estimate = session.stop_estimate().copied();
            self.send(&ToPage::Belief {
                liked: belief.liked(),
                mean: belief.mean(),
                told,
                estimate,
            });
        }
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

/// The terminal's palette as CSS colours.
fn css_colour(kind: usize) -> String {
    match mirl_env::render::colour_number(kind) {
        1 => "#e0443e",
        2 => "#3fae4a",
        3 => "#e8c31c",
        4 => "#3b6fe0",
        5 => "#c04fd0",
        6 => "#2fb8c8",
        _ => "#dddddd",
    }
    .to_string()
}
