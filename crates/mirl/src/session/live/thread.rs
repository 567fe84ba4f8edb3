//! The learner's own thread: what the session sends it (records, in
//! order) and what it sends back (a new policy, the belief, the stop
//! estimate, a failure), so a slow learner never holds a frame back.

use std::sync::mpsc::{Receiver, Sender, TryRecvError};

use super::*;

pub(super) enum ToLearner {
    Record(Record),
    /// Answer with `Synced` once everything before has been handled.
    Sync,
    /// The save record (fed first: its time may make credit final), its number, the path.
    Save(Record, u64, PathBuf),
}

pub(super) enum FromLearner {
    /// The policy, and what an `infer` learner now believes.
    Policy(Box<Policy>, Option<Box<Posterior>>),
    /// What an `infer` learner estimates, with the belief it sent last, it
    /// would reach if teaching stopped now (made when no record waits, so
    /// it never holds a new policy back).
    Estimate(Option<StopEstimate>),
    Saved(u64, PathBuf, Result<String, String>),
    Failed(String),
    Synced,
}

/// A computed frame, not yet on screen.
#[derive(Debug, Clone)]
pub(super) enum Pending {
    Episode { index: u64, layout: mirl_env::Layout, told: Option<Vec<f32>> },
    Step { index: u64, action: u8, picked: Option<usize>, done: bool },
}

impl Pending {
    pub(super) fn shown(&self) -> Shown {
        match *self {
            Pending::Episode { index, .. } => Shown::Episode { index },
            Pending::Step { index, action, picked, done } => {
                Shown::Step { index, action: usize::from(action), picked, done }
            }
        }
    }

    pub(super) fn record(self, time: f64) -> Record {
        match self {
            Pending::Episode { index, layout, told } => {
                Record::Episode { index, time, layout, told }
            }
            Pending::Step { index, action, picked, .. } => {
                Record::Step { index, action, time, picked }
            }
        }
    }
}

/// An `infer` learner's stop estimator (its episodes and draws from the
/// learner's seed); none for the other learners.
pub(super) fn stop_estimator(learner: &SessionLearner) -> Option<StopEstimator> {
    learner.belief()?;
    let config = learner.config();
    StopEstimator::new(&config.world, config.session.stop_estimate, learner.learner_seed()).ok()
}

/// The learner thread: feeds records in order, sends a new policy after
/// each update (and, with an `infer` learner's `estimator`, a stop estimate
/// when no record waits), writes checkpoints on request.
pub(super) fn learn(
    mut learner: SessionLearner,
    estimator: Option<StopEstimator>,
    inbox: Receiver<ToLearner>,
    outbox: Sender<FromLearner>,
    delay: Duration,
) {
    let mut failed = false;
    // Whether the belief changed since the last estimate.
    let mut estimate_due = false;
    let estimate = |learner: &SessionLearner, due: &mut bool| {
        if let (true, Some(e), Some(b)) = (*due, &estimator, learner.belief()) {
            let _ = outbox.send(FromLearner::Estimate(e.estimate(b).ok().flatten()));
        }
        *due = false;
    };
    loop {
        // Records first: the estimate waits until none does (or a sync asks).
        let message = match inbox.try_recv() {
            Ok(message) => message,
            Err(TryRecvError::Disconnected) => break,
            Err(TryRecvError::Empty) => {
                estimate(&learner, &mut estimate_due);
                match inbox.recv() {
                    Ok(message) => message,
                    Err(_) => break,
                }
            }
        };
        match message {
            ToLearner::Record(record) => {
                estimate_due |= feed(&mut learner, &record, &outbox, delay, &mut failed);
            }
            ToLearner::Sync => {
                estimate(&learner, &mut estimate_due);
                let _ = outbox.send(FromLearner::Synced);
            }
            ToLearner::Save(record, index, path) => {
                estimate_due |= feed(&mut learner, &record, &outbox, delay, &mut failed);
                let result = if failed {
                    Err("the learner stopped at an earlier record, so the checkpoint would be \
                         stale"
                        .to_string())
                } else {
                    learner
                        .checkpoint_bytes(&path)
                        .and_then(|bytes| {
                            write_atomically(&path, &bytes)?;
                            Ok(sha256_hex(&bytes))
                        })
                        .map_err(|e| e.to_string())
                };
                let _ = outbox.send(FromLearner::Saved(index, path, result));
            }
        }
    }
}

/// Feeds one record on the learner thread; sends the new policy (and an
/// `infer` learner's belief) if it changed, and says whether it did.
pub(super) fn feed(
    learner: &mut SessionLearner,
    record: &Record,
    outbox: &Sender<FromLearner>,
    delay: Duration,
    failed: &mut bool,
) -> bool {
    if *failed {
        return false;
    }
    if !delay.is_zero() {
        std::thread::sleep(delay);
    }
    match learner.feed(record) {
        Ok(true) => {
            let belief = learner.belief().cloned().map(Box::new);
            let _ = outbox.send(FromLearner::Policy(Box::new(learner.policy()), belief));
            true
        }
        Ok(false) => false,
        Err(e) => {
            *failed = true;
            let _ = outbox.send(FromLearner::Failed(e.to_string()));
            false
        }
    }
}
