//! Personalise a robot for any preference by inference, taught by
//! simulated people through the session's own loop (`TaughtRun`), and measure it in signals, with the `personalise`
//! study's settings and metrics:
//!
//! ```sh
//! cargo run --release -p mirl --example infer_simulated -- \
//!     runs/universal/pretrain.safetensors [PERSON] [RANDOM_PROFILES] [thompson|exploit] [SEED]
//! ```
//!
//! PERSON is a preset (`ideal`, `attentive`, `sparse`, `inconsistent`,
//! `late`; default `attentive`). The profiles are the spec's `paper`
//! (0.6, 0.3, 0.1) and `dislike` (0.6, 0.3, -0.5) and RANDOM_PROFILES
//! held-out ones (default 20). The posterior is the study's (`[personalise.
//! infer]`'s defaults: it assumes a 5 % flip rate whatever the person's
//! real one, as a learner must), each run draws from a stream of its own,
//! and the robot is evaluated told the posterior mean on the study's grid.
//! For each profile it prints % of oracle after 0, 10, 20, 40, 80, 160 and
//! 320 signals and the signals from which the robot stays at 90 %; then the
//! median of those and the share of runs at 90 % or more after 40 and 160
//! signals. Last, the spec's `changes-mind` person (paper, then (0.1, 0.3,
//! 0.6) after 80 signals).

use std::path::PathBuf;

