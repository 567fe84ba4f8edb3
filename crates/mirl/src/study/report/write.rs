//! The report's files: `report.md` for people, tidy CSVs for pandas or R
//! (one row per participant, one per participant and report point), and
//! the figure (each participant's % of the oracle against signals, a panel
//! per condition).

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;

use super::{ParticipantResult, Point, StudyReport};
use crate::experiment::personalise::measure::{Estimate, pct, pct_ci};
use crate::experiment::{ExperimentError, write_file};
use crate::study::folder::csv_field;

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or_else(String::new, |v| format!("{v:.digits$}"))
}

fn weights(w: Option<&Vec<f32>>) -> String {
    w.map_or_else(String::new, |w| w.iter().map(|v| format!("{v}")).collect::<Vec<_>>().join(" "))
}

fn point_name(p: &Point) -> String {
    p.signals.map_or_else(|| "end".into(), |s| s.to_string())
}

/// Writes `report.md`, `participants.csv`, `checkpoints.csv` and
/// `fig_study.png`/`.svg` into `out`.
pub fn write_report(report: &StudyReport, out: &Path) -> Result<(), ExperimentError> {
    write_file(&out.join("participants.csv"), participants_csv(report))?;
    write_file(&out.join("checkpoints.csv"), checkpoints_csv(report))?;
    write_file(&out.join("report.md"), markdown(report))?;
    figure(report, &out.join("fig_study.png"), &out.join("fig_study.svg"))
}

fn participants_csv(report: &StudyReport) -> String {
    let mut header: Vec<String> = [
        "participant",
        "condition",
        "stage",
        "outcome",
        "learner",
        "signals",
        "steps",
        "minutes",
        "signals_per_minute",
        "round_trip_ms",
        "display_ms",
        "fruit_types",
        "stated_before",
        "stated_after",
        "scored_by",
        "oracle_fraction_end",
        "inferred",
        "rank_correlation",
        "signs_agree",
        "signs_stated",
        "signs_disagree",
    ]
    .map(String::from)
    .to_vec();
    header.extend(report.questions.iter().map(|q| format!("answer_{q}")));
    let mut out = header.join(",") + "\n";
    for p in &report.participants {
        let inferred = p
            .inferred
            .as_ref()
            .map(|w| w.iter().map(|v| format!("{v:.4}")).collect::<Vec<_>>().join(" "));
        let mut row = vec![
            p.id.clone(),
            p.condition.clone().unwrap_or_default(),
            p.stage.name().to_string(),
            p.outcome.words(),
            p.learner.clone().unwrap_or_default(),
            p.signals.to_string(),
            p.steps.to_string(),
            format!("{:.3}", p.minutes),
            opt(p.signals_per_minute, 3),
            opt(p.round_trip_ms, 1),
            opt(p.display_ms, 1),
            p.fruit_types.join(" "),
            weights(p.stated_before.as_ref()),
            weights(p.stated_after.as_ref()),
            p.scored_by.clone().unwrap_or_default(),
            opt(p.end(), 4),
            inferred.unwrap_or_default(),
            opt(p.rank_correlation, 4),
            p.signs_agree.map(|a| a.0.to_string()).unwrap_or_default(),
            p.signs_agree.map(|a| a.1.to_string()).unwrap_or_default(),
            p.signs_disagree.join(" "),
        ];
        row.extend(report.questions.iter().map(|q| p.answers.get(q).cloned().unwrap_or_default()));
        out += &row.iter().map(|f| csv_field(f)).collect::<Vec<_>>().join(",");
        out.push('\n');
    }
    out
}

fn checkpoints_csv(report: &StudyReport) -> String {
    let mut out = String::from("participant,condition,after_signals,oracle_fraction\n");
    for p in &report.participants {
        for point in &p.points {
            let _ = writeln!(
                out,
                "{},{},{},{}",
                csv_field(&p.id),
                csv_field(p.condition.as_deref().unwrap_or_default()),
                point_name(point),
                opt(point.fraction, 4)
            );
        }
    }
    out
}

