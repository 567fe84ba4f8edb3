//! What people read of a run: `curves.csv`, `summary.md` and the figures.
//! Everything here reads [`Results`] only.

use std::fmt::Write as _;
use std::path::Path;

use plotters::coord::types::RangedCoordf64;
use plotters::prelude::*;

use super::{CurvePoint, LevelSteps, Results, Robot, of_robot};
use crate::base::metrics::MeanCi;
use crate::experiment::ExperimentError;

/// The aggregated curves, one row per phase and step.
pub fn curves_csv(results: &Results) -> String {
    let mut out = String::from("phase,env_steps,mean,ci_low,ci_high,seeds\n");
    for (phase, curve) in
        [("finetune", &results.finetune_curve), ("baseline", &results.baseline_curve)]
    {
        for p in curve {
            let _ = writeln!(
                out,
                "{phase},{},{:.6},{:.6},{:.6},{}",
                p.env_steps,
                p.mean,
                p.mean - p.half_width,
                p.mean + p.half_width,
                p.n
            );
        }
    }
    out
}

fn pct(v: f64) -> String {
    format!("{:.1} %", 100.0 * v)
}

fn dist(v: &[f64]) -> String {
    v.iter().map(|x| format!("{:.1}", 100.0 * x)).collect::<Vec<_>>().join(" / ")
}

fn ci(c: &Option<MeanCi>, digits: usize) -> String {
    match c {
        Some(c) if c.n > 1 => {
            format!("{:.digits$} ± {:.digits$} (n={})", c.mean, c.half_width, c.n)
        }
        Some(c) => format!("{:.digits$} (n=1)", c.mean),
        None => "—".into(),
    }
}

/// A fraction's mean and CI as percentages.
fn percent_ci(c: &Option<MeanCi>) -> String {
    match c {
        Some(c) if c.n > 1 => format!("{:.1} ± {:.1} %", 100.0 * c.mean, 100.0 * c.half_width),
        Some(c) => format!("{:.1} %", 100.0 * c.mean),
        None => "—".into(),
    }
}

fn steps(s: Option<u64>) -> String {
    s.map_or_else(|| "never".into(), |v| format!("{v}"))
}

fn ratio(r: Option<f64>) -> String {
    r.map_or_else(|| "—".into(), |v| format!("{v:.2}x"))
}

fn threshold_table(out: &mut String, rows: &[LevelSteps]) {
    out.push_str("| level | threshold | fine-tuning steps | baseline steps | ratio | ratio, pre-training counted |\n|---|---|---|---|---|---|\n");
    for t in rows {
        let _ = writeln!(
            out,
            "| {:.0} % | {} | {} | {} | {} | {} |",
            100.0 * t.level,
            t.threshold.map_or_else(|| "—".into(), |v| format!("{v:.3}")),
            steps(t.finetune_steps),
            steps(t.baseline_steps),
            ratio(t.ratio),
            ratio(t.ratio_with_pretraining)
        );
    }
}

