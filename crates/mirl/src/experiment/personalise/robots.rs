//! What each seed teaches: its profiles (the spec's, held-out random
//! ones, weak likes, a change of mind) and its robots, pre-trained here or
//! taken from an earlier run and checked against the config.

use std::path::Path;

use super::*;
use crate::base::field_error::FieldError;
use crate::config::{Config, PretrainTasks, Recipe};
use crate::experiment::phase::{Phase, fresh_network, train_phase, write_phase};
use crate::experiment::{ExperimentError, Progress, parallel_map, write_file};
use crate::learn::distill;
use crate::learn::learner::Learner;
use crate::robot::Robot;
use crate::session::log::{file_sha256, sha256_hex};

/// How a study's record names a robot's kind.
pub(super) fn robot_kind(robot: &Robot) -> &'static str {
    match robot {
        Robot::Network(_) => "network",
        Robot::Set(_) => "set",
    }
}

/// What one simulated person wants.
#[derive(Debug, Clone)]
pub(super) struct Profile {
    /// Its place in the full list (before those liking nothing are left
    /// out): what its streams are derived from.
    pub(super) index: usize,
    pub(super) name: String,
    pub(super) weights: Vec<f32>,
    /// After this many signals, these weights instead.
    pub(super) change: Option<(u64, Vec<f32>)>,
}

/// Every profile of seed `seed`, those that like nothing included.
pub(super) fn all_profiles(config: &Config, seed: u64) -> Vec<Profile> {
    let p = &config.personalise;
    let k = config.world.fruit_type_count();
    let mut out = Vec::new();
    let mut add = |name: String, weights: Vec<f32>, change| {
        out.push(Profile { index: out.len(), name, weights, change });
    };
    if k == 3 {
        add("paper".into(), vec![0.6, 0.3, 0.1], None);
        add("dislike".into(), vec![0.6, 0.3, -0.5], None);
    }
    for (i, w) in crate::people::profiles::held_out(p.infer.prior, k, p.random_profiles, seed)
        .into_iter()
        .enumerate()
    {
        add(format!("random-{i}"), w, None);
    }
    let weak = crate::people::profiles::weak_like(p.infer.prior, k, p.weak_like_profiles, seed);
    for (i, w) in weak.into_iter().enumerate() {
        add(format!("weak-{i}"), w, None);
    }
    if k == 3 && p.change_after > 0 {
        let change = Some((p.change_after, CHANGED_MIND.to_vec()));
        add("changes-mind".into(), vec![0.6, 0.3, 0.1], change);
    }
    out
}

/// Whether a profile likes something (else its optimum is to pick nothing).
pub(super) fn likes_something(p: &Profile) -> bool {
    p.weights.iter().any(|&v| v > 0.0)
}

/// The profiles of seed `seed` the study runs.
pub(super) fn profiles(config: &Config, seed: u64) -> Vec<Profile> {
    all_profiles(config, seed).into_iter().filter(likes_something).collect()
}

/// A seed's robot, and what it is.
pub(super) struct SeedRobot {
    pub(super) robot: Robot,
    pub(super) pretraining: Pretraining,
    pub(super) sha256: String,
}

impl SeedRobot {
    /// Seed `seed`'s `robot`, pre-trained on `steps` (env steps or labelled
    /// states) in `seconds` (0: an earlier run's), its file's hash `sha256`;
    /// its record names its kind.
    pub(super) fn new(robot: Robot, seed: u64, steps: u64, seconds: f64, sha256: String) -> Self {
        let kind = robot_kind(&robot).into();
        Self { robot, pretraining: Pretraining { seed, steps, seconds, robot: kind }, sha256 }
    }
}

/// Each seed's robot: pre-trained here, or read from `pretrained/seed-<s>/`
/// (a network robot or a set robot, by what its file says).
pub(super) fn robots(
    config: &Config,
    dir: &Path,
    seeds: &[u64],
    progress: &dyn Progress,
) -> Result<Vec<SeedRobot>, ExperimentError> {
    let robots = robots_of(config, dir, seeds, progress)?;
    let fine_tunes = config.personalise.learners.iter().find(|&&l| l != Learner::INFER);
    if let (Some(learner), Some(r)) =
        (fine_tunes, robots.iter().find(|r| matches!(r.robot, Robot::Set(_))))
    {
        return Err(ExperimentError::Read {
            path: config.personalise.pretrained.clone().unwrap_or_default(),
            reason: format!(
                "seed {}'s robot is a set robot, which `{learner}` cannot fine-tune: set \
                 personalise.learners = [\"infer\"] for set robots",
                r.pretraining.seed
            ),
        });
    }
    Ok(robots)
}