use mirl::Config;
use mirl::Learner;
use mirl::base::streams::Stream;
use mirl::config::PersonaliseConfig;
use mirl::experiment::personalise::measure::{self, THRESHOLD};
use mirl::experiment::personalise::taught::{Checkpoint, Exploration, TaughtRun};
use mirl::people::person::{PersonSpec, Preset};
use mirl::robot::checkpoint;
use mirl_env::WeightRange;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let Some(model) = args.first().map(PathBuf::from) else {
        return Err(
            "usage: infer_simulated MODEL [PERSON] [RANDOM_PROFILES] [thompson|exploit] [SEED]"
                .into(),
        );
    };
    let person = args.get(1).map_or("attentive", String::as_str);
    let preset = Preset::ALL.into_iter().find(|p| p.name() == person).ok_or_else(|| {
        format!("no preset {person:?}: use ideal, attentive, sparse, inconsistent or late")
    })?;
    let person = PersonSpec::Preset(preset);
    let random: usize = args.get(2).map_or(Ok(20), |a| a.parse())?;
    let exploration = match args.get(3).map_or("thompson", String::as_str) {
        "thompson" => Exploration::Thompson,
        "exploit" => Exploration::Exploit,
        other => return Err(format!("{other:?}: use thompson or exploit").into()),
    };
    let seed: u64 = args.get(4).map_or(Ok(0), |a| a.parse())?;
    let (meta, _) = checkpoint::read(&model)?;
    let mut config = Config::from_toml(&meta.config_toml, &model)?;
    let (net, _) = checkpoint::load(&model, &config.network_shape(), config.a2c.optimizer)?;
    let k = config.world.fruit_type_count();
    let mut profiles: Vec<(String, Vec<f32>)> = Vec::new();
    if k == 3 {
        profiles.push(("paper".into(), vec![0.6, 0.3, 0.1]));
        profiles.push(("dislike".into(), vec![0.6, 0.3, -0.5]));
    }
    for (i, w) in mirl::people::profiles::held_out(WeightRange::default(), k, random, seed)
        .into_iter()
        .enumerate()
    {
        profiles.push((format!("random-{i}"), w));
    }
    // The study's settings (the minutes aside: this prints signals).
    config.personalise = PersonaliseConfig { minutes: Vec::new(), ..PersonaliseConfig::default() };
    let study = config.personalise.clone();
    let grid = study.checkpoints.signals();
    println!(
        "{} taught by an `{}` person ({exploration:?}; the posterior assumes a flip rate \
         of {}, the person's is {}), credit window {}-{} s, steps shown every {} s; % of oracle \
         told the posterior mean:",
        model.display(),
        preset.name(),
        study.infer.flip,
        preset.faults().flip_probability,
        study.credit.min_delay,
        study.credit.max_delay,
        preset.faults().step_seconds
    );
    let shown = [0u64, 10, 20, 40, 80, 160, 320];
    let header: Vec<String> = shown.iter().map(|c| format!("{c:>6}")).collect();
    println!("{:<11} {:<22} {} | stays at 90 % from", "profile", "weights", header.join(" "));
    let start = std::time::Instant::now();
    let cell = |c: Option<&Checkpoint>| {
        c.and_then(Checkpoint::fraction)
            .map_or_else(|| "     —".into(), |f| format!("{:>5.1}%", 100.0 * f))
    };
    let mut runs: Vec<Vec<Checkpoint>> = Vec::new();
    for (i, (name, w)) in profiles.iter().enumerate() {
        // Nothing liked: the optimum is to pick nothing, so % of oracle is undefined.
        let weights: Vec<String> = w.iter().map(|v| format!("{v:+.2}")).collect();
        if w.iter().all(|&v| v <= 0.0) {
            println!("{name:<11} {:<22} nothing worth picking: left out", weights.join(" "));
            continue;
        }
        let run_seed =
            Stream::PersonaliseRun { method: 0, person: 0, profile: i, repeat: 0 }.seed(seed);
        let taught = TaughtRun {
            config: &config,
            learner: Learner::INFER,
            weights: w,
            person: &person,
            exploration,
            change_of_mind: None,
        };
        let run = taught.checkpoints(net.clone(), run_seed)?.at_signals;
        let cells: Vec<String> = shown.iter().map(|&n| cell(measure::carried(&run, n))).collect();
        let stays = measure::sustained_from(&run, &grid, THRESHOLD);
        println!(
            "{name:<11} {:<22} {} | {}",
            weights.join(" "),
            cells.join(" "),
            stays.map_or_else(|| "not reached".into(), |s| s.to_string())
        );
        runs.push(run);
    }
    let stays: Vec<f64> = runs
        .iter()
        .map(|r| measure::sustained_from(r, &grid, THRESHOLD).map_or(f64::INFINITY, |n| n as f64))
        .collect();
    let median = measure::quantile(&stays, 0.5);
    let share = |n: u64| {
        let at = runs
            .iter()
            .filter(|r| {
                measure::carried(r, n)
                    .and_then(Checkpoint::fraction)
                    .is_some_and(|f| f >= THRESHOLD)
            })
            .count();
        100.0 * at as f64 / runs.len().max(1) as f64
    };
    println!(
        "\n{} profiles with something worth picking, in {:.0} s: in half the runs the robot stays \
         at 90 % of the oracle or more from signal {}; {:.0} % of runs are at 90 % or more after \
         40 signals, {:.0} % after 160",
        runs.len(),
        start.elapsed().as_secs_f64(),
        if median.is_finite() { format!("{median:.1}") } else { "— (not reached)".into() },
        share(40),
        share(160)
    );
    if k == 3 {
        let after = study.change_after;
        let change = (after, vec![0.1, 0.3, 0.6]);
        let run_seed =
            Stream::PersonaliseRun { method: 0, person: 0, profile: profiles.len(), repeat: 0 }
                .seed(seed);
        let taught = TaughtRun {
            config: &config,
            learner: Learner::INFER,
            weights: &[0.6, 0.3, 0.1],
            person: &person,
            exploration,
            change_of_mind: Some(&change),
        };
        let run = taught.checkpoints(net.clone(), run_seed)?.at_signals;
        let trace: Vec<String> = [40u64, 80, 95, 113, 135, 160, 226, 320]
            .iter()
            .map(|&n| format!("{n}:{}", cell(measure::carried(&run, n)).trim()))
            .collect();
        let later: Vec<u64> = grid.iter().copied().filter(|&n| n > after).collect();
        let back = measure::sustained_from(&run, &later, THRESHOLD).map(|n| n - after);
        println!(
            "changes-mind (forget {}, refresh {}): {}\n  stays at 90 % of the new weights' oracle {}",
            study.infer.forget,
            study.infer.refresh,
            trace.join(" "),
            back.map_or_else(
                || format!(
                    "not within {} signals of the change",
                    grid.last().unwrap_or(&0) - after
                ),
                |n| format!("from {n} signals after the change")
            )
        );
    }
    Ok(())
}
