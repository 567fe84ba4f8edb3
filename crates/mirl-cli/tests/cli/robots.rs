//! Robots after teaching: a scripted session's robot evaluated by what it
//! was taught or by weights, set robots made, told and refused, a log
//! replayed, `teach` saying what it needs.

use std::path::{Path, PathBuf};

use super::*;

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
