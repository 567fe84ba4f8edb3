//! What a session has shown and received so far, counted from its
//! records (what a front end's panel and a study's folder show).

use serde::Serialize;

use crate::session::log::Record;

/// What a session has shown and received so far.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct SessionStats {
    /// Steps shown.
    pub steps: u64,
    /// Episodes begun.
    pub episodes: u64,
    /// Approvals given.
    pub approvals: u64,
    /// Disapprovals given.
    pub disapprovals: u64,
    /// Fruits picked, per type, over the whole session.
    pub picks: Vec<u64>,
    /// Fruits picked, per type, in the current episode.
    pub episode_picks: Vec<u64>,
    /// Saves asked for.
    pub saves: u64,
}

impl SessionStats {
    /// Stats of a session of a world with `types` fruit types.
    pub fn new(types: usize) -> Self {
        Self { picks: vec![0; types], episode_picks: vec![0; types], ..Self::default() }
    }

    /// Counts one record.
    pub fn count(&mut self, record: &Record) {
        match record {
            Record::Episode { .. } => {
                self.episodes += 1;
                self.episode_picks.iter_mut().for_each(|p| *p = 0);
            }
            Record::Step { picked, .. } => {
                self.steps += 1;
                if let Some(k) = *picked {
                    for picks in [&mut self.picks, &mut self.episode_picks] {
                        if let Some(p) = picks.get_mut(k) {
                            *p += 1;
                        }
                    }
                }
            }
            Record::Signal { value, .. } if *value > 0.0 => self.approvals += 1,
            Record::Signal { .. } => self.disapprovals += 1,
            Record::Save { .. } => self.saves += 1,
            _ => {}
        }
    }

    /// Signals given.
    pub fn signals(&self) -> u64 {
        self.approvals + self.disapprovals
    }

    /// The share of each type among the fruits picked (zeros before any).
    pub fn distribution(&self) -> Vec<f64> {
        let total: u64 = self.picks.iter().sum();
        self.picks.iter().map(|&p| if total == 0 { 0.0 } else { p as f64 / total as f64 }).collect()
    }
}
