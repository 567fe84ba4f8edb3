//! `mirl demo`: a robot acting at random for one episode, drawn in the
//! terminal (what the world looks like, with no learning).

use anyhow::{Context, Result};
use mirl::Config;
use mirl_env::render::{Palette, render};
use mirl_env::{Action, Env, FruitWorld, Task, TaskSet};
use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::runs::ConfigArg;

/// `mirl demo`: its flags.
#[derive(clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub config: ConfigArg,
    /// Seed of the episode (the same seed shows the same episode).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Which task: a fruit type's name for its pre-training task, or
    /// `personalisation` for the user's preferences.
    #[arg(long, default_value = "personalisation")]
    pub task: String,
    /// Print the grid after every step instead of at the start and end.
    #[arg(long)]
    pub every_step: bool,
    /// Plain text, no colours.
    #[arg(long)]
    pub no_colour: bool,
}

impl Args {
    pub fn run(&self) -> Result<()> {
        demo(&self.config.load()?, self.seed, &self.task, self.every_step, self.no_colour)
    }
}

fn pick_task(config: &Config, name: &str) -> Result<Task> {
    if name == "personalisation" {
        return Ok(config.tasks.personalisation(&config.world)?);
    }
    let types = &config.world.fruit_types;
    let index = types.iter().position(|t| t == name).with_context(|| {
        format!("no task {name:?}: use `personalisation` or a fruit type ({})", types.join(", "))
    })?;
    Ok(TaskSet::pretraining(&config.world)?.tasks()[index].clone())
}

fn demo(config: &Config, seed: u64, task: &str, every_step: bool, no_colour: bool) -> Result<()> {
    let task = pick_task(config, task)?;
    let palette = if no_colour { Palette::Plain } else { Palette::Ansi };
    let mut world = FruitWorld::new(&config.world, &task)?;
    let mut obs = vec![0.0; world.observation_len()];
    world.reset(Some(seed), &mut obs)?;
    let mut rng = Pcg64Mcg::seed_from_u64(mirl::base::streams::Stream::DemoActions.seed(seed));
    println!(
        "Task {:?}: pick rewards {:?}. A random robot, seed {seed}:\n",
        task.name, task.weights
    );
    println!("{}\n", render(&world, palette));
    loop {
        let action = Action::from_index(rng.random_range(0..Action::COUNT))?;
        let step = world.step(action.index(), &mut obs)?;
        let n = world.episode().length;
        if let Some(kind) = step.picked {
            println!(
                "step {n:>3}: picked a {} (reward {:+.2})",
                config.world.fruit_types[kind], step.reward
            );
        }
        if every_step {
            println!("step {n:>3}: {action:?}\n{}\n", render(&world, palette));
        }
        if step.done() {
            let why = if step.terminated { "terminated" } else { "truncated" };
            let episode = world.episode();
            println!("\n{}\n", render(&world, palette));
            println!(
                "Episode {why} after {} steps: return {:.2}, picks {}",
                episode.length,
                episode.episode_return,
                config
                    .world
                    .fruit_types
                    .iter()
                    .zip(episode.picks)
                    .map(|(t, n)| format!("{t} {n}"))
                    .collect::<Vec<_>>()
                    .join(", ")
            );
            return Ok(());
        }
    }
}
