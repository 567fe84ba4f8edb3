//! The three training phases of MIRL, each runnable alone.
//!
//! - `pretrain`: A2C on the K pre-training tasks, a task drawn per copy per
//!   episode, rewarded by the task itself.
//! - `finetune`: from a pre-trained network (fresh optimiser state), on the
//!   personalisation task, rewarded by the simulated teacher.
//! - `baseline`: the same as fine-tuning from a random network.
//!
//! Every random stream comes from the run's seed and the phase through
//! [`crate::base::streams`], so a phase gives the same numbers alone as inside
//! `reproduce`.

use std::fmt::Write as _;
use std::path::Path;

use mirl_env::{Action, TaskSet, VecEnv};

use super::{ExperimentError, Progress, write_file};
pub use crate::base::phase::Phase;
use crate::base::streams::Stream;
use crate::config::{Config, PretrainTasks};
use crate::learn::a2c::A2c;
use crate::learn::train_log::{TrainLog, TrainOptions};
use crate::nn::FusedMlp;
use crate::people::teacher::{RewardTeacher, TaskReward, Teacher};
use crate::robot::checkpoint::{self, CheckpointMeta};
use crate::robot::eval::{EvalReport, PolicyMode, evaluate};

/// A fresh network for `phase` of `seed`.
pub fn fresh_network(
    config: &Config,
    seed: u64,
    phase: Phase,
) -> Result<FusedMlp, ExperimentError> {
    let net_seed = Stream::Network(phase).seed(seed);
    Ok(config.a2c.network(config.world.observation_len(), Action::COUNT, net_seed)?)
}

/// The task set and teacher of a phase.
fn tasks_and_teacher(
    config: &Config,
    phase: Phase,
) -> Result<(TaskSet, Box<dyn Teacher>), ExperimentError> {
    let k = config.world.fruit_type_count();
    Ok(match phase {
        Phase::Pretrain => {
            let tasks = match config.experiment.pretrain_tasks {
                PretrainTasks::OneHot => TaskSet::pretraining(&config.world)?,
                PretrainTasks::AnyPreference(range) => TaskSet::any_preference(range, k)?,
            };
            (tasks, Box::new(TaskReward))
        }
        Phase::Finetune | Phase::Baseline => (
            TaskSet::single(config.tasks.personalisation(&config.world)?, k)?,
            Box::new(RewardTeacher::new(config.tasks.preferences.clone())),
        ),
    })
}

/// The env steps `phase` trains for under `config`.
pub fn budget(config: &Config, phase: Phase) -> u64 {
    match phase {
        Phase::Pretrain => config.experiment.pretrain_steps,
        Phase::Finetune | Phase::Baseline => config.experiment.personalise_steps,
    }
}

/// Trains `net` for one phase of `seed`.
pub fn train_phase(
    config: &Config,
    net: FusedMlp,
    seed: u64,
    phase: Phase,
    progress: &dyn Progress,
) -> Result<(FusedMlp, TrainLog), ExperimentError> {
    train_phase_watched(config, net, seed, phase, progress, &mut |_, _| {})
}

/// [`train_phase`], `watch` shown the network and its steps after every
/// update (to evaluate it as it learns: on streams of its own, so that
/// watching changes nothing of the training).
pub fn train_phase_watched(
    config: &Config,
    net: FusedMlp,
    seed: u64,
    phase: Phase,
    progress: &dyn Progress,
    watch: &mut dyn FnMut(u64, &FusedMlp),
) -> Result<(FusedMlp, TrainLog), ExperimentError> {
    let (tasks, mut teacher) = tasks_and_teacher(config, phase)?;
    // Fine-tuning and baseline see the same episodes and sampling streams:
    // only the starting network differs. The learner starts the phase with
    // fresh optimiser state.
    let env_seed = Stream::PhaseEnv(phase).seed(seed);
    let mut env = VecEnv::new(&config.world, tasks, config.a2c.copies, env_seed)?;
    let sampling = Stream::PhaseSampling(phase).seed(seed);
    let mut learner = A2c::new(config.a2c.clone(), net, sampling);
    let budget = budget(config, phase);
    progress.phase_started(seed, phase, budget);
    let options = TrainOptions {
        budget,
        log_every: config.experiment.log_every,
        window: config.experiment.smoothing_window,
    };
    let mut last = 0;
    let log = learner.train(&mut env, teacher.as_mut(), options, &mut |steps, net| {
        if steps >= last + 20_000 || steps >= budget {
            last = steps;
            progress.advanced(seed, phase, steps);
        }
        watch(steps, net);
    })?;
    Ok((learner.into_model(), log))
}

/// Evaluates `net` on the tasks of `phase`'s evaluation (the pre-training
/// tasks with their descriptors, or the personalisation task).
pub fn evaluate_on(
    config: &Config,
    net: &mut FusedMlp,
    seed: u64,
    personalisation: bool,
    mode: PolicyMode,
) -> Result<EvalReport, ExperimentError> {
    let k = config.world.fruit_type_count();
    let tasks = if personalisation {
        TaskSet::single(config.tasks.personalisation(&config.world)?, k)?
    } else {
        TaskSet::pretraining(&config.world)?
    };
    let stream = Stream::EvalEnv { personalisation, greedy: mode == PolicyMode::Greedy };
    evaluate_tasks(config, net, &tasks, mode, stream.seed(seed))
}

