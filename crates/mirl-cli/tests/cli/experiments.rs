//! The experiments through the binary: the personalise study (network and
//! set robots, people who are not the model, every file, robots reused),
//! refusals, `exp list` and the teachers smoke.

use std::path::{Path, PathBuf};

use super::*;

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
