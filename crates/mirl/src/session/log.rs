//! The feedback log of a teaching session: append-only JSON lines that lose
//! nothing a person was told was saved.
//!
//! Line 1 is a header (format, version, the model's SHA-256 and path, the
//! config, the seeds, the learner); then one [`Record`] per line: each
//! episode's start (its layout), each step shown (its action, pick and the
//! time it appeared: enough to replay it), each signal with its time, each
//! save, resumption and the end. A signal is written, flushed and synced to
//! disk before [`LogWriter::append`] returns, so a UI that acknowledges a
//! key press only after it has returned never loses an acknowledged signal,
//! whenever the process dies. A torn last line (the process died
//! mid-write) is skipped with a warning when the log is read, and cut off
//! before a resumed session appends to it; any other damage is an error
//! that names the line.

use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use mirl_env::Layout;
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use thiserror::Error;

/// The format name in every header.
pub const LOG_FORMAT: &str = "mirl-feedback-log";
/// The version this build writes; it reads every version from 1 on.
///
/// - 1: the session's credit window and Deep TAMER settings were the
///   config's `[teachers]` keys, and Deep TAMER's fresh head was drawn from
///   the learner seed itself (the stream of its replay draws).
/// - 2: they are the `[session]` keys, and the head has its own stream.
///   A version-1 log is replayed by version 1's rules, bit for bit.
/// - 3: the `infer` learner: its episode records carry `told`, what the
///   robot was told to want. Nothing else changed: a version-2 log reads
///   and replays as it did.
/// - 4: the `infer` learner credits each pick once (`credit_once`: a pick
///   an earlier signal was about counts for a later one only by the share
///   no signal has taken) and reads `forget` as the chance of a change of
///   mind at each signal. A log of version 3 or before replays with
///   `credit_once = false`, as it ran; one whose session set `forget` above
///   0 replays by the new `forget` (the old one did almost nothing) and may
///   not rebuild its checkpoint bit for bit, which `mirl replay` reports.
///   A `hidden` record ends the display of the step on screen when a
///   page's connection ends (`mirl serve`).
pub const LOG_VERSION: u32 = 4;

/// The first 12 characters of a hash, for people to compare by eye. A
/// hand-edited log may hold any text there: the cut never splits a character.
pub fn short_hash(hash: &str) -> &str {
    hash.char_indices().nth(12).map_or(hash, |(end, _)| &hash[..end])
}

/// The first line of a log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Header {
    /// Always [`LOG_FORMAT`].
    pub format: String,
    /// The format version.
    pub version: u32,
    /// SHA-256 (hex) of the checkpoint the session started from.
    pub model_sha256: String,
    /// Where that checkpoint was (a default for replay; its hash is what counts).
    pub model_path: String,
    /// The session's config, as TOML.
    pub config_toml: String,
    /// Seed of the environment's episodes.
    pub env_seed: u64,
    /// Seed of the learner's sampling.
    pub learner_seed: u64,
    /// The learner (`a2c`, `tamer` or `infer`).
    pub learner: String,
}

/// One line after the header. Times are seconds since the session began
/// (a resumed session's clock goes on from where the log stopped), and never
/// go backwards from one record to the next.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Record {
    /// An episode began from this layout, shown from `time`.
    Episode {
        /// Its index in the session.
        index: u64,
        /// When its first state appeared.
        time: f64,
        /// The robot's cell and the fruits.
        layout: Layout,
        /// What an `infer` robot was told it is to want this episode (its
        /// descriptor: a draw from the posterior, or its mean); absent for
        /// the other learners, whose descriptor is the task's.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        told: Option<Vec<f32>>,
    },
    /// The robot took a step; its result is on screen from `time` until
    /// the next step, episode, resumption or end.
    Step {
        /// Its index in the session.
        index: u64,
        /// The action taken.
        action: u8,
        /// When its result appeared.
        time: f64,
        /// The type of the fruit it picked, if any (replay checks it).
        picked: Option<usize>,
    },
    /// The person pressed approve (+1) or disapprove (-1).
    Signal {
        /// The value.
        value: f32,
        /// When the key was pressed.
        time: f64,
    },
    /// The person asked to save the personalised checkpoint: its state is
    /// that after this record (whose time may make some credit final).
    Save {
        /// The save's number in the session (0, 1, ...).
        index: u64,
        /// When.
        time: f64,
        /// Where it goes.
        path: String,
    },
    /// The checkpoint of save `index` was written (later records may come
    /// between the two: the learner writes it on its own thread).
    Saved {
        /// The save's number.
        index: u64,
        /// The written file's SHA-256 (hex).
        sha256: String,
    },
    /// The front end stopped showing the robot at `time` (a page's
    /// connection ended): the step on screen left it then, so a signal
    /// after the page comes back is not credited to it for the time the
    /// page was gone.
    Hidden {
        /// When the display ended.
        time: f64,
    },
    /// The session was continued after an interruption: whatever was on
    /// screen stopped being shown before `time`.
    Resumed {
        /// When the continued session began.
        time: f64,
    },
    /// The person ended the session: no later signal can credit any step.
    End {
        /// When.
        time: f64,
    },
}

