//! The configuration of a run: one TOML file, every number a documented field.
//!
//! `configs/paper.toml` spells out the `paper` configuration of the spec;
//! a missing section or field takes that default, an unknown one is an
//! error (a typo must never fall back silently), and [`Config::validate`]
//! checks what the types cannot.

use std::path::{Path, PathBuf};

mod experiment;
pub mod memory;
mod personalise;
mod session;
mod teachers;

pub use experiment::{ExperimentConfig, PretrainTasks};
pub use personalise::{CheckpointGrid, Checkpoints, PersonaliseConfig, Recipe};
pub use session::SessionConfig;
pub use teachers::{Start, TeachersConfig};

use mirl_env::{Action, EnvError, TasksConfig, WorldConfig};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use crate::base::field_error::FieldError;
use crate::learn::a2c::A2cConfig;
use crate::nn::MlpShape;

/// Why a configuration could not be used.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ConfigError {
    #[error(
        "cannot read the config file {path}: {reason}; check the path (without --config, mirl uses its built-in paper config)"
    )]
    Read { path: PathBuf, reason: std::io::Error },

    #[error("{path} is not a valid mirl config: {message}")]
    Parse { path: PathBuf, message: String },

    #[error("{path}: {problem}")]
    Invalid { path: PathBuf, problem: ConfigProblem },
}

/// What is wrong inside a parsed config.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ConfigProblem {
    /// The world or its tasks.
    #[error(transparent)]
    World(#[from] EnvError),
    /// Another section's field.
    #[error(transparent)]
    Field(#[from] FieldError),
    /// The run would allocate more than it may.
    #[error(
        "this config would need about {estimate} of memory ({jobs} jobs at once; largest: \
         {parts}), over {limit}: make those fields smaller (or set experiment.workers, \
         teachers.workers or personalise.workers to run fewer jobs at once)"
    )]
    TooLarge {
        /// The estimate, as GiB.
        estimate: String,
        /// Jobs that run at once.
        jobs: usize,
        /// The largest parts, with their fields.
        parts: String,
        /// The limit it is over: mirl's cap or the machine's memory.
        limit: String,
    },
}

/// Everything a run is configured by.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// The Fruit-Picking world (the spec's world table).
    pub world: WorldConfig,
    /// The tasks: the user's preferences for personalisation.
    pub tasks: TasksConfig,
    /// The A2C learner (Stable-Baselines3's defaults).
    pub a2c: A2cConfig,
    /// Budgets, seeds and measurements of the experiment.
    pub experiment: ExperimentConfig,
    /// The `teachers` study.
    pub teachers: TeachersConfig,
    /// Live teaching sessions: the credit window and Deep TAMER's settings.
    pub session: SessionConfig,
    /// The `personalise` study: personalising by inference, in signals.
    pub personalise: PersonaliseConfig,
    /// `mirl pretrain --recipe distill`: a set robot for any preference,
    /// taught by the planner.
    pub distill: crate::learn::distill::DistillConfig,
    /// `mirl pretrain --recipe ppo`: the same set network by PPO from
    /// reward alone (its sizes are `[distill]`'s).
    pub set_ppo: crate::learn::set_ppo::SetPpoConfig,
}

impl Config {
    /// What a checkpoint of this config's network says about itself,
    /// written by `phase` after `env_steps` of seed `seed` (no preference:
    /// set it for a robot told what it wants).
    pub fn checkpoint_meta(
        &self,
        phase: impl Into<String>,
        env_steps: u64,
        seed: u64,
    ) -> crate::robot::checkpoint::CheckpointMeta {
        crate::robot::checkpoint::CheckpointMeta {
            phase: phase.into(),
            env_steps,
            seed,
            shape: self.network_shape(),
            observation: format!("{:?}", self.world.observation).to_lowercase(),
            config_toml: self.to_toml(),
            preference: None,
        }
    }

