//! Names the commit the binary was built from (`git describe --always
//! --tags` of HEAD, or "no git"), for the records a study writes. The
//! binary's own SHA-256, which it reads at run time, pins the exact build;
//! this says where in the history it came from.

use std::path::Path;
use std::process::Command;

fn main() {
    let described = Command::new("git")
        .args(["describe", "--always", "--tags"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).trim().to_string())
        .filter(|d| !d.is_empty())
        .unwrap_or_else(|| "no git".into());
    println!("cargo:rustc-env=MIRL_GIT_DESCRIBE={described}");
    println!("cargo:rerun-if-changed=build.rs");
    // A new commit moves HEAD (or the branch it names) and rewrites the index.
    for file in ["../../.git/HEAD", "../../.git/index"] {
        if Path::new(file).exists() {
            println!("cargo:rerun-if-changed={file}");
        }
    }
}
