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

use mirl_env::entities::{EPISODE_FEATURES, Entities, EntityView};
use mirl_env::planner::{Planner, next_action, next_target};
use mirl_env::{Env, EnvError, FruitWorld, Task, WeightRange, WorldConfig};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, not_empty, positive, probability};

use crate::base::streams::Stream;
use crate::nn::sets::{SetBatch, SetCache, SetHead, SetNet, SetShape, cross_entropy};
use crate::nn::{Optimizer, OptimizerConfig};
use crate::robot::policy::greedy_action;
use crate::robot::set_robot::{ActScratch, SetRobot, TrainedOn, action_of, fill_context};

/// The `[distill]` section: how `mirl pretrain --recipe distill` makes a
/// robot for any preference.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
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
    /// Adam's learning rate. In the large world, seeds 0-2, 3e-4 beat
    /// 1e-3 on every seed (pooled 97.4, 98.3, 96.9 % of the oracle against
    /// 97.2, 98.0, 96.1; the mean over profiles 98.3, 98.4, 97.1 against
    /// 98.0, 97.9, 95.2), as did 3e-4 with 8 epochs (97.2, 97.4, 97.6)
    /// at 1.6 times the time.
    pub lr: f32,
    /// The chance a round's episode follows the planner at a step:
    /// `beta_decay^round`.
    pub beta_decay: f64,
    /// φ's widths (the per-fruit network; the last is the pooled size).
    pub phi: Vec<usize>,
    /// ρ's hidden widths.
    pub rho: Vec<usize>,
    /// What the network outputs: `targets`, a score per fruit (it learns
    /// the planner's next fruit, and steps toward it), or `actions`, five
    /// logits (it learns the planner's action).
    pub head: HeadKind,
    /// ψ's hidden widths (the per-fruit scorer of `targets`).
    pub psi: Vec<usize>,
    /// Pool the entities by sum and maximum (else by sum alone). Side by
    /// side on seed 0, with the `actions` head, the maximum helped in the
    /// paper's world (98.3 % of the oracle pooled against 95.3 %) and not
    /// in the larger one (91.8 against 92.8) or zero-shot (76.2 against
    /// 80.3), so the sum is the default.
    pub max_pool: bool,
    /// The walls view reaches this many cells each way from the robot.
    pub wall_radius: u32,
    /// Each fruit also reads what the liked fruits near it are worth
    /// ([`mirl_env::entities::NEIGHBOUR_FEATURES`] more numbers a fruit):
    /// the clusters that an order of picks, not one fruit, is worth. Side
    /// by side (8 rounds, `mirl eval`, 50 profiles, pooled): the large
    /// world's seeds 0-4 97.8, 97.9, 98.0, 97.8, 98.2 % against 97.4,
    /// 97.5, 96.8, 97.6, 97.3 without; the paper's seeds 0-2 99.9, 100.0,
    /// 99.6 against 99.6, 97.8, 99.1; past the oracle's reach 98.1 % of
    /// the better heuristic against 96.0. So it is the default.
    pub neighbours: bool,
    /// The beam's width where the oracle cannot plan.
    pub beam_width: usize,
    /// Held-out profiles `mirl pretrain` measures the robot on after each
    /// round (told the truth, against the oracle; 0: none).
    pub eval_profiles: usize,
    /// Episodes per profile of that measurement.
    pub eval_episodes: usize,
    /// A curriculum: a new world drawn from these ranges each episode, so
    /// that one robot serves them all (none: the config's `[world]` alone).
    pub worlds: Option<WorldRange>,
}

/// Ranges a world is drawn from: its side (square), fruit types, fruits a
/// type, wall segments and steps (per cell of its side), each uniform in
/// its range; the rest (rewards, basket) is the config's `[world]`'s.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WorldRange {
    /// Cells a side, `[low, high]`.
    pub size: [usize; 2],
    /// Fruit types.
    pub types: [usize; 2],
    /// Fruits of each type.
    pub fruits_per_type: [usize; 2],
    /// Straight wall segments, each 2 to half the side long.
    pub walls: [usize; 2],
    /// Steps an episode, per cell of the side (the paper's 8x8 world has
    /// 40 steps: 5).
    pub steps_per_side: [f32; 2],
}

