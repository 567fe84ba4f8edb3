//! `mirl serve` as a participant's page meets it: over a websocket, with
//! the page's clock. Each test starts the real binary on a free port.

use std::path::Path;
use std::process::Command;
use std::time::Duration;

mod support;

use futures_util::{SinkExt, StreamExt};
use mirl::feedback_log::{FeedbackLog, Record};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use support::{Served, model, repo, scratch};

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

fn http_status(address: &str, path: &str) -> u16 {
    use std::io::{Read, Write};
    let mut stream = std::net::TcpStream::connect(address).unwrap();
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n").unwrap();
    let mut reply = String::new();
    stream.read_to_string(&mut reply).unwrap();
    reply.split_whitespace().nth(1).unwrap().parse().unwrap()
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
    send(&mut socket, json!({"type": "pace", "seconds": 0.1})).await;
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
    send(&mut socket, json!({"type": "pace", "seconds": 0.1})).await;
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
        send(&mut socket, json!({"type": "pace", "seconds": 0.1})).await;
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
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    let lines: Vec<Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
    assert_eq!(lines.len(), 3, "{text}");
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
    assert_eq!(lines[2]["bench"], "serve");
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn floods_and_oversized_messages_are_refused_and_the_session_goes_on() {
    let dir = scratch("serve-flood");
    let model = model(&dir);
    let out = dir.join("run");
    let served = serve(&model, &out, 1, &[]);
    let token = served.links[0].1.clone();
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    // 200 pauses at once: the burst passes, the rest are refused by name.
    for _ in 0..200 {
        send(&mut socket, json!({"type": "pause", "paused": false})).await;
    }
    let (mut clock, mut shown) = (0.0, Vec::new());
    let refused = until(&mut socket, "error", &mut clock, &mut shown).await;
    assert!(refused["message"].as_str().unwrap().contains("too many messages"), "{refused}");
    // A message over 1 KiB ends that connection, not the session.
    let big = json!({"type": "signal", "value": 1, "t": 1.0, "pad": "x".repeat(4096)});
    let _ = socket.send(Message::Text(big.to_string().into())).await;
    let closed = tokio::time::timeout(Duration::from_secs(10), async {
        loop {
            match socket.next().await {
                None | Some(Err(_)) | Some(Ok(Message::Close(_))) => return,
                Some(Ok(_)) => {}
            }
        }
    })
    .await;
    assert!(closed.is_ok(), "the oversized message closed the connection");
    let log = FeedbackLog::load(&out.join("participants/p-001/feedback.jsonl")).unwrap();
    assert_eq!(log.signals().count(), 0, "nothing of it was recorded");
    // The participant reconnects and goes on.
    tokio::time::sleep(Duration::from_secs(2)).await;
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "frame", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "signal", "value": 1, "t": clock})).await;
    let ack = until(&mut socket, "ack", &mut clock, &mut shown).await;
    assert_eq!(ack["signal"], 1);
    drop(served);
    std::fs::remove_dir_all(dir).ok();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_study_session_ends_at_its_time_limit_and_out_of_turn_messages_are_refused() {
    let dir = scratch("serve-limit");
    let model = model(&dir);
    let body = "[study]\ntitle = \"t\"\nconsent = \"ok?\"\ninstructions = \"go\"\nminutes = 0.05\n\
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\npace = 0.1\n\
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
    assert!(e["message"].as_str().unwrap().contains("not possible now"), "{e}");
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
                [[study.conditions]]\nname = \"only\"\nmodel = {model}\npace = 0.1\n";
    let (served, out) = serve_study(&dir, &model, body, 1);
    let token = served.links[0].1.clone();
    let mut socket = join(&served.address, &token).await;
    send(&mut socket, json!({"type": "hello", "t": 0.0})).await;
    let (mut clock, mut shown) = (0.0, Vec::new());
    until(&mut socket, "stage", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "consent", "agree": true})).await;
    until(&mut socket, "stage", &mut clock, &mut shown).await;
    send(&mut socket, json!({"type": "start"})).await;
    until(&mut socket, "stage", &mut clock, &mut shown).await;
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
