//! `mirl serve`: teaching in the browser, many participants at once.
//!
//! One process serves every participant. Each has an unguessable link
//! (`/p/<token>`, 128 random bits), a folder of their own under the run
//! folder (`participants/p-001/`: the feedback log and the personalised
//! checkpoint) and a thread that owns their session
//! ([`participant::drive`]); the page is compiled into the binary. The
//! server binds loopback unless told otherwise, reads no message over
//! [`protocol::MAX_MESSAGE_BYTES`] or faster than its rate limit, answers a
//! bad message with an error and goes on, and maps a token to a folder it
//! made itself: nothing from the network names a path.
//!
//! With `--study study.toml` ([`study`]) each participant goes through
//! consent, instructions, a session of their condition (assigned in
//! balanced order), and a questionnaire; the researcher's page
//! (`/r/<token>`, [`researcher`]) lists them and downloads every log.
//!
//! Restarted on the same folder (`--out`), it reads `participants.json`
//! and resumes each session from its log. SIGTERM (or Ctrl-C) saves every
//! session and exits.

pub mod bench;
mod participant;
mod protocol;
mod researcher;
mod study;

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc::{Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use axum::Router;
use axum::extract::ws::{Message, WebSocket, WebSocketUpgrade};
use axum::extract::{Path as UrlPath, State};
use axum::http::{StatusCode, header};
use axum::response::{Html, IntoResponse, Response};
use axum::routing::get;
use futures_util::{SinkExt, StreamExt};
use mirl::Learner;
use mirl::config::{Config, PretrainTasks};
use mirl::session::SessionOptions;
use mirl::streams::Stream;
use serde::{Deserialize, Serialize};

use self::participant::{Begin, Inbound, Plan, Setup, Status};
use self::protocol::{FromPage, MAX_MESSAGE_BYTES, RateLimit};
use self::study::{Progress, Study};

/// The page, compiled in.
const PAGE: &str = include_str!("page.html");

/// What `mirl serve` was asked.
pub struct ServeArgs {
    pub model: Option<PathBuf>,
    pub study: Option<PathBuf>,
    pub config: Option<PathBuf>,
    pub learner: Option<Learner>,
    pub out: PathBuf,
    pub address: IpAddr,
    pub port: u16,
    pub allow_remote: bool,
    pub participants: usize,
    pub seed: u64,
}

/// `participants.json`: who may join, and where their data is.
#[derive(Debug, Clone, Serialize, Deserialize)]
struct Registry {
    /// 32 hex digits: the secret in the researcher's link.
    researcher: String,
    participants: Vec<Entry>,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Entry {
    /// `p-001`, ...: names the folder; not a secret.
    id: String,
    /// 32 hex digits: the secret in the participant's link.
    token: String,
}

/// One participant as the server knows them.
struct Participant {
    entry: Entry,
    index: u64,
    dir: PathBuf,
    /// Their thread's inbox, once a page has connected.
    inbox: Mutex<Option<Sender<Inbound>>>,
    /// What the researcher's page shows of them.
    status: Arc<Mutex<Status>>,
}

/// A robot participants teach: a model, its config and the learner.
#[derive(Clone)]
struct Robot {
    model: PathBuf,
    config: Config,
    learner: Learner,
}

struct Server {
    by_token: HashMap<String, Arc<Participant>>,
    /// In `participants.json` order.
    participants: Vec<Arc<Participant>>,
    researcher: String,
    out: PathBuf,
    /// One robot per condition (one in all without a study).
    robots: Vec<Robot>,
    study: Option<Arc<Study>>,
    roster: Arc<participant::Roster>,
    seed: u64,
    connections: AtomicU64,
    started: Instant,
}

impl Server {
    /// The participant's thread, started on first use.
    fn inbox(&self, p: &Participant) -> Option<Sender<Inbound>> {
        let mut inbox = p.inbox.lock().ok()?;
        if let Some(tx) = inbox.as_ref() {
            return Some(tx.clone());
        }
        let (tx, rx) = channel();
        let setup = Setup {
            id: p.entry.id.clone(),
            dir: p.dir.clone(),
            study: self.study.clone(),
            roster: self.roster.clone(),
            plan: self.plan(p),
            status: p.status.clone(),
        };
        std::thread::Builder::new()
            .name(format!("mirl-{}", p.entry.id))
            .spawn(move || participant::drive(setup, rx))
            .ok()?;
        *inbox = Some(tx.clone());
        Some(tx)
    }

    /// How participant `p`'s session is made for their condition.
    fn plan(&self, p: &Participant) -> Plan {
        let (robots, study, dir, index, seed) =
            (self.robots.clone(), self.study.clone(), p.dir.clone(), p.index, self.seed);
        Arc::new(move |condition: Option<usize>| {
            let robot = robots.get(condition.unwrap_or(0)).ok_or("no such condition")?;
            let mut config = robot.config.clone();
            if let (Some(study), Some(c)) = (&study, condition)
                && let Some(credit) = study.conditions.get(c).and_then(|c| c.credit)
            {
                config.session.credit = credit;
            }
            let gap = config.session.credit.max_delay;
            let log = dir.join("feedback.jsonl");
            let checkpoint = dir.join("personalised.safetensors");
            if log.exists() {
                return Ok((Begin::Resume { log, model: robot.model.clone(), checkpoint }, gap));
            }
            let options = SessionOptions {
                config,
                learner: robot.learner,
                model_path: robot.model.clone(),
                log_path: log,
                checkpoint_path: checkpoint,
                env_seed: Stream::ServeEnv(index).seed(seed),
                learner_seed: Stream::ServeLearner(index).seed(seed),
                learner_delay: Duration::ZERO,
                lockstep: false,
            };
            Ok((Begin::Start(Box::new(options)), gap))
        })
    }

    fn participant(&self, token: &str) -> Option<&Arc<Participant>> {
        if !is_token(token) {
            return None;
        }
        self.by_token.get(token)
    }
}

/// Runs `mirl serve` until SIGTERM or Ctrl-C.
pub fn serve(args: ServeArgs) -> Result<()> {
    if !args.address.is_loopback() && !args.allow_remote {
        bail!(
            "--address {} would let other machines connect; mirl serve listens on 127.0.0.1 \
             unless you also pass --allow-remote (participants then join only by their \
             unguessable links)",
            args.address
        );
    }
    let study = match &args.study {
        Some(path) => Some(Arc::new(Study::load(path)?)),
        None => None,
    };
    let robot = |model: &Path, learner: Option<Learner>, config: Option<&Path>| -> Result<Robot> {
        let config = crate::runs::config_for(model, config)?;
        let learner = learner.or(args.learner).unwrap_or(match config.experiment.pretrain_tasks {
            PretrainTasks::AnyPreference(_) => Learner::Infer,
            PretrainTasks::OneHot => Learner::A2c,
        });
        let model = std::fs::canonicalize(model)
            .with_context(|| format!("could not find the model {}", model.display()))?;
        Ok(Robot { model, config, learner })
    };
    let robots = match (&study, &args.model) {
        (Some(study), _) => study
            .conditions
            .iter()
            .map(|c| robot(&c.model, c.learner, args.config.as_deref()))
            .collect::<Result<Vec<_>>>()?,
        (None, Some(model)) => vec![robot(model, None, args.config.as_deref())?],
        (None, None) => bail!(
            "mirl serve needs --model <pre-trained checkpoint> (make one with `mirl pretrain`), \
             or --study <study.toml> whose conditions name their models"
        ),
    };
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("could not make the run folder {}", args.out.display()))?;
    let registry = registry(&args.out, args.participants)?;
    let participants: Vec<Arc<Participant>> = registry
        .participants
        .iter()
        .enumerate()
        .map(|(i, e)| {
            let dir = args.out.join("participants").join(&e.id);
            Arc::new(Participant {
                entry: e.clone(),
                index: i as u64,
                dir,
                inbox: Mutex::new(None),
                status: Arc::new(Mutex::new(Status::default())),
            })
        })
        .collect();
    // Conditions already given (a restarted study keeps its balance; a
    // participant not seen since counts as seen at the restart).
    let started = Instant::now();
    for p in &participants {
        let progress = Progress::read(&p.dir).map_err(anyhow::Error::msg)?;
        if let Ok(mut status) = p.status.lock() {
            status.stage = Some(progress.stage);
            status.condition_index = progress.condition;
            status.last_seen = Some(started);
            status.condition = progress
                .condition
                .and_then(|c| study.as_ref().and_then(|s| s.conditions.get(c)))
                .map(|c| c.name.clone());
        }
    }
    let roster = Arc::new(participant::Roster {
        statuses: participants.iter().map(|p| p.status.clone()).collect(),
        consenting: Mutex::new(()),
    });
    let server = Arc::new(Server {
        by_token: participants.iter().map(|p| (p.entry.token.clone(), p.clone())).collect(),
        participants,
        researcher: registry.researcher.clone(),
        out: args.out.clone(),
        robots,
        study,
        roster,
        seed: args.seed,
        connections: AtomicU64::new(0),
        started,
    });
    let runtime = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .context("could not start the server's runtime")?;
    runtime.block_on(listen(server, &registry, SocketAddr::new(args.address, args.port)))
}

/// Reads the folder's registry, or writes a new one with `count` participants.
fn registry(out: &Path, count: usize) -> Result<Registry> {
    let path = out.join("participants.json");
    if path.exists() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("could not read {}", path.display()))?;
        let registry: Registry = serde_json::from_str(&text).with_context(|| {
            format!("{} is not a participants list written by mirl serve", path.display())
        })?;
        if !is_token(&registry.researcher) {
            bail!(
                "{}: the researcher's token is malformed; restore the file or use a new --out",
                path.display()
            );
        }
        let bad = registry.participants.iter().find(|e| {
            e.token.len() != 32
                || !e.token.bytes().all(|b| b.is_ascii_hexdigit())
                || !e.id.starts_with("p-")
                || !e.id[2..].bytes().all(|b| b.is_ascii_digit())
        });
        if let Some(e) = bad {
            bail!(
                "{}: participant {:?} is malformed; restore the file or use a new --out",
                path.display(),
                e.id
            );
        }
        return Ok(registry);
    }
    anyhow::ensure!(
        (1..=10_000).contains(&count),
        "--participants must be between 1 and 10000, not {count}"
    );
    let mut participants = Vec::with_capacity(count);
    for i in 0..count {
        participants.push(Entry { id: format!("p-{:03}", i + 1), token: new_token()? });
    }
    let registry = Registry { researcher: new_token()?, participants };
    let text = serde_json::to_string_pretty(&registry)?;
    mirl::checkpoint::write_atomically(&path, text.as_bytes())
        .with_context(|| format!("could not write {}", path.display()))?;
    Ok(registry)
}

