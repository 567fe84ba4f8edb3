//! The world's configuration: every field of the spec's world table.
//!
//! Defaults are the `paper` configuration of `docs/spec/fruit-picking.md`,
//! so an empty `[world]` table is the paper's world. Unknown fields are
//! rejected (a typo must not silently fall back to a default), and
//! [`WorldConfig::validate`] checks everything serde cannot.

use serde::{Deserialize, Serialize};

use crate::error::EnvError;

/// The largest grid (in cells) a world may have: far beyond any gridworld
/// study, small enough that no configuration can exhaust memory.
pub const MAX_CELLS: usize = 1 << 20;

/// The most fruit types a world may have (type indices are stored in a byte).
pub const MAX_FRUIT_TYPES: usize = 255;

/// A grid cell `(x, y)`: x to the right, y downwards, `(0, 0)` top-left.
/// Written as `[x, y]` in TOML and JSON.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct Cell(pub u32, pub u32);

impl Cell {
    /// The column.
    pub fn x(self) -> u32 {
        self.0
    }
    /// The row.
    pub fn y(self) -> u32 {
        self.1
    }
}

/// Which observation the world writes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ObservationKind {
    /// K+1 planes over the whole grid (robot, then one per fruit type), then
    /// the task descriptor.
    #[default]
    Grid,
    /// A (2W-1) x (2H-1) window centred on the robot (outside/walls, then
    /// one plane per fruit type), then the task descriptor.
    Egocentric,
}

/// The Fruit-Picking world, as the spec's world table defines it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Grid width W in cells (x runs 0..W, to the right). Paper: 8.
    pub width: usize,
    /// Grid height H in cells (y runs 0..H, downwards). Paper: 8.
    pub height: usize,
    /// The K fruit types, in type-index order. Paper: strawberry, apple, blueberry.
    pub fruit_types: Vec<String>,
    /// Fruits of each type placed at every reset. Paper: 3.
    pub fruits_per_type: usize,
    /// The episode is truncated after this many steps. Paper: 50.
    pub max_steps: u32,
    /// Optional basket size: the episode is terminated after this many
    /// picks. Paper: none (leave the field out).
    pub capacity: Option<u32>,
    /// Reward added on every step. Paper: 0.0.
    pub step_reward: f32,
    /// Reward of a pre-training task for the target fruit type. Spec: +1.
    pub target_pick_reward: f32,
    /// Reward of a pre-training task for a fruit of another type than the
    /// target. Spec: -0.1 (the paper says only "a negative reward"; the spec
    /// explains why not -1).
    pub wrong_pick_reward: f32,
    /// Blocked cells, as `[x, y]` pairs. Paper: none.
    pub walls: Vec<Cell>,
    /// `grid` or `egocentric`. Paper: grid.
    pub observation: ObservationKind,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            width: 8,
            height: 8,
            fruit_types: ["strawberry", "apple", "blueberry"].map(String::from).to_vec(),
            fruits_per_type: 3,
            max_steps: 50,
            capacity: None,
            step_reward: 0.0,
            target_pick_reward: 1.0,
            wrong_pick_reward: -0.1,
            walls: Vec::new(),
            observation: ObservationKind::Grid,
        }
    }
}

impl WorldConfig {
    /// The reward of one step: the step reward, plus the picked fruit's
    /// weight `picked` if the step picked one (summed in f32, as the
    /// world's step sums it).
    #[inline]
    pub fn step_reward_with(&self, picked: Option<f32>) -> f32 {
        let mut reward = self.step_reward;
        if let Some(weight) = picked {
            reward += weight;
        }
        reward
    }

    /// The number K of fruit types.
    pub fn fruit_type_count(&self) -> usize {
        self.fruit_types.len()
    }

    /// The fruits an episode begins with: K x fruits_per_type.
    pub fn fruit_total(&self) -> usize {
        self.fruit_type_count() * self.fruits_per_type
    }

    /// The number of cells, W x H.
    pub fn cell_count(&self) -> usize {
        self.width.saturating_mul(self.height)
    }

    /// Cells that are not walls (valid only once the config is validated).
    pub fn free_cell_count(&self) -> usize {
        self.cell_count() - self.walls.len()
    }

