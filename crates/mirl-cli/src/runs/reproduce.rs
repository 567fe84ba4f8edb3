//! `mirl reproduce` (the paper's experiment, whole or a shard) and what it
//! prints of its results.

use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};
use mirl::Config;
use mirl::experiment::paper;

use super::*;
use crate::progress::Bars;
use crate::written::Written;

/// `mirl reproduce`.
#[derive(clap::Args)]
pub struct ReproduceArgs {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Run this many seeds instead of the config's.
    #[arg(long)]
    pub seeds: Option<usize>,
    #[command(flatten)]
    pub run: RunArgs,
}

impl ReproduceArgs {
    pub fn run(&self) -> Result<()> {
        let mut config = self.config.load()?;
        if let Some(n) = self.seeds {
            config.experiment.seeds = n;
            config.validate().map_err(|e| anyhow::anyhow!("--seeds: {e}"))?;
        }
        reproduce(&config, &self.run.out, &self.run.shard.parse()?, self.run.quiet)
    }
}

pub fn reproduce(config: &Config, out: &Path, placement: &Placement, quiet: bool) -> Result<()> {
    let exp = &config.experiment;
    let dir = placement.dir(out, &exp.name);
    if let Some(shard) = placement.shard {
        return run_shard(
            "mirl reproduce",
            &dir,
            shard,
            exp.pretrain_steps + 2 * exp.personalise_steps,
            quiet,
            |shard, bars| paper::run_shard(config, &dir, shard, bars),
            |shard| paper::shard_seeds(config, shard),
        );
    }
    let start = Instant::now();
    let written = Written::start();
    let total = exp.seeds as u64 * (exp.pretrain_steps + 2 * exp.personalise_steps);
    println!(
        "mirl reproduce: {} seeds x (pre-train {} + fine-tune {} + baseline {} env steps) into {}",
        exp.seeds,
        exp.pretrain_steps,
        exp.personalise_steps,
        exp.personalise_steps,
        dir.display()
    );
    let bars = Bars::new(total, quiet);
    let results = paper::run(config, &dir, &bars);
    bars.finish();
    let results = results.with_context(|| format!("the run in {} stopped", dir.display()))?;
    println!("\nDone in {:.1} s. Results in {}:", start.elapsed().as_secs_f64(), dir.display());
    written.print(&dir);
    print_results(&results);
    Ok(())
}

pub(super) fn print_results(results: &paper::Results) {
    let a = &results.aggregate;
    println!();
    for t in &a.mean_curve_thresholds {
        let show =
            |r: Option<f64>| r.map_or_else(|| "not reached".to_string(), |v| format!("{v:.2}x"));
        println!(
            "  steps to {:>3.0} % of the baseline's final return: baseline/fine-tune {} ({} with pre-training counted)",
            100.0 * t.level,
            show(t.ratio),
            show(t.ratio_with_pretraining)
        );
    }
    if let Some(d) = paper::of_robot(&a.distributions, paper::Robot::Finetuned) {
        let shares: Vec<String> = d.iter().map(|v| format!("{:.1}", 100.0 * v)).collect();
        println!(
            "  fine-tuned distribution {} % (paper 51.4 / 27.3 / 21.3, intended 60 / 30 / 10)",
            shares.join(" / ")
        );
    }
    if let Some(Some(f)) = paper::of_robot(&a.oracle_fraction, paper::Robot::Finetuned) {
        println!(
            "  fine-tuned return: {:.1} % of the oracle's (the best return of each episode)",
            100.0 * f.mean
        );
    }
    if !a.failed_seeds.is_empty() {
        println!("  failed seeds (named in summary.md): {:?}", a.failed_seeds);
    }
}
