//! Is the stop estimate honest? Over a study's runs, what the robot said
//! it would reach if teaching stopped ([`crate::learn::stop_estimate`]) against what it
//! then measured at the same checkpoint.
//!
//! Three questions, per person and over every person: how far the median
//! estimate is from the truth (mean absolute error, in points of % of
//! oracle); when the robot says "at least 90 %" (its lower bound at 90 %
//! or more), how often the truth is at 90 % or more (it promises at least
//! nine times in ten); and, as a study that ends a session at the first
//! such checkpoint would, how many signals that takes and how often the
//! robot then holds 90 %. Every run's checkpoints of the grid count, the
//! `changes-mind` profile's too (its truth, after the change, is against
//! the new weights, which the estimate must discover); runs whose % of
//! oracle is undefined are left out, as everywhere.

use std::fmt::Write as _;
use std::path::Path;

use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::measure::{Estimate, bootstrap, pct, pct_ci, quantile};
use super::{Method, RunResult};
use crate::base::streams::Stream;
use crate::experiment::ExperimentError;
use crate::experiment::personalise::taught::Checkpoint;

/// The level the robot's "at least" is held to.
pub const LEVEL: f64 = 0.9;

/// One checkpoint's estimate against its truth (fractions).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Pair {
    median: f64,
    at_least: f64,
    truth: f64,
}

impl Pair {
    fn of(c: &Checkpoint) -> Option<Self> {
        let e = c.stop_estimate?;
        Some(Pair { median: e.median, at_least: e.at_least, truth: c.fraction()? })
    }
    fn says(&self) -> bool {
        self.at_least >= LEVEL
    }
    fn holds(&self) -> bool {
        self.truth >= LEVEL
    }
}

/// One run's pairs, and where it would have stopped.
#[derive(Debug, Clone)]
struct RunPairs {
    method: Method,
    person: String,
    seed: u64,
    pairs: Vec<(u64, Pair)>,
}

impl RunPairs {
    fn of(run: &RunResult) -> Self {
        let pairs =
            run.checkpoints.iter().filter_map(|c| Some((c.signals, Pair::of(c)?))).collect();
        Self { method: run.method, person: run.person.clone(), seed: run.seed, pairs }
    }
    /// The first checkpoint at which it says "at least 90 %".
    fn stop(&self) -> Option<&(u64, Pair)> {
        self.pairs.iter().find(|(_, p)| p.says())
    }
}

/// The stop estimate's record over one row's runs (or every row's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Calibration {
    /// The learner (none: every row of the study).
    pub method: Option<Method>,
    /// The person (`every person` for the whole study).
    pub person: String,
    /// Runs with an estimate.
    pub runs: usize,
    /// Checkpoints with an estimate and a defined % of oracle.
    pub checkpoints: usize,
    /// Mean absolute error of the median estimate (a fraction).
    pub mae: Estimate,
    /// Median absolute error.
    pub median_error: Option<f64>,
    /// Checkpoints at which it said "at least 90 %".
    pub said: usize,
    /// The share of those at which the truth was at 90 % or more.
    pub held: Estimate,
    /// Runs that said so at some checkpoint.
    pub stopped: usize,
    /// Median signals to the first such checkpoint (over those runs).
    pub signals_to_stop: Option<f64>,
    /// The share of those runs at 90 % or more at that checkpoint.
    pub held_at_stop: Estimate,
}

