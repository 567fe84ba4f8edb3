//! What a run will allocate, estimated from its config before anything is
//! allocated, so that a config too large for the machine is refused with
//! an error that names the fields instead of aborting the process.
//!
//! The estimate is an upper bound of the large buffers (the counts are
//! exact, the bytes per element rounded up): networks with their gradients
//! and optimiser state, forward and backward activations, the rollout
//! buffer, every environment copy's observations, held-back steps and
//! Deep TAMER's history, replay buffers, and the per-episode and per-row
//! logs of the longest phase, the `personalise` study's posteriors and
//! the results it keeps, times the jobs that run at once. It is refused
//! over [`MEMORY_CAP_BYTES`] or over what the process may use
//! ([`memory_limit`]): the machine's memory, its cgroup's limit, or its
//! address-space limit (`ulimit -v`), whichever is smallest.

use super::Config;
use crate::people::credit::CreditWindow;
use crate::people::person::PersonSpec;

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
    let training = training(config, cores);
    let study = personalise(config, cores);
    if study.total() > training.total() { study } else { training }
}

const F32: f64 = 4.0;

/// How many of `jobs` run at once with `w` workers (0: one per core).
fn at_once(w: usize, jobs: usize, cores: usize) -> usize {
    if w == 0 { cores } else { w }.clamp(1, jobs.max(1))
}

/// What training allocates: `reproduce`, the phases, the `teachers` study,
/// and the `personalise` study's pre-training.
fn training(config: &Config, cores: usize) -> MemoryEstimate {
    let a2c = &config.a2c;
    let exp = &config.experiment;
    let t = &config.teachers;
    let obs = config.world.observation_len() as f64;
    let actions = mirl_env::Action::COUNT as f64;
    let copies = a2c.copies as f64;
    let rows = copies * a2c.n_steps as f64;
    let paper_jobs = at_once(exp.workers, exp.seeds, cores);
    let study_runs =
        t.learners.len() as f64 * t.starts.len() as f64 * t.presets.len() as f64 * t.seeds as f64;
    let study_jobs = at_once(t.workers, (study_runs as usize).max(t.seeds), cores);
    let pretraining_jobs = at_once(config.personalise.workers, config.personalise.seeds, cores);
    let jobs = paper_jobs.max(study_jobs).max(pretraining_jobs) as f64;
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

/// What the `personalise` study's runs allocate (`personalise.workers` at
/// once): each a copy of its robot with an optimiser (`a2c`, `tamer`), its
/// evaluation's copies, steps held for credit, Deep TAMER's replay and an
/// `infer` posterior; beside them every seed's robot and every run's
/// checkpoints.
fn personalise(config: &Config, cores: usize) -> MemoryEstimate {
    let p = &config.personalise;
    let a2c = &config.a2c;
    let runs = personalise_runs(config);
    let jobs = at_once(p.workers, (runs as usize).max(p.seeds), cores) as f64;
    let obs = config.world.observation_len() as f64;
    let params = parameters(obs, &a2c.hidden, mirl_env::Action::COUNT as f64);
    let network = params * F32 * (4.0 + a2c.optimizer.state_copies() as f64);
    let copies = a2c.copies as f64;
    let cells = (config.world.width as f64) * (config.world.height as f64);
    let reach = p
        .presets
        .iter()
        .chain(&p.fine_tuning_presets)
        .map(|person| steps_in_reach(&p.credit, person.faults().step_seconds))
        .fold(0.0, f64::max);
    // A posterior: each particle's weights (twice while it resamples, and
    // the fresh draws `refresh` weighs) and eight f64s (its flip rate,
    // log-weight, normalised weight, the fresh draws' flip and likelihood,
    // the resampling's indices).
    let k = config.world.fruit_type_count() as f64;
    let particles = p.infer.particles as f64;
    // A run keeps each checkpoint (numbers and per-type vectors), and the
    // report holds them again as JSON text.
    let checkpoints = (p.checkpoints.signals().len() + p.minutes.len()) as f64;
    let per_checkpoint = 96.0 + 4.0 * 8.0 * k;
    let mut parts = vec![
        MemoryPart {
            what: "posteriors",
            fields: "personalise.infer.particles, personalise.workers",
            bytes: jobs * particles * (3.0 * k * F32 + 8.0 * 8.0),
        },
        MemoryPart {
            what: "networks",
            fields: "a2c.hidden, world size and observation, personalise.workers and seeds",
            bytes: jobs * network + p.seeds as f64 * params * F32,
        },
        MemoryPart {
            what: "evaluation and held steps",
            fields: "world size and observation, a2c.copies, personalise.credit",
            bytes: jobs
                * (3.0 * copies * (obs * F32 + 4.0 * cells)
                    + (reach + a2c.n_steps as f64) * (obs * F32 + 16.0)),
        },
        MemoryPart {
            what: "Deep TAMER replay",
            fields: "session.tamer.replay_capacity, personalise.workers",
            bytes: jobs * config.session.tamer.replay_capacity as f64 * (obs * F32 + 12.0),
        },
        MemoryPart {
            what: "per-run results",
            fields: "personalise's seeds, profiles, presets, repeats and checkpoints",
            bytes: runs * (4096.0 + 4.0 * checkpoints * per_checkpoint),
        },
    ];
    parts.sort_by(|a, b| b.bytes.total_cmp(&a.bytes));
    MemoryEstimate { parts, jobs: jobs as usize }
}

/// The `personalise` study's runs: learners (infer once per exploration)
/// x their people x seeds x profiles x repeats.
fn personalise_runs(config: &Config) -> f64 {
    use crate::learn::learner::Learner;
    let p = &config.personalise;
    let people: usize = p
        .learners
        .iter()
        .map(|&l| {
            if l == Learner::INFER {
                p.explorations.len() * p.presets.len()
            } else {
                p.fine_tuning_presets.len()
            }
        })
        .sum();
    let profiles = p.random_profiles as f64 + 3.0;
    people as f64 * p.seeds as f64 * profiles * p.repeats as f64
}

/// The most the process may use, and what sets it.
#[derive(Debug, Clone, PartialEq)]
pub struct MemoryLimit {
    /// Bytes the estimate may reach.
    pub bytes: u64,
    /// What sets it, in words (`this machine's memory`, `the cgroup's
    /// memory.max`, `the address-space limit (ulimit -v)`).
    pub what: String,
}

/// Address space a thread's stack takes (Rust's default), beyond what it allocates.
const STACK_BYTES: u64 = 2 << 20;
/// Address space glibc's malloc reserves for each of its arenas (one per
/// thread, up to 8 per core).
const ARENA_BYTES: u64 = 64 << 20;

/// The smallest of the limits on what this process may use: the machine's
/// memory (MemTotal), its cgroup's (`memory.max`, v2, or
/// `memory.limit_in_bytes`, v1), and its address space (`ulimit -v`, from
/// /proc/self/limits) less what it has mapped already and `jobs` threads'
/// stacks and allocator arenas. None where none can be read.
pub fn memory_limit(jobs: usize) -> Option<MemoryLimit> {
    let read = |path: &str| std::fs::read_to_string(path).ok();
    let mut limits: Vec<MemoryLimit> = Vec::new();
    if let Some(total) = machine_memory() {
        limits.push(MemoryLimit { bytes: total, what: "this machine's memory".into() });
    }
    let cgroup = read("/sys/fs/cgroup/memory.max")
        .or_else(|| read("/sys/fs/cgroup/memory/memory.limit_in_bytes"));
    if let Some(bytes) = cgroup.as_deref().and_then(parse_cgroup_limit) {
        limits.push(MemoryLimit { bytes, what: "this process's cgroup memory limit".into() });
    }
    if let Some(bytes) = read("/proc/self/limits").as_deref().and_then(parse_address_space) {
        let mapped = read("/proc/self/status").as_deref().and_then(parse_vm_size).unwrap_or(0);
        let cores = std::thread::available_parallelism().map_or(1, usize::from) as u64;
        let arenas = (jobs as u64).min(8 * cores);
        let reserved = mapped + jobs as u64 * STACK_BYTES + arenas * ARENA_BYTES;
        limits.push(MemoryLimit {
            bytes: bytes.saturating_sub(reserved),
            what: format!(
                "the address-space limit (ulimit -v) of {}, less {} mapped already and \
                 reserved for {jobs} threads",
                gib(bytes as f64),
                gib(reserved as f64)
            ),
        });
    }
    limits.into_iter().min_by_key(|l| l.bytes)
}

/// A cgroup's memory limit file: bytes, or "max" (none).
fn parse_cgroup_limit(text: &str) -> Option<u64> {
    let bytes: u64 = text.trim().parse().ok()?;
    // cgroup v1 writes "no limit" as a huge page-rounded number.
    (bytes < 1 << 60).then_some(bytes)
}

/// The soft "Max address space" of /proc/self/limits, in bytes (none when unlimited).
fn parse_address_space(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("Max address space"))?;
    line.split_whitespace().nth(3)?.parse().ok()
}

