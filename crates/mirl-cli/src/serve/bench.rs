//! `mirl bench serve`: many simulated participants against a real server.
//!
//! The server is this binary's `mirl serve`, a child process on loopback
//! (so its CPU time is its own); the participants are websocket clients in
//! this process. Each draws every frame at once and answers `shown`, the
//! robots stepping at 4 steps a second, and presses at a human rate (every
//! 1.5 s on average, exponentially spaced). Per level of participants it
//! measures:
//! - step delivery: from a client's `shown` to the next frame's arrival,
//!   less the pace (both network legs and the server's scheduling);
//! - signal acknowledgement: from a press to its `ack` (the log's disk sync
//!   included);
//! - signals lost: acknowledged but not in the participant's log after the
//!   server is stopped;
//! - the server's CPU time over the wall time.
//!
//! Levels double from the first until step delivery's p95 passes 100 ms
//! (or the last level is reached). Then the faults: the first level's
//! participants teach, the server is killed with SIGKILL, started again on
//! the same folder, and every participant reconnects: signals acknowledged
//! against signals in the logs, the restart time, and the time from a
//! reconnection to the resumed session's first frame.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use futures_util::{SinkExt, StreamExt};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;
use serde_json::{Value, json};
use tokio_tungstenite::tungstenite::Message;

/// The robots' pace: 4 steps a second.
const PACE: f64 = 0.25;
/// Mean seconds between a participant's presses.
const PRESS_EVERY: f64 = 1.5;

/// What `mirl bench serve` was asked.
pub struct BenchServeArgs {
    pub model: Option<PathBuf>,
    pub participants: usize,
    pub max_participants: usize,
    pub seconds: f64,
}

/// Median, 95th percentile and worst, in milliseconds.
#[derive(Debug, Clone, Serialize)]
struct Latency {
    count: usize,
    median_ms: f64,
    p95_ms: f64,
    max_ms: f64,
}

fn latency(seconds: Vec<f64>) -> Latency {
    let (median_ms, p95_ms, max_ms) = super::median_p95_max_ms(&seconds).unwrap_or_default();
    Latency { count: seconds.len(), median_ms, p95_ms, max_ms }
}

/// One level's figures.
#[derive(Debug, Clone, Serialize)]
struct Level {
    participants: usize,
    seconds: f64,
    step_delivery: Latency,
    signal_ack: Latency,
    signals_sent: u64,
    signals_acked: u64,
    signals_logged: u64,
    signals_lost: u64,
    /// Server CPU seconds per wall second (1.0 = one core busy).
    server_cpu_share: f64,
}

#[derive(Default)]
struct ClientStats {
    delivery: Vec<f64>,
    ack: Vec<f64>,
    sent: u64,
    acked: u64,
}