impl WorldRange {
    /// Checks the ranges: ordered, and every world they draw valid.
    pub fn validate(&self) -> Result<(), FieldError> {
        for (field, [low, high]) in [
            ("worlds.size", self.size),
            ("worlds.types", self.types),
            ("worlds.fruits_per_type", self.fruits_per_type),
            ("worlds.walls", self.walls),
        ] {
            if low > high || (field != "worlds.walls" && low == 0) {
                return Err(FieldError::new(
                    field,
                    "[low, high] with 1 <= low <= high",
                    [low, high],
                ));
            }
        }
        let [low, high] = self.steps_per_side;
        if !(low.is_finite() && high.is_finite() && 0.0 < low && low <= high) {
            return Err(FieldError::new(
                "worlds.steps_per_side",
                "[low, high] with 0 < low <= high",
                self.steps_per_side,
            ));
        }
        if self.size[0] < 3 || self.size[1] > 32 {
            return Err(FieldError::new("worlds.size", "sides of 3 to 32 cells", self.size));
        }
        // The most fruits, the most wall cells and the robot must fit the
        // smallest world.
        let walls = self.walls[1] * (self.size[0] / 2).max(2);
        let fruits = self.types[1] * self.fruits_per_type[1];
        if fruits + walls + 1 > self.size[0] * self.size[0] {
            return Err(FieldError::new(
                "worlds",
                "room in the smallest world for the most fruits, walls and the robot",
                format!("{fruits} fruits and up to {walls} wall cells in {0}x{0}", self.size[0]),
            ));
        }
        Ok(())
    }

    /// The worlds it draws, as a robot's file records them.
    pub fn trained_on(&self) -> TrainedOn {
        let steps = |side: usize, per: f32| ((side as f32 * per).round() as u32).max(1);
        TrainedOn {
            width: (self.size[0], self.size[1]),
            height: (self.size[0], self.size[1]),
            types: (self.types[0], self.types[1]),
            fruits_per_type: (self.fruits_per_type[0], self.fruits_per_type[1]),
            max_steps: (
                steps(self.size[0], self.steps_per_side[0]),
                steps(self.size[1], self.steps_per_side[1]),
            ),
            walls: self.walls[1] > 0,
        }
    }

    /// A world drawn by `rng`, `base`'s rewards and basket.
    pub fn draw(&self, base: &WorldConfig, rng: &mut Pcg64Mcg) -> WorldConfig {
        let mut pick = |[low, high]: [usize; 2]| rng.random_range(low..=high);
        let side = pick(self.size);
        let types = pick(self.types);
        let fruits_per_type = pick(self.fruits_per_type);
        let segments = pick(self.walls);
        let [low, high] = self.steps_per_side;
        let per = low + (high - low) * rng.random::<f32>();
        let mut walls: Vec<mirl_env::Cell> = Vec::new();
        for _ in 0..segments {
            let length = rng.random_range(2..=(side / 2).max(2));
            let across = rng.random::<bool>();
            let (x, y) = (rng.random_range(0..side), rng.random_range(0..side));
            for i in 0..length {
                let (cx, cy) = if across { (x + i, y) } else { (x, y + i) };
                let cell = mirl_env::Cell(cx as u32, cy as u32);
                if cx < side && cy < side && !walls.contains(&cell) {
                    walls.push(cell);
                }
            }
        }
        WorldConfig {
            width: side,
            height: side,
            fruit_types: (0..types).map(|t| format!("type-{t}")).collect(),
            fruits_per_type,
            max_steps: ((side as f32 * per).round() as u32).max(1),
            walls,
            ..base.clone()
        }
    }
}

