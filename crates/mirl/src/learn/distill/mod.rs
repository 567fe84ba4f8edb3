//! Distillation from the oracle (DAgger; Ross et al. 2011): a robot for
//! any preference learns to act as the exact planner would.
//!
//! In simulation the planner is a free teacher. Each round the robot (a
//! [`SetNet`] over the world's entities, told a preference drawn per
//! episode) plays episodes; in every state it visits, the planner says what
//! it would do there ([`next_action`]: the oracle, or the beam search where
//! the oracle cannot plan); with probability `beta` the episode follows the
//! planner's action, else the robot's own. The labelled states are kept,
//! and the robot is trained on all of them by cross-entropy. Round 0
//! follows the planner throughout (plain behaviour cloning); later rounds
//! visit the states the robot's own mistakes lead to, which is what makes
//! DAgger's robot recover from them.

mod recipe;
mod rounds;

pub use recipe::*;
pub use rounds::*;

use mirl_env::entities::{EPISODE_FEATURES, Entities};
use mirl_env::planner::{Planner, next_action, next_target};
use mirl_env::{Env, EnvError, FruitWorld, Task, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use crate::base::streams::Stream;
use crate::nn::sets::{SetBatch, SetCache, SetHead, SetNet, SetShape, cross_entropy};
use crate::nn::{Optimizer, OptimizerConfig};
use crate::robot::policy::greedy_action;
use crate::robot::set_robot::{SetRobot, TrainedOn, action_of, fill_context};

/// One labelled state.
#[derive(Debug, Clone)]
struct Labelled {
    fruits: Vec<f32>,
    context: Vec<f32>,
    action: usize,
}

/// A round's figures.
#[derive(Debug, Clone, Serialize)]
pub struct RoundReport {
    /// The round.
    pub round: usize,
    /// States kept so far.
    pub states: usize,
    /// The mean cross-entropy of the last epoch.
    pub loss: f64,
    /// The share of the last epoch's states whose most likely action is the label.
    pub agreement: f64,
    /// % of the oracle told the truth on the held-out profiles, after it.
    pub told_truth: Option<f64>,
    /// Seconds of this round spent playing and labelling its states (the
    /// planner's share is most of it).
    pub label_seconds: f64,
    /// Seconds of this round spent training.
    pub train_seconds: f64,
    /// States passed through the network in training this round
    /// (`epochs` x the states kept).
    pub state_passes: u64,
    /// The matrix products' operations of that training
    /// ([`SetNet::training_flops`] of each state passed).
    pub train_flops: u64,
    /// Seconds since the start.
    pub seconds: f64,
}

/// The network's input for a world: entities and the context (walls view
/// then the episode's numbers).
pub(crate) fn set_shape(config: &DistillConfig) -> SetShape {
    SetShape {
        entity: config.view().fruit_features(),
        context: config.view().wall_cells() + EPISODE_FEATURES,
        phi: config.phi.clone(),
        rho: config.rho.clone(),
        actions: mirl_env::Action::COUNT,
        max_pool: config.max_pool,
        head: match config.head {
            HeadKind::Actions => SetHead::Actions,
            HeadKind::Targets => SetHead::Targets { psi: config.psi.clone() },
        },
    }
}

/// What `net` is taught in `world`'s state now: the planner's action, or
/// its next fruit (the fruits' count for none).
fn label(
    net: &SetNet,
    world: &FruitWorld,
    weights: &[f32],
    planner: Planner,
) -> Result<usize, EnvError> {
    Ok(match net.shape().head {
        SetHead::Actions => next_action(world, weights, planner)?.index(),
        SetHead::Targets { .. } => {
            next_target(world, weights, planner)?.unwrap_or(world.fruits_left())
        }
    })
}

/// A robot of `net` (fresh) that `recipe` will train from `seed` in
/// `world` (or `config.worlds`), read through `config`'s walls view.
pub(crate) fn untrained_robot(
    world: &WorldConfig,
    config: &DistillConfig,
    net: SetNet,
    recipe: &str,
    seed: u64,
    config_toml: String,
) -> SetRobot {
    SetRobot {
        net,
        view: config.view(),
        trained_on: config
            .worlds
            .as_ref()
            .map_or_else(|| TrainedOn::world(world), WorldRange::trained_on),
        recipe: recipe.into(),
        seed,
        experience: 0,
        config_toml,
        preference: None,
        rollout: None,
    }
}

/// Where a distilled robot learns: one world, or a new world drawn from
/// `config.worlds` each episode.
fn episode_world(world: &WorldConfig, config: &DistillConfig, rng: &mut Pcg64Mcg) -> WorldConfig {
    match &config.worlds {
        None => world.clone(),
        Some(range) => range.draw(world, rng),
    }
}

/// A training episode of a robot for any preference (distillation's and
/// PPO's): its world ([`episode_world`]), a preference with each weight
/// uniform in `config.weights` (the rewards, and what the robot is told),
/// and its layout, all drawn from `rng` in that order; reset, with its
/// observation buffer. `name` names the task.
pub(crate) fn any_preference_episode(
    world: &WorldConfig,
    config: &DistillConfig,
    name: &str,
    rng: &mut Pcg64Mcg,
) -> Result<(FruitWorld, Vec<f32>, Vec<f32>), EnvError> {
    let here = episode_world(world, config, rng);
    let k = here.fruit_type_count();
    let (low, high) = (config.weights.low, config.weights.high);
    let w: Vec<f32> = (0..k).map(|_| low + (high - low) * rng.random::<f32>()).collect();
    let mut env = FruitWorld::new(&here, &Task::new(name, w.clone(), w.clone(), k)?)?;
    let mut obs = vec![0.0; env.observation_len()];
    env.reset(Some(rng.random()), &mut obs)?;
    Ok((env, obs, w))
}

/// Distils a robot for any preference in `world` (or in the worlds of
/// `config.worlds`, around `world`'s rewards), every draw from `seed`;
/// `progress` hears of each round, with the robot's % of the oracle on
/// `config.eval_profiles` held-out profiles in `world` when asked for.
/// `config_toml` is the config it is recorded as made from.
pub fn distill(
    world: &WorldConfig,
    config: &DistillConfig,
    seed: u64,
    config_toml: String,
    mut progress: impl FnMut(&RoundReport),
) -> Result<(SetRobot, Vec<RoundReport>), EnvError> {
    config.weights.check()?;
    let start = std::time::Instant::now();
    let net = SetNet::new(set_shape(config), Stream::DistillNetwork.seed(seed));
    let mut robot = untrained_robot(world, config, net, "distill", seed, config_toml);
    let adam = OptimizerConfig::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 };
    let mut optimizer = Optimizer::new(adam, robot.net.params.len());
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::DistillEpisodes.seed(seed));
    // Who labels a state: the oracle, or the beam where it cannot plan.
    let teacher = Planner::OracleElseBeam(config.beam_width);
    let mut data: Vec<Labelled> = Vec::new();
    let mut entities = Entities::default();
    let mut cache = SetCache::default();
    let mut context = Vec::new();
    let mut reports = Vec::new();
    for round in 0..config.rounds {
        let beta = config.beta_decay.powi(round as i32);
        let mut collected = 0;
        let labelling = std::time::Instant::now();
        while collected < config.states_per_round {
            let (mut env, mut obs, w) = any_preference_episode(world, config, "distill", &mut rng)?;
            loop {
                robot.view.encode(&env, &w, &mut entities);
                fill_context(&entities, &mut context);
                let label = label(&robot.net, &env, &w, teacher)?;
                let choice = if rng.random::<f64>() < beta {
                    label
                } else {
                    greedy_action(&robot.net.forward(&entities.fruits, &context, &mut cache).0)
                };
                let action = action_of(&robot.net, &entities, choice);
                data.push(Labelled {
                    fruits: entities.fruits.clone(),
                    context: context.clone(),
                    action: label,
                });
                collected += 1;
                if env.step(action, &mut obs)?.done() || collected >= config.states_per_round {
                    break;
                }
            }
        }
        robot.experience = data.len() as u64;
        let label_seconds = labelling.elapsed().as_secs_f64();
        let training = std::time::Instant::now();
        let (loss, agreement) = train(&mut robot.net, &mut optimizer, &data, config, &mut rng);
        let train_seconds = training.elapsed().as_secs_f64();
        let epochs = config.epochs.max(1) as u64;
        let per_fruit = robot.net.shape().entity;
        let per_pass: u64 =
            data.iter().map(|s| robot.net.training_flops(s.fruits.len() / per_fruit)).sum();
        let told_truth = if config.eval_profiles == 0 {
            None
        } else {
            let (profiles, episodes) = (config.eval_profiles, config.eval_episodes);
            let measured = measure_told_truth(
                &robot,
                world,
                config.weights,
                profiles,
                episodes,
                config.beam_width,
                seed,
            )?;
            Some(measured.pooled)
        };
        let report = RoundReport {
            round,
            states: data.len(),
            loss,
            agreement,
            told_truth,
            label_seconds,
            train_seconds,
            state_passes: epochs * data.len() as u64,
            train_flops: epochs * per_pass,
            seconds: start.elapsed().as_secs_f64(),
        };
        progress(&report);
        reports.push(report);
    }
    Ok((robot, reports))
}

