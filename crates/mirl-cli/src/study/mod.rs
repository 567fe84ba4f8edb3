//! `mirl study`: what a study with people leaves, turned into results.
//! `report` reads a `mirl serve --out` folder and writes its analysis
//! (mirl::study::report); `rehearse` runs a study through the
//! real server with simulated participants first ([`rehearse`]).

mod rehearse;

use std::path::{Path, PathBuf};

use anyhow::Result;
use clap::Subcommand;
use mirl::study::report::{self, ReportOptions};

#[derive(Subcommand)]
pub enum StudyCommand {
    /// From a study's folder (`mirl serve --out DIR`) to its results: per
    /// participant, their robot's % of the oracle under what they said they
    /// like after 0, 10, 20, 40 and 80 signals and at the end (rebuilt from
    /// their log), their inferred against their stated weights, their answers;
    /// per condition, means with 95 % intervals and a permutation test of the
    /// difference. Writes report.md, participants.csv, checkpoints.csv and
    /// fig_study.png.
    Report {
        /// The study's folder.
        dir: PathBuf,
        /// Where the report goes (default: DIR/report).
        #[arg(long)]
        out: Option<PathBuf>,
        /// Signals after which each robot is scored, comma-separated.
        #[arg(long, default_value = "0,10,20,40,80", value_delimiter = ',')]
        at: Vec<u64>,
        /// Evaluation episodes a score (default: as `mirl eval`: the config's
        /// eval_episodes for a network, 20 for a set robot).
        #[arg(long)]
        episodes: Option<usize>,
        /// Seed of the evaluation episodes (as `mirl eval --seed`).
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Permutations of the test between conditions.
        #[arg(long, default_value_t = 10_000)]
        permutations: usize,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
    /// Teacher twins: from each participant's log and stated weights, a
    /// simulated person like them (delay, share of picks judged, flip rate,
    /// bias to approve, whether they judge moves), written as a person spec
    /// (`DIR/report/twins/<id>.toml`) a study's `presets` can take.
    Twin {
        /// The study's folder.
        dir: PathBuf,
        /// Only this participant (default: every one with a log and stated weights).
        #[arg(long)]
        participant: Option<String>,
    },
    /// A study run through the real server (`mirl serve --study`, on
    /// loopback) by simulated participants: each opens their link, consents,
    /// states their true weights (points of the study's scale), teaches
    /// with timed presses from a person model, answers the questionnaire.
    /// Then its report (`mirl study report`) and, between conditions, the
    /// participants per condition a study needs to detect the difference
    /// measured at 80 % power (by resampling the rehearsal's participants).
    Rehearse {
        /// The study file (it must ask stated preferences: `[study.stated]`).
        #[arg(long)]
        study: PathBuf,
        /// Simulated participants.
        #[arg(long, default_value_t = 20)]
        participants: usize,
        /// A new folder for the study's data (as `mirl serve --out`).
        #[arg(long)]
        out: PathBuf,
        /// Their person models (preset names), taken in turn.
        #[arg(long, default_value = "attentive", value_delimiter = ',')]
        people: Vec<String>,
        /// Each session's time limit, minutes (default: the study's).
        #[arg(long)]
        minutes: Option<f64>,
        /// Seed of the participants' weights, judgements and answers.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Evaluation episodes of a score in the report (as `mirl study report`).
        #[arg(long)]
        episodes: Option<usize>,
        /// No progress bar.
        #[arg(long)]
        quiet: bool,
    },
}

impl StudyCommand {
    pub fn run(&self) -> Result<()> {
        match self {
            StudyCommand::Twin { dir, participant } => {
                let written = crate::written::Written::start();
                let fits = twins(dir, participant.as_deref())?;
                for (id, fit) in &fits {
                    println!("{id}: {}", describe(fit));
                }
                println!("wrote:");
                written.print(&dir.join("report/twins"));
                Ok(())
            }
            StudyCommand::Rehearse {
                study,
                participants,
                out,
                people,
                minutes,
                seed,
                episodes,
                quiet,
            } => rehearse::rehearse(&rehearse::Options {
                study,
                participants: *participants,
                out,
                people,
                minutes: *minutes,
                seed: *seed,
                episodes: *episodes,
                quiet: *quiet,
            }),
            StudyCommand::Report { dir, out, at, episodes, seed, permutations, quiet } => {
                anyhow::ensure!(*permutations > 0, "--permutations must be at least 1");
                anyhow::ensure!(episodes.is_none_or(|n| n > 0), "--episodes must be at least 1");
                let options = ReportOptions {
                    at: at.clone(),
                    episodes: *episodes,
                    seed: *seed,
                    permutations: *permutations,
                };
                let written = crate::written::Written::start();
                let (_, out) = report(dir, out.as_deref(), &options, *quiet)?;
                println!("wrote:");
                written.print(&out);
                Ok(())
            }
        }
    }
}

/// The report of the study in `dir`, written to `out` (default
/// `dir/report`) and summed up on stdout; the report and its folder.
fn report(
    dir: &Path,
    out: Option<&Path>,
    options: &ReportOptions,
    quiet: bool,
) -> Result<(report::StudyReport, PathBuf)> {
    let folders = report::participant_count(dir)?;
    let bar = crate::progress::single(
        folders as u64,
        "{spinner} scoring participants {pos}/{len} [{elapsed}] {msg}",
        quiet,
    );
    let started = std::time::Instant::now();
    let report = report::analyse(dir, options, &|id| {
        bar.set_message(id.to_string());
        bar.inc(1);
    })?;
    bar.finish_and_clear();
    let out = out.map_or_else(|| dir.join("report"), Path::to_path_buf);
    report::write_report(&report, &out)?;
    for c in &report.conditions {
        let end = c.at.last().and_then(|(_, e, _)| e.value);
        println!(
            "{}: {} participants, {} scored; mean % of oracle at the end {}",
            c.name,
            c.participants,
            c.scored,
            end.map_or_else(|| "—".into(), |v| format!("{:.1}", 100.0 * v))
        );
    }
    for c in &report.comparisons {
        println!(
            "{} - {}: {:+.1} points, p = {:.4} (permutation), Hedges' g {}",
            c.a,
            c.b,
            100.0 * c.difference,
            c.p,
            c.hedges_g.map_or_else(|| "—".into(), |g| format!("{g:.2}"))
        );
    }
    let unscored: Vec<String> = report
        .participants
        .iter()
        .filter(|p| p.end().is_none())
        .map(|p| format!("{} ({})", p.id, p.outcome.words()))
        .collect();
    if !unscored.is_empty() {
        println!("not scored: {}", unscored.join("; "));
    }
    println!(
        "{} participants in {:.1} s; the report is in {}",
        report.participants.len(),
        started.elapsed().as_secs_f64(),
        out.join("report.md").display()
    );
    Ok((report, out))
}

/// The fitted twins of the study in `dir` (or of one participant), each
/// written to `dir/report/twins/<id>.toml`.
pub(crate) fn twins(
    dir: &Path,
    only: Option<&str>,
) -> Result<Vec<(String, report::twin::TwinFit)>> {
    use anyhow::Context;
    let out = dir.join("report/twins");
    let mut fits = Vec::new();
    for folder in report::participant_folders(dir)? {
        let id = folder.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        if only.is_some_and(|o| o != id) {
            continue;
        }
        let Some(fit) = report::twin::fit_folder(&folder)? else { continue };
        std::fs::create_dir_all(&out)
            .with_context(|| format!("could not make {}", out.display()))?;
        let spec = fit.spec(&format!("twin-{id}"));
        let text = format!(
            "# The twin of {id} (mirl study twin): {}\n{}",
            describe(&fit),
            toml::to_string(&spec).context("could not write a twin")?
        );
        let path = out.join(format!("{id}.toml"));
        mirl::robot::checkpoint::write_atomically(&path, text.as_bytes())
            .with_context(|| format!("could not write {}", path.display()))?;
        fits.push((id, fit));
    }
    if let Some(id) = only {
        anyhow::ensure!(
            !fits.is_empty(),
            "{id}: no such participant with a log and stated weights in {}",
            dir.display()
        );
    }
    Ok(fits)
}

/// A twin's parameters in words.
pub(crate) fn describe(fit: &report::twin::TwinFit) -> String {
    let or =
        |v: Option<f64>, digits: usize| v.map_or_else(|| "—".into(), |v| format!("{v:.digits$}"));
    format!(
        "{} signals over {} picks; delay median {} s (sigma {}); judges {} of the favourite's \
         picks; flips {}; bias to approve {}; {}",
        fit.signals,
        fit.picks,
        or(fit.delay_median, 2),
        or(fit.delay_sigma, 2),
        or(fit.feedback_probability, 2),
        or(fit.flip_probability, 3),
        or(fit.bias, 2),
        if fit.judges_moves { "judges moves" } else { "judges picks" }
    )
}
