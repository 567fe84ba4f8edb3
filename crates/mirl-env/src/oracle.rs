//! The oracle: the largest return any action sequence achieves in an
//! episode, the ceiling every study measures a robot against.
//!
//! An episode's return depends only on which fruits are picked, in what
//! order (each pick costs the shortest path to the fruit around the walls,
//! plus the pick step) and when the episode ends: when no fruit is left or
//! the basket is full (terminated, at that step), else at `max_steps`
//! (truncated). So a dynamic programme over (the set of fruits picked, the
//! last one) gives the least time to each such state, and the best of
//! `sum of w over the set + step_reward x steps` over the reachable states
//! is the optimum, exactly (`docs/spec/personalisation.md`). Its cost is
//! 2^n x n^2 for n fruits worth considering: with `step_reward >= 0` a
//! fruit of weight <= 0 never is, so n is the number of liked fruits; with
//! a negative step reward every fruit counts (picking one may end the
//! episode sooner). Past [`MAX_ORACLE_FRUITS`] the oracle says so instead
//! of running for minutes. With a positive step reward, a plan that ends
//! the episode waits before its last pick so as to end it at `max_steps`;
//! from a fruit's cell (an explicit layout), a plan of one pick waits as
//! long as the cells it can reach let it.

use std::collections::VecDeque;

use crate::config::{Cell, WorldConfig};
use crate::env::{Env, Layout};
use crate::error::EnvError;
use crate::task::Task;
use crate::world::FruitWorld;

/// The most fruits the exact programme considers (2^16 x 16 states).
pub const MAX_ORACLE_FRUITS: usize = 16;

/// The best way through one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct OraclePlan {
    /// The optimal return (undiscounted, under the task's weights and the
    /// world's step reward).
    pub value: f64,
    /// The fruits it picks, in order, as indices into the layout's fruits.
    pub picks: Vec<usize>,
    /// Steps until the episode ends (`max_steps` unless it terminates).
    pub steps: u32,
    /// Whether the episode ends by termination (no fruit left, or a full basket).
    pub terminated: bool,
}

impl OraclePlan {
    /// What this plan returns if its picks are rewarded by `weights`
    /// instead of those it was planned for (the world's step reward and the
    /// plan's steps as they are): how good a plan for a guessed preference
    /// is for the true one. Under the planned weights it is `value`.
    pub fn value_under(&self, config: &WorldConfig, layout: &Layout, weights: &[f32]) -> f64 {
        let gained: f64 = self
            .picks
            .iter()
            .filter_map(|&i| layout.fruits.get(i))
            .map(|&(_, k)| f64::from(weights.get(k).copied().unwrap_or(0.0)))
            .sum();
        gained + f64::from(config.step_reward) * f64::from(self.steps)
    }

    /// Fruits of each type it picks (`types` entries).
    pub fn picks_per_type(&self, layout: &Layout, types: usize) -> Vec<u32> {
        let mut counts = vec![0u32; types];
        for &i in &self.picks {
            if let Some(c) = layout.fruits.get(i).and_then(|&(_, k)| counts.get_mut(k)) {
                *c += 1;
            }
        }
        counts
    }
}

/// The optimal plan of an episode of `config` with pick rewards `weights`
/// (one per fruit type) from `layout` (fruits on distinct cells, as every
/// reset places them).
pub fn optimal_plan(
    config: &WorldConfig,
    weights: &[f32],
    layout: &Layout,
) -> Result<OraclePlan, EnvError> {
    // The world checks the config, the weights and the layout for us.
    let k = config.fruit_type_count();
    let task = Task::new("oracle", weights.to_vec(), vec![0.0; k], k)?;
    let mut world = FruitWorld::new(config, &task)?;
    let mut obs = vec![0.0; world.observation_len()];
    world.reset_to(layout, &mut obs)?;
    plan_checked(config, weights, layout)
}

