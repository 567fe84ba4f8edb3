//! A session rebuilt from its log: the robot it started from (checked
//! against the logged hash) and its learning re-run record by record, each
//! save checked against the session's, bit for bit (`mirl replay`).

use std::path::{Path, PathBuf};

use serde::Serialize;

use super::SessionError;
use super::learning::{SessionLearner, logged_config};
use crate::learn::learner::Learner;
use crate::robot::Robot;
use crate::session::log::{FeedbackLog, Record, file_sha256, sha256_hex};

/// One checkpoint the session saved, against the replay's.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SaveCheck {
    /// When it was saved.
    pub time: f64,
    /// Where.
    pub path: String,
    /// The hash the session wrote (none if it died before the save finished).
    pub logged_sha256: Option<String>,
    /// The hash of the replay's checkpoint at the same point.
    pub replayed_sha256: String,
}

impl SaveCheck {
    /// Whether the replay gave the session's checkpoint, bit for bit.
    pub fn matches(&self) -> bool {
        self.logged_sha256.as_deref() == Some(self.replayed_sha256.as_str())
    }
}

/// The pre-trained robot the session of `log` started from: `model`, or
/// the file its header names, whose hash must be the logged one.
pub fn logged_model(
    log_path: &Path,
    log: &FeedbackLog,
    model: Option<&Path>,
) -> Result<Robot, SessionError> {
    let model = model.map_or_else(|| PathBuf::from(&log.header.model_path), Path::to_path_buf);
    log.check_model(log_path, &file_sha256(&model)?)?;
    let config = logged_config(log_path, &log.header)?;
    Ok(Robot::load(&model, &config.network_shape(), config.a2c.optimizer)?.robot)
}

/// Re-runs the learning of a log from the pre-trained `robot` (with the
/// logged learner, or `learner`), checking each save against the session's.
pub fn replay(
    path: &Path,
    log: &FeedbackLog,
    robot: impl Into<Robot>,
    learner: Option<Learner>,
) -> Result<(SessionLearner, Vec<SaveCheck>), SessionError> {
    let mut session = SessionLearner::from_header(path, &log.header, robot, learner)?;
    let mut checks: Vec<(u64, SaveCheck)> = Vec::new();
    for record in &log.records {
        session.feed(record)?;
        match record {
            Record::Save { index, time, path: saved_to } => {
                let bytes = session.checkpoint_bytes(Path::new(saved_to))?;
                let check = SaveCheck {
                    time: *time,
                    path: saved_to.clone(),
                    logged_sha256: None,
                    replayed_sha256: sha256_hex(&bytes),
                };
                checks.push((*index, check));
            }
            Record::Saved { index, sha256 } => {
                if let Some((_, check)) = checks.iter_mut().find(|(i, _)| i == index) {
                    check.logged_sha256 = Some(sha256.clone());
                }
            }
            _ => {}
        }
    }
    Ok((session, checks.into_iter().map(|(_, c)| c).collect()))
}
