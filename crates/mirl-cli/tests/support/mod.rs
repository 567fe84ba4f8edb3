//! What the `mirl serve` tests share: the repository, scratch folders and a
//! small pre-trained robot.

use std::path::{Path, PathBuf};
use std::process::Command;

pub fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// An empty folder of the temp dir, `mirl-<name>-<pid>`.
pub fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// A small pre-trained robot (the smoke config's budget) in `dir/model/`.
pub fn model(dir: &Path) -> PathBuf {
    let out = dir.join("model");
    let status = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["pretrain", "--config", "configs/smoke.toml", "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    out.join("pretrain.safetensors")
}
