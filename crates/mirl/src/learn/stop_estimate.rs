//! Has the robot learnt enough? The stop estimate: from an `infer`
//! posterior and the planner, the % of the oracle the robot would reach if
//! teaching stopped now (issue 27).
//!
//! If teaching stopped, the robot would act told the posterior mean, so on
//! an episode it earns what the plan for the mean earns under the person's
//! true w, against the plan for w itself. The true w is unknown, but the
//! posterior says what it may be: for each of `draws` w drawn from it
//! (systematic draws, by weight), the plans for the mean and for w on the
//! same `layouts` episodes give that w's % of oracle (a ratio of means
//! over the episodes, as the studies measure a robot), and the estimate is
//! their posterior median (the guess of least expected absolute error; a
//! mean would be the hostage of a w whose optimum is tiny, where a wrong
//! plan's % is hundreds below zero); `at_least` is their lower
//! `1 - confidence` quantile (the posterior's chance that the robot
//! reaches it is `confidence`). A w that likes nothing (its optimum is to pick nothing,
//! so its % is undefined) is left out, as the studies leave such profiles
//! out. The planner is the exact one where it can plan the episode, else
//! a beam search, so the estimate is of the planner told the mean: a robot
//! that acts as its planner (the distilled robots, 99.7 % of it) reaches it.
//!
//! The layouts are drawn once, from the estimator's seed, so estimates at
//! two moments of a session are on the same episodes and differ by the
//! belief alone; the draws come from a stream of the seed and the signals
//! so far, so the same belief gives the same estimate.

use mirl_env::planner::Planner;
use mirl_env::{EnvError, FruitWorld, Layout, WorldConfig};
use rand::SeedableRng;
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one};
use crate::base::streams::Stream;
use crate::learn::infer::Posterior;

/// The beam width of the planner past the oracle's reach.
const BEAM_WIDTH: usize = 64;

/// How the stop estimate is made (`[session.stop_estimate]`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct StopEstimateConfig {
    /// Weights drawn from the posterior.
    pub draws: usize,
    /// Episodes each draw's % is measured on.
    pub layouts: usize,
    /// The posterior chance that the robot reaches `at_least`.
    pub confidence: f64,
}

impl Default for StopEstimateConfig {
    fn default() -> Self {
        Self { draws: 64, layouts: 16, confidence: 0.9 }
    }
}

impl StopEstimateConfig {
    /// Checks every field.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_least_one("draws", self.draws as u64)?;
        at_least_one("layouts", self.layouts as u64)?;
        if !(self.confidence > 0.0 && self.confidence < 1.0) {
            return Err(FieldError::new(
                "confidence",
                "a probability strictly between 0 and 1",
                self.confidence,
            ));
        }
        Ok(())
    }
}

/// The estimate at one moment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct StopEstimate {
    /// The posterior median of the % of the oracle (as a fraction) the
    /// robot would reach told the posterior mean.
    pub median: f64,
    /// The posterior's lower `1 - confidence` quantile of it.
    pub at_least: f64,
    /// That chance.
    pub confidence: f64,
    /// The posterior's chance that the person likes something (the share
    /// of draws the estimate is over).
    pub likes_something: f64,
}

/// Makes stop estimates for one world, on episodes of its own.
#[derive(Debug, Clone)]
pub struct StopEstimator {
    config: StopEstimateConfig,
    world: WorldConfig,
    layouts: Vec<Layout>,
    seed: u64,
}

impl StopEstimator {
    /// An estimator for `world`, its episodes and draws from `seed`.
    pub fn new(
        world: &WorldConfig,
        config: StopEstimateConfig,
        seed: u64,
    ) -> Result<Self, EnvError> {
        let first = Stream::StopEstimateLayouts.seed(seed);
        let layouts = FruitWorld::starting_layouts(world, first, config.layouts)?;
        Ok(Self { config, world: world.clone(), layouts, seed })
    }

    /// The episodes it measures on.
    pub fn layouts(&self) -> &[Layout] {
        &self.layouts
    }

    /// The estimate for `belief` (none when no draw likes anything).
    pub fn estimate(&self, belief: &Posterior) -> Result<Option<StopEstimate>, EnvError> {
        let told: Vec<f32> = belief.mean().iter().map(|&w| w as f32).collect();
        let mut rng = Pcg64Mcg::seed_from_u64(
            Stream::StopEstimateDraws { signals: belief.signals() }.seed(self.seed),
        );
        let draws = belief.draws(self.config.draws, &mut rng);
        self.estimate_for(&told, &draws)
    }

    /// The estimate for a robot told `told`, the person's w being one of
    /// `draws` (equally likely).
    pub fn estimate_for(
        &self,
        told: &[f32],
        draws: &[Vec<f32>],
    ) -> Result<Option<StopEstimate>, EnvError> {
        let planner = Planner::OracleElseBeam(BEAM_WIDTH);
        let plans = self
            .layouts
            .iter()
            .map(|layout| planner.plan(&self.world, told, layout))
            .collect::<Result<Vec<_>, _>>()?;
        let mut fractions = Vec::with_capacity(draws.len());
        for w in draws {
            let mut got = 0.0;
            let mut best = 0.0;
            for (layout, plan) in self.layouts.iter().zip(&plans) {
                got += plan.value_under(&self.world, layout, w);
                best += planner.plan(&self.world, w, layout)?.value;
            }
            if best > 1e-9 {
                fractions.push(got / best);
            }
        }
        Ok(summarise(&mut fractions, draws.len(), self.config.confidence))
    }
}

