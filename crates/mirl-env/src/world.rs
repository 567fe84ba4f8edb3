//! The Fruit-Picking world: one robot, K fruit types, a grid.
//!
//! ## Description
//! A robot walks a W x H grid and picks fruit. What a pick is worth depends
//! on the current [`Task`]. Everything the spec (`docs/spec/fruit-picking.md`)
//! fixes is here and nothing else: no learning, no UI.
//!
//! ## Action space
//! 5 discrete actions: 0 up (y-1), 1 down (y+1), 2 left (x-1), 3 right
//! (x+1), 4 pick. A move into the border or a wall leaves the robot where it
//! is; a pick on a cell without fruit does nothing.
//!
//! ## Observation encoding
//! `grid`: (K+1) planes of W*H (robot, then fruit type k at plane 1+k;
//! index = plane*W*H + y*W + x), then the K-entry task descriptor.
//! `egocentric`: (K+1) planes of (2W-1)*(2H-1) centred on the robot (plane
//! 0: outside the grid or a wall), then the descriptor.
//!
//! ## Rewards
//! `w[k]` of the task for a pick of type k, plus `step_reward` on every step.
//!
//! ## Termination
//! Terminated when no fruit is left or the basket (`capacity`) is full;
//! truncated after `max_steps`; a step that does both is terminated.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::config::{Cell, WorldConfig};
use crate::env::{Action, Env, Layout, Step};
use crate::error::EnvError;
use crate::observation::{Encoder, FruitSlots};
use crate::task::Task;

const NO_FRUIT: u32 = u32::MAX;

/// The running statistics of the current episode.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeView<'a> {
    /// The sum of rewards so far.
    pub episode_return: f64,
    /// Steps taken so far.
    pub length: u32,
    /// Fruits picked so far, per type.
    pub picks: &'a [u32],
}

/// One Fruit-Picking world. See the module documentation for the dynamics.
/// It serialises whole (its RNG's state included), so a saved world goes
/// on bit for bit; [`FruitWorld::check_state`] checks one read back.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct FruitWorld {
    config: WorldConfig,
    width: usize,
    wall: Vec<bool>,
    free_cells: Vec<u32>,
    shuffle: Vec<u32>,
    /// Per cell: the slot of the fruit on it, or NO_FRUIT.
    occupant: Vec<u32>,
    fruits: FruitSlots,
    remaining: usize,
    agent: (u32, u32),
    task: Task,
    steps: u32,
    picked_total: u32,
    picks: Vec<u32>,
    episode_return: f64,
    needs_reset: bool,
    rng: Pcg64Mcg,
    encoder: Encoder,
}

/// A [`EnvError::DamagedState`] unless `holds`.
pub(crate) fn state_holds(holds: bool, reason: impl FnOnce() -> String) -> Result<(), EnvError> {
    if holds { Ok(()) } else { Err(EnvError::DamagedState { reason: reason() }) }
}

impl FruitWorld {
    /// Checks a world read back from a saved state: everything it derives
    /// from its config is what the config gives, and its episode (fruits,
    /// cells, robot, counts) fits together, so that stepping it cannot
    /// index out of bounds. A state saved by this build always passes.
    pub fn check_state(&self) -> Result<(), EnvError> {
        let fresh = FruitWorld::new(&self.config, &self.task)?;
        let (w, h, k) = (self.config.width, self.config.height, self.config.fruit_type_count());
        state_holds(
            self.width == fresh.width
                && self.wall == fresh.wall
                && self.free_cells == fresh.free_cells
                && self.encoder == fresh.encoder,
            || "the grid is not its config's".into(),
        )?;
        let mut shuffled = self.shuffle.clone();
        shuffled.sort_unstable();
        state_holds(shuffled == self.free_cells, || {
            "the cell shuffle is not of the free cells".into()
        })?;
        let f = &self.fruits;
        let n = f.len();
        state_holds(
            f.y.len() == n
                && f.kind.len() == n
                && f.alive.len() == n
                && n <= self.config.fruit_total(),
            || format!("{n} fruit slots do not fit the world"),
        )?;
        state_holds(self.occupant.len() == w * h, || {
            "the cells' occupants are not one a cell".into()
        })?;
        let mut alive = 0;
        for s in 0..n {
            let (x, y) = (f.x[s] as usize, f.y[s] as usize);
            state_holds(x < w && y < h && (f.kind[s] as usize) < k, || {
                format!("fruit {s} is off the grid or of no type")
            })?;
            if f.alive[s] {
                alive += 1;
                state_holds(self.occupant[y * w + x] == s as u32, || {
                    format!("fruit {s} is not on its cell")
                })?;
            }
        }
        let occupied = self.occupant.iter().filter(|&&o| o != NO_FRUIT).count();
        state_holds(
            occupied == alive
                && alive == self.remaining
                && self.occupant.iter().all(|&o| o == NO_FRUIT || (o as usize) < n),
            || format!("{occupied} cells hold fruit but {} fruits are left", self.remaining),
        )?;
        let (ax, ay) = (self.agent.0 as usize, self.agent.1 as usize);
        state_holds(ax < w && ay < h && !self.wall[ay * w + ax], || {
            "the robot is off the grid or in a wall".into()
        })?;
        state_holds(
            self.picks.len() == k
                && self.picks.iter().map(|&p| u64::from(p)).sum::<u64>()
                    == u64::from(self.picked_total),
            || "the picks per type do not add up".into(),
        )?;
        state_holds(self.steps <= self.config.max_steps, || {
            format!("{} steps is past max_steps", self.steps)
        })
    }

