//! `mirl eval`: a checkpoint's returns, picks and distribution, and its
//! return as % of the oracle's (held-out profiles, stated weights, a
//! rollout).

use std::path::{Path, PathBuf};

use anyhow::{Result, bail};
use mirl::Config;
use mirl::config::PretrainTasks;
use mirl::experiment::phase;
use mirl::robot::checkpoint;
use mirl::robot::eval::PolicyMode;
use mirl_env::WeightRange;

use super::*;

/// `mirl eval`.
#[derive(clap::Args)]
pub struct EvalArgs {
    /// The config (default: the one the checkpoint was trained with).
    #[arg(long, short)]
    pub config: Option<PathBuf>,
    /// The checkpoint.
    #[arg(long)]
    pub model: PathBuf,
    /// `personalisation` (d = 0), `pretraining` (each task, descriptor shown) or
    /// `held-out` (random preference profiles the robot is told: for a robot
    /// pre-trained with `pretrain_tasks = { any-preference = ... }`).
    #[arg(long, default_value = "personalisation")]
    pub tasks: String,
    /// Held-out profiles to draw (with `--tasks held-out`).
    #[arg(long, default_value_t = 50)]
    pub profiles: usize,
    /// Episodes (default: the config's eval_episodes). A network robot's
    /// episodes are played on the config's `a2c.copies` env copies at once,
    /// so Python's `Robot.evaluate` (one copy) gives the same numbers only
    /// when `a2c.copies = 1`.
    #[arg(long)]
    pub episodes: Option<usize>,
    /// The most probable action instead of sampling.
    #[arg(long)]
    pub greedy: bool,
    /// Seed of the evaluation episodes.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Score the robot by these weights, one per fruit type (`0,1,0`: a
    /// person who likes only the second type), instead of what it was
    /// taught (a personalised `infer` checkpoint's inferred preference)
    /// or the config's personalisation task.
    #[arg(long, value_name = "W1,W2,...", allow_hyphen_values = true)]
    pub weights: Option<String>,
    /// A set robot acts with a rollout: each step its TOP best-scored
    /// fruits are candidates, each valued by picking it first and going on
    /// greedily (WIDTH 0, the default) or by a beam search of WIDTH on the
    /// episode's path costs (past the exact planner's reach, `3,1`: 100.1 %
    /// of the beam search's plan against 98.1 % alone).
    #[arg(long, value_name = "TOP[,WIDTH]")]
    pub rollout: Option<String>,
}

impl EvalArgs {
    pub fn run(&self) -> Result<()> {
        let weights = self.weights.as_deref().map(parse_weights).transpose()?;
        if checkpoint::is_set_robot(&self.model)? {
            anyhow::ensure!(
                self.tasks == "personalisation" || self.tasks == "held-out",
                "--tasks {}: a set robot is measured on held-out profiles (or --weights)",
                self.tasks
            );
            let options = crate::set_robot::SetEval {
                config: self.config.as_deref(),
                profiles: self.profiles,
                episodes: self.episodes,
                seed: self.seed,
                weights,
                rollout: self.rollout.as_deref().map(parse_rollout).transpose()?,
            };
            return crate::set_robot::eval(&self.model, &options);
        }
        anyhow::ensure!(
            self.rollout.is_none(),
            "--rollout: {} is a network robot, which chooses moves, not fruits; a rollout needs \
             a set robot (mirl pretrain --recipe distill)",
            self.model.display()
        );
        let config = config_for(&self.model, self.config.as_deref())?;
        let options = EvalOptions {
            tasks: self.tasks.clone(),
            profiles: self.profiles,
            episodes: self.episodes,
            greedy: self.greedy,
            seed: self.seed,
            weights,
        };
        eval(&config, &self.model, &options)
    }
}

/// `--rollout TOP[,WIDTH]`.
pub(super) fn parse_rollout(text: &str) -> Result<mirl::robot::set_robot::Rollout> {
    let bad = || {
        anyhow::anyhow!(
            "--rollout {text:?}: write the candidates a step and, if you like, a beam's width \
             (e.g. 3 or 3,1), each a whole number, at least 1 candidate"
        )
    };
    let mut parts = text.split(',').map(|p| p.trim().parse::<usize>().map_err(|_| bad()));
    let top = parts.next().ok_or_else(bad)??;
    let width = parts.next().transpose()?.unwrap_or(0);
    anyhow::ensure!(top > 0 && parts.next().is_none(), bad());
    Ok(mirl::robot::set_robot::Rollout { top, width })
}

/// What `mirl eval` evaluates, as its flags say.
pub struct EvalOptions {
    /// `personalisation`, `pretraining` or `held-out`.
    pub tasks: String,
    /// Held-out profiles to draw.
    pub profiles: usize,
    /// Episodes instead of the config's.
    pub episodes: Option<usize>,
    /// The most probable action.
    pub greedy: bool,
    /// Seed of the episodes.
    pub seed: u64,
    /// `--weights`: a person's own weights to score by.
    pub weights: Option<Vec<f32>>,
}

