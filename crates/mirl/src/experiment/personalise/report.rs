//! What people read of the `personalise` study: `personalise.md`, the
//! curves CSV, the runs CSV and the figure of % of oracle against signals.
//! Everything here reads [`PersonaliseResults`] only, and says in words
//! what each number measured.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;

use super::measure::{Estimate, RESAMPLES, THRESHOLD, pct, pct_ci};
use super::{PersonaliseResults, PointStats, Row};
use crate::config::Checkpoints;
use crate::config::Config;
use crate::experiment::ExperimentError;
use crate::session::log::short_hash;

/// A median count or time with its interval; none is "not reached".
fn count_ci(e: &Estimate, digits: usize) -> String {
    let one = |v: Option<f64>| v.map_or_else(|| "not reached".into(), |v| format!("{v:.digits$}"));
    match (e.value, e.low) {
        (None, None) => "not reached".into(),
        (None, low) => format!("not reached (CI {}–not reached)", one(low)),
        (Some(v), _) => format!("{v:.digits$} (CI {}–{})", one(e.low), one(e.high)),
    }
}

/// The profiles the study's people want, in words (the spec's named ones
/// exist only for its three fruit types).
fn profile_list(config: &Config) -> String {
    let p = &config.personalise;
    let random = format!("{} held-out random ones", p.random_profiles);
    if config.world.fruit_type_count() != 3 {
        return random;
    }
    let change = if p.change_after > 0 {
        format!(
            " and `changes-mind` (paper, then {:?} after {} signals)",
            super::CHANGED_MIND,
            p.change_after
        )
    } else {
        String::new()
    };
    format!("`paper`, `dislike`, {random}{change}")
}

/// The study's tables in markdown, one function per section.
pub fn table(r: &PersonaliseResults, config: &Config) -> String {
    let mut out = String::new();
    header(&mut out, r, config);
    pretraining(&mut out, r);
    signals_to_90(&mut out, r, config);
    at_signals(&mut out, r, config);
    inference_and_robot(&mut out, r, config);
    collected(&mut out, r, config);
    by_profile(&mut out, r);
    super::calibration::section(&mut out, &r.calibration);
    left_out(&mut out, r);
    how_to_read(&mut out, config);
    out
}

fn header(out: &mut String, r: &PersonaliseResults, config: &Config) {
    let p = &config.personalise;
    let when = match &p.checkpoints {
        Checkpoints::Grid(g) => format!(
            "after every signal up to {}, then {} times per doubling up to {} signals",
            g.every_signal_until, g.per_doubling, g.last
        ),
        Checkpoints::List(list) => format!("after {list:?} signals"),
    };
    let fine_tuners = if p.learners.iter().any(|&l| l != crate::learn::learner::Learner::INFER) {
        format!(
            " `a2c` and `tamer` (taught by {}) learn as in `mirl teach` ([session] settings, a \
             constant learning rate) and are evaluated told the prior's mean (a2c sampling, Deep \
             TAMER greedy).",
            p.fine_tuning_presets.iter().map(|s| s.name()).collect::<Vec<_>>().join(", ")
        )
    } else {
        String::new()
    };
    let _ = writeln!(
        out,
        "# mirl exp personalise: personalising in signals\n\n{} robots (seeds), each pre-trained for any preference; per robot, learner, person, profile and repeat ({} repeat(s)) one run with random streams of its own: a simulated person (their person model and faults, docs/people.md: `binary` is the paper's judge, the learner's own model) teaches the robot, which is evaluated {when}, on {} evaluation episodes a checkpoint. Profiles: {}. Credit window {}-{} s. `infer`: {} particles, assumed flip {}, change hazard (`forget`) {}, refresh {}; evaluated told the posterior mean.{}\n",
        r.pretraining.len(),
        p.repeats,
        p.eval_episodes,
        profile_list(config),
        p.credit.min_delay,
        p.credit.max_delay,
        p.infer.particles,
        p.infer.flip,
        p.infer.forget,
        p.infer.refresh,
        fine_tuners,
    );
    let _ = writeln!(
        out,
        "Made by: config sha256 `{}`, code `{}`{}.\n",
        short_hash(&r.provenance.config_sha256),
        r.provenance.code,
        r.provenance
            .pretrained
            .as_ref()
            .map_or_else(String::new, |d| format!(", robots from `{}`", d.display()))
    );
}

