//! What a participant's thread tells their page: the stage, the state, the
//! frames' colours, the belief, the status the researcher reads.

use std::time::Instant;

use super::*;
use crate::serve::protocol::{StatedForm, ToPage};
use mirl::study::design::{Stage, Study};

impl Driver {
    pub(super) fn send_stage(&self) {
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
            max_answer_chars: MAX_ANSWER_CHARS,
            max_answers_bytes: crate::serve::protocol::answers_limit(
                study,
                &self.setup.fruit_types,
            ),
            time_up: self.time_up,
            learnt_enough: self.learnt_enough,
        });
    }

    /// Their condition's fruit types (none before they have one).
    pub(super) fn fruit_types(&self) -> Option<&[String]> {
        self.setup.fruit_types.get(self.condition?).map(Vec::as_slice)
    }

    /// The stated-preference question, at the stages that ask it (the
    /// instructions and the questionnaire) when the study does.
    pub(super) fn stated_form(&self, study: &Study) -> Option<StatedForm> {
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

    /// Tells the researcher's page where this participant is.
    pub(super) fn publish(&self) {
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

    pub(super) fn send(&self, message: &ToPage) {
        if let Some(c) = &self.connection {
            let _ = c.out.send(Outgoing::Text(message.to_text()));
        }
    }

    pub(super) fn send_to(&self, conn: u64, message: &ToPage) {
        if let Some(c) = self.connection.as_ref().filter(|c| c.id == conn) {
            let _ = c.out.send(Outgoing::Text(message.to_text()));
        }
    }

    /// The world's fixed parts and the frame on its way, in the session stage.
    pub(super) fn send_welcome(&self) {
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

    pub(super) fn send_state(&self) {
        let (speed, paused, time_left) = (self.speed, self.paused, self.time_left());
        self.send(&ToPage::State { speed, paused, time_left });
    }

    pub(super) fn send_belief(&self) {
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
}

/// The terminal's palette as CSS colours.
pub(super) fn css_colour(kind: usize) -> String {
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
