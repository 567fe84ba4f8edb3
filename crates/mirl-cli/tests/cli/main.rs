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

/// `mirl exp personalise --config CONFIG --out OUT --quiet`, which must
/// succeed: its run folder, its `personalise.json` and what it printed.
fn personalise_study(config: &str, out: &Path) -> (PathBuf, serde_json::Value, String) {
    let run = mirl(&[
        "exp",
        "personalise",
        "--config",
        config,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let first = only_run_folder(out);
    let json = std::fs::read_to_string(first.join("personalise.json")).unwrap();
    (first, serde_json::from_str(&json).unwrap(), text(&run.stdout))
}

/// `mirl exp personalise` of the repository's `config` with `from`
/// replaced by `to`, which it must refuse: what it says.
fn refused_study(config: &str, (from, to): (&str, &str), out: &Path) -> String {
    let text_of = std::fs::read_to_string(repo().join(config)).unwrap();
    assert!(text_of.contains(from), "{config} has no {from:?} to replace");
    let name = Path::new(config).file_stem().unwrap().to_string_lossy();
    let bad = std::env::temp_dir().join(format!("mirl-bad-{name}-{}.toml", std::process::id()));
    std::fs::write(&bad, text_of.replace(from, to)).unwrap();
    let args = ["exp", "personalise", "--config", bad.to_str().unwrap(), "--out"];
    let refused = mirl(&[&args[..], &[out.to_str().unwrap()]].concat());
    std::fs::remove_file(&bad).ok();
    assert!(!refused.status.success());
    text(&refused.stderr)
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
fn a_robot_for_any_preference_is_evaluated_on_held_out_profiles() {
    let out = scratch("universal");
    let config = out.join("universal-smoke.toml");
    let mut text_config = std::fs::read_to_string(repo().join("configs/universal.toml")).unwrap();
    assert!(text_config.contains("pretrain_steps = 60_000_000"), "the budget this test shrinks");
    text_config = text_config
        .replace("pretrain_steps = 60_000_000", "pretrain_steps = 8_000")
        .replace("eval_episodes = 1000", "eval_episodes = 200");
    std::fs::write(&config, text_config).unwrap();
    let pre =
        mirl(&["pretrain", "--config", config.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    assert!(pre.status.success(), "{}", text(&pre.stderr));
    // As it learns, it is measured on held-out profiles: every tenth of the budget.
    let said = text(&pre.stdout);
    let measured = said.matches("% of the oracle, told 20 held-out profiles").count();
    assert!((9..=11).contains(&measured), "{measured} measurements: {said}");
    let model = out.join("pretrain.safetensors");
    let ev = mirl(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--tasks",
        "held-out",
        "--profiles",
        "10",
    ]);
    assert!(ev.status.success(), "{}", text(&ev.stderr));
    let stdout = text(&ev.stdout);
    assert!(stdout.contains("told 10 held-out profiles") && stdout.contains("pooled"), "{stdout}");
    assert!(stdout.contains("% of it"), "the oracle is reported: {stdout}");
    let bad = mirl(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--tasks",
        "held-out",
        "--profiles",
        "0",
    ]);
    assert!(text(&bad.stderr).contains("--profiles must be at least 1"), "{}", text(&bad.stderr));
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn the_personalise_study_distils_set_robots_and_infer_personalises_them() {
    let out = scratch("personalise-set");
    let (first, json, stdout) = personalise_study("configs/personalise-set-smoke.toml", &out);
    assert!(stdout.contains("distilling 2 seeds' set robots"), "{stdout}");
    for file in ["personalise.md", "seed-0/pretrain.safetensors", "seed-1/pretrain-rounds.csv"] {
        assert!(first.join(file).is_file(), "{file} missing");
    }
    let pretraining = json["pretraining"].as_array().unwrap();
    assert!(pretraining.iter().all(|p| p["robot"] == "set" && p["steps"] == 9000), "{json}");
    // Told the truth, a distilled robot is near the oracle; the rows are infer's.
    let told = json["told_truth_overall"]["ratio"]["value"].as_f64().unwrap();
    assert!(told > 0.8, "told the truth: {told}");
    assert_eq!(json["rows"].as_array().unwrap().len(), 4);
    let md = std::fs::read_to_string(first.join("personalise.md")).unwrap();
    assert!(md.contains("| 0 | set | 9000 |"), "{md}");
    // The study's robot is a file `mirl eval` takes.
    let model = first.join("seed-0/pretrain.safetensors");
    let ev =
        mirl(&["eval", "--model", model.to_str().unwrap(), "--profiles", "4", "--episodes", "4"]);
    assert!(ev.status.success(), "{}", text(&ev.stderr));
    assert!(text(&ev.stdout).contains("one it was trained on"), "{}", text(&ev.stdout));
    // Fine-tuning a set robot is refused before anything runs, by name.
    let a2c_too = ("learners = [\"infer\"]", "learners = [\"infer\", \"a2c\"]");
    let err = refused_study("configs/personalise-set-smoke.toml", a2c_too, &out);
    assert!(err.contains("learners") && err.contains("set robot"), "{err}");
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn the_personalise_study_runs_people_who_are_not_the_model() {
    let out = scratch("people");
    let (first, json, _) = personalise_study("configs/people-smoke.toml", &out);
    let people: Vec<&str> =
        json["rows"].as_array().unwrap().iter().filter_map(|r| r["person"].as_str()).collect();
    for person in ["graded", "judges-moves", "positive-bias", "tiring", "varied-delay"] {
        assert_eq!(people.iter().filter(|&&p| p == person).count(), 2, "{person}: {people:?}");
    }
    let md = std::fs::read_to_string(first.join("personalise.md")).unwrap();
    assert!(md.contains("| infer, Thompson | judges-moves |"), "{md}");
    // A person model's setting that is not one is refused by its path.
    let custom = "{ name = \"w\", model = \"graded\", params = { temp = 1.0 }, faults = { \
                  feedback_probability = 0.8, flip_probability = 0.05, delay = { kind = \
                  \"fixed\", seconds = 0.5 }, step_seconds = 0.25 } }";
    let added = format!("\"varied-delay\", {custom}]");
    let err = refused_study("configs/people-smoke.toml", ("\"varied-delay\"]", &added), &out);
    assert!(err.contains("personalise.presets[5].params") && err.contains("`temp`"), "{err}");
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn the_personalise_study_writes_every_file_and_reuses_robots() {
    let out = scratch("personalise");
    let dir = out.to_str().unwrap();
    let run = mirl(&[
        "exp",
        "personalise",
        "--config",
        "configs/personalise-smoke.toml",
        "--out",
        dir,
        "--quiet",
    ]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    let first: PathBuf = std::fs::read_dir(&out).unwrap().next().unwrap().unwrap().path();
    for file in [
        "personalise.md",
        "personalise.json",
        "personalise.csv",
        "personalise-runs.csv",
        "fig_personalise.png",
        "fig_personalise.svg",
        "config.toml",
        "seed-0/pretrain.safetensors",
        "seed-1/pretrain.safetensors",
    ] {
        assert!(first.join(file).is_file(), "{file} missing");
    }
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(first.join("personalise.json")).unwrap())
            .unwrap();
    // infer x 2 explorations x 2 people, and a2c and tamer taught by the
    // attentive person; each row over 2 seeds x the profiles that like something.
    assert_eq!(json["rows"].as_array().unwrap().len(), 6);
    let runs = json["runs"].as_array().unwrap();
    for learner in ["infer", "a2c", "tamer"] {
        let theirs: Vec<_> = runs.iter().filter(|r| r["method"]["learner"] == learner).collect();
        assert!(!theirs.is_empty(), "no {learner} runs");
        // Every run reaches its last checkpoint (10 signals) within its
        // budget: every signal to 5, then 7 and 10.
        assert!(
            theirs.iter().all(|r| r["checkpoints"].as_array().unwrap().len() == 8),
            "{learner}"
        );
    }
    let md = std::fs::read_to_string(first.join("personalise.md")).unwrap();
    assert!(md.contains("a2c fine-tuning (paper)") && md.contains("Deep TAMER"), "{md}");
    // The robot: each seed's robot told each profile's weights (changes-mind apart).
    let ceiling = json["told_truth"].as_array().unwrap();
    assert_eq!(ceiling.len(), 2);
    for c in ceiling {
        let seed = &c["seed"];
        let mut profiles: Vec<&str> = runs
            .iter()
            .filter(|r| &r["seed"] == seed && r["profile"] != "changes-mind")
            .map(|r| r["profile"].as_str().unwrap())
            .collect();
        profiles.sort_unstable();
        profiles.dedup();
        let told = c["profiles"].as_array().unwrap();
        assert_eq!(told.len(), profiles.len(), "{c}");
        assert!(told.iter().all(|p| p["oracle_return"].as_f64().is_some_and(|o| o > 0.0)));
    }
    assert!(md.contains("**The robot**: each robot told each profile's true weights"), "{md}");
    assert!(md.contains("**The inference**: the exact planner"), "{md}");
    // Every record names what made it.
    let provenance = &json["provenance"];
    assert_eq!(provenance["config_sha256"].as_str().unwrap().len(), 64);
    assert!(provenance["code"].as_str().unwrap().starts_with("mirl "), "{provenance}");
    assert_eq!(provenance["robots"].as_array().unwrap().len(), 2);
    assert!(runs.iter().any(|r| r["profile"] == "changes-mind"));
    assert!(runs.iter().all(|r| r["checkpoints"][0]["signals"] == 0));
    // The same robots again, from the first run: no pre-training.
    let again = mirl(&[
        "exp",
        "personalise",
        "--config",
        "configs/personalise-smoke.toml",
        "--pretrained",
        first.to_str().unwrap(),
        "--out",
        dir,
        "--quiet",
    ]);
    assert!(again.status.success(), "{}", text(&again.stderr));
    assert!(text(&again.stdout).contains("robots from"), "{}", text(&again.stdout));
    // The same robots, the same ceiling, to the bit.
    let second: PathBuf = std::fs::read_dir(&out)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| *p != first)
        .expect("the second run's folder");
    let json2: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(second.join("personalise.json")).unwrap())
            .unwrap();
    assert_eq!(json2["told_truth"], json["told_truth"]);
    assert_eq!(json2["provenance"]["robots"], json["provenance"]["robots"]);
    // The run's config says where its robots came from.
    let config2 = std::fs::read_to_string(second.join("config.toml")).unwrap();
    assert!(config2.contains("pretrained = "), "{config2}");
    // A paper config cannot run the study: its robot is not told the weights.
    let refused =
        mirl(&["exp", "personalise", "--config", "configs/smoke.toml", "--out", dir, "--quiet"]);
    assert!(!refused.status.success());
    assert!(text(&refused.stderr).contains("pretrain_tasks"), "{}", text(&refused.stderr));
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn exp_list_names_the_paper_experiment_then_the_learners_and_person_models() {
    let out = mirl(&["exp", "list"]);
    let listed = text(&out.stdout);
    assert!(listed.starts_with("paper"), "{listed}");
    for line in ["  a2c ", "  tamer ", "  infer ", "  binary ", "  graded ", "  judges-moves "] {
        assert!(listed.contains(line), "{line:?} not in {listed}");
    }
    // Every preset by name, with its model.
    for line in ["  attentive     model binary", "  positive-bias model positive-bias"] {
        assert!(listed.contains(line), "{line:?} not in {listed}");
    }
}

#[test]
fn the_teachers_study_smoke_writes_its_table_and_figure() {
    let out = scratch("teachers");
    let result = mirl(&[
        "exp",
        "teachers",
        "--config",
        "configs/teachers-smoke.toml",
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(result.status.success(), "{}", text(&result.stderr));
    let run = only_run_folder(&out);
    let table = std::fs::read_to_string(run.join("teachers.md")).unwrap();
    // 2 learners x 2 starts x 5 presets.
    assert_eq!(
        table.lines().filter(|l| l.starts_with("| a2c |") || l.starts_with("| tamer |")).count(),
        20,
        "{table}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("teachers.json")).unwrap()).unwrap();
    let runs = json["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 40);
    assert!(runs.iter().all(|r| r["signals"].as_u64().is_some()));
    // A sparse person gives fewer signals than an ideal one, on the same learner, start and seed.
    let signals = |preset: &str| -> u64 {
        runs.iter()
            .filter(|r| r["preset"] == preset && r["learner"] == "a2c" && r["start"] == "scratch")
            .map(|r| r["signals"].as_u64().unwrap())
            .sum()
    };
    assert!(
        signals("sparse") * 3 < signals("ideal"),
        "sparse {} vs ideal {}",
        signals("sparse"),
        signals("ideal")
    );
    assert!(std::fs::read(run.join("fig_signals.png")).unwrap().starts_with(b"\x89PNG"));
    std::fs::remove_dir_all(out).ok();
}

/// A scripted session (through the library: the screen needs a terminal)
/// from a robot pre-trained by `config`: a person who approves picks of
/// type `liked` and disapproves the others, for `steps` steps, saving at
/// step 100; returns the log's path, the pre-trained model's and what the
/// session finished with.
fn scripted_session(
    out: &Path,
    config: &str,
    learner: mirl::Learner,
    liked: usize,
    steps: usize,
) -> (PathBuf, PathBuf, mirl::session::Finished) {
    use mirl::session::{LiveSession, SessionOptions, Shown};
    let pre = mirl(&["pretrain", "--config", config, "--out", out.to_str().unwrap()]);
    assert!(pre.status.success(), "{}", text(&pre.stderr));
    let model = out.join("pretrain.safetensors");
    let config = mirl::Config::load(&repo().join(config)).unwrap();
    let log = out.join("feedback.jsonl");
    let mut session = LiveSession::start(SessionOptions {
        config,
        learner,
        model_path: model.clone(),
        log_path: log.clone(),
        checkpoint_path: out.join("personalised.safetensors"),
        env_seed: 1,
        learner_seed: 2,
        learner_delay: std::time::Duration::ZERO,
        lockstep: true,
    })
    .unwrap();
    let mut t = 0.0;
    for i in 0..steps {
        t += 0.25;
        if let Shown::Step { picked: Some(kind), .. } = session.advance(t).unwrap() {
            session.signal(if kind == liked { 1.0 } else { -1.0 }, t + 0.4).unwrap();
        }
        if i == 100 {
            session.save(t + 0.1).unwrap();
        }
    }
    let finished = session.finish(t + 0.5).unwrap();
    (log, model, finished)
}

#[test]
fn eval_scores_a_personalised_robot_by_what_it_was_taught_or_by_weights() {
    // Issue 23: a person taught "only apples"; `mirl eval` scored the
    // robot by the config's task (the paper's 0.6 / 0.3 / 0.1). Now by its
    // inferred preference, or a person's own with --weights, and it says which.
    let out = scratch("eval-taught");
    let (_, _, finished) =
        scripted_session(&out, "configs/personalise-smoke.toml", mirl::Learner::INFER, 1, 600);
    let checkpoint = out.join("personalised.safetensors");
    let (mean, _) = finished.belief.unwrap();
    assert!(mean[1] > 0.0 && mean[0] < 0.0 && mean[2] < 0.0, "{mean:?}");
    let model = checkpoint.to_str().unwrap();
    let taught = mirl(&["eval", "--model", model, "--episodes", "32"]);
    let stdout = text(&taught.stdout);
    assert!(taught.status.success(), "{}", text(&taught.stderr));
    assert!(stdout.contains("scored by the preference it was taught"), "{stdout}");
    assert!(stdout.contains("pass --weights"), "{stdout}");
    let theirs = mirl(&["eval", "--model", model, "--episodes", "32", "--weights", "-1,1,-1"]);
    let stdout2 = text(&theirs.stdout);
    assert!(theirs.status.success(), "{}", text(&theirs.stderr));
    assert!(stdout2.contains("scored by your --weights: (-1.00, +1.00, -1.00)"), "{stdout2}");
    // Scored by "only apples", the oracle picks the 2 apples of this world.
    assert!(
        stdout2.contains("oracle (the best return of each of these episodes) 2.000"),
        "{stdout2}"
    );
    for (weights, needle) in
        [("1,2", "has 2 weights; this world has 3"), ("1,x,0", "is not a number")]
    {
        let bad = mirl(&["eval", "--model", model, "--weights", weights]);
        assert!(
            !bad.status.success() && text(&bad.stderr).contains(needle),
            "{}",
            text(&bad.stderr)
        );
    }
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn ppo_from_a_robot_is_asked_of_ppo_alone_and_of_a_set_robot() {
    let wrong = mirl(&["pretrain", "--recipe", "distill", "--init", "robot.safetensors"]);
    assert!(!wrong.status.success());
    assert!(text(&wrong.stderr).contains("use it with --recipe ppo"), "{}", text(&wrong.stderr));
    let missing = mirl(&["pretrain", "--recipe", "ppo", "--init", "nowhere.safetensors"]);
    assert!(!missing.status.success());
    let err = text(&missing.stderr);
    assert!(err.contains("--init nowhere.safetensors is not a set robot"), "{err}");
}

#[test]
fn eval_tells_a_personalised_set_robot_what_it_was_taught_and_scores_it() {
    // A set robot distilled by the CLI, taught "only apples" in a session
    // of infer; `mirl eval` of its personalised file tells it the inferred
    // preference and scores it under --weights (or the config's task).
    use mirl::session::{LiveSession, SessionOptions, Shown};
    let out = scratch("eval-set-taught");
    let config_path = "configs/personalise-set-smoke.toml";
    let pre = mirl(&[
        "pretrain",
        "--recipe",
        "distill",
        "--config",
        config_path,
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(pre.status.success(), "{}", text(&pre.stderr));
    let model = out.join("pretrain.safetensors");
    let checkpoint = out.join("personalised.safetensors");
    let mut session = LiveSession::start(SessionOptions {
        config: mirl::Config::load(&repo().join(config_path)).unwrap(),
        learner: mirl::Learner::INFER,
        model_path: model.clone(),
        log_path: out.join("feedback.jsonl"),
        checkpoint_path: checkpoint.clone(),
        env_seed: 1,
        learner_seed: 2,
        learner_delay: std::time::Duration::ZERO,
        lockstep: true,
    })
    .unwrap();
    let mut t = 0.0;
    for _ in 0..600 {
        t += 0.25;
        if let Shown::Step { picked: Some(kind), .. } = session.advance(t).unwrap() {
            session.signal(if kind == 1 { 1.0 } else { -1.0 }, t + 0.4).unwrap();
        }
    }
    let finished = session.finish(t + 0.5).unwrap();
    let (mean, _) = finished.belief.unwrap();
    assert!(mean[1] > 0.0 && mean[0] < 0.0 && mean[2] < 0.0, "{mean:?}");
    let file = checkpoint.to_str().unwrap();
    let apples = mirl(&["eval", "--model", file, "--episodes", "16", "--weights", "-1,1,-1"]);
    let stdout = text(&apples.stdout);
    assert!(apples.status.success(), "{}", text(&apples.stderr));
    assert!(stdout.contains("told the preference it was taught"), "{stdout}");
    assert!(stdout.contains("scored under your --weights [-1.0, 1.0, -1.0]"), "{stdout}");
    // Taught apples, it earns most of what the oracle earns for apples.
    let share: f64 = stdout
        .split(" % of the oracle's return")
        .next()
        .and_then(|before| before.split_whitespace().last())
        .and_then(|v| v.parse().ok())
        .unwrap_or_else(|| panic!("no share in {stdout}"));
    assert!(share > 80.0, "{stdout}");
    // Without --weights, the config's task scores it.
    let task = mirl(&["eval", "--model", file, "--episodes", "16"]);
    assert!(
        text(&task.stdout).contains("the config's personalisation task"),
        "{}",
        text(&task.stdout)
    );
    let wrong = mirl(&["eval", "--model", file, "--weights", "1,2"]);
    assert!(!wrong.status.success() && text(&wrong.stderr).contains("has 2 weights"));
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn replay_rebuilds_a_sessions_checkpoint_and_refuses_bad_logs() {
    let out = scratch("replay");
    let (log, model, _) = scripted_session(&out, "configs/smoke.toml", mirl::Learner::A2C, 0, 300);
    let run = mirl(&["replay", log.to_str().unwrap(), "--model", model.to_str().unwrap()]);
    let stdout = text(&run.stdout);
    assert!(run.status.success(), "{}{stdout}", text(&run.stderr));
    assert_eq!(stdout.matches("reproduced bit for bit").count(), 2, "{stdout}");
    let replayed = out.join("feedback.replay-a2c.safetensors");
    assert_eq!(
        std::fs::read(&replayed).unwrap(),
        std::fs::read(out.join("personalised.safetensors")).unwrap()
    );
    // The replayed checkpoint evaluates with the config stored in it.
    let ev = mirl(&["eval", "--model", replayed.to_str().unwrap(), "--episodes", "16"]);
    assert!(ev.status.success(), "{}", text(&ev.stderr));
    assert!(text(&ev.stdout).contains("teach-a2c phase"), "{}", text(&ev.stdout));
    // Into the other learner: written, not compared.
    let run = mirl(&["replay", log.to_str().unwrap(), "--learner", "tamer"]);
    assert!(run.status.success(), "{}", text(&run.stderr));
    assert!(text(&run.stdout).contains("not compared"), "{}", text(&run.stdout));

    // Bad logs: clear errors, never a panic.
    let bad = out.join("bad.jsonl");
    let original = std::fs::read_to_string(&log).unwrap();
    let cases: [(&str, String, &str); 4] = [
        ("not a log", "hello\n".into(), "not a mirl feedback log"),
        (
            "newer",
            original.replacen(
                &format!("\"version\":{}", mirl::session::log::LOG_VERSION),
                "\"version\":9",
                1,
            ),
            "version 9",
        ),
        ("edited", original.replacen("\"action\":", "\"action\":9,\"x\":", 1), "line"),
        ("empty", String::new(), "no header"),
    ];
    for (what, content, expected) in cases {
        std::fs::write(&bad, content).unwrap();
        let run = mirl(&["replay", bad.to_str().unwrap(), "--model", model.to_str().unwrap()]);
        let stderr = text(&run.stderr);
        assert!(!run.status.success(), "{what}");
        assert!(
            stderr.starts_with("error: ")
                && stderr.contains(expected)
                && !stderr.contains("panicked"),
            "{what}: {stderr}"
        );
    }
    // Another model than the session's.
    let other = mirl(&[
        "pretrain",
        "--config",
        "configs/smoke.toml",
        "--seed",
        "5",
        "--out",
        out.join("other").to_str().unwrap(),
    ]);
    assert!(other.status.success());
    let other_model = out.join("other/pretrain.safetensors");
    let run = mirl(&["replay", log.to_str().unwrap(), "--model", other_model.to_str().unwrap()]);
    assert!(text(&run.stderr).contains("another model"), "{}", text(&run.stderr));
    // A model that is not there.
    let run = mirl(&["replay", log.to_str().unwrap(), "--model", "nowhere.safetensors"]);
    let stderr = text(&run.stderr);
    assert!(stderr.contains("cannot read the model nowhere.safetensors"), "{stderr}");
    assert!(stderr.contains("--model"), "{stderr}");
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn teach_says_what_it_needs() {
    // No terminal here (stdout is a pipe): a clear error, not a garbled screen.
    let out = scratch("teach");
    let pre = mirl(&["pretrain", "--config", "configs/smoke.toml", "--out", out.to_str().unwrap()]);
    assert!(pre.status.success());
    let model = out.join("pretrain.safetensors");
    let run = mirl(&["teach", "--model", model.to_str().unwrap()]);
    assert!(!run.status.success());
    assert!(text(&run.stderr).contains("needs a terminal"), "{}", text(&run.stderr));
    // No model and nothing to resume.
    let run = mirl(&["teach"]);
    assert!(!run.status.success());
    assert!(text(&run.stderr).contains("--model"), "{}", text(&run.stderr));
    let run = mirl(&["teach", "--model", model.to_str().unwrap(), "--speed", "100"]);
    assert!(text(&run.stderr).contains("--speed must be between"), "{}", text(&run.stderr));
    std::fs::remove_dir_all(out).ok();
}

#[test]
fn a_distilled_set_robot_is_made_measured_in_any_world_and_refused_where_it_cannot_go() {
    let out = scratch("set-robot");
    let config = out.join("distill-smoke.toml");
    let paper = std::fs::read_to_string(repo().join("configs/paper.toml")).unwrap();
    let small =
        "\n[distill]\nrounds = 2\nstates_per_round = 1500\neval_profiles = 4\neval_episodes = 2\n";
    std::fs::write(&config, format!("{paper}{small}")).unwrap();
    let pre = mirl(&[
        "pretrain",
        "--recipe",
        "distill",
        "--config",
        config.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(pre.status.success(), "{}", text(&pre.stderr));
    let said = text(&pre.stdout);
    // Each round says how near the oracle it is.
    assert!(said.contains("round 1: 3000 states") && said.contains("% of the oracle"), "{said}");
    let model = out.join("pretrain.safetensors");
    let rounds = std::fs::read_to_string(out.join("pretrain-rounds.csv")).unwrap();
    assert_eq!(rounds.lines().count(), 3, "a header and a row a round: {rounds}");
    // In its own world, then zero-shot in a larger one with more types.
    let ev =
        mirl(&["eval", "--model", model.to_str().unwrap(), "--profiles", "5", "--episodes", "3"]);
    assert!(ev.status.success(), "{}", text(&ev.stderr));
    let shown = text(&ev.stdout);
    assert!(shown.contains("one it was trained on") && shown.contains("pooled"), "{shown}");
    let unseen = repo().join("configs/unseen-16x16.toml");
    let ev = mirl(&[
        "eval",
        "--model",
        model.to_str().unwrap(),
        "--config",
        unseen.to_str().unwrap(),
        "--profiles",
        "3",
        "--episodes",
        "2",
    ]);
    assert!(ev.status.success(), "{}", text(&ev.stderr));
    let shown = text(&ev.stdout);
    assert!(
        shown.contains("zero-shot") && shown.contains("fruit types 6 (trained on 3 to 3)"),
        "{shown}"
    );
    // Acting with a rollout over its best fruits: said, and measured.
    let m = model.to_str().unwrap();
    let ev =
        mirl(&["eval", "--model", m, "--rollout", "3,1", "--profiles", "3", "--episodes", "2"]);
    assert!(ev.status.success(), "{}", text(&ev.stderr));
    let shown = text(&ev.stdout);
    assert!(shown.contains("its top 3 fruits") && shown.contains("a beam of 1"), "{shown}");
    assert!(shown.contains("pooled"), "{shown}");
    let ev = mirl(&["eval", "--model", m, "--rollout", "0,2"]);
    assert!(text(&ev.stderr).contains("--rollout \"0,2\": write the candidates"), "{ev:?}");
    // One person's weights, checked against the world's types.
    let ev = mirl(&["eval", "--model", model.to_str().unwrap(), "--weights", "0.6,0.3"]);
    assert!(text(&ev.stderr).contains("this world has 3 fruit types"), "{}", text(&ev.stderr));
    // A command that takes a network robot names what the file is.
    let ft = mirl(&[
        "finetune",
        "--config",
        config.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
    ]);
    assert!(!ft.status.success());
    assert!(text(&ft.stderr).contains("it is a set robot"), "{}", text(&ft.stderr));
    // The speed of a distillation, against the core's peak.
    let bench = mirl(&[
        "bench",
        "distill",
        "--config",
        config.to_str().unwrap(),
        "--rounds",
        "1",
        "--states",
        "300",
    ]);
    assert!(bench.status.success(), "{}", text(&bench.stderr));
    let report: serde_json::Value = serde_json::from_slice(&bench.stdout).unwrap();
    assert_eq!(report["speed"]["states"], 300);
    assert!(report["speed"]["train_gflops"].as_f64().unwrap() > 0.0, "{report}");
    assert!(report["train_percent_of_fma_peak"].as_f64().unwrap() > 0.0, "{report}");
    std::fs::remove_dir_all(out).ok();
}
