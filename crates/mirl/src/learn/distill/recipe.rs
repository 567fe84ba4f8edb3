//! The distillation's recipe, `[distill]`: its rounds, the planner's
//! share, the network, and the worlds it trains in (`WorldRange`: a
//! curriculum of sizes, walls and fruit), each field checked.

use mirl_env::entities::EntityView;
use mirl_env::{WeightRange, WorldConfig};
use rand::RngExt;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, not_empty, positive, probability};
use crate::robot::set_robot::TrainedOn;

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
