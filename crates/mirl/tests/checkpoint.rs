//! Checkpoints round-trip, and every broken one gets an error that names the problem.

use mirl::nn::{FusedMlp, MlpShape, OptimizerConfig};
use mirl::robot::checkpoint::{self, CheckpointError, CheckpointMeta};

fn shape() -> MlpShape {
    MlpShape { obs_len: 10, hidden: vec![8, 8], actions: 5 }
}

fn saved(dir: &std::path::Path) -> (std::path::PathBuf, FusedMlp) {
    let net = FusedMlp::new(shape(), OptimizerConfig::default(), 4).unwrap();
    let meta = CheckpointMeta {
        phase: "pretrain".into(),
        env_steps: 1234,
        seed: 7,
        shape: shape(),
        observation: "grid".into(),
        config_toml: "[world]\n".into(),
        preference: None,
    };
    let path = dir.join("model.safetensors");
    checkpoint::save(&path, &net, &meta).unwrap();
    (path, net)
}

fn tempdir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-ckpt-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn round_trip_keeps_every_parameter_and_the_metadata() {
    let dir = tempdir("roundtrip");
    let (path, net) = saved(&dir);
    let (loaded, meta) = checkpoint::load(&path, &shape(), OptimizerConfig::default()).unwrap();
    assert_eq!(loaded.parameters(), net.parameters());
    assert_eq!((meta.phase.as_str(), meta.env_steps, meta.seed), ("pretrain", 1234, 7));
    // Atomic write leaves no temporary file behind.
    let names: Vec<_> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name()).collect();
    assert_eq!(names.len(), 1, "{names:?}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn truncated_and_corrupted_checkpoints_are_refused_clearly() {
    let dir = tempdir("corrupt");
    let (path, _) = saved(&dir);
    let bytes = std::fs::read(&path).unwrap();
    for cut in [0, 4, 8, 20, bytes.len() / 2, bytes.len() - 1] {
        std::fs::write(&path, &bytes[..cut]).unwrap();
        let err = checkpoint::load(&path, &shape(), OptimizerConfig::default()).unwrap_err();
        assert!(matches!(err, CheckpointError::Corrupt { .. }), "cut at {cut}: {err}");
        assert!(err.to_string().contains("truncated or corrupted"), "{err}");
    }
    let mut garbage = bytes.clone();
    garbage[9] = b'#';
    std::fs::write(&path, &garbage).unwrap();
    assert!(checkpoint::load(&path, &shape(), OptimizerConfig::default()).is_err());
    std::fs::write(&path, b"not a checkpoint at all").unwrap();
    assert!(checkpoint::load(&path, &shape(), OptimizerConfig::default()).is_err());
    let missing =
        checkpoint::load(&dir.join("nope.safetensors"), &shape(), OptimizerConfig::default());
    assert!(missing.unwrap_err().to_string().contains("cannot read"));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_checkpoint_for_another_world_says_what_differs() {
    let dir = tempdir("mismatch");
    let (path, _) = saved(&dir);
    let other = MlpShape { obs_len: 259, ..shape() };
    let err = checkpoint::load(&path, &other, OptimizerConfig::default()).unwrap_err().to_string();
    assert!(err.contains("observation length is 10 in the checkpoint but 259"), "{err}");
    let other = MlpShape { hidden: vec![64, 64], ..shape() };
    let err = checkpoint::load(&path, &other, OptimizerConfig::default()).unwrap_err().to_string();
    assert!(err.contains("hidden layers") && err.contains("[8, 8]"), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_newer_format_version_is_refused() {
    let dir = tempdir("version");
    let (path, _) = saved(&dir);
    let mut bytes = std::fs::read(&path).unwrap();
    let needle = b"\"format_version\":\"1\"";
    let at = bytes.windows(needle.len()).position(|w| w == needle).expect("version in header");
    // Same length, so the header size stays right.
    bytes[at + needle.len() - 2] = b'9';
    std::fs::write(&path, &bytes).unwrap();
    let err = checkpoint::load(&path, &shape(), OptimizerConfig::default()).unwrap_err();
    assert!(matches!(err, CheckpointError::Version { found: 9, supported: 1, .. }), "{err}");
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn the_same_model_always_gives_the_same_bytes() {
    // Each HashMap gets its own random order, so without a canonical header
    // two saves of one model would differ (they did, before).
    let dir = tempdir("bytes");
    let (path, _) = saved(&dir);
    let first = std::fs::read(&path).unwrap();
    for _ in 0..8 {
        saved(&dir);
        assert_eq!(std::fs::read(&path).unwrap(), first);
    }
    // And it is still a valid safetensors file with its 8-byte-aligned header.
    let header_len = u64::from_le_bytes(first[..8].try_into().unwrap()) as usize;
    assert_eq!(header_len % 8, 0);
    assert!(checkpoint::read(&path).is_ok());
    std::fs::remove_dir_all(dir).ok();
}