/// VmSize of /proc/self/status, in bytes.
fn parse_vm_size(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("VmSize:"))?;
    let kib: u64 = line.split_whitespace().nth(1)?.parse().ok()?;
    kib.checked_mul(1024)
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

    #[test]
    fn the_personalise_study_s_posteriors_and_results_are_counted() {
        // Issue 23: 64 workers and 10^6 particles were estimated at 46.6
        // MiB (the section was not read) and peaked at 2.28 GB.
        let mut config = Config::default();
        config.personalise.workers = 64;
        config.personalise.infer.particles = 1_000_000;
        let e = estimate(&config, 2);
        assert_eq!(e.jobs, 64);
        assert!(e.total() > 2.28e9, "{}", e.describe(6));
        assert!(e.describe(1).contains("personalise.infer.particles"), "{}", e.describe(1));
        // The default study is small.
        let default = estimate(&Config::default(), 2);
        assert!(default.total() < 5e8, "{}", default.describe(8));
    }

    #[test]
    fn limits_are_read_from_the_files_linux_writes() {
        let limits = "Limit                     Soft Limit           Hard Limit           Units     \n\
                      Max cpu time              unlimited            unlimited            seconds   \n\
                      Max address space         1073741824           unlimited            bytes     \n";
        assert_eq!(parse_address_space(limits), Some(1 << 30));
        let unlimited = limits.replace("1073741824", "unlimited");
        assert_eq!(parse_address_space(&unlimited), None);
        assert_eq!(parse_cgroup_limit("max\n"), None);
        assert_eq!(parse_cgroup_limit("536870912\n"), Some(1 << 29));
        assert_eq!(parse_cgroup_limit("9223372036854771712\n"), None);
        assert_eq!(parse_vm_size("Name:\tmirl\nVmSize:\t    3892 kB\n"), Some(3892 * 1024));
    }
}
