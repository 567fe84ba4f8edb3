//! What a front end reads of a live session: the stats on screen, the
//! world, the belief and the stop estimate, the policy's version, the
//! files it writes.

use std::path::Path;

use super::*;

impl LiveSession {
    /// The session's counts as the person sees them once the prepared
    /// frame is on screen: its step and pick counted, a new episode's
    /// picks at zero (a front end draws these beside the frame; the log
    /// counts them once the frame is displayed).
    pub fn stats_on_screen(&self) -> SessionStats {
        let mut stats = self.stats.clone();
        let shown = match &self.pending {
            Some(Pending::Episode { index, layout, told }) => Some(Record::Episode {
                index: *index,
                time: self.last_time,
                layout: layout.clone(),
                told: told.clone(),
            }),
            Some(Pending::Step { index, action, picked, .. }) => Some(Record::Step {
                index: *index,
                action: *action,
                time: self.last_time,
                picked: *picked,
            }),
            None => None,
        };
        if let Some(record) = shown {
            stats.count(&record);
        }
        stats
    }

    /// The learner.
    pub fn learner(&self) -> Learner {
        self.kind
    }

    /// The latest time recorded, on the front end's clock (as `elapsed`
    /// is given): a front end whose clock restarts (a page reloaded) goes
    /// on from here.
    pub fn elapsed(&self) -> f64 {
        self.last_time - self.offset
    }

    /// Whether a prepared frame waits to be displayed.
    pub fn frame_pending(&self) -> bool {
        self.pending.is_some()
    }

    /// The world on screen.
    pub fn world(&self) -> &FruitWorld {
        &self.world
    }

    /// What the session showed and received.
    pub fn stats(&self) -> &SessionStats {
        &self.stats
    }

    /// What an `infer` robot believes the person likes (the latest
    /// posterior its learner sent); none for the other learners.
    pub fn belief(&self) -> Option<&Posterior> {
        self.belief.as_ref()
    }

    /// What an `infer` robot estimated, with the belief it last sent, it
    /// would reach if teaching stopped now ([`crate::learn::stop_estimate`]; none before
    /// its first update, for the other learners, or when it believes the
    /// person likes nothing).
    pub fn stop_estimate(&self) -> Option<&StopEstimate> {
        self.stop_estimate.as_ref()
    }

    /// What an `infer` robot was told it wants this episode.
    pub fn told(&self) -> Option<&[f32]> {
        self.told.as_deref()
    }

    /// Updates in the policy the robot acts by.
    pub fn policy_version(&self) -> u64 {
        self.policy.version()
    }

    /// Why the learner stopped, if it did.
    pub fn learner_failed(&self) -> Option<&str> {
        self.learner_failed.as_deref()
    }

    /// The feedback log.
    pub fn log_path(&self) -> &Path {
        self.log.path()
    }

    /// Where the checkpoint goes.
    pub fn checkpoint_path(&self) -> &Path {
        &self.checkpoint_path
    }
}