pub(super) fn robots_of(
    config: &Config,
    dir: &Path,
    seeds: &[u64],
    progress: &dyn Progress,
) -> Result<Vec<SeedRobot>, ExperimentError> {
    let sha256 = |path: &Path| {
        file_sha256(path)
            .map_err(|e| ExperimentError::Read { path: path.to_path_buf(), reason: e.to_string() })
    };
    if let Some(from) = &config.personalise.pretrained {
        return seeds
            .iter()
            .map(|&seed| {
                let path = from.join(format!("seed-{seed}/pretrain.safetensors"));
                let sha256 = sha256(&path)?;
                let loaded = Robot::load(&path, &config.network_shape(), config.a2c.optimizer)?;
                let steps = match (&loaded.robot, &loaded.meta) {
                    (Robot::Set(robot), _) => robot.experience,
                    (Robot::Network(_), Some(meta)) => {
                        told_its_weights(&path, &meta.config_toml)?;
                        meta.env_steps
                    }
                    (Robot::Network(_), None) => 0,
                };
                Ok(SeedRobot::new(loaded.robot, seed, steps, 0.0, sha256))
            })
            .collect();
    }
    if config.personalise.recipe == Recipe::Distill {
        return parallel_map(seeds, config.personalise.workers, |&seed| {
            let start = Instant::now();
            let (robot, reports) =
                distill::distill(&config.world, &config.distill, seed, config.to_toml(), |_| {})?;
            let seconds = start.elapsed().as_secs_f64();
            let folder = dir.join(format!("seed-{seed}"));
            let model = folder.join("pretrain.safetensors");
            std::fs::create_dir_all(&folder).map_err(|e| ExperimentError::Read {
                path: folder.clone(),
                reason: format!("cannot create it: {e}"),
            })?;
            robot.save(&model)?;
            write_file(&folder.join("pretrain-rounds.csv"), distill::rounds_csv(&reports))?;
            let sha256 = sha256(&model)?;
            progress.seed_finished(seed);
            let steps = robot.experience;
            Ok(SeedRobot::new(robot.into(), seed, steps, seconds, sha256))
        });
    }
    if config.experiment.pretrain_tasks == PretrainTasks::OneHot {
        return Err(FieldError::new(
            "experiment.pretrain_tasks",
            "must be { any-preference = { low = -1.0, high = 1.0 } } for the personalise study \
             (its robot is told the weights), or pass --pretrained DIR",
            "one-hot",
        )
        .into());
    }
    parallel_map(seeds, config.personalise.workers, |&seed| {
        let start = Instant::now();
        let net = fresh_network(config, seed, Phase::Pretrain)?;
        let (net, log) = train_phase(config, net, seed, Phase::Pretrain, progress)?;
        let seconds = start.elapsed().as_secs_f64();
        let folder = dir.join(format!("seed-{seed}"));
        write_phase(&folder, config, &net, &log, seed, Phase::Pretrain)?;
        let sha256 = sha256(&folder.join("pretrain.safetensors"))?;
        progress.seed_finished(seed);
        Ok(SeedRobot::new(net.into(), seed, log.env_steps, seconds, sha256))
    })
}

/// Refuses a robot that cannot be told a person's weights (pre-trained on
/// the paper's one-hot tasks): the study would measure nothing it means.
pub(super) fn told_its_weights(path: &Path, config_toml: &str) -> Result<(), ExperimentError> {
    let trained = Config::from_toml(config_toml, path).map_err(|e| ExperimentError::Read {
        path: path.to_path_buf(),
        reason: format!("its stored config does not load: {e}"),
    })?;
    if trained.experiment.pretrain_tasks == PretrainTasks::OneHot {
        return Err(ExperimentError::Read {
            path: path.to_path_buf(),
            reason: "this robot was pre-trained on the paper's one-hot tasks, so it cannot be \
                     told a person's weights; the personalise study needs robots pre-trained \
                     for any preference (configs/personalise.toml, or configs/universal.toml)"
                .into(),
        });
    }
    Ok(())
}

/// The SHA-256 of a config as its run folder holds it.
pub fn config_sha256(config: &Config) -> String {
    sha256_hex(config.to_toml().as_bytes())
}
