//! Heuristic planners, for worlds past the oracle's reach.
//!
//! The exact programme ([`crate::oracle`]) stops at
//! [`crate::oracle::MAX_ORACLE_FRUITS`] fruits worth picking. Past it a
//! robot is measured against the better of two planners that scale: a
//! greedy one, that walks to the fruit of the most weight per step next,
//! and a beam search over orders of picks, that keeps the `width` most
//! promising partial orders at each depth (one per set of picks and last
//! fruit: the least time to it, as the exact programme keeps). Both read
//! the episode as the oracle does ([`crate::oracle::PickProblem`]: the
//! same path costs, the same value of a set of picks), so on a world the
//! oracle can plan, neither beats it and a wide enough beam equals it.

use std::collections::HashMap;

use crate::config::{Cell, WorldConfig};
use crate::env::{Action, Layout};
use crate::error::EnvError;
use crate::oracle::{OraclePlan, PickProblem, distances, optimal_plan};
use crate::world::FruitWorld;

/// The most fruits worth picking a heuristic plans over.
pub const MAX_PLANNED_FRUITS: usize = 128;

/// A partial order of picks: the set picked (one bit a relevant fruit),
/// the last, the step it was picked at, the weight gained, and the order.
#[derive(Debug, Clone)]
struct Partial {
    mask: u128,
    last: usize,
    t: u32,
    gained: f64,
    picks: Vec<usize>,
}

/// The best of the plans seen so far.
struct Best {
    value: f64,
    picks: Vec<usize>,
    steps: u32,
    terminated: bool,
}

impl Best {
    fn nothing(problem: &PickProblem) -> Self {
        let steps = problem.max_steps();
        Self { value: problem.value_of_nothing(), picks: Vec::new(), steps, terminated: false }
    }

    /// The plan `p`.
    fn of(problem: &PickProblem, p: &Partial) -> Self {
        let (value, terminated, steps) = problem.value_of(p.picks.len(), p.gained, p.last, p.t);
        Best { value, picks: p.picks.clone(), steps, terminated }
    }

    /// Takes `p` if its value beats the best.
    fn consider(&mut self, problem: &PickProblem, p: &Partial) {
        let (value, _, _) = problem.value_of(p.picks.len(), p.gained, p.last, p.t);
        if value > self.value + 1e-9 {
            *self = Best::of(problem, p);
        }
    }

    fn into_plan(self, problem: &PickProblem) -> OraclePlan {
        let picks = self.picks.iter().map(|&j| problem.relevant[j]).collect();
        OraclePlan { value: self.value, picks, steps: self.steps, terminated: self.terminated }
    }
}

fn checked<'a>(
    config: &'a WorldConfig,
    weights: &'a [f32],
    layout: &'a Layout,
) -> Result<PickProblem<'a>, EnvError> {
    if weights.len() != config.fruit_type_count()
        || layout.fruits.iter().any(|&(_, k)| k >= weights.len())
    {
        return Err(EnvError::PlannerInput {
            problem: format!(
                "{} weights for {} fruit types, fruits of types {:?}",
                weights.len(),
                config.fruit_type_count(),
                layout.fruits.iter().map(|f| f.1).collect::<Vec<_>>()
            ),
        });
    }
    let problem = PickProblem::new(config, weights, layout);
    let n = problem.relevant.len();
    if n > MAX_PLANNED_FRUITS {
        return Err(EnvError::PlannerTooManyFruits { fruits: n, limit: MAX_PLANNED_FRUITS });
    }
    Ok(problem)
}

/// The children of `p`: each fruit not picked yet, reachable in time.
fn extend<'p>(problem: &'p PickProblem, p: &'p Partial) -> impl Iterator<Item = Partial> + 'p {
    let n = problem.relevant.len();
    let full = p.picks.len() >= problem.capacity();
    (0..n).filter(move |&j| !full && p.mask >> j & 1 == 0).filter_map(move |j| {
        let cost =
            if p.picks.is_empty() { problem.to_fruit[j] } else { problem.between[p.last][j] };
        let t = p.t.checked_add(cost).filter(|&t| t <= problem.max_steps())?;
        let mut picks = p.picks.clone();
        picks.push(j);
        Some(Partial {
            mask: p.mask | 1 << j,
            last: j,
            t,
            gained: p.gained + problem.weight(j),
            picks,
        })
    })
}