/// The median, 95th percentile and largest of `seconds`, in milliseconds
/// (nearest rank); none of nothing.
fn median_p95_max_ms(seconds: &[f64]) -> Option<(f64, f64, f64)> {
    let mut sorted = seconds.to_vec();
    sorted.sort_by(f64::total_cmp);
    let last = sorted.len().checked_sub(1)?;
    let at = |q: f64| sorted[(last as f64 * q).round() as usize] * 1e3;
    Some((at(0.5), at(0.95), at(1.0)))
}

/// 32 hex digits, as every token is.
fn is_token(text: &str) -> bool {
    text.len() == 32 && text.bytes().all(|b| b.is_ascii_hexdigit())
}

/// 128 bits from the operating system's generator, as hex.
fn new_token() -> Result<String> {
    let mut bytes = [0u8; 16];
    getrandom::fill(&mut bytes)
        .map_err(|e| anyhow::anyhow!("the system's random generator failed: {e}"))?;
    Ok(bytes.iter().map(|b| format!("{b:02x}")).collect())
}

async fn listen(server: Arc<Server>, registry: &Registry, address: SocketAddr) -> Result<()> {
    let app = Router::new()
        .route("/", get(home))
        .route("/p/{token}", get(page))
        .route("/ws/{token}", get(socket))
        .route("/r/{token}", get(researcher::page))
        .route("/r/{token}/status.json", get(researcher::status))
        .route("/r/{token}/logs.tar", get(researcher::archive))
        .with_state(server.clone());
    let listener = tokio::net::TcpListener::bind(address)
        .await
        .with_context(|| format!("could not listen on {address}"))?;
    let local = listener.local_addr()?;
    let host = if local.ip() == IpAddr::V4(Ipv4Addr::UNSPECIFIED) {
        "<this machine's address>".to_string()
    } else {
        local.to_string()
    };
    println!("mirl serve: listening on http://{local}");
    for e in &registry.participants {
        println!("  {}: http://{host}/p/{}", e.id, e.token);
    }
    println!("  researcher: http://{host}/r/{}", registry.researcher);
    println!("Stop with Ctrl-C (or SIGTERM): every session is saved.");
    use std::io::Write as _;
    let _ = std::io::stdout().flush();
    axum::serve(listener, app)
        .with_graceful_shutdown(stopped())
        .await
        .context("the server stopped with an error")?;
    shut_down(&server);
    Ok(())
}

