//! Writing the spec's two observations, in full and as per-step deltas.
//!
//! A full write touches every entry; a step only changes a few (the robot
//! moved, a fruit went), so `moved` and `picked` patch the buffer in place.
//! That is what makes tens of millions of steps a second possible while the
//! observation is kept current on every step. The egocentric window's
//! "outside or wall" plane is a fixed map shifted with the robot, so it is
//! cut from a padded copy of the grid, one row at a time.

use serde::{Deserialize, Serialize};

use crate::config::{ObservationKind, WorldConfig};

/// The fruits of an episode, one slot each, kept as parallel arrays.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
pub(crate) struct FruitSlots {
    pub x: Vec<u32>,
    pub y: Vec<u32>,
    pub kind: Vec<u8>,
    pub alive: Vec<bool>,
}

impl FruitSlots {
    pub fn clear(&mut self) {
        self.x.clear();
        self.y.clear();
        self.kind.clear();
        self.alive.clear();
    }

    pub fn push(&mut self, x: u32, y: u32, kind: u8) {
        self.x.push(x);
        self.y.push(y);
        self.kind.push(kind);
        self.alive.push(true);
    }

    pub fn len(&self) -> usize {
        self.x.len()
    }
}

/// Where everything goes in the observation vector.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub(crate) struct Encoder {
    kind: ObservationKind,
    width: usize,
    height: usize,
    types: usize,
    /// Entries per plane: W*H for grid, (2W-1)*(2H-1) for egocentric.
    plane: usize,
    /// Egocentric window width 2W-1 (W for grid).
    window_width: usize,
    /// Egocentric only: (3W-2) x (3H-2) map, 1 where the grid cell
    /// (px - (W-1), py - (H-1)) is outside the grid or a wall.
    padded: Vec<f32>,
    padded_width: usize,
    len: usize,
}

impl Encoder {
    pub fn new(config: &WorldConfig, wall: &[bool]) -> Self {
        let (w, h, k) = (config.width, config.height, config.fruit_type_count());
        let kind = config.observation;
        let (window_width, window_height) = match kind {
            ObservationKind::Grid => (w, h),
            ObservationKind::Egocentric => (2 * w - 1, 2 * h - 1),
        };
        let plane = window_width * window_height;
        let (padded, padded_width) = match kind {
            ObservationKind::Grid => (Vec::new(), 0),
            ObservationKind::Egocentric => {
                let (pw, ph) = (3 * w - 2, 3 * h - 2);
                let mut padded = vec![1.0; pw * ph];
                for y in 0..h {
                    for x in 0..w {
                        let blocked = wall[y * w + x];
                        padded[(y + h - 1) * pw + x + w - 1] = if blocked { 1.0 } else { 0.0 };
                    }
                }
                (padded, pw)
            }
        };
        Self {
            kind,
            width: w,
            height: h,
            types: k,
            plane,
            window_width,
            padded,
            padded_width,
            len: (k + 1) * plane + k,
        }
    }

    pub fn len(&self) -> usize {
        self.len
    }

    /// The index within a plane of grid cell (x, y) seen from the robot at (ax, ay).
    #[inline(always)]
    fn cell_index(&self, x: u32, y: u32, ax: u32, ay: u32) -> usize {
        match self.kind {
            ObservationKind::Grid => y as usize * self.width + x as usize,
            ObservationKind::Egocentric => {
                (y as usize + self.height - 1 - ay as usize) * self.window_width
                    + (x as usize + self.width - 1 - ax as usize)
            }
        }
    }

    #[inline(always)]
    fn fruit_index(&self, kind: u8, x: u32, y: u32, ax: u32, ay: u32) -> usize {
        (1 + kind as usize) * self.plane + self.cell_index(x, y, ax, ay)
    }

    /// Egocentric: copies the window of the padded wall map for the robot at (ax, ay).
    fn write_blocked_plane(&self, obs: &mut [f32], ax: u32, ay: u32) {
        let ww = self.window_width;
        let rows = 2 * self.height - 1;
        for v in 0..rows {
            let src = (ay as usize + v) * self.padded_width + ax as usize;
            obs[v * ww..(v + 1) * ww].copy_from_slice(&self.padded[src..src + ww]);
        }
    }

    /// Writes the whole observation.
    pub fn write_full(
        &self,
        obs: &mut [f32],
        ax: u32,
        ay: u32,
        fruits: &FruitSlots,
        descriptor: &[f32],
    ) {
        obs.fill(0.0);
        match self.kind {
            ObservationKind::Grid => obs[self.cell_index(ax, ay, ax, ay)] = 1.0,
            ObservationKind::Egocentric => self.write_blocked_plane(obs, ax, ay),
        }
        for i in 0..fruits.len() {
            if fruits.alive[i] {
                obs[self.fruit_index(fruits.kind[i], fruits.x[i], fruits.y[i], ax, ay)] = 1.0;
            }
        }
        let start = (self.types + 1) * self.plane;
        obs[start..start + self.types].copy_from_slice(descriptor);
    }

    /// Patches the observation after the robot moved from `from` to `to`.
    #[inline]
    pub fn moved(&self, obs: &mut [f32], from: (u32, u32), to: (u32, u32), fruits: &FruitSlots) {
        match self.kind {
            ObservationKind::Grid => {
                obs[self.cell_index(from.0, from.1, 0, 0)] = 0.0;
                obs[self.cell_index(to.0, to.1, 0, 0)] = 1.0;
            }
            ObservationKind::Egocentric => {
                self.write_blocked_plane(obs, to.0, to.1);
                // Clear every fruit first, then set: a fruit's new entry may be
                // another fruit's old one.
                for i in 0..fruits.len() {
                    if fruits.alive[i] {
                        let old = self.fruit_index(
                            fruits.kind[i],
                            fruits.x[i],
                            fruits.y[i],
                            from.0,
                            from.1,
                        );
                        obs[old] = 0.0;
                    }
                }
                for i in 0..fruits.len() {
                    if fruits.alive[i] {
                        let new =
                            self.fruit_index(fruits.kind[i], fruits.x[i], fruits.y[i], to.0, to.1);
                        obs[new] = 1.0;
                    }
                }
            }
        }
    }

    /// Patches the observation after the fruit of type `kind` on the robot's cell went.
    #[inline]
    pub fn picked(&self, obs: &mut [f32], kind: u8, ax: u32, ay: u32) {
        obs[self.fruit_index(kind, ax, ay, ax, ay)] = 0.0;
    }
}
