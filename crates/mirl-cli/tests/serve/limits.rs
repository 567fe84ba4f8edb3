//! What a page may send: floods and oversized messages refused, the rate
//! limit over all of a participant's connections, no page time that could
//! make a log unreadable.

use std::process::Command;
use std::time::Duration;

use futures_util::{SinkExt, StreamExt};
use mirl::session::log::{FeedbackLog, Record};
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

use super::*;
use crate::support::{model, repo, scratch};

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
