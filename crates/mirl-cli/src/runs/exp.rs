//! `mirl exp`: the list of experiments, learners and person models, and
//! the teachers and personalise experiments, whole or a shard.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use mirl::Config;
use mirl::experiment::personalise::Personalise;
use mirl::experiment::runner::{self, Experiment, Running};
use mirl::experiment::teachers::Teachers;

use super::*;
use crate::progress::Bars;
use crate::written::Written;

/// `mirl exp ...`.
#[derive(clap::Subcommand)]
pub enum ExpCommand {
    /// Print the experiments mirl can run, then the learners and the person models
    /// a study's config can name.
    List,
    /// Personalising by inference: a robot for any preference learns what a simulated
    /// person likes from their signals (% of oracle against signals and minutes).
    Personalise {
        /// The study's config: its [personalise] section, and pretrain_tasks set to
        /// any-preference (configs/personalise.toml).
        #[arg(long, short)]
        config: PathBuf,
        /// Take each seed's robot from an earlier run (`DIR/seed-<s>/pretrain.safetensors`)
        /// instead of pre-training it (sets the config's `personalise.pretrained`).
        #[arg(long)]
        pretrained: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
    /// The cost of personalisation: learners x starts x simulated people.
    Teachers {
        /// The study's config, its [teachers] section (default: the built-in
        /// config, which `configs/teachers.toml` spells out).
        #[arg(long, short)]
        config: Option<PathBuf>,
        #[command(flatten)]
        run: RunArgs,
    },
}

impl ExpCommand {
    pub fn run(&self) -> Result<()> {
        match self {
            ExpCommand::List => {
                let width = mirl::experiment::REGISTRY.iter().map(|(n, _)| n.len()).max();
                let width = width.unwrap_or(10);
                for (name, about) in mirl::experiment::REGISTRY {
                    println!("{name:<width$} {about}");
                }
                println!("\nLearners (a study's `learners`, `mirl teach --learner`):");
                for learner in mirl::Learner::known() {
                    let about = mirl::session::rules::entry(learner).map_or("", |e| e.about);
                    println!("  {:<8} {about}", learner.name());
                }
                println!("\nPerson models (`model` in a study's person table; docs/people.md):");
                let models = mirl::people::person::PersonModel::known();
                let width = models.iter().map(|m| m.name.len()).max().unwrap_or(8);
                for model in &models {
                    println!("  {:<width$} {}", model.name, model.about);
                }
                println!("\nPresets (a study's `presets`, by name):");
                let presets = mirl::people::person::Preset::ALL
                    .iter()
                    .chain(&mirl::people::person::Preset::NOT_THE_MODEL);
                for preset in presets {
                    println!("  {:<width$} model {}", preset.name(), preset.model().0);
                }
                Ok(())
            }
            ExpCommand::Teachers { config, run } => teachers(
                &load_or_default(config.as_deref())?,
                &run.out,
                &run.shard.parse()?,
                run.quiet,
            ),
            ExpCommand::Personalise { config, pretrained, run } => {
                let mut config = Config::load(config)?;
                if pretrained.is_some() {
                    // Into the run's config.toml: where its robots came from.
                    config.personalise.pretrained.clone_from(pretrained);
                }
                personalise_study(&config, &run.out, &run.shard.parse()?, run.quiet)
            }
        }
    }
}

pub fn teachers(config: &Config, out: &Path, placement: &Placement, quiet: bool) -> Result<()> {
    let t = &config.teachers;
    let dir = placement.dir(out, Teachers::NAME);
    if let Some(shard) = placement.shard {
        return run_experiment_shard::<Teachers>(config, &dir, shard, t.pretrain_steps, quiet);
    }
    let runs = t.learners.len() * t.starts.len() * t.presets.len() * t.seeds;
    println!(
        "mirl exp teachers: pre-training {} seeds x {} steps, then {runs} personalisation runs of {} steps into {}",
        t.seeds,
        t.pretrain_steps,
        t.personalise_steps,
        dir.display()
    );
    let start = Instant::now();
    let written = Written::start();
    let bars = Bars::new(t.seeds as u64 * t.pretrain_steps, quiet);
    let code = code_version();
    let results = runner::run::<Teachers>(config, &dir, &Running { code: &code, progress: &bars });
    bars.finish();
    let results = results.with_context(|| format!("the study in {} stopped", dir.display()))?;
    println!("\nDone in {:.1} s: {} runs.", start.elapsed().as_secs_f64(), results.runs.len());
    written.print(&dir);
    Ok(())
}

pub fn personalise_study(
    config: &Config,
    out: &Path,
    placement: &Placement,
    quiet: bool,
) -> Result<()> {
    let p = &config.personalise;
    let dir = placement.dir(out, Personalise::NAME);
    let pretrained = p.pretrained.as_deref();
    // A2C's env steps are what a progress bar counts; a distilled robot's
    // rounds are not steps (each seed says when it is done).
    let distils = p.recipe == mirl::config::Recipe::Distill;
    let steps = if pretrained.is_some() || distils { 0 } else { config.experiment.pretrain_steps };
    if let Some(shard) = placement.shard {
        return run_experiment_shard::<Personalise>(config, &dir, shard, steps, quiet);
    }
    let code = code_version();
    match pretrained {
        Some(from) => println!(
            "mirl exp personalise: {} seeds' robots from {}, into {}",
            p.seeds,
            from.display(),
            dir.display()
        ),
        None if distils => println!(
            "mirl exp personalise: distilling {} seeds' set robots from the planner ({} rounds \
             of {} labelled states), into {}",
            p.seeds,
            config.distill.rounds,
            config.distill.states_per_round,
            dir.display()
        ),
        None => println!(
            "mirl exp personalise: pre-training {} seeds x {} steps for any preference, into {}",
            p.seeds,
            config.experiment.pretrain_steps,
            dir.display()
        ),
    }
    let start = Instant::now();
    let written = Written::start();
    let bars = Bars::new(p.seeds as u64 * steps, quiet);
    let results =
        runner::run::<Personalise>(config, &dir, &Running { code: &code, progress: &bars });
    bars.finish();
    let results = results.with_context(|| format!("the study in {} stopped", dir.display()))?;
    println!("\nDone in {:.1} s: {} runs.", start.elapsed().as_secs_f64(), results.runs.len());
    print_personalise(&results);
    written.print(&dir);
    Ok(())
}

/// Each row's headline, in words that say what was measured.
pub(super) fn print_personalise(results: &mirl::experiment::personalise::PersonaliseResults) {
    let signals = |v: Option<f64>| v.map_or_else(|| "not reached".into(), |v| format!("{v:.1}"));
    for row in &results.rows {
        let share = |n: u64| {
            row.at(n).and_then(|p| p.share_at_90.value).map_or_else(
                || "—".to_string(),
                |v| format!("{:.0} % of runs at >= 90 % after {n} signals", 100.0 * v),
            )
        };
        let stays = match row.sustained_90.value {
            Some(n) => format!(
                "half the runs stay at >= 90 % of the oracle from signal {n:.1} (CI {}-{})",
                signals(row.sustained_90.low),
                signals(row.sustained_90.high)
            ),
            None => "fewer than half the runs stay at >= 90 % of the oracle".into(),
        };
        println!(
            "  {}, {} ({} runs): {stays}; {}; {}",
            row.method.label(),
            row.person,
            row.runs,
            share(40),
            share(160)
        );
    }
}