/// Per row of `rows` ((method, person) pairs) and over all: the estimate's record.
pub fn calibrations(
    runs: &[RunResult],
    rows: &[(Method, String)],
    seeds: &[u64],
    first_seed: u64,
) -> Vec<Calibration> {
    let all: Vec<RunPairs> = runs
        .iter()
        .filter(|r| r.defined())
        .map(RunPairs::of)
        .filter(|r| !r.pairs.is_empty())
        .collect();
    let mut out: Vec<Calibration> = rows
        .iter()
        .enumerate()
        .filter_map(|(i, (method, person))| {
            let mine: Vec<&RunPairs> =
                all.iter().filter(|r| r.method == *method && &r.person == person).collect();
            (!mine.is_empty())
                .then(|| calibration(Some(*method), person, &mine, seeds, first_seed, i))
        })
        .collect();
    let everyone: Vec<&RunPairs> = all.iter().collect();
    if !everyone.is_empty() {
        out.push(calibration(None, "every person", &everyone, seeds, first_seed, rows.len()));
    }
    out
}

fn calibration(
    method: Option<Method>,
    person: &str,
    runs: &[&RunPairs],
    seeds: &[u64],
    first_seed: u64,
    row: usize,
) -> Calibration {
    let clusters: Vec<Vec<&RunPairs>> = seeds
        .iter()
        .map(|&s| runs.iter().copied().filter(|r| r.seed == s).collect::<Vec<_>>())
        .filter(|c| !c.is_empty())
        .collect();
    let seed =
        |statistic| Stream::PersonaliseCalibrationBootstrap { row, statistic }.seed(first_seed);
    let pairs = |rs: &[&&RunPairs]| -> Vec<Pair> {
        rs.iter().flat_map(|r| r.pairs.iter().map(|(_, p)| *p)).collect()
    };
    let mean =
        |v: &[f64]| if v.is_empty() { f64::NAN } else { v.iter().sum::<f64>() / v.len() as f64 };
    let mae = bootstrap(&clusters, seed(0), |rs| {
        mean(&pairs(rs).iter().map(|p| (p.median - p.truth).abs()).collect::<Vec<_>>())
    });
    let held = bootstrap(&clusters, seed(1), |rs| {
        let said: Vec<f64> =
            pairs(rs).iter().filter(|p| p.says()).map(|p| f64::from(u8::from(p.holds()))).collect();
        mean(&said)
    });
    let held_at_stop = bootstrap(&clusters, seed(2), |rs| {
        let at: Vec<f64> = rs
            .iter()
            .filter_map(|r| r.stop())
            .map(|(_, p)| f64::from(u8::from(p.holds())))
            .collect();
        mean(&at)
    });
    let every: Vec<Pair> = runs.iter().flat_map(|r| r.pairs.iter().map(|(_, p)| *p)).collect();
    let errors: Vec<f64> = every.iter().map(|p| (p.median - p.truth).abs()).collect();
    let stops: Vec<f64> = runs.iter().filter_map(|r| r.stop()).map(|(n, _)| *n as f64).collect();
    Calibration {
        method,
        person: person.to_string(),
        runs: runs.len(),
        checkpoints: every.len(),
        mae,
        median_error: (!errors.is_empty()).then(|| quantile(&errors, 0.5)),
        said: every.iter().filter(|p| p.says()).count(),
        held,
        stopped: stops.len(),
        signals_to_stop: (!stops.is_empty()).then(|| quantile(&stops, 0.5)),
        held_at_stop,
    }
}

/// The report's section.
pub fn section(out: &mut String, calibrations: &[Calibration]) {
    if calibrations.is_empty() {
        return;
    }
    let _ = writeln!(
        out,
        "\n## Knowing when it has learnt enough (the stop estimate)\n\n\
         At every checkpoint an `infer` robot estimated, from its posterior and the planner, the % of \
         the oracle it would reach if teaching stopped there (the median over draws from its \
         posterior) and a lower bound it reaches with 90 % posterior chance (\"at least\"). Against \
         what it then measured at that checkpoint: the median's mean absolute error (points of % of \
         oracle, 95 % interval over robots then runs), and when the bound said ≥ {:.0} %, how often \
         the truth was ≥ {:.0} % (it promises at least 90 % of the time), at every such checkpoint \
         and at the first (where a study that stops there would stop).\n\n\
         | learner | person | runs | checkpoints | MAE of the median | median error | said ≥ 90 % | true ≥ 90 % when said | runs that said it | median signals to it | true ≥ 90 % there |\n\
         |---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        100.0 * LEVEL,
        100.0 * LEVEL
    );
    for c in calibrations {
        let method = c.method.map_or_else(|| "every learner".to_string(), |m| m.label());
        let _ = writeln!(
            out,
            "| {method} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
            c.person,
            c.runs,
            c.checkpoints,
            pct_ci(&c.mae),
            pct(c.median_error),
            c.said,
            pct_ci(&c.held),
            c.stopped,
            c.signals_to_stop.map_or_else(|| "—".into(), |v| format!("{v:.1}")),
            pct_ci(&c.held_at_stop),
        );
    }
    out.push_str("\nThe figure `fig_stop_estimate.png` plots the estimate against the truth.\n");
}