/// The optimal plan of `world`'s episode from its start (call it before
/// the episode's first step: it plans from the layout as it is).
pub fn optimal_plan_of(world: &FruitWorld) -> Result<OraclePlan, EnvError> {
    plan_checked(world.config(), &world.task().weights, &world.layout())
}

/// The fruits of `layout` worth considering for a pick, as indices into
/// its fruits: with `step_reward >= 0` those whose weight is positive (one
/// of weight <= 0 is never worth a pick), with a negative one every fruit
/// (picking one may end the episode sooner). The oracle plans exactly over
/// at most [`MAX_ORACLE_FRUITS`] of them.
pub fn worth_picking(config: &WorldConfig, weights: &[f32], layout: &Layout) -> Vec<usize> {
    let negative_steps = config.step_reward < 0.0;
    (0..layout.fruits.len())
        .filter(|&i| negative_steps || weights.get(layout.fruits[i].1).is_some_and(|&w| w > 0.0))
        .collect()
}

/// An episode as a problem of which fruits to pick in what order: the
/// fruits worth considering, the steps to each from the start and between
/// them (the shortest path around the walls, plus the pick), and what a
/// set of picks ending at a time returns. The exact programme and the
/// heuristic planners ([`crate::planner`]) read it alike, so a plan is
/// valued by one rule whoever made it.
pub(crate) struct PickProblem<'a> {
    config: &'a WorldConfig,
    weights: &'a [f32],
    layout: &'a Layout,
    /// Fruits worth considering, as indices into the layout.
    pub relevant: Vec<usize>,
    /// Steps from the start to pick each relevant fruit.
    pub to_fruit: Vec<u32>,
    /// Steps from picking relevant fruit a to picking b.
    pub between: Vec<Vec<u32>>,
    starts_on_fruit: bool,
    lone_pick_end: Vec<u32>,
}

impl<'a> PickProblem<'a> {
    /// The problem of `layout` in `config` with pick rewards `weights`
    /// (one per type). With `step_reward >= 0` a fruit of weight <= 0 is
    /// never worth a pick; with a negative one every fruit is (picking one
    /// may end the episode sooner).
    pub fn new(config: &'a WorldConfig, weights: &'a [f32], layout: &'a Layout) -> Self {
        let step_reward = f64::from(config.step_reward);
        let relevant = worth_picking(config, weights, layout);
        let n = relevant.len();
        let from_agent = distances(config, layout.agent);
        let from_fruit: Vec<Vec<u32>> =
            relevant.iter().map(|&i| distances(config, layout.fruits[i].0)).collect();
        let index = |cell: Cell| cell.1 as usize * config.width + cell.0 as usize;
        let cost = |d: u32| d.saturating_add(1); // walk there, then pick
        let to_fruit: Vec<u32> =
            relevant.iter().map(|&i| cost(from_agent[index(layout.fruits[i].0)])).collect();
        let between: Vec<Vec<u32>> = (0..n)
            .map(|a| {
                (0..n).map(|b| cost(from_fruit[a][index(layout.fruits[relevant[b]].0)])).collect()
            })
            .collect();
        // With a positive step reward a plan that ends the episode does best
        // to end it as late as it may: it waits (a pick on an empty cell, or
        // a move into the border or a wall, does nothing) before its last
        // pick. It can wait as long as it likes once it has picked a fruit
        // (it stands on that emptied cell) or if it starts on an empty cell,
        // as every reset places it. A plan of one pick from a fruit's cell
        // (an explicit layout) ends at the latest step that pick can be made
        // without picking another fruit first (`latest_lone_pick`).
        let starts_on_fruit = layout.fruits.iter().any(|&(c, _)| c == layout.agent);
        let lone_pick_end = if starts_on_fruit && step_reward > 0.0 {
            latest_lone_pick(config, layout, &relevant)
        } else {
            Vec::new()
        };
        Self {
            config,
            weights,
            layout,
            relevant,
            to_fruit,
            between,
            starts_on_fruit,
            lone_pick_end,
        }
    }