/// Resolves on SIGTERM or Ctrl-C.
async fn stopped() {
    let ctrl_c = async {
        let _ = tokio::signal::ctrl_c().await;
    };
    #[cfg(unix)]
    let term = async {
        match tokio::signal::unix::signal(tokio::signal::unix::SignalKind::terminate()) {
            Ok(mut s) => {
                s.recv().await;
            }
            Err(_) => std::future::pending::<()>().await,
        }
    };
    #[cfg(not(unix))]
    let term = std::future::pending::<()>();
    tokio::select! {
        () = ctrl_c => {},
        () = term => {},
    }
}

/// Saves every started session.
fn shut_down(server: &Server) {
    let mut waiting = Vec::new();
    for p in server.by_token.values() {
        let inbox = p.inbox.lock().ok().and_then(|i| i.clone());
        if let Some(inbox) = inbox {
            let (done, answer) = channel();
            if inbox.send(Inbound::Shutdown { done }).is_ok() {
                waiting.push((p.entry.id.clone(), answer));
            }
        }
    }
    let mut saved = 0;
    for (id, answer) in waiting {
        match answer.recv_timeout(Duration::from_secs(60)) {
            Ok(Ok(())) => saved += 1,
            Ok(Err(e)) => eprintln!("mirl serve: {id}: {e}"),
            Err(_) => eprintln!("mirl serve: {id}: its session did not answer within 60 s"),
        }
    }
    println!("mirl serve: stopped; {saved} session(s) saved.");
}

