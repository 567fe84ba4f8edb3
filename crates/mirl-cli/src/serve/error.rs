//! What goes wrong in `mirl serve` below the command: each error names the
//! file or participant it is about, and what to do.

use mirl::session::SessionError;
use thiserror::Error;

/// An error of a participant's session or of the files of the study.
#[derive(Debug, Error)]
pub enum ServeError {
    /// A file of a participant's folder (`mirl::study::folder`).
    #[error(transparent)]
    File(#[from] mirl::study::folder::FolderError),

    #[error("the study has no condition {0}: the study file changed under a running study")]
    NoCondition(usize),

    #[error("the session could not start: {0}")]
    Start(Box<SessionError>),

    #[error("the session stopped: {0}")]
    Session(Box<SessionError>),

    #[error("the robot could not be saved: {0}")]
    Save(String),

    #[error("participant {0}: the checkpoint was not written within 30 s")]
    SaveTimedOut(String),

    #[error("participant {id}: the session never started ({why}), so nothing was saved")]
    NeverStarted { id: String, why: String },
}

impl From<SessionError> for ServeError {
    fn from(e: SessionError) -> Self {
        ServeError::Session(Box::new(e))
    }
}
