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

use crate::config::WorldConfig;
use crate::env::Layout;
use crate::error::EnvError;
use crate::oracle::{OraclePlan, PickProblem};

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

    /// Takes `p` if its value beats the best.
    fn consider(&mut self, problem: &PickProblem, p: &Partial) {
        let (value, terminated, steps) = problem.value_of(p.picks.len(), p.gained, p.last, p.t);
        if value > self.value + 1e-9 {
            *self = Best { value, picks: p.picks.clone(), steps, terminated };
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
    let mut best = Best::nothing(problem);
    let mut at = Partial { mask: 0, last: 0, t: 0, gained: 0.0, picks: Vec::new() };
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
    let mut best = greedy(&problem);
    let greedy_gained: f64 = best.picks.iter().map(|&j| problem.weight(j)).sum();
    let greedy_time = best.picks.iter().enumerate().fold(0u32, |t, (i, &j)| {
        t + if i == 0 { problem.to_fruit[j] } else { problem.between[best.picks[i - 1]][j] }
    });
    let rate = if greedy_time > 0 { greedy_gained / f64::from(greedy_time) } else { 0.0 };
    let max_steps = problem.max_steps();
    let promise = |p: &Partial| p.gained + rate * f64::from(max_steps - p.t);
    let mut beam = vec![Partial { mask: 0, last: 0, t: 0, gained: 0.0, picks: Vec::new() }];
    while !beam.is_empty() {
        // One child per (set, last fruit): the earliest.
        let mut children: HashMap<(u128, usize), Partial> = HashMap::new();
        for p in &beam {
            for c in extend(&problem, p) {
                best.consider(&problem, &c);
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
    Ok(best.into_plan(&problem))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Cell;
    use crate::oracle::optimal_plan;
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
}