/// `summary.md`: our numbers beside the paper's, failures named.
pub fn summary_markdown(r: &Results) -> String {
    let a = &r.aggregate;
    let mut out = String::new();
    let _ = writeln!(out, "# mirl reproduce: the paper's Figure 2\n");
    let _ = writeln!(
        out,
        "{} seeds; pre-training {} env steps; fine-tuning and baseline {} env steps each.\n",
        a.seeds, r.pretrain_steps, r.personalise_steps
    );
    let headline =
        a.mean_curve_thresholds.iter().max_by(|x, y| x.level.total_cmp(&y.level)).cloned();
    out.push_str("## Headline\n\n| | paper | mirl |\n|---|---|---|\n");
    if let Some(h) = &headline {
        let _ = writeln!(
            out,
            "| steps to {:.0} % of the baseline's final performance, baseline / fine-tuning | ~{:.0}x | {} |",
            100.0 * h.level,
            r.paper.speedup,
            ratio(h.ratio)
        );
        let _ = writeln!(
            out,
            "| the same, pre-training steps counted | — | {} |",
            ratio(h.ratio_with_pretraining)
        );
    }
    let finetuned = of_robot(&a.distributions, Robot::Finetuned).cloned();
    let _ = writeln!(
        out,
        "| collected distribution after fine-tuning ({}) | {} | {} |",
        r.fruit_types.join(" / "),
        dist(&r.paper.distribution),
        finetuned.as_deref().map_or_else(|| "—".into(), dist)
    );
    let _ =
        writeln!(out, "| intended distribution | {} | {} |", dist(&a.intended), dist(&a.intended));
    let tv_ft = of_robot(&a.tv, Robot::Finetuned).copied().flatten();
    let _ = writeln!(
        out,
        "| TV distance to the intended distribution | {:.3} | {} |",
        r.paper.tv,
        ci(&tv_ft, 3)
    );
    let _ = writeln!(
        out,
        "| return as % of the oracle's (the best of each episode) | not reported | {} |\n",
        percent_ci(&of_robot(&a.oracle_fraction, Robot::Finetuned).copied().flatten())
    );

    out.push_str("## Steps to threshold (mean curves across seeds)\n\n");
    threshold_table(&mut out, &a.mean_curve_thresholds);
    out.push_str("\nPer-seed ratios (threshold from each seed's own baseline; seeds where both reached it):\n\n");
    for (level, c) in &a.per_seed_ratio {
        let _ = writeln!(out, "- {:.0} %: {}", 100.0 * level, ci(c, 2));
    }
    let _ = writeln!(
        out,
        "\nFinal performance (mean return over the last part of each run): fine-tuning {}, baseline {}.\n",
        ci(&a.finetune_final_return, 3),
        ci(&a.baseline_final_return, 3)
    );

    out.push_str("## The pre-trained robot (descriptor shown)\n\nA robot at chance on the target share (1/K) has learned \"pick\", not \"which fruit\".\n\n| task | picks per episode | target type's share of picks |\n|---|---|---|\n");
    for ((task, picks), (_, share)) in
        a.pretrained_picks_per_episode.iter().zip(&a.pretrained_target_share)
    {
        let _ = writeln!(out, "| {task} | {} | {} |", ci(picks, 2), ci(share, 3));
    }
    let _ = write!(
        out,
        "\n## Collected-fruit distributions ({} episodes per seed)\n\n",
        r.eval_episodes
    );
    out.push_str("| robot | stochastic | greedy | TV (stochastic) | fruits picked per episode | % of oracle (stochastic) |\n|---|---|---|---|---|---|\n");
    for (((((robot, d), (_, g)), (_, tv)), (_, picks)), (_, of)) in a
        .distributions
        .iter()
        .zip(&a.distributions_greedy)
        .zip(&a.tv)
        .zip(&a.picks_per_episode)
        .zip(&a.oracle_fraction)
    {
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            robot.name(),
            dist(d),
            dist(g),
            ci(tv, 3),
            ci(picks, 2),
            percent_ci(of)
        );
    }
    let _ = writeln!(
        out,
        "| oracle (the best return of each episode: {}) | {} | | | | 100 % |",
        ci(&a.oracle_return, 3),
        dist(&a.oracle_distribution)
    );
    let _ = writeln!(out, "| intended | {} | | | | |", dist(&a.intended));
    let _ = writeln!(
        out,
        "| paper, after fine-tuning | {} | | {:.3} | | |\n",
        dist(&r.paper.distribution),
        r.paper.tv
    );
    out.push_str("## Failed seeds\n\n");
    let failed: Vec<_> = r.per_seed.iter().filter(|s| !s.failures.is_empty()).collect();
    if failed.is_empty() {
        out.push_str("None: every seed picked, reached every threshold, and stayed finite.\n");
    }
    for s in failed {
        for f in &s.failures {
            let _ = writeln!(out, "- seed {}: {f}", s.seed);
        }
    }
    out.push_str("\n## Per seed\n\n| seed | pre-train final return | fine-tune final | baseline final | ratio at headline level | fine-tuned distribution |\n|---|---|---|---|---|---|\n");
    for s in &r.per_seed {
        let head = s.thresholds.iter().max_by(|x, y| x.level.total_cmp(&y.level));
        let _ = writeln!(
            out,
            "| {} | {} | {} | {} | {} | {} |",
            s.seed,
            s.pretrain.final_return.map_or_else(|| "—".into(), |v| format!("{v:.3}")),
            s.finetune.final_return.map_or_else(|| "—".into(), |v| format!("{v:.3}")),
            s.baseline.final_return.map_or_else(|| "—".into(), |v| format!("{v:.3}")),
            ratio(head.and_then(|h| h.ratio)),
            dist(&s.finetuned.stochastic.distribution)
        );
    }
    out.push_str("\n## Reading these numbers\n\n");
    for (name, prev, last) in [
        ("baseline", &a.baseline_previous_return, &a.baseline_final_return),
        ("fine-tuning", &a.finetune_previous_return, &a.finetune_final_return),
    ] {
        if let (Some(p), Some(l)) = (prev, last) {
            let rising = l.mean > p.mean * 1.02 + 1e-9;
            let _ = writeln!(
                out,
                "- The {name} curve {} at the end of its budget: mean return {:.3} over the second-last part of the run, {:.3} over the last.{}",
                if rising { "was still rising" } else { "had levelled off" },
                p.mean,
                l.mean,
                if rising && name == "baseline" {
                    " Its final performance, and so every threshold, is set by the budget: a longer `personalise_steps` raises both."
                } else {
                    ""
                }
            );
        }
    }
    out.push_str("- With all-positive preferences and enough time, a return-maximising robot picks every fruit, so its collected distribution tends to the *available* one (1/K each), not to the intended one; the paper's distribution is that of a partly trained robot.\n");
    out.push_str("- The ratio measures mostly the general \"find fruit and pick it\" skill the pre-trained robot brings, against a threshold set by a budget-limited baseline; with the pre-training steps counted the comparison is the other column.\n");
    let _ = writeln!(
        out,
        "- Pre-trained robot's target share per task is {}: compare with chance, {}.",
        a.pretrained_target_share.iter().map(|(_, c)| ci(c, 3)).collect::<Vec<_>>().join(", "),
        pct(1.0 / r.fruit_types.len().max(1) as f64)
    );
    out
}