    /// The learner a session of this config's robot uses unless told
    /// another: `infer` for a robot pre-trained for any preference (the
    /// personalise study measures it best), else `a2c` (the paper's).
    pub fn default_learner(&self) -> crate::learn::learner::Learner {
        match self.experiment.pretrain_tasks {
            PretrainTasks::AnyPreference(_) => crate::learn::learner::Learner::INFER,
            PretrainTasks::OneHot => crate::learn::learner::Learner::A2C,
        }
    }

    /// Parses TOML text; `origin` names it in error messages. A study's
    /// learner settings it does not give are `[session]`'s (see
    /// [`Config::inherit_from_session`]).
    pub fn from_toml(text: &str, origin: &Path) -> Result<Self, ConfigError> {
        let parse_error = |e: toml::de::Error| ConfigError::Parse {
            path: origin.to_path_buf(),
            message: e.to_string(),
        };
        let mut config: Config = toml::from_str(text).map_err(parse_error)?;
        let table: toml::Table = toml::from_str(text).map_err(parse_error)?;
        config.inherit_from_session(&table);
        config
            .validate()
            .map_err(|problem| ConfigError::Invalid { path: origin.to_path_buf(), problem })?;
        Ok(config)
    }

    /// `[session]` is the one home of the learners' settings: the credit
    /// window, Deep TAMER's and the posterior's. A study section holds
    /// only its overrides: each of `teachers.{credit, tamer}` and
    /// `personalise.{credit, infer}` that the file (`table`) does not give
    /// is `[session]`'s. A run folder's `config.toml` is written resolved,
    /// every study's value in its section, so it says what ran.
    pub fn inherit_from_session(&mut self, table: &toml::Table) {
        let given = |section: &str, key: &str| {
            table.get(section).and_then(toml::Value::as_table).is_some_and(|t| t.contains_key(key))
        };
        let session = &self.session;
        if !given("teachers", "credit") {
            self.teachers.credit = session.credit;
        }
        if !given("teachers", "tamer") {
            self.teachers.tamer = session.tamer.clone();
        }
        if !given("personalise", "credit") {
            self.personalise.credit = session.credit;
        }
        if !given("personalise", "infer") {
            self.personalise.infer = session.infer;
        }
    }

