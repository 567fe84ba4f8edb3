//! N copies of the world stepped together, as on-policy learners want them.
//!
//! The copies write into one contiguous observation buffer (a row per copy),
//! reset themselves when an episode ends, and draw each new episode's task
//! from a [`TaskSet`] with their own seeded generator: that is the paper's
//! multi-task pre-training, with an independent task per copy. Nothing is
//! allocated per step: rewards and flags live in buffers the env owns,
//! finished episodes are appended to flat counters that the caller drains,
//! and the last observation of an ended episode is kept in `final_obs` so a
//! learner can bootstrap from it on truncation.
//!
//! That is [`Autoreset::SameStep`], what the learners here want. Gymnasium's
//! vector envs reset a finished copy on the *next* step instead
//! ([`Autoreset::NextStep`]), and a single env never resets itself
//! ([`Autoreset::Never`]); the Python binding uses those, so that every
//! front end steps the very same worlds.

use rand::{RngExt, SeedableRng};
use rand_pcg::Pcg64Mcg;
use serde::{Deserialize, Serialize};

use crate::config::WorldConfig;
use crate::env::{Action, Env, Layout};
use crate::error::EnvError;
use crate::task::{Task, TaskSet};
use crate::world::{FruitWorld, state_holds};

/// Derives an independent seed for stream `stream` of a run seeded `base`
/// (SplitMix64's finaliser: nearby inputs give unrelated outputs).
pub fn derive_seed(base: u64, stream: u64) -> u64 {
    let mut z = base
        .wrapping_add(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(stream.wrapping_mul(0xD1B5_4A32_D192_ED03));
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The seeds of copy `copy`'s world and task generators in a [`VecEnv`]
/// reset with `seed`: the one place they are derived.
fn copy_seeds(seed: u64, copy: usize) -> (u64, u64) {
    (derive_seed(seed, 2 * copy as u64), derive_seed(seed, 2 * copy as u64 + 1))
}

/// When a copy whose episode ended starts its next one.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum Autoreset {
    /// In the step that ended it: the copy's observation is already the new
    /// episode's, the ended one's last is in `final_observations`.
    #[default]
    SameStep,
    /// In the copy's next step, whose action is ignored: that step's
    /// reward is 0, its flags are false, and its observation is the new
    /// episode's first (Gymnasium 1.x's default for vector envs).
    NextStep,
    /// Not at all: the caller resets the copy ([`VecEnv::reset_copy`]);
    /// stepping it before is an error ([`EnvError::NeedsReset`]).
    Never,
}

/// One finished episode, as drained from [`VecEnv`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeSummary<'a> {
    /// Which copy ran it.
    pub copy: usize,
    /// Index of its task in the task set.
    pub task: usize,
    /// The sum of its rewards.
    pub episode_return: f64,
    /// Its number of steps.
    pub length: u32,
    /// Whether it ended by truncation (time limit) rather than termination.
    pub truncated: bool,
    /// Fruits picked, per type.
    pub picks: &'a [u32],
}

/// Finished episodes, kept as flat columns until drained.
#[derive(Debug, Clone, Default, Serialize, Deserialize)]
struct FinishedEpisodes {
    copy: Vec<u32>,
    task: Vec<u32>,
    episode_return: Vec<f64>,
    length: Vec<u32>,
    truncated: Vec<bool>,
    picks: Vec<u32>,
}

/// N copies of [`FruitWorld`] with a shared observation buffer. It
/// serialises whole (every RNG's state included), so a saved env goes on
/// bit for bit; [`VecEnv::check_state`] checks one read back.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct VecEnv {
    worlds: Vec<FruitWorld>,
    task_rngs: Vec<Pcg64Mcg>,
    tasks: TaskSet,
    task_of: Vec<usize>,
    /// The task an episode with drawn weights is given (its vectors rewritten).
    drawn: Task,
    obs_len: usize,
    types: usize,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    picked: Vec<Option<usize>>,
    autoreset: Autoreset,
    /// Under [`Autoreset::NextStep`]: which copies start a new episode in
    /// their next step.
    pending: Vec<bool>,
    finished: FinishedEpisodes,
    total_episodes: u64,
    total_steps: u64,
}

