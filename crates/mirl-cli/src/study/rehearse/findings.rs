//! What the rehearsal finds beyond the report: the teacher twins against
//! who the participants were, and the participants a condition needs at
//! 80 % power.

use std::path::Path;

use anyhow::{Context, Result};
use mirl::base::streams::Stream;

use super::*;

/// The median delay a delay stands for.
pub(super) fn median_delay(delay: mirl::people::person::Delay) -> f64 {
    match delay {
        mirl::people::person::Delay::Fixed { seconds } => seconds,
        mirl::people::person::Delay::Uniform { min, max } => (min + max) / 2.0,
        mirl::people::person::Delay::LogNormal { median, .. } => median,
    }
}

/// Each participant's twin against who they were: the errors of its
/// parameters, in `report/twins.md` (appended to `report.md`) and on stdout.
pub(super) fn twin_errors(who: &[Participant], out: &Path) -> Result<()> {
    let fits = crate::study::twins(out, None)?;
    let mut md = String::from(
        "\n## Teacher twins against who they were\n\nEach participant's twin (`mirl study twin`, \
         `report/twins/<id>.toml`) fitted from their log and stated weights, against the \
         simulated person they were (a uniform delay's median is its middle; a person \
         without a bias has 0).\n\n| participant | person | share judged (true) | flip (true) \
         | delay median s (true) | bias (true) | judges moves (true) |\n|---|---|---|---|---|---|---|\n",
    );
    let mut errors: [Vec<f64>; 4] = Default::default();
    for (id, fit) in &fits {
        let Some(p) = who.iter().find(|p| p.id() == *id) else {
            continue;
        };
        let faults = p.person.faults();
        let bias = if p.person.model_name() == "positive-bias" {
            p.person.params().get("bias").and_then(toml::Value::as_float).unwrap_or(0.5)
        } else {
            0.0
        };
        let truth = [
            faults.feedback_probability,
            faults.flip_probability,
            median_delay(faults.delay),
            bias,
        ];
        let got = [fit.feedback_probability, fit.flip_probability, fit.delay_median, fit.bias];
        let mut cells = Vec::new();
        for (i, (g, t)) in got.iter().zip(truth).enumerate() {
            if let Some(g) = g {
                errors[i].push((g - t).abs());
            }
            cells.push(format!("{} ({t:.2})", g.map_or_else(|| "—".into(), |g| format!("{g:.2}"))));
        }
        let moves = p.person.model_name() == "judges-moves";
        md += &format!(
            "| {id} | {} | {} | {} ({moves}) |\n",
            p.person.name(),
            cells.join(" | "),
            fit.judges_moves
        );
    }
    let mean = |e: &[f64]| {
        if e.is_empty() {
            "—".to_string()
        } else {
            format!("{:.3}", e.iter().sum::<f64>() / e.len() as f64)
        }
    };
    let summary = format!(
        "twins: mean absolute error of the share judged {}, the flip rate {}, the median delay {} s, \
         the bias {} (over {} participants)",
        mean(&errors[0]),
        mean(&errors[1]),
        mean(&errors[2]),
        mean(&errors[3]),
        fits.len()
    );
    println!("{summary}");
    md += &format!("\n{summary}.\n");
    write_beside_report(&out.join("report"), "twins.md", &md)
}

/// Writes `md` to `dir/name` and appends it to the report beside it
/// (`dir/report.md`).
pub(super) fn write_beside_report(dir: &Path, name: &str, md: &str) -> Result<()> {
    let file = dir.join(name);
    std::fs::write(&file, md).with_context(|| format!("could not write {}", file.display()))?;
    let path = dir.join("report.md");
    let mut text = std::fs::read_to_string(&path).unwrap_or_default();
    text += md;
    mirl::robot::checkpoint::write_atomically(&path, text.as_bytes())
        .with_context(|| format!("could not write {}", path.display()))
}

/// Participants per condition at 80 % power, per pair of conditions, by
/// resampling the rehearsal's; written to `power.md` beside the report
/// and appended to `report.md`.
pub(super) fn power(
    report: &mirl::study::report::StudyReport,
    out: &Path,
    seed: u64,
) -> Result<()> {
    use mirl::study::report::{participants_for, power_curve};
    const SIZES: [usize; 14] = [2, 3, 4, 5, 6, 8, 10, 12, 15, 20, 30, 50, 80, 120];
    /// Fewer scored participants a condition than this, and the estimate says it is rough.
    const FEWEST: usize = 8;
    let mut md = String::from(
        "\n## Participants needed (from this rehearsal)\n\nPer pair of conditions: the share of \
         500 simulated studies of n participants per condition (drawn with replacement from \
         this study's participants, by their final % of oracle) whose permutation test (199 \
         relabellings) finds p ≤ 0.05; the fewest n at 80 % power.\n\n| a | b | measured \
         difference (points) | n per condition at 80 % power | power at n = 5, 10, 20, 50 |\n\
         |---|---|---:|---:|---|\n",
    );
    for (pair, c) in report.comparisons.iter().enumerate() {
        let finals = |name: &str| -> Vec<f64> {
            report
                .participants
                .iter()
                .filter(|p| p.condition.as_deref() == Some(name))
                .filter_map(mirl::study::report::ParticipantResult::end)
                .collect()
        };
        let seed = Stream::RehearsalPower { pair }.seed(seed);
        let (a, b) = (finals(&c.a), finals(&c.b));
        let curve = power_curve(&a, &b, &SIZES, 0.05, 500, 199, seed);
        // Resampling a handful says little of the spread of many.
        let few = if a.len().min(b.len()) < FEWEST {
            format!(" (from only {} and {} participants: a rough guide)", a.len(), b.len())
        } else {
            String::new()
        };
        let at = |n: usize| {
            curve
                .iter()
                .find(|(s, _)| *s == n)
                .map_or_else(|| "—".into(), |(_, p)| format!("{:.0} %", 100.0 * p))
        };
        let needed = participants_for(&curve, 0.8)
            .map_or_else(|| format!("more than {}", SIZES[SIZES.len() - 1]), |n| n.to_string());
        println!(
            "{} - {}: {:+.1} points; to detect it at 80 % power: {needed} participants per \
             condition{few}",
            c.a,
            c.b,
            100.0 * c.difference
        );
        md += &format!(
            "| {} | {} | {:.1} | {needed}{few} | {}, {}, {}, {} |\n",
            c.a,
            c.b,
            100.0 * c.difference,
            at(5),
            at(10),
            at(20),
            at(50)
        );
    }
    if report.comparisons.is_empty() {
        md += "\nNo two conditions both have scored participants: nothing to compare.\n";
    }
    write_beside_report(out, "power.md", &md)
}
