//! What a run will allocate, estimated from its config before anything is
//! allocated, so that a config too large for the machine is refused with
//! an error that names the fields instead of aborting the process.
//!
//! The estimate is an upper bound of the large buffers (the counts are
//! exact, the bytes per element rounded up): networks with their gradients
//! and optimiser state, forward and backward activations, the rollout
//! buffer, every environment copy's observations, held-back steps and
//! Deep TAMER's history, replay buffers, and the per-episode and per-row
//! logs of the longest phase, times the jobs that run at once. It is
//! refused over [`MEMORY_CAP_BYTES`] or over the machine's memory.

use super::Config;
use crate::credit::CreditWindow;
use crate::person::PersonSpec;

/// The most a run may be estimated to use, whatever the machine: 8 GiB.
pub const MEMORY_CAP_BYTES: u64 = 8 << 30;

/// The fastest a live session shows steps (steps per second), for its
/// held-back steps (the terminal's limit is 16).
const SESSION_STEPS_PER_SECOND: f64 = 64.0;

/// One part of the estimate: what it is, which fields set it, its bytes.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryPart {
    /// What is allocated.
    pub what: &'static str,
    /// The config fields that set its size.
    pub fields: &'static str,
    /// Bytes, for all jobs that run at once.
    pub bytes: f64,
}

/// The estimate of a config's run.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryEstimate {
    /// Its parts, largest first.
    pub parts: Vec<MemoryPart>,
    /// Jobs (seeds or study runs) that run at once.
    pub jobs: usize,
}

impl MemoryEstimate {
    /// The whole estimate in bytes.
    pub fn total(&self) -> f64 {
        self.parts.iter().map(|p| p.bytes).sum()
    }

    /// The largest parts, as `what (fields): 1.2 GiB`.
    pub fn describe(&self, parts: usize) -> String {
        self.parts
            .iter()
            .take(parts)
            .map(|p| format!("{} ({}): {}", p.what, p.fields, gib(p.bytes)))
            .collect::<Vec<_>>()
            .join("; ")
    }
}

/// Bytes as GiB with two decimals (or in scientific notation when huge).
pub fn gib(bytes: f64) -> String {
    let g = bytes / (1u64 << 30) as f64;
    if g < 1e6 { format!("{g:.2} GiB") } else { format!("{g:.1e} GiB") }
}

/// Floats in a network's parameters.
fn parameters(obs_len: f64, hidden: &[usize], actions: f64) -> f64 {
    let h: Vec<f64> = hidden.iter().map(|&v| v as f64).collect();
    let Some(&h0) = h.first() else { return 0.0 };
    let last = *h.last().unwrap_or(&h0);
    let inner: f64 = h.windows(2).map(|w| w[0] * w[1] + w[1]).sum();
    // One fused first layer for both branches, then each branch's layers and head.
    obs_len * 2.0 * h0 + 2.0 * h0 + 2.0 * inner + last * (actions + 1.0) + actions + 1.0
}

/// Floats of activations per row (forward and backward keep them).
fn activations_per_row(hidden: &[usize], actions: f64) -> f64 {
    2.0 * hidden.iter().map(|&v| v as f64).sum::<f64>() + actions + 1.0
}

/// The fewest steps an episode can last: every step picks at most one fruit.
fn shortest_episode(config: &Config) -> f64 {
    let w = &config.world;
    let fruits = w.fruits_per_type as f64 * w.fruit_type_count() as f64;
    let ends_after = w.capacity.map_or(fruits, |c| f64::from(c).min(fruits));
    ends_after.min(f64::from(w.max_steps)).max(1.0)
}

/// Steps a signal can reach at `steps_per_second`.
fn steps_in_reach(window: &CreditWindow, step_seconds: f64) -> f64 {
    (window.max_delay / step_seconds).ceil() + 2.0
}

