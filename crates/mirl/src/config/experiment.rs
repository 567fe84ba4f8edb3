//! The `[experiment]` section: budgets, seeds and measurements of `paper`.

use mirl_env::WeightRange;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, non_negative, positive, seeds_fit};

/// Which tasks multi-task pre-training draws its episodes from.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case", deny_unknown_fields)]
pub enum PretrainTasks {
    /// The paper's: one task per fruit type (`target_pick_reward` for it,
    /// `wrong_pick_reward` for the others), its descriptor one-hot.
    #[default]
    OneHot,
    /// A robot for any preference: each episode's weights drawn per type
    /// from a range (`{ any-preference = { low = -1.0, high = 1.0 } }`), and
    /// the descriptor is those weights (`docs/spec/personalisation.md`).
    AnyPreference(WeightRange),
}

/// The `[experiment]` section: budgets, seeds and what the results measure.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExperimentConfig {
    /// The run folder is `runs/<name>-<timestamp>`.
    pub name: String,
    /// Seeds to run. The spec asks for at least 5 and defaults to 10; 6 is
    /// what fits `mirl reproduce` in 10 minutes on a 2-core machine with the
    /// budgets below (`--seeds 10` runs the spec's number).
    pub seeds: usize,
    /// The first seed; seeds are `first_seed..first_seed + seeds`.
    pub first_seed: u64,
    /// Multi-task pre-training budget, env steps (all copies).
    pub pretrain_steps: u64,
    /// The tasks of pre-training: `"one-hot"` (the paper's) or
    /// `{ any-preference = { low = -1.0, high = 1.0 } }`.
    pub pretrain_tasks: PretrainTasks,
    /// Fine-tuning budget, env steps; the baseline gets the same.
    pub personalise_steps: u64,
    /// Evaluation episodes per robot and policy mode (the paper: 1000).
    pub eval_episodes: usize,
    /// Episodes in the learning-curve smoothing window (the spec: 100).
    pub smoothing_window: usize,
    /// Fractions of the baseline's final performance at which
    /// steps-to-threshold is reported (the spec: 0.5, 0.75, 0.9).
    pub threshold_levels: Vec<f64>,
    /// The level of the headline ratio (the spec: 0.9).
    pub headline_level: f64,
    /// The baseline's final performance is its mean return over this last
    /// fraction of its run (the spec: 0.1).
    pub final_fraction: f64,
    /// A metrics row every this many env steps.
    pub log_every: u64,
    /// A robot picking fewer fruits per episode than this (stochastic
    /// evaluation) "never picks": a failed seed.
    pub min_picks_per_episode: f64,
    /// Seeds run in parallel; 0 means one per core.
    pub workers: usize,
}

impl Default for ExperimentConfig {
    fn default() -> Self {
        Self {
            name: "paper".into(),
            seeds: 10,
            first_seed: 0,
            pretrain_steps: 30_000_000,
            pretrain_tasks: PretrainTasks::OneHot,
            personalise_steps: 6_000_000,
            eval_episodes: 1000,
            smoothing_window: 100,
            threshold_levels: vec![0.5, 0.75, 0.9],
            headline_level: 0.9,
            final_fraction: 0.1,
            log_every: 20_000,
            min_picks_per_episode: 0.1,
            workers: 0,
        }
    }
}

impl ExperimentConfig {
    /// Checks every field; the error names it relative to the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        for (name, value) in [
            ("seeds", self.seeds as u64),
            ("pretrain_steps", self.pretrain_steps),
            ("personalise_steps", self.personalise_steps),
            ("eval_episodes", self.eval_episodes as u64),
            ("smoothing_window", self.smoothing_window as u64),
            ("log_every", self.log_every),
        ] {
            at_least_one(name, value)?;
        }
        if !(self.final_fraction > 0.0 && self.final_fraction <= 1.0) {
            return Err(FieldError::new(
                "final_fraction",
                "must be in (0, 1]",
                self.final_fraction,
            ));
        }
        for (i, &level) in self.threshold_levels.iter().enumerate() {
            positive(&format!("threshold_levels[{i}]"), level)?;
        }
        if !self.threshold_levels.contains(&self.headline_level) {
            return Err(FieldError::new(
                "headline_level",
                format!("must be one of experiment.threshold_levels {:?}", self.threshold_levels),
                self.headline_level,
            ));
        }
        seeds_fit(self.first_seed, self.seeds)?;
        if let PretrainTasks::AnyPreference(range) = self.pretrain_tasks
            && range.check().is_err()
        {
            return Err(FieldError::new(
                "pretrain_tasks.any-preference",
                "must have finite bounds with low <= high",
                range,
            ));
        }
        non_negative("min_picks_per_episode", self.min_picks_per_episode)?;
        if self.name.is_empty() || self.name.contains(['/', '\\']) || self.name == ".." {
            return Err(FieldError::new("name", "must be a plain folder name", &self.name));
        }
        Ok(())
    }

    /// The seeds of the run.
    pub fn seed_list(&self) -> Vec<u64> {
        (0..self.seeds as u64).map(|i| self.first_seed + i).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_mistakes_named() {
        ExperimentConfig::default().validate().unwrap();
        let bad = ExperimentConfig { headline_level: 0.8, ..Default::default() };
        assert!(bad.validate().unwrap_err().field == "headline_level");
        let bad = ExperimentConfig { seeds: 0, ..Default::default() };
        assert!(bad.validate().unwrap_err().field == "seeds");
    }
}
