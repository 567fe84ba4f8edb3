//! The `teachers` study: how much human effort does personalisation cost?
//!
//! Learners {a2c, tamer} x start {pre-trained, scratch} x the fault presets
//! of simulated people, several seeds each. Each run personalises a robot
//! from one simulated person per environment copy (the `binary` teacher
//! with the user's preferences, plus the preset's faults) through TAMER's
//! credit assignment, and reports the env steps and the signals it took to
//! reach a return threshold, its final return and its collected
//! distribution. The pre-trained start is the `paper` experiment's
//! pre-training (its own budget here), once per seed; Deep TAMER keeps the
//! pre-trained hidden layers under a fresh head.

use std::fmt::Write as _;
use std::path::Path;

use mirl_env::{TaskSet, VecEnv, derive_seed};
use plotters::prelude::*;
use serde::{Deserialize, Serialize};

use super::phase::{Phase, evaluate_on, fresh_network, metrics_csv, train_phase};
use super::{ExperimentError, Progress, parallel_map, write_file};
use crate::a2c::{A2c, FeedbackOptions, TrainLog, TrainOptions};
use crate::config::Config;
use crate::credit::CreditWindow;
use crate::eval::PolicyMode;
use crate::metrics::{MeanCi, intended_distribution, mean_ci, total_variation};
use crate::nn::FusedMlp;
use crate::person::{PersonSpec, Preset, SimulatedPerson};
use crate::tamer::{DeepTamer, TamerConfig};
use crate::teacher::BinaryTeacher;

/// Which learner personalises the robot.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Learner {
    /// A2C whose reward is the credited feedback (the paper's method).
    A2c,
    /// Deep TAMER.
    Tamer,
}

impl Learner {
    /// Its name in configs, logs and files: `a2c` or `tamer`.
    pub fn name(self) -> &'static str {
        match self {
            Learner::A2c => "a2c",
            Learner::Tamer => "tamer",
        }
    }
}

/// Where the robot starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Start {
    /// From multi-task pre-training.
    Pretrained,
    /// From a random network.
    Scratch,
}

/// The `[teachers]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TeachersConfig {
    /// Learners to compare.
    pub learners: Vec<Learner>,
    /// Starts to compare.
    pub starts: Vec<Start>,
    /// People to compare: preset names or custom faults (see [`PersonSpec`]).
    pub presets: Vec<PersonSpec>,
    /// Whether the `binary` teacher also judges moves (towards or away from
    /// the fruit the robot should go for); otherwise it judges picks only.
    pub judge_moves: bool,
    /// Seeds per combination.
    pub seeds: usize,
    /// The first seed.
    pub first_seed: u64,
    /// Pre-training budget of the pre-trained start (env steps).
    pub pretrain_steps: u64,
    /// Personalisation budget of each run (env steps).
    pub personalise_steps: u64,
    /// The return a run must reach (smoothed over `smoothing_window` episodes).
    pub threshold_return: f64,
    /// Episodes in the smoothing window.
    pub smoothing_window: usize,
    /// Evaluation episodes per run (stochastic policy).
    pub eval_episodes: usize,
    /// A metrics row every this many env steps.
    pub log_every: u64,
    /// TAMER's credit window.
    pub credit: CreditWindow,
    /// Deep TAMER's settings.
    pub tamer: TamerConfig,
    /// Runs in parallel; 0 means one per core.
    pub workers: usize,
}

impl Default for TeachersConfig {
    fn default() -> Self {
        Self {
            learners: vec![Learner::A2c, Learner::Tamer],
            starts: vec![Start::Pretrained, Start::Scratch],
            presets: Preset::ALL.iter().map(|&p| PersonSpec::Preset(p)).collect(),
            judge_moves: false,
            seeds: 3,
            first_seed: 0,
            pretrain_steps: 10_000_000,
            personalise_steps: 2_000_000,
            threshold_return: 1.0,
            smoothing_window: 100,
            eval_episodes: 320,
            log_every: 10_000,
            credit: CreditWindow::default(),
            tamer: TamerConfig::default(),
            workers: 0,
        }
    }
}