fn figure_error(path: &Path) -> impl Fn(String) -> ExperimentError + '_ {
    move |reason| ExperimentError::Figure { path: path.to_path_buf(), reason }
}

const FT_COLOUR: RGBColor = RGBColor(230, 120, 20);
const BASE_COLOUR: RGBColor = RGBColor(40, 100, 200);

/// Draws the series labels of a chart in a framed box at `position`.
fn legend<'a, DB: DrawingBackend + 'a>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<RangedCoordf64, RangedCoordf64>>,
    position: SeriesLabelPosition,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .position(position)
        .background_style(WHITE.mix(0.9))
        .border_style(BLACK.mix(0.3))
        .label_font(("sans-serif", 15))
        .draw()
        .map_err(|e| e.to_string())
}

fn draw_curves<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    r: &Results,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let points = r.finetune_curve.iter().chain(&r.baseline_curve);
    let x_max = points.clone().map(|p| p.env_steps).max().unwrap_or(1).max(1) as f64;
    let (mut y_min, mut y_max) = points.fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
        (lo.min(p.mean - p.half_width), hi.max(p.mean + p.half_width))
    });
    if !y_min.is_finite() {
        (y_min, y_max) = (0.0, 1.0);
    }
    let pad = ((y_max - y_min) * 0.05).max(0.01);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Personalisation: fine-tuned from pre-training vs A2C from scratch",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..x_max / 1e6, (y_min - pad)..(y_max + pad))
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc("environment steps (millions)")
        .y_desc(format!("mean return, last {} episodes", r.smoothing_window))
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| e.to_string())?;
    for (name, curve, colour) in [
        ("fine-tuned (MIRL)", &r.finetune_curve, FT_COLOUR),
        ("A2C from scratch", &r.baseline_curve, BASE_COLOUR),
    ] {
        let band: Vec<(f64, f64)> = curve
            .iter()
            .map(|p| (p.env_steps as f64 / 1e6, p.mean + p.half_width))
            .chain(curve.iter().rev().map(|p| (p.env_steps as f64 / 1e6, p.mean - p.half_width)))
            .collect();
        chart
            .draw_series(std::iter::once(Polygon::new(band, colour.mix(0.2))))
            .map_err(|e| e.to_string())?;
        chart
            .draw_series(LineSeries::new(
                curve.iter().map(|p: &CurvePoint| (p.env_steps as f64 / 1e6, p.mean)),
                colour.stroke_width(2),
            ))
            .map_err(|e| e.to_string())?
            .label(name)
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 20, y)], colour.stroke_width(2))
            });
    }
    if let Some(t) =
        r.aggregate.mean_curve_thresholds.iter().max_by(|a, b| a.level.total_cmp(&b.level))
        && let Some(threshold) = t.threshold
    {
        let label = format!("{:.0} % of the baseline's final performance", 100.0 * t.level);
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, threshold), (x_max / 1e6, threshold)],
                BLACK.mix(0.5),
            ))
            .map_err(|e| e.to_string())?
            .label(label)
            .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], BLACK.mix(0.5)));
    }
    legend(&mut chart, SeriesLabelPosition::LowerRight)?;
    root.present().map_err(|e| e.to_string())
}

