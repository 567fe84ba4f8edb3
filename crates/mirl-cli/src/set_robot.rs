//! Set robots on the command line: `mirl pretrain --recipe distill` makes
//! one (a progress bar over its rounds, each round's % of the oracle
//! printed), and `mirl eval` measures one told the truth in any world.

use std::path::Path;

use anyhow::{Context, Result};
use mirl::Config;
use mirl::learn::distill::{self, measure_told_truth};
use mirl::robot::set_robot::SetRobot;

/// `mirl pretrain --recipe distill`: distils a set robot from the planner
/// in `config`'s world (or its `[distill.worlds]`), and writes
/// `<out>/pretrain.safetensors` and `<out>/pretrain-rounds.csv`.
pub fn pretrain(config: &Config, seed: u64, out: &Path, quiet: bool) -> Result<()> {
    let d = &config.distill;
    let template = "   distill [{bar:40.cyan/blue}] {pos}/{len} rounds  {msg}  ETA {eta}";
    let bar = crate::progress::single(d.rounds as u64, template, quiet);
    let where_ = match &d.worlds {
        Some(w) => format!(
            "worlds of {}-{} cells a side, {}-{} types, {}-{} wall segments",
            w.size[0], w.size[1], w.types[0], w.types[1], w.walls[0], w.walls[1]
        ),
        None => format!(
            "{}x{}, {} types",
            config.world.width,
            config.world.height,
            config.world.fruit_type_count()
        ),
    };
    // Lines above the bar (printed also when it is hidden).
    let say = |line: String| bar.suspend(|| println!("{line}"));
    say(format!(
        "distilling a set robot for any preference in {where_}: {} rounds of {} labelled states",
        d.rounds, d.states_per_round
    ));
    let (robot, reports) = distill::distill(&config.world, d, seed, config.to_toml(), |r| {
        let told = r.told_truth.map_or(String::new(), |t| format!(", {t:.1} % of the oracle"));
        let line = format!(
            "round {}: {} states, agreement with the planner {:.1} %{told} ({:.0} s)",
            r.round,
            r.states,
            100.0 * r.agreement,
            r.seconds
        );
        bar.set_message(r.told_truth.map_or(String::new(), |t| format!("{t:.1} % of the oracle")));
        bar.inc(1);
        say(line);
    })
    .with_context(|| "distillation stopped")?;
    bar.finish_and_clear();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let model = out.join("pretrain.safetensors");
    robot.save(&model)?;
    let csv = out.join("pretrain-rounds.csv");
    mirl::robot::checkpoint::write_atomically(&csv, distill::rounds_csv(&reports).as_bytes())?;
    if d.eval_profiles > 0 {
        println!(
            "(% of the oracle: told each of {} held-out profiles' weights, {} episodes each, pooled)",
            d.eval_profiles, d.eval_episodes
        );
    }
    let speed = distill::DistillSpeed::of(&reports);
    println!(
        "labelling: {} states in {:.1} s ({:.0} a second); training: {:.1} s, {:.0} states \
         through the network a second, {:.1} GFLOP/s of matrix products",
        speed.states,
        speed.label_seconds,
        speed.states_per_second,
        speed.train_seconds,
        speed.passes_per_second,
        speed.train_gflops
    );
    println!("wrote {} and {}", model.display(), csv.display());
    println!("evaluate it with: mirl eval --model {}", model.display());
    Ok(())
}