/// Every checkpoint's estimate and truth, tidy.
pub fn csv(runs: &[RunResult]) -> String {
    let mut out = String::from("run,person,signals,median,at_least,likes_something,truth\n");
    for r in runs.iter().filter(|r| r.defined()) {
        for c in &r.checkpoints {
            if let (Some(e), Some(t)) = (c.stop_estimate, c.fraction()) {
                let _ = writeln!(
                    out,
                    "\"{}\",{},{},{:.6},{:.6},{:.4},{:.6}",
                    r.name(),
                    r.person,
                    c.signals,
                    e.median,
                    e.at_least,
                    e.likes_something,
                    t
                );
            }
        }
    }
    out
}

/// The calibration figure: left, the median estimate against the truth
/// (binned means of the truth, per person, and the diagonal); right, per
/// bin of the lower bound, the share of checkpoints whose truth was at
/// least the bin's lower edge (what a bound in it promises), against the
/// promised 90 %. PNG and SVG.
pub fn figure(runs: &[RunResult], png: &Path, svg: &Path) -> Result<(), ExperimentError> {
    crate::experiment::figure::font_setup();
    draw(BitMapBackend::new(png, (1200, 560)).into_drawing_area(), runs)
        .map_err(|reason| ExperimentError::Figure { path: png.to_path_buf(), reason })?;
    draw(SVGBackend::new(svg, (1200, 560)).into_drawing_area(), runs)
        .map_err(|reason| ExperimentError::Figure { path: svg.to_path_buf(), reason })
}

/// Bins of 10 points of % from 0 to 100 (below 0 in the first, above 100 in the last).
const BINS: usize = 10;

fn bin(v: f64) -> usize {
    ((v * BINS as f64).floor().max(0.0) as usize).min(BINS - 1)
}

/// A person's line: per bin with points, (bin centre %, statistic %, count).
type Line = (String, Vec<(f64, f64, usize)>);

/// Per person: (bin centre %, statistic %, count) of the bins with points.
fn binned(runs: &[RunResult], x: impl Fn(&Pair) -> f64, y: impl Fn(&[Pair]) -> f64) -> Vec<Line> {
    let mut people: Vec<String> = Vec::new();
    for r in runs {
        if !people.contains(&r.person) {
            people.push(r.person.clone());
        }
    }
    people
        .into_iter()
        .map(|person| {
            let mut bins: Vec<Vec<Pair>> = vec![Vec::new(); BINS];
            for r in runs.iter().filter(|r| r.defined() && r.person == person) {
                for p in r.checkpoints.iter().filter_map(Pair::of) {
                    bins[bin(x(&p))].push(p);
                }
            }
            let points = bins
                .iter()
                .enumerate()
                .filter(|(_, b)| !b.is_empty())
                .map(|(i, b)| (100.0 * (i as f64 + 0.5) / BINS as f64, 100.0 * y(b), b.len()))
                .collect();
            (person, points)
        })
        .collect()
}