    /// Checks everything the type system cannot: sizes, counts, duplicate
    /// walls, finite rewards, room for every fruit.
    pub fn validate(&self) -> Result<(), EnvError> {
        if self.width == 0 || self.height == 0 {
            return Err(EnvError::EmptyGrid { width: self.width, height: self.height });
        }
        let cells = self.cell_count();
        if cells > MAX_CELLS {
            return Err(EnvError::GridTooLarge { cells, limit: MAX_CELLS });
        }
        let k = self.fruit_types.len();
        if k == 0 {
            return Err(EnvError::NoFruitTypes);
        }
        if k > MAX_FRUIT_TYPES {
            return Err(EnvError::TooManyFruitTypes { count: k, limit: MAX_FRUIT_TYPES });
        }
        for (index, name) in self.fruit_types.iter().enumerate() {
            if name.trim().is_empty() {
                return Err(EnvError::EmptyFruitName { index });
            }
            if self.fruit_types[..index].contains(name) {
                return Err(EnvError::DuplicateFruitType { name: name.clone() });
            }
        }
        if self.fruits_per_type == 0 {
            return Err(EnvError::NoFruits);
        }
        if self.max_steps == 0 {
            return Err(EnvError::ZeroMaxSteps);
        }
        if self.capacity == Some(0) {
            return Err(EnvError::ZeroCapacity);
        }
        for (field, value) in [
            ("world.step_reward", self.step_reward),
            ("world.target_pick_reward", self.target_pick_reward),
            ("world.wrong_pick_reward", self.wrong_pick_reward),
        ] {
            if !value.is_finite() {
                return Err(EnvError::NonFiniteNumber { field: field.into(), value });
            }
        }
        let mut seen = vec![usize::MAX; cells];
        for (index, &Cell(x, y)) in self.walls.iter().enumerate() {
            if x as usize >= self.width || y as usize >= self.height {
                return Err(EnvError::OutsideGrid {
                    what: format!("world.walls[{index}]"),
                    x,
                    y,
                    width: self.width,
                    height: self.height,
                });
            }
            let cell = y as usize * self.width + x as usize;
            if seen[cell] != usize::MAX {
                return Err(EnvError::DuplicateWall { x, y, first: seen[cell], second: index });
            }
            seen[cell] = index;
        }
        let fruits = k.saturating_mul(self.fruits_per_type);
        let free_cells = cells - self.walls.len();
        if fruits >= free_cells {
            return Err(EnvError::TooManyFruits {
                fruits,
                types: k,
                per_type: self.fruits_per_type,
                free_cells,
            });
        }
        Ok(())
    }

    /// The length of the observation this world writes.
    pub fn observation_len(&self) -> usize {
        let k = self.fruit_type_count();
        match self.observation {
            ObservationKind::Grid => (k + 1) * self.cell_count() + k,
            ObservationKind::Egocentric => {
                (k + 1) * (2 * self.width - 1) * (2 * self.height - 1) + k
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_defaults_are_valid() {
        WorldConfig::default().validate().unwrap();
        assert_eq!(WorldConfig::default().observation_len(), 4 * 64 + 3);
    }

    #[test]
    fn each_mistake_has_its_error() {
        let base = WorldConfig::default();
        let cases: Vec<(WorldConfig, &str)> = vec![
            (WorldConfig { width: 0, ..base.clone() }, "world.width"),
            (WorldConfig { fruit_types: vec![], ..base.clone() }, "world.fruit_types is empty"),
            (WorldConfig { fruit_types: vec!["a".into(), "a".into()], ..base.clone() }, "twice"),
            (WorldConfig { fruits_per_type: 0, ..base.clone() }, "fruits_per_type is 0"),
            (WorldConfig { fruits_per_type: 22, ..base.clone() }, "free cells"),
            (WorldConfig { max_steps: 0, ..base.clone() }, "max_steps"),
            (WorldConfig { capacity: Some(0), ..base.clone() }, "capacity"),
            (WorldConfig { step_reward: f32::NAN, ..base.clone() }, "world.step_reward"),
            (WorldConfig { walls: vec![Cell(8, 0)], ..base.clone() }, "outside"),
            (WorldConfig { walls: vec![Cell(1, 1), Cell(1, 1)], ..base.clone() }, "twice"),
            (WorldConfig { width: 4096, height: 4096, ..base.clone() }, "more than"),
        ];
        for (config, needle) in cases {
            let message = config.validate().unwrap_err().to_string();
            assert!(message.contains(needle), "{message:?} should mention {needle:?}");
        }
    }

    #[test]
    fn exactly_full_is_rejected_one_less_is_fine() {
        // 2x2 grid: 4 cells, 1 for the robot, so 3 fruits fit and 4 do not.
        let fits = WorldConfig {
            width: 2,
            height: 2,
            fruit_types: vec!["a".into(), "b".into(), "c".into()],
            fruits_per_type: 1,
            ..WorldConfig::default()
        };
        fits.validate().unwrap();
        let walled = WorldConfig { walls: vec![Cell(0, 0)], ..fits };
        assert!(matches!(walled.validate(), Err(EnvError::TooManyFruits { .. })));
    }
}