    /// A world for a validated copy of `config`, with `task`. Call
    /// [`Env::reset`] (or [`FruitWorld::reset_to`]) before the first step.
    pub fn new(config: &WorldConfig, task: &Task) -> Result<Self, EnvError> {
        config.validate()?;
        task.check(config.fruit_type_count())?;
        let (w, h) = (config.width, config.height);
        let mut wall = vec![false; w * h];
        for &Cell(x, y) in &config.walls {
            wall[y as usize * w + x as usize] = true;
        }
        let free_cells: Vec<u32> = (0..(w * h) as u32).filter(|&c| !wall[c as usize]).collect();
        let encoder = Encoder::new(config, &wall);
        let fruit_count = config.fruit_total();
        Ok(Self {
            config: config.clone(),
            width: w,
            shuffle: free_cells.clone(),
            free_cells,
            wall,
            occupant: vec![NO_FRUIT; w * h],
            fruits: FruitSlots {
                x: Vec::with_capacity(fruit_count),
                y: Vec::with_capacity(fruit_count),
                kind: Vec::with_capacity(fruit_count),
                alive: Vec::with_capacity(fruit_count),
            },
            remaining: 0,
            agent: (0, 0),
            task: task.clone(),
            steps: 0,
            picked_total: 0,
            picks: vec![0; config.fruit_type_count()],
            episode_return: 0.0,
            needs_reset: true,
            rng: Pcg64Mcg::seed_from_u64(0),
            encoder,
        })
    }

    /// The starting layouts of `episodes` episodes of `config` played one
    /// after another in one world whose first reset is seeded `seed`: only
    /// a reset draws from a world's generator, so these are the episodes
    /// whatever is done in them.
    pub fn starting_layouts(
        config: &WorldConfig,
        seed: u64,
        episodes: usize,
    ) -> Result<Vec<Layout>, EnvError> {
        let k = config.fruit_type_count();
        let mut world = Self::new(config, &Task::new("layouts", vec![0.0; k], vec![0.0; k], k)?)?;
        let mut obs = vec![0.0; world.observation_len()];
        (0..episodes)
            .map(|e| {
                world.reset((e == 0).then_some(seed), &mut obs)?;
                Ok(world.layout())
            })
            .collect()
    }

    /// The configuration this world was built from.
    pub fn config(&self) -> &WorldConfig {
        &self.config
    }

    /// The current task.
    pub fn task(&self) -> &Task {
        &self.task
    }

    /// Replaces the task. The descriptor is part of the observation, so the
    /// current episode ends: reset before the next step.
    pub fn set_task(&mut self, task: &Task) -> Result<(), EnvError> {
        task.check(self.config.fruit_type_count())?;
        self.task.clone_from(task);
        self.needs_reset = true;
        Ok(())
    }

    /// The robot's cell.
    pub fn agent(&self) -> Cell {
        Cell(self.agent.0, self.agent.1)
    }

    /// Whether (x, y) is a wall (false outside the grid).
    pub fn is_wall(&self, x: u32, y: u32) -> bool {
        self.cell(x, y).is_some_and(|c| self.wall[c])
    }