impl TeachersConfig {
    /// Checks every field; `Err` names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.learners.is_empty() || self.starts.is_empty() || self.presets.is_empty() {
            return Err("teachers.learners, starts and presets must each list at least one".into());
        }
        if self.seeds == 0 || self.personalise_steps == 0 || self.pretrain_steps == 0 {
            return Err(
                "teachers.seeds, pretrain_steps and personalise_steps must be positive".into()
            );
        }
        if self.smoothing_window == 0 || self.eval_episodes == 0 || self.log_every == 0 {
            return Err(
                "teachers.smoothing_window, eval_episodes and log_every must be positive".into()
            );
        }
        for (i, person) in self.presets.iter().enumerate() {
            person
                .faults()
                .validate()
                .map_err(|e| format!("teachers.presets[{i}] ({}): {e}", person.name()))?;
            if self.presets[..i].iter().any(|p| p.name() == person.name()) {
                return Err(format!(
                    "teachers.presets lists {:?} twice; give every person its own name",
                    person.name()
                ));
            }
        }
        self.credit.validate()?;
        self.tamer.validate()
    }
}

/// One run's outcome.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    /// The learner.
    pub learner: Learner,
    /// The start.
    pub start: Start,
    /// The people's preset (or custom name).
    pub preset: String,
    /// The seed.
    pub seed: u64,
    /// First env step at the threshold, if reached.
    pub steps_to_threshold: Option<u64>,
    /// Signals given by then.
    pub signals_to_threshold: Option<u64>,
    /// Signals in the whole run.
    pub signals: u64,
    /// Smoothed return at the end of the run.
    pub final_return: Option<f64>,
    /// Collected distribution of the personalised robot (stochastic).
    pub distribution: Vec<f64>,
    /// Its TV distance to the intended distribution.
    pub tv: f64,
    /// Fruits picked per evaluation episode.
    pub picks_per_episode: f64,
    /// Why training stopped early, if it did.
    pub diverged: Option<String>,
}

/// One row of the study's table: a combination over its seeds.
#[derive(Debug, Clone, Serialize)]
pub struct Row {
    /// The learner.
    pub learner: Learner,
    /// The start.
    pub start: Start,
    /// The people's preset (or custom name).
    pub preset: String,
    /// Seeds that reached the threshold, of all.
    pub reached: (usize, usize),
    /// Signals to threshold over the seeds that reached it.
    pub signals_to_threshold: Option<MeanCi>,
    /// Steps to threshold over the seeds that reached it.
    pub steps_to_threshold: Option<MeanCi>,
    /// Final smoothed return.
    pub final_return: Option<MeanCi>,
    /// TV distance to the intended distribution.
    pub tv: Option<MeanCi>,
    /// Mean collected distribution.
    pub distribution: Vec<f64>,
}

/// `teachers.json`.
#[derive(Debug, Clone, Serialize)]
pub struct TeachersResults {
    /// Always "teachers".
    pub experiment: &'static str,
    /// The threshold return.
    pub threshold_return: f64,
    /// Every run.
    pub runs: Vec<RunResult>,
    /// Per combination.
    pub rows: Vec<Row>,
}

#[derive(Debug, Clone, Copy)]
struct Job {
    learner: Learner,
    start: Start,
    /// Index into `teachers.presets`.
    person: usize,
    seed: u64,
}