/// `mirl pretrain --recipe ppo`: trains a set robot by PPO from reward
/// alone (`[set_ppo]`, the network `[distill]`'s), and writes
/// `<out>/pretrain.safetensors` and `<out>/pretrain-ppo.csv` (each
/// measurement: steps, seconds, % of the oracle told the truth); from the
/// set robot `init` where given (RL after distillation).
pub fn pretrain_ppo(
    config: &Config,
    seed: u64,
    out: &Path,
    init: Option<&Path>,
    quiet: bool,
) -> Result<()> {
    let p = &config.set_ppo;
    let init = match init {
        None => None,
        Some(path) => Some(SetRobot::load(path).with_context(|| {
            format!("--init {} is not a set robot PPO can start from", path.display())
        })?),
    };
    let template = "   ppo [{bar:40.cyan/blue}] {human_pos}/{human_len} steps  {msg}  ETA {eta}";
    let bar = crate::progress::single(p.steps, template, quiet);
    let say = |line: String| bar.suspend(|| println!("{line}"));
    let from = match &init {
        None => "an untrained network".to_string(),
        Some(robot) => format!(
            "the {} robot of seed {} ({} steps training its value alone first)",
            robot.recipe, robot.seed, p.value_warmup
        ),
    };
    say(format!(
        "PPO from reward alone into a set robot for any preference, from {from}: {} steps, {} \
         worlds x {} steps a rollout",
        p.steps, p.envs, p.horizon
    ));
    let toml = config.to_toml();
    let (robot, reports) =
        mirl::learn::set_ppo::train(&config.world, &config.distill, p, seed, toml, init, |r| {
            let told = r.told_truth.map_or(String::new(), |t| format!(", {t:.1} % of the oracle"));
            bar.set_position(r.steps);
            bar.set_message(
                r.told_truth.map_or(String::new(), |t| format!("{t:.1} % of the oracle")),
            );
            say(format!(
                "{} steps: episode return {:.3}, entropy {:.2}{told} ({:.0} s)",
                r.steps, r.episode_return, r.entropy, r.seconds
            ));
        })
        .with_context(|| "PPO stopped")?;
    bar.finish_and_clear();
    std::fs::create_dir_all(out).with_context(|| format!("cannot create {}", out.display()))?;
    let model = out.join("pretrain.safetensors");
    robot.save(&model)?;
    let csv = out.join("pretrain-ppo.csv");
    let mut text =
        String::from("steps,seconds,train_seconds,episode_return,entropy,told_truth,flops\n");
    for r in &reports {
        let told = r.told_truth.map_or(String::new(), |t| format!("{t}"));
        text.push_str(&format!(
            "{},{},{},{},{},{told},{}\n",
            r.steps, r.seconds, r.train_seconds, r.episode_return, r.entropy, r.flops
        ));
    }
    mirl::robot::checkpoint::write_atomically(&csv, text.as_bytes())?;
    if let Some(last) = reports.last() {
        let seconds = last.train_seconds.max(1e-9);
        println!(
            "{} env steps in {:.1} s of training ({:.0} a second); the network's matrix \
             products {:.1} GFLOP/s ({:.0} kFLOP an env step)",
            last.steps,
            last.train_seconds,
            last.steps as f64 / seconds,
            last.flops as f64 / seconds / 1e9,
            last.flops as f64 / last.steps.max(1) as f64 / 1e3,
        );
    }
    println!("wrote {} and {}", model.display(), csv.display());
    println!("evaluate it with: mirl eval --model {}", model.display());
    Ok(())
}

/// What `mirl eval` measures a set robot by.
pub struct SetEval<'a> {
    /// A config whose world it is measured in (default: the one it was made from).
    pub config: Option<&'a Path>,
    /// Held-out profiles.
    pub profiles: usize,
    /// Episodes a profile.
    pub episodes: Option<usize>,
    /// The profiles' and layouts' seed.
    pub seed: u64,
    /// One person's weights instead of held-out profiles.
    pub weights: Option<Vec<f32>>,
    /// Acting with a rollout over its best-scored fruits.
    pub rollout: Option<mirl::robot::set_robot::Rollout>,
}

