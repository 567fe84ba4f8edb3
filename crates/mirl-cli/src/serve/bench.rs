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
//!
//! Last the idle level: `--idle` participants (300) each connect, draw a
//! frame and go. Then, with nobody connected, the server's CPU share over
//! a few seconds (target: at most 0.02 of a core) and the time of the
//! researcher's `status.json` (target: at most 100 ms); then 300 sockets
//! opened on one participant's link, each replacing the last: the
//! descriptors and memory the server holds after (a replaced socket is
//! closed).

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

/// The robots' speed: 4 steps a second.
const SPEED: f64 = 4.0;
/// Seconds a step at that speed.
const PACE: f64 = 1.0 / SPEED;
/// Mean seconds between a participant's presses.
const PRESS_EVERY: f64 = 1.5;

/// `mirl bench serve`: its flags.
#[derive(clap::Args)]
pub struct Args {
    /// The robot they teach (default: an untrained network of the built-in config).
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Participants at the first level.
    #[arg(long, default_value_t = 20)]
    pub participants: usize,
    /// The most participants tried.
    #[arg(long, default_value_t = 640)]
    pub max_participants: usize,
    /// Seconds per level.
    #[arg(long, default_value_t = 10.0)]
    pub seconds: f64,
    /// Participants of the idle level (connect, draw a frame, go; then
    /// the idle server's CPU and `status.json` time); 0 skips it.
    #[arg(long, default_value_t = 300)]
    pub idle: usize,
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
pub fn bench_serve(args: Args) -> Result<()> {
    anyhow::ensure!(
        (1..=2000).contains(&args.participants) && args.max_participants >= args.participants,
        "--participants must be 1 to 2000 and at most --max-participants"
    );
    anyhow::ensure!(
        args.seconds.is_finite() && (2.0..=600.0).contains(&args.seconds),
        "--seconds must be between 2 and 600"
    );
    anyhow::ensure!(args.idle <= 2000, "--idle must be 0 (none) to 2000 participants");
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
    let idle = if args.idle > 0 {
        let idle = runtime.block_on(idle_level(&model, &dir.join("idle"), args.idle))?;
        println!("{}", serde_json::to_string(&idle)?);
        Some(idle)
    } else {
        None
    };
    let summary = json!({
        "bench": "serve",
        "levels": levels.len(),
        "p95_passes_100ms_at": passed_at,
        "checked_up_to": n,
        "idle_cpu_within_0_02": idle.as_ref().map(|i| i.idle_cpu_share <= IDLE_CPU_TARGET),
        "status_json_within_100ms": idle.as_ref().map(|i| i.status_json.max_ms <= STATUS_MS_TARGET),
    });
    println!("{summary}");
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A robot for the bench: the built-in config's network, as initialised.
fn fresh_model(dir: &Path) -> Result<PathBuf> {
    let config = mirl::Config::default();
    let net = mirl::nn::FusedMlp::new(config.network_shape(), config.a2c.optimizer, 0)?;
    let meta = config.checkpoint_meta("pretrain", 0, 0);
    let path = dir.join("robot.safetensors");
    mirl::robot::checkpoint::save(&path, &net, &meta)?;
    Ok(path)
}

fn cpu_seconds(pid: u32) -> Option<f64> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let after = stat.rsplit_once(')')?.1;
    let fields: Vec<&str> = after.split_whitespace().collect();
    let ticks: f64 = fields.get(11)?.parse::<f64>().ok()? + fields.get(12)?.parse::<f64>().ok()?;
    Some(ticks / 100.0)
}

/// The idle level's targets: a core's share, and milliseconds.
const IDLE_CPU_TARGET: f64 = 0.02;
const STATUS_MS_TARGET: f64 = 100.0;

/// What the idle level measured.
#[derive(Debug, Clone, Serialize)]
struct Idle {
    level: &'static str,
    /// Participants who connected, drew a frame and went.
    participants: usize,
    /// Seconds the idle server was watched.
    seconds: f64,
    /// Its CPU seconds per wall second then.
    idle_cpu_share: f64,
    /// The researcher's `status.json`, 10 GETs while idle.
    status_json: Latency,
    threads: Option<u64>,
    descriptors: Option<u64>,
    rss_mb: Option<f64>,
    /// Sockets opened on one link, each replacing the one before.
    one_link_sockets: usize,
    /// The server's descriptors and memory after them (each still open on
    /// the client's side).
    descriptors_after_one_link: Option<u64>,
    rss_mb_after_one_link: Option<f64>,
}

/// A field of `/proc/<pid>/status` (its first number).
fn proc_status(pid: u32, field: &str) -> Option<f64> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?;
    let line = text.lines().find(|l| l.starts_with(field))?;
    line.split_whitespace().nth(1)?.parse().ok()
}

fn descriptors(pid: u32) -> Option<u64> {
    Some(std::fs::read_dir(format!("/proc/{pid}/fd")).ok()?.count() as u64)
}

/// Seconds a GET of `path` took, the body read to its end.
fn timed_get(address: &str, path: &str) -> Result<f64> {
    use std::io::{Read, Write};
    let start = Instant::now();
    let mut stream = std::net::TcpStream::connect(address)?;
    stream.set_read_timeout(Some(Duration::from_secs(30)))?;
    write!(stream, "GET {path} HTTP/1.1\r\nHost: {address}\r\nConnection: close\r\n\r\n")?;
    let mut reply = Vec::new();
    stream.read_to_end(&mut reply)?;
    anyhow::ensure!(reply.starts_with(b"HTTP/1.1 200"), "GET {path} did not answer 200");
    Ok(start.elapsed().as_secs_f64())
}