    /// The type of the fruit on (x, y), if any.
    pub fn fruit_at(&self, x: u32, y: u32) -> Option<usize> {
        let slot = self.occupant[self.cell(x, y)?];
        (slot != NO_FRUIT).then(|| self.fruits.kind[slot as usize] as usize)
    }

    /// The fruits still on the grid, as `(cell, type)`.
    pub fn fruits(&self) -> impl Iterator<Item = (Cell, usize)> + '_ {
        (0..self.fruits.len())
            .filter(|&i| self.fruits.alive[i])
            .map(|i| (Cell(self.fruits.x[i], self.fruits.y[i]), self.fruits.kind[i] as usize))
    }

    /// How many fruits are left.
    pub fn fruits_left(&self) -> usize {
        self.remaining
    }

    /// The current state as a layout (for recording and replay).
    pub fn layout(&self) -> Layout {
        Layout { agent: self.agent(), fruits: self.fruits().collect() }
    }

    /// The statistics of the current episode.
    pub fn episode(&self) -> EpisodeView<'_> {
        EpisodeView { episode_return: self.episode_return, length: self.steps, picks: &self.picks }
    }

    /// Whether the episode is over (or has not started): the next step needs a reset.
    pub fn needs_reset(&self) -> bool {
        self.needs_reset
    }

    fn cell(&self, x: u32, y: u32) -> Option<usize> {
        ((x as usize) < self.width && (y as usize) < self.config.height)
            .then(|| y as usize * self.width + x as usize)
    }

    fn check_obs(&self, obs: &[f32]) -> Result<(), EnvError> {
        if obs.len() == self.encoder.len() {
            Ok(())
        } else {
            Err(EnvError::ObservationLength { expected: self.encoder.len(), got: obs.len() })
        }
    }

    fn clear_episode(&mut self) {
        for i in 0..self.fruits.len() {
            let cell = self.fruits.y[i] as usize * self.width + self.fruits.x[i] as usize;
            self.occupant[cell] = NO_FRUIT;
        }
        self.fruits.clear();
        self.remaining = 0;
        self.steps = 0;
        self.picked_total = 0;
        self.picks.fill(0);
        self.episode_return = 0.0;
    }

    fn place_fruit(&mut self, cell: usize, kind: usize) {
        self.occupant[cell] = self.fruits.len() as u32;
        self.fruits.push((cell % self.width) as u32, (cell / self.width) as u32, kind as u8);
        self.remaining += 1;
    }

    fn start(&mut self, obs: &mut [f32]) {
        self.needs_reset = false;
        self.observe(obs);
    }

    /// Starts an episode from an explicit layout (checked in full first: a
    /// bad layout leaves the world as it was). Unlike a random reset, a
    /// fruit may start on the robot's cell.
    pub fn reset_to(&mut self, layout: &Layout, obs: &mut [f32]) -> Result<(), EnvError> {
        self.check_obs(obs)?;
        self.check_layout(layout)?;
        self.clear_episode();
        self.agent = (layout.agent.0, layout.agent.1);
        for &(Cell(x, y), kind) in &layout.fruits {
            self.place_fruit(y as usize * self.width + x as usize, kind);
        }
        self.start(obs);
        Ok(())
    }

    /// Reseeds the generator of random resets (what `reset(Some(seed))`
    /// does before it draws).
    pub fn reseed(&mut self, seed: u64) {
        self.rng = Pcg64Mcg::seed_from_u64(seed);
    }

    /// Checks that `layout` fits this world (as [`FruitWorld::reset_to`] does first).
    pub fn check_layout(&self, layout: &Layout) -> Result<(), EnvError> {
        let (width, height) = (self.width, self.config.height);
        let locate = |what: String, Cell(x, y): Cell| -> Result<usize, EnvError> {
            let cell = self.cell(x, y).ok_or_else(|| EnvError::OutsideGrid {
                what: what.clone(),
                x,
                y,
                width,
                height,
            })?;
            if self.wall[cell] {
                return Err(EnvError::LayoutOnWall { what, x, y });
            }
            Ok(cell)
        };
        // A fruit may share the robot's cell here (the golden cases do so);
        // only the random reset keeps them apart, as the spec says.
        locate("layout: the robot".into(), layout.agent)?;
        let types = self.config.fruit_type_count();
        let mut seen: Vec<(usize, usize)> = Vec::with_capacity(layout.fruits.len());
        for (index, &(at, kind)) in layout.fruits.iter().enumerate() {
            let cell = locate(format!("layout: fruit {index}"), at)?;
            if kind >= types {
                return Err(EnvError::UnknownFruitType { index, kind, types });
            }
            if let Some(&(_, first)) = seen.iter().find(|(c, _)| *c == cell) {
                return Err(EnvError::TwoFruitsOnCell { first, second: index, x: at.0, y: at.1 });
            }
            seen.push((cell, index));
        }
        Ok(())
    }

    /// Writes the full observation of the current state (what `step` keeps
    /// current incrementally).
    pub fn observe(&self, obs: &mut [f32]) {
        self.encoder.write_full(
            obs,
            self.agent.0,
            self.agent.1,
            &self.fruits,
            &self.task.descriptor,
        );
    }

    /// The full observation as a new vector.
    pub fn observation(&self) -> Vec<f32> {
        let mut obs = vec![0.0; self.encoder.len()];
        self.observe(&mut obs);
        obs
    }
}