fn draw_distribution<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    r: &Results,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let mut groups: Vec<(String, Vec<f64>)> =
        vec![("intended".into(), r.aggregate.intended.clone())];
    if r.paper.distribution.len() == r.fruit_types.len() {
        groups.push(("paper (fine-tuned)".into(), r.paper.distribution.clone()));
    }
    groups.extend(
        r.aggregate.distributions.iter().map(|(robot, d)| (robot.name().into(), d.clone())),
    );
    let colours = [
        RGBColor(90, 90, 90),
        RGBColor(160, 160, 160),
        RGBColor(120, 180, 90),
        FT_COLOUR,
        BASE_COLOUR,
    ];
    let k = r.fruit_types.len();
    let g = groups.len();
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Collected-fruit distribution (stochastic policy, mean over seeds)",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..k as f64, 0.0..100.0)
        .map_err(|e| e.to_string())?;
    let names = r.fruit_types.clone();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(k * 2 + 1)
        .x_label_formatter(&|x| {
            let i = x.floor() as usize;
            if (x - x.floor() - 0.5).abs() < 0.26 {
                names.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc("share of fruits picked (%)")
        .label_style(("sans-serif", 15))
        .draw()
        .map_err(|e| e.to_string())?;
    let width = 0.8 / g as f64;
    for (gi, (name, d)) in groups.iter().enumerate() {
        let colour = colours[gi % colours.len()];
        chart
            .draw_series(d.iter().enumerate().map(|(ki, v)| {
                let x0 = ki as f64 + 0.1 + gi as f64 * width;
                Rectangle::new([(x0, 0.0), (x0 + width * 0.9, 100.0 * v)], colour.filled())
            }))
            .map_err(|e| e.to_string())?
            .label(name.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 12, y + 5)], colour.filled()));
    }
    legend(&mut chart, SeriesLabelPosition::UpperRight)?;
    root.present().map_err(|e| e.to_string())
}

/// Draws Figure 2a and 2b, each as PNG and SVG, into `dir`.
pub fn figures(r: &Results, dir: &Path) -> Result<(), ExperimentError> {
    crate::experiment::figure::font_setup();
    let size = (960, 600);
    let a_png = dir.join("fig2a_learning_curves.png");
    draw_curves(BitMapBackend::new(&a_png, size).into_drawing_area(), r)
        .map_err(figure_error(&a_png))?;
    let a_svg = dir.join("fig2a_learning_curves.svg");
    draw_curves(SVGBackend::new(&a_svg, size).into_drawing_area(), r)
        .map_err(figure_error(&a_svg))?;
    let b_png = dir.join("fig2b_distribution.png");
    draw_distribution(BitMapBackend::new(&b_png, size).into_drawing_area(), r)
        .map_err(figure_error(&b_png))?;
    let b_svg = dir.join("fig2b_distribution.svg");
    draw_distribution(SVGBackend::new(&b_svg, size).into_drawing_area(), r)
        .map_err(figure_error(&b_svg))?;
    Ok(())
}