fn pretraining(out: &mut String, r: &PersonaliseResults) {
    out.push_str(
        "## Pre-training\n\nA network robot learns from env steps (A2C); a set robot from labelled \
         states (distilled from the planner, issue 26).\n\n| seed | robot | env steps or \
         labelled states | seconds | robot sha256 |\n|---|---|---|---|---|\n",
    );
    for t in &r.pretraining {
        let seconds = if t.seconds > 0.0 {
            format!("{:.0}", t.seconds)
        } else {
            "— (an earlier run's robot)".into()
        };
        let sha = r.provenance.robots.iter().find(|(s, _)| *s == t.seed).map_or("—", |(_, h)| h);
        let _ = writeln!(
            out,
            "| {} | {} | {} | {seconds} | `{}` |",
            t.seed,
            t.robot,
            t.steps,
            short_hash(sha)
        );
    }
}

/// "after 40" and "after 160" if the grid has them, else the report's first two points.
pub(super) fn share_points(config: &Config) -> Vec<u64> {
    let at = &config.personalise.report_at;
    let wanted: Vec<u64> = [40, 160].into_iter().filter(|n| at.contains(n)).collect();
    if wanted.is_empty() { at.iter().take(2).copied().collect() } else { wanted }
}

fn signals_to_90(out: &mut String, r: &PersonaliseResults, config: &Config) {
    let shares = share_points(config);
    let minutes = &config.personalise.minutes;
    let share_head: Vec<String> =
        shares.iter().map(|n| format!("runs at ≥ 90 % after {n} signals")).collect();
    let minute_head: Vec<String> =
        minutes.iter().map(|m| format!("% of oracle after {m} min")).collect();
    let _ = writeln!(
        out,
        "\n## Signals and minutes to 90 % of the oracle\n\nMedians over runs, with 95 % bootstrap intervals over robots, then runs. \"Stays\": the first checkpoint from which the run is at 90 % of the oracle or more at every later one; \"first\": its first checkpoint at 90 % or more, whatever came after.\n\n| learner | person | runs (robots) | stays at ≥ 90 % from signal | first at ≥ 90 % | minutes (stays) | {} | {} | changes-mind: stays at 90 % again after |\n|---|---|---|---|---|---|{}{}---|",
        share_head.join(" | "),
        minute_head.join(" | "),
        "---|".repeat(shares.len()),
        "---|".repeat(minutes.len()),
    );
    for row in &r.rows {
        let share: Vec<String> = shares
            .iter()
            .map(|&n| row.at(n).map_or_else(|| "—".into(), |p| pct_ci(&p.share_at_90)))
            .collect();
        let at_minutes: Vec<String> = row.at_minutes.iter().map(|p| pct_ci(&p.robot)).collect();
        let mut back: Vec<String> = row
            .back_after_change
            .iter()
            .map(|b| b.map_or_else(|| "not reached".into(), |n| n.to_string()))
            .collect();
        if back.len() > 1 {
            // The median first ("not reached" counts as larger than any number).
            let values: Vec<f64> = row
                .back_after_change
                .iter()
                .map(|b| b.map_or(f64::INFINITY, |n| n as f64))
                .collect();
            let median = crate::base::metrics::quantile(&values, 0.5);
            let median =
                if median.is_finite() { format!("{median:.1}") } else { "not reached".into() };
            back = vec![format!("median {median} ({})", back.join(", "))];
        }
        let _ = writeln!(
            out,
            "| {} | {} | {} ({}) | {} | {} | {} | {} | {} | {} |",
            row.method.label(),
            row.person,
            row.runs,
            row.robots,
            count_ci(&row.sustained_90, 1),
            count_ci(&row.first_90, 1),
            count_ci(&row.minutes_sustained_90, 2),
            share.join(" | "),
            at_minutes.join(" | "),
            if back.is_empty() { "—".into() } else { back.join(", ") },
        );
    }
}

