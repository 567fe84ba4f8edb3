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
use tokio::sync::mpsc::UnboundedSender;

use super::protocol::{DEFAULT_PACE, FromPage, ToPage};
use super::study::{Holder, Progress, Stage, Study, balanced, holding};

/// What a participant's thread is told.
pub enum Inbound {
    /// A page connected; what to send it goes to `out`.
    Connected { conn: u64, out: UnboundedSender<String> },
    /// The page of connection `conn` sent this.
    Message { conn: u64, message: FromPage },
    /// A message of `conn`'s was refused before it got here (too large,
    /// too many, unreadable): tell the page why.
    Refused { conn: u64, why: String },
    /// Connection `conn` closed.
    Disconnected { conn: u64 },
    /// Save the session and stop; answer on `done` when the checkpoint is written.
    Shutdown { done: Sender<Result<(), String>> },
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
pub type Plan = Arc<dyn Fn(Option<usize>) -> Result<(Begin, f64), String> + Send + Sync>;

/// What the researcher's page shows of a participant, kept current by
/// their thread.
#[derive(Debug, Clone, Default, serde::Serialize)]
pub struct Status {
    pub stage: Option<Stage>,
    pub condition: Option<String>,
    pub connected: bool,
    pub signals: u64,
    pub steps: u64,
    /// Minutes of the session so far (the page's clock).
    pub minutes: f64,
    /// Their condition's index (for the balance).
    #[serde(skip)]
    pub condition_index: Option<usize>,
    /// When a page of theirs was last connected (the server's start for
    /// one not seen since).
    #[serde(skip)]
    pub last_seen: Option<Instant>,
}

impl Status {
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
}

/// Runs participant `setup.id` until the server shuts down.
pub fn drive(setup: Setup, inbox: Receiver<Inbound>) {
    let mut driver = match Driver::new(setup) {
        Ok(driver) => driver,
        Err((id, why)) => {
            eprintln!("mirl serve: participant {id}: {why}");
            return refuse_all(&id, &why, &inbox);
        }
    };
    loop {
        let wait = driver.time_to_next().min(Duration::from_millis(50));
        match inbox.recv_timeout(wait) {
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
    let mut pages: Vec<UnboundedSender<String>> = Vec::new();
    while let Ok(inbound) = inbox.recv() {
        match inbound {
            Inbound::Connected { out, .. } => {
                let _ = out.send(message.to_text());
                pages.push(out);
            }
            Inbound::Shutdown { done } => {
                let _ = done.send(Err(format!("participant {id}: {why}")));
                return;
            }
            _ => {}
        }
    }
}

struct Connection {
    id: u64,
    out: UnboundedSender<String>,
    /// The session's time (the front end's clock) this connection's page
    /// time `page_zero` maps to.
    base: f64,
    page_zero: Option<f64>,
    /// The latest page time the page sent, and when it arrived: where the
    /// page's clock stood when its connection ended.
    last_heard: Option<(f64, Instant)>,
}

impl Connection {
    /// The session time of the page's clock now, from the last time it sent.
    fn now(&self) -> Option<f64> {
        let (t, at) = self.last_heard?;
        let zero = self.page_zero.unwrap_or(t);
        Some(self.base + (t - zero).max(0.0) + at.elapsed().as_secs_f64())
    }
}

struct Driver {
    id: String,
    setup: Setup,
    stage: Stage,
    condition: Option<usize>,
    /// Session seconds used before this thread began (from `progress.json`).
    used_before: f64,
    /// Seconds the session's timeline skipped at reconnections (the credit
    /// gap) and then went past: not the participant's time.
    gaps: f64,
    /// The last reconnection's skip: the time it put the timeline at, and
    /// the seconds skipped. Counted in `gaps` only once something was
    /// recorded after it; a connection that recorded nothing leaves the
    /// timeline there, so the next skips no further.
    skip: Option<(f64, f64)>,
    saved_progress_at: Instant,
    session: Option<LiveSession>,
    connection: Option<Connection>,
    credit_gap: f64,
    paused: bool,
    pace: f64,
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
    fn new(setup: Setup) -> Result<Self, (String, String)> {
        let id = setup.id.clone();
        let progress = match &setup.study {
            Some(_) => Progress::read(&setup.dir).map_err(|e| (id.clone(), e))?,
            None => Progress { stage: Stage::Session, condition: None, used_seconds: 0.0 },
        };
        let mut driver = Self {
            id: id.clone(),
            stage: progress.stage,
            condition: progress.condition,
            used_before: progress.used_seconds,
            gaps: 0.0,
            skip: None,
            saved_progress_at: Instant::now(),
            setup,
            session: None,
            connection: None,
            credit_gap: 0.0,
            paused: false,
            pace: DEFAULT_PACE,
            in_flight: None,
            sent_at: Instant::now(),
            delays: Delays::default(),
            frames: 0,
            next_due: Instant::now(),
            broken: None,
            finished: None,
        };
        if let (Some(study), Some(c)) = (&driver.setup.study, driver.condition) {
            driver.pace = study.conditions.get(c).map_or(DEFAULT_PACE, |c| c.pace);
        }
        if driver.stage == Stage::Session {
            driver.begin_session().map_err(|e| (id, e))?;
        }
        driver.publish();
        Ok(driver)
    }

    /// Makes (or resumes) the session of the participant's condition.
    fn begin_session(&mut self) -> Result<(), String> {
        let (begin, gap) = (self.setup.plan)(self.condition)?;
        let session = match begin {
            Begin::Start(options) => LiveSession::start(*options),
            Begin::Resume { log, model, checkpoint } => {
                LiveSession::resume(&log, Some(&model), Some(&checkpoint), Duration::ZERO)
            }
        }
        .map_err(|e| format!("the session could not start: {e}"))?;
        self.credit_gap = gap;
        self.session = Some(session);
        Ok(())
    }

    /// Seconds of the session the participant has used.
    fn used(&self) -> f64 {
        let now = self.session.as_ref().map_or(0.0, LiveSession::elapsed);
        let skipped = match self.skip {
            Some((to, gap)) if now >= to => gap,
            _ => 0.0,
        };
        self.used_before + (now - self.gaps - skipped).max(0.0)
    }

    /// Moves to `stage`, on disk first (a restart finds them there).
    fn enter(&mut self, stage: Stage) -> Result<(), String> {
        if self.setup.study.is_some() {
            let used_seconds = self.used();
            Progress { stage, condition: self.condition, used_seconds }.write(&self.setup.dir)?;
            self.saved_progress_at = Instant::now();
        }
        self.stage = stage;
        self.send_stage();
        Ok(())
    }

    fn send_stage(&self) {
        let Some(study) = &self.setup.study else { return };
        let limit = study.minutes * 60.0;
        let used = self.used();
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
            limit_seconds: Some(limit),
            remaining_seconds: Some((limit - used).max(0.0)),
        });
    }

    /// Tells the researcher's page where this participant is.
    fn publish(&self) {
        let Ok(mut status) = self.setup.status.lock() else { return };
        status.stage = Some(self.stage);
        status.condition = self
            .condition
            .and_then(|c| self.setup.study.as_ref().and_then(|s| s.conditions.get(c)))
            .map(|c| c.name.clone());
        status.connected = self.connection.is_some();
        status.condition_index = self.condition;
        if status.connected {
            status.last_seen = Some(Instant::now());
        }
        if let Some(session) = &self.session {
            status.signals = session.stats().signals();
            status.steps = session.stats().steps;
            status.minutes = self.used() / 60.0;
        }
    }

    fn send(&self, message: &ToPage) {
        if let Some(c) = &self.connection {
            let _ = c.out.send(message.to_text());
        }
    }

    fn send_to(&self, conn: u64, message: &ToPage) {
        if let Some(c) = self.connection.as_ref().filter(|c| c.id == conn) {
            let _ = c.out.send(message.to_text());
        }
    }

    /// The session's time for page time `t` on the current connection.
    fn time(&mut self, t: f64) -> f64 {
        match &mut self.connection {
            Some(c) => {
                let zero = *c.page_zero.get_or_insert(t);
                c.last_heard = Some((t, Instant::now()));
                c.base + (t - zero).max(0.0)
            }
            None => self.session.as_ref().map_or(0.0, LiveSession::elapsed),
        }
    }

    fn time_to_next(&self) -> Duration {
        self.next_due.saturating_duration_since(Instant::now())
    }

    fn fail(&mut self, e: &SessionError) {
        let why = e.to_string();
        eprintln!("mirl serve: participant {}: {why}", self.id);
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
                    let now = c.now();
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

    fn connected(&mut self, conn: u64, out: UnboundedSender<String>) {
        // A later connection replaces an earlier one (the page reloaded, or
        // opened twice: the newest wins, the older one hears no more).
        // Its timeline goes on a credit window later (no signal of the new
        // page reaches a step of the old), once: a connection that recorded
        // nothing leaves the timeline where the last skip put it.
        let elapsed = self.session.as_ref().map_or(0.0, LiveSession::elapsed);
        let base = match self.skip {
            Some((to, _)) if elapsed < to => to,
            skip => {
                if let Some((_, gap)) = skip {
                    // The timeline went past the last skip: it is spent.
                    self.gaps += gap;
                }
                let gap = if self.session.is_some() { self.credit_gap } else { 0.0 };
                self.skip = self.session.is_some().then_some((elapsed + gap, gap));
                elapsed + self.credit_gap
            }
        };
        let connection = Connection { id: conn, out, base, page_zero: None, last_heard: None };
        self.connection = Some(connection);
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
            pace: self.pace,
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
        let wrong_stage = |what: &str, stage: Stage| ToPage::Error {
            message: format!("{what} is not possible now (the study is at {stage:?})"),
        };
        match (&message, self.stage) {
            (FromPage::Hello { .. }, _) => {}
            (FromPage::Consent { .. }, Stage::Consent)
            | (FromPage::Start, Stage::Instructions)
            | (FromPage::Answers { .. }, Stage::Questionnaire) => {}
            (FromPage::Consent { .. } | FromPage::Start | FromPage::Answers { .. }, stage) => {
                self.send(&wrong_stage("that", stage));
                return Ok(());
            }
            (_, Stage::Session) if self.session.is_some() => {}
            (_, stage) => {
                self.send(&wrong_stage("teaching", stage));
                return Ok(());
            }
        }
        match message {
            FromPage::Consent { agree } => self.consent(agree),
            FromPage::Start => {
                if let Err(e) = self.begin_session().and_then(|()| self.enter(Stage::Session)) {
                    self.send(&ToPage::Error { message: e });
                } else {
                    // The session's timeline starts with the first time the page gives.
                    let base = self.session.as_ref().map_or(0.0, LiveSession::elapsed);
                    if let Some(c) = &mut self.connection {
                        (c.base, c.page_zero) = (base, None);
                    }
                    self.send_welcome();
                }
            }
            FromPage::Answers { answers } => self.answers(&answers),
            FromPage::Hello { t } => {
                if let Some(c) = &mut self.connection {
                    c.page_zero.get_or_insert(t);
                    c.last_heard = Some((t, Instant::now()));
                }
            }
            FromPage::Shown { frame, t, received } => {
                if self.in_flight.as_ref().is_some_and(|(id, _)| *id == frame) {
                    self.delays.round_trip.push(self.sent_at.elapsed().as_secs_f64());
                    if let Some(r) = received {
                        self.delays.display.push((t - r).max(0.0));
                    }
                    let time = self.time(t);
                    if let Some(session) = &mut self.session {
                        session.displayed(time)?;
                    }
                    self.in_flight = None;
                    self.next_due = Instant::now() + Duration::from_secs_f64(self.pace);
                    self.send_belief();
                }
            }
            FromPage::Signal { value, t } => {
                let time = self.time(t);
                if let Some(session) = &mut self.session {
                    session.signal(f32::from(value), time)?;
                    // On disk now: the page may count it as kept.
                    let signal = session.stats().signals();
                    self.send(&ToPage::Ack { signal });
                }
            }
            FromPage::Pace { seconds } => {
                self.pace = seconds;
                self.send(&ToPage::State { pace: self.pace, paused: self.paused });
            }
            FromPage::Pause { paused } => {
                self.paused = paused;
                self.send(&ToPage::State { pace: self.pace, paused: self.paused });
            }
            FromPage::Finish => self.finish()?,
        }
        Ok(())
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
            self.pace = c.pace;
        }
        match self.enter(Stage::Instructions) {
            Ok(()) => self.publish(),
            Err(e) => {
                self.condition = None;
                self.send(&ToPage::Error { message: e });
            }
        }
    }

    fn answers(&mut self, answers: &std::collections::BTreeMap<String, String>) {
        let Some(study) = self.setup.study.clone() else { return };
        if let Err(e) = study.check_answers(answers) {
            self.send(&ToPage::Error { message: e });
            return;
        }
        let text = serde_json::to_string_pretty(answers).unwrap_or_default();
        let path = self.setup.dir.join("answers.json");
        if let Err(e) = mirl::checkpoint::write_atomically(&path, text.as_bytes()) {
            self.send(&ToPage::Error { message: format!("your answers could not be saved: {e}") });
            return;
        }
        if let Err(e) = self.enter(Stage::Done) {
            self.send(&ToPage::Error { message: e });
        }
    }

    /// Writes `delays.json` beside the log: what the page's timing was.
    fn write_delays(&self) {
        let Some(session) = &self.session else { return };
        let Some(dir) = session.log_path().parent() else { return };
        let report = self.delays.report();
        let text = serde_json::to_string_pretty(&report).unwrap_or_default();
        if let Err(e) =
            mirl::checkpoint::write_atomically(&dir.join("delays.json"), text.as_bytes())
        {
            eprintln!("mirl serve: participant {}: could not write delays.json: {e}", self.id);
        }
    }

    fn finish(&mut self) -> Result<(), SessionError> {
        self.write_delays();
        // The time used is the session's: keep it once the session is gone.
        (self.used_before, self.gaps, self.skip) = (self.used(), 0.0, None);
        let Some(session) = self.session.take() else { return Ok(()) };
        let elapsed = session.elapsed();
        let finished = session.finish(elapsed)?;
        let s = &finished.stats;
        let message =
            ToPage::Finished { steps: s.steps, episodes: s.episodes, signals: s.signals() };
        if let Ok(mut status) = self.setup.status.lock() {
            status.signals = s.signals();
            status.steps = s.steps;
        }
        self.send(&message);
        self.finished = Some(message);
        let next = if self.setup.study.is_some() { Stage::Questionnaire } else { Stage::Done };
        if let Err(e) = self.enter(next) {
            self.send(&ToPage::Error { message: e });
        }
        Ok(())
    }

    fn send_belief(&self) {
        let Some(session) = &self.session else { return };
        if let Some(belief) = session.belief() {
            let told = session.told().map(<[f32]>::to_vec);
            self.send(&ToPage::Belief { liked: belief.liked(), mean: belief.mean(), told });
        }
    }

    /// Shows the next frame when one is due; passes on the learner's news.
    fn tick(&mut self) {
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
            let progress =
                Progress { stage: self.stage, condition: self.condition, used_seconds: used };
            if let Err(e) = progress.write(&self.setup.dir) {
                eprintln!("mirl serve: participant {}: {e}", self.id);
            }
            self.saved_progress_at = Instant::now();
        }
        if limit.is_some_and(|limit| used >= limit) {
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
        let Some(session) = &mut self.session else { return Ok(()) };
        let shown = session.prepare()?;
        let (episode, step, picked) = match shown {
            Shown::Episode { index } => (index, None, None),
            Shown::Step { index, picked, .. } => {
                (session.stats().episodes.saturating_sub(1), Some(index), picked)
            }
        };
        let world = session.world();
        let agent = world.agent();
        let stats = session.stats();
        // The step is not counted yet (it is recorded once drawn): add its pick.
        let mut collected = stats.episode_picks.clone();
        let mut collected_total = stats.picks.clone();
        if matches!(shown, Shown::Episode { .. }) {
            collected.iter_mut().for_each(|c| *c = 0);
        }
        if let Some(k) = picked {
            if let Some(c) = collected.get_mut(k) {
                *c += 1;
            }
            if let Some(c) = collected_total.get_mut(k) {
                *c += 1;
            }
        }
        self.frames += 1;
        let frame = ToPage::Frame {
            frame: self.frames,
            episode,
            step,
            robot: [agent.x(), agent.y()],
            fruits: world.fruits().map(|(c, k)| [c.x(), c.y(), k as u32]).collect(),
            picked,
            collected,
            collected_total,
            signals: stats.signals(),
        };
        self.send(&frame);
        self.in_flight = Some((self.frames, frame));
        self.sent_at = Instant::now();
        Ok(())
    }

    /// Saves the checkpoint (the log is already on disk) and waits for it.
    fn shut_down(&mut self) -> Result<(), String> {
        self.write_delays();
        if self.setup.study.is_some() && self.session.is_some() {
            let used_seconds = self.used();
            let progress = Progress { stage: self.stage, condition: self.condition, used_seconds };
            progress.write(&self.setup.dir)?;
        }
        let Some(session) = &mut self.session else { return Ok(()) };
        let elapsed = session.elapsed();
        session.save(elapsed).map_err(|e| e.to_string())?;
        let deadline = Instant::now() + Duration::from_secs(30);
        while Instant::now() < deadline {
            for notice in session.poll().map_err(|e| e.to_string())? {
                match notice {
                    Notice::Saved { .. } => {
                        self.send(&ToPage::Notice {
                            text: "the server is stopping: your session is saved".into(),
                        });
                        return Ok(());
                    }
                    Notice::SaveFailed(e) | Notice::LearnerFailed(e) => return Err(e),
                    Notice::Warning(_) => {}
                }
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        Err(format!("participant {}: the checkpoint was not written within 30 s", self.id))
    }
}

/// The page's timing, frame by frame.
#[derive(Debug, Clone, Default)]
struct Delays {
    round_trip: Vec<f64>,
    display: Vec<f64>,
}

/// Median, 95th percentile and worst, in milliseconds.
#[derive(Debug, Clone, serde::Serialize)]
struct Spread {
    frames: usize,
    median_ms: f64,
    p95_ms: f64,
    max_ms: f64,
}

#[derive(Debug, Clone, serde::Serialize)]
struct DelayReport {
    /// Server sends a frame → the page's `shown` arrives (network both
    /// ways and drawing).
    round_trip: Option<Spread>,
    /// The page receives a frame → it is on screen (page clock).
    display: Option<Spread>,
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
