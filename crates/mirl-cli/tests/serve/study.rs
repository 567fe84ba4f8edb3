//! A study through the server: its time limit and stages, dropouts giving
//! back their condition, stated preferences, the stop estimate, the
//! report and the rehearsal.

use std::time::Duration;

use mirl::session::log::{FeedbackLog, Record};
use serde_json::{Value, json};

use super::*;
use crate::support::{http_get, model, scratch};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_session_ends_at_its_time_limit_and_out_of_turn_messages_are_refused() {
    let dir = scratch("serve-limit");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 0.05\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\nspeed = 10.0\n\
                [[study.questions]]\nid = \"fun\"\ntext = \"Fun?\"\nkind = \"scale\"\n";
    let (served, out) = serve_study(&dir, &model, body, 1);
    let token = served.links[0].1.clone();
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    let stage = until(&mut socket, "stage", &mut clock, &mut shown).await;
    assert_eq!(stage["stage"], "consent");
    assert_eq!(stage["consent"], "ok?");
    // Teaching before consent is refused, and nothing is recorded.
    send(&mut socket, json!({"type": "signal", "value": 1, "t": 0.1})).await;
    let e = until(&mut socket, "error", &mut clock, &mut shown).await;
    assert!(e["message"].as_str().unwrap().contains("consent form first"), "{e}");
    assert!(!out.join("participants/p-001/feedback.jsonl").exists());
    send(&mut socket, json!({"type": "consent", "agree": true})).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "instructions");
    send(&mut socket, json!({"type": "start"})).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "session");
    // The page's clock runs 0.1 s a frame: 3 s are up after 30 frames.
    let finished = until(&mut socket, "finished", &mut clock, &mut shown).await;
    assert!(finished["steps"].as_u64().unwrap() >= 25, "{finished}");
    let stage = until(&mut socket, "stage", &mut clock, &mut shown).await;
    assert_eq!(stage["stage"], "questionnaire");
    send(&mut socket, json!({"type": "answers", "answers": {"fun": "9"}})).await;
    let e = until(&mut socket, "error", &mut clock, &mut shown).await;
    assert!(e["message"].as_str().unwrap().contains("1 to 5"), "{e}");
    send(&mut socket, json!({"type": "answers", "answers": {"fun": "2"}})).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "done");
    let answers = std::fs::read_to_string(out.join("participants/p-001/answers.json")).unwrap();
    assert!(answers.contains("\"fun\": \"2\""), "{answers}");
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_dropped_page_ends_its_step_s_display_and_reconnecting_gives_back_no_time() {
    // Issue 23: nothing closed the display of the step on screen when a
    // page dropped (it kept its credit through the gap), and every
    // reconnection without activity took the credit gap (4 s) off the
    // time used, so a session could run past its limit.
    let dir = scratch("serve-reconnect");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 1.0\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\nspeed = 10.0\n";
    let (served, out) = serve_study(&dir, &model, body, 1);
    let token = served.links[0].1.clone();
    let (mut socket, mut clock, mut shown) = into_session(&served.address, &token).await;
    for _ in 0..10 {
        until(&mut socket, "frame", &mut clock, &mut shown).await;
    }
    drop(socket);
    tokio::time::sleep(Duration::from_millis(300)).await;
    // Four reconnections that do nothing: each is told the same time left.
    let mut left = Vec::new();
    for _ in 0..4 {
        let mut socket = join(&served.address, &token).await;
        send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
        loop {
            let m = next_json(&mut socket).await;
            if m["type"] == "stage" {
                left.push(m["remaining_seconds"].as_f64().unwrap());
                break;
            }
        }
        drop(socket);
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    assert!(left.windows(2).all(|w| (w[0] - w[1]).abs() < 1e-9), "{left:?}");
    assert!(left[0] < 60.0 - 0.9, "about a second was used: {left:?}");
    // The log: the last step drawn left the screen when its page dropped,
    // before the next connection's timeline (a credit window later) began.
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "finish"})).await;
    until(&mut socket, "finished", &mut clock, &mut shown).await;
    let log = FeedbackLog::load(&out.join("participants/p-001/feedback.jsonl")).unwrap();
    let hidden: Vec<usize> = (0..log.records.len())
        .filter(|&i| matches!(log.records[i], Record::Hidden { .. }))
        .collect();
    assert_eq!(hidden.len(), 1, "one drop with the robot on screen: {:?}", log.records);
    let at = hidden[0];
    let before = log.records[..at].iter().rev().find_map(|r| match r {
        Record::Step { time, .. } | Record::Episode { time, .. } => Some(*time),
        _ => None,
    });
    let after = log.records[at + 1..].iter().find_map(|r| match r {
        Record::Step { time, .. } | Record::Episode { time, .. } => Some(*time),
        _ => None,
    });
    let hidden_at = log.records[at].time().unwrap();
    let (before, after) = (before.unwrap(), after.unwrap());
    assert!(before <= hidden_at && hidden_at < before + 1.0, "{before} {hidden_at}");
    assert!(after >= hidden_at + 4.0, "the next page's steps start a window later: {after}");
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_participant_who_dropped_out_gives_their_condition_to_the_next() {
    // Issue 23: the balance counted consents and never decreased, so a
    // study whose first participants of one condition dropped out stayed
    // unbalanced in the data.
    let dir = scratch("serve-balance");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 1.0\n\
                drop_after_minutes = 0.01\n\
                [[study.conditions]]\nname = \"a\"\nmodel = {model}\n\
                [[study.conditions]]\nname = \"b\"\nmodel = {model}\n";
    let (served, out) = serve_study(&dir, &model, body, 3);
    let consent = |token: String| {
        let address = served.address.clone();
        async move {
            let mut socket = join(&address, &token).await;
            send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
            let (mut clock, mut shown) = (0.0, Vec::new());
            until(&mut socket, "stage", &mut clock, &mut shown).await;
            send(&mut socket, json!({"type": "consent", "agree": true})).await;
            until(&mut socket, "stage", &mut clock, &mut shown).await;
            socket
        }
    };
    let condition = |id: &str| -> u64 {
        let text = std::fs::read_to_string(out.join("participants").join(id).join("progress.json"));
        let progress: Value = serde_json::from_str(&text.unwrap()).unwrap();
        progress["condition"].as_u64().unwrap()
    };
    // The first consents (condition a) and goes away for good.
    drop(consent(served.links[0].1.clone()).await);
    assert_eq!(condition(&served.links[0].0), 0);
    // Away longer than drop_after_minutes (0.6 s): the next gets a again.
    tokio::time::sleep(Duration::from_millis(1500)).await;
    let _second = consent(served.links[1].1.clone()).await;
    assert_eq!(condition(&served.links[1].0), 0, "the dropout's place went to the next");
    // One who is still here holds their place: the third gets b.
    let _third = consent(served.links[2].1.clone()).await;
    assert_eq!(condition(&served.links[2].0), 1);
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn an_infer_session_says_what_it_would_reach_and_a_study_may_end_it_there() {
    // A robot for any preference (so the learner is `infer`), a person who
    // approves each strawberry picked and disapproves every other pick,
    // and a study that ends the session once the robot says it would reach
    // at least 70 % of the best with 9 chances in 10.
    let dir = scratch("serve-enough");
    let model = support::any_preference_model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 30\n\
                stop_at_estimate = 0.7\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\nspeed = 10.0\n";
    let (served, run) = serve_study(&dir, &model, body, 1);
    let token = served.links[0].1.clone();
    let (mut socket, mut clock, _) = into_session(&served.address, &token).await;
    let mut due: Vec<(f64, i32)> = Vec::new();
    let mut estimates = Vec::new();
    let finished = loop {
        let m = next_json(&mut socket).await;
        match m["type"].as_str().unwrap() {
            "frame" => {
                // Half a second after a pick, the person says what they think of it.
                judge_strawberries(&mut socket, &m, &mut clock, &mut due).await;
                assert!(clock < 1200.0, "the session should have ended: {estimates:?}");
            }
            "belief" => estimates.push(m["estimate"].clone()),
            "finished" => break m,
            _ => {}
        }
    };
    // Before it learnt from a signal it says nothing; at the end, at least 70 %.
    assert!(estimates.first().is_some_and(Value::is_null), "{estimates:?}");
    let last = estimates.iter().rev().find(|e| !e.is_null()).unwrap();
    assert!(last["at_least"].as_f64().unwrap() >= 0.7, "{last}");
    // It said less before (else it would have ended there).
    let before = &estimates[..estimates.len() - 1];
    assert!(before.iter().all(|e| e.is_null() || e["at_least"].as_f64() < Some(0.7)), "{before:?}");
    assert!(last["median"].as_f64().unwrap() >= last["at_least"].as_f64().unwrap(), "{last}");
    assert_eq!(finished["learnt_enough"], true, "{finished}");
    assert_eq!(finished["time_up"], false, "{finished}");
    // The researcher's table says it too.
    let table =
        support::http_get(&served.address, &format!("/r/{}/participants.csv", served.researcher))
            .text();
    assert!(table.lines().next().unwrap().contains("stop_estimate,stop_estimate_at_least"));
    let row = table.lines().nth(1).unwrap();
    assert!(row.contains(&format!("{:.4}", last["at_least"].as_f64().unwrap())), "{table}");
    drop(served);
    assert!(run.join("participants/p-001/feedback.jsonl").exists());
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_asks_what_each_participant_likes_before_and_after_and_keeps_it() {
    // Issue 28: the analysis scores each robot against what its
    // participant said they wanted, so the study asks it (a scale of its
    // own here), refuses what is not on it, and keeps it before moving on.
    let dir = scratch("serve-stated");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 0.05\n\
                [study.stated]\ntext = \"HOW-MUCH\"\n\
                scale = [{ label = \"no\", weight = -1.0 }, { label = \"meh\", weight = 0.25 }, \
                { label = \"yes\", weight = 1.0 }]\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\nspeed = 10.0\n\
                [[study.questions]]\nid = \"fun\"\ntext = \"Fun?\"\nkind = \"scale\"\n";
    let (served, out) = serve_study(&dir, &model, body, 1);
    let folder = out.join("participants/p-001");
    let mut socket = join(&served.address, &served.links[0].1).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    let consent = until(&mut socket, "stage", &mut clock, &mut shown).await;
    assert!(consent["stated"].is_null(), "not asked at consent: {consent}");
    send(&mut socket, json!({"type": "consent", "agree": true})).await;
    let instructions = until(&mut socket, "stage", &mut clock, &mut shown).await;
    let form = &instructions["stated"];
    assert_eq!(form["text"], "HOW-MUCH");
    assert_eq!(form["fruit_types"], json!(["strawberry", "apple", "blueberry"]));
    assert_eq!(form["labels"], json!(["no", "meh", "yes"]));
    // Not given, one type missing, off the scale, a fruit not here: each
    // refused by name, no session begun.
    let stated = |pairs: &[(&str, &str)]| -> Value {
        pairs.iter().map(|(k, v)| ((*k).to_string(), json!(v))).collect()
    };
    let all = stated(&[("strawberry", "yes"), ("apple", "meh"), ("blueberry", "no")]);
    for (bad, says) in [
        (json!({"type": "start"}), "please say how much you like each fruit"),
        (
            json!({"type": "start", "stated": stated(&[("strawberry", "yes"), ("apple", "meh")])}),
            "please say how much you like blueberry",
        ),
        (
            json!({"type": "start", "stated": stated(&[("strawberry", "yes"), ("apple", "meh"), ("blueberry", "a lot")])}),
            "not \"a lot\"",
        ),
        (
            json!({"type": "start", "stated": stated(&[("strawberry", "yes"), ("apple", "meh"), ("blueberry", "no"), ("kiwi", "yes")])}),
            "no fruit \"kiwi\"",
        ),
    ] {
        send(&mut socket, bad).await;
        let e = until(&mut socket, "error", &mut clock, &mut shown).await;
        assert!(e["message"].as_str().unwrap().contains(says), "{e}");
        assert!(!folder.join("stated.json").exists() && !folder.join("feedback.jsonl").exists());
    }
    send(&mut socket, json!({"type": "start", "stated": all})).await;
    let session = until(&mut socket, "stage", &mut clock, &mut shown).await;
    assert_eq!((&session["stage"], &session["stated"]), (&json!("session"), &Value::Null));
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("stated.json")).unwrap())
            .unwrap();
    assert_eq!(record["before"]["labels"], json!(["yes", "meh", "no"]));
    assert_eq!(record["before"]["weights"], json!([1.0, 0.25, -1.0]));
    assert!(record["after"].is_null());
    until(&mut socket, "finished", &mut clock, &mut shown).await;
    let questionnaire = until(&mut socket, "stage", &mut clock, &mut shown).await;
    assert_eq!(questionnaire["stage"], "questionnaire");
    assert_eq!(questionnaire["stated"]["labels"], json!(["no", "meh", "yes"]), "asked again");
    // The answers without the stated preferences are refused, and kept nowhere.
    send(&mut socket, json!({"type": "answers", "answers": {"fun": "3"}})).await;
    let e = until(&mut socket, "error", &mut clock, &mut shown).await;
    assert!(e["message"].as_str().unwrap().contains("how much you like each fruit"), "{e}");
    assert!(!folder.join("answers.json").exists());
    let after = stated(&[("strawberry", "meh"), ("apple", "yes"), ("blueberry", "no")]);
    send(&mut socket, json!({"type": "answers", "answers": {"fun": "3"}, "stated": after})).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "done");
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("stated.json")).unwrap())
            .unwrap();
    assert_eq!(record["before"]["weights"], json!([1.0, 0.25, -1.0]), "the first kept");
    assert_eq!(record["after"]["weights"], json!([0.25, 1.0, -1.0]));
    assert_eq!(record["fruit_types"], json!(["strawberry", "apple", "blueberry"]));
    // The researcher's table has both.
    let table =
        support::http_get(&served.address, &format!("/r/{}/participants.csv", served.researcher))
            .text();
    assert!(table.lines().next().unwrap().contains("stated_before,stated_after"), "{table}");
    let row = table.lines().nth(1).unwrap();
    assert!(row.contains("strawberry: yes (1); apple: meh (0.25); blueberry: no (-1)"), "{row}");
    assert!(row.contains("strawberry: meh (0.25); apple: yes (1)"), "{row}");
    drop(served);
    // A restarted server reads it back for the researcher.
    let again = serve(&model, &out, 1, &["--study", dir.join("study.toml").to_str().unwrap()]);
    let status: Value = serde_json::from_str(
        &http_get(&again.address, &format!("/r/{}/status.json", again.researcher)).text(),
    )
    .unwrap();
    assert_eq!(status["participants"][0]["stated"]["after"]["labels"], json!(["meh", "yes", "no"]));
    drop(again);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_that_asks_no_stated_preferences_refuses_them() {
    let dir = scratch("serve-unasked");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 1\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\n";
    let (served, out) = serve_study(&dir, &model, body, 1);
    let mut socket = join(&served.address, &served.links[0].1).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "stage", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "consent", "agree": true})).await;
    let instructions = until(&mut socket, "stage", &mut clock, &mut shown).await;
    assert!(instructions["stated"].is_null(), "{instructions}");
    send(&mut socket, json!({"type": "start", "stated": {"apple": "like a lot"}})).await;
    let e = until(&mut socket, "error", &mut clock, &mut shown).await;
    assert!(e["message"].as_str().unwrap().contains("asks nothing of how much you like"), "{e}");
    assert!(!out.join("participants/p-001/stated.json").exists());
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_that_asks_what_they_like_keeps_the_robots_belief_from_the_page_unless_told() {
    // Issue 28: the participant is not shown the robot's belief before
    // they state what they like at the end.
    let dir = scratch("serve-no-belief");
    let model = support::any_preference_model(&dir);
    let stated =
        json!({"strawberry": "like a lot", "apple": "like a little", "blueberry": "dislike a lot"});
    for show in [false, true] {
        let body = format!(
            "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 5\n\
             [study.stated]\nshow_belief = {show}\n\
             [[study.conditions]]\nname = \"only\"\nmodel = {{model}}\nspeed = 10.0\n"
        );
        let run = dir.join(format!("show-{show}"));
        std::fs::create_dir_all(&run).unwrap();
        let (served, _) = serve_study(&run, &model, &body, 1);
        let start = json!({"type": "start", "stated": stated});
        let (mut socket, mut clock, _) =
            into_session_with(&served.address, &served.links[0].1, start).await;
        let mut kinds = Vec::new();
        for _ in 0..40 {
            let m = next_json(&mut socket).await;
            if m["type"] == "frame" {
                clock += 0.1;
                let frame = m["frame"].as_u64().unwrap();
                send(&mut socket, json!({"type": "shown", "frame": frame, "t": clock})).await;
            }
            kinds.push(m["type"].as_str().unwrap().to_string());
        }
        assert_eq!(kinds.iter().any(|k| k == "belief"), show, "show_belief = {show}: {kinds:?}");
        drop(served);
    }
    std::fs::remove_dir_all(dir).ok();
}
