//! `mirl serve` in a real browser: headless Chromium, driven over the
//! DevTools protocol (a websocket, so no driver binary and no new crate).
//! `.ci/run` installs Chromium from the Debian packages; without it these
//! tests fail and say how to install it (they are never skipped).

use std::path::PathBuf;
use std::time::Duration;

#[path = "../support/mod.rs"]
mod support;

mod driver;
mod phone;

use driver::Browser;

use mirl::session::log::{FeedbackLog, Record};
use serde_json::{Value, json};

use support::{model, scratch, serve};

/// The body of a GET, as text.
fn http_get(address: &str, path: &str) -> String {
    support::http_get(address, path).text()
}

/// Where the screenshots go: cargo's scratch folder for tests (`target/tmp`).
fn shots() -> PathBuf {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// The file names in a tar archive (ustar headers, 512-byte blocks).
fn tar_names(tar: &[u8]) -> Vec<String> {
    let mut names = Vec::new();
    let mut at = 0;
    while at + 512 <= tar.len() && tar[at] != 0 {
        let header = &tar[at..at + 512];
        let field = |range: std::ops::Range<usize>| {
            let raw = &header[range];
            let end = raw.iter().position(|&b| b == 0).unwrap_or(raw.len());
            String::from_utf8_lossy(&raw[..end]).to_string()
        };
        let (name, prefix) = (field(0..100), field(345..500));
        let size = usize::from_str_radix(field(124..136).trim(), 8).unwrap_or(0);
        names.push(if prefix.is_empty() { name } else { format!("{prefix}/{name}") });
        at += 512 + size.div_ceil(512) * 512;
    }
    names
}

/// Standard base64 (the screenshot's encoding).
fn base64(text: &str) -> Vec<u8> {
    let value = |c: u8| match c {
        b'A'..=b'Z' => c - b'A',
        b'a'..=b'z' => c - b'a' + 26,
        b'0'..=b'9' => c - b'0' + 52,
        b'+' => 62,
        b'/' => 63,
        _ => panic!("not base64: {c}"),
    };
    let clean: Vec<u8> = text.bytes().filter(|&c| c != b'=').collect();
    let mut out = Vec::with_capacity(clean.len() * 3 / 4);
    for chunk in clean.chunks(4) {
        let v: Vec<u32> = chunk.iter().map(|&c| u32::from(value(c))).collect();
        let n = v.iter().fold(0u32, |acc, x| acc << 6 | x) << (6 * (4 - v.len()));
        let bytes = [(n >> 16) as u8, (n >> 8) as u8, n as u8];
        out.extend_from_slice(&bytes[..v.len() - 1]);
    }
    out
}

/// The step index and display time of the last step logged before `time`.
fn step_on_screen(log: &FeedbackLog, time: f64) -> Option<u64> {
    log.records
        .iter()
        .filter_map(|r| match r {
            Record::Step { index, time: t, .. } if *t <= time => Some(*index),
            _ => None,
        })
        .next_back()
}

const STUDY: &str = r#"
[study]
title = "Teach a robot"
consent = "You will teach a robot for a minute. We keep your signals. CONSENT-TEXT"
instructions = "Press up when you like what it does. INSTRUCTIONS-TEXT"
minutes = 5.0
[[study.conditions]]
name = "steady"
model = "model/pretrain.safetensors"
speed = 2.0
[[study.conditions]]
name = "brisk"
model = "model/pretrain.safetensors"
pace = 0.3  # the older spelling (seconds a step) still reads
credit = { min_delay = 0.1, max_delay = 2.0 }
[[study.questions]]
id = "fun"
text = "How much did you enjoy it?"
kind = "scale"
[[study.questions]]
id = "comment"
text = "Anything to tell us?"
kind = "text"
"#;

/// The teaching screen's parts: seen in the session only.
const TEACHING: [&str; 6] = ["approve", "disapprove", "pause", "board", "timeRow", "finish"];

/// Asserts the stage box is seen and no part of the teaching screen is.
async fn only_the_stage_is_seen(page: &mut Browser, stage: &str) {
    assert!(page.visible("stage").await, "{stage}: the stage's box is seen");
    let seen = page.seen(&TEACHING).await;
    assert!(seen.iter().all(|(_, v)| !v), "{stage}: {seen:?}");
}

/// Asserts the teaching screen is seen and the stage box is not.
async fn only_teaching_is_seen(page: &mut Browser) {
    assert!(!page.visible("stage").await, "the session: no stage box");
    let seen = page.seen(&TEACHING).await;
    assert!(seen.iter().all(|(_, v)| *v), "the session: {seen:?}");
}

/// A person's comment with n, y, spaces, a dash and an accent.
const COMMENT: &str = "nothing, yes it learnt — é";

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_participant_consents_teaches_with_keys_and_buttons_and_answers_in_chromium() {
    let dir = scratch("browser-one");
    model(&dir);
    std::fs::write(dir.join("study.toml"), STUDY).unwrap();
    let out = dir.join("run");
    let study = dir.join("study.toml");
    let served = serve(&["--study", study.to_str().unwrap()], &out, 2);
    let (address, links) = (served.address.clone(), served.links.clone());
    let (id, link) = (links[0].0.clone(), served.url(0));
    let folder = out.join("participants").join(&id);
    let mut page = Browser::open(&dir.join("profile"), 1280, 800).await;
    page.call("Page.navigate", json!({"url": link})).await;
    // Consent first: nothing is recorded before it, and the teaching
    // screen is not seen (issue 24: `main {display: grid}` beat `hidden`).
    page.until("document.body.innerText.includes('CONSENT-TEXT')").await;
    assert!(!folder.join("feedback.jsonl").exists(), "no session before consent");
    only_the_stage_is_seen(&mut page, "consent").await;
    // y and space there are not teaching: no error, nothing sent.
    page.key("y", "KeyY", 89).await;
    page.key(" ", "Space", 32).await;
    tokio::time::sleep(Duration::from_millis(400)).await;
    assert_eq!(page.eval("document.getElementById('stageStatus').textContent").await, json!(""));
    page.screenshot(&shots().join("mirl-serve-desktop-consent.png")).await;
    page.click("stage-iagree").await;
    page.until("document.body.innerText.includes('INSTRUCTIONS-TEXT')").await;
    assert!(!folder.join("feedback.jsonl").exists(), "no session before the start");
    only_the_stage_is_seen(&mut page, "instructions").await;
    page.screenshot(&shots().join("mirl-serve-desktop-instructions.png")).await;
    page.click("stage-start").await;
    page.until("stage === 'session' && frame !== null").await;
    only_teaching_is_seen(&mut page).await;
    // Words a participant knows.
    let text = page.eval("document.getElementById('teach').innerText").await;
    let text = text.as_str().unwrap();
    for word in ["Round", "Your answers so far", "Robot speed", "Time left"] {
        assert!(text.contains(word), "{word} in {text}");
    }
    for jargon in ["Episode", "signals", "steps a second"] {
        assert!(!text.contains(jargon), "{jargon} in {text}");
    }
    // Frames arrive and are drawn: the step on screen moves on.
    page.until(
        "typeof frame === 'object' && frame !== null && frame.step !== null && frame.step > 2",
    )
    .await;
    // Pause (space), so the step on screen is known when each signal is given.
    page.key(" ", "Space", 32).await;
    page.until("paused === true && lastShown === frame.frame").await;
    let mut on_screen = Vec::new();
    for (i, press) in ["up", "n", "click-approve", "click-disapprove"].iter().enumerate() {
        let step = page.eval("frame.step").await.as_u64().unwrap();
        on_screen.push(step);
        match *press {
            "up" => page.key("ArrowUp", "ArrowUp", 38).await,
            "n" => page.key("n", "KeyN", 78).await,
            "click-approve" => page.click("approve").await,
            _ => page.click("disapprove").await,
        }
        page.until(&format!("document.getElementById('signals').textContent === '{}'", i + 1))
            .await;
        // Go on for a few frames, then pause again for the next one.
        page.key(" ", "Space", 32).await;
        page.until(&format!("frame.step >= {}", step + 3)).await;
        page.key(" ", "Space", 32).await;
        page.until("paused === true && lastShown === frame.frame").await;
    }
    page.screenshot(&shots().join("mirl-serve-desktop-session.png")).await;
    page.eval("window.confirm = () => true").await;
    page.click("finish").await;
    // The questionnaire: a bad answer is refused, then answered.
    page.until("document.getElementById('questions') !== null").await;
    only_the_stage_is_seen(&mut page, "questionnaire").await;
    page.click("stage-send").await;
    page.until("document.getElementById('stageStatus').textContent.includes('please answer')")
        .await;
    page.click("answer-fun-4").await;
    // Typed, key by key: n, y and space are the comment's, not signals
    // (issue 24: stored as "othig,esitleart").
    page.click("answer-comment").await;
    page.type_text(COMMENT).await;
    assert_eq!(page.eval("document.getElementById('answer-comment').value").await, json!(COMMENT));
    page.screenshot(&shots().join("mirl-serve-desktop-questionnaire.png")).await;
    page.click("stage-send").await;
    page.until("document.body.innerText.includes('Everything is saved')").await;
    only_the_stage_is_seen(&mut page, "done").await;
    page.screenshot(&shots().join("mirl-serve-desktop-done.png")).await;

    // The participant's log: four signals, approve, disapprove, approve,
    // disapprove, each credited to the step that was on screen.
    let log = FeedbackLog::load(&folder.join("feedback.jsonl")).unwrap();
    let signals: Vec<(f32, f64)> = log.signals().collect();
    let values: Vec<f32> = signals.iter().map(|s| s.0).collect();
    assert_eq!(values, [1.0, -1.0, 1.0, -1.0]);
    for ((_, time), step) in signals.iter().zip(&on_screen) {
        assert_eq!(step_on_screen(&log, *time), Some(*step), "a signal at {time}");
    }
    assert!(log.records.iter().any(|r| matches!(r, Record::End { .. })));
    // The first to consent got the first condition (and its credit window's default).
    let answers: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("answers.json")).unwrap())
            .unwrap();
    assert_eq!(answers, json!({"fun": "4", "comment": COMMENT}));
    assert_eq!(log.signals().count(), 4, "typing the comment sent no signal");
    let progress: Value =
        serde_json::from_str(&std::fs::read_to_string(folder.join("progress.json")).unwrap())
            .unwrap();
    assert_eq!((&progress["stage"], &progress["condition"]), (&json!("done"), &json!(0)));
    let used = progress["used_seconds"].as_f64().unwrap();
    assert!(used > 1.0 && used < 120.0, "{progress}");
    // The researcher's page lists them; its archive holds their folder.
    let researcher = served.researcher.clone();
    let status: Value =
        serde_json::from_str(&http_get(&address, &format!("/r/{researcher}/status.json"))).unwrap();
    assert_eq!(status["participants"][0]["stage"], "done");
    assert_eq!(status["participants"][0]["condition"], "steady");
    assert_eq!(status["participants"][0]["signals"], 4);
    assert_eq!(status["participants"][1]["stage"], "consent");
    assert_eq!(status["assigned"], json!([1, 0]));
    let tar = support::http_get(&address, &format!("/r/{researcher}/logs.tar")).body;
    let names = tar_names(&tar);
    for file in ["feedback.jsonl", "personalised.safetensors", "answers.json", "delays.json"] {
        let want = format!("participants/{id}/{file}");
        assert!(names.contains(&want), "{want} not in {names:?}");
    }
    // Without the token, nothing.
    let wrong = format!("/r/{}/status.json", "0".repeat(32));
    assert!(http_get(&address, &wrong).contains("No such page"));
    // The second participant to consent gets the other condition.
    let mut second = Browser::open(&dir.join("profile-2"), 1280, 800).await;
    second.call("Page.navigate", json!({"url": served.url(1)})).await;
    second.until("document.getElementById('stage-iagree') !== null").await;
    second.click("stage-iagree").await;
    second.until("document.body.innerText.includes('INSTRUCTIONS-TEXT')").await;
    let progress: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("participants").join(&links[1].0).join("progress.json"))
            .unwrap(),
    )
    .unwrap();
    assert_eq!(progress["condition"], 1);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_browsers_at_once_never_see_each_others_sessions() {
    let dir = scratch("browser-two");
    let model = model(&dir);
    let out = dir.join("run");
    let served = serve(&["--model", model.to_str().unwrap()], &out, 2);
    let links = served.links.clone();
    // One desktop-sized, one phone-sized.
    let mut a = Browser::open(&dir.join("profile-a"), 1280, 800).await;
    let mut b = Browser::open(&dir.join("profile-b"), 390, 844).await;
    a.call("Page.navigate", json!({"url": served.url(0)})).await;
    b.call("Page.navigate", json!({"url": served.url(1)})).await;
    for page in [&mut a, &mut b] {
        page.until("typeof frame === 'object' && frame !== null && frame.step !== null").await;
    }
    assert_eq!(a.eval("world.participant").await, json!(links[0].0));
    assert_eq!(b.eval("world.participant").await, json!(links[1].0));
    // a approves three times, b disapproves once.
    for i in 1..=3 {
        a.key("y", "KeyY", 89).await;
        a.until(&format!("document.getElementById('signals').textContent === '{i}'")).await;
    }
    b.key("ArrowDown", "ArrowDown", 40).await;
    b.until("document.getElementById('signals').textContent === '1'").await;
    // The phone-sized page fits its width: no sideways scrolling.
    assert_eq!(
        b.eval("document.documentElement.scrollWidth <= window.innerWidth").await,
        json!(true)
    );
    b.screenshot(&shots().join("mirl-serve-phone.png")).await;
    let kept = |id: &str| {
        let log =
            FeedbackLog::load(&out.join("participants").join(id).join("feedback.jsonl")).unwrap();
        log.signals().map(|s| s.0).collect::<Vec<f32>>()
    };
    assert_eq!(kept(&links[0].0), [1.0, 1.0, 1.0]);
    assert_eq!(kept(&links[1].0), [-1.0]);
    // A link with one digit changed is nobody's.
    let mut wrong = served.url(0);
    let last = wrong.pop().unwrap();
    wrong.push(if last == '0' { '1' } else { '0' });
    a.call("Page.navigate", json!({"url": wrong})).await;
    a.until("document.body.innerText.includes('No such participant')").await;
}
