//! The `[personalise]` section: the study of personalising a robot for any
//! preference by inference, measured in a person's signals
//! (`docs/spec/personalisation.md`).

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::base::field_error::{FieldError, at_least_one, not_empty, seeds_fit};
use crate::base::streams::RUN_PART_LIMITS;
use crate::learn::infer::{Exploration, InferConfig};
use crate::learn::learner::Learner;
use crate::people::credit::CreditWindow;
use crate::people::person::{PersonSpec, Preset, validate_people};

/// The `[personalise]` section.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct PersonaliseConfig {
    /// The learners a person teaches: `infer` (once per exploration), and
    /// the paper's `a2c` fine-tuning and Deep TAMER (`tamer`), which learn
    /// as in `mirl teach` (the `[session]` settings) with the robot told
    /// the prior's mean, as it knows nothing of the person.
    pub learners: Vec<Learner>,
    /// How the `infer` robot acts while it learns: `thompson`, `exploit`.
    pub explorations: Vec<Exploration>,
    /// People: preset names or custom faults.
    pub presets: Vec<PersonSpec>,
    /// The people who teach the learners that fine-tune the network (`a2c`,
    /// `tamer`). Those runs watch many more steps for the same signals (a
    /// robot that stops picking is rarely judged), so by default they are
    /// measured with the spec's anchor person alone, to keep the study
    /// within 15 minutes.
    pub fine_tuning_presets: Vec<PersonSpec>,
    /// Held-out random profiles per seed, besides `paper`, `dislike` and `changes-mind`.
    pub random_profiles: usize,
    /// Profiles per seed that like some type a little (at most a quarter
    /// of the favourite) worth a tenth of the liked weight or more
    /// (`weak-<i>`; [`crate::people::profiles::likes_a_little`]): the paper's
    /// blueberry's kind, which a posterior may decide early is disliked.
    pub weak_like_profiles: usize,
    /// The `changes-mind` person switches from `paper` to (0.1, 0.3, 0.6)
    /// after this many signals (0: no such person).
    pub change_after: u64,
    /// Seeds: each pre-trains its own robot (or takes `seed-<s>` of `pretrained`).
    pub seeds: usize,
    /// The first seed.
    pub first_seed: u64,
    /// Runs per (robot, learner, person, profile), each with random streams
    /// of its own (1..=1000).
    pub repeats: usize,
    /// Take each seed's robot from this earlier run's folder
    /// (`<pretrained>/seed-<s>/pretrain.safetensors`) instead of pre-training
    /// it; `--pretrained DIR` sets it, so the run's config.toml says where
    /// its robots came from (each record also carries their sha256).
    pub pretrained: Option<PathBuf>,
    /// When the robot is evaluated: a grid, `{ every_signal_until = 40,
    /// per_doubling = 4, last = 320 }` (after every signal up to 40, then
    /// geometric), or the signal counts themselves, `[0, 10, 20, 40]`.
    pub checkpoints: Checkpoints,
    /// The signal counts the report's tables show (each on the grid): % of
    /// oracle, and the share of runs at 90 % or more, after each.
    pub report_at: Vec<u64>,
    /// Minutes of the person's time after which it is evaluated too.
    pub minutes: Vec<f64>,
    /// The most steps a person watches in one run.
    pub max_steps: u64,
    /// Evaluation episodes at each checkpoint.
    pub eval_episodes: usize,
    /// The posterior (`[session]`'s unless given here).
    pub infer: InferConfig,
    /// Which steps a signal is credited to (`[session]`'s unless given here).
    pub credit: CreditWindow,
    /// Runs in parallel; 0 means one per core.
    pub workers: usize,
    /// How each seed's robot is pre-trained here (without `pretrained`):
    /// `a2c`, a network robot by `[experiment]`'s pre-training phase, or
    /// `distill`, a set robot taught by the planner (`[distill]`), which
    /// the `infer` learner alone personalises.
    pub recipe: Recipe,
}

/// How the personalise study pre-trains its robots.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Recipe {
    /// A network robot, by A2C with drawn preferences.
    #[default]
    A2c,
    /// A set robot, distilled from the planner.
    Distill,
}

impl Default for PersonaliseConfig {
    fn default() -> Self {
        Self {
            learners: vec![Learner::INFER, Learner::A2C, Learner::TAMER],
            explorations: vec![Exploration::Thompson, Exploration::Exploit],
            presets: Preset::ALL.iter().map(|&p| PersonSpec::Preset(p)).collect(),
            fine_tuning_presets: vec![PersonSpec::Preset(Preset::Attentive)],
            random_profiles: 20,
            weak_like_profiles: 0,
            change_after: 80,
            seeds: 5,
            first_seed: 0,
            repeats: 1,
            pretrained: None,
            checkpoints: Checkpoints::Grid(CheckpointGrid::default()),
            report_at: vec![10, 20, 40, 80, 160, 320],
            minutes: vec![5.0, 15.0],
            max_steps: 40_000,
            eval_episodes: 160,
            infer: InferConfig::default(),
            credit: CreditWindow::default(),
            workers: 0,
            recipe: Recipe::A2c,
        }
    }
}