fn mean_ci(e: &Estimate, digits: usize) -> String {
    match (e.value, e.low, e.high) {
        (Some(v), Some(l), Some(h)) => format!("{v:.digits$} ({l:.digits$}–{h:.digits$})"),
        (Some(v), _, _) => format!("{v:.digits$}"),
        _ => "—".into(),
    }
}

fn markdown(report: &StudyReport) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "# Study report: {}\n", report.dir.display());
    let _ = writeln!(
        md,
        "Each robot is rebuilt from its participant's log and scored as `mirl eval --weights` \
         scores it: told what it believed, its returns counted by the participant's stated \
         weights (at the end if given, else before), as % of the oracle on the same episodes. \
         \"After n\" is the robot just before the participant's (n + 1)-th signal; \"end\" is \
         the robot the session saved. Means over participants with a 95 % bootstrap interval; \
         a condition's mean at a point counts only those who reached it.\n"
    );
    let _ = writeln!(md, "## Conditions\n");
    let points: Vec<String> = report
        .conditions
        .first()
        .map(|c| {
            c.at.iter()
                .map(|(s, ..)| s.map_or_else(|| "end".into(), |s| format!("after {s}")))
                .collect()
        })
        .unwrap_or_default();
    let _ = writeln!(
        md,
        "| condition | participants | scored | signals | minutes | {} | rank correlation |",
        points.join(" | ")
    );
    let _ = writeln!(md, "|---|---:|---:|---|---|{}---|", "---|".repeat(points.len()));
    for c in &report.conditions {
        let at: Vec<String> =
            c.at.iter().map(|(_, e, n)| format!("{} (n {n})", pct_ci(e))).collect();
        let _ = writeln!(
            md,
            "| {} | {} | {} | {} | {} | {} | {} |",
            c.name,
            c.participants,
            c.scored,
            mean_ci(&c.signals, 1),
            mean_ci(&c.minutes, 1),
            at.join(" | "),
            mean_ci(&c.rank_correlation, 2)
        );
    }
    if !report.comparisons.is_empty() {
        let _ = writeln!(md, "\n## Between conditions (final % of oracle)\n");
        let _ = writeln!(
            md,
            "| a | b | difference (points) | p (permutation, two-sided) | Hedges' g |"
        );
        let _ = writeln!(md, "|---|---|---:|---:|---:|");
        for c in &report.comparisons {
            let _ = writeln!(
                md,
                "| {} | {} | {:.1} | {:.4} ({} permutations) | {} |",
                c.a,
                c.b,
                100.0 * c.difference,
                c.p,
                c.permutations,
                c.hedges_g.map_or_else(|| "—".into(), |g| format!("{g:.2}"))
            );
        }
    }
    let _ = writeln!(md, "\n## Participants\n");
    let _ = writeln!(
        md,
        "| participant | condition | outcome | signals | minutes | signals / min | stated (scored) | inferred | rank corr. | signs agree | % of oracle: {} |",
        report
            .options_at
            .iter()
            .map(|s| format!("after {s}"))
            .chain(["end".into()])
            .collect::<Vec<_>>()
            .join(", ")
    );
    let _ = writeln!(md, "|---|---|---|---:|---:|---:|---|---|---:|---|---|");
    for p in &report.participants {
        let _ = writeln!(md, "{}", participant_row(p));
    }
    let _ = writeln!(
        md,
        "\nThe figure `fig_study.png` plots each participant's % of the oracle against signals, a \
         panel per condition (the end at their last signal; below -100 % drawn at -100). `participants.csv` has a row per participant (with the \
         questionnaire's answers), `checkpoints.csv` one per participant and report point."
    );
    md
}