    /// Reads and checks a TOML config file.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|reason| ConfigError::Read { path: path.to_path_buf(), reason })?;
        Self::from_toml(&text, path)
    }

    /// Checks every section.
    pub fn validate(&self) -> Result<(), ConfigProblem> {
        self.world.validate()?;
        self.tasks.validate(&self.world)?;
        self.a2c.validate().map_err(|e| e.within("a2c"))?;
        self.experiment.validate().map_err(|e| e.within("experiment"))?;
        self.teachers.validate().map_err(|e| e.within("teachers"))?;
        self.session.validate().map_err(|e| e.within("session"))?;
        self.personalise.validate().map_err(|e| e.within("personalise"))?;
        self.distill.validate().map_err(|e| e.within("distill"))?;
        self.set_ppo.validate().map_err(|e| e.within("set_ppo"))?;
        let cores = std::thread::available_parallelism().map(usize::from).unwrap_or(1);
        let jobs = memory::estimate(self, cores).jobs;
        self.check_memory(memory::memory_limit(jobs))
    }

    /// Refuses a config whose run is estimated (see [`memory`]) to need more
    /// than [`memory::MEMORY_CAP_BYTES`] or more than `limit` allows.
    pub fn check_memory(&self, limit: Option<memory::MemoryLimit>) -> Result<(), ConfigProblem> {
        let cores = std::thread::available_parallelism().map(usize::from).unwrap_or(1);
        let estimate = memory::estimate(self, cores);
        let total = estimate.total();
        let cap = memory::MEMORY_CAP_BYTES as f64;
        let limit = match limit {
            Some(m) if (m.bytes as f64) < cap && total > m.bytes as f64 => {
                format!("{} ({} may be used)", m.what, memory::gib(m.bytes as f64))
            }
            _ if total > cap => format!("mirl's cap of {} per run", memory::gib(cap)),
            _ => return Ok(()),
        };
        Err(ConfigProblem::TooLarge {
            estimate: memory::gib(total),
            jobs: estimate.jobs,
            parts: estimate.describe(2),
            limit,
        })
    }

    /// The network this config asks for: the world's observation in, one
    /// output per action, `a2c.hidden` in between.
    pub fn network_shape(&self) -> MlpShape {
        MlpShape {
            obs_len: self.world.observation_len(),
            hidden: self.a2c.hidden.clone(),
            actions: Action::COUNT,
        }
    }

    /// The config as TOML, as a run folder records it.
    pub fn to_toml(&self) -> String {
        toml::to_string(self).unwrap_or_else(|e| format!("# could not serialise config: {e}\n"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn repo_file(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(name)
    }

    #[test]
    fn paper_toml_holds_the_spec_defaults() {
        let config = Config::load(&repo_file("configs/paper.toml")).unwrap();
        assert_eq!(config, Config::default());
        // And the file spells every world field out rather than leaning on defaults.
        let text = std::fs::read_to_string(repo_file("configs/paper.toml")).unwrap();
        for field in [
            "width",
            "height",
            "fruit_types",
            "fruits_per_type",
            "max_steps",
            "step_reward",
            "target_pick_reward",
            "wrong_pick_reward",
            "walls",
            "observation",
            "preferences",
        ] {
            assert!(text.contains(&format!("\n{field} = ")), "paper.toml should set {field}");
        }
    }

    #[test]
    fn teachers_toml_spells_out_the_built_in_study() {
        // `mirl exp teachers` without --config runs the built-in default.
        let config = Config::load(&repo_file("configs/teachers.toml")).unwrap();
        assert_eq!(config, Config::default());
    }

    #[test]
    fn every_shipped_config_is_valid() {
        let dir = repo_file("configs");
        let mut checked = 0;
        for entry in std::fs::read_dir(&dir).unwrap() {
            let path = entry.unwrap().path();
            if path.extension().is_some_and(|e| e == "toml") {
                Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
                checked += 1;
            }
        }
        assert!(checked >= 3, "paper, smoke and egocentric at least");
    }

    #[test]
    fn unknown_fields_are_rejected_with_their_name() {
        let err = Config::from_toml("[world]\nwidht = 8\n", Path::new("x.toml")).unwrap_err();
        let message = err.to_string();
        assert!(message.contains("widht") && message.contains("x.toml"), "{message}");
    }

    #[test]
    fn invalid_values_name_the_field() {
        let err = Config::from_toml("[world]\ncapacity = 0\n", Path::new("x.toml")).unwrap_err();
        assert!(err.to_string().contains("world.capacity"), "{err}");
        let err =
            Config::from_toml("[tasks]\npreferences = [1.0]\n", Path::new("x.toml")).unwrap_err();
        assert!(err.to_string().contains("tasks.preferences"), "{err}");
    }

    #[test]
    fn round_trips_through_toml() {
        let config = Config::default();
        assert_eq!(Config::from_toml(&config.to_toml(), Path::new("t")).unwrap(), config);
    }

    #[test]
    fn a_study_takes_the_sessions_learner_settings_it_does_not_override() {
        let text = "[session.credit]\nmin_delay = 0.5\nmax_delay = 3.0\n\
                    [session.infer]\nflip = 0.2\n\
                    [session.tamer]\nbatch_size = 8\n";
        let config = Config::from_toml(text, Path::new("x.toml")).unwrap();
        let session = &config.session;
        assert_eq!((session.credit.min_delay, session.infer.flip), (0.5, 0.2));
        assert_eq!(config.teachers.credit, session.credit);
        assert_eq!(config.teachers.tamer, session.tamer);
        assert_eq!(config.personalise.credit, session.credit);
        assert_eq!(config.personalise.infer, session.infer);
        // A study's own value stands.
        let own = format!("{text}[personalise.credit]\nmin_delay = 0.3\nmax_delay = 2.0\n");
        let config = Config::from_toml(&own, Path::new("x.toml")).unwrap();
        assert_eq!(config.personalise.credit.min_delay, 0.3);
        assert_eq!(config.teachers.credit.min_delay, 0.5);
        // Written resolved, the file reads back the same.
        assert_eq!(Config::from_toml(&config.to_toml(), Path::new("t")).unwrap(), config);
    }
}