/// The median and lower `1 - confidence` quantile of `fractions` (of `of`
/// draws in all), none when empty.
fn summarise(fractions: &mut [f64], of: usize, confidence: f64) -> Option<StopEstimate> {
    if fractions.is_empty() {
        return None;
    }
    fractions.sort_by(f64::total_cmp);
    let n = fractions.len();
    let median = (fractions[(n - 1) / 2] + fractions[n / 2]) / 2.0;
    // The lower quantile, conservatively: the largest value at most a
    // `1 - confidence` share of the draws fall below.
    let below = ((1.0 - confidence) * n as f64 + 1e-9).floor() as usize;
    let at_least = fractions[below.min(n - 1)];
    Some(StopEstimate { median, at_least, confidence, likes_something: n as f64 / of as f64 })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::infer::InferConfig;
    use mirl_env::{Cell, oracle::optimal_plan};

    fn world() -> WorldConfig {
        WorldConfig::default()
    }

    #[test]
    fn told_the_truth_it_is_sure_of_the_oracle() {
        let e = StopEstimator::new(&world(), StopEstimateConfig::default(), 7).unwrap();
        let w = vec![0.6, 0.3, 0.1];
        let s = e.estimate_for(&w, &[w.clone(), w.clone()]).unwrap().unwrap();
        assert!((s.median - 1.0).abs() < 1e-12 && (s.at_least - 1.0).abs() < 1e-12, "{s:?}");
        assert_eq!(s.likes_something, 1.0);
    }

    #[test]
    fn a_wrong_guess_is_scored_by_hand() {
        // One episode; the person likes only blueberries, the robot is
        // told to like only strawberries: it picks the strawberries (worth
        // nothing to them) and earns 0 % of the blueberries' optimum.
        let config = StopEstimateConfig { layouts: 1, ..StopEstimateConfig::default() };
        let e = StopEstimator::new(&world(), config, 3).unwrap();
        let likes_blue = vec![-0.5, -0.5, 1.0];
        let told = vec![1.0, -0.5, -0.5];
        let layout = &e.layouts()[0];
        let planned = optimal_plan(&world(), &told, layout).unwrap();
        let strawberries_in_blue = planned.value_under(&world(), layout, &likes_blue);
        let best = optimal_plan(&world(), &likes_blue, layout).unwrap().value;
        let s = e.estimate_for(&told, &[likes_blue.clone(), told.clone()]).unwrap().unwrap();
        let by_hand = strawberries_in_blue / best;
        assert!(by_hand < 0.0, "picking only disliked fruit is worth less than nothing");
        assert!((s.median - (by_hand + 1.0) / 2.0).abs() < 1e-12, "{s:?}");
        // Of two draws, the lower 10 % quantile is the worse one.
        assert!((s.at_least - by_hand).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn a_draw_that_likes_nothing_is_left_out_and_counted() {
        let e = StopEstimator::new(&world(), StopEstimateConfig::default(), 1).unwrap();
        let w = vec![0.6, 0.3, 0.1];
        let nothing = vec![-0.2, -0.3, -0.1];
        let s = e.estimate_for(&w, &[w.clone(), nothing.clone()]).unwrap().unwrap();
        assert_eq!(s.median, 1.0);
        assert_eq!(s.likes_something, 0.5);
        assert!(e.estimate_for(&w, &[nothing]).unwrap().is_none());
    }

    #[test]
    fn the_quantile_leaves_a_tenth_below_it() {
        let mut f: Vec<f64> = (0..20).map(|i| f64::from(i) / 20.0).collect();
        f.reverse();
        let s = summarise(&mut f, 20, 0.9).unwrap();
        // 2 of 20 fall below 0.1.
        assert_eq!(s.at_least, 0.1);
        assert!((s.median - 0.475).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn estimates_repeat_and_a_fresh_belief_is_unsure() {
        let infer = InferConfig { particles: 512, ..InferConfig::default() };
        let belief = Posterior::new(infer, 3, 11).unwrap();
        let e = StopEstimator::new(&world(), StopEstimateConfig::default(), 5).unwrap();
        let a = e.estimate(&belief).unwrap().unwrap();
        let b = e.estimate(&belief).unwrap().unwrap();
        assert_eq!(a, b);
        // Knowing nothing, the prior's mean is a poor guess for most w.
        assert!(a.median < 0.6 && a.at_least < a.median, "{a:?}");
        assert!(a.likes_something > 0.6 && a.likes_something < 1.0, "{a:?}");
    }

    #[test]
    fn the_layouts_are_the_seed_s() {
        let a = StopEstimator::new(&world(), StopEstimateConfig::default(), 5).unwrap();
        let b = StopEstimator::new(&world(), StopEstimateConfig::default(), 6).unwrap();
        assert_eq!(a.layouts().len(), 16);
        assert_ne!(a.layouts()[0], b.layouts()[0]);
        let agent_cells: Vec<Cell> = a.layouts().iter().map(|l| l.agent).collect();
        assert!(agent_cells.windows(2).any(|p| p[0] != p[1]), "episodes differ");
    }

    #[test]
    fn bad_settings_name_the_field() {
        let bad = StopEstimateConfig { confidence: 1.0, ..StopEstimateConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("confidence"));
        let bad = StopEstimateConfig { draws: 0, ..StopEstimateConfig::default() };
        assert!(bad.validate().unwrap_err().to_string().contains("draws"));
    }
}
