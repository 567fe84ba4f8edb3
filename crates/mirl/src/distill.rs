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

use mirl_env::entities::{EPISODE_FEATURES, Entities, EntityView, FRUIT_FEATURES};
use mirl_env::planner::{Planner, next_action, next_target};
use mirl_env::{Env, EnvError, FruitWorld, Task, WeightRange, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::Serialize;

use crate::nn::sets::{SetBatch, SetCache, SetHead, SetNet, SetShape, cross_entropy};
use crate::nn::{Optimizer, OptimizerConfig};
use crate::streams::Stream;

/// How a robot is distilled.
#[derive(Debug, Clone, PartialEq)]
pub struct DistillConfig {
    /// The preferences drawn per episode (each type's weight uniform in it).
    pub weights: WeightRange,
    /// DAgger rounds (round 0 follows the planner throughout).
    pub rounds: usize,
    /// Labelled states collected per round.
    pub states_per_round: usize,
    /// Passes over every state kept, after each round.
    pub epochs: usize,
    /// States per gradient step.
    pub batch: usize,
    /// Adam's learning rate.
    pub lr: f32,
    /// The chance a round's episode follows the planner at a step:
    /// `beta_decay^round`.
    pub beta_decay: f64,
    /// φ's widths (the per-fruit network; the last is the pooled size).
    pub phi: Vec<usize>,
    /// ρ's hidden widths.
    pub rho: Vec<usize>,
    /// The walls view around the robot.
    pub view: EntityView,
    /// The beam's width where the oracle cannot plan.
    pub beam_width: usize,
    /// Pool the entities by sum and maximum (else by sum alone). Side by
    /// side on seed 0 the maximum helped in the paper's world (98.3 % of
    /// the oracle pooled against 95.3 %) and not in the larger one (91.8
    /// against 92.8) or zero-shot (76.2 against 80.3), so the sum stays
    /// the default until more seeds say otherwise.
    pub max_pool: bool,
    /// What the network outputs: action logits (it learns the planner's
    /// action), or a score per fruit (it learns the planner's next fruit,
    /// and steps toward it).
    pub head: SetHead,
}

impl Default for DistillConfig {
    fn default() -> Self {
        Self {
            weights: WeightRange::default(),
            rounds: 4,
            states_per_round: 20_000,
            epochs: 3,
            batch: 128,
            lr: 1e-3,
            beta_decay: 0.5,
            phi: vec![64, 64],
            rho: vec![128],
            view: EntityView::default(),
            beam_width: 64,
            max_pool: false,
            head: SetHead::Targets { psi: vec![64] },
        }
    }
}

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
    /// Seconds since the start.
    pub seconds: f64,
}

/// The network's input for a world: entities and the context (walls view
/// then the episode's numbers).
fn shape(config: &DistillConfig) -> SetShape {
    SetShape {
        entity: FRUIT_FEATURES,
        context: config.view.wall_cells() + EPISODE_FEATURES,
        phi: config.phi.clone(),
        rho: config.rho.clone(),
        actions: mirl_env::Action::COUNT,
        max_pool: config.max_pool,
        head: config.head.clone(),
    }
}

/// The network's context for the state `entities` describes: the walls
/// view, then the episode's numbers.
fn context(entities: &Entities) -> Vec<f32> {
    let mut context = entities.walls.clone();
    context.extend_from_slice(&entities.episode);
    context
}

/// The index of the largest logit.
fn most_likely(logits: &[f32]) -> usize {
    (0..logits.len()).max_by(|&a, &b| logits[a].total_cmp(&logits[b])).unwrap_or(0)
}

/// The most likely action of `net` in the state `entities` describes: its
/// largest logit, or a step toward the fruit of the largest score.
pub fn greedy_action(net: &SetNet, entities: &Entities, cache: &mut SetCache) -> usize {
    let outputs = net.forward(&entities.fruits, &context(entities), cache).0;
    action_of(net, entities, most_likely(&outputs))
}