/// Per person, per bin of `x` with points: the share of its points for
/// which `holds(point, the bin's lower edge)`.
fn binned_by_edge(
    runs: &[RunResult],
    x: impl Fn(&Pair) -> f64,
    holds: impl Fn(&Pair, f64) -> bool,
) -> Vec<Line> {
    binned(runs, &x, |b| {
        let edge = b.first().map_or(0.0, |p| (bin(x(p)) as f64 / BINS as f64).max(0.0));
        b.iter().filter(|p| holds(p, edge)).count() as f64 / b.len() as f64
    })
}

fn draw<DB: DrawingBackend>(
    root: DrawingArea<DB, plotters::coord::Shift>,
    runs: &[RunResult],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    root.fill(&WHITE).map_err(|e| e.to_string())?;
    let (left, right) = root.split_horizontally(600);
    let mean_truth = binned(
        runs,
        |p| p.median,
        |b| b.iter().map(|p| p.truth.clamp(-1.0, 1.1)).sum::<f64>() / b.len() as f64,
    );
    // A bound in the bin [x, x + 10 %) says "at least x": how often the truth was.
    let reached = binned_by_edge(runs, |p| p.at_least, |p, edge| p.truth >= edge);
    panel(
        &left,
        "median estimate against the truth",
        "estimated % of oracle (bins of 10)",
        "true % of oracle (mean in the bin)",
        &mean_truth,
        &[(0.0, 0.0), (100.0, 100.0)],
    )?;
    panel(
        &right,
        "\"at least x %\": how often the truth was",
        "\"at least\" % of oracle (bins of 10, x its lower edge)",
        "% of checkpoints whose truth was at least x",
        &reached,
        &[(0.0, 100.0 * LEVEL), (100.0, 100.0 * LEVEL)],
    )?;
    root.present().map_err(|e| e.to_string())
}