impl Record {
    /// The record's time, if it has one.
    pub fn time(&self) -> Option<f64> {
        match self {
            Record::Episode { time, .. }
            | Record::Step { time, .. }
            | Record::Signal { time, .. }
            | Record::Save { time, .. }
            | Record::Resumed { time }
            | Record::Hidden { time }
            | Record::End { time } => Some(*time),
            Record::Saved { .. } => None,
        }
    }

    /// Whether it must be on disk before the session goes on: everything a
    /// person did or was told (a step is flushed, and is synced with the
    /// next of these, since a sync covers the whole file).
    fn must_sync(&self) -> bool {
        !matches!(self, Record::Episode { .. } | Record::Step { .. })
    }
}

/// What went wrong with a log.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum LogError {
    #[error("cannot {action} the feedback log {path}: {reason}")]
    Io { action: &'static str, path: PathBuf, reason: std::io::Error },
    #[error(
        "{path} already exists; a new session never overwrites a log: choose another name, or --resume it"
    )]
    Exists { path: PathBuf },
    #[error(
        "{path} is in use by another mirl session (it holds the log's lock): finish that one \
         first; two sessions writing one log would interleave their records"
    )]
    InUse { path: PathBuf },
    #[error("{path} is empty or has no header line: it is not a mirl feedback log")]
    NoHeader { path: PathBuf },
    #[error("{path} line 1 is not a mirl feedback log header ({reason})")]
    BadHeader { path: PathBuf, reason: String },
    #[error(
        "{path} is a feedback log of format version {found}; this mirl reads version {supported}: \
         use the mirl release that wrote it"
    )]
    Version { path: PathBuf, found: u32, supported: u32 },
    #[error("{path} line {line} is damaged ({reason}); only a torn last line can be skipped")]
    Damaged { path: PathBuf, line: usize, reason: String },
    #[error(
        "cannot read the model {path} ({reason}); give the checkpoint the session started from \
         with --model"
    )]
    Model { path: PathBuf, reason: std::io::Error },
    #[error(
        "{path} was recorded with another model (sha256 {logged}, this one is {given}): \
         use the checkpoint the session started from"
    )]
    OtherModel { path: PathBuf, logged: String, given: String },
}

/// SHA-256 of a model file, as lower-case hex.
pub fn file_sha256(path: &Path) -> Result<String, LogError> {
    let bytes = std::fs::read(path)
        .map_err(|reason| LogError::Model { path: path.to_path_buf(), reason })?;
    Ok(sha256_hex(&bytes))
}

/// SHA-256 of bytes.
pub fn sha256(bytes: &[u8]) -> [u8; 32] {
    Sha256::digest(bytes).into()
}

/// SHA-256 of bytes, as lower-case hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}

/// A log as read back.
#[derive(Debug, Clone, PartialEq)]
pub struct FeedbackLog {
    /// The header.
    pub header: Header,
    /// Every complete record, in order.
    pub records: Vec<Record>,
    /// What was skipped, for the person to read (a torn last line).
    pub warnings: Vec<String>,
    /// Bytes of the file that hold complete lines.
    pub complete_bytes: u64,
}