/// What a distilled network outputs (see [`DistillConfig::head`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HeadKind {
    /// Five action logits.
    Actions,
    /// A score per fruit and one for none.
    Targets,
}

impl Default for DistillConfig {
    fn default() -> Self {
        Self {
            weights: WeightRange::default(),
            rounds: 8,
            states_per_round: 20_000,
            epochs: 5,
            batch: 128,
            lr: 3e-4,
            beta_decay: 0.5,
            phi: vec![64, 64],
            rho: vec![128],
            head: HeadKind::Targets,
            psi: vec![64],
            max_pool: false,
            wall_radius: EntityView::default().wall_radius,
            neighbours: true,
            beam_width: 64,
            eval_profiles: 20,
            eval_episodes: 10,
            worlds: None,
        }
    }
}

impl DistillConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), FieldError> {
        if self.weights.check().is_err() {
            return Err(FieldError::new(
                "weights",
                "must have finite bounds, low <= high",
                self.weights,
            ));
        }
        for (field, value) in [
            ("rounds", self.rounds),
            ("states_per_round", self.states_per_round),
            ("epochs", self.epochs),
            ("batch", self.batch),
            ("beam_width", self.beam_width),
        ] {
            at_least_one(field, value as u64)?;
        }
        if self.eval_profiles > 0 {
            at_least_one("eval_episodes", self.eval_episodes as u64)?;
        }
        positive("lr", self.lr)?;
        probability("beta_decay", self.beta_decay)?;
        for (field, widths) in [("phi", &self.phi), ("rho", &self.rho), ("psi", &self.psi)] {
            if widths.len() > 8 || widths.contains(&0) || widths.iter().any(|&w| w > 4096) {
                return Err(FieldError::new(
                    field,
                    "at most 8 layers, each 1 to 4096 wide",
                    widths,
                ));
            }
        }
        not_empty("phi", &self.phi)?;
        if let Some(worlds) = &self.worlds {
            worlds.validate()?;
        }
        if self.wall_radius > 8 {
            return Err(FieldError::new("wall_radius", "at most 8 cells", self.wall_radius));
        }
        Ok(())
    }

    /// The walls view.
    pub fn view(&self) -> EntityView {
        EntityView { wall_radius: self.wall_radius, neighbours: self.neighbours }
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

/// The robot's return told each of `profiles`' true weights, over `episodes`
/// layouts each (from `seed`), against the oracle's (or the beam's past the
/// oracle's reach) on the same layouts: (Σ returns / Σ reference, in %;
/// the per-profile % in order).
pub fn told_truth(
    robot: &SetRobot,
    world: &WorldConfig,
    profiles: &[Vec<f32>],
    episodes: usize,
    beam_width: usize,
    seed: u64,
) -> Result<(f64, Vec<f64>), EnvError> {
    let (mut earned_all, mut best_all) = (0.0, 0.0);
    let mut per_profile = Vec::new();
    for (p, w) in profiles.iter().enumerate() {
        let seed = Stream::DistillEval { profile: p }.seed(seed);
        let (earned, best) = told_scored(robot, world, w, w, episodes, beam_width, seed)?;
        per_profile.push(if best > 0.0 { 100.0 * earned / best } else { f64::NAN });
        earned_all += earned;
        best_all += best;
    }
    Ok((100.0 * earned_all / best_all, per_profile))
}

/// `robot` told `told`, over `episodes` episodes of `world` (the first
/// laid out from `seed`, then on in turn), scored under `weights`: its
/// total return, and the oracle's (past its reach, the beam search's) for
/// `weights` on the same layouts. Told the truth, `told` is `weights`; a
/// personalised robot is told what it inferred.
pub fn told_scored(
    robot: &SetRobot,
    world: &WorldConfig,
    told: &[f32],
    weights: &[f32],
    episodes: usize,
    beam_width: usize,
    seed: u64,
) -> Result<(f64, f64), EnvError> {
    let k = world.fruit_type_count();
    let mut scratch = ActScratch::default();
    let mut env = FruitWorld::new(world, &Task::new("told", weights.to_vec(), told.to_vec(), k)?)?;
    let mut obs = vec![0.0; env.observation_len()];
    let (mut earned, mut best) = (0.0, 0.0);
    for e in 0..episodes {
        env.reset((e == 0).then_some(seed), &mut obs)?;
        let layout = env.layout();
        best += Planner::OracleElseBeam(beam_width).plan(world, weights, &layout)?.value;
        loop {
            let action = robot.act(&env, told, &mut scratch);
            let step = env.step(action, &mut obs)?;
            earned += f64::from(step.reward);
            if step.done() {
                break;
            }
        }
    }
    Ok((earned, best))
}

/// A robot's % of the oracle told the truth, over held-out profiles.
#[derive(Debug, Clone, Serialize)]
pub struct TruthSummary {
    /// The profiles measured (those with a weight above 0: a person who
    /// likes nothing has no oracle return to be a share of).
    pub profiles: usize,
    /// Episodes a profile.
    pub episodes: usize,
    /// Σ returns over Σ the oracle's, in %.
    pub pooled: f64,
    /// The median profile's %.
    pub median: f64,
    /// The mean of the profiles' %.
    pub mean: f64,
    /// The lowest profile's %.
    pub lowest: f64,
}

/// [`told_truth`] over `profiles` held-out profiles of `world`'s types
/// (drawn from `seed`'s own stream, each weight in `weights`), summarised.
pub fn measure_told_truth(
    robot: &SetRobot,
    world: &WorldConfig,
    weights: WeightRange,
    profiles: usize,
    episodes: usize,
    beam_width: usize,
    seed: u64,
) -> Result<TruthSummary, EnvError> {
    let drawn: Vec<Vec<f32>> =
        crate::people::profiles::held_out(weights, world.fruit_type_count(), profiles, seed)
            .into_iter()
            .filter(|w| w.iter().any(|&v| v > 0.0))
            .collect();
    let (pooled, per) = told_truth(robot, world, &drawn, episodes, beam_width, seed)?;
    let measured: Vec<f64> = per.into_iter().filter(|v| v.is_finite()).collect();
    let n = measured.len();
    Ok(TruthSummary {
        profiles: n,
        episodes,
        pooled,
        median: crate::base::metrics::quantile(&measured, 0.5),
        mean: measured.iter().sum::<f64>() / n.max(1) as f64,
        lowest: measured.iter().copied().reduce(f64::min).unwrap_or(f64::NAN),
    })
}

/// The rounds as CSV: `round,states,loss,agreement,told_truth,seconds,
/// label_seconds,train_seconds,state_passes,train_gflop`.
pub fn rounds_csv(reports: &[RoundReport]) -> String {
    let mut out = String::from(
        "round,states,loss,agreement,told_truth,seconds,label_seconds,train_seconds,state_passes,train_gflop\n",
    );
    for r in reports {
        let told = r.told_truth.map_or(String::new(), |t| format!("{t:.3}"));
        out.push_str(&format!(
            "{},{},{:.5},{:.5},{told},{:.2},{:.2},{:.2},{},{:.1}\n",
            r.round,
            r.states,
            r.loss,
            r.agreement,
            r.seconds,
            r.label_seconds,
            r.train_seconds,
            r.state_passes,
            r.train_flops as f64 / 1e9
        ));
    }
    out
}

/// What a distillation's rounds computed, in all: labelled states per
/// second of labelling, state passes per second of training, and the
/// training's operations per second (GFLOP/s of the matrix products).
#[derive(Debug, Clone, Serialize)]
pub struct DistillSpeed {
    /// States labelled.
    pub states: u64,
    /// Seconds labelling them (playing, encoding, the planner).
    pub label_seconds: f64,
    /// Labelled states a second.
    pub states_per_second: f64,
    /// Seconds training.
    pub train_seconds: f64,
    /// States through the network a second in training.
    pub passes_per_second: f64,
    /// GFLOP/s of the training's matrix products.
    pub train_gflops: f64,
}

impl DistillSpeed {
    /// The totals of `reports`.
    pub fn of(reports: &[RoundReport]) -> Self {
        let label_seconds: f64 = reports.iter().map(|r| r.label_seconds).sum();
        let train_seconds: f64 = reports.iter().map(|r| r.train_seconds).sum();
        let states = reports.last().map_or(0, |r| r.states as u64);
        let passes: u64 = reports.iter().map(|r| r.state_passes).sum();
        let flops: u64 = reports.iter().map(|r| r.train_flops).sum();
        Self {
            states,
            label_seconds,
            states_per_second: states as f64 / label_seconds.max(1e-9),
            train_seconds,
            passes_per_second: passes as f64 / train_seconds.max(1e-9),
            train_gflops: flops as f64 / 1e9 / train_seconds.max(1e-9),
        }
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::robot::set_robot::Rollout;

    /// A 5x5 world and a small network and budget (under a second).
    pub(crate) fn small() -> (WorldConfig, DistillConfig) {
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
            psi: vec![32],
            eval_profiles: 4,
            eval_episodes: 4,
            ..DistillConfig::default()
        };
        (world, config)
    }

    #[test]
    fn a_distilled_robot_acts_for_the_preference_it_is_told() {
        // A small world and budget: under a second.
        let (world, config) = small();
        let (robot, reports) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
        assert_eq!(reports.len(), 3);
        assert!(reports.windows(2).all(|r| r[1].states > r[0].states));
        assert!(reports.iter().all(|r| r.told_truth.is_some()), "each round is measured");
        assert!(reports[2].agreement > 0.6, "{reports:?}");
        let profiles = crate::people::profiles::held_out(WeightRange::default(), 3, 12, 5)
            .into_iter()
            .filter(|w| w.iter().any(|&v| v > 0.0))
            .collect::<Vec<_>>();
        let (trained, _) = told_truth(&robot, &world, &profiles, 10, 16, 2).unwrap();
        let untrained = SetRobot { net: SetNet::new(set_shape(&config), 99), ..robot.clone() };
        let (random, _) = told_truth(&untrained, &world, &profiles, 10, 16, 2).unwrap();
        // 9,000 states: near the planner already (the paper's world gets
        // 99 % in a minute), far above an untrained robot.
        assert!(
            trained > 60.0 && trained > random + 30.0,
            "distilled {trained} %, untrained {random} %"
        );
        // Same seed, same robot.
        let (again, _) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
        assert_eq!(again.net.params, robot.net.params);
        assert_eq!(robot.trained_on, TrainedOn::world(&world));
        // Acting with a rollout: act() is then act_rolling_out(), at least
        // as good here, and a file keeps no such choice.
        let rolling = SetRobot { rollout: Some(Rollout { top: 3, width: 1 }), ..robot.clone() };
        let (searched, _) = told_truth(&rolling, &world, &profiles, 10, 16, 2).unwrap();
        assert!(searched + 0.5 >= trained, "rollout {searched} % against {trained} % alone");
        let mut env = FruitWorld::new(
            &world,
            &Task::new("t", vec![1.0, -0.5, 0.3], vec![0.0; 3], 3).unwrap(),
        )
        .unwrap();
        let mut obs = vec![0.0; env.observation_len()];
        let (mut alone, mut scratch) = (0, ActScratch::default());
        for e in 0..20 {
            env.reset(Some(e), &mut obs).unwrap();
            let told = [1.0, -0.5, 0.3];
            let a = rolling.act(&env, &told, &mut scratch);
            assert_eq!(a, rolling.act_rolling_out(&env, &told, 3, 1, &mut scratch).unwrap());
            alone += usize::from(a != robot.act(&env, &told, &mut scratch));
        }
        assert!(alone > 0, "in 20 first states the rollout chose otherwise at least once");
        let path =
            std::env::temp_dir().join(format!("mirl-rollout-{}.safetensors", std::process::id()));
        rolling.save(&path).unwrap();
        assert_eq!(SetRobot::load(&path).unwrap().rollout, None);
        std::fs::remove_file(&path).unwrap();
    }

    #[test]
    fn a_bad_distill_section_names_its_field() {
        let bad = |config: DistillConfig| config.validate().unwrap_err().to_string();
        let base = DistillConfig::default();
        assert!(bad(DistillConfig { phi: vec![64, 0], ..base.clone() }).contains("phi"));
        assert!(
            bad(DistillConfig { psi: vec![8; 9], ..base.clone() }).contains("at most 8 layers")
        );
        assert!(bad(DistillConfig { rounds: 0, ..base.clone() }).contains("rounds"));
        assert!(bad(DistillConfig { lr: f32::NAN, ..base.clone() }).contains("lr"));
        assert!(bad(DistillConfig { beta_decay: 1.5, ..base.clone() }).contains("beta_decay"));
        let text = "[distill]\nrounds = 2\nhead = \"actions\"\n";
        let config = crate::Config::from_toml(text, std::path::Path::new("t.toml")).unwrap();
        assert_eq!((config.distill.rounds, config.distill.head), (2, HeadKind::Actions));
        let typo = "[distill]\nround = 2\n";
        assert!(crate::Config::from_toml(typo, std::path::Path::new("t.toml")).is_err());
        base.validate().unwrap();
    }

    #[test]
    fn a_curriculum_draws_valid_worlds_in_its_ranges_and_records_them() {
        let range = WorldRange {
            size: [5, 9],
            types: [2, 5],
            fruits_per_type: [1, 3],
            walls: [0, 3],
            steps_per_side: [3.0, 5.0],
        };
        range.validate().unwrap();
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let base = WorldConfig::default();
        let (mut sides, mut types, mut walled) = (Vec::new(), Vec::new(), 0);
        for _ in 0..300 {
            let world = range.draw(&base, &mut rng);
            world.validate().unwrap();
            assert!(range.trained_on().outside(&world).is_empty(), "{world:?}");
            sides.push(world.width);
            types.push(world.fruit_type_count());
            walled += usize::from(!world.walls.is_empty());
        }
        // Every end of each range is drawn.
        for (values, [low, high]) in [(sides, range.size), (types, range.types)] {
            assert!(values.contains(&low) && values.contains(&high));
        }
        assert!(walled > 100 && walled < 300, "{walled} of 300 with walls");
        // A world past a range is named with it.
        let big = WorldConfig { width: 16, height: 16, max_steps: 40, ..base };
        let outside = range.trained_on().outside(&big);
        assert_eq!(outside, ["width 16 (trained on 5 to 9)", "height 16 (trained on 5 to 9)"]);
        // Ranges a world cannot hold are refused.
        let crowded = WorldRange { size: [3, 4], types: [4, 5], ..range };
        assert!(crowded.validate().is_err());
        let backwards = WorldRange { types: [5, 2], ..range };
        assert!(backwards.validate().unwrap_err().to_string().contains("worlds.types"));
    }

    #[test]
    fn a_robot_file_reads_back_the_same_robot_and_refuses_what_is_not_one() {
        let (world, config) = small();
        let config = DistillConfig { rounds: 1, states_per_round: 500, ..config };
        let (robot, _) = distill(&world, &config, 4, "[world]\n".into(), |_| {}).unwrap();
        let dir = std::env::temp_dir().join(format!("mirl-set-robot-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("robot.safetensors");
        robot.save(&path).unwrap();
        let back = SetRobot::load(&path).unwrap();
        assert_eq!(back.net.params, robot.net.params);
        assert_eq!(back.net.shape(), robot.net.shape());
        assert_eq!((back.trained_on, back.view), (robot.trained_on, robot.view));
        assert_eq!((back.seed, back.experience), (4, 500));
        assert_eq!(back.config_toml, "[world]\n");
        // The same robot, the same bytes.
        assert_eq!(robot.to_bytes(&path).unwrap(), std::fs::read(&path).unwrap());
        assert_eq!(
            crate::robot::checkpoint::format_of(&path).unwrap(),
            crate::robot::set_robot::FORMAT_NAME
        );
        // A network robot's reader names what the file is.
        let err = crate::robot::checkpoint::read(&path).unwrap_err().to_string();
        assert!(err.contains("set robot") && err.contains("mirl eval"), "{err}");
        // A truncated file is refused, not read.
        let bytes = std::fs::read(&path).unwrap();
        std::fs::write(&path, &bytes[..bytes.len() / 2]).unwrap();
        let err = SetRobot::load(&path).unwrap_err().to_string();
        assert!(err.contains("truncated or corrupted"), "{err}");
        // Sizes past what mirl makes are refused before they are allocated.
        let shape = SetShape { phi: vec![5000], ..robot.net.shape().clone() };
        let wide = SetRobot { net: SetNet::new(shape, 0), ..robot.clone() };
        wide.save(&path).unwrap();
        let err = SetRobot::load(&path).unwrap_err().to_string();
        assert!(err.contains("1 to 4096 a layer"), "{err}");
        // Another walls view than its network's is refused.
        let other = SetRobot { view: EntityView { wall_radius: 1, ..robot.view }, ..robot };
        other.save(&path).unwrap();
        let err = SetRobot::load(&path).unwrap_err().to_string();
        assert!(err.contains("the context's numbers"), "{err}");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_robot_reading_neighbours_learns_keeps_them_in_its_file_and_repeats() {
        let (world, config) = small();
        let config = DistillConfig { neighbours: true, ..config };
        let (robot, reports) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
        assert_eq!(robot.net.shape().entity, robot.view.fruit_features());
        assert!(robot.view.neighbours);
        assert!(reports[2].agreement > 0.6, "{reports:?}");
        let (again, _) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
        assert_eq!(again.net.params, robot.net.params);
        let dir = std::env::temp_dir().join(format!("mirl-set-neighbours-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("robot.safetensors");
        robot.save(&path).unwrap();
        let back = SetRobot::load(&path).unwrap();
        assert_eq!((back.view, back.net.params.clone()), (robot.view, robot.net.params.clone()));
        // A value that is neither true nor false is named as such.
        let bytes = std::fs::read(&path).unwrap();
        let at = bytes.windows(19).position(|w| w == b"\"neighbours\":\"true\"").unwrap();
        let mut bad = bytes.clone();
        bad[at + 14..at + 18].copy_from_slice(b"yes!");
        std::fs::write(&path, &bad).unwrap();
        let err = SetRobot::load(&path).unwrap_err().to_string();
        assert!(err.contains("neighbours") && err.contains("not true or false"), "{err}");
        // A file that says it reads plain fruits, of a network that reads
        // neighbours, is refused by name.
        let plain = SetRobot { view: EntityView { neighbours: false, ..robot.view }, ..robot };
        plain.save(&path).unwrap();
        let err = SetRobot::load(&path).unwrap_err().to_string();
        assert!(err.contains("the numbers per fruit"), "{err}");
        // A robot without neighbours writes no key for them: its file is
        // what builds before them wrote, and read.
        let config =
            DistillConfig { neighbours: false, rounds: 1, states_per_round: 200, ..config };
        let (plain, _) = distill(&world, &config, 1, String::new(), |_| {}).unwrap();
        plain.save(&path).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert!(!bytes.windows(10).any(|w| w == b"neighbours"));
        assert!(!SetRobot::load(&path).unwrap().view.neighbours);
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
