//! The world as a set of entities: an input whose size grows with neither
//! the world nor the number of fruit types (issue 26).
//!
//! The grid and egocentric observations are sized by the world and by K,
//! so a network trained on one world cannot act in another. Here each
//! fruit left is one entity of [`FRUIT_FEATURES`] numbers (where it is
//! from the robot, how far around the walls, whether it can still be
//! reached, what it is worth under the preference the robot is told); a
//! small view of the walls around the robot and a few numbers about the
//! episode (time and basket room left) complete it. A network that pools
//! over the entities (a sum, attention) then serves any world and any
//! number of types.

use crate::planner::Moves;
use crate::world::FruitWorld;

/// Numbers per fruit: x and y offset from the robot (cells, over the
/// world's larger side), the path around the walls (steps, over the
/// episode's length), whether it can be picked before the episode ends,
/// its weight under the told preference, and whether the robot is on it.
pub const FRUIT_FEATURES: usize = 6;

/// Numbers per fruit that [`EntityView::neighbours`] adds: what the other
/// fruits near it are worth (each liked fruit's told weight, halved every
/// [`NEIGHBOUR_HALF_LIVES`] cells it lies from this one, summed). A fruit
/// in a cluster of liked ones is worth going for first, which a sum over
/// the entities cannot tell from each fruit alone.
pub const NEIGHBOUR_FEATURES: usize = 2;

/// The distances (cells, by rows and columns) over which a neighbour's
/// worth halves, one per neighbour feature: close by, and the region.
pub const NEIGHBOUR_HALF_LIVES: [f32; NEIGHBOUR_FEATURES] = [2.0, 6.0];

/// A neighbour's share of its worth `d` cells away, one per half-life:
/// `2^(-d / half)`, from a table computed once for the distances of worlds
/// up to 64 cells a side.
fn neighbour_share(d: u32) -> [f32; NEIGHBOUR_FEATURES] {
    const TABLED: usize = 128;
    static TABLE: std::sync::LazyLock<Vec<[f32; NEIGHBOUR_FEATURES]>> =
        std::sync::LazyLock::new(|| (0..TABLED as u32).map(share_at).collect());
    fn share_at(d: u32) -> [f32; NEIGHBOUR_FEATURES] {
        NEIGHBOUR_HALF_LIVES.map(|half| (-(d as f32) / half).exp2())
    }
    TABLE.get(d as usize).copied().unwrap_or_else(|| share_at(d))
}

/// Numbers about the episode: the share of its steps left, the share of
/// the basket's room left (1 without a basket), and the fruits left over
/// the fruits it began with.
pub const EPISODE_FEATURES: usize = 3;

/// How the entities are read.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct EntityView {
    /// The walls view reaches this many cells each way from the robot
    /// (`(2r + 1)^2` cells: 1 for a wall or past the border, else 0).
    pub wall_radius: u32,
    /// Each fruit also reads what the liked fruits near it are worth
    /// ([`NEIGHBOUR_FEATURES`] more numbers a fruit).
    pub neighbours: bool,
}

impl Default for EntityView {
    fn default() -> Self {
        Self { wall_radius: 2, neighbours: false }
    }
}

/// One state as entities.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Entities {
    /// [`EntityView::fruit_features`] numbers per fruit left, fruit after
    /// fruit (in the world's order).
    pub fruits: Vec<f32>,
    /// Numbers per fruit in `fruits`.
    pub per_fruit: usize,
    /// The walls around the robot, row by row from the top left.
    pub walls: Vec<f32>,
    /// [`EPISODE_FEATURES`] numbers.
    pub episode: Vec<f32>,
    /// Per fruit, the action index that steps toward it (or picks it):
    /// what a robot that chooses a fruit to go for does.
    pub moves: Vec<usize>,
    /// The action index that does nothing (a robot that goes for no fruit).
    pub idle: usize,
}

impl Entities {
    /// The fruits left (entities).
    pub fn fruit_count(&self) -> usize {
        self.fruits.len() / self.per_fruit.max(1)
    }
}

impl EntityView {
    /// Numbers per fruit.
    pub fn fruit_features(&self) -> usize {
        FRUIT_FEATURES + if self.neighbours { NEIGHBOUR_FEATURES } else { 0 }
    }

    /// Cells in the walls view.
    pub fn wall_cells(&self) -> usize {
        let side = 2 * self.wall_radius as usize + 1;
        side * side
    }