async fn home() -> Html<&'static str> {
    Html(
        "<!doctype html><meta charset=utf-8><title>mirl</title>\
         <p>This is a mirl study server. Join with the link you were given.</p>",
    )
}

fn not_found() -> Response {
    (StatusCode::NOT_FOUND, "No such participant: check the link you were given.").into_response()
}

async fn page(State(server): State<Arc<Server>>, UrlPath(token): UrlPath<String>) -> Response {
    if server.participant(&token).is_none() {
        return not_found();
    }
    (
        [
            (header::CONTENT_TYPE, "text/html; charset=utf-8"),
            (header::CACHE_CONTROL, "no-store"),
            (header::REFERRER_POLICY, "no-referrer"),
        ],
        PAGE,
    )
        .into_response()
}

async fn socket(
    State(server): State<Arc<Server>>,
    UrlPath(token): UrlPath<String>,
    upgrade: WebSocketUpgrade,
) -> Response {
    let Some(p) = server.participant(&token).cloned() else {
        return not_found();
    };
    let Some(inbox) = server.inbox(&p) else {
        return (StatusCode::SERVICE_UNAVAILABLE, "the participant's session could not start")
            .into_response();
    };
    let conn = server.connections.fetch_add(1, Ordering::Relaxed);
    let started = server.started;
    upgrade
        .max_message_size(MAX_MESSAGE_BYTES)
        .max_frame_size(MAX_MESSAGE_BYTES)
        .on_upgrade(move |ws| connection(ws, inbox, conn, started))
}

/// One page's connection: its messages in, the session's out.
async fn connection(ws: WebSocket, inbox: Sender<Inbound>, conn: u64, started: Instant) {
    let (mut sink, mut stream) = ws.split();
    let (out, mut outgoing) = tokio::sync::mpsc::unbounded_channel::<String>();
    if inbox.send(Inbound::Connected { conn, out }).is_err() {
        return;
    }
    let writer = tokio::spawn(async move {
        while let Some(text) = outgoing.recv().await {
            if sink.send(Message::Text(text.into())).await.is_err() {
                break;
            }
        }
    });
    let mut limit = RateLimit::new(0.0);
    while let Some(Ok(message)) = stream.next().await {
        let text = match message {
            Message::Text(text) => text,
            Message::Close(_) => break,
            Message::Binary(_) => {
                let why = "send text (JSON) messages, not binary ones".to_string();
                let _ = inbox.send(Inbound::Refused { conn, why });
                continue;
            }
            _ => continue,
        };
        if !limit.allow(started.elapsed().as_secs_f64()) {
            let why = "too many messages: this one was dropped".to_string();
            let _ = inbox.send(Inbound::Refused { conn, why });
            continue;
        }
        let inbound = match FromPage::parse(text.as_str()) {
            Ok(message) => Inbound::Message { conn, message },
            Err(why) => Inbound::Refused { conn, why },
        };
        if inbox.send(inbound).is_err() {
            break;
        }
    }
    let _ = inbox.send(Inbound::Disconnected { conn });
    writer.abort();
}
