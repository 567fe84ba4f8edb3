//! Distil a robot for any preference from the planner (DAgger) and measure
//! it told the truth on held-out profiles, in its world and others:
//!
//! ```sh
//! cargo run --release -p mirl --example distill -- CONFIG [SEED] [EVAL_CONFIG ...]
//! ```
//!
//! CONFIG's `[distill]` says how (its `worlds`, if any, is the curriculum)
//! and its `[world]` is where it is measured; each EVAL_CONFIG's `[world]`
//! measures it too (another size or number of types: zero-shot, unless
//! the curriculum covers it). Prints each round (states kept, loss,
//! agreement with the planner, seconds), then % of the oracle (or of the
//! beam search past its reach) told each of 50 held-out profiles' true
//! weights, 20 episodes each: pooled (ratio of sums), the median profile
//! and the mean over profiles. `mirl pretrain --recipe distill` is the
//! command; this example is its side-by-side bench.

use std::path::PathBuf;

use mirl::Config;
use mirl::distill::{distill, measure_told_truth};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(path) = args.first().map(PathBuf::from) else {
        return Err("usage: distill CONFIG [SEED] [EVAL_CONFIG ...]".into());
    };
    let config = Config::load(&path)?;
    let seed: u64 = args.get(1).map_or(Ok(0), |a| a.parse())?;
    let (robot, _) = distill(&config.world, &config.distill, seed, config.to_toml(), |r| {
        let told = r.told_truth.map_or(String::new(), |t| format!(", {t:.1} % of the oracle"));
        println!(
            "round {}: {} states, loss {:.3}, agreement {:.1} %{told}, {:.0} s",
            r.round,
            r.states,
            r.loss,
            100.0 * r.agreement,
            r.seconds
        );
    })?;
    let mut worlds = vec![(path.display().to_string(), config.world.clone())];
    for other in args.iter().skip(2) {
        worlds.push((other.clone(), Config::load(&PathBuf::from(other))?.world));
    }
    for (name, world) in worlds {
        let start = std::time::Instant::now();
        let told = measure_told_truth(&robot, &world, config.distill.weights, 50, 20, 64, seed)?;
        let seen =
            if robot.trained_on.outside(&world).is_empty() { "trained on" } else { "zero-shot" };
        println!(
            "{name} ({seen}): told the truth, {} profiles x 20 episodes: pooled {:.1} %, median \
             profile {:.1} %, mean over profiles {:.1} %, lowest {:.1} % ({:.0} s)",
            told.profiles,
            told.pooled,
            told.median,
            told.mean,
            told.lowest,
            start.elapsed().as_secs_f64()
        );
    }
    Ok(())
}
