//! `mirl serve` as a participant's page meets it: over a websocket, with
//! the page's clock. Each test starts the real binary on a free port.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

mod support;

use futures_util::{SinkExt, StreamExt};
use mirl::session::log::{FeedbackLog, Record};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use support::{Served, http_get, model, repo, scratch};

fn http_status(address: &str, path: &str) -> u16 {
    http_get(address, path).status
}

/// Starts `mirl serve` for `model` (and `extra` arguments).
fn serve(model: &Path, out: &Path, participants: usize, extra: &[&str]) -> Served {
    let mut args = vec!["--model", model.to_str().unwrap()];
    args.extend_from_slice(extra);
    support::serve(&args, out, participants)
}

/// `mirl serve --study` for `participants`, the study file's `[study]`
/// body given (its conditions' models are `model`, as `{model}` in `body`).
fn serve_study(
    dir: &Path,
    model: &Path,
    body: &str,
    participants: usize,
) -> (Served, std::path::PathBuf) {
    let study = body.replace("{model}", &format!("{:?}", model.display().to_string()));
    let path = dir.join("study.toml");
    std::fs::write(&path, study).unwrap();
    let out = dir.join("run");
    (serve(model, &out, participants, &["--study", path.to_str().unwrap()]), out)
}

type Socket =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn join(address: &str, token: &str) -> Socket {
    let (socket, _) =
        tokio_tungstenite::connect_async(format!("ws://{address}/ws/{token}")).await.unwrap();
    socket
}

async fn next_json(socket: &mut Socket) -> Value {
    loop {
        let message = tokio::time::timeout(Duration::from_secs(20), socket.next())
            .await
            .expect("the server answered within 20 s")
            .expect("the connection is open")
            .unwrap();
        if let Message::Text(text) = message {
            return serde_json::from_str(text.as_str()).unwrap();
        }
    }
}

async fn send(socket: &mut Socket, message: Value) {
    socket.send(Message::Text(message.to_string().into())).await.unwrap();
}

/// Joins as the participant of `token` in a study, agrees and starts: the
/// socket, the page's clock and the frames drawn so far.
async fn into_session(address: &str, token: &str) -> (Socket, f64, Vec<(u64, f64)>) {
    into_session_with(address, token, json!({"type": "start"})).await
}

/// [`into_session`], starting with the message `start` (stated
/// preferences with it, say).
async fn into_session_with(
    address: &str,
    token: &str,
    start: Value,
) -> (Socket, f64, Vec<(u64, f64)>) {
    let mut socket = join(address, token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "stage", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "consent", "agree": true})).await;
    until(&mut socket, "stage", &mut clock, &mut shown).await;
    send(&mut socket, start).await;
    until(&mut socket, "stage", &mut clock, &mut shown).await;
    (socket, clock, shown)
}

/// Waits for a message of `kind`, answering frames as a page would at page
/// time `*clock` (which moves 0.1 s a frame); returns it.
async fn until(
    socket: &mut Socket,
    kind: &str,
    clock: &mut f64,
    shown: &mut Vec<(u64, f64)>,
) -> Value {
    loop {
        let m = next_json(socket).await;
        if m["type"] == "frame" {
            *clock += 0.1;
            let frame = m["frame"].as_u64().unwrap();
            shown.push((frame, *clock));
            send(socket, json!({"type": "shown", "frame": frame, "t": *clock})).await;
        }
        if m["type"] == kind {
            return m;
        }
    }
}