/// Greedy: from where the robot stands, the fruit of the most weight per
/// step to it next (the nearest on ties), until none is worth a step or
/// time runs out; the best prefix of that order is the plan.
pub fn greedy_plan(
    config: &WorldConfig,
    weights: &[f32],
    layout: &Layout,
) -> Result<OraclePlan, EnvError> {
    let problem = checked(config, weights, layout)?;
    Ok(greedy(&problem).into_plan(&problem))
}

fn greedy(problem: &PickProblem) -> Best {
    greedy_from(problem, Partial { mask: 0, last: 0, t: 0, gained: 0.0, picks: Vec::new() })
}

/// [`greedy`] on from the partial order `at` (its plans extend it).
fn greedy_from(problem: &PickProblem, mut at: Partial) -> Best {
    // On from a partial order, its plans are those that begin with it,
    // worse than picking nothing or not.
    let mut best =
        if at.picks.is_empty() { Best::nothing(problem) } else { Best::of(problem, &at) };
    loop {
        let score = |c: &Partial| problem.weight(c.last) / f64::from((c.t - at.t).max(1));
        let next = extend(problem, &at)
            .filter(|c| problem.weight(c.last) > 0.0)
            .max_by(|a, b| score(a).total_cmp(&score(b)).then(b.t.cmp(&a.t)));
        let Some(next) = next else { break };
        best.consider(problem, &next);
        at = next;
    }
    best
}

/// Beam search over orders of picks, `width` partial orders kept a depth
/// (at least 1), ranked by the weight gained plus the time left at the
/// greedy plan's rate of weight per step; the greedy plan is a candidate
/// too, so the beam never returns less than greedy.
pub fn beam_plan(
    config: &WorldConfig,
    weights: &[f32],
    layout: &Layout,
    width: usize,
) -> Result<OraclePlan, EnvError> {
    let problem = checked(config, weights, layout)?;
    let start = Partial { mask: 0, last: 0, t: 0, gained: 0.0, picks: Vec::new() };
    Ok(beam(&problem, start, width).into_plan(&problem))
}

/// [`beam_plan`]'s search on from the partial order `start` (its plans
/// extend it; the greedy plan on from it is a candidate too).
fn beam(problem: &PickProblem, start: Partial, width: usize) -> Best {
    let mut best = greedy_from(problem, start.clone());
    let greedy_gained: f64 = best.picks.iter().map(|&j| problem.weight(j)).sum();
    let greedy_time = best.picks.iter().enumerate().fold(0u32, |t, (i, &j)| {
        t + if i == 0 { problem.to_fruit[j] } else { problem.between[best.picks[i - 1]][j] }
    });
    let rate = if greedy_time > 0 { greedy_gained / f64::from(greedy_time) } else { 0.0 };
    let max_steps = problem.max_steps();
    let promise = |p: &Partial| p.gained + rate * f64::from(max_steps - p.t);
    let mut beam = vec![start];
    while !beam.is_empty() {
        // One child per (set, last fruit): the earliest.
        let mut children: HashMap<(u128, usize), Partial> = HashMap::new();
        for p in &beam {
            for c in extend(problem, p) {
                best.consider(problem, &c);
                let slot = children.entry((c.mask, c.last)).or_insert_with(|| c.clone());
                if c.t < slot.t {
                    *slot = c;
                }
            }
        }
        let mut next: Vec<Partial> = children.into_values().collect();
        // Ties by the order of picks, so the plan does not depend on hashing.
        next.sort_by(|a, b| {
            promise(b).total_cmp(&promise(a)).then(a.t.cmp(&b.t)).then(a.picks.cmp(&b.picks))
        });
        next.truncate(width.max(1));
        beam = next;
    }
    best
}