/// `mirl eval` of a set robot: told the truth against the oracle, on
/// held-out profiles (or one person's `--weights`), in its world or another.
pub fn eval(model: &Path, options: &SetEval<'_>) -> Result<()> {
    let robot = SetRobot { rollout: options.rollout, ..SetRobot::load(model)? };
    let config = match options.config {
        Some(path) => Config::load(path)?,
        None => Config::from_toml(&robot.config_toml, model).with_context(|| {
            format!("the config stored in {} does not load; pass --config", model.display())
        })?,
    };
    let world = &config.world;
    let k = world.fruit_type_count();
    anyhow::ensure!(options.profiles > 0, "--profiles must be at least 1");
    let episodes = options.episodes.unwrap_or(20);
    anyhow::ensure!(episodes > 0, "--episodes must be at least 1");
    let learned_from = if robot.recipe.ends_with("ppo") { "env steps" } else { "labelled states" };
    println!(
        "set robot {} ({}, seed {}, {} {learned_from})",
        model.display(),
        robot.recipe,
        robot.seed,
        robot.experience
    );
    if let Some(r) = robot.rollout {
        let base = if r.width == 0 { "greedy".into() } else { format!("a beam of {}", r.width) };
        println!(
            "acting with a rollout: each step its top {} fruits, each valued by picking it first \
             and going on by {base}",
            r.top
        );
    }
    let outside = robot.trained_on.outside(world);
    if outside.is_empty() {
        println!("world {}x{}, {k} types: one it was trained on", world.width, world.height);
    } else {
        println!(
            "world {}x{}, {k} types: zero-shot, outside what it was trained on: {}",
            world.width,
            world.height,
            outside.join(", ")
        );
    }
    let beam = config.distill.beam_width;
    if let Some(told) = &robot.preference {
        // A personalised robot: told what it inferred, scored under the
        // person's weights (--weights, else the config's task).
        anyhow::ensure!(
            told.len() == k,
            "{} was personalised for {} fruit types; this world has {k}",
            model.display(),
            told.len()
        );
        let (weights, by) = match &options.weights {
            Some(w) => (w.clone(), "your --weights"),
            None => (
                config.tasks.personalisation(world)?.weights,
                "the config's personalisation task (tasks.preferences)",
            ),
        };
        anyhow::ensure!(
            weights.len() == k,
            "--weights has {} weights; this world has {k} fruit types ({})",
            weights.len(),
            world.fruit_types.join(", ")
        );
        let (earned, best) =
            distill::told_scored(&robot, world, told, &weights, episodes, beam, options.seed)?;
        let share = if best > 0.0 {
            format!("{:.1} % of the oracle's return", 100.0 * earned / best)
        } else {
            "no share of the oracle (it likes nothing)".into()
        };
        println!(
            "personalised: told the preference it was taught {told:?} (inferred in its \
             session), scored under {by} {weights:?}: {share} over {episodes} episodes \
             (mean return {:.3})",
            earned / episodes as f64
        );
        return Ok(());
    }
    if let Some(w) = &options.weights {
        anyhow::ensure!(
            w.len() == k,
            "--weights has {} weights; this world has {k} fruit types ({})",
            w.len(),
            world.fruit_types.join(", ")
        );
        anyhow::ensure!(
            w.iter().any(|&v| v > 0.0),
            "--weights likes nothing: the oracle's return is 0, so there is no share of it \
             to measure; give some type a weight above 0"
        );
        let one = std::slice::from_ref(w);
        let (pooled, _) = distill::told_truth(&robot, world, one, episodes, beam, options.seed)?;
        println!(
            "told your --weights: {pooled:.1} % of the oracle's return over {episodes} episodes"
        );
        return Ok(());
    }
    let s = measure_told_truth(
        &robot,
        world,
        config.distill.weights,
        options.profiles,
        episodes,
        beam,
        options.seed,
    )?;
    println!(
        "told the truth, {} held-out profiles x {} episodes, % of the oracle (past its reach, of \
         the beam search): pooled {:.1} %, median profile {:.1} %, mean over profiles {:.1} %, \
         lowest {:.1} %",
        s.profiles, s.episodes, s.pooled, s.median, s.mean, s.lowest
    );
    Ok(())
}