/// Runs the benchmark; prints one JSON line per level, then a summary line.
pub fn bench_serve(args: BenchServeArgs) -> Result<()> {
    anyhow::ensure!(
        (1..=2000).contains(&args.participants) && args.max_participants >= args.participants,
        "--participants must be 1 to 2000 and at most --max-participants"
    );
    anyhow::ensure!(
        args.seconds.is_finite() && (2.0..=600.0).contains(&args.seconds),
        "--seconds must be between 2 and 600"
    );
    let dir = std::env::temp_dir().join(format!("mirl-bench-serve-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).context("could not make a scratch folder")?;
    let model = match &args.model {
        Some(m) => m.clone(),
        None => fresh_model(&dir)?,
    };
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("could not start the clients' runtime")?;
    let mut n = args.participants;
    let mut passed_at = None;
    let mut levels = Vec::new();
    loop {
        let level =
            runtime.block_on(run_level(&model, &dir.join(format!("run-{n}")), n, args.seconds))?;
        println!("{}", serde_json::to_string(&level)?);
        let over = level.step_delivery.p95_ms > 100.0 || level.signal_ack.p95_ms > 100.0;
        levels.push(level);
        if over {
            passed_at = Some(n);
            break;
        }
        if n >= args.max_participants {
            break;
        }
        n = (n * 2).min(args.max_participants);
    }
    let fault = runtime.block_on(kill_and_restart(
        &model,
        &dir.join("fault"),
        args.participants,
        (args.seconds / 2.0).max(2.0),
    ))?;
    println!("{}", serde_json::to_string(&fault)?);
    let summary = json!({
        "bench": "serve",
        "levels": levels.len(),
        "p95_passes_100ms_at": passed_at,
        "checked_up_to": n,
    });
    println!("{summary}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A robot for the bench: the built-in config's network, as initialised.
fn fresh_model(dir: &Path) -> Result<PathBuf> {
    let config = mirl::Config::default();
    let net = mirl::nn::FusedMlp::new(config.network_shape(), config.a2c.optimizer, 0)?;
    let meta = mirl::checkpoint::CheckpointMeta {
        phase: "pretrain".into(),
        env_steps: 0,
        seed: 0,
        shape: config.network_shape(),
        observation: "grid".into(),
        config_toml: config.to_toml(),
        preference: None,
    };
    let path = dir.join("robot.safetensors");
    mirl::checkpoint::save(&path, &net, &meta)?;
    Ok(path)
}

fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// Starts `mirl serve` with `n` participants on `out`: the child, its
/// address and the participants' tokens.
fn start_server(
    model: &Path,
    out: &Path,
    n: usize,
) -> Result<(std::process::Child, String, Vec<String>)> {
    let exe = std::env::current_exe().context("could not find this binary")?;
    let mut child = Command::new(exe)
        .args(["serve", "--port", "0", "--participants", &n.to_string(), "--model"])
        .arg(model)
        .arg("--out")
        .arg(out)
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .context("could not start `mirl serve`")?;
    let stdout = child.stdout.take().context("no output from `mirl serve`")?;
    let mut lines = BufReader::new(stdout).lines();
    let mut next = || lines.next().and_then(Result::ok).unwrap_or_default();
    let first = next();
    let Some(address) = first.rsplit("http://").next().filter(|_| first.contains("listening"))
    else {
        bail!("`mirl serve` did not start: {first}");
    };
    let address = address.to_string();
    let mut tokens = Vec::with_capacity(n);
    for _ in 0..n {
        let line = next();
        let token = line.rsplit('/').next().unwrap_or_default().to_string();
        tokens.push(token);
    }
    std::thread::spawn(move || for _ in lines {});
    Ok((child, address, tokens))
}

fn logged_signals(out: &Path, n: usize) -> u64 {
    (0..n)
        .filter_map(|i| {
            let log =
                out.join("participants").join(format!("p-{:03}", i + 1)).join("feedback.jsonl");
            mirl::feedback_log::FeedbackLog::load(&log).ok()
        })
        .map(|log| log.signals().count() as u64)
        .sum()
}

async fn run_level(model: &Path, out: &Path, n: usize, seconds: f64) -> Result<Level> {
    let (mut child, address, tokens) = start_server(model, out, n)?;
    let pid = child.id();
    let cpu_before = cpu_seconds(pid).unwrap_or(0.0);
    let start = Instant::now();
    let clients: Vec<_> = tokens
        .iter()
        .enumerate()
        .map(|(i, token)| {
            tokio::spawn(client(address.clone(), token.clone(), seconds, i as u64, false))
        })
        .collect();
    let mut all = ClientStats::default();
    for c in clients {
        let stats = c.await.context("a client failed")??;
        all.delivery.extend(stats.delivery);
        all.ack.extend(stats.ack);
        all.sent += stats.sent;
        all.acked += stats.acked;
    }
    let wall = start.elapsed().as_secs_f64();
    let cpu = cpu_seconds(pid).unwrap_or(cpu_before) - cpu_before;
    let _ = Command::new("kill").args(["-TERM", &pid.to_string()]).status();
    let _ = child.wait();
    let logged = logged_signals(out, n);
    Ok(Level {
        participants: n,
        seconds: wall,
        step_delivery: latency(all.delivery),
        signal_ack: latency(all.ack),
        signals_sent: all.sent,
        signals_acked: all.acked,
        signals_logged: logged,
        signals_lost: all.acked.saturating_sub(logged),
        server_cpu_share: cpu / wall.max(1e-9),
    })
}

/// What killing the server mid-session measured.
#[derive(Debug, Clone, Serialize)]
struct Fault {
    fault: &'static str,
    participants: usize,
    signals_acked: u64,
    signals_logged: u64,
    signals_lost: u64,
    /// From starting `mirl serve` again to its listening.
    restart_ms: f64,
    /// From a participant's page reconnecting to its first frame (the
    /// session resumed from its log).
    resume_first_frame: Latency,
}

/// `n` participants teach for `seconds`; the server is killed with SIGKILL
/// while they do; then it is started again on the same folder and every
/// participant reconnects.
async fn kill_and_restart(model: &Path, out: &Path, n: usize, seconds: f64) -> Result<Fault> {
    let (mut child, address, tokens) = start_server(model, out, n)?;
    let clients: Vec<_> = tokens
        .iter()
        .enumerate()
        .map(|(i, token)| {
            tokio::spawn(client(address.clone(), token.clone(), seconds + 5.0, i as u64, true))
        })
        .collect();
    tokio::time::sleep(Duration::from_secs_f64(seconds)).await;
    let _ = child.kill();
    let _ = child.wait();
    let mut acked = 0;
    for c in clients {
        acked += c.await.context("a client failed")??.acked;
    }
    let logged = logged_signals(out, n);
    let start = Instant::now();
    let (mut child, address, tokens) = start_server(model, out, n)?;
    let restart_ms = start.elapsed().as_secs_f64() * 1e3;
    let resumes: Vec<_> = tokens
        .into_iter()
        .map(|token| {
            let address = address.clone();
            tokio::spawn(async move {
                let start = Instant::now();
                let url = format!("ws://{address}/ws/{token}");
                let (mut socket, _) = tokio_tungstenite::connect_async(url).await?;
                let hello = json!({"type": "hello", "t": 0.0}).to_string();
                socket.send(Message::Text(hello.into())).await?;
                while let Some(message) = socket.next().await {
                    if let Message::Text(text) = message?
                        && text.as_str().contains("\"type\":\"frame\"")
                    {
                        return Ok::<f64, anyhow::Error>(start.elapsed().as_secs_f64());
                    }
                }
                bail!("the resumed session sent no frame")
            })
        })
        .collect();
    let mut first_frames = Vec::new();
    for r in resumes {
        first_frames.push(r.await.context("a client failed")??);
    }
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let _ = child.wait();
    Ok(Fault {
        fault: "kill -9",
        participants: n,
        signals_acked: acked,
        signals_logged: logged,
        signals_lost: acked.saturating_sub(logged),
        restart_ms,
        resume_first_frame: latency(first_frames),
    })
}

/// One simulated participant for `seconds`; with `until_closed`, a closed
/// connection ends it quietly (the server was killed on purpose).
async fn client(
    address: String,
    token: String,
    seconds: f64,
    seed: u64,
    until_closed: bool,
) -> Result<ClientStats> {
    let (mut socket, _) = tokio_tungstenite::connect_async(format!("ws://{address}/ws/{token}"))
        .await
        .context("a client could not connect")?;
    let mut rng = Pcg64Mcg::seed_from_u64(mirl::streams::Stream::BenchServePresses(seed).seed(0));
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    let clock = |t: Instant| t.duration_since(start).as_secs_f64();
    let send = |v: Value| Message::Text(v.to_string().into());
    socket.send(send(json!({"type": "hello", "t": 0.0}))).await?;
    socket.send(send(json!({"type": "pace", "seconds": PACE}))).await?;
    let mut stats = ClientStats::default();
    let mut last_shown: Option<Instant> = None;
    let mut frames = 0u64;
    let mut pending: VecDeque<Instant> = VecDeque::new();
    let gap = |rng: &mut Pcg64Mcg| {
        Duration::from_secs_f64(-PRESS_EVERY * (1.0 - rng.random::<f64>()).ln())
    };
    let mut next_press = start + gap(&mut rng);
    while Instant::now() < end {
        let wake = next_press.min(end);
        match tokio::time::timeout_at(wake.into(), socket.next()).await {
            Ok(Some(Ok(Message::Text(text)))) => {
                let now = Instant::now();
                let m: Value = serde_json::from_str(text.as_str()).unwrap_or(Value::Null);
                match m["type"].as_str() {
                    Some("frame") => {
                        frames += 1;
                        // The first frames come before the pace is set.
                        if let Some(t0) = last_shown.filter(|_| frames > 2) {
                            stats.delivery.push((now - t0).as_secs_f64() - PACE);
                        }
                        let frame = m["frame"].as_u64().unwrap_or(0);
                        let shown = json!({"type": "shown", "frame": frame, "t": clock(now), "received": clock(now)});
                        if socket.send(send(shown)).await.is_err() && until_closed {
                            return Ok(stats);
                        }
                        last_shown = Some(Instant::now());
                    }
                    Some("ack") => {
                        stats.acked += 1;
                        if let Some(t) = pending.pop_front() {
                            stats.ack.push((now - t).as_secs_f64());
                        }
                    }
                    _ => {}
                }
            }
            Ok(Some(Ok(_))) => {}
            Ok(Some(Err(_)) | None) if until_closed => return Ok(stats),
            Ok(Some(Err(e))) => bail!("a client's connection failed: {e}"),
            Ok(None) => bail!("the server closed a client's connection"),
            Err(_) => {
                if Instant::now() >= next_press && Instant::now() < end {
                    let now = Instant::now();
                    let value = if rng.random::<bool>() { 1 } else { -1 };
                    socket
                        .send(send(json!({"type": "signal", "value": value, "t": clock(now)})))
                        .await?;
                    pending.push_back(now);
                    stats.sent += 1;
                    next_press = now + gap(&mut rng);
                }
            }
        }
    }
    // The acks still on their way.
    let grace = Instant::now() + Duration::from_secs(2);
    while !pending.is_empty() {
        match tokio::time::timeout_at(grace.into(), socket.next()).await {
            Ok(Some(Ok(Message::Text(text)))) => {
                let now = Instant::now();
                let m: Value = serde_json::from_str(text.as_str()).unwrap_or(Value::Null);
                if m["type"] == "ack" {
                    stats.acked += 1;
                    if let Some(t) = pending.pop_front() {
                        stats.ack.push((now - t).as_secs_f64());
                    }
                }
            }
            Ok(Some(Ok(_))) => {}
            _ => break,
        }
    }
    let _ = socket.close(None).await;
    Ok(stats)
}