/// `n` participants connect, draw a frame and go; the idle server is
/// watched; then sockets pile onto one link.
async fn idle_level(model: &Path, out: &Path, n: usize) -> Result<Idle> {
    let (mut child, address, tokens, researcher) = start_server(model, out, n)?;
    let pid = child.id();
    let visits: Vec<_> = tokens
        .iter()
        .map(|token| {
            let url = format!("ws://{address}/ws/{token}");
            tokio::spawn(async move {
                let (mut socket, _) = tokio_tungstenite::connect_async(url).await?;
                let hello = json!({"type": "hello", "t": 0.0}).to_string();
                socket.send(Message::Text(hello.into())).await?;
                while let Some(message) = socket.next().await {
                    if let Message::Text(text) = message?
                        && let Ok(m) = serde_json::from_str::<Value>(text.as_str())
                        && m["type"] == "frame"
                    {
                        let shown = json!({"type": "shown", "frame": m["frame"], "t": 0.05});
                        socket.send(Message::Text(shown.to_string().into())).await?;
                        break;
                    }
                }
                let _ = socket.close(None).await;
                Ok::<(), anyhow::Error>(())
            })
        })
        .collect();
    for v in visits {
        v.await.context("a participant failed")??;
    }
    // Settle (the learners take in what was shown), then watch.
    tokio::time::sleep(Duration::from_secs(3)).await;
    let (cpu_before, start) = (cpu_seconds(pid).unwrap_or(0.0), Instant::now());
    tokio::time::sleep(Duration::from_secs(5)).await;
    let seconds = start.elapsed().as_secs_f64();
    let idle_cpu_share = (cpu_seconds(pid).unwrap_or(cpu_before) - cpu_before) / seconds;
    let status_path = format!("/r/{researcher}/status.json");
    let mut times = Vec::new();
    for _ in 0..10 {
        let (address, path) = (address.clone(), status_path.clone());
        times.push(tokio::task::spawn_blocking(move || timed_get(&address, &path)).await??);
    }
    let (threads, fds) = (proc_status(pid, "Threads:").map(|t| t as u64), descriptors(pid));
    let rss_mb = proc_status(pid, "VmRSS:").map(|kb| kb / 1024.0);
    // Sockets on one link, each kept open by this side.
    let one_link = 300;
    let mut kept = Vec::with_capacity(one_link);
    let url = format!("ws://{address}/ws/{}", tokens[0]);
    for _ in 0..one_link {
        let (socket, _) = tokio_tungstenite::connect_async(url.as_str()).await?;
        kept.push(socket);
    }
    tokio::time::sleep(Duration::from_secs(2)).await;
    let descriptors_after_one_link = descriptors(pid);
    let rss_mb_after_one_link = proc_status(pid, "VmRSS:").map(|kb| kb / 1024.0);
    drop(kept);
    let _ = Command::new("kill").args(["-TERM", &pid.to_string()]).status();
    let _ = child.wait();
    Ok(Idle {
        level: "idle",
        participants: n,
        seconds,
        idle_cpu_share,
        status_json: latency(times),
        threads,
        descriptors: fds,
        rss_mb,
        one_link_sockets: one_link,
        descriptors_after_one_link,
        rss_mb_after_one_link,
    })
}

/// Starts `mirl serve --model MODEL` with `n` participants on `out`.
fn start_server(
    model: &Path,
    out: &Path,
    n: usize,
) -> Result<(std::process::Child, String, Vec<String>, String)> {
    start_serving(&["--model".as_ref(), model.as_os_str()], out, n)
}

/// Starts `mirl serve ARGS` with `n` participants on `out` (a child on
/// loopback, any free port): the child, its address, the participants'
/// tokens and the researcher's.
pub(crate) fn start_serving(
    args: &[&std::ffi::OsStr],
    out: &Path,
    n: usize,
) -> Result<(std::process::Child, String, Vec<String>, String)> {
    let exe = std::env::current_exe().context("could not find this binary")?;
    let mut child = Command::new(exe)
        .args(["serve", "--port", "0", "--participants", &n.to_string()])
        .args(args)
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
    let researcher = next().rsplit('/').next().unwrap_or_default().to_string();
    std::thread::spawn(move || for _ in lines {});
    Ok((child, address, tokens, researcher))
}

fn logged_signals(out: &Path, n: usize) -> u64 {
    (0..n)
        .filter_map(|i| {
            let log =
                out.join("participants").join(super::participant_id(i)).join("feedback.jsonl");
            mirl::session::log::FeedbackLog::load(&log).ok()
        })
        .map(|log| log.signals().count() as u64)
        .sum()
}

async fn run_level(model: &Path, out: &Path, n: usize, seconds: f64) -> Result<Level> {
    let (mut child, address, tokens, _) = start_server(model, out, n)?;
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
    let (mut child, address, tokens, _) = start_server(model, out, n)?;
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
    let (mut child, address, tokens, _) = start_server(model, out, n)?;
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
    let mut rng =
        Pcg64Mcg::seed_from_u64(mirl::base::streams::Stream::BenchServePresses(seed).seed(0));
    let start = Instant::now();
    let end = start + Duration::from_secs_f64(seconds);
    let clock = |t: Instant| t.duration_since(start).as_secs_f64();
    let send = |v: Value| Message::Text(v.to_string().into());
    socket.send(send(json!({"type": "hello", "t": 0.0}))).await?;
    socket.send(send(json!({"type": "speed", "steps_per_second": SPEED}))).await?;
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
                        // The first frames come before the speed is set.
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