/// Answers frame `m` as a page would (drawn at `*clock`, 0.1 s a frame)
/// and as a person who, half a second after each pick, approves a
/// strawberry and disapproves anything else (`due`: their signals not yet
/// given).
async fn judge_strawberries(
    socket: &mut Socket,
    m: &Value,
    clock: &mut f64,
    due: &mut Vec<(f64, i32)>,
) {
    *clock += 0.1;
    let frame = m["frame"].as_u64().unwrap();
    send(socket, json!({"type": "shown", "frame": frame, "t": *clock})).await;
    if let Some(kind) = m["picked"].as_u64() {
        due.push((*clock + 0.5, if kind == 0 { 1 } else { -1 }));
    }
    for &(_, value) in due.iter().filter(|(t, _)| *t <= *clock) {
        send(socket, json!({"type": "signal", "value": value, "t": *clock})).await;
    }
    due.retain(|(t, _)| *t > *clock);
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_participant_teaches_in_the_page_and_every_signal_is_kept_at_the_page_time() {
    let dir = scratch("serve-teach");
    let model = model(&dir);
    let out = dir.join("run");
    let served = serve(&model, &out, 2, &[]);
    let (id, token) = served.links[0].clone();
    // The page is served for a participant's link only.
    assert_eq!(http_status(&served.address, &format!("/p/{token}")), 200);
    assert_eq!(http_status(&served.address, "/p/0123456789abcdef0123456789abcdef"), 404);
    assert_eq!(http_status(&served.address, "/p/..%2F..%2Fparticipants.json"), 404);

    let mut socket = join(&served.address, &token).await;
    // The page's clock starts at 100 s (a page open for a while).
    send(&mut socket, json!({"type": "hello", "t": 100.0})).await;
    let welcome = next_json(&mut socket).await;
    assert_eq!(welcome["type"], "welcome");
    assert_eq!(welcome["participant"], id);
    let mut clock = 100.0;
    let mut shown = Vec::new();
    send(&mut socket, json!({"type": "speed", "steps_per_second": 10.0})).await;
    until(&mut socket, "state", &mut clock, &mut shown).await;
    // Approve 40 ms after each of 12 frames is drawn; a bad message and a
    // signal out of range on the way get errors and change nothing.
    let mut pressed = Vec::new();
    for i in 0..12 {
        until(&mut socket, "frame", &mut clock, &mut shown).await;
        if i == 5 {
            send(&mut socket, json!({"type": "open", "path": "/etc/passwd"})).await;
            let e = until(&mut socket, "error", &mut clock, &mut shown).await;
            assert!(e["message"].as_str().unwrap().contains("could not read"), "{e}");
            send(&mut socket, json!({"type": "signal", "value": 7, "t": clock})).await;
            let e = until(&mut socket, "error", &mut clock, &mut shown).await;
            assert!(e["message"].as_str().unwrap().contains("\"value\" is 1"), "{e}");
        }
        let t = clock + 0.04;
        pressed.push(t);
        let value = if i % 3 == 0 { -1 } else { 1 };
        send(&mut socket, json!({"type": "signal", "value": value, "t": t})).await;
        let ack = until(&mut socket, "ack", &mut clock, &mut shown).await;
        assert_eq!(ack["signal"], i + 1);
    }
    // Frames drawn before the end; one on its way then is logged at the end.
    let drawn = shown.len();
    send(&mut socket, json!({"type": "finish"})).await;
    let finished = until(&mut socket, "finished", &mut clock, &mut shown).await;
    assert_eq!(finished["signals"], 12);

    // The log: 12 signals at the page's press times, each step at the time
    // its frame was drawn, all mapped by one offset (the page's clock
    // against the session's), in order.
    let log_path = out.join("participants").join(&id).join("feedback.jsonl");
    let log = FeedbackLog::load(&log_path).unwrap();
    let signals: Vec<f64> = log
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Signal { time, .. } => Some(*time),
            _ => None,
        })
        .collect();
    let frames: Vec<f64> = log
        .records
        .iter()
        .filter_map(|r| match r {
            Record::Step { time, .. } | Record::Episode { time, .. } => Some(*time),
            _ => None,
        })
        .collect();
    assert_eq!(signals.len(), 12);
    let offset = frames[0] - shown[0].1;
    assert!(frames.len() >= drawn);
    for (logged, (_, page)) in frames.iter().zip(&shown[..drawn]) {
        assert!(
            (logged - (page + offset)).abs() < 1e-9,
            "a frame logged at {logged}, drawn at {page}"
        );
    }
    for (logged, page) in signals.iter().zip(&pressed) {
        assert!(
            (logged - (page + offset)).abs() < 1e-9,
            "a signal logged at {logged}, pressed at {page}"
        );
    }
    // The other participant's folder holds nothing of this one's.
    let other = out.join("participants").join(&served.links[1].0);
    assert!(!other.join("feedback.jsonl").exists());
    // And it replays: the checkpoint is the session's, bit for bit.
    let replay = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .arg("replay")
        .arg(&log_path)
        .arg("--out")
        .arg(dir.join("replayed.safetensors"))
        .output()
        .unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stderr));
    assert_eq!(
        std::fs::read(dir.join("replayed.safetensors")).unwrap(),
        std::fs::read(out.join("participants").join(&id).join("personalised.safetensors")).unwrap()
    );
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_page_that_drops_pauses_its_robot_and_a_restarted_server_resumes_the_session() {
    let dir = scratch("serve-restart");
    let model = model(&dir);
    let out = dir.join("run");
    let served = serve(&model, &out, 1, &[]);
    let token = served.links[0].1.clone();
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    send(&mut socket, json!({"type": "speed", "steps_per_second": 10.0})).await;
    for _ in 0..5 {
        until(&mut socket, "frame", &mut clock, &mut shown).await;
        send(&mut socket, json!({"type": "signal", "value": 1, "t": clock + 0.01})).await;
        until(&mut socket, "ack", &mut clock, &mut shown).await;
    }
    drop(socket);
    // Dropped: no frame is recorded while nobody watches.
    let log_path = out.join("participants/p-001/feedback.jsonl");
    std::thread::sleep(Duration::from_millis(600));
    let before = FeedbackLog::load(&log_path).unwrap().records.len();
    std::thread::sleep(Duration::from_millis(600));
    assert_eq!(FeedbackLog::load(&log_path).unwrap().records.len(), before);
    // Killed outright (kill -9): every acknowledged signal is on disk.
    drop(served);
    let log = FeedbackLog::load(&log_path).unwrap();
    assert_eq!(log.signals().count(), 5);
    // Served again on the same folder: the same link, the same session.
    let served = serve(&model, &out, 1, &[]);
    assert_eq!(served.links[0].1, token, "the links are kept");
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "signal", "value": -1, "t": clock + 0.01})).await;
    let ack = until(&mut socket, "ack", &mut clock, &mut shown).await;
    assert_eq!(ack["signal"], 6, "the session went on from its log");
    send(&mut socket, json!({"type": "finish"})).await;
    until(&mut socket, "finished", &mut clock, &mut shown).await;
    let log = FeedbackLog::load(&log_path).unwrap();
    assert!(log.records.iter().any(|r| matches!(r, Record::Resumed { .. })));
    let times: Vec<f64> = log.records.iter().filter_map(Record::time).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "one timeline across the restart");
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn sigterm_saves_every_session_and_reports_the_pages_delays() {
    let dir = scratch("serve-sigterm");
    let model = model(&dir);
    let out = dir.join("run");
    let mut served = serve(&model, &out, 2, &[]);
    let (mut clock, mut shown) = (0.0, Vec::new());
    for (_, token) in served.links.clone() {
        let mut socket = join(&served.address, &token).await;
        send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
        send(&mut socket, json!({"type": "speed", "steps_per_second": 10.0})).await;
        for _ in 0..4 {
            let frame = until(&mut socket, "frame", &mut clock, &mut shown).await;
            assert!(frame["robot"].is_array());
        }
        send(&mut socket, json!({"type": "signal", "value": 1, "t": clock + 0.01})).await;
        until(&mut socket, "ack", &mut clock, &mut shown).await;
    }
    let pid = served.child.id().to_string();
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let status = served.child.wait().unwrap();
    assert!(status.success(), "{status}");
    std::thread::sleep(Duration::from_millis(100));
    let printed = served.later.lock().unwrap().join("\n");
    assert!(printed.contains("2 session(s) saved"), "{printed}");
    for (id, _) in &served.links {
        let folder = out.join("participants").join(id);
        let log = FeedbackLog::load(&folder.join("feedback.jsonl")).unwrap();
        assert_eq!(log.signals().count(), 1);
        assert!(log.records.iter().any(|r| matches!(r, Record::Saved { .. })), "{id} saved");
        assert!(folder.join("personalised.safetensors").is_file());
        let delays: Value =
            serde_json::from_str(&std::fs::read_to_string(folder.join("delays.json")).unwrap())
                .unwrap();
        assert!(delays["round_trip"]["frames"].as_u64().unwrap() >= 4, "{delays}");
        assert!(delays["round_trip"]["median_ms"].as_f64().unwrap() < 1000.0, "{delays}");
    }
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn serving_beyond_loopback_needs_a_flag() {
    let out = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--model", "nothing.safetensors", "--address", "0.0.0.0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--allow-remote"), "{err}");
}

#[test]
fn bench_serve_measures_delivery_and_acknowledgement_and_loses_nothing() {
    let out = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args([
            "bench",
            "serve",
            "--participants",
            "3",
            "--max-participants",
            "3",
            "--seconds",
            "3",
            "--idle",
            "20",
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 4, "{text}");
    let level = &lines[0];
    assert_eq!(level["participants"], 3);
    assert!(level["step_delivery"]["count"].as_u64().unwrap() > 10, "{level}");
    assert_eq!(level["signals_lost"], 0, "{level}");
    assert_eq!(level["signals_logged"], level["signals_acked"], "{level}");
    assert!(level["server_cpu_share"].as_f64().unwrap() > 0.0, "{level}");
    // Killed with SIGKILL mid-session: every acknowledged signal is in a log,
    // and every participant's session comes back after the restart.
    let fault = &lines[1];
    assert_eq!(fault["fault"], "kill -9");
    assert_eq!(fault["signals_lost"], 0, "{fault}");
    assert_eq!(fault["resume_first_frame"]["count"], 3, "{fault}");
    // Idle (issue 24): participants who came and went cost no CPU, and
    // sockets piled onto one link are closed as each is replaced (300
    // left 300 descriptors open before).
    let idle = &lines[2];
    assert_eq!(idle["level"], "idle");
    assert_eq!(idle["participants"], 20);
    assert!(idle["idle_cpu_share"].as_f64().unwrap() <= 0.05, "{idle}");
    assert!(idle["status_json"]["max_ms"].as_f64().unwrap() <= 1000.0, "{idle}");
    let (before, after) = (
        idle["descriptors"].as_u64().unwrap(),
        idle["descriptors_after_one_link"].as_u64().unwrap(),
    );
    assert!(after <= before + 5, "replaced sockets are closed: {before} then {after}");
    assert_eq!(lines[3]["bench"], "serve");
}

/// The next message that is a reply of `kinds`, skipping frames (not drawn).
async fn reply(socket: &mut Socket, kinds: &[&str]) -> Value {
    loop {
        let m = next_json(socket).await;
        if kinds.iter().any(|k| m["type"] == *k) {
            return m;
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn floods_and_oversized_messages_are_refused_and_the_session_goes_on() {
    // Issue 24: a message over 1 KiB dropped the connection with no word.
    let dir = scratch("serve-flood");
    let model = model(&dir);
    let out = dir.join("run");
    let served = serve(&model, &out, 1, &[]);
    let token = served.links[0].1.clone();
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    // Paused after a frame is drawn (so no frame waits on a dropped `shown`).
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "pause", "paused": true})).await;
    until(&mut socket, "state", &mut clock, &mut shown).await;
    // 200 pauses at once: the burst passes, the rest are refused by name.
    for _ in 0..200 {
        send(&mut socket, json!({"type": "pause", "paused": true})).await;
    }
    let refused = until(&mut socket, "error", &mut clock, &mut shown).await;
    assert!(refused["message"].as_str().unwrap().contains("too many messages"), "{refused}");
    // A message over 1 KiB is refused by name, and the connection stays.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let big = json!({"type": "signal", "value": 1, "t": 1.0, "pad": "x".repeat(4096)});
    send(&mut socket, big).await;
    let e = loop {
        let e = until(&mut socket, "error", &mut clock, &mut shown).await;
        if !e["message"].as_str().unwrap().contains("too many") {
            break e;
        }
    };
    assert!(e["message"].as_str().unwrap().contains("over the limit of 1024"), "{e}");
    send(&mut socket, json!({"type": "pause", "paused": false})).await;
    let state = loop {
        let state = until(&mut socket, "state", &mut clock, &mut shown).await;
        if state["paused"] == false {
            break state;
        }
    };
    assert_eq!(state["paused"], false, "the same connection goes on");
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "signal", "value": 1, "t": clock})).await;
    assert_eq!(until(&mut socket, "ack", &mut clock, &mut shown).await["signal"], 1);
    // Over what the websocket reads at all: an error, then the connection
    // closes (a close frame, 1009, unless the unread rest of the message
    // makes the socket reset first).
    let huge = json!({"type": "signal", "value": 1, "t": 1.0, "pad": "x".repeat(200_000)});
    let _ = socket.send(Message::Text(huge.to_string().into())).await;
    let (mut told, mut code) = (false, None);
    let ended = tokio::time::timeout(Duration::from_secs(10), async {
        while let Some(Ok(m)) = socket.next().await {
            match m {
                Message::Text(t) if t.as_str().contains("could not read a message") => told = true,
                Message::Close(frame) => {
                    code = frame.map(|f| u16::from(f.code));
                    return;
                }
                _ => {}
            }
        }
    })
    .await;
    assert!(told, "the page was told why");
    assert!(ended.is_ok(), "the connection closed");
    assert!(code.is_none_or(|c| c == 1009), "{code:?}");
    let log = FeedbackLog::load(&out.join("participants/p-001/feedback.jsonl")).unwrap();
    assert_eq!(log.signals().count(), 1, "only the signal that was acked");
    // The participant reconnects and goes on.
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "signal", "value": 1, "t": clock})).await;
    let ack = until(&mut socket, "ack", &mut clock, &mut shown).await;
    assert_eq!(ack["signal"], 2);
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_rate_limit_is_the_participants_over_all_their_connections() {
    // Issue 24: it reset on every connection (34 reconnects x 60 messages
    // gave 2,006 of 2,040 through).
    let dir = scratch("serve-rate");
    let model = model(&dir);
    let served = serve(&model, &dir.join("run"), 1, &[]);
    let token = served.links[0].1.clone();
    let start = std::time::Instant::now();
    let (mut passed, mut sent) = (0, 0);
    for _ in 0..10 {
        let mut socket = join(&served.address, &token).await;
        for _ in 0..60 {
            send(&mut socket, json!({"type": "pause", "paused": true})).await;
        }
        sent += 60;
        for _ in 0..60 {
            if reply(&mut socket, &["state", "error"]).await["type"] == "state" {
                passed += 1;
            }
        }
    }
    let most = 60.0 + 30.0 * start.elapsed().as_secs_f64();
    assert!(f64::from(passed) <= most + 1.0, "{passed} of {sent} passed; at most {most:.0}");
    assert!(passed >= 60, "the first burst passes: {passed}");
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

/// A small generator of page times (splitmix64), so the fuzz is the same
/// every run.
struct Times(u64);

impl Times {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9e37_79b9_7f4a_7c15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
        z ^ (z >> 31)
    }

    /// A time as JSON text: sane, huge, backwards, negative, not a number.
    fn any(&mut self, sane: f64) -> String {
        match self.next() % 10 {
            0 => "1e9".into(),
            1 => "1e300".into(),
            2 => "1.7e308".into(),
            3 => "-5".into(),
            4 => "\"NaN\"".into(),
            5 => "null".into(),
            6 => format!("{}", sane - 30.0),
            7 => format!("{}", sane + 60.0),
            _ => format!("{sane}"),
        }
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn no_time_a_page_sends_makes_a_log_unreadable() {
    // Issue 24: one signal at t = 1e9 ended a study session at once, t =
    // 1e300 put every later record there, and two connections at 1.7e308
    // pushed the log's times to null: `mirl replay` failed after.
    let dir = scratch("serve-times");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 1.0\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\nspeed = 10.0\n";
    let (served, out) = serve_study(&dir, &model, body, 1);
    let token = served.links[0].1.clone();
    let start = std::time::Instant::now();
    let (mut socket, _, _) = into_session(&served.address, &token).await;
    // A time far ahead of the server's clock is refused, and not logged.
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    send(&mut socket, json!({"type": "signal", "value": 1, "t": 1e9})).await;
    let e = reply(&mut socket, &["error"]).await;
    assert!(e["message"].as_str().unwrap().contains("ahead of the server's clock"), "{e}");
    // Out of order: 5 s, then 1 s (refused, by name), then 5.2 s.
    tokio::time::sleep(Duration::from_millis(5300)).await;
    send(&mut socket, json!({"type": "signal", "value": 1, "t": 5.0})).await;
    reply(&mut socket, &["ack"]).await;
    send(&mut socket, json!({"type": "signal", "value": -1, "t": 1.0})).await;
    let e = reply(&mut socket, &["error"]).await;
    assert!(e["message"].as_str().unwrap().contains("before the last one"), "{e}");
    send(&mut socket, json!({"type": "signal", "value": -1, "t": 5.2})).await;
    reply(&mut socket, &["ack"]).await;
    drop(socket);
    // Three connections at once, each sending times of every kind.
    let mut tasks = Vec::new();
    for c in 0..3u64 {
        let (address, token) = (served.address.clone(), token.clone());
        tasks.push(tokio::spawn(async move {
            let mut times = Times(c);
            let mut socket = join(&address, &token).await;
            let zero = std::time::Instant::now();
            let hello = times.any(0.0);
            let text = format!("{{\"type\":\"hello\",\"t\":{hello}}}");
            let _ = socket.send(Message::Text(text.into())).await;
            for i in 0..40u64 {
                let sane = zero.elapsed().as_secs_f64();
                let t = times.any(sane);
                let text = if i % 2 == 0 {
                    format!("{{\"type\":\"signal\",\"value\":1,\"t\":{t}}}")
                } else {
                    format!("{{\"type\":\"shown\",\"frame\":{i},\"t\":{t}}}")
                };
                if socket.send(Message::Text(text.into())).await.is_err() {
                    break;
                }
                tokio::time::sleep(Duration::from_millis(20)).await;
            }
        }));
    }
    for t in tasks {
        t.await.unwrap();
    }
    // Finish from a well-behaved page; the log reads and replays.
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "finish"})).await;
    until(&mut socket, "finished", &mut clock, &mut shown).await;
    let wall = start.elapsed().as_secs_f64();
    let log_path = out.join("participants/p-001/feedback.jsonl");
    let log = FeedbackLog::load(&log_path).unwrap();
    let times: Vec<f64> = log.records.iter().filter_map(Record::time).collect();
    assert!(times.iter().all(|t| t.is_finite()), "{times:?}");
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "times go forward: {times:?}");
    // Each connection's times are held within 2 s of the server's clock,
    // and each reconnection skips a credit window (4 s): far under 1e9.
    let last = times.last().copied().unwrap();
    assert!(last < wall + 5.0 * 8.0, "the log's last time {last} after {wall:.1} s");
    let progress: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("participants/p-001/progress.json")).unwrap(),
    )
    .unwrap();
    let used = progress["used_seconds"].as_f64().unwrap();
    assert!(used <= wall, "the time limit's count is the server's: {used} after {wall}");
    let replay = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .arg("replay")
        .arg(&log_path)
        .output()
        .unwrap();
    assert!(replay.status.success(), "{}", String::from_utf8_lossy(&replay.stderr));
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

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

