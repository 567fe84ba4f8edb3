//! A participant's folder of a study run by `mirl serve`, as files: where
//! they are (`progress.json`), what they said they like (`stated.json`)
//! and how their page kept time (`delays.json`), beside their feedback log
//! and answers. The server writes them; the study's analysis reads them
//! (`mirl study report`), so their format is written once, here.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use thiserror::Error;

/// A file of a participant's folder that could not be read or written.
#[derive(Debug, Error)]
pub enum FolderError {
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
}

/// One field of a CSV row, quoted when it must be (RFC 4180): the
/// researcher's table and the study report's CSVs write their fields so.
pub fn csv_field(text: &str) -> String {
    if text.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", text.replace('"', "\"\""))
    } else {
        text.to_string()
    }
}

/// `dir/name` read as JSON; none when there is no such file.
fn read_json<T: serde::de::DeserializeOwned>(
    dir: &Path,
    name: &str,
) -> Result<Option<T>, FolderError> {
    let path = dir.join(name);
    match std::fs::read_to_string(&path) {
        Ok(text) => serde_json::from_str(&text)
            .map(Some)
            .map_err(|e| FolderError::Unreadable { path, reason: e.to_string() }),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(reason) => Err(FolderError::Read { path, reason }),
    }
}

/// `value` written to `dir/name` as pretty JSON, atomically.
fn write_json<T: Serialize>(dir: &Path, name: &str, value: &T) -> Result<(), FolderError> {
    let path = dir.join(name);
    let text = serde_json::to_string_pretty(value)
        .map_err(|e| FolderError::Write { path: path.clone(), reason: e.to_string() })?;
    crate::robot::checkpoint::write_atomically(&path, text.as_bytes())
        .map_err(|e| FolderError::Write { path, reason: e.to_string() })
}

/// Where a participant is in the study.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Stage {
    /// Has not agreed yet.
    Consent,
    /// Agreed; reading the instructions.
    Instructions,
    /// Teaching.
    Session,
    /// The session is over; answering the questionnaire.
    Questionnaire,
    /// All done.
    Done,
}

impl Stage {
    /// Its name in files and tables.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Consent => "consent",
            Stage::Instructions => "instructions",
            Stage::Session => "session",
            Stage::Questionnaire => "questionnaire",
            Stage::Done => "done",
        }
    }
}

/// `progress.json` in a participant's folder.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct StudyProgress {
    /// Where they are.
    pub stage: Stage,
    /// Their condition (index into the study's), once they consented.
    pub condition: Option<usize>,
    /// Its name in the study file (for whoever reads the folder).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub condition_name: Option<String>,
    /// Seconds of the session used so far (the time limit's count; kept
    /// every few seconds, so a killed server may forget the last of it).
    #[serde(default)]
    pub used_seconds: f64,
}

impl StudyProgress {
    /// The name of the file in a participant's folder.
    pub const FILE: &'static str = "progress.json";

    /// At `stage`, with no condition and no time used.
    pub fn at(stage: Stage) -> Self {
        Self { stage, condition: None, condition_name: None, used_seconds: 0.0 }
    }

    /// A participant's progress, from their folder (a new one starts at consent).
    pub fn read(dir: &Path) -> Result<Self, FolderError> {
        Ok(read_json(dir, Self::FILE)?.unwrap_or_else(|| Self::at(Stage::Consent)))
    }

    /// Writes it, atomically (making the folder if need be).
    pub fn write(&self, dir: &Path) -> Result<(), FolderError> {
        std::fs::create_dir_all(dir)
            .map_err(|reason| FolderError::Folder { path: dir.to_path_buf(), reason })?;
        write_json(dir, Self::FILE, self)
    }
}

/// `stated.json` in a participant's folder: how much they said they like
/// each fruit type, before teaching and at the end (each written before
/// the stage that follows it begins, so a restart never loses it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StatedRecord {
    /// Their condition's fruit types, the order of every list below.
    pub fruit_types: Vec<String>,
    /// Before teaching.
    pub before: Option<Stated>,
    /// At the end, with the questionnaire.
    pub after: Option<Stated>,
}

/// One set of stated preferences.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Stated {
    /// The scale's label picked, per type.
    pub labels: Vec<String>,
    /// Its weight, per type (the study file's rule).
    pub weights: Vec<f32>,
}

impl StatedRecord {
    /// The name of the file in a participant's folder.
    pub const FILE: &'static str = "stated.json";

    /// What the folder `dir` holds (none before the first answer).
    pub fn read(dir: &Path) -> Result<Option<Self>, FolderError> {
        read_json(dir, Self::FILE)
    }

    /// Writes it, atomically.
    pub fn write(&self, dir: &Path) -> Result<(), FolderError> {
        write_json(dir, Self::FILE, self)
    }
}

/// Median, 95th percentile and worst of a page's frame delays, in
/// milliseconds.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    pub frames: usize,
    pub median_ms: f64,
    pub p95_ms: f64,
    pub max_ms: f64,
}

/// `delays.json` beside a participant's log: how their page kept time.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DelayReport {
    /// Server sends a frame → the page's `shown` arrives (network both
    /// ways and drawing).
    pub round_trip: Option<Spread>,
    /// The page receives a frame → it is on screen (page clock).
    pub display: Option<Spread>,
}

impl DelayReport {
    /// The name of the file in a participant's folder.
    pub const FILE: &'static str = "delays.json";

    /// What the folder `dir` holds (none before their session ended).
    pub fn read(dir: &Path) -> Result<Option<Self>, FolderError> {
        read_json(dir, Self::FILE)
    }

    /// Writes it, atomically.
    pub fn write(&self, dir: &Path) -> Result<(), FolderError> {
        write_json(dir, Self::FILE, self)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_file_reads_back_what_was_written_and_a_damaged_one_is_named() {
        let dir = std::env::temp_dir().join(format!("mirl-folder-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(StudyProgress::read(&dir).unwrap().stage, Stage::Consent, "a new participant");
        assert!(StatedRecord::read(&dir).unwrap().is_none());
        let progress = StudyProgress {
            stage: Stage::Questionnaire,
            condition: Some(1),
            condition_name: Some("infer".into()),
            used_seconds: 61.5,
        };
        progress.write(&dir).unwrap();
        let read = StudyProgress::read(&dir).unwrap();
        assert_eq!(
            (read.stage, read.condition, read.used_seconds),
            (Stage::Questionnaire, Some(1), 61.5)
        );
        let stated = StatedRecord {
            fruit_types: vec!["apple".into()],
            before: Some(Stated { labels: vec!["like a lot".into()], weights: vec![1.0] }),
            after: None,
        };
        stated.write(&dir).unwrap();
        assert_eq!(StatedRecord::read(&dir).unwrap(), Some(stated));
        std::fs::write(dir.join(StatedRecord::FILE), "{\"fruit_types\": [").unwrap();
        let e = StatedRecord::read(&dir).unwrap_err().to_string();
        assert!(e.contains("stated.json is unreadable") && e.contains("restore it"), "{e}");
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn a_csv_field_is_quoted_only_when_it_must_be() {
        assert_eq!(csv_field("plain"), "plain");
        assert_eq!(csv_field("a, b"), "\"a, b\"");
        assert_eq!(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
        assert_eq!(csv_field("two\nlines"), "\"two\nlines\"");
    }
}