impl PersonaliseConfig {
    /// Checks every field; the error names it relative to the section.
    pub fn validate(&self) -> Result<(), FieldError> {
        not_empty("learners", &self.learners)?;
        if let Some(i) =
            (1..self.learners.len()).find(|&i| self.learners[..i].contains(&self.learners[i]))
        {
            return Err(FieldError::new(
                format!("learners[{i}]"),
                "each learner once",
                self.learners[i],
            ));
        }
        not_empty("explorations", &self.explorations)?;
        not_empty("presets", &self.presets)?;
        self.checkpoints.validate().map_err(|e| e.within("checkpoints"))?;
        let grid = self.checkpoints.signals();
        if let Some(n) = self.report_at.iter().find(|n| !grid.contains(n)) {
            return Err(FieldError::new(
                "report_at",
                format!("every entry must be on the checkpoint grid {grid:?}"),
                n,
            ));
        }
        at_least_one("seeds", self.seeds as u64)?;
        at_least_one("repeats", self.repeats as u64)?;
        if self.repeats > 1000 {
            return Err(FieldError::new("repeats", "must be at most 1000", self.repeats));
        }
        for (field, people) in
            [("presets", &self.presets), ("fine_tuning_presets", &self.fine_tuning_presets)]
        {
            if people.len() >= RUN_PART_LIMITS.people {
                return Err(FieldError::new(
                    field,
                    format!("must list fewer than {} people", RUN_PART_LIMITS.people),
                    people.len(),
                ));
            }
        }
        at_least_one("max_steps", self.max_steps)?;
        at_least_one("eval_episodes", self.eval_episodes as u64)?;
        if self.weak_like_profiles > 10_000 {
            return Err(FieldError::new(
                "weak_like_profiles",
                "must be at most 10000",
                self.weak_like_profiles,
            ));
        }
        if self.random_profiles > 10_000 {
            return Err(FieldError::new(
                "random_profiles",
                "must be at most 10000",
                self.random_profiles,
            ));
        }
        if self.minutes.iter().any(|m| !m.is_finite() || *m <= 0.0)
            || self.minutes.windows(2).any(|w| w[0] >= w[1])
        {
            return Err(FieldError::new(
                "minutes",
                "must be positive and rise strictly, e.g. [5.0, 15.0]",
                &self.minutes,
            ));
        }
        seeds_fit(self.first_seed, self.seeds)?;
        if self.recipe == Recipe::Distill
            && let Some(l) = self.learners.iter().find(|&&l| l != Learner::INFER)
        {
            return Err(FieldError::new(
                "learners",
                format!(
                    "must be [\"infer\"] with recipe = \"distill\": `{l}` fine-tunes a network \
                     robot, and a set robot is personalised by inference alone"
                ),
                l,
            ));
        }
        self.credit.validate().map_err(|e| e.within("credit"))?;
        validate_people(&self.presets, &self.credit)?;
        if self.learners.iter().any(|&l| l != Learner::INFER) {
            not_empty("fine_tuning_presets", &self.fine_tuning_presets)?;
            validate_people(&self.fine_tuning_presets, &self.credit)
                .map_err(|e| rename(e, "presets", "fine_tuning_presets"))?;
        }
        self.infer.validate().map_err(|e| e.within("infer"))
    }
}

/// When a run's robot is evaluated, in signals.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Checkpoints {
    /// These signal counts (rising strictly; 0: before any). First: serde
    /// would read a list of three numbers as a grid's fields in order.
    List(Vec<u64>),
    /// Every signal to a point, then geometric.
    Grid(CheckpointGrid),
}

impl Checkpoints {
    /// The signal counts, rising strictly.
    pub fn signals(&self) -> Vec<u64> {
        match self {
            Checkpoints::Grid(grid) => grid.signals(),
            Checkpoints::List(list) => list.clone(),
        }
    }

    /// The last checkpoint (0 for an empty list, which does not validate).
    pub fn last(&self) -> u64 {
        self.signals().last().copied().unwrap_or(0)
    }

    /// Checks the grid's fields, or that the list rises strictly.
    pub fn validate(&self) -> Result<(), FieldError> {
        match self {
            Checkpoints::Grid(grid) => grid.validate(),
            Checkpoints::List(list) => {
                not_empty("", list)?;
                if list.windows(2).any(|w| w[0] >= w[1]) {
                    return Err(FieldError::new(
                        "",
                        "must rise strictly, e.g. [0, 10, 20, 40]",
                        list,
                    ));
                }
                Ok(())
            }
        }
    }
}

