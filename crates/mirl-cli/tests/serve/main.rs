//! `mirl serve` as a participant's page meets it: over a websocket, with
//! the page's clock. Each test starts the real binary on a free port.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[path = "../support/mod.rs"]
mod support;

mod guards;
mod limits;
mod report;
mod study;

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