/// The estimate of what running `config` (any of its commands) allocates.
pub fn estimate(config: &Config, cores: usize) -> MemoryEstimate {
    const F32: f64 = 4.0;
    let a2c = &config.a2c;
    let exp = &config.experiment;
    let t = &config.teachers;
    let obs = config.world.observation_len() as f64;
    let actions = mirl_env::Action::COUNT as f64;
    let copies = a2c.copies as f64;
    let rows = copies * a2c.n_steps as f64;
    let workers = |w: usize, jobs: usize| if w == 0 { cores } else { w }.clamp(1, jobs.max(1));
    let paper_jobs = workers(exp.workers, exp.seeds);
    let study_runs =
        t.learners.len() as f64 * t.starts.len() as f64 * t.presets.len() as f64 * t.seeds as f64;
    let study_jobs = workers(t.workers, (study_runs as usize).max(t.seeds));
    let jobs = paper_jobs.max(study_jobs) as f64;
    let params = parameters(obs, &a2c.hidden, actions);
    // A job holds its network with gradients and optimiser state, and up
    // to two more (the pre-trained one, a policy's copy); the study keeps
    // every seed's pre-trained network.
    let network = params * F32 * (2.0 + a2c.optimizer.state_copies() as f64);
    let networks = jobs * (network + 2.0 * params * F32) + t.seeds as f64 * params * F32;
    let per_row = activations_per_row(&a2c.hidden, actions);
    // Scratch, rollout cache and deltas over a rollout's rows.
    let activations = jobs * 3.0 * rows * per_row * F32;
    // Rollout observations, the env's observations and final observations,
    // evaluation's copies, and the world's own grids (a byte a cell a plane).
    let cells = (config.world.width as f64) * (config.world.height as f64);
    let envs = jobs * (rows * obs * F32 + 3.0 * copies * (obs * F32 + 4.0 * cells));
    let longest = exp.pretrain_steps.max(exp.personalise_steps).max(t.pretrain_steps) as f64;
    let episodes = longest / shortest_episode(config);
    let log_rows = longest / exp.log_every.min(t.log_every).max(1) as f64;
    // Every episode (step, return), every row (7 numbers and a timing row),
    // and, learning from people, the signal count after every step.
    let logs =
        jobs * (episodes * 16.0 + log_rows * 80.0 + t.personalise_steps as f64 / copies * 16.0);
    let reach = t
        .presets
        .iter()
        .map(|p: &PersonSpec| steps_in_reach(&t.credit, p.faults().step_seconds))
        .fold(0.0, f64::max)
        .max(steps_in_reach(&config.session.credit, 1.0 / SESSION_STEPS_PER_SECOND));
    let held = jobs * (reach + a2c.n_steps as f64) * copies * (obs * F32 + 16.0);
    let replay_capacity = t.tamer.replay_capacity.max(config.session.tamer.replay_capacity);
    let replay = jobs * replay_capacity as f64 * (obs * F32 + 12.0);
    let mut parts = vec![
        MemoryPart {
            what: "networks",
            fields: "a2c.hidden, world size and observation",
            bytes: networks,
        },
        MemoryPart {
            what: "activations",
            fields: "a2c.hidden, a2c.copies, a2c.n_steps",
            bytes: activations,
        },
        MemoryPart {
            what: "observations",
            fields: "world size and observation, a2c.copies, a2c.n_steps",
            bytes: envs,
        },
        MemoryPart {
            what: "episode and metrics logs",
            fields: "the step budgets, log_every",
            bytes: logs,
        },
        MemoryPart {
            what: "steps held for credit",
            fields: "credit.max_delay / step_seconds, a2c.copies",
            bytes: held,
        },
        MemoryPart { what: "Deep TAMER replay", fields: "tamer.replay_capacity", bytes: replay },
    ];
    // Every seed's and every study run's results are kept until the end.
    let results = (exp.seeds as f64 + study_runs) * 4096.0;
    parts.push(MemoryPart {
        what: "per-seed and per-run results",
        fields: "experiment.seeds, teachers.seeds and the study's lists",
        bytes: results,
    });
    parts.sort_by(|a, b| b.bytes.total_cmp(&a.bytes));
    MemoryEstimate { parts, jobs: jobs as usize }
}

/// The machine's memory in bytes (Linux's MemTotal), if it can be read.
pub fn machine_memory() -> Option<u64> {
    static MEMORY: std::sync::OnceLock<Option<u64>> = std::sync::OnceLock::new();
    *MEMORY.get_or_init(|| {
        let text = std::fs::read_to_string("/proc/meminfo").ok()?;
        let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
        let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
        kib.checked_mul(1024)
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_paper_config_is_small_and_the_parameters_are_counted_exactly() {
        let config = Config::default();
        let net =
            crate::nn::FusedMlp::new(config.network_shape(), config.a2c.optimizer, 0).unwrap();
        let obs = config.world.observation_len() as f64;
        assert_eq!(parameters(obs, &config.a2c.hidden, 5.0), net.parameter_count() as f64);
        let e = estimate(&config, 2);
        assert!(e.total() < 1e9, "{}", e.describe(6));
    }

    #[test]
    fn huge_networks_and_worlds_are_estimated_as_huge() {
        let mut config = Config::default();
        config.a2c.hidden = vec![100_000_000, 100_000_000];
        assert!(estimate(&config, 2).total() > 1e16);
        let mut config = Config::default();
        config.world.width = 1000;
        config.world.height = 1000;
        let e = estimate(&config, 2);
        assert!(e.total() > MEMORY_CAP_BYTES as f64, "{}", e.describe(6));
    }
}