    /// The weight of relevant fruit `j`.
    pub fn weight(&self, j: usize) -> f64 {
        f64::from(self.weights[self.layout.fruits[self.relevant[j]].1])
    }

    /// The episode's length.
    pub fn max_steps(&self) -> u32 {
        self.config.max_steps
    }

    /// The most picks before the basket is full.
    pub fn capacity(&self) -> usize {
        self.config.capacity.map_or(usize::MAX, |c| c as usize)
    }

    /// What picking `picked` fruits worth `gained` in all, the last of them
    /// relevant fruit `last` at step `t`, returns: (value, whether the
    /// episode terminates, its steps).
    pub fn value_of(&self, picked: usize, gained: f64, last: usize, t: u32) -> (f64, bool, u32) {
        let step_reward = f64::from(self.config.step_reward);
        let max_steps = self.config.max_steps;
        let terminated = picked == self.layout.fruits.len() || picked >= self.capacity();
        let steps = if !terminated {
            max_steps
        } else if step_reward <= 0.0 {
            t
        } else if picked >= 2 || !self.starts_on_fruit {
            max_steps
        } else {
            self.lone_pick_end[last].max(t)
        };
        (gained + step_reward * f64::from(steps), terminated, steps)
    }

    /// The value of picking nothing: the episode runs to `max_steps`.
    pub fn value_of_nothing(&self) -> f64 {
        f64::from(self.config.step_reward) * f64::from(self.config.max_steps)
    }
}

fn plan_checked(
    config: &WorldConfig,
    weights: &[f32],
    layout: &Layout,
) -> Result<OraclePlan, EnvError> {
    let problem = PickProblem::new(config, weights, layout);
    let n = problem.relevant.len();
    if n > MAX_ORACLE_FRUITS {
        return Err(EnvError::OracleTooManyFruits { fruits: n, limit: MAX_ORACLE_FRUITS });
    }
    let max_steps = config.max_steps;
    let capacity = problem.capacity();
    let (relevant, to_fruit, between) = (&problem.relevant, &problem.to_fruit, &problem.between);
    // time[mask * n + last]: least steps to have picked `mask`, `last` last.
    const NEVER: u32 = u32::MAX;
    let states = 1usize << n;
    let mut time = vec![NEVER; states * n];
    for j in 0..n {
        if to_fruit[j] <= max_steps {
            time[(1 << j) * n + j] = to_fruit[j];
        }
    }
    let value_of = |mask: usize, last: usize, t: u32| {
        let gained: f64 = (0..n).filter(|b| mask >> b & 1 == 1).map(|b| problem.weight(b)).sum();
        problem.value_of(mask.count_ones() as usize, gained, last, t)
    };
    // No pick at all: the episode runs to max_steps.
    let mut best = (problem.value_of_nothing(), 0usize, usize::MAX, false, max_steps);
    for mask in 1..states {
        let picked = mask.count_ones() as usize;
        for last in 0..n {
            let t = time[mask * n + last];
            if t == NEVER {
                continue;
            }
            let (value, terminated, steps) = value_of(mask, last, t);
            if value > best.0 + 1e-9 {
                best = (value, mask, last, terminated, steps);
            }
            if terminated || picked >= capacity {
                continue;
            }
            for next in (0..n).filter(|b| mask >> b & 1 == 0) {
                let arrive = t.saturating_add(between[last][next]);
                let slot = &mut time[(mask | 1 << next) * n + next];
                if arrive <= max_steps && arrive < *slot {
                    *slot = arrive;
                }
            }
        }
    }
    let (value, mut mask, mut last, terminated, steps) = best;
    // Walk the programme back from the best state to its order of picks.
    let mut picks = Vec::new();
    while mask != 0 && last != usize::MAX {
        picks.push(relevant[last]);
        let t = time[mask * n + last];
        let rest = mask & !(1 << last);
        if rest == 0 {
            break;
        }
        last = (0..n)
            .find(|&j| {
                rest >> j & 1 == 1
                    && time[rest * n + j] != NEVER
                    && time[rest * n + j].saturating_add(between[j][last]) == t
            })
            .unwrap_or(usize::MAX);
        mask = rest;
    }
    picks.reverse();
    Ok(OraclePlan { value, picks, steps, terminated })
}