/// When a run's robot is evaluated, in signals: after every one up to
/// `every_signal_until` (so "signals to 90 %" is exact where it matters
/// most), then `per_doubling` times per doubling of the signals, up to
/// `last`. The default, 0..=40 then 48, 57, 67, 80, 95, ... 320, holds the
/// spec's 10, 20, 40, 80, 160 and 320.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CheckpointGrid {
    /// Every signal up to this many (at least 1).
    pub every_signal_until: u64,
    /// Then this many checkpoints per doubling (1..=64).
    pub per_doubling: u32,
    /// The last checkpoint: a run's person stops here.
    pub last: u64,
}

impl Default for CheckpointGrid {
    fn default() -> Self {
        Self { every_signal_until: 40, per_doubling: 4, last: 320 }
    }
}

impl CheckpointGrid {
    /// The signal counts, rising strictly: 0, 1, ..., `every_signal_until`,
    /// round(`every_signal_until` x 2^(j / `per_doubling`)) for j = 1, 2,
    /// ... below `last`, and `last`.
    pub fn signals(&self) -> Vec<u64> {
        let mut grid: Vec<u64> = (0..=self.every_signal_until.min(self.last)).collect();
        let base = self.every_signal_until as f64;
        for j in 1.. {
            let n = (base * 2f64.powf(f64::from(j) / f64::from(self.per_doubling.max(1)))).round();
            if !n.is_finite() || n >= self.last as f64 {
                break;
            }
            let n = n as u64;
            if grid.last().is_none_or(|&l| n > l) {
                grid.push(n);
            }
        }
        if grid.last().is_none_or(|&l| self.last > l) {
            grid.push(self.last);
        }
        grid
    }

    /// Checks the fields; the error names the one at fault.
    pub fn validate(&self) -> Result<(), FieldError> {
        at_least_one("every_signal_until", self.every_signal_until)?;
        at_least_one("per_doubling", u64::from(self.per_doubling))?;
        if self.per_doubling > 64 {
            return Err(FieldError::new("per_doubling", "must be at most 64", self.per_doubling));
        }
        if self.last < self.every_signal_until || self.last > 1_000_000 {
            return Err(FieldError::new(
                "last",
                format!("must lie in {}..=1000000 (every_signal_until..)", self.every_signal_until),
                self.last,
            ));
        }
        Ok(())
    }
}

/// `e` with its field's leading `from` read as `to`.
fn rename(mut e: FieldError, from: &str, to: &str) -> FieldError {
    if let Some(rest) = e.field.strip_prefix(from) {
        e.field = format!("{to}{rest}");
    }
    e
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_people_are_told_apart() {
        PersonaliseConfig::default().validate().unwrap();
        // Rows are keyed by the person's name: two of one name would merge.
        let twice = vec![PersonSpec::Preset(Preset::Ideal), PersonSpec::Preset(Preset::Ideal)];
        let e = PersonaliseConfig { presets: twice, ..Default::default() }.validate().unwrap_err();
        assert_eq!(e.field, "presets[1]");
        let e = PersonaliseConfig { report_at: vec![10, 41], ..Default::default() }
            .validate()
            .unwrap_err();
        assert_eq!(e.field, "report_at");
        let grid = CheckpointGrid { every_signal_until: 0, ..CheckpointGrid::default() };
        let checkpoints = Checkpoints::Grid(grid);
        let e = PersonaliseConfig { checkpoints, ..Default::default() }.validate();
        assert_eq!(e.unwrap_err().field, "checkpoints.every_signal_until");
        // A list, as configs before the grid wrote it, still reads.
        let listed = Checkpoints::List(vec![0, 20, 10]);
        let e = PersonaliseConfig { checkpoints: listed, ..Default::default() }.validate();
        assert_eq!(e.unwrap_err().field, "checkpoints");
        let old: PersonaliseConfig = toml::from_str("checkpoints = [0, 10, 20]").unwrap();
        assert_eq!(old.checkpoints.signals(), [0, 10, 20]);
        let old = PersonaliseConfig { report_at: vec![10, 20], ..old };
        old.validate().unwrap();
    }

    #[test]
    fn the_default_grid_is_every_signal_to_40_then_geometric_to_320() {
        let grid = CheckpointGrid::default().signals();
        let mut expected: Vec<u64> = (0..=40).collect();
        expected.extend([48, 57, 67, 80, 95, 113, 135, 160, 190, 226, 269, 320]);
        assert_eq!(grid, expected);
        // The spec's report points are all on it.
        for n in [10, 20, 40, 80, 160, 320] {
            assert!(grid.contains(&n), "{n}");
        }
        let small = CheckpointGrid { every_signal_until: 5, per_doubling: 2, last: 10 };
        assert_eq!(small.signals(), [0, 1, 2, 3, 4, 5, 7, 10]);
        // A grid that rounds onto itself still rises strictly.
        let dense = CheckpointGrid { every_signal_until: 1, per_doubling: 64, last: 4 };
        assert!(dense.signals().windows(2).all(|w| w[0] < w[1]), "{:?}", dense.signals());
    }
}
