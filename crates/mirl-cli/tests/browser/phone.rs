//! The study's page at a phone's size: each stage read from its top, the
//! speed slider, the pause and the clock, the stop estimate, stated
//! preferences before and after.

use std::time::{Duration, Instant};

use mirl::session::log::FeedbackLog;
use serde_json::{Value, json};

use super::*;
use crate::support::{model, scratch, serve};

/// A study of `minutes` with one condition and a comment question.
fn short_study(minutes: f64) -> String {
    format!(
        "[study]\ntitle = \"Teach a robot\"\nconsent = \"CONSENT-TEXT\"\n\
         instructions = \"INSTRUCTIONS-TEXT\"\nminutes = {minutes}\n\
         [[study.conditions]]\nname = \"only\"\nmodel = \"model/pretrain.safetensors\"\nspeed = 3.0\n\
         [[study.questions]]\nid = \"comment\"\ntext = \"Anything to tell us?\"\nkind = \"text\"\n"
    )
}

/// Frames the page drew in `ms` milliseconds.
async fn frames_in(page: &mut Browser, ms: u64) -> u64 {
    let before = page.eval("frame.frame").await.as_u64().unwrap();
    tokio::time::sleep(Duration::from_millis(ms)).await;
    page.eval("frame.frame").await.as_u64().unwrap() - before
}