impl FeedbackLog {
    /// Reads a log: a torn last line is skipped with a warning; any other
    /// damage, a missing or foreign header, or a newer version is an error.
    pub fn load(path: &Path) -> Result<Self, LogError> {
        let io = |action| move |reason| LogError::Io { action, path: path.to_path_buf(), reason };
        let file = File::open(path).map_err(io("open"))?;
        let mut reader = BufReader::new(file);
        let mut lines: Vec<(Vec<u8>, bool)> = Vec::new();
        loop {
            let mut line = Vec::new();
            let n = reader.read_until(b'\n', &mut line).map_err(io("read"))?;
            if n == 0 {
                break;
            }
            let complete = line.last() == Some(&b'\n');
            if complete {
                line.pop();
            }
            lines.push((line, complete));
        }
        let Some((first, first_complete)) = lines.first() else {
            return Err(LogError::NoHeader { path: path.to_path_buf() });
        };
        if !first_complete {
            return Err(LogError::NoHeader { path: path.to_path_buf() });
        }
        let header = parse_header(path, first)?;
        let mut records = Vec::with_capacity(lines.len());
        let mut warnings = Vec::new();
        let mut complete_bytes = first.len() as u64 + 1;
        let last = lines.len() - 1;
        for (i, (line, complete)) in lines.iter().enumerate().skip(1) {
            let parsed = std::str::from_utf8(line)
                .map_err(|e| e.to_string())
                .and_then(|text| serde_json::from_str::<Record>(text).map_err(|e| e.to_string()));
            match parsed {
                Ok(record) if *complete => {
                    records.push(record);
                    complete_bytes += line.len() as u64 + 1;
                }
                _ if i == last && !complete => warnings.push(format!(
                    "{}: the last line ({} bytes) was cut off mid-write and is skipped; \
                     it held nothing that had been acknowledged",
                    path.display(),
                    line.len()
                )),
                Ok(_) => unreachable!("a complete line either parses or is damaged"),
                Err(reason) => {
                    return Err(LogError::Damaged {
                        path: path.to_path_buf(),
                        line: i + 1,
                        reason,
                    });
                }
            }
        }
        Ok(Self { header, records, warnings, complete_bytes })
    }

    /// Checks that the log was recorded with the model whose hash is `sha256`.
    pub fn check_model(&self, path: &Path, sha256: &str) -> Result<(), LogError> {
        if self.header.model_sha256 == sha256 {
            Ok(())
        } else {
            Err(LogError::OtherModel {
                path: path.to_path_buf(),
                logged: self.header.model_sha256.clone(),
                given: sha256.to_string(),
            })
        }
    }

    /// The signals, in order.
    pub fn signals(&self) -> impl Iterator<Item = (f32, f64)> + '_ {
        self.records.iter().filter_map(|r| match r {
            Record::Signal { value, time } => Some((*value, *time)),
            _ => None,
        })
    }
}

fn parse_header(path: &Path, line: &[u8]) -> Result<Header, LogError> {
    let bad = |reason: String| LogError::BadHeader { path: path.to_path_buf(), reason };
    let value: serde_json::Value = serde_json::from_slice(line).map_err(|e| bad(e.to_string()))?;
    if value.get("format").and_then(|f| f.as_str()) != Some(LOG_FORMAT) {
        return Err(bad(format!("its format is not {LOG_FORMAT:?}")));
    }
    let version = value.get("version").and_then(|v| v.as_u64()).unwrap_or(0) as u32;
    if !(1..=LOG_VERSION).contains(&version) {
        return Err(LogError::Version {
            path: path.to_path_buf(),
            found: version,
            supported: LOG_VERSION,
        });
    }
    serde_json::from_value(value).map_err(|e| bad(e.to_string()))
}

/// Takes the log's exclusive lock (released when the file is closed, also
/// when the process dies), so that one session at a time writes it.
fn lock(path: &Path, file: &File) -> Result<(), LogError> {
    match file.try_lock() {
        Ok(()) => Ok(()),
        Err(std::fs::TryLockError::WouldBlock) => Err(LogError::InUse { path: path.to_path_buf() }),
        Err(std::fs::TryLockError::Error(reason)) => {
            Err(LogError::Io { action: "lock", path: path.to_path_buf(), reason })
        }
    }
}

/// Appends records to a log, syncing every signal before it returns.
#[derive(Debug)]
pub struct LogWriter {
    path: PathBuf,
    file: File,
}

impl LogWriter {
    /// Starts a new log at `path` (which must not exist) with `header`.
    pub fn create(path: &Path, header: &Header) -> Result<Self, LogError> {
        let file =
            OpenOptions::new().write(true).create_new(true).open(path).map_err(|reason| {
                if reason.kind() == std::io::ErrorKind::AlreadyExists {
                    LogError::Exists { path: path.to_path_buf() }
                } else {
                    LogError::Io { action: "create", path: path.to_path_buf(), reason }
                }
            })?;
        lock(path, &file)?;
        let mut writer = Self { path: path.to_path_buf(), file };
        let line = serde_json::to_string(header)
            .map_err(|e| LogError::BadHeader { path: path.to_path_buf(), reason: e.to_string() })?;
        writer.write_line(&line, true)?;
        Ok(writer)
    }