fn run_one(
    config: &Config,
    job: Job,
    pretrained: &FusedMlp,
    dir: &Path,
) -> Result<RunResult, ExperimentError> {
    let t = &config.teachers;
    let copies = config.a2c.copies;
    let k = config.world.fruit_type_count();
    let tasks = TaskSet::single(config.tasks.personalisation(&config.world)?, k)?;
    let person = &t.presets[job.person];
    let stream = 1000 + 10 * job.person as u64;
    let mut env = VecEnv::new(&config.world, tasks, copies, derive_seed(job.seed, stream))?;
    let mut people = (0..copies as u64)
        .map(|i| {
            let judge = BinaryTeacher::new(
                &config.tasks.preferences,
                derive_seed(job.seed, stream + 1 + 2 * i),
            );
            let judge = if t.judge_moves { judge.judging_moves() } else { judge };
            SimulatedPerson::new(judge, person.faults(), derive_seed(job.seed, stream + 2 + 2 * i))
        })
        .collect::<Result<Vec<_>, _>>()
        .map_err(ExperimentError::Config)?;
    let feedback = FeedbackOptions { window: t.credit, step_seconds: person.faults().step_seconds };
    let options = TrainOptions {
        budget: t.personalise_steps,
        log_every: t.log_every,
        window: t.smoothing_window,
    };
    let mut net = match job.start {
        Start::Pretrained => pretrained.clone(),
        Start::Scratch => fresh_network(config, job.seed, Phase::Baseline)?,
    };
    let learner_seed = derive_seed(job.seed, stream + 7);
    let (mut net, log): (FusedMlp, TrainLog) = match job.learner {
        Learner::A2c => {
            let mut a2c = A2c::new(config.a2c.clone(), net, learner_seed);
            let log =
                a2c.train_from_people(&mut env, &mut people, feedback, options, &mut |_| {})?;
            (a2c.into_model(), log)
        }
        Learner::Tamer => {
            if job.start == Start::Pretrained {
                net.reinitialise_actor_head(learner_seed, 0.01);
            }
            let mut tamer = DeepTamer::new(t.tamer.clone(), net, learner_seed)
                .map_err(ExperimentError::Config)?;
            let log = tamer.train(&mut env, &mut people, feedback, options, &mut |_| {})?;
            (tamer.into_network(), log)
        }
    };
    let name = format!(
        "seed-{}/{}-{}-{}.csv",
        job.seed,
        serde_name(&job.learner),
        serde_name(&job.start),
        person.name()
    );
    write_file(&dir.join(name), metrics_csv(&log))?;
    let mut eval_config = config.clone();
    eval_config.experiment.eval_episodes = t.eval_episodes;
    let eval = evaluate_on(&eval_config, &mut net, job.seed, true, PolicyMode::Stochastic)?;
    let steps = log.curve.steps_to_threshold(t.threshold_return, t.smoothing_window);
    Ok(RunResult {
        learner: job.learner,
        start: job.start,
        preset: person.name().to_string(),
        seed: job.seed,
        steps_to_threshold: steps,
        signals_to_threshold: steps.map(|s| log.signals_at(s)),
        signals: log.signals,
        final_return: log.rows.last().and_then(|r| r.smoothed_return),
        tv: total_variation(&eval.distribution, &intended_distribution(&config.tasks.preferences)),
        distribution: eval.distribution,
        picks_per_episode: eval.picks_per_episode,
        diverged: log.diverged,
    })
}

fn serde_name<T: Serialize>(value: &T) -> String {
    serde_json::to_value(value).ok().and_then(|v| v.as_str().map(String::from)).unwrap_or_default()
}

fn ci(values: impl Iterator<Item = Option<f64>>) -> Option<MeanCi> {
    mean_ci(&values.flatten().collect::<Vec<_>>())
}