/// A table of `rows` by the report's signal counts, `intro` above it:
/// each cell `cell(row, its point)`, "—" where there is none.
fn points_table<'a>(
    out: &mut String,
    config: &Config,
    intro: &str,
    rows: impl Iterator<Item = &'a Row>,
    cell: impl Fn(&Row, &PointStats) -> Option<String>,
) {
    let points = &config.personalise.report_at;
    let head: Vec<String> = points.iter().map(|n| format!("{n} signals")).collect();
    let _ = writeln!(
        out,
        "{intro}\n\n| learner | person | {} |\n|---|---|{}",
        head.join(" | "),
        "---|".repeat(points.len())
    );
    for row in rows {
        let cells: Vec<String> = points
            .iter()
            .map(|&n| row.at(n).and_then(|p| cell(row, p)).unwrap_or_else(|| "—".into()))
            .collect();
        let _ =
            writeln!(out, "| {} | {} | {} |", row.method.label(), row.person, cells.join(" | "));
    }
}

fn at_signals(out: &mut String, r: &PersonaliseResults, config: &Config) {
    let intro = "\n## % of the oracle after n signals\n\nThe robot's ratio of means (every run's evaluation returns over every run's optima) with its 95 % interval; beneath, the runs' own median / 10th percentile, and how many runs got n signals (the others, whose robot stopped picking or whose time ran out, count with their last value).";
    points_table(out, config, intro, r.rows.iter(), |row, p| {
        Some(format!(
            "{}<br>{} / {}, {} of {} got there",
            pct_ci(&p.robot),
            pct(p.run_median),
            pct(p.run_p10),
            p.reached,
            row.runs
        ))
    });
}

fn inference_and_robot(out: &mut String, r: &PersonaliseResults, config: &Config) {
    let intro = "\n## Two parts of what is lost\n\n**The inference**: the exact planner (the oracle's dynamic programme) told the posterior mean, its plan scored under the person's true weights, on the same episodes: what the belief alone is worth, with no robot in the way (`infer` rows).";
    let inferring = r.rows.iter().filter(|row| row.method.infers());
    points_table(out, config, intro, inferring, |_, p| p.planner.as_ref().map(pct_ci));
    let t = &r.told_truth_overall;
    let _ = writeln!(
        out,
        "\n**The robot**: each robot told each profile's true weights (sampling, as `infer` is evaluated; `changes-mind` apart), on episodes of its own: what the robot loses when the inference is perfect. Neither part is an upper bound of the other: binary signals fix the weights only up to scale, and the robot acts differently for a scaled w, so a robot told the posterior mean can beat the robot told the truth.\n\n| seed | profiles | % of oracle told the truth (ratio of means) |\n|---|---|---|"
    );
    for c in &r.told_truth {
        let ratio = super::rows::ratio_of_profiles(&c.profiles);
        let _ = writeln!(out, "| {} | {} | {} |", c.seed, c.profiles.len(), pct(ratio));
    }
    let _ = writeln!(
        out,
        "| all | {} | {}; per robot-profile: median {}, 10th percentile {} |",
        t.profiles,
        pct_ci(&t.ratio),
        pct(t.median),
        pct(t.p10)
    );
}

fn collected(out: &mut String, r: &PersonaliseResults, config: &Config) {
    let intro = "\n## What it collects\n\nMean total-variation distance between the collected distribution and that of the oracle's picks (0: it picks what the optimum picks, in the same shares):";
    points_table(out, config, intro, r.rows.iter(), |_, p| {
        p.tv_to_oracle.map(|v| format!("{v:.3}"))
    });
    let names = &config.world.fruit_types;
    if names.len() != 3 {
        return;
    }
    let _ = writeln!(
        out,
        "\nThe `paper` profile (0.6, 0.3, 0.1: every fruit is worth a step, so the oracle picks them all) at each run's last checkpoint, mean over runs ({}):\n",
        names.join(" / ")
    );
    for row in &r.rows {
        let last: Vec<&Vec<f64>> = r
            .runs
            .iter()
            .filter(|run| {
                run.method == row.method && run.person == row.person && run.profile == "paper"
            })
            .filter_map(|run| run.checkpoints.last().map(|c| &c.distribution))
            .collect();
        if last.is_empty() {
            continue;
        }
        let mean: Vec<String> = (0..names.len())
            .map(|k| {
                let m = last.iter().map(|d| d.get(k).copied().unwrap_or(0.0)).sum::<f64>()
                    / last.len() as f64;
                format!("{:.1}", 100.0 * m)
            })
            .collect();
        let _ = writeln!(out, "- {}, {}: {} %", row.method.label(), row.person, mean.join(" / "));
    }
}

