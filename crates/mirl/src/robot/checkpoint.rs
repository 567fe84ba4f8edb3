//! Checkpoints: the network's tensors in a safetensors file, with metadata
//! that says what they are (format version, phase, steps, seed, sizes, the
//! run's config).
//!
//! Writing is atomic (a temporary file in the same folder, synced, then
//! renamed), so a crash never leaves half a checkpoint under the real name.
//! Loading checks the format, the version and every shape against what the
//! caller needs, and says exactly what does not match.

use std::collections::HashMap;
use std::io::Write;
use std::path::{Path, PathBuf};

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use thiserror::Error;

use crate::nn::{ActorCritic, FusedMlp, MlpShape, OptimizerConfig, Tensor};

/// The checkpoint format this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
const FORMAT_NAME: &str = "mirl-actor-critic";
/// The format of a set robot's file (the `set_robot` module reads it).
pub const SET_ROBOT_FORMAT: &str = "mirl-set-robot";

/// Why a checkpoint could not be written or used.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum CheckpointError {
    #[error("cannot {action} {path}: {reason}")]
    Io { action: &'static str, path: PathBuf, reason: std::io::Error },

    #[error(
        "{path} is not a readable safetensors checkpoint ({reason}); it may be truncated or \
         corrupted: use another checkpoint or train it again"
    )]
    Corrupt { path: PathBuf, reason: String },

    #[error(
        "{path} is a safetensors file but not a mirl checkpoint: metadata {key:?} is {problem}"
    )]
    Metadata { path: PathBuf, key: &'static str, problem: String },

    #[error(
        "{path} has checkpoint format version {found}, this mirl reads version {supported}; \
         use the mirl release that wrote it, or train again"
    )]
    Version { path: PathBuf, found: u32, supported: u32 },

    #[error("{path} does not fit: {what} is {found} in the checkpoint but {expected} here")]
    Mismatch { path: PathBuf, what: &'static str, found: String, expected: String },

    #[error("{path}: {problem}")]
    Tensors { path: PathBuf, problem: String },
}

/// What a checkpoint says about itself.
#[derive(Debug, Clone, PartialEq)]
pub struct CheckpointMeta {
    /// The phase that wrote it (`pretrain`, `finetune`, `baseline`).
    pub phase: String,
    /// Environment steps of that phase.
    pub env_steps: u64,
    /// The run's seed.
    pub seed: u64,
    /// The network's sizes.
    pub shape: MlpShape,
    /// The observation kind (`grid` or `egocentric`).
    pub observation: String,
    /// The run's full config, as TOML.
    pub config_toml: String,
    /// What the robot is to be told it wants, per fruit type, when the
    /// checkpoint is a network plus an inferred preference (`teach-infer`:
    /// the posterior mean); none otherwise.
    pub preference: Option<Vec<f32>>,
}

fn io<'a>(
    action: &'static str,
    path: &'a Path,
) -> impl FnOnce(std::io::Error) -> CheckpointError + 'a {
    move |reason| CheckpointError::Io { action, path: path.to_path_buf(), reason }
}

/// Writes `model`'s tensors and `meta` to `path`, atomically.
pub fn save(
    path: &Path,
    model: &dyn ActorCritic,
    meta: &CheckpointMeta,
) -> Result<(), CheckpointError> {
    write_atomically(path, &to_bytes(path, model, meta)?)
}