impl VecEnv {
    /// `copies` worlds of `config`, drawing tasks from `tasks`, seeded from
    /// `seed`, each already reset.
    pub fn new(
        config: &WorldConfig,
        tasks: TaskSet,
        copies: usize,
        seed: u64,
    ) -> Result<Self, EnvError> {
        if copies == 0 {
            return Err(EnvError::NoCopies);
        }
        config.validate()?;
        let types = config.fruit_type_count();
        tasks.check(types)?;
        let first = tasks.tasks()[0].clone();
        let world = FruitWorld::new(config, &first)?;
        let obs_len = world.observation_len();
        let mut env = Self {
            worlds: vec![world; copies],
            task_rngs: Vec::with_capacity(copies),
            tasks,
            task_of: vec![0; copies],
            drawn: first.clone(),
            obs_len,
            types,
            obs: vec![0.0; copies * obs_len],
            final_obs: vec![0.0; copies * obs_len],
            rewards: vec![0.0; copies],
            terminated: vec![false; copies],
            truncated: vec![false; copies],
            picked: vec![None; copies],
            autoreset: Autoreset::SameStep,
            pending: vec![false; copies],
            finished: FinishedEpisodes::default(),
            total_episodes: 0,
            total_steps: 0,
        };
        env.reset(seed)?;
        Ok(env)
    }

    /// Resets every copy, reseeding copy i from `derive_seed(seed, i)`, and
    /// forgets undrained episodes.
    pub fn reset(&mut self, seed: u64) -> Result<(), EnvError> {
        self.task_rngs.clear();
        for i in 0..self.worlds.len() {
            let (world_seed, task_seed) = copy_seeds(seed, i);
            self.task_rngs.push(Pcg64Mcg::seed_from_u64(task_seed));
            self.start_episode(i, Some(world_seed), None)?;
        }
        self.finished = FinishedEpisodes::default();
        self.rewards.fill(0.0);
        self.terminated.fill(false);
        self.truncated.fill(false);
        self.picked.fill(None);
        self.pending.fill(false);
        Ok(())
    }

    /// This env with `mode` for the copies' episode ends.
    pub fn with_autoreset(mut self, mode: Autoreset) -> Self {
        self.autoreset = mode;
        self
    }

    /// Starts a new episode in copy `i` alone. With a seed, its generators
    /// are reseeded first, as copy 0 of a `VecEnv` reset with that seed (so
    /// a one-copy env reset with seed s and a copy reset with s run the same
    /// episodes); without one they continue. With a layout the episode
    /// starts from it (its task is still drawn). Its step results are
    /// cleared, and a bad layout leaves the copy as it was.
    pub fn reset_copy(
        &mut self,
        i: usize,
        seed: Option<u64>,
        layout: Option<&Layout>,
    ) -> Result<(), EnvError> {
        if i >= self.worlds.len() {
            return Err(EnvError::NoSuchCopy { copy: i, copies: self.worlds.len() });
        }
        if let Some(layout) = layout {
            // Checked before anything moves, so that a bad one changes nothing.
            self.worlds[i].check_layout(layout)?;
        }
        let world_seed = seed.map(|seed| {
            let (world_seed, task_seed) = copy_seeds(seed, 0);
            self.task_rngs[i] = Pcg64Mcg::seed_from_u64(task_seed);
            world_seed
        });
        self.start_episode(i, world_seed, layout)?;
        self.rewards[i] = 0.0;
        self.terminated[i] = false;
        self.truncated[i] = false;
        self.picked[i] = None;
        self.pending[i] = false;
        Ok(())
    }

