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
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};
    use rand_pcg::Pcg64Mcg;

    /// A layout of `fruits` fruits of `k` types on distinct cells, the
    /// robot on an empty one.
    fn layout(config: &WorldConfig, fruits: usize, rng: &mut Pcg64Mcg) -> Layout {
        let (w, h) = (config.width as u32, config.height as u32);
        let mut cells: Vec<Cell> =
            (0..w * h).map(|i| Cell(i % w, i / w)).filter(|c| !config.walls.contains(c)).collect();
        for i in (1..cells.len()).rev() {
            cells.swap(i, rng.random_range(0..=i));
        }
        let k = config.fruit_type_count();
        Layout { agent: cells[0], fruits: (0..fruits).map(|i| (cells[i + 1], i % k)).collect() }
    }

    fn worlds() -> Vec<(WorldConfig, usize)> {
        let paper = WorldConfig::default();
        let walled = WorldConfig {
            width: 6,
            height: 6,
            walls: vec![Cell(2, 1), Cell(2, 2), Cell(2, 3), Cell(4, 4)],
            max_steps: 20,
            step_reward: -0.05,
            ..WorldConfig::default()
        };
        let basket = WorldConfig { capacity: Some(3), ..WorldConfig::default() };
        vec![(paper, 9), (walled, 7), (basket, 8)]
    }

    #[test]
    fn neither_heuristic_beats_the_oracle_and_a_wide_beam_equals_it() {
        let mut rng = Pcg64Mcg::seed_from_u64(11);
        for (config, fruits) in worlds() {
            let k = config.fruit_type_count();
            for _ in 0..40 {
                let weights: Vec<f32> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
                let layout = layout(&config, fruits, &mut rng);
                let exact = optimal_plan(&config, &weights, &layout).unwrap().value;
                let greedy = greedy_plan(&config, &weights, &layout).unwrap();
                let narrow = beam_plan(&config, &weights, &layout, 4).unwrap();
                let wide = beam_plan(&config, &weights, &layout, 1 << 16).unwrap();
                let case = format!("{config:?} {weights:?} {layout:?}");
                assert!(greedy.value <= exact + 1e-9, "greedy beats the oracle: {case}");
                assert!(narrow.value + 1e-9 >= greedy.value, "beam below greedy: {case}");
                assert!(narrow.value <= wide.value + 1e-9, "{case}");
                // Every (set, last) kept: the exact programme's states.
                assert!((wide.value - exact).abs() < 1e-9, "{} vs {exact}: {case}", wide.value);
                // A plan's value is what its picks are worth by the oracle's rule.
                let again = wide.value_under(&config, &layout, &weights);
                assert!((again - wide.value).abs() < 1e-9, "{case}");
            }
        }
    }

    #[test]
    fn the_heuristics_plan_past_the_oracles_reach() {
        // 20x20, 40 fruits of 4 types, a wall: the oracle refuses, they plan.
        let config = WorldConfig {
            width: 20,
            height: 20,
            fruit_types: ["strawberry", "apple", "blueberry", "pear"].map(String::from).to_vec(),
            fruits_per_type: 10,
            max_steps: 120,
            walls: (2..18).map(|y| Cell(10, y)).collect(),
            ..WorldConfig::default()
        };
        let mut rng = Pcg64Mcg::seed_from_u64(3);
        let layout = layout(&config, 40, &mut rng);
        let weights = [1.0, 0.6, 0.3, 0.1];
        assert!(matches!(
            optimal_plan(&config, &weights, &layout),
            Err(EnvError::OracleTooManyFruits { .. })
        ));
        let greedy = greedy_plan(&config, &weights, &layout).unwrap();
        let beam = beam_plan(&config, &weights, &layout, 64).unwrap();
        assert!(greedy.value > 0.0 && !greedy.picks.is_empty());
        assert!(beam.value >= greedy.value, "{} < {}", beam.value, greedy.value);
        // Same input, same plan.
        assert_eq!(beam, beam_plan(&config, &weights, &layout, 64).unwrap());
    }

    #[test]
    fn bad_weights_are_refused_by_name() {
        let config = WorldConfig::default();
        let layout = Layout { agent: Cell(0, 0), fruits: vec![(Cell(1, 1), 2)] };
        let err = greedy_plan(&config, &[1.0, 0.5], &layout).unwrap_err().to_string();
        assert!(err.contains("2 weights for 3 fruit types"), "{err}");
    }

    /// The return of acting by `planner` from `world`'s state to the episode's end.
    fn act(world: &mut FruitWorld, weights: &[f32], planner: Planner) -> f64 {
        use crate::env::Env;
        let mut obs = vec![0.0; world.observation_len()];
        let mut earned = 0.0f64;
        loop {
            let action = next_action(world, weights, planner).unwrap();
            let step = world.step(action.index(), &mut obs).unwrap();
            earned += f64::from(step.reward);
            if step.done() {
                return earned;
            }
        }
    }

    #[test]
    fn acting_by_the_oracle_step_by_step_returns_its_plan() {
        // The labels an imitation learner is taught: followed from the
        // start, replanning every step, they earn what the oracle planned.
        use crate::env::Env;
        use crate::task::Task;
        let mut rng = Pcg64Mcg::seed_from_u64(17);
        for (config, _) in worlds() {
            let k = config.fruit_type_count();
            for episode in 0..15 {
                let weights: Vec<f32> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
                let task = Task::new("t", weights.clone(), vec![0.0; k], k).unwrap();
                let mut world = FruitWorld::new(&config, &task).unwrap();
                let mut obs = vec![0.0; world.observation_len()];
                world.reset(Some(episode), &mut obs).unwrap();
                let planned = optimal_plan(&config, &weights, &world.layout()).unwrap().value;
                let earned = act(&mut world, &weights, Planner::Oracle);
                assert!(
                    (earned - planned).abs() < 1e-4,
                    "{config:?} {weights:?}: earned {earned}, planned {planned}"
                );
                // And the heuristics act too, never above it.
                world.reset(Some(episode), &mut obs).unwrap();
                let greedy = act(&mut world, &weights, Planner::Beam(8));
                assert!(greedy <= planned + 1e-4, "{greedy} > {planned}");
            }
        }
    }

    #[test]
    fn a_rollout_goes_for_the_candidate_whose_plan_is_worth_most() {
        // A row: the robot at x = 3, a half-liked fruit one step left, two
        // liked ones two and three steps right, 5 steps. Left first earns
        // 0.5 (the right ones are then out of time: 2 + 4 > 5); right first
        // earns both liked ones (3 + 2 = 5 steps): 2.0.
        use crate::task::Task;
        let config = WorldConfig { width: 7, height: 2, max_steps: 5, ..WorldConfig::default() };
        let weights = [1.0, 0.5, -1.0];
        let task = Task::new("t", weights.to_vec(), vec![0.0; 3], 3).unwrap();
        let mut world = FruitWorld::new(&config, &task).unwrap();
        let layout = Layout {
            agent: Cell(3, 0),
            fruits: vec![(Cell(2, 0), 1), (Cell(5, 0), 0), (Cell(6, 0), 0), (Cell(3, 1), 2)],
        };
        let mut obs = vec![0.0; crate::env::Env::observation_len(&world)];
        world.reset_to(&layout, &mut obs).unwrap();
        let target = |candidates: &[usize], width| {
            rollout_target(&world, &weights, candidates, width).unwrap()
        };
        for width in [0, 1, 4] {
            // The better plan wins though the worse candidate comes first.
            assert_eq!(target(&[0, 1], width), Some(1), "width {width}");
            assert_eq!(target(&[0, 2], width), Some(2), "width {width}: 6 then 5 is worth 2.0 too");
            // Only the candidates count: alone, the half-liked one is chosen.
            assert_eq!(target(&[0], width), Some(0));
            // A disliked fruit is never a candidate worth picking.
            assert_eq!(target(&[3], width), None);
            assert_eq!(target(&[3, 0], width), Some(0));
            // Picking the far one first leaves time for it alone: 1.0 < 2.0.
            assert_eq!(target(&[2, 1], width), Some(1));
        }
        // With time for every liked fruit in any order, the plans are worth
        // the same: the first candidate (the robot's favourite) wins.
        let config = WorldConfig { max_steps: 20, ..config };
        let mut world = FruitWorld::new(&config, &task).unwrap();
        world.reset_to(&layout, &mut obs).unwrap();
        for width in [0, 4] {
            assert_eq!(rollout_target(&world, &weights, &[2, 1, 0], width).unwrap(), Some(2));
            assert_eq!(rollout_target(&world, &weights, &[0, 1], width).unwrap(), Some(0));
        }
    }

    #[test]
    fn a_search_on_from_a_first_pick_plans_orders_that_begin_with_it() {
        // On from a first pick, the beam is worth at least that pick then
        // greedy (beam() on from an empty order is beam_plan, which the
        // tests above check against the oracle).
        let mut rng = Pcg64Mcg::seed_from_u64(5);
        for (config, fruits) in worlds() {
            let k = config.fruit_type_count();
            for _ in 0..20 {
                let weights: Vec<f32> = (0..k).map(|_| rng.random_range(-1.0..1.0)).collect();
                let layout = layout(&config, fruits, &mut rng);
                let problem = checked(&config, &weights, &layout).unwrap();
                for j in 0..problem.relevant.len() {
                    let t = problem.to_fruit[j];
                    if t > problem.max_steps() {
                        continue;
                    }
                    let first = Partial {
                        mask: 1 << j,
                        last: j,
                        t,
                        gained: problem.weight(j),
                        picks: vec![j],
                    };
                    let greedy = greedy_from(&problem, first.clone());
                    let searched = beam(&problem, first.clone(), 4);
                    assert!(searched.value + 1e-9 >= greedy.value);
                    // A rollout's plans begin with its candidate, even one
                    // worth less than picking nothing, and are worth at
                    // least the candidate alone.
                    assert_eq!(greedy.picks[0], j);
                    assert_eq!(searched.picks[0], j);
                    assert!(greedy.value + 1e-9 >= Best::of(&problem, &first).value);
                }
            }
        }
    }
}
