//! What goes wrong in `mirl serve` below the command: each error names the
//! file or participant it is about, and what to do.

use std::path::PathBuf;

use mirl::session::SessionError;
use thiserror::Error;

/// An error of a participant's session or of the files of the study.
#[derive(Debug, Error)]
pub enum ServeError {
    #[error("could not make {path}: {reason}")]
    Folder { path: PathBuf, reason: std::io::Error },

    #[error("could not read {path}: {reason}")]
    Read { path: PathBuf, reason: std::io::Error },

    #[error(
        "{path} is unreadable ({reason}); restore it from a copy, or remove it to start that participant again"
    )]
    Unreadable { path: PathBuf, reason: String },

    #[error("could not write {path}: {reason}")]
    Write { path: PathBuf, reason: String },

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

impl From<mirl::study_folder::FolderError> for ServeError {
    fn from(e: mirl::study_folder::FolderError) -> Self {
        use mirl::study_folder::FolderError;
        match e {
            FolderError::Folder { path, reason } => ServeError::Folder { path, reason },
            FolderError::Read { path, reason } => ServeError::Read { path, reason },
            FolderError::Unreadable { path, reason } => ServeError::Unreadable { path, reason },
            FolderError::Write { path, reason } => ServeError::Write { path, reason },
        }
    }
}

impl From<SessionError> for ServeError {
    fn from(e: SessionError) -> Self {
        ServeError::Session(Box::new(e))
    }
}
