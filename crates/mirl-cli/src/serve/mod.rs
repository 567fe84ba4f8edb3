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

/// A line to stdout; a closed pipe (`mirl serve | head`) is not an error.
macro_rules! say {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($arg)*);
    }};
}

/// A line to stderr, likewise.
macro_rules! warn {
    ($($arg:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($arg)*);
    }};
}

pub mod bench;
mod clock;
mod error;
mod participant;
mod protocol;
mod researcher;
mod routes;
mod stages;

use std::collections::HashMap;
use std::net::{IpAddr, Ipv4Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::atomic::AtomicU64;
use std::sync::mpsc::{Sender, channel};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, bail};
use axum::Router;
use axum::routing::get;
use mirl::Learner;
use mirl::base::streams::Stream;
use mirl::config::Config;
use mirl::session::SessionOptions;
use serde::{Deserialize, Serialize};

use self::error::ServeError;
use self::participant::{Begin, Inbound, Plan, Setup, Status};
use self::protocol::RateLimit;
use mirl::study::design::{Study, StudyProgress};
use routes::{home, page, socket};

/// `mirl serve`: its flags.
#[derive(clap::Args)]
pub struct Args {
    /// The pre-trained checkpoint every participant starts from (without --study).
    #[arg(long, required_unless_present = "study")]
    pub model: Option<PathBuf>,
    /// A study: consent, instructions, conditions (each with its model), a time limit
    /// and a questionnaire (see docs/study.md's example).
    #[arg(long)]
    pub study: Option<PathBuf>,
    /// The sessions' config (default: the one the checkpoint was trained with).
    #[arg(long, short)]
    pub config: Option<PathBuf>,
    /// How the robots learn (as for `mirl teach`; default: `infer` for a robot
    /// pre-trained for any preference, else `a2c`).
    #[arg(long, value_name = "a2c|tamer|infer")]
    pub learner: Option<Learner>,
    /// The run folder: participants.json (their links) and participants/<id>/.
    /// Serving an existing folder again resumes its sessions.
    #[arg(long, default_value = "runs/serve")]
    pub out: PathBuf,
    /// The address to listen on. Anything but loopback also needs --allow-remote.
    #[arg(long, default_value = "127.0.0.1")]
    pub address: IpAddr,
    /// The port (0: any free one; the links printed say which).
    #[arg(long, default_value_t = 8000)]
    pub port: u16,
    /// Allow an address other machines can reach.
    #[arg(long)]
    pub allow_remote: bool,
    /// Participants to make links for (a new run folder only).
    #[arg(long, default_value_t = 1)]
    pub participants: usize,
    /// Seed of every participant's episodes and learner.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// The id (and folder name) of the study's `index`-th participant: `p-001`, ...
pub(crate) fn participant_id(index: usize) -> String {
    format!("p-{:03}", index + 1)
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
    /// Their messages' rate limit, over all their connections.
    limit: Mutex<RateLimit>,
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
    /// Each robot's world's fruit types.
    fruit_types: Arc<Vec<Vec<String>>>,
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
            fruit_types: self.fruit_types.clone(),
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
            let c = condition.unwrap_or(0);
            let robot = robots.get(c).ok_or(ServeError::NoCondition(c))?;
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
pub fn serve(args: Args) -> Result<()> {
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
        let learner = match learner.or(args.learner) {
            Some(learner) => learner,
            None => crate::runs::default_learner(model, &config)?,
        };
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
    // One server per folder, and a folder it can write (found now, not
    // when the first participant consents).
    let _lock = lock(&args.out)?;
    writable(&args.out.join("participants"))?;
    let registry = registry(&args.out, args.participants)?;
    // The study as run, beside its data (the archive holds it).
    if let Some(path) = &args.study {
        let text = std::fs::read(path)
            .with_context(|| format!("could not read the study {}", path.display()))?;
        let copy = args.out.join("study.toml");
        mirl::robot::checkpoint::write_atomically(&copy, &text)
            .with_context(|| format!("could not keep a copy of the study in {}", copy.display()))?;
    }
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
                limit: Mutex::new(RateLimit::new(0.0)),
            })
        })
        .collect();
    // Conditions already given (a restarted study keeps its balance; a
    // participant not seen since counts as seen at the restart).
    let started = Instant::now();
    for p in &participants {
        let progress = StudyProgress::read(&p.dir)?;
        let mut status = Status::from_folder(&p.dir, &progress, study.as_deref());
        status.last_seen = Some(started);
        if let Ok(mut shared) = p.status.lock() {
            *shared = status;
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
        fruit_types: Arc::new(robots.iter().map(|r| r.config.world.fruit_types.clone()).collect()),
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

/// Holds `out/serve.lock` while the server runs: a second server on the
/// same folder is refused (two would write the same logs).
fn lock(out: &Path) -> Result<std::fs::File> {
    let path = out.join("serve.lock");
    let file = std::fs::OpenOptions::new()
        .create(true)
        .truncate(false)
        .write(true)
        .open(&path)
        .with_context(|| format!("could not open {}", path.display()))?;
    match file.try_lock() {
        Ok(()) => Ok(file),
        Err(std::fs::TryLockError::WouldBlock) => bail!(
            "another mirl serve is running on {} (it holds {}): stop it first, or give this one \
             another --out",
            out.display(),
            path.display()
        ),
        Err(std::fs::TryLockError::Error(e)) => {
            Err(e).with_context(|| format!("could not lock {}", path.display()))
        }
    }
}

/// Makes `dir` and checks a file can be written there.
fn writable(dir: &Path) -> Result<()> {
    let probe = dir.join(".mirl-serve-write-test");
    std::fs::create_dir_all(dir)
        .and_then(|()| std::fs::write(&probe, b"ok"))
        .and_then(|()| std::fs::remove_file(&probe))
        .with_context(|| {
            format!(
                "cannot write in {}: participants' logs go there; give --out a folder you can \
                 write to",
                dir.display()
            )
        })
}

/// Reads the folder's registry, or writes a new one with `count` participants.
fn registry(out: &Path, count: usize) -> Result<Registry> {
    let path = out.join("participants.json");
    if path.exists() {
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("could not read {}", path.display()))?;
        // Written by an older mirl, it may be readable by every user.
        #[cfg(unix)]
        {
            use std::os::unix::fs::PermissionsExt as _;
            let mode = std::fs::metadata(&path).map(|m| m.permissions().mode() & 0o777)?;
            if mode & 0o077 != 0 {
                std::fs::set_permissions(&path, std::fs::Permissions::from_mode(0o600))
                    .with_context(|| format!("could not make {} private", path.display()))?;
                warn!(
                    "mirl serve: {} was readable by others (mode {mode:o}); it holds every \
                     link's secret, so it is now 0600",
                    path.display()
                );
            }
        }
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
        participants.push(Entry { id: participant_id(i), token: new_token()? });
    }
    let registry = Registry { researcher: new_token()?, participants };
    let text = serde_json::to_string_pretty(&registry)?;
    // Every link's secret: readable by the server's user only.
    mirl::robot::checkpoint::write_privately(&path, text.as_bytes())?;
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
        .route("/r/{token}/participants.csv", get(researcher::table))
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
    say!("mirl serve: listening on http://{local}");
    for e in &registry.participants {
        say!("  {}: http://{host}/p/{}", e.id, e.token);
    }
    say!("  researcher: http://{host}/r/{}", registry.researcher);
    say!("Stop with Ctrl-C (or SIGTERM): every session is saved.");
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
            Ok(Err(e)) => warn!("mirl serve: {id}: {e}"),
            Err(_) => warn!("mirl serve: {id}: its session did not answer within 60 s"),
        }
    }
    say!("mirl serve: stopped; {saved} session(s) saved.");
}

#[cfg(test)]
mod tests {
    use super::routes::{PAGE, base64, content_policy};

    #[test]
    fn the_policy_names_each_inline_script_by_its_hash() {
        // sha256 of nothing, in base64 (as every CSP reference gives it).
        assert_eq!(
            base64(&mirl::session::log::sha256(b"")),
            "47DEQpj8HBSa+/TImW+5JCeuQeRkm5NMpJWZG3hSuFU="
        );
        assert_eq!(base64(b"ab"), "YWI=");
        assert_eq!(base64(b"a"), "YQ==");
        let policy = content_policy("<p><script></script><script>x()</script>");
        let empty = base64(&mirl::session::log::sha256(b""));
        let x = base64(&mirl::session::log::sha256(b"x()"));
        assert!(policy.contains(&format!("script-src 'sha256-{empty}' 'sha256-{x}';")), "{policy}");
        assert!(content_policy(PAGE).contains("'sha256-"), "the page's script is allowed");
    }
}
