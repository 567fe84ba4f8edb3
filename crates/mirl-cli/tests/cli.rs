//! Smoke tests of the real `mirl` binary: each command a newcomer runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn mirl(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mirl"))
        .args(args)
        .current_dir(repo())
        .output()
        .expect("the mirl binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn demo_shows_one_episode() {
    let out = mirl(&["demo", "--no-colour", "--seed", "3"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert!(stdout.contains("@ robot"), "{stdout}");
    assert!(
        stdout.contains("Episode truncated after 50 steps")
            || stdout.contains("Episode terminated")
    );
    // Same seed, same episode.
    assert_eq!(
        stdout,
        text(&mirl(&["demo", "--no-colour", "--seed", "3"]).stdout)
    );
}

#[test]
fn demo_of_a_pretraining_task() {
    let out = mirl(&["demo", "--no-colour", "--task", "apple"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("pick-apple"));
    let out = mirl(&["demo", "--task", "banana"]);
    assert!(!out.status.success());
    assert!(
        text(&out.stderr).contains("no task \"banana\""),
        "{}",
        text(&out.stderr)
    );
}

#[test]
fn bench_env_prints_one_json_line() {
    let out = mirl(&[
        "bench",
        "env",
        "--seconds",
        "0.02",
        "--repeats",
        "1",
        "--copies",
        "4",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let stdout = text(&out.stdout);
    assert_eq!(stdout.lines().count(), 1);
    let report: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    assert_eq!(report["bench"], "env");
    assert_eq!(report["vec_copies"], 4);
    for key in ["single_grid", "single_egocentric", "vec_grid"] {
        assert!(report[key]["median"].as_f64().unwrap() > 0.0, "{key}");
    }
}

#[test]
fn bad_configs_get_clear_errors() {
    let dir = std::env::temp_dir().join(format!("mirl-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let cases = [
        ("[world]\nwidth = 0\n", "world.width"),
        ("[world]\nwalls = [[9, 9]]\n", "world.walls[0]"),
        ("[wrold]\n", "unknown field"),
        ("[world]\nwidth = \"eight\"\n", "invalid type"),
        ("[world]\nobservation = \"pixels\"\n", "unknown variant"),
    ];
    for (i, (body, needle)) in cases.iter().enumerate() {
        let path = dir.join(format!("bad{i}.toml"));
        std::fs::write(&path, body).unwrap();
        let out = mirl(&["config", "check", path.to_str().unwrap()]);
        let stderr = text(&out.stderr);
        assert!(!out.status.success(), "{body:?} was accepted");
        assert!(stderr.contains(needle), "{body:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
    }
    let out = mirl(&["config", "check", "no/such/file.toml"]);
    assert!(text(&out.stderr).contains("cannot read the config file"));
    assert!(
        mirl(&["config", "check", "configs/paper.toml"])
            .status
            .success()
    );
    std::fs::remove_dir_all(&dir).ok();
}
