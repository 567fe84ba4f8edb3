//! Names the commit the binary was built from (`git describe --always
//! --tags --dirty` of HEAD, or "no git"), for the records a study writes.
//! The binary's own SHA-256, which it reads at run time, pins the exact
//! build; this says where in the history it came from.
//!
//! Cargo runs this again only when a file it was told of changes: HEAD,
//! the branch HEAD names (loose or packed) and the index, found by asking
//! git, so that a worktree (whose `.git` is a file) or a commit on the
//! branch never leaves an old name in a new binary; and the workspace's
//! sources, so that `-dirty` is said of a binary built from edited files.

use std::path::PathBuf;
use std::process::Command;

/// What `git args` prints, trimmed; none if git is missing or fails.
fn git(args: &[&str]) -> Option<String> {
    Command::new("git")
        .args(args)
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|s| !s.is_empty())
}

fn main() {
    let described =
        git(&["describe", "--always", "--tags", "--dirty"]).unwrap_or_else(|| "no git".into());
    println!("cargo:rustc-env=MIRL_GIT_DESCRIBE={described}");
    println!("cargo:rerun-if-changed=build.rs");
    for sources in ["../../crates", "../../Cargo.toml", "../../Cargo.lock"] {
        println!("cargo:rerun-if-changed={sources}");
    }
    let dir = |flag: &str| git(&["rev-parse", flag]).map(PathBuf::from);
    let (Some(git_dir), Some(common)) = (dir("--absolute-git-dir"), dir("--git-common-dir")) else {
        return;
    };
    // --git-common-dir may be relative to the working directory.
    let common = if common.is_absolute() {
        common
    } else {
        std::env::current_dir().map(|d| d.join(&common)).unwrap_or(common)
    };
    let mut watched = vec![git_dir.join("HEAD"), git_dir.join("index"), common.join("packed-refs")];
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        watched.push(common.join(branch));
    }
    for file in watched.into_iter().filter(|f| f.exists()) {
        println!("cargo:rerun-if-changed={}", file.display());
    }
}
