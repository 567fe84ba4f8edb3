//! Personalise a robot for any preference by inference, taught by
//! simulated people, and measure it in signals:
//!
//! ```sh
//! cargo run --release -p mirl --example infer_simulated -- \
//!     runs/universal/pretrain.safetensors [PERSON] [RANDOM_PROFILES] [thompson|exploit] [SEED] [FORGET]
//! ```
//!
//! PERSON is a preset (`ideal`, `attentive`, `sparse`, `inconsistent`,
//! `late`; default `attentive`). The profiles are the spec's `paper`
//! (0.6, 0.3, 0.1) and `dislike` (0.6, 0.3, -0.5) and RANDOM_PROFILES
//! held-out ones (default 20). For each it prints the robot's % of oracle,
//! told the posterior mean, after 0, 10, 20, 40, 80, 160 and 320 signals;
//! then the median signals to 90 % of oracle and the share of profiles at
//! 90 % after 40 and 160 signals. Last, the spec's `changes-mind` person
//! (paper, then (0.1, 0.3, 0.6) after 80 signals): the signals after the
//! change until the robot is back at 90 %, with the posterior forgetting
//! FORGET of its evidence per signal (default 0.05) and without.

use std::path::PathBuf;

use mirl::Config;
use mirl::checkpoint;
use mirl::credit::CreditWindow;
use mirl::infer::InferConfig;
use mirl::person::Preset;
use mirl::personalise::{Checkpoint, Exploration, InferOptions, personalise};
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
    let random: usize = args.get(2).map_or(Ok(20), |a| a.parse())?;
    let exploration = match args.get(3).map_or("thompson", String::as_str) {
        "thompson" => Exploration::Thompson,
        "exploit" => Exploration::Exploit,
        other => return Err(format!("{other:?}: use thompson or exploit").into()),
    };
    let seed: u64 = args.get(4).map_or(Ok(0), |a| a.parse())?;
    let forget: f64 = args.get(5).map_or(Ok(0.05), |a| a.parse())?;
    let (meta, _) = checkpoint::read(&model)?;
    let config = Config::from_toml(&meta.config_toml, &model)?;
    let (net, _) = checkpoint::load(&model, &config.network_shape(), config.a2c.optimizer)?;
    let k = config.world.fruit_type_count();
    let mut profiles: Vec<(String, Vec<f32>)> = Vec::new();
    if k == 3 {
        profiles.push(("paper".into(), vec![0.6, 0.3, 0.1]));
        profiles.push(("dislike".into(), vec![0.6, 0.3, -0.5]));
    }
    for (i, w) in
        mirl::profiles::held_out(WeightRange::default(), k, random, seed).into_iter().enumerate()
    {
        profiles.push((format!("random-{i}"), w));
    }
    let checkpoints = vec![0, 10, 20, 40, 80, 160, 320];
    let options = InferOptions {
        infer: InferConfig {
            flip: preset.faults().flip_probability.max(0.01),
            ..InferConfig::default()
        },
        window: CreditWindow::default(),
        exploration,
        checkpoints: checkpoints.clone(),
        minutes: Vec::new(),
        max_steps: 40_000,
        eval_episodes: 160,
        eval_copies: 16,
        change_of_mind: None,
    };
    println!(
        "{} taught by an `{person}` person ({exploration:?}), credit window 0.2-4 s, steps shown \
         every {} s; % of oracle told the posterior mean:",
        model.display(),
        preset.faults().step_seconds
    );
    let header: Vec<String> = checkpoints.iter().map(|c| format!("{c:>6}")).collect();
    println!("{:<11} {:<22} {} | signals to 90 %", "profile", "weights", header.join(" "));
    let start = std::time::Instant::now();
    let mut reached: Vec<Option<u64>> = Vec::new();
    let at = |signals: u64, runs: &[Vec<Checkpoint>]| {
        let hits = runs
            .iter()
            .filter(|r| {
                r.iter().any(|c| c.signals <= signals && c.fraction.is_some_and(|f| f >= 0.9))
            })
            .count();
        100.0 * hits as f64 / runs.len().max(1) as f64
    };
    let mut runs = Vec::new();
    for (i, (name, w)) in profiles.iter().enumerate() {
        let mut net = net.clone();
        let run = personalise(
            &config.world,
            &mut net,
            w,
            preset.faults(),
            &options,
            seed * 1000 + i as u64,
        )?
        .at_signals;
        let cells: Vec<String> = run
            .iter()
            .map(|c| c.fraction.map_or_else(|| "     —".into(), |f| format!("{:>5.1}%", 100.0 * f)))
            .collect();
        let first = run.iter().find(|c| c.fraction.is_some_and(|f| f >= 0.9)).map(|c| c.signals);
        let weights: Vec<String> = w.iter().map(|v| format!("{v:+.2}")).collect();
        // Nothing liked: the optimum is to pick nothing, so % of oracle is undefined.
        let undefined = w.iter().all(|&v| v <= 0.0);
        println!(
            "{name:<11} {:<22} {} | {}",
            weights.join(" "),
            cells.join(" "),
            if undefined {
                "nothing worth picking: left out".to_string()
            } else {
                first.map_or_else(|| "not reached".into(), |s| s.to_string())
            }
        );
        if !undefined {
            reached.push(first);
            runs.push(run);
        }
    }
    let mut hits: Vec<u64> = reached.iter().map(|r| r.unwrap_or(u64::MAX)).collect();
    hits.sort_unstable();
    let median = hits[hits.len() / 2];
    println!(
        "\n{} profiles with something worth picking, in {:.0} s: median signals to 90 % of oracle {}; reached 90 % within 40 signals: {:.0} % of them, within 160: {:.0} %",
        runs.len(),
        start.elapsed().as_secs_f64(),
        if median == u64::MAX { "not reached".to_string() } else { median.to_string() },
        at(40, &runs),
        at(160, &runs)
    );
    if k == 3 {
        let after = 80u64;
        let checkpoints: Vec<u64> = (0..=32).map(|i| 10 * i).collect();
        for (label, forget) in [("forgetting", forget), ("not forgetting", 0.0)] {
            let infer = InferConfig {
                forget,
                refresh: if forget > 0.0 { 0.05 } else { 0.0 },
                ..options.infer
            };
            let options = InferOptions {
                infer,
                checkpoints: checkpoints.clone(),
                change_of_mind: Some((after, vec![0.1, 0.3, 0.6])),
                ..options.clone()
            };
            let mut net = net.clone();
            let run = personalise(
                &config.world,
                &mut net,
                &[0.6, 0.3, 0.1],
                preset.faults(),
                &options,
                seed * 1000 + 999,
            )?
            .at_signals;
            let before = run.iter().find(|c| c.signals == after).and_then(|c| c.fraction);
            let trace: Vec<String> = run
                .iter()
                .filter(|c| c.signals % 40 == 0)
                .map(|c| {
                    c.fraction
                        .map_or_else(|| "—".into(), |f| format!("{}:{:.0}%", c.signals, 100.0 * f))
                })
                .collect();
            let back = run
                .iter()
                .find(|c| c.signals > after && c.fraction.is_some_and(|f| f >= 0.9))
                .map(|c| c.signals - after);
            println!(
                "changes-mind ({label} {forget}): {}\n  at the change (80 signals, judged by the new weights) {}; back at 90 % of oracle {}",
                trace.join(" "),
                before.map_or_else(|| "—".into(), |f| format!("{:.1} %", 100.0 * f)),
                back.map_or_else(
                    || "not within 240 signals".into(),
                    |n| format!("{n} signals after the change")
                )
            );
        }
    }
    Ok(())
}