/// Each row's runs by the kind of profile taught.
fn by_profile(out: &mut String, r: &PersonaliseResults) {
    let Some(at) = r.rows.iter().flat_map(|row| &row.by_profile).map(|g| g.at).next() else {
        return;
    };
    let _ = writeln!(
        out,
        "\n## By profile\n\nEach row's runs by the kind of profile the person held: `paper` (0.6, 0.3, 0.1: its blueberry is liked a little), `dislike` (0.6, 0.3, -0.5), `random` (held out, drawn from the prior), `weak-like` (drawn from the prior and kept when a type is liked at most a quarter as much as the favourite yet worth a tenth of the liked weight or more). Medians and shares with 95 % bootstrap intervals over robots, then runs.\n\n| learner | person | profiles | runs | stays at ≥ 90 % from signal | runs at ≥ 90 % after {at} signals |\n|---|---|---|---:|---|---|"
    );
    for row in &r.rows {
        for g in &row.by_profile {
            let _ = writeln!(
                out,
                "| {} | {} | {} | {} | {} | {} |",
                row.method.label(),
                row.person,
                g.profiles,
                g.runs,
                count_ci(&g.sustained_90, 1),
                pct_ci(&g.share_at_90),
            );
        }
    }
}

fn left_out(out: &mut String, r: &PersonaliseResults) {
    if r.left_out.is_empty() {
        out.push_str("\n## Left out\n\nNothing: every profile likes something and every run's oracle is positive.\n");
        return;
    }
    let _ = writeln!(out, "\n## Left out ({})\n", r.left_out.len());
    for l in &r.left_out {
        let _ = writeln!(out, "- {}: {}", l.what, l.why);
    }
}

fn how_to_read(out: &mut String, config: &Config) {
    let _ = writeln!(
        out,
        "\n## How these were measured\n\n- **% of oracle** after n signals: over a row's runs, the sum of the robot's mean evaluation returns over the sum of the oracle's on the same episodes (a ratio of means: a profile whose optimum is small weighs no more than its episodes). A run that never got n signals counts with its last value.\n- **Stays at ≥ 90 % from signal n**: the first checkpoint from which every later checkpoint of the run (up to {} signals, the last value carried forward) is at {:.0} % of its oracle or more; \"not reached\" if its last is below. The median is interpolated between runs and counts \"not reached\" as larger than any number, so it is \"not reached\" when half the runs are.\n- **Intervals**: 95 %, percentiles of {} bootstrap resamples that draw robots (seeds) with replacement, then each drawn robot's runs with replacement.\n- **Runs**: each (robot, learner, person, profile, repeat) draws its person, posterior, episodes, acting and evaluation from a seed of its own, so runs of two profiles that a person approves alike do not replay each other.",
        config.personalise.checkpoints.last(),
        100.0 * THRESHOLD,
        RESAMPLES
    );
}

/// Per row and checkpoint of the grid: every statistic, tidy.
pub fn curves_csv(r: &PersonaliseResults) -> String {
    let mut out = String::from(
        "learner,person,signals,minutes,runs,reached,robot,robot_low,robot_high,run_median,run_p10,share_at_90,share_low,share_high,planner,planner_low,planner_high,tv_to_oracle\n",
    );
    let num = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.6}"));
    for row in &r.rows {
        for p in &row.at_signals {
            let planner = p.planner.unwrap_or(Estimate { value: None, low: None, high: None });
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                row.method.slug(),
                row.person,
                p.signals,
                num(p.minutes),
                row.runs,
                p.reached,
                num(p.robot.value),
                num(p.robot.low),
                num(p.robot.high),
                num(p.run_median),
                num(p.run_p10),
                num(p.share_at_90.value),
                num(p.share_at_90.low),
                num(p.share_at_90.high),
                num(planner.value),
                num(planner.low),
                num(planner.high),
                num(p.tv_to_oracle),
            );
        }
    }
    out
}

