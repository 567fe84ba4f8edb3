//! `mirl reproduce --shard I/N` in separate processes, merged by `mirl
//! report`, writes what one process writes, byte for byte.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

fn mirl(args: &[&str]) -> Command {
    let mut command = Command::new(env!("CARGO_BIN_EXE_mirl"));
    command.args(args).current_dir(repo());
    command
}

fn done(output: Output) -> String {
    assert!(output.status.success(), "{}", String::from_utf8_lossy(&output.stderr));
    String::from_utf8_lossy(&output.stdout).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("mirl-shards-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

const OUTPUTS: [&str; 8] = [
    "results.json",
    "curves.csv",
    "summary.md",
    "config.toml",
    "fig2a_learning_curves.png",
    "fig2a_learning_curves.svg",
    "fig2b_distribution.png",
    "fig2b_distribution.svg",
];

#[test]
fn three_shards_in_three_processes_merge_into_the_single_run_byte_for_byte() {
    let single = scratch("single");
    let smoke = ["--config", "configs/smoke.toml", "--seeds", "3", "--quiet"];
    let mut args = vec!["reproduce", "--run-dir", single.to_str().unwrap()];
    args.extend(smoke);
    done(mirl(&args).output().unwrap());

    let shared = scratch("shared");
    let shards: Vec<_> = (0..3)
        .map(|i| {
            let shard = format!("{i}/3");
            let mut args =
                vec!["reproduce", "--run-dir", shared.to_str().unwrap(), "--shard", &shard];
            args.extend(smoke);
            mirl(&args).stdout(std::process::Stdio::piped()).spawn().unwrap()
        })
        .collect();
    for (i, child) in shards.into_iter().enumerate() {
        let stdout = done(child.wait_with_output().unwrap());
        assert!(stdout.contains(&format!("shard {i}/3: seeds [{i}] into")), "{stdout}");
        assert!(stdout.contains("mirl report"), "{stdout}");
    }
    assert!(!shared.join("results.json").exists(), "a shard writes no results");
    let printed = done(mirl(&["report", shared.to_str().unwrap()]).output().unwrap());
    assert!(
        printed.contains("Results of 3 seeds") && printed.contains("steps to  90 %"),
        "{printed}"
    );
    for file in OUTPUTS {
        let (a, b) = (std::fs::read(single.join(file)), std::fs::read(shared.join(file)));
        assert!(a.is_ok() && b.is_ok(), "{file}: {a:?} {b:?}");
        assert!(
            a.unwrap() == b.unwrap(),
            "{file} differs between the single run and the merged shards"
        );
    }
    // Reporting a single run's folder again writes the same bytes too.
    let before = std::fs::read(single.join("summary.md")).unwrap();
    done(mirl(&["report", single.to_str().unwrap()]).output().unwrap());
    assert_eq!(std::fs::read(single.join("summary.md")).unwrap(), before);
    let _ = std::fs::remove_dir_all(&single);
    let _ = std::fs::remove_dir_all(&shared);
}

#[test]
fn bad_shards_and_unfinished_runs_are_named() {
    let dir = scratch("bad");
    let run = dir.to_str().unwrap();
    let smoke = ["--config", "configs/smoke.toml", "--quiet"];
    for (shard, message) in [
        ("3/3", "I counts from 0 and must be below N"),
        ("0/0", "N must be at least 1"),
        ("0/5", "only 2 seeds to share"),
        ("one/3", "write I/N"),
    ] {
        let mut args = vec!["reproduce", "--run-dir", run, "--shard", shard];
        args.extend(smoke);
        let out = mirl(&args).output().unwrap();
        assert!(!out.status.success());
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(stderr.contains(message), "--shard {shard}: {stderr}");
    }
    // --shard needs the shared folder.
    let out = mirl(&["reproduce", "--shard", "0/2", "--quiet"]).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("--run-dir"));
    // One shard of two: the report names the seed still missing.
    let mut args = vec!["reproduce", "--run-dir", run, "--shard", "1/2"];
    args.extend(smoke);
    done(mirl(&args).output().unwrap());
    let out = mirl(&["report", run]).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("no results yet for seed(s) [0]"), "{stderr}");
    // A shard with another config is refused rather than mixed in.
    let out = mirl(&["reproduce", "--run-dir", run, "--shard", "0/2", "--seeds", "2", "--quiet"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("holds another config"));
    // A damaged record is named.
    std::fs::write(dir.join("seed-1/seed.json"), "{\"result\": 3").unwrap();
    let mut args = vec!["reproduce", "--run-dir", run, "--shard", "0/2"];
    args.extend(smoke);
    done(mirl(&args).output().unwrap());
    let out = mirl(&["report", run]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success()
            && stderr.contains("seed-1/seed.json")
            && stderr.contains("not a seed record"),
        "{stderr}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `args` + `--run-dir DIR` whole into `whole`, and as two shards in
/// two processes into `shared`, then `mirl report shared`; the files must match.
fn shards_match_the_whole_run(args: &[&str], whole: &Path, shared: &Path, files: &[&str]) {
    let mut single = args.to_vec();
    single.extend(["--run-dir", whole.to_str().unwrap()]);
    done(mirl(&single).output().unwrap());
    let children: Vec<_> = (0..2)
        .map(|i| {
            let shard = format!("{i}/2");
            let mut part = args.to_vec();
            part.extend(["--run-dir", shared.to_str().unwrap(), "--shard", &shard]);
            mirl(&part).stdout(std::process::Stdio::piped()).spawn().unwrap()
        })
        .collect();
    for child in children {
        done(child.wait_with_output().unwrap());
    }
    let printed = done(mirl(&["report", shared.to_str().unwrap()]).output().unwrap());
    assert!(printed.contains("study"), "{printed}");
    for file in files {
        let (a, b) = (std::fs::read(whole.join(file)), std::fs::read(shared.join(file)));
        assert!(a.is_ok() && b.is_ok(), "{file}: {a:?} {b:?}");
        assert!(
            a.unwrap() == b.unwrap(),
            "{file} differs between the whole run and the merged shards"
        );
    }
}

#[test]
fn the_studies_shard_and_merge_too() {
    let (whole, shared) = (scratch("teachers-whole"), scratch("teachers-shared"));
    shards_match_the_whole_run(
        &["exp", "teachers", "--config", "configs/teachers-smoke.toml", "--quiet"],
        &whole,
        &shared,
        &["teachers.json", "teachers.md", "fig_signals.png", "fig_signals.svg", "config.toml"],
    );
    // The personalise study from robots pre-trained once (so that its
    // pre-training times, which are wall clock, are the same zeros).
    let robots = scratch("personalise-robots");
    let mut args =
        vec!["exp", "personalise", "--config", "configs/personalise-smoke.toml", "--quiet"];
    let mut first = args.clone();
    first.extend(["--run-dir", robots.to_str().unwrap()]);
    done(mirl(&first).output().unwrap());
    args.extend(["--pretrained", robots.to_str().unwrap()]);
    let (p_whole, p_shared) = (scratch("personalise-whole"), scratch("personalise-shared"));
    shards_match_the_whole_run(
        &args,
        &p_whole,
        &p_shared,
        &[
            "personalise.json",
            "personalise.md",
            "personalise.csv",
            "personalise-runs.csv",
            "fig_personalise.png",
            "fig_personalise.svg",
            "config.toml",
        ],
    );
    for dir in [whole, shared, robots, p_whole, p_shared] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// The record of seed `seed` in a personalise run folder, as JSON.
fn record(dir: &Path, seed: u64) -> serde_json::Value {
    let path = dir.join(format!("seed-{seed}/personalise-runs.json"));
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn the_personalise_report_refuses_records_of_two_configs_and_names_missing_runs() {
    // Issue 23: `mirl report` merged what it was given, and labelled one
    // config's numbers with another's settings.
    let robots = scratch("refuse-robots");
    let smoke = ["exp", "personalise", "--config", "configs/personalise-smoke.toml", "--quiet"];
    let mut first = smoke.to_vec();
    first.extend(["--run-dir", robots.to_str().unwrap()]);
    done(mirl(&first).output().unwrap());
    // The same study with one random profile fewer.
    let other = robots.join("fewer-profiles.toml");
    let text = std::fs::read_to_string(repo().join("configs/personalise-smoke.toml")).unwrap();
    assert!(text.contains("random_profiles = 3"));
    std::fs::write(&other, text.replace("random_profiles = 3", "random_profiles = 2")).unwrap();
    let (a, b) = (scratch("refuse-a"), scratch("refuse-b"));
    let shard = |config: &str, dir: &Path, which: &str| {
        let args = [
            "exp",
            "personalise",
            "--config",
            config,
            "--pretrained",
            robots.to_str().unwrap(),
            "--quiet",
            "--run-dir",
            dir.to_str().unwrap(),
            "--shard",
            which,
        ];
        done(mirl(&args).output().unwrap());
    };
    shard("configs/personalise-smoke.toml", &a, "0/2");
    shard(other.to_str().unwrap(), &b, "1/2");
    // Seed 1's record of the other config, copied beside seed 0's.
    std::fs::create_dir_all(a.join("seed-1")).unwrap();
    std::fs::copy(b.join("seed-1/personalise-runs.json"), a.join("seed-1/personalise-runs.json"))
        .unwrap();
    let out = mirl(&["report", a.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{stderr}");
    let hash = |dir: &Path, seed| {
        record(dir, seed)["provenance"]["config_sha256"].as_str().unwrap()[..12].to_string()
    };
    let (ours, theirs) = (hash(&a, 0), hash(&b, 1));
    assert_ne!(ours, theirs);
    assert!(
        stderr.contains(&ours) && stderr.contains(&theirs) && stderr.contains("seed-1"),
        "{stderr}"
    );
    assert!(!a.join("personalise.json").exists(), "nothing is written from mixed records");
    // With seed 1 run by its own config the merge goes through...
    shard("configs/personalise-smoke.toml", &a, "1/2");
    done(mirl(&["report", a.to_str().unwrap()]).output().unwrap());
    // ...and a record that lost a run is named, run by run.
    let mut zero = record(&a, 0);
    let runs = zero["runs"].as_array_mut().unwrap();
    let lost = runs.pop().unwrap();
    std::fs::write(a.join("seed-0/personalise-runs.json"), zero.to_string()).unwrap();
    let out = mirl(&["report", a.to_str().unwrap()]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    let name = format!("/ {} / seed 0 / repeat 0", lost["profile"].as_str().unwrap());
    assert!(
        !out.status.success() && stderr.contains("lacks 1 run(s)") && stderr.contains(&name),
        "{stderr}"
    );
    for dir in [robots, a, b] {
        let _ = std::fs::remove_dir_all(dir);
    }
}