    /// `world`'s state now as entities, each fruit weighed by `told` (one
    /// weight per type: what the robot is told the person wants), into
    /// `out` (its buffers reused).
    pub fn encode(&self, world: &FruitWorld, told: &[f32], out: &mut Entities) {
        let config = world.config();
        let agent = world.agent();
        let episode = world.episode();
        let steps_left = config.max_steps.saturating_sub(episode.length);
        let scale = config.width.max(config.height).max(1) as f32;
        let length = config.max_steps.max(1) as f32;
        let moves = Moves::new(world);
        out.fruits.clear();
        out.moves.clear();
        out.per_fruit = self.fruit_features();
        out.idle = moves.idle().index();
        for (cell, kind) in world.fruits() {
            out.moves.push(moves.toward_cell(cell).index());
            let path = moves.path_to(cell);
            let reachable = path != u32::MAX && path.saturating_add(1) <= steps_left;
            out.fruits.extend_from_slice(&[
                (cell.0 as f32 - agent.0 as f32) / scale,
                (cell.1 as f32 - agent.1 as f32) / scale,
                if path == u32::MAX { 2.0 } else { (path as f32 / length).min(2.0) },
                f32::from(u8::from(reachable)),
                told.get(kind).copied().unwrap_or(0.0),
                f32::from(u8::from(cell == agent)),
            ]);
            if self.neighbours {
                let mut near = [0.0f32; NEIGHBOUR_FEATURES];
                for (other, other_kind) in world.fruits() {
                    let worth = told.get(other_kind).copied().unwrap_or(0.0);
                    if other == cell || worth <= 0.0 {
                        continue;
                    }
                    let d = cell.0.abs_diff(other.0) + cell.1.abs_diff(other.1);
                    for (sum, part) in near.iter_mut().zip(neighbour_share(d)) {
                        *sum += worth * part;
                    }
                }
                out.fruits.extend_from_slice(&near);
            }
        }
        out.walls.clear();
        let r = i64::from(self.wall_radius);
        for dy in -r..=r {
            for dx in -r..=r {
                let (x, y) = (i64::from(agent.0) + dx, i64::from(agent.1) + dy);
                let inside =
                    x >= 0 && y >= 0 && x < config.width as i64 && y < config.height as i64;
                let blocked = !inside || world.is_wall(x as u32, y as u32);
                out.walls.push(f32::from(u8::from(blocked)));
            }
        }
        let picked: u32 = episode.picks.iter().sum();
        let room =
            config.capacity.map_or(1.0, |c| c.saturating_sub(picked) as f32 / c.max(1) as f32);
        let total = config.fruit_total().max(1) as f32;
        out.episode.clear();
        out.episode.extend_from_slice(&[
            steps_left as f32 / length,
            room,
            world.fruits_left() as f32 / total,
        ]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{Cell, WorldConfig};
    use crate::env::{Action, Env, Layout};
    use crate::task::Task;

    fn world(config: &WorldConfig, layout: &Layout) -> FruitWorld {
        let k = config.fruit_type_count();
        let task = Task::new("t", vec![1.0; k], vec![0.0; k], k).unwrap();
        let mut world = FruitWorld::new(config, &task).unwrap();
        let mut obs = vec![0.0; world.observation_len()];
        world.reset_to(layout, &mut obs).unwrap();
        world
    }

    #[test]
    fn a_hand_computed_state() {
        // 5x5, a wall from (2, 0) to (2, 3); the robot at (0, 0); a
        // strawberry at (4, 0), 12 steps around the wall (down to row 4,
        // across, up: 4 + 4 + 4); an apple at (1, 1), 2 steps; a blueberry
        // at (0, 4), 4 steps.
        let config = WorldConfig {
            width: 5,
            height: 5,
            fruits_per_type: 1,
            max_steps: 10,
            walls: vec![Cell(2, 0), Cell(2, 1), Cell(2, 2), Cell(2, 3)],
            ..WorldConfig::default()
        };
        let layout = Layout {
            agent: Cell(0, 0),
            fruits: vec![(Cell(4, 0), 0), (Cell(1, 1), 1), (Cell(0, 4), 2)],
        };
        let world = world(&config, &layout);
        let mut out = Entities::default();
        EntityView { wall_radius: 1, neighbours: false }.encode(
            &world,
            &[0.6, 0.3, -0.2],
            &mut out,
        );
        assert_eq!(out.fruit_count(), 3);
        let fruit = |i: usize| &out.fruits[i * FRUIT_FEATURES..(i + 1) * FRUIT_FEATURES];
        // The strawberry: +4 columns (over 5), 12 steps away (over 10), not
        // reachable in 10 steps, worth 0.6.
        assert_eq!(fruit(0), &[0.8, 0.0, 1.2, 0.0, 0.6, 0.0]);
        // The apple: 2 steps, reachable, 0.3.
        assert_eq!(fruit(1), &[0.2, 0.2, 0.2, 1.0, 0.3, 0.0]);
        // The blueberry: 4 steps straight down.
        assert_eq!(fruit(2), &[0.0, 0.8, 0.4, 1.0, -0.2, 0.0]);
        // In the corner: the border above and to the left is blocked.
        assert_eq!(out.walls, [1.0, 1.0, 1.0, 1.0, 0.0, 0.0, 1.0, 0.0, 0.0]);
        assert_eq!(out.episode, [1.0, 1.0, 1.0]);
        // Toward the strawberry: down (the wall is to the right); the apple:
        // down first (down before right); the blueberry: down. On no fruit,
        // doing nothing is a pick.
        let (down, pick) = (Action::Down.index(), Action::Pick.index());
        assert_eq!(out.moves, [down, down, down]);
        assert_eq!(out.idle, pick);
        // From (3, 0), on the other side of the wall:
        let layout = Layout {
            agent: Cell(3, 0),
            fruits: vec![(Cell(3, 0), 0), (Cell(4, 1), 1), (Cell(0, 0), 2)],
        };
        let world = super::tests::world(&config, &layout);
        EntityView { wall_radius: 1, neighbours: false }.encode(
            &world,
            &[0.6, 0.3, -0.2],
            &mut out,
        );
        // The strawberry under the robot: pick; the apple at (4, 1): down
        // first; the blueberry at (0, 0), round the wall's foot: down.
        assert_eq!(out.moves, [pick, down, down]);
        // Doing nothing on a fruit: a step up into the border.
        assert_eq!(out.idle, Action::Up.index());
    }

    #[test]
    fn neighbour_features_by_hand() {
        // The first state above, each fruit also reading its liked
        // neighbours: strawberry (4, 0) 0.6, apple (1, 1) 0.3, blueberry
        // (0, 4) -0.2 (disliked: no one's neighbour). Distances by rows and
        // columns: strawberry-apple 4, strawberry-blueberry 8, apple-blueberry 4.
        let config = WorldConfig {
            width: 5,
            height: 5,
            fruits_per_type: 1,
            max_steps: 10,
            ..WorldConfig::default()
        };
        let layout = Layout {
            agent: Cell(0, 0),
            fruits: vec![(Cell(4, 0), 0), (Cell(1, 1), 1), (Cell(0, 4), 2)],
        };
        let world = world(&config, &layout);
        let view = EntityView { wall_radius: 1, neighbours: true };
        assert_eq!(view.fruit_features(), FRUIT_FEATURES + NEIGHBOUR_FEATURES);
        let mut out = Entities::default();
        view.encode(&world, &[0.6, 0.3, -0.2], &mut out);
        assert_eq!(out.fruit_count(), 3);
        let near = |i: usize| {
            let at = i * view.fruit_features() + FRUIT_FEATURES;
            [out.fruits[at], out.fruits[at + 1]]
        };
        // Half-lives 2 and 6 cells: 2^(-4/2) = 0.25, 2^(-4/6) = 0.629961,
        // 2^(-8/2) = 0.0625, 2^(-8/6) = 0.396850.
        let expected = [
            [0.3 * 0.25, 0.3 * 0.629961],
            [0.6 * 0.25, 0.6 * 0.629961],
            [0.6 * 0.0625 + 0.3 * 0.25, 0.6 * 0.396850 + 0.3 * 0.629961],
        ];
        for (i, want) in expected.iter().enumerate() {
            for (got, want) in near(i).iter().zip(want) {
                assert!((got - want).abs() < 1e-5, "fruit {i}: {got} against {want}");
            }
        }
        // The first six numbers are those without neighbours.
        let mut plain = Entities::default();
        EntityView { wall_radius: 1, neighbours: false }.encode(
            &world,
            &[0.6, 0.3, -0.2],
            &mut plain,
        );
        for i in 0..3 {
            let at = i * view.fruit_features();
            assert_eq!(
                &out.fruits[at..at + FRUIT_FEATURES],
                &plain.fruits[i * FRUIT_FEATURES..(i + 1) * FRUIT_FEATURES]
            );
        }
    }

    #[test]
    fn its_size_grows_with_neither_the_world_nor_the_types() {
        let small = WorldConfig::default();
        let six: Vec<String> = (0..6).map(|i| format!("type-{i}")).collect();
        let large = WorldConfig {
            width: 16,
            height: 16,
            fruit_types: six,
            fruits_per_type: 2,
            walls: vec![Cell(8, 3), Cell(8, 4), Cell(8, 5)],
            ..WorldConfig::default()
        };
        let view = EntityView::default();
        for config in [small, large] {
            let k = config.fruit_type_count();
            let task = Task::new("t", vec![1.0; k], vec![0.0; k], k).unwrap();
            let mut world = FruitWorld::new(&config, &task).unwrap();
            let mut obs = vec![0.0; world.observation_len()];
            world.reset(Some(3), &mut obs).unwrap();
            let mut out = Entities::default();
            view.encode(&world, &vec![0.5; k], &mut out);
            assert_eq!(out.fruit_count(), config.fruit_total(), "one entity a fruit");
            assert_eq!(out.fruits.len(), FRUIT_FEATURES * out.fruit_count());
            assert_eq!(out.walls.len(), view.wall_cells());
            assert_eq!(out.episode.len(), EPISODE_FEATURES);
            // A pick takes its entity away; time moves on.
            let before = out.clone();
            world.step(4, &mut obs).unwrap();
            view.encode(&world, &vec![0.5; k], &mut out);
            assert!(out.fruit_count() <= before.fruit_count());
            assert!(out.episode[0] < before.episode[0]);
        }
    }
}