pub fn eval(config: &Config, model: &Path, options: &EvalOptions) -> Result<()> {
    let EvalOptions { tasks, profiles, episodes, greedy, seed, weights } = options;
    let (profiles, greedy, seed) = (*profiles, *greedy, *seed);
    let personalisation = match tasks.as_str() {
        "personalisation" => true,
        "pretraining" | "held-out" => false,
        other => bail!("--tasks {other:?}: use `personalisation`, `pretraining` or `held-out`"),
    };
    let held_out = tasks == "held-out";
    anyhow::ensure!(!held_out || profiles > 0, "--profiles must be at least 1");
    let k = config.world.fruit_type_count();
    if let Some(w) = weights {
        anyhow::ensure!(
            personalisation,
            "--weights scores the personalisation task; leave out --tasks {tasks}"
        );
        anyhow::ensure!(
            w.len() == k,
            "--weights has {} weights; this world has {k} fruit types ({})",
            w.len(),
            config.world.fruit_types.join(", ")
        );
    }
    let (mut net, meta) = checkpoint::load(model, &config.network_shape(), config.a2c.optimizer)?;
    let mut config = config.clone();
    if let Some(n) = episodes {
        anyhow::ensure!(*n > 0, "--episodes must be at least 1");
        config.experiment.eval_episodes = *n;
    }
    let mode = if greedy { PolicyMode::Greedy } else { PolicyMode::Stochastic };
    let range = match config.experiment.pretrain_tasks {
        PretrainTasks::AnyPreference(range) => range,
        PretrainTasks::OneHot => WeightRange::default(),
    };
    let told = meta.preference.as_deref().filter(|_| personalisation);
    let task = config.tasks.personalisation(&config.world)?;
    // What its returns are counted by, and that said in words.
    let (scored_by, scored_as): (Vec<f32>, String) = match (weights, told) {
        (Some(w), _) => (w.clone(), "your --weights".into()),
        (None, Some(t)) => {
            (t.to_vec(), "the preference it was taught (inferred in its session)".into())
        }
        (None, None) => {
            (task.weights.clone(), "the config's personalisation task (tasks.preferences)".into())
        }
    };
    let report = if held_out {
        let drawn = mirl::people::profiles::held_out(range, k, profiles, seed);
        phase::evaluate_told(&config, &mut net, seed, &drawn, mode)?
    } else if !personalisation {
        phase::evaluate_on(&config, &mut net, seed, false, mode)?
    } else {
        let told = told.map_or_else(|| task.descriptor.clone(), <[f32]>::to_vec);
        phase::evaluate_personalised(&config, &mut net, seed, &told, &scored_by, mode)?
    };
    println!(
        "{} ({} phase, {} steps): {} episodes, {:?} policy",
        model.display(),
        meta.phase,
        meta.env_steps,
        report.episodes,
        mode
    );
    let show = |w: &[f32]| w.iter().map(|w| format!("{w:+.2}")).collect::<Vec<_>>().join(", ");
    if let Some(told) = told {
        println!("  told the preference the session inferred: ({})", show(told));
    }
    if personalisation {
        println!("  scored by {scored_as}: ({})", show(&scored_by));
        if weights.is_none() && told.is_some() {
            println!("  (to score it by what a person wants, pass --weights W1,W2,...)");
        }
    }
    println!(
        "  mean return {:.3}, {:.2} fruits an episode",
        report.mean_return, report.picks_per_episode
    );
    match &report.oracle {
        Some(o) => println!(
            "  oracle (the best return of each of these episodes) {:.3}: the robot reaches {}",
            o.mean_return,
            o.fraction.map_or_else(
                || "— (the oracle's mean is not positive)".into(),
                |f| { format!("{:.1} % of it", 100.0 * f) }
            )
        ),
        None => println!(
            "  oracle: not computed (an episode has more than {} fruits worth picking)",
            mirl_env::oracle::MAX_ORACLE_FRUITS
        ),
    }
    let names = &config.world.fruit_types;
    let shares: Vec<String> = names
        .iter()
        .zip(&report.distribution)
        .map(|(n, d)| format!("{n} {:.1} %", 100.0 * d))
        .collect();
    println!("  collected: {}", shares.join(", "));
    if held_out {
        print_held_out(&report, range);
    } else if !personalisation {
        for t in &report.per_task {
            println!(
                "  {}: {:.2} picks an episode, target share {}",
                t.task,
                t.picks_per_episode,
                t.target_share.map_or_else(|| "—".into(), |s| format!("{:.1} %", 100.0 * s))
            );
        }
    }
    Ok(())
}

/// The robot told each held-out profile: its return as % of the oracle's,
/// per profile (those whose optimum is positive) and pooled.
pub(super) fn print_held_out(report: &mirl::robot::eval::EvalReport, range: WeightRange) {
    let mut fractions: Vec<f64> =
        report.per_task.iter().filter_map(|t| t.oracle_fraction()).collect();
    fractions.sort_by(f64::total_cmp);
    let skipped = report.per_task.len() - fractions.len();
    println!(
        "  told {} held-out profiles (weights uniform in [{}, {}]); % of oracle per profile, over \
         the {} whose optimum is positive and that ran an episode:",
        report.per_task.len(),
        range.low,
        range.high,
        fractions.len()
    );
    if fractions.is_empty() {
        return;
    }
    let at = |q: f64| fractions[((fractions.len() - 1) as f64 * q).round() as usize] * 100.0;
    let mean = fractions.iter().sum::<f64>() / fractions.len() as f64 * 100.0;
    println!(
        "    mean {mean:.1} %, min {:.1} %, 10th percentile {:.1} %, median {:.1} %, max {:.1} %",
        at(0.0),
        at(0.1),
        at(0.5),
        at(1.0)
    );
    if let Some(f) = report.oracle.as_ref().and_then(|o| o.fraction) {
        println!("    pooled (all episodes' return over all their optima): {:.1} %", 100.0 * f);
    }
    if skipped > 0 {
        println!(
            "    ({skipped} profiles had nothing worth picking or no episode, and are left out)"
        );
    }
}