fn panel<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    title: &str,
    x_desc: &str,
    y_desc: &str,
    series: &[Line],
    reference: &[(f64, f64)],
) -> Result<(), String>
where
    DB::ErrorType: 'static,
{
    let lowest =
        series.iter().flat_map(|(_, s)| s.iter().map(|p| p.1)).fold(0.0f64, f64::min).max(-100.0);
    let mut chart = ChartBuilder::on(area)
        .caption(title, ("sans-serif", 18))
        .margin(15)
        .x_label_area_size(45)
        .y_label_area_size(60)
        .build_cartesian_2d(0.0..100.0, lowest..110.0)
        .map_err(|e| e.to_string())?;
    chart
        .configure_mesh()
        .x_desc(x_desc)
        .y_desc(y_desc)
        .label_style(("sans-serif", 13))
        .draw()
        .map_err(|e| e.to_string())?;
    chart
        .draw_series(LineSeries::new(reference.iter().copied(), BLACK.mix(0.5).stroke_width(1)))
        .map_err(|e| e.to_string())?;
    for (i, (person, points)) in series.iter().enumerate() {
        let colour = Palette99::pick(i).to_rgba();
        chart
            .draw_series(LineSeries::new(points.iter().map(|p| (p.0, p.1)), colour.stroke_width(2)))
            .map_err(|e| e.to_string())?
            .label(person.clone())
            .legend(move |(x, y)| {
                PathElement::new(vec![(x, y), (x + 18, y)], colour.stroke_width(2))
            });
        chart
            .draw_series(points.iter().map(|p| {
                let r = 2 + ((p.2 as f64).log10().max(0.0) as i32);
                Circle::new((p.0, p.1), r, colour.filled())
            }))
            .map_err(|e| e.to_string())?;
    }
    crate::experiment::figure::legend(&mut chart, 12)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::infer::Exploration;
    use crate::learn::learner::Learner;
    use crate::learn::stop_estimate::StopEstimate;

    const METHOD: Method =
        Method { learner: Learner::INFER, exploration: Some(Exploration::Thompson) };

    /// A run of robot `seed` whose checkpoints are (signals, truth, at_least, median).
    fn run(seed: u64, points: &[(u64, f64, f64, f64)]) -> RunResult {
        let plain: Vec<(u64, f64)> = points.iter().map(|&(n, t, _, _)| (n, t)).collect();
        let mut checkpoints = super::super::measure::tests::run(&plain);
        for (c, &(_, _, at_least, median)) in checkpoints.iter_mut().zip(points) {
            c.stop_estimate =
                Some(StopEstimate { median, at_least, confidence: 0.9, likes_something: 1.0 });
        }
        RunResult {
            method: METHOD,
            person: "attentive".into(),
            profile: "paper".into(),
            weights: vec![0.6, 0.3, 0.1],
            seed,
            repeat: 0,
            checkpoints,
            at_minutes: Vec::new(),
            sustained_90: None,
            first_90: None,
            minutes_sustained_90: None,
            back_after_change: None,
        }
    }

    #[test]
    fn the_record_is_counted_by_hand() {
        // Robot 0: says 90 % at signal 2 (true 0.95, held), again at 3 (true 0.85, not).
        // Robot 1: never says it; its median is off by 0.3 and 0.1.
        let runs = vec![
            run(0, &[(1, 0.5, 0.2, 0.6), (2, 0.95, 0.9, 0.95), (3, 0.85, 0.92, 0.97)]),
            run(1, &[(1, 0.4, 0.1, 0.7), (2, 0.6, 0.3, 0.7)]),
        ];
        let rows = vec![(METHOD, "attentive".to_string())];
        let c = calibrations(&runs, &rows, &[0, 1], 0);
        assert_eq!(c.len(), 2, "the row and every person");
        let row = &c[0];
        assert_eq!((row.runs, row.checkpoints, row.said, row.stopped), (2, 5, 2, 1));
        // |0.6-0.5| + 0 + |0.97-0.85| + |0.7-0.4| + |0.7-0.6| = 0.62, over 5.
        assert!((row.mae.value.unwrap() - 0.124).abs() < 1e-12, "{row:?}");
        assert!((row.median_error.unwrap() - 0.1).abs() < 1e-12, "{row:?}");
        // Of the two checkpoints that said it, one held; at the first (signal 2) it held.
        assert_eq!(row.held.value, Some(0.5));
        assert_eq!(row.signals_to_stop, Some(2.0));
        assert_eq!(row.held_at_stop.value, Some(1.0));
        assert_eq!(c[1].person, "every person");
        assert_eq!(c[1].checkpoints, 5);
    }

    #[test]
    fn a_run_never_estimated_is_not_counted() {
        let mut plain = run(0, &[(1, 0.5, 0.2, 0.6)]);
        plain.checkpoints[0].stop_estimate = None;
        let rows = vec![(METHOD, "attentive".to_string())];
        assert!(calibrations(&[plain], &rows, &[0], 0).is_empty());
    }

    #[test]
    fn a_bound_is_held_to_its_bin_s_lower_edge() {
        // Bounds of 0.93 and 0.97 say "at least 90 %": truths 0.91 and 0.89.
        let runs = vec![run(0, &[(1, 0.91, 0.93, 1.0), (2, 0.89, 0.97, 1.0), (3, 0.5, 0.42, 0.6)])];
        let lines = binned_by_edge(&runs, |p| p.at_least, |p, edge| p.truth >= edge);
        assert_eq!(lines.len(), 1);
        let (person, points) = &lines[0];
        assert_eq!(person, "attentive");
        assert_eq!(points, &vec![(45.0, 100.0, 1), (95.0, 50.0, 2)]);
    }

    #[test]
    fn bins_hold_the_ends() {
        assert_eq!(bin(-3.0), 0);
        assert_eq!(bin(0.95), 9);
        assert_eq!(bin(1.4), 9);
        assert_eq!(bin(0.31), 3);
    }
}