/// The bytes [`save`] writes: the same model and metadata always give the
/// same bytes (the header's keys are sorted), so two checkpoints can be
/// compared by their hash. `path` only names the file in errors.
pub fn to_bytes(
    path: &Path,
    model: &dyn ActorCritic,
    meta: &CheckpointMeta,
) -> Result<Vec<u8>, CheckpointError> {
    let mut info = HashMap::from([
        ("format".to_string(), FORMAT_NAME.to_string()),
        ("format_version".to_string(), FORMAT_VERSION.to_string()),
        ("mirl_version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("phase".to_string(), meta.phase.clone()),
        ("env_steps".to_string(), meta.env_steps.to_string()),
        ("seed".to_string(), meta.seed.to_string()),
        ("obs_len".to_string(), meta.shape.obs_len.to_string()),
        ("actions".to_string(), meta.shape.actions.to_string()),
        ("hidden".to_string(), serde_json::to_string(&meta.shape.hidden).unwrap_or_default()),
        ("observation".to_string(), meta.observation.clone()),
        ("config".to_string(), meta.config_toml.clone()),
    ]);
    if let Some(preference) = &meta.preference {
        info.insert("preference".into(), serde_json::to_string(preference).unwrap_or_default());
    }
    serialize(path, &model.tensors(), info)
}

/// `tensors` and the metadata `info` as a safetensors file's bytes, the
/// header's keys sorted. `path` only names the file in errors.
pub(crate) fn serialize(
    path: &Path,
    tensors: &[Tensor],
    info: HashMap<String, String>,
) -> Result<Vec<u8>, CheckpointError> {
    let bytes: Vec<Vec<u8>> =
        tensors.iter().map(|t| t.data.iter().flat_map(|v| v.to_le_bytes()).collect()).collect();
    let mut views = Vec::with_capacity(tensors.len());
    for (t, b) in tensors.iter().zip(&bytes) {
        let view = TensorView::new(Dtype::F32, t.shape.clone(), b).map_err(|e| {
            CheckpointError::Tensors { path: path.to_path_buf(), problem: e.to_string() }
        })?;
        views.push((t.name.clone(), view));
    }
    let data = safetensors::serialize(views, Some(info)).map_err(|e| CheckpointError::Tensors {
        path: path.to_path_buf(),
        problem: e.to_string(),
    })?;
    canonical_header(&data)
        .map_err(|problem| CheckpointError::Tensors { path: path.to_path_buf(), problem })
}

/// Rewrites a safetensors file's JSON header with its keys sorted (the
/// crate writes metadata from a `HashMap`, in an order that changes from
/// run to run), padded with spaces to 8 bytes as the format asks.
fn canonical_header(data: &[u8]) -> Result<Vec<u8>, String> {
    fn sorted(value: serde_json::Value) -> serde_json::Value {
        match value {
            serde_json::Value::Object(map) => {
                let mut entries: Vec<_> = map.into_iter().collect();
                entries.sort_by(|a, b| a.0.cmp(&b.0));
                serde_json::Value::Object(
                    entries.into_iter().map(|(k, v)| (k, sorted(v))).collect(),
                )
            }
            other => other,
        }
    }
    let len_bytes: [u8; 8] = data.get(..8).and_then(|b| b.try_into().ok()).ok_or("no header")?;
    let len = usize::try_from(u64::from_le_bytes(len_bytes)).map_err(|e| e.to_string())?;
    let header = data.get(8..8 + len).ok_or("header longer than the file")?;
    let value: serde_json::Value = serde_json::from_slice(header).map_err(|e| e.to_string())?;
    let mut text = serde_json::to_string(&sorted(value)).map_err(|e| e.to_string())?;
    while text.len() % 8 != 0 {
        text.push(' ');
    }
    let mut out = Vec::with_capacity(8 + text.len() + data.len() - 8 - len);
    out.extend_from_slice(&(text.len() as u64).to_le_bytes());
    out.extend_from_slice(text.as_bytes());
    out.extend_from_slice(&data[8 + len..]);
    Ok(out)
}

/// Writes `data` to a temporary file beside `path`, syncs it, and renames
/// it over `path`: readers see the old file or the new one, never half.
pub fn write_atomically(path: &Path, data: &[u8]) -> Result<(), CheckpointError> {
    write_atomically_as(path, data, None)
}

/// [`write_atomically`], the file readable by its owner only (mode 0600
/// on Unix) from the moment it exists: for secrets.
pub fn write_privately(path: &Path, data: &[u8]) -> Result<(), CheckpointError> {
    write_atomically_as(path, data, Some(0o600))
}

fn write_atomically_as(path: &Path, data: &[u8], mode: Option<u32>) -> Result<(), CheckpointError> {
    let dir = path.parent().filter(|p| !p.as_os_str().is_empty()).unwrap_or(Path::new("."));
    std::fs::create_dir_all(dir).map_err(io("create the folder of", path))?;
    let name = path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let result = (|| {
        let mut options = std::fs::OpenOptions::new();
        options.write(true).create(true).truncate(true);
        #[cfg(unix)]
        if let Some(mode) = mode {
            use std::os::unix::fs::OpenOptionsExt as _;
            // The mode is set only on creation: no stale file of another's.
            let _ = std::fs::remove_file(&tmp);
            options.mode(mode);
        }
        #[cfg(not(unix))]
        let _ = mode;
        let mut file = options.open(&tmp)?;
        file.write_all(data)?;
        file.sync_all()?;
        std::fs::rename(&tmp, path)
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result.map_err(io("write", path))
}

pub(crate) fn meta_field<'a>(
    path: &Path,
    info: &'a HashMap<String, String>,
    key: &'static str,
) -> Result<&'a str, CheckpointError> {
    info.get(key).map(String::as_str).ok_or_else(|| CheckpointError::Metadata {
        path: path.to_path_buf(),
        key,
        problem: "missing".into(),
    })
}

pub(crate) fn parse_field<T: std::str::FromStr>(
    path: &Path,
    info: &HashMap<String, String>,
    key: &'static str,
) -> Result<T, CheckpointError> {
    let text = meta_field(path, info, key)?;
    text.parse().map_err(|_| CheckpointError::Metadata {
        path: path.to_path_buf(),
        key,
        problem: format!("{text:?}, not a number"),
    })
}

/// A checkpoint file's metadata and tensors (sorted by name), read as
/// they are: nothing checked but that it is a safetensors file of F32.
pub(crate) fn read_raw(
    path: &Path,
) -> Result<(HashMap<String, String>, Vec<Tensor>), CheckpointError> {
    let bytes = std::fs::read(path).map_err(io("read the checkpoint", path))?;
    let info = metadata(path, &bytes)?;
    let file = SafeTensors::deserialize(&bytes).map_err(|e| corrupt(path, e))?;
    let mut tensors = Vec::new();
    for (name, view) in file.tensors() {
        if view.dtype() != Dtype::F32 {
            return Err(CheckpointError::Tensors {
                path: path.to_path_buf(),
                problem: format!("tensor {name} is {:?}, mirl stores F32", view.dtype()),
            });
        }
        let data = view
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        tensors.push(Tensor { name, shape: view.shape().to_vec(), data });
    }
    tensors.sort_by(|a, b| a.name.cmp(&b.name));
    Ok((info, tensors))
}

/// Checks that `info` is of the checkpoint format `name` at `version`. A
/// file of mirl's other format says so, and what takes it.
pub(crate) fn check_format(
    path: &Path,
    info: &HashMap<String, String>,
    name: &str,
    version: u32,
) -> Result<(), CheckpointError> {
    let format = meta_field(path, info, "format")?;
    if format != name {
        let hint = match format {
            SET_ROBOT_FORMAT => {
                ": it is a set robot (`mirl pretrain --recipe distill`), which `mirl eval`, \
                 `mirl teach` and `mirl serve` take with the `infer` learner; fine-tuning \
                 (`a2c`, `tamer`, `mirl finetune`) takes a network robot"
            }
            FORMAT_NAME => ": it is a network robot (`mirl pretrain`)",
            _ => "",
        };
        return Err(CheckpointError::Metadata {
            path: path.to_path_buf(),
            key: "format",
            problem: format!("{format:?}, not {name:?}{hint}"),
        });
    }
    let found: u32 = parse_field(path, info, "format_version")?;
    if found != version {
        return Err(CheckpointError::Version {
            path: path.to_path_buf(),
            found,
            supported: version,
        });
    }
    Ok(())
}

/// The checkpoint format a file says it is (`mirl-actor-critic`, `mirl-set-robot`).
pub fn format_of(path: &Path) -> Result<String, CheckpointError> {
    let bytes = std::fs::read(path).map_err(io("read the checkpoint", path))?;
    let info = metadata(path, &bytes)?;
    Ok(meta_field(path, &info, "format")?.to_string())
}

/// Whether the file at `path` is a set robot's (`mirl-set-robot`), not a
/// network robot's: what every reader of either kind asks first.
pub fn is_set_robot(path: &Path) -> Result<bool, CheckpointError> {
    Ok(format_of(path)? == SET_ROBOT_FORMAT)
}

/// The metadata of a safetensors file's `bytes` (read from `path`).
fn metadata(path: &Path, bytes: &[u8]) -> Result<HashMap<String, String>, CheckpointError> {
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| corrupt(path, e))?;
    Ok(header.metadata().clone().unwrap_or_default())
}