/// Runs the study into `dir`.
pub fn run(
    config: &Config,
    dir: &Path,
    progress: &dyn Progress,
) -> Result<TeachersResults, ExperimentError> {
    let t = &config.teachers;
    write_file(&dir.join("config.toml"), config.to_toml())?;
    let seeds: Vec<u64> = (0..t.seeds as u64).map(|i| t.first_seed + i).collect();
    let needs_pretraining = t.starts.contains(&Start::Pretrained);
    let mut pre_config = config.clone();
    pre_config.experiment.pretrain_steps = t.pretrain_steps;
    let pretrained: Vec<FusedMlp> = parallel_map(&seeds, t.workers, |&seed| {
        let net = fresh_network(config, seed, Phase::Pretrain)?;
        if !needs_pretraining {
            return Ok(net);
        }
        let (net, _) = train_phase(&pre_config, net, seed, Phase::Pretrain, progress)?;
        progress.seed_finished(seed);
        Ok(net)
    })?;
    let mut jobs = Vec::new();
    for &learner in &t.learners {
        for &start in &t.starts {
            for person in 0..t.presets.len() {
                for &seed in &seeds {
                    jobs.push(Job { learner, start, person, seed });
                }
            }
        }
    }
    let runs = parallel_map(&jobs, t.workers, |job| {
        let index = seeds.iter().position(|s| *s == job.seed).unwrap_or(0);
        run_one(config, *job, &pretrained[index], dir)
    })?;
    let rows = jobs
        .chunks(seeds.len())
        .zip(runs.chunks(seeds.len()))
        .map(|(js, rs)| {
            let j = js[0];
            let picked: Vec<&RunResult> = rs.iter().filter(|r| r.picks_per_episode > 0.0).collect();
            let k = rs.first().map_or(0, |r| r.distribution.len());
            Row {
                learner: j.learner,
                start: j.start,
                preset: t.presets[j.person].name().to_string(),
                reached: (rs.iter().filter(|r| r.steps_to_threshold.is_some()).count(), rs.len()),
                signals_to_threshold: ci(rs
                    .iter()
                    .map(|r| r.signals_to_threshold.map(|v| v as f64))),
                steps_to_threshold: ci(rs.iter().map(|r| r.steps_to_threshold.map(|v| v as f64))),
                final_return: ci(rs.iter().map(|r| r.final_return)),
                tv: ci(picked.iter().map(|r| Some(r.tv))),
                distribution: (0..k)
                    .map(|i| {
                        picked.iter().map(|r| r.distribution[i]).sum::<f64>()
                            / picked.len().max(1) as f64
                    })
                    .collect(),
            }
        })
        .collect();
    let results = TeachersResults {
        experiment: "teachers",
        threshold_return: t.threshold_return,
        runs,
        rows,
    };
    let json = serde_json::to_string_pretty(&results)
        .map_err(|e| ExperimentError::Config(format!("cannot serialise results: {e}")))?;
    write_file(&dir.join("teachers.json"), json)?;
    write_file(&dir.join("teachers.md"), table(&results, config))?;
    figure(&results, &dir.join("fig_signals.png"), &dir.join("fig_signals.svg"))?;
    Ok(results)
}

fn show(c: &Option<MeanCi>, digits: usize) -> String {
    match c {
        Some(c) if c.n > 1 => format!("{:.digits$} ± {:.digits$}", c.mean, c.half_width),
        Some(c) => format!("{:.digits$}", c.mean),
        None => "—".into(),
    }
}

/// The study's table in markdown.
pub fn table(r: &TeachersResults, config: &Config) -> String {
    let mut out = String::new();
    let t = &config.teachers;
    let _ = writeln!(
        out,
        "# mirl exp teachers: the cost of personalisation\n\nEach run: {} env steps of personalisation from one simulated person per copy ({} copies), `binary` teacher ({}) with preferences {:?}, credit window {}-{} s, threshold: smoothed return {} over {} episodes. {} seeds; mean ± 95 % CI over the seeds that reached it.\n",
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
    out.push_str("| learner | start | person | reached | signals to threshold | steps to threshold | final return | distribution | TV |\n|---|---|---|---|---|---|---|---|---|\n");
    for row in &r.rows {
        let dist: Vec<String> =
            row.distribution.iter().map(|d| format!("{:.0}", 100.0 * d)).collect();
        let _ = writeln!(
            out,
            "| {} | {} | {} | {}/{} | {} | {} | {} | {} | {} |",
            serde_name(&row.learner),
            serde_name(&row.start),
            row.preset,
            row.reached.0,
            row.reached.1,
            show(&row.signals_to_threshold, 0),
            show(&row.steps_to_threshold, 0),
            show(&row.final_return, 3),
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
                serde_name(&run.learner),
                serde_name(&run.start),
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

fn figure(r: &TeachersResults, png: &Path, svg: &Path) -> Result<(), ExperimentError> {
    crate::report::font_setup();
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
            format!(
                "{} {} {}{reached}",
                serde_name(&row.learner),
                serde_name(&row.start),
                row.preset
            )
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
        let colour = if row.learner == Learner::A2c {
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