impl Env for FruitWorld {
    fn observation_len(&self) -> usize {
        self.encoder.len()
    }

    fn action_count(&self) -> usize {
        Action::COUNT
    }

    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]) -> Result<(), EnvError> {
        self.check_obs(obs)?;
        if let Some(seed) = seed {
            self.rng = Pcg64Mcg::seed_from_u64(seed);
        }
        self.clear_episode();
        // A partial Fisher-Yates shuffle of the free cells: the first is the
        // robot's, the next K * fruits_per_type are the fruits', in type order.
        // It starts from the sorted list every time, so a seed alone fixes the
        // episode whatever came before.
        self.shuffle.copy_from_slice(&self.free_cells);
        let fruit_count = self.config.fruit_total();
        let n = self.shuffle.len();
        for i in 0..=fruit_count {
            let j = self.rng.random_range(i..n);
            self.shuffle.swap(i, j);
        }
        let agent = self.shuffle[0] as usize;
        self.agent = ((agent % self.width) as u32, (agent / self.width) as u32);
        for i in 0..fruit_count {
            let cell = self.shuffle[1 + i] as usize;
            self.place_fruit(cell, i / self.config.fruits_per_type);
        }
        self.start(obs);
        Ok(())
    }

    #[inline]
    fn step(&mut self, action: usize, obs: &mut [f32]) -> Result<Step, EnvError> {
        if action >= Action::COUNT {
            return Err(EnvError::ActionOutOfRange { action, count: Action::COUNT });
        }
        self.check_obs(obs)?;
        if self.needs_reset {
            return Err(EnvError::NeedsReset);
        }
        let (x, y) = self.agent;
        let (w, h) = (self.width as u32, self.config.height as u32);
        let mut picked = None;
        let to = match action {
            0 if y > 0 => Some((x, y - 1)),
            1 if y + 1 < h => Some((x, y + 1)),
            2 if x > 0 => Some((x - 1, y)),
            3 if x + 1 < w => Some((x + 1, y)),
            _ => None,
        };
        if let Some(to) = to {
            if !self.wall[to.1 as usize * self.width + to.0 as usize] {
                self.agent = to;
                self.encoder.moved(obs, (x, y), to, &self.fruits);
            }
        } else if action == Action::Pick as usize {
            let cell = y as usize * self.width + x as usize;
            let slot = self.occupant[cell];
            if slot != NO_FRUIT {
                let slot = slot as usize;
                let kind = self.fruits.kind[slot];
                self.occupant[cell] = NO_FRUIT;
                self.fruits.alive[slot] = false;
                self.remaining -= 1;
                self.picked_total += 1;
                self.picks[kind as usize] += 1;
                picked = Some(kind as usize);
                self.encoder.picked(obs, kind, x, y);
            }
        }
        let reward = self.config.step_reward_with(picked.map(|kind| self.task.weights[kind]));
        self.steps += 1;
        self.episode_return += f64::from(reward);
        let terminated =
            self.remaining == 0 || self.config.capacity.is_some_and(|c| self.picked_total >= c);
        let truncated = !terminated && self.steps >= self.config.max_steps;
        self.needs_reset = terminated || truncated;
        Ok(Step { reward, terminated, truncated, picked })
    }
}