    /// Reopens a log to continue it: reads it (the same checks as
    /// [`FeedbackLog::load`]), cuts off a torn last line, and appends after
    /// the last complete one.
    pub fn resume(path: &Path) -> Result<(Self, FeedbackLog), LogError> {
        let log = FeedbackLog::load(path)?;
        let writer = Self::reopen(path, &log)?;
        Ok((writer, log))
    }

    /// Reopens the log at `path`, just read as `log`, to continue it: cuts
    /// off a torn last line and appends after the last complete one.
    pub fn reopen(path: &Path, log: &FeedbackLog) -> Result<Self, LogError> {
        let io = |action| move |reason| LogError::Io { action, path: path.to_path_buf(), reason };
        let mut file = OpenOptions::new().write(true).open(path).map_err(io("open"))?;
        lock(path, &file)?;
        file.set_len(log.complete_bytes).map_err(io("cut the torn line of"))?;
        file.seek(SeekFrom::End(0)).map_err(io("seek"))?;
        file.sync_all().map_err(io("sync"))?;
        Ok(Self { path: path.to_path_buf(), file })
    }

    fn write_line(&mut self, line: &str, sync: bool) -> Result<(), LogError> {
        let path = &self.path;
        let io = |action| move |reason| LogError::Io { action, path: path.clone(), reason };
        let mut bytes = Vec::with_capacity(line.len() + 1);
        bytes.extend_from_slice(line.as_bytes());
        bytes.push(b'\n');
        self.file.write_all(&bytes).map_err(io("write"))?;
        self.file.flush().map_err(io("flush"))?;
        if sync {
            self.file.sync_data().map_err(io("sync"))?;
        }
        Ok(())
    }

    /// Appends a record. Everything but episodes and steps is synced to
    /// disk before this returns (a step is flushed; the next synced record
    /// takes it along).
    pub fn append(&mut self, record: &Record) -> Result<(), LogError> {
        let line = serde_json::to_string(record).map_err(|e| LogError::Io {
            action: "encode a record for",
            path: self.path.clone(),
            reason: std::io::Error::other(e),
        })?;
        self.write_line(&line, record.must_sync())
    }