fn corrupt(path: &Path, e: safetensors::SafeTensorError) -> CheckpointError {
    CheckpointError::Corrupt { path: path.to_path_buf(), reason: e.to_string() }
}

/// Reads a checkpoint's metadata and tensors, checking format and version.
pub fn read(path: &Path) -> Result<(CheckpointMeta, Vec<Tensor>), CheckpointError> {
    let (info, tensors) = read_raw(path)?;
    check_format(path, &info, FORMAT_NAME, FORMAT_VERSION)?;
    let hidden_text = meta_field(path, &info, "hidden")?;
    let hidden: Vec<usize> =
        serde_json::from_str(hidden_text).map_err(|_| CheckpointError::Metadata {
            path: path.to_path_buf(),
            key: "hidden",
            problem: format!("{hidden_text:?}, not a list of layer widths"),
        })?;
    let meta = CheckpointMeta {
        phase: meta_field(path, &info, "phase")?.to_string(),
        env_steps: parse_field(path, &info, "env_steps")?,
        seed: parse_field(path, &info, "seed")?,
        shape: MlpShape {
            obs_len: parse_field(path, &info, "obs_len")?,
            hidden,
            actions: parse_field(path, &info, "actions")?,
        },
        observation: meta_field(path, &info, "observation")?.to_string(),
        config_toml: meta_field(path, &info, "config")?.to_string(),
        preference: match info.get("preference") {
            None => None,
            Some(text) => {
                Some(serde_json::from_str(text).map_err(|_| CheckpointError::Metadata {
                    path: path.to_path_buf(),
                    key: "preference",
                    problem: format!("{text:?}, not a list of weights"),
                })?)
            }
        },
    };
    Ok((meta, tensors))
}