/// One line per run and checkpoint it reached (for pandas or R).
pub fn runs_csv(r: &PersonaliseResults) -> String {
    let mut out = String::from(
        "learner,person,profile,seed,repeat,signals,steps,minutes,robot_return,oracle_return,planner_return,fraction\n",
    );
    let num = |v: Option<f64>| v.map_or_else(String::new, |v| format!("{v:.6}"));
    for run in &r.runs {
        for c in &run.checkpoints {
            let _ = writeln!(
                out,
                "{},{},{},{},{},{},{},{:.4},{:.6},{},{},{}",
                run.method.slug(),
                run.person,
                run.profile,
                run.seed,
                run.repeat,
                c.signals,
                c.steps,
                c.minutes,
                c.robot_return,
                num(c.oracle_return),
                num(c.planner_return),
                num(c.fraction()),
            );
        }
    }
    out
}

/// `% of oracle against signals`: per row the robot (solid, with its band)
/// and, for `infer`, the planner told the same belief (dashed); PNG and SVG.
pub(super) fn figure(
    r: &PersonaliseResults,
    png: &Path,
    svg: &Path,
) -> Result<(), ExperimentError> {
    crate::experiment::figure::font_setup();
    draw(BitMapBackend::new(png, (1100, 700)).into_drawing_area(), r)
        .map_err(|reason| ExperimentError::Figure { path: png.to_path_buf(), reason })?;
    draw(SVGBackend::new(svg, (1100, 700)).into_drawing_area(), r)
        .map_err(|reason| ExperimentError::Figure { path: svg.to_path_buf(), reason })
}

/// (x, mean, low, high) of a row's robot or planner estimates, in percent.
fn series(row: &Row, pick: impl Fn(&PointStats) -> Option<Estimate>) -> Vec<(f64, f64, f64, f64)> {
    row.at_signals
        .iter()
        .filter_map(|p| {
            let e = pick(p)?;
            let v = 100.0 * e.value?;
            let low = e.low.map_or(v, |l| (100.0 * l).min(v));
            let high = e.high.map_or(v, |h| (100.0 * h).max(v));
            Some((x(p.signals), v, low, high))
        })
        .collect()
}

/// Signals on a log-like axis: checkpoint n at log2(n + 1).
fn x(n: u64) -> f64 {
    ((n + 1) as f64).log2()
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    r: &PersonaliseResults,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let last = r.rows.iter().flat_map(|row| row.at_signals.iter().map(|p| p.signals)).max();
    let all: Vec<(f64, f64, f64, f64)> =
        r.rows.iter().flat_map(|row| series(row, |p| Some(p.robot))).collect();
    // Down to the worst band (a robot can do worse than picking nothing), at least to -20 %.
    let lowest = all.iter().map(|s| s.2).fold(-20.0f64, f64::min).max(-400.0);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "% of oracle against the person's signals (robot solid, planner told its belief dashed)",
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x(last.unwrap_or(1)).max(1.0), lowest..110.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("signals given (log scale)")
        .y_desc("% of oracle (ratio of means, 95 % bootstrap band)")
        .x_label_formatter(&|v| format!("{:.0}", v.exp2() - 1.0))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(
            [(0.0, 100.0 * THRESHOLD), (x(last.unwrap_or(1)).max(1.0), 100.0 * THRESHOLD)],
            BLACK.mix(0.3).stroke_width(1),
        ))
        .map_err(|e| e.to_string())?;
    for (i, row) in r.rows.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let points = series(row, |p| Some(p.robot));
        let band: Vec<(f64, f64)> = points
            .iter()
            .map(|&(x, _, _, hi)| (x, hi))
            .chain(points.iter().rev().map(|&(x, _, lo, _)| (x, lo)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.10))))
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(LineSeries::new(
                points.iter().map(|&(x, m, _, _)| (x, m)),
                colour.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(format!("{}, {}", row.method.label(), row.person))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        let planner = series(row, |p| p.planner);
        chart
            .draw_series(DashedLineSeries::new(
                planner.iter().map(|&(x, m, _, _)| (x, m)),
                6,
                4,
                colour.stroke_width(1),
            ))
            .map_err(|e| e.to_string())?;
    }
    crate::experiment::figure::legend(&mut chart, 13)?;
    root.present().map_err(|e| e.to_string())
}
