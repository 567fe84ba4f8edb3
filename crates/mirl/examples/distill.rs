//! Distil a robot for any preference from the planner (DAgger) and measure
//! it told the truth on held-out profiles:
//!
//! ```sh
//! cargo run --release -p mirl --example distill -- CONFIG [ROUNDS] [STATES_A_ROUND] [EPOCHS] [PROFILES] [SEED] [EVAL_CONFIG] [sum|sum-max]
//! ```
//!
//! CONFIG's `[world]` is the world it learns in, and it is measured there;
//! and in EVAL_CONFIG's, if given: another size or number of types
//! measures it zero-shot (`-`: none). The last argument pools the
//! entities by their sum (the default) or by sum and maximum. Prints each
//! round (states kept, loss, agreement with the planner, seconds), then %
//! of the oracle (or of the
//! beam search past its reach) told each profile's true weights: pooled
//! (ratio of means), the median profile and the mean over profiles.

use std::path::PathBuf;

use mirl::Config;
use mirl::distill::{DistillConfig, distill, told_truth};
use mirl_env::WeightRange;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.first().map(PathBuf::from) else {
        return Err(
            "usage: distill CONFIG [ROUNDS] [STATES] [EPOCHS] [PROFILES] [SEED] [EVAL_CONFIG] [sum|sum-max]"
                .into(),
        );
    };
    let number = |i: usize, default: usize| args.get(i).map_or(Ok(default), |a| a.parse());
    let config = Config::load(&path)?;
    let distill_config = DistillConfig {
        rounds: number(1, 4)?,
        states_per_round: number(2, 20_000)?,
        epochs: number(3, 3)?,
        max_pool: match args.get(7).map(String::as_str) {
            None | Some("sum") => false,
            Some("sum-max") => true,
            Some(other) => return Err(format!("{other:?}: pool by sum or sum-max").into()),
        },
        ..DistillConfig::default()
    };
    let profiles_n = number(4, 50)?;
    let seed = number(5, 0)? as u64;
    let (net, _) = distill(&config.world, &distill_config, seed, |r| {
        println!(
            "round {}: {} states, loss {:.3}, agreement {:.1} %, {:.0} s",
            r.round,
            r.states,
            r.loss,
            100.0 * r.agreement,
            r.seconds
        );
    })?;
    let mut worlds = vec![(path.display().to_string(), config.world.clone())];
    if let Some(other) = args.get(6).filter(|a| *a != "-") {
        worlds.push((other.clone(), Config::load(&PathBuf::from(other))?.world));
    }
    for (name, world) in worlds {
        let k = world.fruit_type_count();
        let profiles: Vec<Vec<f32>> =
            mirl::profiles::held_out(WeightRange::default(), k, profiles_n, seed + 1)
                .into_iter()
                .filter(|w| w.iter().any(|&v| v > 0.0))
                .collect();
        let start = std::time::Instant::now();
        let view = distill_config.view;
        let (pooled, per) = told_truth(&net, &world, view, &profiles, 20, 64, seed)?;
        let mut sorted: Vec<f64> = per.iter().copied().filter(|v| v.is_finite()).collect();
        sorted.sort_by(f64::total_cmp);
        let median = sorted.get(sorted.len() / 2).copied().unwrap_or(f64::NAN);
        let mean = sorted.iter().sum::<f64>() / sorted.len().max(1) as f64;
        println!(
            "{name}: told the truth, {} profiles x 20 episodes: pooled {pooled:.1} %, median \
             profile {median:.1} %, mean over profiles {mean:.1} % ({:.0} s)",
            profiles.len(),
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
