//! Smoke tests of the real `mirl` binary: each command a newcomer runs.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

mod experiments;
mod robots;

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

/// The binary run in `dir` (not the repository: no `configs/` at hand).
fn mirl_in(dir: &Path, args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_mirl"))
        .args(args)
        .current_dir(dir)
        .output()
        .expect("the mirl binary runs")
}

fn text(bytes: &[u8]) -> String {
    String::from_utf8_lossy(bytes).into_owned()
}

#[test]
fn the_binary_works_from_an_empty_folder() {
    let dir = std::env::temp_dir().join(format!("mirl-cli-empty-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // The built-in config is the paper's.
    let out = mirl_in(&dir, &["config", "show"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let shown = text(&out.stdout);
    let paper = std::fs::read_to_string(repo().join("configs/paper.toml")).unwrap();
    let built_in = mirl::Config::from_toml(&shown, Path::new("shown")).unwrap();
    let file = mirl::Config::from_toml(&paper, Path::new("paper.toml")).unwrap();
    assert_eq!(built_in, file);
    assert!(shown.contains("[experiment]"), "{shown}");
    // A smoke reproduction with an absolute config path writes its run folder here.
    let smoke = repo().join("configs/smoke.toml").canonicalize().unwrap();
    let out = mirl_in(
        &dir,
        &["reproduce", "--config", smoke.to_str().unwrap(), "--seeds", "1", "--quiet"],
    );
    assert!(out.status.success(), "{}", text(&out.stderr));
    let runs: Vec<_> = std::fs::read_dir(dir.join("runs")).unwrap().collect();
    assert_eq!(runs.len(), 1);
    let run = runs[0].as_ref().unwrap().path();
    assert!(run.join("summary.md").is_file() && run.join("results.json").is_file());
    let _ = std::fs::remove_dir_all(&dir);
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
    assert_eq!(stdout, text(&mirl(&["demo", "--no-colour", "--seed", "3"]).stdout));
}

#[test]
fn demo_of_a_pretraining_task() {
    let out = mirl(&["demo", "--no-colour", "--task", "apple"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("pick-apple"));
    let out = mirl(&["demo", "--task", "banana"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("no task \"banana\""), "{}", text(&out.stderr));
}

#[test]
fn bench_env_prints_one_json_line() {
    let out = mirl(&["bench", "env", "--seconds", "0.02", "--repeats", "1", "--copies", "4"]);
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
fn bench_planners_measures_against_the_oracle_or_past_its_reach_the_better_heuristic() {
    for (config, reference, planners) in [
        ("configs/paper.toml", "oracle", vec!["oracle", "greedy", "beam-8"]),
        ("configs/beyond-oracle.toml", "better heuristic", vec!["greedy", "beam-8"]),
    ] {
        let args = ["bench", "planners", "--config", config, "--episodes", "6", "--width", "8"];
        let out = mirl(&args);
        assert!(out.status.success(), "{}", text(&out.stderr));
        let report: serde_json::Value = serde_json::from_str(&text(&out.stdout)).unwrap();
        assert_eq!(report["reference"], reference, "{config}");
        let names: Vec<&str> = report["planners"]
            .as_array()
            .unwrap()
            .iter()
            .map(|p| p["planner"].as_str().unwrap())
            .collect();
        assert_eq!(names, planners, "{config}");
        for p in report["planners"].as_array().unwrap() {
            let percent = p["percent_of_reference"].as_f64().unwrap();
            assert!(percent > 0.0 && percent <= 100.0 + 1e-9, "{config}: {p}");
        }
        assert!(text(&out.stderr).contains("% of ref"), "the table for people");
    }
    let out = mirl(&["bench", "planners", "--width", "0"]);
    assert!(!out.status.success());
    assert!(text(&out.stderr).contains("--width must be at least 1"), "{}", text(&out.stderr));
}

#[test]
fn a_run_that_cannot_fit_the_address_space_limit_is_refused_before_it_starts() {
    // Issue 23: 64 workers and 10^6 particles passed `config check` with an
    // estimate of 46.6 MiB, then aborted under a 1 GiB limit ("memory
    // allocation of 12000000 bytes failed"). Under `ulimit -v` the estimate
    // is held against the address space the process may use.
    let dir = scratch("address-space");
    let big = dir.join("big.toml");
    std::fs::write(
        &big,
        "[personalise]\nworkers = 64\n\n[personalise.infer]\nparticles = 1000000\n",
    )
    .unwrap();
    let under_limit = |args: &[&str]| {
        Command::new("sh")
            .arg("-c")
            .arg("ulimit -v 1048576 && exec \"$0\" \"$@\"")
            .arg(env!("CARGO_BIN_EXE_mirl"))
            .args(args)
            .current_dir(repo())
            .output()
            .unwrap()
    };
    let out = under_limit(&["config", "check", big.to_str().unwrap()]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.starts_with("error: "), "{stderr}");
    for needle in
        ["address-space limit (ulimit -v)", "personalise.infer.particles", "personalise.workers"]
    {
        assert!(stderr.contains(needle), "{needle}: {stderr}");
    }
    // The study itself stops there too, before it allocates anything.
    let out = under_limit(&["exp", "personalise", "--config", big.to_str().unwrap(), "--quiet"]);
    let stderr = text(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("address-space limit") && !stderr.contains("memory allocation"));
    // A config that fits passes under the same limit.
    let out = under_limit(&["config", "check", "configs/personalise-smoke.toml"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    std::fs::remove_dir_all(&dir).ok();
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
    assert!(mirl(&["config", "check", "configs/paper.toml"]).status.success());
    std::fs::remove_dir_all(&dir).ok();
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn only_run_folder(out: &Path) -> PathBuf {
    let mut dirs: Vec<PathBuf> =
        std::fs::read_dir(out).unwrap().map(|e| e.unwrap().path()).filter(|p| p.is_dir()).collect();
    assert_eq!(dirs.len(), 1, "{dirs:?}");
    dirs.pop().unwrap()
}

#[test]
fn reproduce_smoke_writes_every_file_and_is_deterministic() {
    let config = mirl::Config::load(&repo().join("configs/smoke.toml")).unwrap();
    let mut runs = Vec::new();
    for name in ["smoke-a", "smoke-b"] {
        let out = scratch(name);
        let result = mirl(&[
            "reproduce",
            "--config",
            "configs/smoke.toml",
            "--out",
            out.to_str().unwrap(),
            "--quiet",
        ]);
        assert!(result.status.success(), "{}", text(&result.stderr));
        let stdout = text(&result.stdout);
        assert!(stdout.contains("steps to  90 %"), "{stdout}");
        let run = only_run_folder(&out);
        for file in mirl::experiment::paper::expected_files(&config) {
            let path = run.join(&file);
            let len = std::fs::metadata(&path).map(|m| m.len()).unwrap_or(0);
            assert!(len > 0, "{} is missing or empty", path.display());
        }
        runs.push(run);
    }
    let (a, b) = (&runs[0], &runs[1]);
    // Same config and seeds: byte-identical metrics and results.
    for file in [
        "results.json",
        "curves.csv",
        "summary.md",
        "seed-0/pretrain.csv",
        "seed-1/finetune.csv",
        "seed-1/baseline.csv",
    ] {
        assert_eq!(
            std::fs::read(a.join(file)).unwrap(),
            std::fs::read(b.join(file)).unwrap(),
            "{file} differs"
        );
    }
    let results: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(a.join("results.json")).unwrap()).unwrap();
    assert_eq!(results["per_seed"].as_array().unwrap().len(), 2);
    for key in
        ["mean_curve_thresholds", "distributions", "tv", "pretrained_target_share", "failed_seeds"]
    {
        assert!(!results["aggregate"][key].is_null(), "aggregate.{key}");
    }
    let seed = &results["per_seed"][0];
    for key in ["pretrained_on_tasks", "pretrained_on_user", "finetuned", "baseline_robot"] {
        for mode in ["stochastic", "greedy"] {
            let d = seed[key][mode]["distribution"].as_array().unwrap();
            let total: f64 = d.iter().map(|v| v.as_f64().unwrap()).sum();
            assert!(total == 0.0 || (total - 1.0).abs() < 1e-9, "{key}.{mode}: {total}");
        }
    }
    assert_eq!(seed["thresholds"].as_array().unwrap().len(), 3);
    let csv = std::fs::read_to_string(a.join("seed-0/finetune.csv")).unwrap();
    assert!(csv.starts_with(
        "env_steps,episodes,smoothed_return,policy_loss,value_loss,entropy,grad_norm\n"
    ));
    assert_eq!(csv.lines().count(), 1 + 10, "a row every 2000 of 20000 steps");
    assert!(std::fs::read(a.join("fig2a_learning_curves.png")).unwrap().starts_with(b"\x89PNG"));
    assert!(std::fs::read_to_string(a.join("fig2b_distribution.svg")).unwrap().contains("<svg"));
    let summary = std::fs::read_to_string(a.join("summary.md")).unwrap();
    assert!(summary.contains("51.4 / 27.3 / 21.3") && summary.contains("## Failed seeds"));
    for run in runs {
        std::fs::remove_dir_all(run.parent().unwrap()).ok();
    }
}

#[test]
fn single_phases_and_eval_chain_together() {
    let out = scratch("phases");
    let dir = out.to_str().unwrap();
    let pre = mirl(&["pretrain", "--config", "configs/smoke.toml", "--out", dir]);
    assert!(pre.status.success(), "{}", text(&pre.stderr));
    let model = out.join("pretrain.safetensors");
    let ft = mirl(&[
        "finetune",
        "--config",
        "configs/smoke.toml",
        "--out",
        dir,
        "--model",
        model.to_str().unwrap(),
    ]);
    assert!(ft.status.success(), "{}", text(&ft.stderr));
    let ev = mirl(&[
        "eval",
        "--config",
        "configs/smoke.toml",
        "--model",
        out.join("finetune.safetensors").to_str().unwrap(),
    ]);
    assert!(ev.status.success(), "{}", text(&ev.stderr));
    assert!(text(&ev.stdout).contains("collected: strawberry"), "{}", text(&ev.stdout));
    let ev = mirl(&[
        "eval",
        "--config",
        "configs/smoke.toml",
        "--tasks",
        "pretraining",
        "--model",
        model.to_str().unwrap(),
    ]);
    assert!(text(&ev.stdout).contains("target share"), "{}", text(&ev.stdout));
    // A broken checkpoint: a clear error, no panic.
    std::fs::write(out.join("broken.safetensors"), b"\x10\x00\x00\x00\x00\x00\x00\x00{}").unwrap();
    let ev = mirl(&[
        "eval",
        "--config",
        "configs/smoke.toml",
        "--model",
        out.join("broken.safetensors").to_str().unwrap(),
    ]);
    assert!(!ev.status.success());
    let stderr = text(&ev.stderr);
    assert!(stderr.starts_with("error: ") && !stderr.contains("panicked"), "{stderr}");
    // A checkpoint from another world.
    let other = out.join("other.toml");
    std::fs::write(&other, "[world]\nwidth = 5\n").unwrap();
    let ev =
        mirl(&["eval", "--config", other.to_str().unwrap(), "--model", model.to_str().unwrap()]);
    assert!(text(&ev.stderr).contains("observation length"), "{}", text(&ev.stderr));
    // A rollout needs a robot that chooses fruits.
    let ev = mirl(&["eval", "--model", model.to_str().unwrap(), "--rollout", "3"]);
    assert!(text(&ev.stderr).contains("a rollout needs a set robot"), "{}", text(&ev.stderr));
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn a_reader_that_stops_early_ends_a_command_quietly() {
    // `mirl exp list | head -1`: the pipe closes after the first line.
    let mut child = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .args(["exp", "list"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    drop(child.stdout.take());
    let out = child.wait_with_output().unwrap();
    let stderr = text(&out.stderr);
    assert!(!stderr.contains("panicked"), "{stderr}");
}
