//! What people read of the `teachers` study: `teachers.md` and the figure
//! of signals to threshold. Everything here reads [`TeachersResults`] only.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;

use super::TeachersResults;
use crate::base::metrics::MeanCi;
use crate::config::{Config, Start};
use crate::experiment::ExperimentError;
use crate::learn::learner::Learner;

fn show(c: &Option<MeanCi>, digits: usize) -> String {
    match c {
        Some(c) if c.n > 1 => format!("{:.digits$} ± {:.digits$}", c.mean, c.half_width),
        Some(c) => format!("{:.digits$}", c.mean),
        None => "—".into(),
    }
}

/// A fraction's mean (and CI) in percent.
fn percent(c: &Option<MeanCi>) -> String {
    let scaled =
        c.map(|c| MeanCi { mean: 100.0 * c.mean, half_width: 100.0 * c.half_width, n: c.n });
    show(&scaled, 1)
}

/// The study's table in markdown.
pub fn table(r: &TeachersResults, config: &Config) -> String {
    let mut out = String::new();
    let t = &config.teachers;
    let _ = writeln!(
        out,
        "# mirl exp teachers: the cost of personalisation\n\nEach run: {} env steps of personalisation from one simulated person per copy ({} copies), `binary` teacher ({}) with preferences {:?}, credit window {}-{} s, threshold: smoothed return {} over {} episodes. {} seeds; mean ± 95 % CI over the seeds that reached it; % of oracle: the personalised robot's evaluation return over the best return of the same episodes.\n",
        t.personalise_steps,
        config.a2c.copies,
        if t.judge_moves { "judging picks and moves" } else { "judging picks only" },
        config.tasks.preferences,
        t.credit.min_delay,
        t.credit.max_delay,
        r.threshold_return,
        t.smoothing_window,
        t.seeds
    );
    out.push_str("| learner | start | person | reached | signals to threshold | steps to threshold | final return | % of oracle | distribution | TV |\n|---|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        let dist: Vec<String> =
            row.distribution.iter().map(|d| format!("{:.0}", 100.0 * d)).collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {}/{} | {} | {} | {} | {} | {} | {} |",
            row.learner,
            row.start.name(),
            row.preset,
            row.reached.0,
            row.reached.1,
            show(&row.signals_to_threshold, 0),
            show(&row.steps_to_threshold, 0),
            show(&row.final_return, 3),
            percent(&row.oracle_fraction),
            dist.join(" / "),
            show(&row.tv, 3)
        );
    }
    let failed: Vec<String> = r
        .runs
        .iter()
        .filter(|run| run.diverged.is_some() || run.picks_per_episode == 0.0)
        .map(|run| {
            format!(
                "- {} {} {} seed {}: {}",
                run.learner,
                run.start.name(),
                run.preset,
                run.seed,
                run.diverged.clone().unwrap_or_else(|| "never picks".into())
            )
        })
        .collect();
    out.push_str("\n## Failed runs\n\n");
    if failed.is_empty() {
        out.push_str("None.\n");
    } else {
        out.push_str(&failed.join("\n"));
        out.push('\n');
    }
    out
}

pub(super) fn figure(r: &TeachersResults, png: &Path, svg: &Path) -> Result<(), ExperimentError> {
    crate::experiment::figure::font_setup();
    let draw = |root: DrawingArea<BitMapBackend<'_>, plotters::coord::Shift>| draw_bars(root, r);
    draw(BitMapBackend::new(png, (1000, 760)).into_drawing_area())
        .map_err(|reason| ExperimentError::Figure { path: png.to_path_buf(), reason })?;
    draw_bars(SVGBackend::new(svg, (1000, 760)).into_drawing_area(), r)
        .map_err(|reason| ExperimentError::Figure { path: svg.to_path_buf(), reason })
}

fn draw_bars<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    r: &TeachersResults,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let n = r.rows.len().max(1);
    let top = r
        .rows
        .iter()
        .filter_map(|row| row.signals_to_threshold.map(|c| c.mean + c.half_width))
        .fold(1.0f64, f64::max);
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Signals a person gives before the robot reaches the threshold",
            ("sans-serif", 22),
        )
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(230)
        .build_cartesian_2d(0.0..top * 1.1, 0.0..n as f64)
        .map_err(|e| e.to_string())?;
    let labels: Vec<String> = r
        .rows
        .iter()
        .map(|row| {
            let reached = if row.signals_to_threshold.is_none() { " (never)" } else { "" };
            format!("{} {} {}{reached}", row.learner, row.start.name(), row.preset)
        })
        .collect();
    chart
        .configure_mesh()
        .disable_y_mesh()
        .y_labels(n * 2 + 1)
        .y_label_formatter(&|y| {
            let i = n.saturating_sub(1 + y.floor() as usize);
            if (y - y.floor() - 0.5).abs() < 0.26 {
                labels.get(i).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .x_desc("signals to threshold (mean, 95 % CI over the seeds that reached it)")
        .label_style(("sans-serif", 14))
        .draw()
        .map_err(|e| e.to_string())?;
    for (i, row) in r.rows.iter().enumerate() {
        let colour = if row.learner == Learner::A2C {
            RGBColor(230, 120, 20)
        } else {
            RGBColor(40, 100, 200)
        };
        let fill = if row.start == Start::Pretrained {
            colour.filled()
        } else {
            colour.mix(0.45).filled()
        };
        if let Some(c) = row.signals_to_threshold {
            // Row 0 at the top.
            let y = (n - 1 - i) as f64;
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(0.0, y + 0.15), (c.mean, y + 0.85)],
                    fill,
                )))
                .map_err(|e| e.to_string())?;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    vec![
                        ((c.mean - c.half_width).max(0.0), y + 0.5),
                        (c.mean + c.half_width, y + 0.5),
                    ],
                    BLACK.stroke_width(2),
                )))
                .map_err(|e| e.to_string())?;
        }
    }
    root.present().map_err(|e| e.to_string())
}