/// Loads a checkpoint as a network of exactly `expected`'s sizes, with a
/// fresh optimiser of `optimizer`.
pub fn load(
    path: &Path,
    expected: &MlpShape,
    optimizer: OptimizerConfig,
) -> Result<(FusedMlp, CheckpointMeta), CheckpointError> {
    let (obs_len, actions) = (expected.obs_len, expected.actions);
    let (meta, tensors) = read(path)?;
    let mismatch = |what, found: String, expected: String| CheckpointError::Mismatch {
        path: path.to_path_buf(),
        what,
        found,
        expected,
    };
    if meta.shape.obs_len != obs_len {
        return Err(mismatch(
            "the observation length",
            meta.shape.obs_len.to_string(),
            format!("{obs_len} (check world size, fruit types and observation kind)"),
        ));
    }
    if meta.shape.actions != actions {
        return Err(mismatch(
            "the number of actions",
            meta.shape.actions.to_string(),
            actions.to_string(),
        ));
    }
    if meta.shape.hidden != expected.hidden {
        return Err(mismatch(
            "the hidden layers",
            format!("{:?}", meta.shape.hidden),
            format!("{:?} (a2c.hidden)", expected.hidden),
        ));
    }
    let mut net = FusedMlp::new(meta.shape.clone(), optimizer, 0).map_err(|problem| {
        CheckpointError::Tensors { path: path.to_path_buf(), problem: problem.to_string() }
    })?;
    net.load_tensors(&tensors)
        .map_err(|problem| CheckpointError::Tensors { path: path.to_path_buf(), problem })?;
    Ok((net, meta))
}
