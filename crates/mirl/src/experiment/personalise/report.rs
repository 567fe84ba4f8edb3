//! What people read of the `personalise` study: `personalise.md`, the
//! curves CSV and the figure of % of oracle against signals. Everything here
//! reads [`PersonaliseResults`] only.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;

use super::PersonaliseResults;
use crate::config::Config;
use crate::experiment::ExperimentError;
use crate::metrics::MeanCi;

fn percent(c: &Option<MeanCi>) -> String {
    match c {
        Some(c) if c.n > 1 => format!("{:.1} ± {:.1}", 100.0 * c.mean, 100.0 * c.half_width),
        Some(c) => format!("{:.1}", 100.0 * c.mean),
        None => "—".into(),
    }
}

fn signals(s: Option<u64>) -> String {
    s.map_or_else(|| "not reached".into(), |s| s.to_string())
}

/// The profiles the study's people want, in words (the spec's named ones
/// exist only for its three fruit types).
fn profile_list(config: &Config) -> String {
    let p = &config.personalise;
    let random =
        format!("{} held-out random ones (those that like nothing left out)", p.random_profiles);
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

/// The study's table in markdown.
pub fn table(r: &PersonaliseResults, config: &Config) -> String {
    let p = &config.personalise;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# mirl exp personalise: personalising in signals\n\n{} seeds; per seed a robot pre-trained for any preference, taught by one simulated person (binary teacher, the preset's faults) at a time: profiles {}. Credit window {}-{} s. `infer`: {} particles, assumed flip {}, forgetting {}; evaluated told the posterior mean. `a2c` and `tamer` (taught by {}) learn as in `mirl teach` ([session] settings, a constant learning rate) and are evaluated told the prior's mean (a2c sampling, Deep TAMER greedy). % of oracle: {} evaluation episodes, mean ± 95 % CI over runs.\n",
        p.seeds,
        profile_list(config),
        p.credit.min_delay,
        p.credit.max_delay,
        p.infer.particles,
        p.infer.flip,
        p.infer.forget,
        p.fine_tuning_presets.iter().map(|s| s.name()).collect::<Vec<_>>().join(", "),
        p.eval_episodes
    );
    out.push_str("## Pre-training\n\n| seed | env steps | seconds |\n|---|---|---|\n");
    for t in &r.pretraining {
        let seconds = if t.seconds > 0.0 {
            format!("{:.0}", t.seconds)
        } else {
            "— (an earlier run's robot)".into()
        };
        let _ = writeln!(out, "| {} | {} | {seconds} |", t.seed, t.steps);
    }
    let _ = writeln!(
        out,
        "\n## The ceiling: each robot told the person's true weights\n\nWhat a learner that knew the weights at once would reach with this robot (sampling, as `infer` is evaluated; profiles as in the rows below, `changes-mind` apart). The `infer` rows are measured on the same episodes against the same oracle: what they lose below this line is the inference's, what this line loses below 100 % is the robot's.\n\n| seed | profiles | % of oracle told the truth |\n|---|---|---|"
    );
    for c in &r.ceiling {
        let _ = writeln!(out, "| {} | {} | {} |", c.seed, c.profiles.len(), percent(&c.mean));
    }
    let _ = writeln!(
        out,
        "| all | {} | {} |",
        r.ceiling.iter().map(|c| c.profiles.len()).sum::<usize>(),
        percent(&r.ceiling_overall)
    );
    let header: Vec<String> = p.checkpoints.iter().map(|c| format!("{c} signals")).collect();
    let minutes: Vec<String> = p.minutes.iter().map(|m| format!("{m} min")).collect();
    let _ = writeln!(
        out,
        "\n## Signals and minutes to 90 % of oracle; % of oracle after signals and minutes\n\n| learner | person | runs | median signals | median minutes | within 40 | within 160 | changes-mind: back to 90 % after | {} | {} |\n|---|---|---|---|---|---|---|---|{}{}",
        minutes.join(" | "),
        header.join(" | "),
        "---|".repeat(minutes.len()),
        "---|".repeat(header.len())
    );
    for row in &r.rows {
        let back: Vec<String> = row.back_after_change.iter().map(|b| signals(*b)).collect();
        let at: Vec<String> = row.fraction_at.iter().map(|(_, c)| percent(c)).collect();
        let at_minutes: Vec<String> =
            row.fraction_at_minutes.iter().map(|(_, c)| percent(c)).collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {:.0} % | {:.0} % | {} | {} | {} |",
            row.method.label(),
            row.person,
            row.runs,
            signals(row.median_signals_to_90),
            row.median_minutes_to_90.map_or_else(|| "not reached".into(), |m| format!("{m:.1}")),
            100.0 * row.within_40,
            100.0 * row.within_160,
            if back.is_empty() { "—".into() } else { back.join(", ") },
            at_minutes.join(" | "),
            at.join(" | ")
        );
    }
    let _ = writeln!(
        out,
        "\n## What it collects\n\nMean total-variation distance between the collected distribution and that of the oracle's picks (0: it picks what the optimum picks, in the same shares):\n\n| learner | person | {} |\n|---|---|{}",
        header.join(" | "),
        "---|".repeat(header.len())
    );
    for row in &r.rows {
        let tv: Vec<String> = row
            .tv_at
            .iter()
            .map(|(_, c)| c.map_or_else(|| "—".into(), |c| format!("{:.3}", c.mean)))
            .collect();
        let _ = writeln!(out, "| {} | {} | {} |", row.method.label(), row.person, tv.join(" | "));
    }
    if let Some(names) = paper_names(config) {
        let _ = writeln!(
            out,
            "\nThe `paper` profile (0.6, 0.3, 0.1: every fruit is worth a step, so the oracle picks them all) at the last checkpoint each run reached, mean over seeds ({}):\n",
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
            let _ =
                writeln!(out, "- {}, {}: {} %", row.method.label(), row.person, mean.join(" / "));
        }
    }
    out.push_str("\n## The person's time\n\nMean minutes watched by each checkpoint (at the presets' 4 steps a second):\n\n");
    for row in &r.rows {
        let minutes: Vec<String> = row
            .minutes_at
            .iter()
            .map(|(n, m)| format!("{n}: {}", m.map_or_else(|| "—".into(), |m| format!("{m:.1}"))))
            .collect();
        let _ = writeln!(out, "- {}, {}: {}", row.method.label(), row.person, minutes.join(", "));
    }
    out
}