/// Of the fruits `candidates` (indices among [`FruitWorld::fruits`], best
/// first), the one to go for now in `world`'s episode under `weights`: the
/// one whose plan of picking it first and then going on is worth the most,
/// planned from the state as it is (as [`next_target`] plans), going on
/// greedily ([`greedy_plan`]'s rule) with `width` 0, else by the beam
/// search of that width. The first candidate wins ties. A rollout
/// (Bertsekas' rollout algorithm, the planner its base policy) over the
/// candidates a robot proposes: the episode's path costs are computed once
/// (most of its time), then each candidate's greedy rollout costs
/// O(fruits²). `None`: no candidate is worth picking.
pub fn rollout_target(
    world: &FruitWorld,
    weights: &[f32],
    candidates: &[usize],
    width: usize,
) -> Result<Option<usize>, EnvError> {
    let left = state_left(world);
    let layout = world.layout();
    let problem = checked(&left, weights, &layout)?;
    let mut best: Option<(f64, usize)> = None;
    for &candidate in candidates {
        let Some(j) = problem.relevant.iter().position(|&i| i == candidate) else { continue };
        // (The state's basket has room for one at least: `state_left`.)
        let t = problem.to_fruit[j];
        if t > problem.max_steps() {
            continue;
        }
        let start = Partial { mask: 1 << j, last: j, t, gained: problem.weight(j), picks: vec![j] };
        let value = if width == 0 {
            greedy_from(&problem, start).value
        } else {
            beam(&problem, start, width).value
        };
        if best.is_none_or(|(v, _)| value > v + 1e-9) {
            best = Some((value, candidate));
        }
    }
    Ok(best.map(|(_, c)| c))
}

/// The world of what is left of `world`'s episode: its steps left and the
/// room left in its basket (at least 1 of each, as a world needs).
fn state_left(world: &FruitWorld) -> WorldConfig {
    let episode = world.episode();
    let config = world.config();
    let picked: u32 = episode.picks.iter().sum();
    WorldConfig {
        max_steps: config.max_steps.saturating_sub(episode.length).max(1),
        capacity: config.capacity.map(|c| c.saturating_sub(picked).max(1)),
        ..config.clone()
    }
}

/// Who plans an episode.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Planner {
    /// The exact programme (at most [`crate::oracle::MAX_ORACLE_FRUITS`] fruits worth picking).
    Oracle,
    /// [`greedy_plan`].
    Greedy,
    /// [`beam_plan`] of this width.
    Beam(usize),
    /// The oracle where it can plan the episode (or the state), else the
    /// beam search of this width.
    OracleElseBeam(usize),
}

impl Planner {
    /// Its plan of `layout` in `config` with pick rewards `weights`.
    pub fn plan(
        self,
        config: &WorldConfig,
        weights: &[f32],
        layout: &Layout,
    ) -> Result<OraclePlan, EnvError> {
        match self {
            Planner::Oracle => optimal_plan(config, weights, layout),
            Planner::Greedy => greedy_plan(config, weights, layout),
            Planner::Beam(width) => beam_plan(config, weights, layout, width),
            Planner::OracleElseBeam(width) => match optimal_plan(config, weights, layout) {
                Err(EnvError::OracleTooManyFruits { .. }) => {
                    beam_plan(config, weights, layout, width)
                }
                exact => exact,
            },
        }
    }
}

/// What `planner` would do now in `world`'s episode, for pick rewards
/// `weights`: it plans from the state as it is ([`next_target`]) and takes
/// a step along a shortest path to the plan's first pick, or picks when the
/// robot is on it ([`Moves::toward`]). With no pick worth making it does
/// nothing ([`Moves::idle`]). The action an imitation learner is taught
/// (the oracle as teacher), and how a planner acts in a world. It does not
/// wait on purpose, so with a positive step reward a plan that ends the
/// episode early may return less than planned.
pub fn next_action(
    world: &FruitWorld,
    weights: &[f32],
    planner: Planner,
) -> Result<Action, EnvError> {
    let target = next_target(world, weights, planner)?;
    let moves = Moves::new(world);
    Ok(target.map_or(moves.idle(), |t| moves.toward(t)))
}