/// `config.epochs` passes of minibatch Adam on the cross-entropy of every
/// state kept; the last epoch's mean loss and agreement.
fn train(
    net: &mut SetNet,
    optimizer: &mut Optimizer,
    data: &[Labelled],
    config: &DistillConfig,
    rng: &mut Pcg64Mcg,
) -> (f64, f64) {
    let mut order: Vec<usize> = (0..data.len()).collect();
    let mut grads = vec![0.0f32; net.params.len()];
    let mut cache = SetCache::default();
    let (mut entities, mut counts, mut contexts) = (Vec::new(), Vec::new(), Vec::new());
    let mut d_out = Vec::new();
    let (mut loss, mut agree) = (0.0f64, 0usize);
    for _ in 0..config.epochs.max(1) {
        for i in (1..order.len()).rev() {
            order.swap(i, rng.random_range(0..=i));
        }
        (loss, agree) = (0.0, 0);
        for batch in order.chunks(config.batch.max(1)) {
            entities.clear();
            counts.clear();
            contexts.clear();
            for &i in batch {
                let s = &data[i];
                entities.extend_from_slice(&s.fruits);
                counts.push(s.fruits.len() / net.shape().entity);
                contexts.extend_from_slice(&s.context);
            }
            net.forward_batch(
                SetBatch { entities: &entities, counts: &counts, contexts: &contexts },
                &mut cache,
            );
            let scale = 1.0 / batch.len() as f32;
            d_out.clear();
            for (b, &i) in batch.iter().enumerate() {
                let outputs = cache.outputs(b);
                let choices = &outputs[..outputs.len() - 1];
                let (l, grad) = cross_entropy(choices, data[i].action);
                agree += usize::from(greedy_action(choices) == data[i].action);
                loss += f64::from(l);
                d_out.extend(grad.iter().map(|g| g * scale));
                d_out.push(0.0); // the value head is not trained here
            }
            grads.fill(0.0);
            net.backward(&cache, &d_out, &mut grads);
            optimizer.step(&mut net.params, &grads, config.lr);
        }
    }
    let n = data.len().max(1) as f64;
    (loss / n, agree as f64 / n)
}

#[cfg(test)]
pub(crate) mod tests;