/// The action that output `choice` of `net` stands for in `entities`' state.
fn action_of(net: &SetNet, entities: &Entities, choice: usize) -> usize {
    match net.shape().head {
        SetHead::Actions => choice,
        SetHead::Targets { .. } => entities.moves.get(choice).copied().unwrap_or(entities.idle),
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

/// Distils a robot for any preference in `world`, every draw from `seed`;
/// `progress` hears of each round.
pub fn distill(
    world: &WorldConfig,
    config: &DistillConfig,
    seed: u64,
    mut progress: impl FnMut(&RoundReport),
) -> Result<(SetNet, Vec<RoundReport>), EnvError> {
    config.weights.check()?;
    let start = std::time::Instant::now();
    let k = world.fruit_type_count();
    let mut net = SetNet::new(shape(config), Stream::DistillNetwork.seed(seed));
    let adam = OptimizerConfig::Adam { beta1: 0.9, beta2: 0.999, eps: 1e-8 };
    let mut optimizer = Optimizer::new(adam, net.params.len());
    let mut rng = Pcg64Mcg::seed_from_u64(Stream::DistillEpisodes.seed(seed));
    // Who labels a state: the oracle, or the beam where it cannot plan.
    let teacher = Planner::OracleElseBeam(config.beam_width);
    let task = Task::new("distill", vec![1.0; k], vec![0.0; k], k)?;
    let mut env = FruitWorld::new(world, &task)?;
    let mut obs = vec![0.0; env.observation_len()];
    let mut data: Vec<Labelled> = Vec::new();
    let mut entities = Entities::default();
    let mut cache = SetCache::default();
    let mut reports = Vec::new();
    for round in 0..config.rounds {
        let beta = config.beta_decay.powi(round as i32);
        let mut collected = 0;
        while collected < config.states_per_round {
            let w: Vec<f32> = (0..k)
                .map(|_| {
                    config.weights.low
                        + (config.weights.high - config.weights.low) * rng.random::<f32>()
                })
                .collect();
            env.set_task(&Task::new("distill", w.clone(), w.clone(), k)?)?;
            env.reset(Some(rng.random()), &mut obs)?;
            loop {
                config.view.encode(&env, &w, &mut entities);
                let label = label(&net, &env, &w, teacher)?;
                let context = context(&entities);
                let choice = if rng.random::<f64>() < beta {
                    label
                } else {
                    most_likely(&net.forward(&entities.fruits, &context, &mut cache).0)
                };
                let action = action_of(&net, &entities, choice);
                data.push(Labelled { fruits: entities.fruits.clone(), context, action: label });
                collected += 1;
                if env.step(action, &mut obs)?.done() || collected >= config.states_per_round {
                    break;
                }
            }
        }
        let (loss, agreement) = train(&mut net, &mut optimizer, &data, config, &mut rng);
        let report = RoundReport {
            round,
            states: data.len(),
            loss,
            agreement,
            seconds: start.elapsed().as_secs_f64(),
        };
        progress(&report);
        reports.push(report);
    }
    Ok((net, reports))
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
                counts.push(s.fruits.len() / FRUIT_FEATURES);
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
                agree += usize::from(most_likely(choices) == data[i].action);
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

/// The robot's return told each of `profiles`' true weights, over `episodes`
/// layouts each (from `seed`), against the oracle's (or the beam's past the
/// oracle's reach) on the same layouts: (Σ returns / Σ reference, in %;
/// the per-profile % in order).
pub fn told_truth(
    net: &SetNet,
    world: &WorldConfig,
    view: EntityView,
    profiles: &[Vec<f32>],
    episodes: usize,
    beam_width: usize,
    seed: u64,
) -> Result<(f64, Vec<f64>), EnvError> {
    let k = world.fruit_type_count();
    let mut entities = Entities::default();
    let mut cache = SetCache::default();
    let (mut earned_all, mut best_all) = (0.0, 0.0);
    let mut per_profile = Vec::new();
    for (p, w) in profiles.iter().enumerate() {
        let mut env = FruitWorld::new(world, &Task::new("told", w.clone(), w.clone(), k)?)?;
        let mut obs = vec![0.0; env.observation_len()];
        let (mut earned, mut best) = (0.0, 0.0);
        for e in 0..episodes {
            // The profile's layouts: its stream's first, then on in turn.
            let first = (e == 0).then(|| Stream::DistillEval { profile: p }.seed(seed));
            env.reset(first, &mut obs)?;
            let layout = env.layout();
            best += Planner::OracleElseBeam(beam_width).plan(world, w, &layout)?.value;
            loop {
                view.encode(&env, w, &mut entities);
                let action = greedy_action(net, &entities, &mut cache);
                let step = env.step(action, &mut obs)?;
                earned += f64::from(step.reward);
                if step.done() {
                    break;
                }
            }
        }
        per_profile.push(if best > 0.0 { 100.0 * earned / best } else { f64::NAN });
        earned_all += earned;
        best_all += best;
    }
    Ok((100.0 * earned_all / best_all, per_profile))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_distilled_robot_acts_for_the_preference_it_is_told() {
        // A small world and budget: a few seconds.
        let world = WorldConfig {
            width: 5,
            height: 5,
            fruits_per_type: 2,
            max_steps: 20,
            ..WorldConfig::default()
        };
        let config = DistillConfig {
            rounds: 3,
            states_per_round: 3_000,
            epochs: 4,
            phi: vec![32, 32],
            rho: vec![64],
            ..DistillConfig::default()
        };
        let (net, reports) = distill(&world, &config, 1, |_| {}).unwrap();
        assert_eq!(reports.len(), 3);
        assert!(reports.windows(2).all(|r| r[1].states > r[0].states));
        assert!(reports[2].agreement > 0.6, "{reports:?}");
        let profiles = crate::profiles::held_out(WeightRange::default(), 3, 12, 5)
            .into_iter()
            .filter(|w| w.iter().any(|&v| v > 0.0))
            .collect::<Vec<_>>();
        let (trained, _) = told_truth(&net, &world, config.view, &profiles, 10, 16, 2).unwrap();
        let untrained = SetNet::new(shape(&config), 99);
        let (random, _) =
            told_truth(&untrained, &world, config.view, &profiles, 10, 16, 2).unwrap();
        // Two seconds on 9,000 states: far from the planner yet (the
        // example's minutes get 95 % in the paper's world), far above an
        // untrained robot.
        assert!(
            trained > 20.0 && trained > random + 15.0,
            "distilled {trained} %, untrained {random} %"
        );
        // Same seed, same robot.
        let (again, _) = distill(&world, &config, 1, |_| {}).unwrap();
        assert_eq!(again.params, net.params);
    }
}
