//! A study's folder to its results: each robot scored by what its
//! participant said, who did not finish named, and the rehearsal through
//! the real server into a report.

use std::process::Command;
use std::time::Duration;

use serde_json::{Value, json};

use super::*;
use crate::support::scratch;

/// `mirl` with `args`: its stdout, asserting it succeeded.
fn mirl_ok(args: &[&str]) -> String {
    let out = Command::new(env!("CARGO_BIN_EXE_mirl")).args(args).output().unwrap();
    assert!(out.status.success(), "mirl {args:?}: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_study_report_scores_each_robot_by_what_its_participant_said_and_names_who_did_not_finish()
 {
    // Issue 28: one participant teaches and answers, one consents and
    // never starts, one never opens their link, one's log is damaged.
    let dir = scratch("serve-report");
    // A robot for any preference: the learner is `infer`, its belief scored too.
    let model = support::any_preference_model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 0.3\n\
                [study.stated]\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\nspeed = 10.0\n\
                [[study.questions]]\nid = \"fun\"\ntext = \"Fun?\"\nkind = \"scale\"\n";
    let (served, out) = serve_study(&dir, &model, body, 5);
    let stated =
        json!({"strawberry": "like a lot", "apple": "like a little", "blueberry": "dislike a lot"});
    let start = json!({"type": "start", "stated": stated});
    let (mut socket, mut clock, mut shown) =
        into_session_with(&served.address, &served.links[0].1, start).await;
    // Half a second after each pick: a strawberry approved, any other
    // disapproved; until the time is up.
    let mut due: Vec<(f64, i32)> = Vec::new();
    loop {
        let m = next_json(&mut socket).await;
        if m["type"] == "finished" {
            break;
        }
        if m["type"] == "frame" {
            judge_strawberries(&mut socket, &m, &mut clock, &mut due).await;
        }
    }
    until(&mut socket, "stage", &mut clock, &mut shown).await;
    let after = json!({"strawberry": "like a lot", "apple": "neither like nor dislike", "blueberry": "dislike a little"});
    send(&mut socket, json!({"type": "answers", "answers": {"fun": "4"}, "stated": after})).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "done");
    let mut second = join(&served.address, &served.links[1].1).await;
    send(&mut second, json!({"type": "hello", "t": 0.0})).await;
    until(&mut second, "stage", &mut clock, &mut shown).await;
    send(&mut second, json!({"type": "consent", "agree": true})).await;
    until(&mut second, "stage", &mut clock, &mut shown).await;
    // The fifth starts teaching, gives a signal, and closes the page.
    let start = json!({"type": "start", "stated": stated});
    let (mut fifth, mut clock5, mut shown5) =
        into_session_with(&served.address, &served.links[4].1, start).await;
    for _ in 0..8 {
        until(&mut fifth, "frame", &mut clock5, &mut shown5).await;
    }
    send(&mut fifth, json!({"type": "signal", "value": 1, "t": clock5})).await;
    until(&mut fifth, "ack", &mut clock5, &mut shown5).await;
    drop(fifth);
    tokio::time::sleep(Duration::from_millis(300)).await;
    drop(served);
    let folders = out.join("participants");
    // The fourth's log: a copy of the first's, cut in its header.
    let fourth = folders.join("p-004");
    std::fs::create_dir_all(&fourth).unwrap();
    let first = folders.join("p-001");
    std::fs::copy(first.join("progress.json"), fourth.join("progress.json")).unwrap();
    std::fs::write(fourth.join("feedback.jsonl"), "{\"version\": 4, \"con").unwrap();

    let said = mirl_ok(&["study", "report", out.to_str().unwrap(), "--episodes", "6", "--quiet"]);
    // The one who never opened their link has no folder and no condition:
    // reported all the same.
    // The one who left mid-session is scored by what they said before
    // teaching, as far as their log went.
    assert!(said.contains("only: 4 participants, 2 scored"), "{said}");
    assert!(said.contains("p-003 (never consented)"), "{said}");
    let report = out.join("report");
    let md = std::fs::read_to_string(report.join("report.md")).unwrap();
    for words in [
        "finished",
        "consented, never started",
        "never consented",
        "damaged: ",
        "left during the session",
    ] {
        assert!(md.contains(words), "{words} in\n{md}");
    }
    let csv = std::fs::read_to_string(report.join("participants.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().collect();
    assert_eq!(rows.len(), 6, "a header and every participant: {csv}");
    assert!(rows[5].starts_with("p-005,only,session,left during the session,infer,1,"), "{csv}");
    assert!(rows[0].ends_with("answer_fun"), "{}", rows[0]);
    let header: Vec<&str> = rows[0].split(',').collect();
    let first_row: Vec<&str> = rows[1].split(',').collect();
    let column = |name: &str| first_row[header.iter().position(|h| *h == name).unwrap()];
    assert_eq!(column("outcome"), "finished");
    let signals: u64 = column("signals").parse().unwrap();
    assert!(signals >= 1, "{}", rows[1]);
    assert_eq!(column("stated_before"), "1 0.5 -1");
    assert_eq!(column("stated_after"), "1 0 -0.5");
    assert_eq!(column("scored_by"), "after");
    assert_eq!(column("answer_fun"), "4");
    // Its end is the saved robot, scored as `mirl eval --weights` scores it.
    let end: f64 = column("oracle_fraction_end").parse().unwrap();
    let eval = mirl_ok(&[
        "eval",
        "--model",
        first.join("personalised.safetensors").to_str().unwrap(),
        "--weights",
        "1,0,-0.5",
        "--episodes",
        "6",
    ]);
    assert!(eval.contains(&format!("reaches {:.1} % of it", 100.0 * end)), "{end} against\n{eval}");
    // (The smoke robot is barely trained: told what it believes it may
    // still pick nothing, and score 0 under the stated weights.)
    assert!((0.0..=1.0).contains(&end), "{}", rows[1]);
    // After 0, 10, 20, 40, 80 and at the end; 80 never reached.
    let points = std::fs::read_to_string(report.join("checkpoints.csv")).unwrap();
    let mine: Vec<&str> = points.lines().filter(|l| l.starts_with("p-001,")).collect();
    assert_eq!(mine.len(), 6, "{points}");
    assert!(mine[4].ends_with(",80,"), "{points}");
    assert!(!mine[0].ends_with(','), "scored before any signal: {points}");
    // What it believed, against what they said: a rank correlation and the signs.
    assert_eq!(column("learner"), "infer");
    assert_eq!(column("inferred").split(' ').count(), 3, "{}", rows[1]);
    assert!(!column("rank_correlation").is_empty(), "{}", rows[1]);
    assert_eq!(column("signs_stated"), "2", "apple's 0 is neither: {}", rows[1]);
    // The types on which they disagree are named: those of the two whose
    // inferred sign is not the stated one.
    let inferred: Vec<f64> = column("inferred").split(' ').map(|v| v.parse().unwrap()).collect();
    let mut disagree = Vec::new();
    for (k, (name, stated)) in
        [("strawberry", 1.0), ("apple", 0.0), ("blueberry", -0.5)].iter().enumerate()
    {
        if *stated != 0.0 && (inferred[k] > 0.0) != (*stated > 0.0) {
            disagree.push(*name);
        }
    }
    assert_eq!(column("signs_disagree"), disagree.join(" "), "{}", rows[1]);
    let agree: usize = column("signs_agree").parse().unwrap();
    assert_eq!(agree, 2 - disagree.len());
    assert!(report.join("fig_study.png").exists() && report.join("fig_study.svg").exists());
    if std::env::var_os("MIRL_KEEP").is_none() {
        std::fs::remove_dir_all(dir).ok();
    }
}

#[test]
fn a_rehearsal_runs_simulated_participants_through_the_server_into_a_report() {
    // Issue 28: the whole chain before anyone is invited. Six simulated
    // participants in two conditions (two paces), each states their true
    // weights, teaches, answers; then the report, scored as `mirl eval`.
    let dir = scratch("serve-rehearsal");
    let model = support::any_preference_model(&dir);
    let study = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 5\n\
         [study.stated]\n\
         [[study.conditions]]\nname = \"quick\"\nmodel = \"model/pretrain.safetensors\"\nspeed = 10.0\n\
         [[study.conditions]]\nname = \"slow\"\nmodel = \"model/pretrain.safetensors\"\nspeed = 5.0\n\
         [[study.questions]]\nid = \"fun\"\ntext = \"Fun?\"\nkind = \"scale\"\n";
    assert!(model.ends_with("model/pretrain.safetensors"));
    std::fs::write(dir.join("study.toml"), study).unwrap();
    let out = dir.join("run");
    // Relative paths, from the study's folder: the study's models are
    // found from the study file, wherever the rehearsal's copy of it is.
    let run = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(&dir)
        .args([
            "study",
            "rehearse",
            "--study",
            "study.toml",
            "--participants",
            "6",
            "--out",
            "run",
            "--people",
            "attentive,graded",
            "--minutes",
            "0.1",
            "--episodes",
            "6",
            "--quiet",
        ])
        .output()
        .unwrap();
    assert!(run.status.success(), "{}", String::from_utf8_lossy(&run.stderr));
    let said = String::from_utf8_lossy(&run.stdout).into_owned();
    assert!(said.contains("rehearsal: 6 participants (attentive, graded)"), "{said}");
    assert!(said.contains("quick: 3 participants, 3 scored"), "{said}");
    assert!(said.contains("slow: 3 participants, 3 scored"), "{said}");
    assert!(said.contains("participants per condition"), "{said}");
    // What each stated is who they were.
    let truth: Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("rehearsal.json")).unwrap())
            .unwrap();
    let people = truth["participants"].as_array().unwrap();
    assert_eq!(people.len(), 6);
    assert_eq!(
        (&people[0]["person"], &people[1]["person"]),
        (&json!("attentive"), &json!("graded"))
    );
    for p in people {
        let id = p["id"].as_str().unwrap();
        let folder = out.join("participants").join(id);
        let stated: Value =
            serde_json::from_str(&std::fs::read_to_string(folder.join("stated.json")).unwrap())
                .unwrap();
        assert_eq!(stated["before"]["weights"], p["weights"], "{id}");
        assert_eq!(stated["after"]["weights"], p["weights"], "{id}");
        let progress: Value =
            serde_json::from_str(&std::fs::read_to_string(folder.join("progress.json")).unwrap())
                .unwrap();
        assert_eq!(progress["stage"], "done", "{id}");
    }
    // The report's end for every participant equals `mirl eval`'s.
    let csv = std::fs::read_to_string(out.join("report/participants.csv")).unwrap();
    let rows: Vec<Vec<&str>> = csv.lines().map(|l| l.split(',').collect()).collect();
    let col = |name: &str| rows[0].iter().position(|h| *h == name).unwrap();
    assert_eq!(rows.len(), 7, "{csv}");
    for row in &rows[1..] {
        assert_eq!(row[col("outcome")], "finished", "{row:?}");
        let weights = row[col("stated_after")].replace(' ', ",");
        let end: f64 = row[col("oracle_fraction_end")].parse().unwrap();
        let eval = mirl_ok(&[
            "eval",
            "--model",
            out.join("participants")
                .join(row[0])
                .join("personalised.safetensors")
                .to_str()
                .unwrap(),
            &format!("--weights={weights}"),
            "--episodes",
            "6",
        ]);
        assert!(eval.contains(&format!("reaches {:.1} % of it", 100.0 * end)), "{end}:\n{eval}");
    }
    let md = std::fs::read_to_string(out.join("report/report.md")).unwrap();
    assert!(md.contains("## Participants needed (from this rehearsal)"), "{md}");
    // Each participant's twin, a person spec a study's config can take.
    assert!(said.contains("twins: mean absolute error of the share judged"), "{said}");
    assert!(md.contains("## Teacher twins against who they were"), "{md}");
    let twins: Vec<_> = std::fs::read_dir(out.join("report/twins")).unwrap().collect();
    assert!(!twins.is_empty(), "a twin for each who gave a signal");
    let twin = std::fs::read_to_string(out.join("report/twins/p-001.toml")).unwrap();
    let spec: mirl::people::person::PersonSpec = toml::from_str(&twin).unwrap();
    assert_eq!(spec.name(), "twin-p-001", "{twin}");
    assert!(out.join("report/fig_study.png").exists());
    std::fs::remove_dir_all(dir).ok();
}
