//! Progress bars for long runs: one overall bar with an ETA, one per running seed.

use std::collections::HashMap;
use std::sync::Mutex;

use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};
use mirl::experiment::Progress;
use mirl::experiment::phase::Phase;

/// The project's bar style from an indicatif template (the default bar if
/// the template does not parse).
pub fn style(template: &str) -> ProgressStyle {
    ProgressStyle::with_template(template)
        .unwrap_or_else(|_| ProgressStyle::default_bar())
        .progress_chars("=> ")
}

/// One bar of `len` in `template`'s style, hidden when `quiet`.
pub fn single(len: u64, template: &str, quiet: bool) -> ProgressBar {
    let bar = ProgressBar::new(len);
    if quiet {
        bar.set_draw_target(ProgressDrawTarget::hidden());
    }
    bar.set_style(style(template));
    bar
}

/// indicatif bars behind the library's [`Progress`] trait.
pub struct Bars {
    multi: MultiProgress,
    total: ProgressBar,
    seeds: Mutex<HashMap<u64, (ProgressBar, u64)>>,
    /// A study's runs, once they start.
    runs: Mutex<Option<ProgressBar>>,
}

impl Bars {
    /// Bars for a run of `total_steps` env steps in all (hidden when not a terminal).
    pub fn new(total_steps: u64, quiet: bool) -> Self {
        let multi = MultiProgress::new();
        if quiet {
            multi.set_draw_target(ProgressDrawTarget::hidden());
        }
        let total = multi.add(ProgressBar::new(total_steps));
        total.set_style(style(
            "{prefix:>10} [{bar:40.cyan/blue}] {percent:>3}%  {human_pos}/{human_len} steps  {per_sec}  ETA {eta}",
        ));
        total.set_prefix("all seeds");
        Self { multi, total, seeds: Mutex::new(HashMap::new()), runs: Mutex::new(None) }
    }

    /// Prints `line` above the bars (also when they are hidden).
    pub fn println(&self, line: &str) {
        self.multi.suspend(|| println!("{line}"));
    }

    /// Closes every bar.
    pub fn finish(&self) {
        self.total.finish();
        if let Ok(mut seeds) = self.seeds.lock() {
            for (bar, _) in seeds.values() {
                bar.finish_and_clear();
            }
            seeds.clear();
        }
        if let Ok(Some(runs)) = self.runs.lock().as_deref() {
            runs.finish();
        }
    }
}

impl Progress for Bars {
    fn phase_started(&self, seed: u64, phase: Phase, budget: u64) {
        let Ok(mut seeds) = self.seeds.lock() else { return };
        let (bar, _) = seeds.entry(seed).or_insert_with(|| {
            let bar = self.multi.add(ProgressBar::new(budget));
            bar.set_style(style("{prefix:>10} [{bar:40}] {percent:>3}%  {msg}"));
            bar.set_prefix(format!("seed {seed}"));
            (bar, 0)
        });
        bar.set_length(budget);
        bar.set_position(0);
        bar.set_message(phase.name());
        seeds.entry(seed).and_modify(|(_, done)| *done = 0);
    }

    fn advanced(&self, seed: u64, _phase: Phase, steps: u64) {
        let Ok(mut seeds) = self.seeds.lock() else { return };
        if let Some((bar, done)) = seeds.get_mut(&seed) {
            bar.set_position(steps);
            self.total.inc(steps.saturating_sub(*done));
            *done = steps;
        }
    }

    fn seed_finished(&self, seed: u64) {
        let Ok(mut seeds) = self.seeds.lock() else { return };
        if let Some((bar, _)) = seeds.remove(&seed) {
            bar.finish_and_clear();
        }
        let _ = self.multi.println(format!("seed {seed} done"));
    }

    fn runs_done(&self, done: usize, total: usize) {
        let Ok(mut runs) = self.runs.lock() else { return };
        let bar = runs.get_or_insert_with(|| {
            let bar = self.multi.add(ProgressBar::new(total as u64));
            bar.set_style(style("{prefix:>10} [{bar:40.green}] {pos}/{len} runs  ETA {eta}"));
            bar.set_prefix("runs");
            bar
        });
        bar.set_length(total as u64);
        bar.set_position(done as u64);
    }
}