    /// The log's path.
    pub fn path(&self) -> &Path {
        &self.path
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_hashes_cut_at_characters_not_bytes() {
        assert_eq!(short_hash("0123456789abcdef"), "0123456789ab");
        assert_eq!(short_hash("abc"), "abc");
        // Twelve two-byte characters and more: byte 12 is inside the seventh.
        assert_eq!(short_hash("ééééééééééééé"), "éééééééééééé");
    }
    use mirl_env::Cell;

    fn header() -> Header {
        Header {
            format: LOG_FORMAT.into(),
            version: LOG_VERSION,
            model_sha256: "ab".repeat(32),
            model_path: "model.safetensors".into(),
            config_toml: "[world]\n".into(),
            env_seed: 1,
            learner_seed: 2,
            learner: "a2c".into(),
        }
    }

    fn dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("mirl-log-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    fn session(path: &Path) -> Vec<Record> {
        let mut w = LogWriter::create(path, &header()).unwrap();
        let layout = Layout { agent: Cell(1, 2), fruits: vec![(Cell(3, 3), 0)] };
        let records = vec![
            Record::Episode { index: 0, time: 0.0, layout, told: None },
            Record::Step { index: 0, action: 3, time: 0.25, picked: None },
            Record::Signal { value: 1.0, time: 0.4 },
            Record::Step { index: 1, action: 4, time: 0.5, picked: Some(0) },
            Record::Save { index: 0, time: 0.55, path: "x.safetensors".into() },
            Record::Saved { index: 0, sha256: "cd".repeat(32) },
            Record::Signal { value: -1.0, time: 0.61 },
        ];
        for r in &records {
            w.append(r).unwrap();
        }
        records
    }

    #[test]
    fn a_log_reads_back_as_written() {
        let d = dir("roundtrip");
        let path = d.join("s.jsonl");
        let written = session(&path);
        let log = FeedbackLog::load(&path).unwrap();
        assert_eq!(log.header, header());
        assert_eq!(log.records, written);
        assert!(log.warnings.is_empty());
        assert_eq!(log.signals().count(), 2);
        assert_eq!(written.iter().filter(|r| r.time().is_none()).count(), 1);
        assert!(matches!(LogWriter::create(&path, &header()), Err(LogError::Exists { .. })));
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn a_log_cut_at_any_byte_of_its_last_line_still_loads() {
        let d = dir("torn");
        let path = d.join("s.jsonl");
        let written = session(&path);
        let bytes = std::fs::read(&path).unwrap();
        let last_start = bytes[..bytes.len() - 1].iter().rposition(|&b| b == b'\n').unwrap() + 1;
        for cut in last_start..=bytes.len() {
            std::fs::write(&path, &bytes[..cut]).unwrap();
            let log = FeedbackLog::load(&path).unwrap_or_else(|e| panic!("cut at {cut}: {e}"));
            let whole = cut == bytes.len();
            let expected = if whole { &written[..] } else { &written[..written.len() - 1] };
            assert_eq!(log.records, expected, "cut at {cut}");
            assert_eq!(log.warnings.is_empty(), whole || cut == last_start, "cut at {cut}");
            // Resuming cuts the torn line and appends cleanly after it.
            let (mut w, resumed) = LogWriter::resume(&path).unwrap();
            assert_eq!(resumed.records, expected);
            w.append(&Record::End { time: 9.0 }).unwrap();
            let again = FeedbackLog::load(&path).unwrap();
            assert_eq!(again.records.len(), expected.len() + 1, "cut at {cut}");
            assert!(again.warnings.is_empty());
        }
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn bad_logs_get_clear_errors() {
        let d = dir("bad");
        let path = d.join("s.jsonl");
        session(&path);
        let text = std::fs::read_to_string(&path).unwrap();
        // Damage in the middle is not a torn line.
        let mut lines: Vec<&str> = text.lines().collect();
        lines[2] = "{\"kind\": \"step\", garbage";
        std::fs::write(&path, lines.join("\n") + "\n").unwrap();
        let err = FeedbackLog::load(&path).unwrap_err().to_string();
        assert!(err.contains("line 3 is damaged"), "{err}");
        // A newer format version.
        std::fs::write(
            &path,
            text.replacen(&format!("\"version\":{LOG_VERSION}"), "\"version\":7", 1),
        )
        .unwrap();
        assert!(matches!(FeedbackLog::load(&path), Err(LogError::Version { found: 7, .. })));
        // Not a log at all; empty.
        std::fs::write(&path, "{\"hello\": 1}\n").unwrap();
        assert!(
            FeedbackLog::load(&path)
                .unwrap_err()
                .to_string()
                .contains("not a mirl feedback log header")
        );
        std::fs::write(&path, "").unwrap();
        assert!(matches!(FeedbackLog::load(&path), Err(LogError::NoHeader { .. })));
        // Another model.
        std::fs::write(&path, &text).unwrap();
        let log = FeedbackLog::load(&path).unwrap();
        let err = log.check_model(&path, &"cd".repeat(32)).unwrap_err().to_string();
        assert!(err.contains("another model"), "{err}");
        assert!(log.check_model(&path, &"ab".repeat(32)).is_ok());
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn one_session_at_a_time_writes_a_log() {
        let d = dir("lock");
        let path = d.join("s.jsonl");
        session(&path);
        let (writer, _) = LogWriter::resume(&path).unwrap();
        let err = LogWriter::resume(&path).unwrap_err();
        assert!(matches!(err, LogError::InUse { .. }), "{err}");
        assert!(err.to_string().contains("in use by another mirl session"));
        // The refused attempt changed nothing, and the lock goes with the writer.
        assert_eq!(FeedbackLog::load(&path).unwrap().records.len(), 7);
        drop(writer);
        assert!(LogWriter::resume(&path).is_ok());
        std::fs::remove_dir_all(d).ok();
    }

    #[test]
    fn model_hashes_are_sha256() {
        let d = dir("hash");
        let path = d.join("m.bin");
        std::fs::write(&path, b"abc").unwrap();
        assert_eq!(
            file_sha256(&path).unwrap(),
            "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad"
        );
        std::fs::remove_dir_all(d).ok();
    }
}
