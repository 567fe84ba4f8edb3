//! `mirl serve` in a real browser: headless Chromium, driven over the
//! DevTools protocol (a websocket, so no driver binary and no new crate).
//! `.ci/run` installs Chromium from the Debian packages; without it these
//! tests fail and say how to install it (they are never skipped).

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

mod support;

use futures_util::{SinkExt, StreamExt};
use mirl::session::log::{FeedbackLog, Record};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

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

struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn chromium() -> String {
    for name in ["chromium", "chromium-browser", "google-chrome"] {
        if Command::new(name).arg("--version").output().is_ok_and(|o| o.status.success()) {
            return name.to_string();
        }
    }
    panic!(
        "these tests need headless Chromium: install it (Debian/Ubuntu: \
         `sudo apt-get install chromium`), as .ci/run does"
    );
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

/// One browser page under the DevTools protocol.
struct Browser {
    _process: Killed,
    socket: Socket,
    next_id: u64,
}

impl Browser {
    /// A headless Chromium of `width x height` CSS pixels, on its blank page.
    async fn open(profile: &Path, width: u32, height: u32) -> Self {
        let mut child = Command::new(chromium())
            .args([
                "--headless=new",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--remote-debugging-port=0",
                &format!("--window-size={width},{height}"),
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg("about:blank")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        let stderr = child.stderr.take().unwrap();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                if let Some(url) = line.strip_prefix("DevTools listening on ") {
                    let _ = tx.send(url.to_string());
                }
            }
        });
        let browser_url = rx.recv_timeout(Duration::from_secs(30)).expect("Chromium started");
        let port = browser_url.split(':').nth(2).unwrap().split('/').next().unwrap().to_string();
        // The page's own endpoint, from the list of targets.
        let list = http_get(&format!("127.0.0.1:{port}"), "/json/list");
        let targets: Value = serde_json::from_str(&list).unwrap();
        let page = targets
            .as_array()
            .unwrap()
            .iter()
            .find(|t| t["type"] == "page")
            .expect("a page target")["webSocketDebuggerUrl"]
            .as_str()
            .unwrap()
            .to_string();
        let (socket, _) = tokio_tungstenite::connect_async(page).await.unwrap();
        let mut browser = Self { _process: Killed(child), socket, next_id: 0 };
        browser.call("Page.enable", json!({})).await;
        browser.resize(width, height).await;
        browser
    }

    /// A screen of `width` x `height` (a phone's below 600 wide).
    async fn resize(&mut self, width: u32, height: u32) {
        let metrics = json!({"width": width, "height": height, "deviceScaleFactor": 1, "mobile": width < 600});
        self.call("Emulation.setDeviceMetricsOverride", metrics).await;
    }

    async fn call(&mut self, method: &str, params: Value) -> Value {
        self.next_id += 1;
        let id = self.next_id;
        let message = json!({"id": id, "method": method, "params": params});
        self.socket.send(Message::Text(message.to_string().into())).await.unwrap();
        loop {
            let reply = tokio::time::timeout(Duration::from_secs(30), self.socket.next())
                .await
                .expect("Chromium answered")
                .unwrap()
                .unwrap();
            if let Message::Text(text) = reply {
                let v: Value = serde_json::from_str(text.as_str()).unwrap();
                if v["id"] == id {
                    assert!(v.get("error").is_none(), "{method}: {v}");
                    return v["result"].clone();
                }
            }
        }
    }

    async fn eval(&mut self, expression: &str) -> Value {
        let r = self
            .call("Runtime.evaluate", json!({"expression": expression, "returnByValue": true}))
            .await;
        r["result"]["value"].clone()
    }

    /// Waits until `expression` is true in the page.
    async fn until(&mut self, expression: &str) {
        let start = Instant::now();
        while self.eval(expression).await != json!(true) {
            assert!(start.elapsed() < Duration::from_secs(30), "the page never had {expression}");
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
    }

    async fn key(&mut self, key: &str, code: &str, key_code: u32) {
        for kind in ["keyDown", "keyUp"] {
            let text = if key.len() == 1 && kind == "keyDown" { key } else { "" };
            let params = json!({"type": kind, "key": key, "code": code, "text": text,
                                "windowsVirtualKeyCode": key_code});
            self.call("Input.dispatchKeyEvent", params).await;
        }
    }

    /// A real mouse press and release at the middle of element `id`.
    async fn click(&mut self, id: &str) {
        let rect = self
            .eval(&format!(
                "(() => {{ const r = document.getElementById('{id}').getBoundingClientRect(); \
                 return [r.x + r.width / 2, r.y + r.height / 2]; }})()"
            ))
            .await;
        let (x, y) = (rect[0].as_f64().unwrap(), rect[1].as_f64().unwrap());
        for kind in ["mousePressed", "mouseReleased"] {
            let params = json!({"type": kind, "x": x, "y": y, "button": "left", "clickCount": 1});
            self.call("Input.dispatchMouseEvent", params).await;
        }
    }

    /// Whether element `id` is seen: laid out with a size, and neither it
    /// nor a parent hidden by its computed style (not by attributes).
    async fn visible(&mut self, id: &str) -> bool {
        self.eval(&format!(
            "(() => {{ const e = document.getElementById('{id}'); if (!e) return false; \
             const s = getComputedStyle(e); if (s.display === 'none' || s.visibility === 'hidden') \
             return false; const r = e.getBoundingClientRect(); return r.width > 0 && r.height > 0; }})()"
        ))
        .await
            == json!(true)
    }

    /// Which of `ids` are seen, as `id=true/false` (for messages).
    async fn seen(&mut self, ids: &[&str]) -> Vec<(String, bool)> {
        let mut out = Vec::new();
        for id in ids {
            out.push(((*id).to_string(), self.visible(id).await));
        }
        out
    }

    /// Types `text` as a person would: key presses for ASCII (so the
    /// page's key handler sees n, y and space), the input method's text for
    /// the rest (é, —).
    async fn type_text(&mut self, text: &str) {
        for ch in text.chars() {
            if ch == ' ' {
                self.key(" ", "Space", 32).await;
            } else if ch.is_ascii_alphabetic() {
                let upper = ch.to_ascii_uppercase();
                self.key(&ch.to_string(), &format!("Key{upper}"), u32::from(upper)).await;
            } else if ch.is_ascii_graphic() {
                self.key(&ch.to_string(), "", 0).await;
            } else {
                self.call("Input.insertText", json!({"text": ch.to_string()})).await;
            }
        }
    }

    async fn screenshot(&mut self, path: &Path) {
        let shot = self.call("Page.captureScreenshot", json!({"format": "png"})).await;
        let bytes = base64(shot["data"].as_str().unwrap());
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "a PNG");
        std::fs::write(path, bytes).unwrap();
    }
}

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