fn participant_row(p: &ParticipantResult) -> String {
    let scored = match p.scored_by.as_deref() {
        Some("after") => p.stated_after.as_ref(),
        Some(_) => p.stated_before.as_ref(),
        None => None,
    };
    let stated = scored.map_or_else(
        || "—".into(),
        |w| format!("{} ({})", weights(Some(w)), p.scored_by.as_deref().unwrap_or_default()),
    );
    let inferred = p.inferred.as_ref().map_or_else(
        || "—".into(),
        |w| w.iter().map(|v| format!("{v:+.2}")).collect::<Vec<_>>().join(" "),
    );
    let points: Vec<String> = p.points.iter().map(|q| pct(q.fraction)).collect();
    format!(
        "| {} | {} | {} | {} | {:.1} | {} | {} | {} | {} | {} | {} |",
        p.id,
        p.condition.as_deref().unwrap_or("—"),
        p.outcome.words(),
        p.signals,
        p.minutes,
        p.signals_per_minute.map_or_else(|| "—".into(), |r| format!("{r:.1}")),
        stated,
        inferred,
        p.rank_correlation.map_or_else(|| "—".into(), |r| format!("{r:.2}")),
        p.signs_agree.map_or_else(
            || "—".into(),
            |(a, n)| {
                if p.signs_disagree.is_empty() {
                    format!("{a} of {n}")
                } else {
                    format!("{a} of {n} (not {})", p.signs_disagree.join(", "))
                }
            }
        ),
        if points.is_empty() { "—".into() } else { points.join(", ") }
    )
}

/// Each participant's % of the oracle against signals (the end at their
/// last signal), a panel per condition. PNG and SVG.
fn figure(report: &StudyReport, png: &Path, svg: &Path) -> Result<(), ExperimentError> {
    crate::experiment::figure::font_setup();
    let panels = report.conditions.len().max(1);
    let size = (420 * panels as u32 + 40, 460);
    draw(BitMapBackend::new(png, size).into_drawing_area(), report)
        .map_err(|reason| ExperimentError::Figure { path: png.to_path_buf(), reason })?;
    draw(SVGBackend::new(svg, size).into_drawing_area(), report)
        .map_err(|reason| ExperimentError::Figure { path: svg.to_path_buf(), reason })
}

/// A participant's line in the figure: their condition, id and points.
type Line = (Option<String>, String, Vec<(f64, f64)>);

/// A participant's line: (signals, % of oracle) at each point scored.
fn line(p: &ParticipantResult) -> Vec<(f64, f64)> {
    p.points
        .iter()
        .filter_map(|q| {
            let x = q.signals.unwrap_or(p.signals).min(p.signals) as f64;
            // Below -100 % drawn at the axis (the figure's floor).
            Some((x, (100.0 * q.fraction?).max(-100.0)))
        })
        .collect()
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    report: &StudyReport,
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let names: Vec<String> = report.conditions.iter().map(|c| c.name.clone()).collect();
    let areas = root.split_evenly((1, names.len().max(1)));
    let lines: Vec<Line> =
        report.participants.iter().map(|p| (p.condition.clone(), p.id.clone(), line(p))).collect();
    let most = lines.iter().flat_map(|l| l.2.iter().map(|p| p.0)).fold(10.0f64, f64::max);
    let lowest =
        lines.iter().flat_map(|l| l.2.iter().map(|p| p.1)).fold(0.0f64, f64::min).max(-100.0);
    for (area, name) in areas.iter().zip(&names) {
        let mut chart = ChartBuilder::on(area)
            .caption(format!("{name}: % of oracle under stated weights"), ("sans-serif", 16))
            .margin(12)
            .x_label_area_size(40)
            .y_label_area_size(50)
            .build_cartesian_2d(0.0..most * 1.05, lowest..110.0)
            .map_err(|e| e.to_string())?;
        chart
            .configure_mesh()
            .x_desc("signals")
            .y_desc("% of the oracle")
            .label_style(("sans-serif", 12))
            .draw()
            .map_err(|e| e.to_string())?;
        for (i, (_, id, points)) in lines.iter().filter(|l| l.0.as_ref() == Some(name)).enumerate()
        {
            let colour = Palette99::pick(i).to_rgba();
            chart
                .draw_series(LineSeries::new(points.iter().copied(), colour.stroke_width(2)))
                .map_err(|e| e.to_string())?
                .label(id.clone())
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
                });
            chart
                .draw_series(points.iter().map(|&p| Circle::new(p, 3, colour.filled())))
                .map_err(|e| e.to_string())?;
        }
        crate::experiment::figure::legend(&mut chart, 11)?;
    }
    root.present().map_err(|e| e.to_string())
}