    fn start_episode(
        &mut self,
        i: usize,
        seed: Option<u64>,
        layout: Option<&Layout>,
    ) -> Result<(), EnvError> {
        let task = if self.tasks.len() == 1 {
            0
        } else {
            self.task_rngs[i].random_range(0..self.tasks.len())
        };
        self.task_of[i] = task;
        let row = &mut self.obs[i * self.obs_len..(i + 1) * self.obs_len];
        if let Some(range) = self.tasks.drawn_weights() {
            // This episode's person: weights drawn per type, and told.
            let rng = &mut self.task_rngs[i];
            for w in &mut self.drawn.weights {
                *w = range.draw(rng);
            }
            self.drawn.descriptor.clone_from(&self.drawn.weights);
            self.worlds[i].set_task(&self.drawn)?;
        } else {
            self.worlds[i].set_task(&self.tasks.tasks()[task])?;
        }
        match layout {
            None => self.worlds[i].reset(seed, row),
            Some(layout) => {
                if let Some(seed) = seed {
                    self.worlds[i].reseed(seed);
                }
                self.worlds[i].reset_to(layout, row)
            }
        }
    }

    /// Steps every copy with its action. Under [`Autoreset::SameStep`]
    /// copies whose episode ended are reset (with a newly drawn task)
    /// before this returns: their row of [`VecEnv::observations`] is the
    /// new episode's first observation and their row of
    /// [`VecEnv::final_observations`] the ended one's last. (The other modes
    /// say what they do.) All actions are checked before any copy moves.
    pub fn step(&mut self, actions: &[usize]) -> Result<(), EnvError> {
        if actions.len() != self.worlds.len() {
            return Err(EnvError::ActionsLength {
                expected: self.worlds.len(),
                got: actions.len(),
            });
        }
        if let Some(&action) = actions.iter().find(|&&a| a >= Action::COUNT) {
            return Err(EnvError::ActionOutOfRange { action, count: Action::COUNT });
        }
        if self.autoreset == Autoreset::Never
            && let Some(i) = (0..actions.len()).find(|&i| self.worlds[i].needs_reset())
        {
            return Err(if self.copies() == 1 {
                EnvError::NeedsReset
            } else {
                EnvError::CopyNeedsReset { copy: i }
            });
        }
        let n = self.obs_len;
        for (i, &action) in actions.iter().enumerate() {
            if self.pending[i] {
                self.pending[i] = false;
                self.start_episode(i, None, None)?;
                self.rewards[i] = 0.0;
                self.terminated[i] = false;
                self.truncated[i] = false;
                self.picked[i] = None;
                continue;
            }
            let row = &mut self.obs[i * n..(i + 1) * n];
            let step = self.worlds[i].step(action, row)?;
            self.rewards[i] = step.reward;
            self.terminated[i] = step.terminated;
            self.truncated[i] = step.truncated;
            self.picked[i] = step.picked;
            if step.done() {
                self.final_obs[i * n..(i + 1) * n].copy_from_slice(row);
                self.record_episode(i, step.truncated);
                match self.autoreset {
                    Autoreset::SameStep => self.start_episode(i, None, None)?,
                    Autoreset::NextStep => self.pending[i] = true,
                    Autoreset::Never => {}
                }
            }
        }
        self.total_steps += actions.len() as u64;
        Ok(())
    }

    fn record_episode(&mut self, i: usize, truncated: bool) {
        let episode = self.worlds[i].episode();
        let f = &mut self.finished;
        f.copy.push(i as u32);
        f.task.push(self.task_of[i] as u32);
        f.episode_return.push(episode.episode_return);
        f.length.push(episode.length);
        f.truncated.push(truncated);
        f.picks.extend_from_slice(episode.picks);
        self.total_episodes += 1;
    }