/// Consents and starts; waits for the robot on screen.
async fn consent_and_start(page: &mut Browser) {
    page.until("document.getElementById('stage-iagree') !== null").await;
    page.click("stage-iagree").await;
    page.until("document.getElementById('stage-start') !== null").await;
    page.click("stage-start").await;
    page.until("stage === 'session' && frame !== null && lastShown > 0").await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_a_phone_each_stage_is_read_from_its_top_and_a_long_comment_arrives() {
    // Issue 24: after "I am done" (below the fold) the questionnaire
    // opened above the view; 500 x "é" fitted the box but not the server's
    // message limit, and every answer was lost without a word.
    let dir = scratch("browser-phone");
    model(&dir);
    std::fs::write(dir.join("study.toml"), short_study(5.0)).unwrap();
    let out = dir.join("run");
    let study = dir.join("study.toml");
    let served = serve(&["--study", study.to_str().unwrap()], &out, 1);
    let folder = out.join("participants").join(&served.links[0].0);
    let mut page = Browser::open(&dir.join("profile"), 390, 844).await;
    page.call("Page.navigate", json!({"url": served.url(0)})).await;
    page.until("document.getElementById('stage-iagree') !== null").await;
    only_the_stage_is_seen(&mut page, "consent").await;
    page.screenshot(&shots().join("mirl-serve-phone-consent.png")).await;
    page.click("stage-iagree").await;
    page.until("document.getElementById('stage-start') !== null").await;
    only_the_stage_is_seen(&mut page, "instructions").await;
    page.screenshot(&shots().join("mirl-serve-phone-instructions.png")).await;
    page.click("stage-start").await;
    page.until("stage === 'session' && frame !== null && lastShown > 0").await;
    only_teaching_is_seen(&mut page).await;
    assert_eq!(
        page.eval("document.documentElement.scrollWidth <= window.innerWidth").await,
        json!(true),
        "no sideways scrolling"
    );
    page.screenshot(&shots().join("mirl-serve-phone-session.png")).await;
    // "I am done" is below the fold: scrolled to, pressed.
    let below = page
        .eval("document.getElementById('finish').getBoundingClientRect().top > window.innerHeight")
        .await;
    assert_eq!(below, json!(true), "the phone's fold is above the button");
    page.eval("document.getElementById('finish').scrollIntoView(); window.confirm = () => true")
        .await;
    page.click("finish").await;
    page.until("document.getElementById('questions') !== null").await;
    // The questionnaire is in view from its heading; nothing in view says
    // the study is over.
    let top = page
        .eval(
            "(() => { const r = document.querySelector('#stage h1').getBoundingClientRect(); \
               return r.top >= 0 && r.bottom <= window.innerHeight; })()",
        )
        .await;
    assert_eq!(top, json!(true), "the heading is in view");
    assert_eq!(page.eval("window.scrollY").await, json!(0));
    only_the_stage_is_seen(&mut page, "questionnaire").await;
    let seen = page.eval("document.body.innerText").await;
    assert!(!seen.as_str().unwrap().contains("close this page"), "{seen}");
    page.screenshot(&shots().join("mirl-serve-phone-questionnaire.png")).await;
    // 500 accented letters: the page's box takes them, the server too.
    let long = "é".repeat(500);
    page.click("answer-comment").await;
    page.call("Input.insertText", json!({"text": long})).await;
    page.until("document.getElementById('count-comment').textContent.startsWith('500 of 500')")
        .await;
    // The connection drops before sending: the page says so, reconnects,
    // and what was typed stays (issue 24: after "finished" it never
    // reconnected, and a lost message was lost without a word).
    page.eval("socket.close(); true").await;
    page.until("document.getElementById('banner').textContent.includes('not sent yet')").await;
    page.until("document.getElementById('banner').hidden === true").await;
    assert_eq!(
        page.eval("document.getElementById('answer-comment').value").await,
        json!(long),
        "the typed answer survives the reconnection"
    );
    page.click("stage-send").await;
    page.until("document.body.innerText.includes('Everything is saved')").await;
    only_the_stage_is_seen(&mut page, "done").await;
    page.screenshot(&shots().join("mirl-serve-phone-done.png")).await;
    let answers: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("answers.json")).unwrap())
            .unwrap();
    assert_eq!(answers["comment"], json!(long));
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_speed_slider_the_pause_clock_and_a_second_tab_do_what_they_say() {
    // Issue 24: the slider ran backwards; "Time left" ran on while paused
    // and "Go on" then ended the session; a second tab took the session
    // over and the first still said "Connected." with its presses dropped.
    let dir = scratch("browser-controls");
    model(&dir);
    std::fs::write(dir.join("study.toml"), short_study(1.0)).unwrap();
    let out = dir.join("run");
    let study = dir.join("study.toml");
    let served = serve(&["--study", study.to_str().unwrap()], &out, 1);
    let status_url = format!("/r/{}/status.json", served.researcher);
    let minutes = || -> f64 {
        let status: Value = serde_json::from_str(&http_get(&served.address, &status_url)).unwrap();
        status["participants"][0]["minutes"].as_f64().unwrap()
    };
    let mut page = Browser::open(&dir.join("profile"), 1280, 800).await;
    page.call("Page.navigate", json!({"url": served.url(0)})).await;
    consent_and_start(&mut page).await;
    // The slider: right is fast, left is slow, as the robot moves.
    let slide = "(v) => { const s = document.getElementById('speed'); s.value = v; \
                 s.dispatchEvent(new Event('input')); s.dispatchEvent(new Event('change')); return true; }";
    page.eval(&format!("({slide})(100)")).await;
    page.until("document.getElementById('speedText').textContent === '10 moves a second'").await;
    let fast = frames_in(&mut page, 1500).await;
    page.eval(&format!("({slide})(0)")).await;
    page.until("document.getElementById('speedText').textContent === 'one move every 5.0 s'").await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let slow = frames_in(&mut page, 1500).await;
    assert!(fast >= 6 && slow <= 1, "right end {fast} frames in 1.5 s, left end {slow}");
    page.eval(&format!("({slide})(60)")).await;
    // Paused, the clock stops on the page and on the server alike.
    page.click("pause").await;
    page.until("paused === true").await;
    tokio::time::sleep(Duration::from_millis(300)).await;
    let shown = page.eval("document.getElementById('timeLeft').textContent").await;
    let server = minutes();
    tokio::time::sleep(Duration::from_secs(3)).await;
    let later = page.eval("document.getElementById('timeLeft').textContent").await;
    assert_eq!(shown, later, "the page's clock stops while paused");
    assert!(later.as_str().unwrap().ends_with("(paused)"), "{later}");
    assert!((minutes() - server).abs() < 1e-9, "the server's clock stops while paused");
    let page_left = |text: &Value| {
        let t = text.as_str().unwrap().split(' ').next().unwrap().to_string();
        let (m, s) = t.split_once(':').unwrap();
        m.parse::<f64>().unwrap() * 60.0 + s.parse::<f64>().unwrap()
    };
    let server_left = 60.0 - server * 60.0;
    assert!((page_left(&later) - server_left).abs() <= 1.5, "{later} against {server_left:.1} s");
    page.click("pause").await;
    page.until("paused === false").await;
    tokio::time::sleep(Duration::from_millis(2500)).await;
    let going = page.eval("document.getElementById('timeLeft').textContent").await;
    assert!(page_left(&going) <= page_left(&later) - 1.0, "{going} after {later}");
    assert_eq!(page.eval("stage").await, json!("session"), "going on did not end it");
    page.screenshot(&shots().join("mirl-serve-desktop-controls.png")).await;
    // A second tab: the first is told, and stops.
    let mut second = Browser::open(&dir.join("profile-2"), 1280, 800).await;
    second.call("Page.navigate", json!({"url": served.url(0)})).await;
    second.until("stage === 'session' && frame !== null && lastShown > 0").await;
    page.until("document.getElementById('banner').textContent.includes('another tab')").await;
    assert!(page.visible("banner").await, "the first tab shows it");
    page.until("socket.readyState === WebSocket.CLOSED").await;
    page.screenshot(&shots().join("mirl-serve-desktop-replaced.png")).await;
    let log_path = out.join("participants").join(&served.links[0].0).join("feedback.jsonl");
    let kept = || FeedbackLog::load(&log_path).unwrap().signals().count();
    second.key("y", "KeyY", 89).await;
    second.until("document.getElementById('signals').textContent === '1'").await;
    let before = kept();
    page.key("y", "KeyY", 89).await;
    tokio::time::sleep(Duration::from_millis(1500)).await;
    assert_eq!(kept(), before, "the replaced tab records nothing");
    assert_eq!(page.eval("socket.readyState === WebSocket.CLOSED").await, json!(true));
    // The researcher's page: the participant by condition name, with their
    // link; when the server dies, it says so.
    let researcher = format!("http://{}/r/{}", served.address, served.researcher);
    page.call("Page.navigate", json!({"url": researcher})).await;
    page.until("document.getElementById('rows').children.length === 1").await;
    let row = page.eval("document.getElementById('rows').innerText").await;
    assert!(row.as_str().unwrap().contains("only"), "{row}");
    let link = page.eval("document.querySelector('#rows a').href").await;
    assert_eq!(link, json!(served.url(0)));
    assert!(!page.visible("lost").await);
    let mut served = served;
    served.child.kill().unwrap();
    served.child.wait().unwrap();
    page.until("document.getElementById('lost').hidden === false").await;
    assert!(page.visible("lost").await, "it says it lost the server");
    page.screenshot(&shots().join("mirl-serve-desktop-researcher-lost.png")).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_a_phone_the_robot_says_what_it_would_reach_and_ends_when_it_has_learnt_enough() {
    // A robot for any preference (the learner is `infer`); the person
    // approves each strawberry picked and disapproves every other pick,
    // with the keys; the study ends the session at "at least 70 %".
    let dir = scratch("browser-enough");
    support::any_preference_model(&dir);
    let study = "[study]\ntitle = \"Teach a robot\"\nconsent = \"CONSENT-TEXT\"\n\
         instructions = \"INSTRUCTIONS-TEXT\"\nminutes = 30\nstop_at_estimate = 0.7\n\
         [[study.conditions]]\nname = \"only\"\nmodel = \"model/pretrain.safetensors\"\nspeed = 10.0\n\
         [[study.questions]]\nid = \"comment\"\ntext = \"Anything to tell us?\"\nkind = \"text\"\n";
    std::fs::write(dir.join("study.toml"), study).unwrap();
    let out = dir.join("run");
    let path = dir.join("study.toml");
    let served = serve(&["--study", path.to_str().unwrap()], &out, 1);
    let mut page = Browser::open(&dir.join("profile"), 390, 844).await;
    page.call("Page.navigate", json!({"url": served.url(0)})).await;
    consent_and_start(&mut page).await;
    // The belief panel is seen; before any answer it says it does not know yet.
    page.until("document.getElementById('stopEstimate').textContent !== ''").await;
    assert!(page.visible("beliefPanel").await && page.visible("stopEstimate").await);
    let said = page.eval("document.getElementById('stopEstimate').textContent").await;
    assert!(said.as_str().unwrap().contains("not known until"), "{said}");
    // Half a second after a pick is seen (the credit window starts 0.2 s back).
    let (mut judged, mut due, mut shot) = (0, Vec::new(), false);
    let started = Instant::now();
    while page.eval("stage").await == json!("session") {
        assert!(started.elapsed() < Duration::from_secs(240), "the session should have ended");
        let picked =
            page.eval("frame && frame.picked !== null ? [frame.frame, frame.picked] : null").await;
        if let Some([Some(frame), kind]) = picked.as_array().map(|a| [a[0].as_u64(), a[1].as_u64()])
            && frame > judged
        {
            judged = frame;
            due.push((Instant::now() + Duration::from_millis(500), kind == Some(0)));
        }
        if let Some(&(at, liked)) = due.first()
            && Instant::now() >= at
        {
            due.remove(0);
            if liked {
                page.key("y", "KeyY", 89).await;
            } else {
                page.key("n", "KeyN", 78).await;
            }
        }
        if !shot
            && page
                .eval("document.getElementById('stopEstimate').textContent")
                .await
                .as_str()
                .is_some_and(|t| t.contains("about"))
        {
            // Seen as the person sees it, beside the board.
            assert!(page.visible("stopEstimate").await && page.visible("board").await);
            page.screenshot(&shots().join("mirl-serve-phone-estimate.png")).await;
            // And on a desktop's screen, beside the board, then back to the phone.
            page.resize(1280, 800).await;
            assert!(page.visible("stopEstimate").await && page.visible("board").await);
            page.screenshot(&shots().join("mirl-serve-desktop-estimate.png")).await;
            page.resize(390, 844).await;
            shot = true;
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    assert!(shot, "the panel gave an estimate before the end");
    // The session ended because it had learnt enough, and says so where it is read.
    page.until("stage === 'questionnaire'").await;
    let text = page.eval("document.getElementById('stage').innerText").await;
    assert!(text.as_str().unwrap().contains("The robot has learnt enough from you."), "{text}");
    assert!(page.visible("stage").await);
    // What the panel last said: about some %, at least 70 % or more.
    let said = page.eval("document.getElementById('stopEstimate').textContent").await;
    let said = said.as_str().unwrap().to_string();
    let at_least: f64 = said
        .split("at least ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{said}"));
    assert!(said.starts_with("If you stopped now: about ") && at_least >= 70.0, "{said}");
    page.screenshot(&shots().join("mirl-serve-phone-learnt-enough.png")).await;
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

/// Picks option `index` (0: "choose…") of the select `id` with the keys a
/// person uses: focus it, then the down arrow.
async fn choose(page: &mut Browser, id: &str, index: usize) {
    page.eval(&format!("document.getElementById('{id}').focus(); true")).await;
    for _ in 0..index {
        page.key("ArrowDown", "ArrowDown", 40).await;
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn on_a_phone_a_participant_says_what_they_like_before_teaching_and_at_the_end() {
    // Issue 28: the study's analysis scores each robot against what its
    // participant said they wanted.
    let dir = scratch("browser-stated");
    model(&dir);
    let study = short_study(0.05) + "[study.stated]\n";
    std::fs::write(dir.join("study.toml"), study).unwrap();
    let out = dir.join("run");
    let study = dir.join("study.toml");
    let served = serve(&["--study", study.to_str().unwrap()], &out, 1);
    let folder = out.join("participants").join(&served.links[0].0);
    let mut page = Browser::open(&dir.join("profile"), 390, 844).await;
    page.call("Page.navigate", json!({"url": served.url(0)})).await;
    page.until("document.getElementById('stage-iagree') !== null").await;
    assert!(!page.visible("stated").await, "not asked before consent");
    page.click("stage-iagree").await;
    page.until("document.getElementById('stage-start') !== null").await;
    only_the_stage_is_seen(&mut page, "instructions").await;
    let fruit = ["stated-0", "stated-1", "stated-2"];
    let seen = page.seen(&fruit).await;
    assert!(page.visible("stated").await && seen.iter().all(|(_, v)| *v), "{seen:?}");
    let text = page.eval("document.getElementById('stated').innerText").await;
    for words in ["How much do you like each fruit?", "strawberry", "apple", "blueberry"] {
        assert!(text.as_str().unwrap().contains(words), "{words} in {text}");
    }
    // Start before saying: the page asks, and nothing begins.
    page.click("stage-start").await;
    page.until(
        "document.getElementById('stageStatus').textContent === \
         'Please say how much you like strawberry.'",
    )
    .await;
    assert!(!folder.join("stated.json").exists() && !folder.join("feedback.jsonl").exists());
    // Strawberries a lot, apples a little, blueberries not at all.
    choose(&mut page, "stated-0", 5).await;
    choose(&mut page, "stated-1", 4).await;
    choose(&mut page, "stated-2", 1).await;
    let chosen =
        page.eval("[0, 1, 2].map(i => document.getElementById(`stated-${i}`).value)").await;
    assert_eq!(chosen, json!(["like a lot", "like a little", "dislike a lot"]));
    assert_eq!(
        page.eval("document.documentElement.scrollWidth <= window.innerWidth").await,
        json!(true),
        "no sideways scrolling"
    );
    page.screenshot(&shots().join("mirl-serve-phone-stated.png")).await;
    // On a desktop's screen too: every choice seen, as chosen.
    page.resize(1280, 800).await;
    let seen = page.seen(&fruit).await;
    assert!(page.visible("stated").await && seen.iter().all(|(_, v)| *v), "{seen:?}");
    assert_eq!(
        page.eval("[0, 1, 2].map(i => document.getElementById(`stated-${i}`).value)").await,
        chosen
    );
    page.screenshot(&shots().join("mirl-serve-desktop-stated.png")).await;
    page.resize(390, 844).await;
    page.click("stage-start").await;
    page.until("stage === 'session' && frame !== null && lastShown > 0").await;
    only_teaching_is_seen(&mut page).await;
    assert!(!page.visible("stated").await, "not asked while teaching");
    // The time is up (3 s): the questionnaire asks again, nothing chosen.
    page.until("document.getElementById('questions') !== null").await;
    only_the_stage_is_seen(&mut page, "questionnaire").await;
    assert!(page.visible("stated-0").await, "asked again at the end");
    let blank = page.eval("[0, 1, 2].map(i => document.getElementById(`stated-${i}`).value)").await;
    assert_eq!(blank, json!(["", "", ""]), "not filled in from the start");
    page.click("answer-comment").await;
    page.type_text("ok").await;
    choose(&mut page, "stated-0", 4).await;
    choose(&mut page, "stated-1", 4).await;
    page.click("stage-send").await;
    page.until(
        "document.getElementById('stageStatus').textContent === \
         'Please say how much you like blueberry.'",
    )
    .await;
    choose(&mut page, "stated-2", 2).await;
    page.screenshot(&shots().join("mirl-serve-phone-stated-after.png")).await;
    page.click("stage-send").await;
    page.until("document.body.innerText.includes('Everything is saved')").await;
    let record: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("stated.json")).unwrap())
            .unwrap();
    assert_eq!(record["fruit_types"], json!(["strawberry", "apple", "blueberry"]));
    assert_eq!(record["before"]["labels"], json!(["like a lot", "like a little", "dislike a lot"]));
    assert_eq!(record["before"]["weights"], json!([1.0, 0.5, -1.0]));
    assert_eq!(record["after"]["weights"], json!([0.5, 0.5, -0.5]));
    let answers: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("answers.json")).unwrap())
            .unwrap();
    assert_eq!(answers, json!({"comment": "ok"}));
}