/// Evaluates `net` told `told` (an `infer` checkpoint's inferred
/// preference) instead of the personalisation task's descriptor, its
/// returns counted by `weights` (what it was taught, or a person's own)
/// instead of the task's: the same episodes as [`evaluate_on`]'s.
pub fn evaluate_personalised(
    config: &Config,
    net: &mut FusedMlp,
    seed: u64,
    told: &[f32],
    weights: &[f32],
    mode: PolicyMode,
) -> Result<EvalReport, ExperimentError> {
    let k = config.world.fruit_type_count();
    let task = mirl_env::Task::new("personalisation", weights.to_vec(), told.to_vec(), k)?;
    let tasks = TaskSet::single(task, k)?;
    let stream = Stream::EvalEnv { personalisation: true, greedy: mode == PolicyMode::Greedy };
    evaluate_tasks(config, net, &tasks, mode, stream.seed(seed))
}

/// Evaluates `net` told one of `profiles` in each episode (descriptor =
/// weights, a profile drawn per episode and copy): how a robot pre-trained
/// for any preference does for preferences it never saw.
pub fn evaluate_told(
    config: &Config,
    net: &mut FusedMlp,
    seed: u64,
    profiles: &[Vec<f32>],
    mode: PolicyMode,
) -> Result<EvalReport, ExperimentError> {
    let k = config.world.fruit_type_count();
    let tasks = profiles
        .iter()
        .enumerate()
        .map(|(i, w)| mirl_env::Task::new(format!("profile-{i}"), w.clone(), w.clone(), k))
        .collect::<Result<Vec<_>, _>>()?;
    let tasks = TaskSet::new(tasks, k)?;
    let stream = Stream::EvalProfilesEnv { greedy: mode == PolicyMode::Greedy };
    evaluate_tasks(config, net, &tasks, mode, stream.seed(seed))
}

/// `config.experiment.eval_episodes` episodes of `tasks` on `config.a2c.copies`
/// copies, from the evaluation seed `seed`.
fn evaluate_tasks(
    config: &Config,
    net: &mut FusedMlp,
    tasks: &TaskSet,
    mode: PolicyMode,
    seed: u64,
) -> Result<EvalReport, ExperimentError> {
    let (copies, episodes) = (config.a2c.copies, config.experiment.eval_episodes);
    Ok(evaluate(net, &config.world, tasks, copies, episodes, mode, seed)?)
}

/// The metrics CSV of a phase (deterministic: no wall-clock column).
pub fn metrics_csv(log: &TrainLog) -> String {
    let mut out = String::from(
        "env_steps,episodes,smoothed_return,policy_loss,value_loss,entropy,grad_norm\n",
    );
    for r in &log.rows {
        let smoothed = r.smoothed_return.map(|v| format!("{v:.6}")).unwrap_or_default();
        let _ = writeln!(
            out,
            "{},{},{smoothed},{:.6e},{:.6e},{:.6},{:.6e}",
            r.env_steps, r.episodes, r.policy_loss, r.value_loss, r.entropy, r.grad_norm
        );
    }
    out
}

/// The timing CSV of a phase (steps per second: differs between runs).
pub fn timing_csv(log: &TrainLog) -> String {
    let mut out = String::from("env_steps,steps_per_second\n");
    for r in &log.timing {
        let _ = writeln!(out, "{},{:.0}", r.env_steps, r.steps_per_second);
    }
    out
}

/// Writes a phase's CSVs and checkpoint into `dir` (as `<phase>.csv`,
/// `<phase>-timing.csv`, `<phase>.safetensors`).
pub fn write_phase(
    dir: &Path,
    config: &Config,
    net: &FusedMlp,
    log: &TrainLog,
    seed: u64,
    phase: Phase,
) -> Result<(), ExperimentError> {
    write_file(&dir.join(format!("{}.csv", phase.name())), metrics_csv(log))?;
    write_file(&dir.join(format!("{}-timing.csv", phase.name())), timing_csv(log))?;
    let meta = CheckpointMeta {
        shape: net.shape().clone(),
        ..config.checkpoint_meta(phase.name(), log.env_steps, seed)
    };
    checkpoint::save(&dir.join(format!("{}.safetensors", phase.name())), net, &meta)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::Silent;
    use crate::nn::ActorCritic;

    #[test]
    fn watching_a_robot_learn_changes_nothing_of_its_training() {
        let mut config = Config::default();
        config.experiment.pretrain_steps = 3_000;
        config.experiment.pretrain_tasks =
            crate::config::PretrainTasks::AnyPreference(mirl_env::WeightRange::default());
        config.experiment.eval_episodes = 20;
        let fresh = || fresh_network(&config, 3, Phase::Pretrain).unwrap();
        let (plain, _) = train_phase(&config, fresh(), 3, Phase::Pretrain, &Silent).unwrap();
        let profiles = crate::people::profiles::held_out(mirl_env::WeightRange::default(), 3, 2, 3);
        let mut evaluations = 0;
        let (watched, _) =
            train_phase_watched(&config, fresh(), 3, Phase::Pretrain, &Silent, &mut |_, net| {
                let mut net = net.clone();
                evaluate_told(&config, &mut net, 3, &profiles, PolicyMode::Stochastic).unwrap();
                evaluations += 1;
            })
            .unwrap();
        assert!(evaluations > 5, "{evaluations} evaluations");
        assert_eq!(plain.tensors(), watched.tensors(), "the same network, bit for bit");
    }
}