    /// Calls `f` on every episode finished since the last drain, oldest
    /// first, then forgets them (keeping the memory for the next ones).
    pub fn drain_episodes(&mut self, mut f: impl FnMut(EpisodeSummary<'_>)) {
        let e = &self.finished;
        for j in 0..e.copy.len() {
            f(EpisodeSummary {
                copy: e.copy[j] as usize,
                task: e.task[j] as usize,
                episode_return: e.episode_return[j],
                length: e.length[j],
                truncated: e.truncated[j],
                picks: &e.picks[j * self.types..(j + 1) * self.types],
            });
        }
        let e = &mut self.finished;
        e.copy.clear();
        e.task.clear();
        e.episode_return.clear();
        e.length.clear();
        e.truncated.clear();
        e.picks.clear();
    }

    /// The number of copies.
    pub fn copies(&self) -> usize {
        self.worlds.len()
    }

    /// The length of one copy's observation.
    pub fn observation_len(&self) -> usize {
        self.obs_len
    }

    /// All observations, copy after copy.
    pub fn observations(&self) -> &[f32] {
        &self.obs
    }

    /// For copies whose episode ended in the last step, their last
    /// observation (other rows hold stale data).
    pub fn final_observations(&self) -> &[f32] {
        &self.final_obs
    }

    /// The rewards of the last step.
    pub fn rewards(&self) -> &[f32] {
        &self.rewards
    }

    /// Which copies terminated in the last step.
    pub fn terminated(&self) -> &[bool] {
        &self.terminated
    }

    /// Which copies were truncated in the last step.
    pub fn truncated(&self) -> &[bool] {
        &self.truncated
    }

    /// The type picked by each copy in the last step, if any.
    pub fn picked(&self) -> &[Option<usize>] {
        &self.picked
    }

    /// The task index each copy is running now.
    pub fn current_tasks(&self) -> &[usize] {
        &self.task_of
    }

    /// The task set.
    pub fn tasks(&self) -> &TaskSet {
        &self.tasks
    }

    /// Checks an env read back from a saved state (see
    /// [`FruitWorld::check_state`]): every copy's world, one world config
    /// for all, and every buffer one entry (or one observation) a copy, so
    /// that stepping it cannot index out of bounds. A state saved by this
    /// build always passes.
    pub fn check_state(&self) -> Result<(), EnvError> {
        let copies = self.worlds.len();
        let first = self.worlds.first().ok_or(EnvError::NoCopies)?;
        let config = first.config();
        for (i, world) in self.worlds.iter().enumerate() {
            world.check_state()?;
            state_holds(world.config() == config, || format!("copy {i} has another world"))?;
        }
        self.tasks.check(self.types)?;
        self.drawn.check(self.types)?;
        let n = self.tasks.tasks().len();
        let (k, d) = (config.fruit_type_count(), first.observation_len());
        state_holds(self.types == k && self.obs_len == d, || {
            "the observation is not the world's".into()
        })?;
        state_holds(
            self.task_rngs.len() == copies
                && self.task_of.len() == copies
                && self.task_of.iter().all(|&t| t < n)
                && [
                    self.rewards.len(),
                    self.terminated.len(),
                    self.truncated.len(),
                    self.picked.len(),
                    self.pending.len(),
                ]
                .iter()
                .all(|&len| len == copies)
                && self.picked.iter().flatten().all(|&kind| kind < k)
                && self.obs.len() == copies * d
                && self.final_obs.len() == copies * d,
            || format!("the buffers are not one a copy of {copies}"),
        )?;
        let f = &self.finished;
        let e = f.copy.len();
        state_holds(
            [f.task.len(), f.episode_return.len(), f.length.len(), f.truncated.len()]
                .iter()
                .all(|&len| len == e)
                && f.picks.len() == e * k,
            || "the finished episodes' columns differ in length".into(),
        )
    }

    /// Copy `i`'s world, to look at.
    pub fn world(&self, i: usize) -> Option<&FruitWorld> {
        self.worlds.get(i)
    }

    /// Episodes finished (over all copies) since construction.
    pub fn total_episodes(&self) -> u64 {
        self.total_episodes
    }

    /// Environment steps (over all copies) since construction.
    pub fn total_steps(&self) -> u64 {
        self.total_steps
    }
}