/// For each of the `relevant` fruits (indices into the layout), the latest
/// step, at most `max_steps`, at which the robot can pick it as its first
/// pick, from the layout's start: it may walk anywhere (over other fruits'
/// cells too) and wait by a pick on an empty cell or a move into the border
/// or a wall, but a pick on another fruit's cell would pick that one. 0
/// where it cannot pick it at all.
fn latest_lone_pick(config: &WorldConfig, layout: &Layout, relevant: &[usize]) -> Vec<u32> {
    let (w, h) = (config.width, config.height);
    let mut wall = vec![false; w * h];
    for c in &config.walls {
        if let Some(slot) = wall.get_mut(c.1 as usize * w + c.0 as usize) {
            *slot = true;
        }
    }
    let mut fruit = vec![false; w * h];
    for &(c, _) in &layout.fruits {
        if let Some(slot) = fruit.get_mut(c.1 as usize * w + c.0 as usize) {
            *slot = true;
        }
    }
    let neighbours = |c: usize| {
        let (x, y) = (c % w, c / w);
        [
            (y > 0).then(|| c - w),
            (y + 1 < h).then(|| c + w),
            (x > 0).then(|| c - 1),
            (x + 1 < w).then(|| c + 1),
        ]
    };
    // A step that leaves the robot where it is: a pick on an empty cell, or
    // a move that the border or a wall stops.
    let can_stay: Vec<bool> = (0..w * h)
        .map(|c| !fruit[c] || neighbours(c).iter().any(|m| m.is_none_or(|m| wall[m])))
        .collect();
    let start = layout.agent.1 as usize * w + layout.agent.0 as usize;
    let mut here = vec![false; w * h];
    if start < here.len() {
        here[start] = true;
    }
    let targets: Vec<usize> = relevant
        .iter()
        .map(|&i| layout.fruits[i].0.1 as usize * w + layout.fruits[i].0.0 as usize)
        .collect();
    let mut latest = vec![0u32; relevant.len()];
    // `here`: the cells the robot can be on after `t` steps without a pick.
    for t in 0..config.max_steps {
        for (slot, &cell) in latest.iter_mut().zip(&targets) {
            if here[cell] {
                *slot = t + 1;
            }
        }
        let mut next = vec![false; w * h];
        for c in (0..w * h).filter(|&c| here[c]) {
            next[c] |= can_stay[c];
            for m in neighbours(c).into_iter().flatten().filter(|&m| !wall[m]) {
                next[m] = true;
            }
        }
        here = next;
    }
    latest
}

/// Steps from `from` to every cell around the walls (`u32::MAX`: unreachable).
pub(crate) fn distances(config: &WorldConfig, from: Cell) -> Vec<u32> {
    let (w, h) = (config.width, config.height);
    let mut wall = vec![false; w * h];
    for c in &config.walls {
        if let Some(slot) = wall.get_mut(c.1 as usize * w + c.0 as usize) {
            *slot = true;
        }
    }
    let mut dist = vec![u32::MAX; w * h];
    let start = from.1 as usize * w + from.0 as usize;
    if start >= dist.len() {
        return dist;
    }
    dist[start] = 0;
    let mut queue = VecDeque::from([start]);
    while let Some(c) = queue.pop_front() {
        let (x, y) = (c % w, c / w);
        let neighbours = [
            (y > 0).then(|| c - w),
            (y + 1 < h).then(|| c + w),
            (x > 0).then(|| c - 1),
            (x + 1 < w).then(|| c + 1),
        ];
        for next in neighbours.into_iter().flatten() {
            if !wall[next] && dist[next] == u32::MAX {
                dist[next] = dist[c] + 1;
                queue.push_back(next);
            }
        }
    }
    dist
}