/// The fruit `planner` would go for first now in `world`'s episode (its
/// index among [`FruitWorld::fruits`]), planning from the state as it is:
/// the fruits left, the steps left, the room left in the basket. `None`:
/// no pick is worth making.
pub fn next_target(
    world: &FruitWorld,
    weights: &[f32],
    planner: Planner,
) -> Result<Option<usize>, EnvError> {
    let plan = planner.plan(&state_left(world), weights, &world.layout())?;
    Ok(plan.picks.first().copied())
}

/// How the robot moves toward each fruit from where it stands: the first
/// of up, down, left, right that gets nearer along the walls' shortest
/// paths, or a pick on the fruit's own cell. One breadth-first search from
/// each open neighbour serves every fruit.
#[derive(Debug, Clone)]
pub struct Moves {
    agent: Cell,
    width: usize,
    /// Path lengths from the robot, and from each neighbour (none: the
    /// border or a wall), in action order.
    here: Vec<u32>,
    next: [(Action, Option<Vec<u32>>); 4],
    /// The fruits' cells, in the world's order.
    targets: Vec<Cell>,
    /// What doing nothing is here.
    idle: Action,
}

impl Moves {
    /// The moves from the robot's cell in `world` now.
    pub fn new(world: &FruitWorld) -> Self {
        let config = world.config();
        let agent = world.agent();
        let next = neighbours(config, agent).map(|(action, cell)| {
            let open = cell.filter(|c| !world.is_wall(c.0, c.1));
            (action, open.map(|c| distances(config, c)))
        });
        Self {
            agent,
            width: config.width,
            here: distances(config, agent),
            next,
            targets: world.fruits().map(|(cell, _)| cell).collect(),
            idle: idle(world, agent),
        }
    }

    /// The step toward the fruit at `cell` (a pick on the robot's own
    /// cell; a pick, which does nothing, if it cannot be reached).
    pub fn toward_cell(&self, cell: Cell) -> Action {
        if cell == self.agent {
            return Action::Pick;
        }
        let i = cell.1 as usize * self.width + cell.0 as usize;
        let here = self.here[i];
        self.next
            .iter()
            .find(|(_, d)| d.as_ref().is_some_and(|d| d[i] < here))
            .map_or(Action::Pick, |(action, _)| *action)
    }

    /// The path's length from the robot to `cell` around the walls
    /// (`u32::MAX`: it cannot be reached).
    pub fn path_to(&self, cell: Cell) -> u32 {
        self.here.get(cell.1 as usize * self.width + cell.0 as usize).copied().unwrap_or(u32::MAX)
    }

    /// The step toward the `target`th of the fruits the world had when
    /// these moves were read (a pick if there is no such fruit).
    pub fn toward(&self, target: usize) -> Action {
        self.targets.get(target).map_or(Action::Pick, |&c| self.toward_cell(c))
    }

    /// An action that picks nothing: a pick on an empty cell, else a step
    /// to an empty cell (or into the border or a wall, which stays put).
    pub fn idle(&self) -> Action {
        self.idle
    }
}

/// The cells a move from `at` leads to, in action order (none: the border).
fn neighbours(config: &WorldConfig, at: Cell) -> [(Action, Option<Cell>); 4] {
    let (x, y) = (at.0, at.1);
    let (w, h) = (config.width as u32, config.height as u32);
    [
        (Action::Up, (y > 0).then(|| Cell(x, y - 1))),
        (Action::Down, (y + 1 < h).then(|| Cell(x, y + 1))),
        (Action::Left, (x > 0).then(|| Cell(x - 1, y))),
        (Action::Right, (x + 1 < w).then(|| Cell(x + 1, y))),
    ]
}

/// See [`Moves::idle`].
fn idle(world: &FruitWorld, at: Cell) -> Action {
    if world.fruit_at(at.0, at.1).is_none() {
        return Action::Pick;
    }
    neighbours(world.config(), at)
        .into_iter()
        .find(|&(_, cell)| {
            cell.is_none_or(|c| world.is_wall(c.0, c.1) || world.fruit_at(c.0, c.1).is_none())
        })
        .map_or(Action::Pick, |(action, _)| action)
}

#[cfg(test)]
mod tests;
