//! What the researcher reads of each participant: their status (stage,
//! condition, signals, time used) and the roster of all of them.

use std::sync::{Arc, Mutex};

use super::*;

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