/// The fruit names when the world has the `paper` profile's three types.
fn paper_names(config: &Config) -> Option<&[String]> {
    let names = &config.world.fruit_types;
    (names.len() == 3).then_some(names.as_slice())
}

/// Per row and checkpoint: the mean % of oracle and its band.
pub fn curves_csv(r: &PersonaliseResults) -> String {
    let mut out = String::from("learner,person,signals,mean_fraction,half_width,runs\n");
    for row in &r.rows {
        for (n, c) in &row.fraction_at {
            if let Some(c) = c {
                let _ = writeln!(
                    out,
                    "{},{},{n},{:.6},{:.6},{}",
                    row.method.slug(),
                    row.person,
                    c.mean,
                    c.half_width,
                    c.n
                );
            }
        }
    }
    out
}

/// `% of oracle against signals`, one line per exploration and person, PNG and SVG.
pub(super) fn figure(
    r: &PersonaliseResults,
    png: &Path,
    svg: &Path,
) -> Result<(), ExperimentError> {
    crate::experiment::figure::font_setup();
    draw(BitMapBackend::new(png, (1000, 640)).into_drawing_area(), r)
        .map_err(|reason| ExperimentError::Figure { path: png.to_path_buf(), reason })?;
    draw(SVGBackend::new(svg, (1000, 640)).into_drawing_area(), r)
        .map_err(|reason| ExperimentError::Figure { path: svg.to_path_buf(), reason })
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    r: &PersonaliseResults,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    // Signals on a log-like axis: checkpoint n at log2(n + 1).
    let x = |n: u64| ((n + 1) as f64).log2();
    let last = r.rows.iter().flat_map(|row| row.fraction_at.iter().map(|(n, _)| *n)).max();
    // Down to the worst band (a robot can do worse than picking nothing), at least to -20 %.
    let lowest = r
        .rows
        .iter()
        .flat_map(|row| row.fraction_at.iter().filter_map(|(_, c)| *c))
        .map(|c| 100.0 * (c.mean - c.half_width))
        .fold(-20.0f64, f64::min)
        .max(-400.0);
    let mut chart = ChartBuilder::on(&root)
        .caption("% of oracle against the person's signals", ("sans-serif", 22))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x(last.unwrap_or(1)).max(1.0), lowest..105.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("signals given (log scale)")
        .y_desc("% of oracle")
        .x_label_formatter(&|v| format!("{:.0}", v.exp2() - 1.0))
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, row) in r.rows.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        let points: Vec<(f64, f64, f64)> = row
            .fraction_at
            .iter()
            .filter_map(|(n, c)| c.map(|c| (x(*n), 100.0 * c.mean, 100.0 * c.half_width)))
            .collect();
        let band: Vec<(f64, f64)> = points
            .iter()
            .map(|&(x, m, h)| (x, m + h))
            .chain(points.iter().rev().map(|&(x, m, h)| (x, m - h)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.12))))
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(LineSeries::new(
                points.iter().map(|&(x, m, _)| (x, m)),
                colour.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(format!("{}, {}", row.method.label(), row.person))
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::LowerRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    root.present().map_err(|e| e.to_string())
}
