//! What a participant's page tells their thread: connections coming and
//! going, and each message (a signal, a consent, answers, stated
//! preferences), checked before anything of the session changes.

use std::time::{Duration, Instant};

use mirl::session::SessionError;
use tokio::sync::mpsc::UnboundedSender;

use super::*;
use crate::serve::protocol::{FromPage, ToPage};
use mirl::study::design::{Stage, Stated, StatedRecord};

impl Driver {
    pub(super) fn handle(&mut self, inbound: Inbound) {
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

    pub(super) fn connected(&mut self, conn: u64, out: UnboundedSender<Outgoing>) {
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

    pub(super) fn message(&mut self, message: FromPage) -> Result<(), SessionError> {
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

    pub(super) fn consent(&mut self, agree: bool) {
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

    pub(super) fn answers(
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

    /// Checks the stated preferences a start (`after` false) or the
    /// answers (`after` true) carried and keeps them in `stated.json`
    /// before anything else moves on; false when they were refused or
    /// could not be kept (the page is told why, and the stage stays).
    pub(super) fn keep_stated(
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
}