#[cfg(unix)]
#[test]
fn the_links_file_is_private_and_pages_may_not_be_framed() {
    // Issue 24: participants.json was 0644 (every token readable by any
    // local user), and no page said it may not be framed.
    use std::os::unix::fs::PermissionsExt as _;
    let dir = scratch("serve-secrets");
    let model = model(&dir);
    let out = dir.join("run");
    let registry = out.join("participants.json");
    let mode = |p: &Path| std::fs::metadata(p).unwrap().permissions().mode() & 0o777;
    {
        let served = serve(&model, &out, 1, &[]);
        assert_eq!(mode(&registry), 0o600);
        let token = &served.links[0].1;
        for path in [format!("/p/{token}"), format!("/r/{}", served.researcher)] {
            let reply = http_get(&served.address, &path);
            assert_eq!(reply.header("x-frame-options"), "DENY", "{path}");
            let policy = reply.header("content-security-policy");
            for part in ["frame-ancestors 'none'", "script-src 'sha256-", "default-src 'none'"] {
                assert!(policy.contains(part), "{path}: {policy}");
            }
        }
    }
    // Written by an older mirl at 0644: made private at the next start.
    std::fs::set_permissions(&registry, std::fs::Permissions::from_mode(0o644)).unwrap();
    let _served = serve(&model, &out, 1, &[]);
    assert_eq!(mode(&registry), 0o600);
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_second_server_on_a_folder_and_a_folder_it_cannot_write_are_refused_at_start() {
    // Issue 24: a second server on the same --out started; a read-only
    // --out was found only when a participant consented.
    let dir = scratch("serve-lock");
    let model = model(&dir);
    let out = dir.join("run");
    let _first = serve(&model, &out, 1, &[]);
    let second = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--port", "0", "--model", model.to_str().unwrap(), "--out"])
        .arg(&out)
        .output()
        .unwrap();
    assert!(!second.status.success());
    let said = String::from_utf8_lossy(&second.stderr);
    assert!(said.contains("another mirl serve is running on"), "{said}");
    // A folder where participants' folders cannot be made (a file is in
    // the way: root may write anywhere, so no read-only mode is used).
    let blocked = dir.join("blocked");
    std::fs::create_dir_all(&blocked).unwrap();
    std::fs::write(blocked.join("participants"), "in the way").unwrap();
    let refused = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--port", "0", "--model", model.to_str().unwrap(), "--out"])
        .arg(&blocked)
        .output()
        .unwrap();
    assert!(!refused.status.success());
    let said = String::from_utf8_lossy(&refused.stderr);
    assert!(said.contains("cannot write in") && said.contains("participants"), "{said}");
    assert!(!said.contains("checkpoint"), "{said}");
    std::fs::remove_dir_all(dir).ok();
}

#[cfg(unix)]
#[test]
fn a_closed_output_pipe_does_not_stop_the_server() {
    // Issue 24: `mirl serve ... | head -2` panicked on the broken pipe.
    use std::io::{BufRead, BufReader};
    let dir = scratch("serve-pipe");
    let model = model(&dir);
    let mut child = Command::new(env!("CARGO_BIN_EXE_mirl"))
        .current_dir(repo())
        .args(["serve", "--port", "0", "--participants", "3", "--model"])
        .arg(&model)
        .arg("--out")
        .arg(dir.join("run"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = BufReader::new(child.stdout.take().unwrap()).lines();
    let first = lines.next().unwrap().unwrap();
    let address = first.rsplit("http://").next().unwrap().to_string();
    drop(lines);
    // It still serves; SIGTERM makes it print (to the closed pipe) and stop.
    std::thread::sleep(Duration::from_millis(300));
    assert_eq!(http_status(&address, "/"), 200);
    let term = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(term.success());
    let done = child.wait_with_output().unwrap();
    let said = String::from_utf8_lossy(&done.stderr);
    assert!(done.status.success(), "{:?}: {said}", done.status);
    assert!(!said.contains("panicked"), "{said}");
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_researcher_sees_every_participant_from_the_logs_after_restarts() {
    // Issue 24: after a restart, signals, steps and minutes showed 0 until
    // each participant came back; those who had finished stayed at 0.
    let dir = scratch("serve-researcher");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 1.0\n\
                [[study.conditions]]\nname = \"calm\"\nmodel = {model}\nspeed = 10.0\n\
                [[study.questions]]\nid = \"comment\"\ntext = \"Anything?\"\nkind = \"text\"\n";
    let (mut served, out) = serve_study(&dir, &model, body, 2);
    let (id, token) = served.links[0].clone();
    let (mut socket, mut clock, mut shown) = into_session(&served.address, &token).await;
    for value in [1, -1, 1] {
        until(&mut socket, "frame", &mut clock, &mut shown).await;
        send(&mut socket, json!({"type": "signal", "value": value, "t": clock})).await;
        until(&mut socket, "ack", &mut clock, &mut shown).await;
    }
    tokio::time::sleep(Duration::from_millis(1200)).await;
    send(&mut socket, json!({"type": "finish"})).await;
    until(&mut socket, "finished", &mut clock, &mut shown).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "questionnaire");
    let comment = "a, \"quoted\"\nline";
    send(&mut socket, json!({"type": "answers", "answers": {"comment": comment}})).await;
    assert_eq!(until(&mut socket, "stage", &mut clock, &mut shown).await["stage"], "done");
    drop(socket);
    let researcher = served.researcher.clone();
    let before: Value = serde_json::from_str(
        &http_get(&served.address, &format!("/r/{researcher}/status.json")).text(),
    )
    .unwrap();
    let row = |o: &Value| o["participants"][0].clone();
    assert_eq!(row(&before)["signals"], 3);
    // Killed twice, restarted twice: the row is the same, from the logs.
    for _ in 0..2 {
        served.child.kill().unwrap();
        served.child.wait().unwrap();
        let study = dir.join("study.toml");
        served = serve(&model, &out, 2, &["--study", study.to_str().unwrap()]);
        let after: Value = serde_json::from_str(
            &http_get(&served.address, &format!("/r/{researcher}/status.json")).text(),
        )
        .unwrap();
        let (b, a) = (row(&before), row(&after));
        for field in ["stage", "condition", "signals", "steps", "answers", "link"] {
            assert_eq!(a[field], b[field], "{field}: {a} against {b}");
        }
        assert!((a["minutes"].as_f64().unwrap() - b["minutes"].as_f64().unwrap()).abs() < 1e-9);
        assert!(a["minutes"].as_f64().unwrap() > 0.0, "{a}");
        assert!(a["last_active"].as_u64().is_some(), "{a}");
        assert_eq!(a["link"], format!("/p/{token}"));
        assert_eq!(row(&after)["condition"], "calm");
    }
    // The table as CSV, quoted where it must be; the archive holds the
    // study file and the table.
    let csv = http_get(&served.address, &format!("/r/{researcher}/participants.csv")).text();
    let mut lines = csv.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with("participant,link,stage,condition"), "{header}");
    assert!(header.ends_with("answer_comment"), "{header}");
    assert!(csv.contains(&format!("{id},/p/{token},done,calm,false,3,")), "{csv}");
    assert!(csv.contains("\"a, \"\"quoted\"\"\nline\""), "{csv}");
    let progress =
        std::fs::read_to_string(out.join("participants").join(&id).join("progress.json")).unwrap();
    assert!(progress.contains("\"condition_name\": \"calm\""), "{progress}");
    let tar = Command::new("tar")
        .arg("-tf")
        .arg("-")
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let bytes = http_get(&served.address, &format!("/r/{researcher}/logs.tar")).body;
    let mut tar = tar;
    {
        use std::io::Write;
        tar.stdin.take().unwrap().write_all(&bytes).unwrap();
    }
    let names = String::from_utf8(tar.wait_with_output().unwrap().stdout).unwrap();
    for name in ["study.toml", "participants.csv", "participants/p-001/answers.json"] {
        assert!(names.lines().any(|l| l == name), "{name} not in {names}");
    }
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
