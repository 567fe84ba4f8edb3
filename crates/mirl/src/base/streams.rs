//! Every random stream of mirl, derived in one place from named parts.
//!
//! A run has one seed; each thing that draws random numbers (a network's
//! initialisation, an env's layouts, a learner's action sampling, a
//! simulated person's judge and faults, ...) gets its own stream, named by
//! a [`Stream`] and turned into a seed here, by [`Stream::seed`]. Nothing
//! else in the project adds offsets to seeds. `every_stream_of_a_study_is_its_own`
//! lists the streams of whole experiments and checks that no two coincide.
//!
//! The streams of the `paper` experiment, the live session and evaluation
//! keep the numbers they had before this registry (so their outputs stay
//! byte-identical); the `teachers` study's judges, faults and learners
//! moved, because they collided (copy 3's judge was the learner, copies 4
//! and up were the next person's streams). Their numbers are packed from
//! the parts (role, person, copy), so they cannot meet.

use mirl_env::derive_seed;

use crate::base::phase::Phase;

/// Role bits of the `teachers` study's packed streams (see [`Stream::id`]).
const ROLE_SHIFT: u32 = 48;
/// Person bits of the packed streams: people and copies below 2^24 each.
const PERSON_SHIFT: u32 = 24;
/// The most people or copies a packed stream can tell apart.
pub const MAX_PACKED: u64 = 1 << PERSON_SHIFT;

/// A named random stream of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Stream {
    /// A phase's fresh network (orthogonal initialisation).
    Network(Phase),
    /// A phase's env: layouts and per-copy task draws. The baseline sees
    /// fine-tuning's, so only the starting network differs.
    PhaseEnv(Phase),
    /// A phase's action sampling (the baseline shares fine-tuning's).
    PhaseSampling(Phase),
    /// Evaluation episodes: on the user's task or the pre-training tasks,
    /// greedy or stochastic.
    EvalEnv {
        /// The personalisation task (else the pre-training tasks).
        personalisation: bool,
        /// The greedy policy (else sampling).
        greedy: bool,
    },
    /// Evaluation's action sampling, from the evaluation's env seed.
    EvalSampling,
    /// The `teachers` study: person `person`'s env.
    StudyEnv {
        /// Index into `teachers.presets`.
        person: usize,
    },
    /// The `teachers` study: the judge (binary teacher) of one copy's person.
    StudyJudge {
        /// Index into `teachers.presets`.
        person: usize,
        /// The env copy.
        copy: usize,
    },
    /// The `teachers` study: the faults (silence, flips, delays) of one copy's person.
    StudyFaults {
        /// Index into `teachers.presets`.
        person: usize,
        /// The env copy.
        copy: usize,
    },
    /// The `teachers` study: the learner's action sampling and replay draws.
    StudyLearner {
        /// Index into `teachers.presets`.
        person: usize,
    },
    /// The `teachers` study: Deep TAMER's fresh head on a pre-trained network.
    StudyTamerHead {
        /// Index into `teachers.presets`.
        person: usize,
    },
    /// A live session's episode layouts, from the session's seed.
    SessionEnv,
    /// A live session's learner (its seed is logged), from the session's seed.
    SessionLearner,
    /// Episode `index` of a live session, from the session's env seed.
    SessionEpisode(u64),
    /// The robot's action sampling in part `part` of a live session (0 the
    /// first, 1 after the first resume, ...), from the learner seed.
    SessionActing(u64),
    /// Deep TAMER's fresh head in a live session, from the learner seed.
    SessionTamerHead,
    /// The `infer` learner's posterior (its particles and resampling) in a
    /// live session, from the learner seed.
    SessionPosterior,
    /// What the robot is told each episode of part `part` of a live `infer`
    /// session (its Thompson draws), from the learner seed.
    SessionTelling(u64),
    /// `mirl serve`: participant `n`'s episode layouts (the session's env
    /// seed), from the server's seed.
    ServeEnv(u64),
    /// `mirl serve`: participant `n`'s learner seed, from the server's seed.
    ServeLearner(u64),
    /// `mirl bench serve`: simulated participant `n`'s press times and values.
    BenchServePresses(u64),
    /// The stop estimate's episodes, from the run's (or session's learner) seed.
    StopEstimateLayouts,
    /// The stop estimate's draws from a posterior of `signals` signals.
    StopEstimateDraws {
        /// Signals the posterior has seen.
        signals: u64,
    },
    /// `mirl bench planners`: the episodes' layouts (one world, reset in
    /// turn), from the bench's seed.
    BenchPlannerEpisodes,
    /// A distilled robot's first weights, from the distillation's seed.
    DistillNetwork,
    /// Distillation's episodes: the preferences drawn, the layouts, and
    /// whether a step follows the planner; from its seed.
    DistillEpisodes,
    /// The layouts a distilled robot is evaluated on, told profile
    /// `profile`'s weights, from the evaluation's seed.
    DistillEval {
        /// The profile's index.
        profile: usize,
    },
    /// A PPO-trained set robot's first weights, from its seed.
    SetPpoNetwork,
    /// PPO's episodes (preferences, layouts, worlds), its action sampling
    /// and its minibatches, from its seed.
    SetPpoEpisodes,
    /// `mirl.Robot`'s action sampling in Python, from the seed it is loaded with.
    PythonActing,
    /// The random robot of `mirl demo`, from the demo's seed.
    DemoActions,
    /// The judge of a simulated person in a live session (the
    /// `simulated_session` example), from the session's seed.
    SimulatedJudge,
    /// That person's faults (silence, flips, delays), likewise.
    SimulatedFaults,
    /// Held-out preference profiles (drawn once, from the evaluation's seed).
    HeldOutProfiles,
    /// Profiles that like a type a little (the personalise study's `weak-<i>`).
    WeakLikeProfiles,
    /// Evaluation episodes of a robot told each held-out profile.
    EvalProfilesEnv {
        /// The greedy policy (else sampling).
        greedy: bool,
    },
    /// A simulated inference run (`personalise`): the posterior's particles and draws.
    InferPosterior,
    /// A simulated inference run: the person's judge.
    InferJudge,
    /// A simulated inference run: the person's faults.
    InferFaults,
    /// A simulated inference run: its episodes' layouts.
    InferEnv,
    /// A simulated inference run: the robot's action sampling.
    InferActing,
    /// A simulated inference run: the evaluation episodes at its checkpoints.
    InferEval,
    /// A simulated inference run: the judge of a person who changed their mind.
    InferJudgeChanged,
    /// A simulated inference run: that person's faults from the change on.
    InferFaultsChanged,
    /// The `personalise` study: the base seed of one run, from its robot's
    /// seed. The run's person, posterior, episodes, acting and evaluation
    /// streams (`Infer*`) derive from it, so no two runs share any.
    PersonaliseRun {
        /// The learner and way of acting (index into the study's methods).
        method: usize,
        /// Index into that method's people.
        person: usize,
        /// Index into the robot's profiles.
        profile: usize,
        /// Which repeat of that (robot, method, person, profile).
        repeat: usize,
    },
    /// The `personalise` study: the evaluation episodes of a robot told
    /// profile `profile`'s true weights, from its seed.
    PersonaliseToldTruth {
        /// Index into the robot's profiles.
        profile: usize,
    },
    /// The `personalise` study: the bootstrap resamples of one statistic's
    /// confidence interval, from the study's first seed.
    PersonaliseBootstrap {
        /// Index into the study's rows.
        row: usize,
        /// Which of the row's statistics.
        statistic: usize,
    },
    /// The `personalise` study: the bootstrap of the robots told the
    /// truth, from the study's first seed.
    PersonaliseToldTruthBootstrap,
    /// The `personalise` study's bootstrap of the stop estimate's statistic
    /// `statistic` of row `row` (one past the rows: every row), from `first_seed`.
    PersonaliseCalibrationBootstrap {
        /// The row.
        row: usize,
        /// The statistic.
        statistic: usize,
    },
    /// `mirl study report`'s bootstrap of statistic `statistic` of
    /// condition `condition` (over its participants).
    StudyReportBootstrap {
        /// The condition, in the order first met.
        condition: usize,
        /// The statistic.
        statistic: usize,
    },
    /// `mirl study rehearse`'s simulated participant `participant`: part 0
    /// their weights, 1 their judgement, 2 their faults, 3 their answers.
    RehearsalParticipant {
        /// Their index.
        participant: usize,
        /// Which draw.
        part: usize,
    },
    /// `mirl study rehearse`'s power estimate of the conditions' pair `pair`.
    RehearsalPower {
        /// The pair.
        pair: usize,
    },
    /// `mirl study report`'s permutation test of the conditions' pair
    /// `pair` (in the report's order).
    StudyReportPermutation {
        /// The pair.
        pair: usize,
    },
}

/// Bits of a `personalise` run's parts in its packed stream: methods below
/// 2^6, people below 2^10, profiles and repeats below 2^16 each.
pub const RUN_PART_LIMITS: RunPartLimits =
    RunPartLimits { methods: 1 << 6, people: 1 << 10, profiles: 1 << 16, repeats: 1 << 16 };

/// How many of each part of a `personalise` run the packed streams tell apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunPartLimits {
    /// Learners x ways of acting.
    pub methods: usize,
    /// People per method.
    pub people: usize,
    /// Profiles per robot.
    pub profiles: usize,
    /// Repeats per (robot, method, person, profile).
    pub repeats: usize,
}

/// How a stream's seed comes from its base seed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Derivation {
    /// `derive_seed(base, id)` (SplitMix64's finaliser).
    Derived(u64),
    /// `base ^ mask`: two streams that predate this registry, kept so that
    /// evaluation and the demo give the numbers they always gave.
    Masked(u64),
}

impl Stream {
    fn derivation(self) -> Derivation {
        use Derivation::{Derived, Masked};
        let packed = |role: u64, person: usize, copy: usize| {
            debug_assert!((person as u64) < MAX_PACKED && (copy as u64) < MAX_PACKED);
            Derived(role << ROLE_SHIFT | (person as u64) << PERSON_SHIFT | copy as u64)
        };
        match self {
            Stream::Network(phase) => Derived(10 * phase_number(phase)),
            Stream::PhaseEnv(phase) => Derived(10 * phase_number(shared(phase)) + 1),
            Stream::PhaseSampling(phase) => Derived(10 * phase_number(shared(phase)) + 2),
            Stream::EvalEnv { personalisation, greedy } => {
                Derived(100 + 2 * u64::from(personalisation) + u64::from(greedy))
            }
            Stream::EvalSampling => Masked(0x5EED_E7A1),
            Stream::StudyEnv { person } => Derived(1000 + 10 * person as u64),
            Stream::StudyJudge { person, copy } => packed(1, person, copy),
            Stream::StudyFaults { person, copy } => packed(2, person, copy),
            Stream::StudyLearner { person } => packed(3, person, 0),
            Stream::StudyTamerHead { person } => packed(4, person, 0),
            Stream::SessionEnv => Derived(1),
            Stream::SessionLearner => Derived(2),
            Stream::SessionEpisode(index) => Derived(index),
            Stream::SessionActing(part) => Derived(1000 + part),
            Stream::SessionTamerHead => packed(5, 0, 0),
            Stream::SessionPosterior => packed(5, 0, 1),
            Stream::SessionTelling(part) => packed(9, 0, part as usize),
            Stream::ServeEnv(n) => packed(10, n as usize, 0),
            Stream::ServeLearner(n) => packed(10, n as usize, 1),
            Stream::BenchServePresses(n) => packed(10, n as usize, 2),
            Stream::StopEstimateLayouts => packed(17, 0, 0),
            Stream::StopEstimateDraws { signals } => packed(17, (signals % MAX_PACKED) as usize, 1),
            Stream::BenchPlannerEpisodes => packed(13, 0, 0),
            Stream::DistillNetwork => packed(14, 0, 0),
            Stream::DistillEpisodes => packed(14, 0, 1),
            Stream::DistillEval { profile } => packed(15, 0, profile),
            Stream::SetPpoNetwork => packed(16, 0, 0),
            Stream::SetPpoEpisodes => packed(16, 0, 1),
            Stream::PythonActing => packed(11, 0, 0),
            Stream::DemoActions => Masked(0xDE70),
            Stream::SimulatedJudge => packed(12, 0, 0),
            Stream::SimulatedFaults => packed(12, 0, 1),
            Stream::HeldOutProfiles => packed(6, 0, 0),
            Stream::WeakLikeProfiles => packed(6, 0, 1),
            Stream::EvalProfilesEnv { greedy } => packed(7, 0, usize::from(greedy)),
            Stream::InferPosterior => packed(8, 0, 0),
            Stream::InferJudge => packed(8, 0, 1),
            Stream::InferFaults => packed(8, 0, 2),
            Stream::InferEnv => packed(8, 0, 3),
            Stream::InferActing => packed(8, 0, 4),
            Stream::InferEval => packed(8, 0, 5),
            Stream::InferJudgeChanged => packed(8, 0, 6),
            Stream::InferFaultsChanged => packed(8, 0, 7),
            Stream::PersonaliseRun { method, person, profile, repeat } => {
                let limits = RUN_PART_LIMITS;
                debug_assert!(
                    method < limits.methods
                        && person < limits.people
                        && profile < limits.profiles
                        && repeat < limits.repeats
                );
                let parts = (method as u64) << 42
                    | (person as u64) << 32
                    | (profile as u64) << 16
                    | repeat as u64;
                Derived(12 << ROLE_SHIFT | parts)
            }
            Stream::PersonaliseToldTruth { profile } => packed(13, 0, profile),
            Stream::PersonaliseBootstrap { row, statistic } => packed(14, row, statistic),
            Stream::PersonaliseToldTruthBootstrap => packed(15, 0, 0),
            Stream::PersonaliseCalibrationBootstrap { row, statistic } => {
                packed(18, row, statistic)
            }
            Stream::StudyReportBootstrap { condition, statistic } => {
                packed(19, condition, statistic)
            }
            Stream::StudyReportPermutation { pair } => packed(20, pair, 0),
            Stream::RehearsalParticipant { participant, part } => packed(21, participant, part),
            Stream::RehearsalPower { pair } => packed(22, pair, 0),
        }
    }

    /// The seed of this stream in a run seeded `base`.
    pub fn seed(self, base: u64) -> u64 {
        match self.derivation() {
            Derivation::Derived(id) => derive_seed(base, id),
            Derivation::Masked(mask) => base ^ mask,
        }
    }
}

fn phase_number(phase: Phase) -> u64 {
    match phase {
        Phase::Pretrain => 1,
        Phase::Finetune => 2,
        Phase::Baseline => 3,
    }
}

/// The phase whose env and sampling streams `phase` uses.
fn shared(phase: Phase) -> Phase {
    if phase == Phase::Baseline { Phase::Finetune } else { phase }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::HashMap;

    /// The streams of a simulated inference run, from its seed.
    const INFER: [Stream; 8] = [
        Stream::InferPosterior,
        Stream::InferJudge,
        Stream::InferFaults,
        Stream::InferEnv,
        Stream::InferActing,
        Stream::InferEval,
        Stream::InferJudgeChanged,
        Stream::InferFaultsChanged,
    ];

    /// Every stream a `paper` seed and a `teachers` job draws from one base
    /// seed, as (name, seed), including the VecEnv's per-copy streams.
    fn study_streams(base: u64, people: usize, copies: usize) -> Vec<(String, u64)> {
        let mut out = Vec::new();
        let mut add = |s: Stream| out.push((format!("{s:?}"), s.seed(base)));
        for phase in [Phase::Pretrain, Phase::Finetune, Phase::Baseline] {
            add(Stream::Network(phase));
        }
        // The baseline shares fine-tuning's env and sampling on purpose.
        for phase in [Phase::Pretrain, Phase::Finetune] {
            add(Stream::PhaseEnv(phase));
            add(Stream::PhaseSampling(phase));
        }
        for personalisation in [false, true] {
            for greedy in [false, true] {
                add(Stream::EvalEnv { personalisation, greedy });
            }
        }
        add(Stream::HeldOutProfiles);
        add(Stream::WeakLikeProfiles);
        add(Stream::StopEstimateLayouts);
        for signals in [0, 1, 40] {
            add(Stream::StopEstimateDraws { signals });
        }
        for s in INFER {
            add(s);
        }
        for greedy in [false, true] {
            add(Stream::EvalProfilesEnv { greedy });
        }
        for condition in 0..3 {
            for statistic in 0..9 {
                add(Stream::StudyReportBootstrap { condition, statistic });
            }
            add(Stream::StudyReportPermutation { pair: condition });
            add(Stream::RehearsalPower { pair: condition });
        }
        for participant in 0..people {
            for part in 0..4 {
                add(Stream::RehearsalParticipant { participant, part });
            }
        }
        for person in 0..people {
            add(Stream::StudyEnv { person });
            add(Stream::StudyLearner { person });
            add(Stream::StudyTamerHead { person });
            for copy in 0..copies {
                add(Stream::StudyJudge { person, copy });
                add(Stream::StudyFaults { person, copy });
            }
        }
        // The envs' own per-copy streams (layouts, task draws) and evaluation's sampling.
        let envs: Vec<(String, u64)> =
            out.iter().filter(|(name, _)| name.contains("Env")).cloned().collect();
        for (name, seed) in envs {
            for copy in 0..copies as u64 {
                out.push((format!("{name} copy {copy} world"), derive_seed(seed, 2 * copy)));
                out.push((format!("{name} copy {copy} tasks"), derive_seed(seed, 2 * copy + 1)));
            }
            if name.starts_with("EvalEnv") {
                out.push((format!("{name} sampling"), Stream::EvalSampling.seed(seed)));
            }
        }
        out
    }

    fn assert_distinct(streams: &[(String, u64)]) {
        let mut seen: HashMap<u64, &str> = HashMap::new();
        for (name, seed) in streams {
            if let Some(other) = seen.insert(*seed, name) {
                panic!("{name} and {other} share the seed {seed}");
            }
        }
    }

    #[test]
    fn every_stream_of_a_study_is_its_own() {
        // The default study: 5 people, 16 copies; and a wider one.
        for (people, copies) in [(5, 16), (12, 64)] {
            for base in [0, 1, 2, 41] {
                let streams = study_streams(base, people, copies);
                assert!(streams.len() > 2 * people * copies);
                assert_distinct(&streams);
            }
        }
    }

    #[test]
    fn every_run_of_the_personalise_study_has_streams_of_its_own() {
        // 3 robots x 4 methods x 5 people x 24 profiles x 2 repeats: each
        // run's base and the eight streams drawn from it, beside the robots'
        // told-the-truth evaluations. Two profiles that a person approves
        // alike used to replay one run (issue 23); now no two runs meet.
        let mut streams = Vec::new();
        for robot in [0u64, 1, 2] {
            for profile in 0..24 {
                let told = Stream::PersonaliseToldTruth { profile }.seed(robot);
                streams.push((format!("robot {robot} told profile {profile}"), told));
            }
            for method in 0..4 {
                for person in 0..5 {
                    for profile in 0..24 {
                        for repeat in 0..2 {
                            let run = Stream::PersonaliseRun { method, person, profile, repeat };
                            let base = run.seed(robot);
                            let name = format!("robot {robot} {run:?}");
                            streams.push((name.clone(), base));
                            for s in INFER {
                                streams.push((format!("{name} {s:?}"), s.seed(base)));
                            }
                        }
                    }
                }
            }
        }
        assert_eq!(streams.len(), 3 * (24 + 4 * 5 * 24 * 2 * 9));
        assert_distinct(&streams);
    }

    #[test]
    fn every_stream_of_a_live_session_is_its_own() {
        let seed = 0;
        let (env, learner) = (Stream::SessionEnv.seed(seed), Stream::SessionLearner.seed(seed));
        let mut streams = vec![("env".to_string(), env), ("learner".to_string(), learner)];
        for i in 0..200 {
            streams.push((format!("episode {i}"), Stream::SessionEpisode(i).seed(env)));
        }
        for part in 0..20 {
            streams.push((format!("acting {part}"), Stream::SessionActing(part).seed(learner)));
            streams.push((format!("telling {part}"), Stream::SessionTelling(part).seed(learner)));
        }
        streams.push(("posterior".into(), Stream::SessionPosterior.seed(learner)));
        // (The learner's own draws, Deep TAMER's replay minibatches, use
        // the learner seed itself: the `learner` entry.)
        streams.push(("tamer head".into(), Stream::SessionTamerHead.seed(learner)));
        // A simulated person at the keyboard (the example), from the session's seed.
        streams.push(("judge".into(), Stream::SimulatedJudge.seed(seed)));
        streams.push(("faults".into(), Stream::SimulatedFaults.seed(seed)));
        // And `mirl bench planners`' episodes, from a seed given alike.
        streams.push(("planner episodes".into(), Stream::BenchPlannerEpisodes.seed(seed)));
        streams.push(("distill network".into(), Stream::DistillNetwork.seed(seed)));
        streams.push(("distill episodes".into(), Stream::DistillEpisodes.seed(seed)));
        streams.push(("set ppo network".into(), Stream::SetPpoNetwork.seed(seed)));
        streams.push(("set ppo episodes".into(), Stream::SetPpoEpisodes.seed(seed)));
        for profile in 0..50 {
            streams.push((
                format!("distill eval {profile}"),
                Stream::DistillEval { profile }.seed(seed),
            ));
        }
        assert_distinct(&streams);
    }

    #[test]
    fn every_participant_of_a_server_has_streams_of_their_own() {
        let mut streams = Vec::new();
        for n in 0..500 {
            streams.push((format!("env {n}"), Stream::ServeEnv(n).seed(3)));
            streams.push((format!("learner {n}"), Stream::ServeLearner(n).seed(3)));
            streams.push((format!("presses {n}"), Stream::BenchServePresses(n).seed(3)));
        }
        assert_distinct(&streams);
    }

    #[test]
    fn the_paper_streams_keep_their_numbers() {
        // The values the paper experiment always used (outputs byte-identical).
        assert_eq!(Stream::Network(Phase::Baseline).seed(7), derive_seed(7, 30));
        assert_eq!(Stream::PhaseEnv(Phase::Baseline).seed(7), derive_seed(7, 21));
        assert_eq!(Stream::PhaseSampling(Phase::Pretrain).seed(7), derive_seed(7, 12));
        assert_eq!(
            Stream::EvalEnv { personalisation: true, greedy: true }.seed(7),
            derive_seed(7, 103)
        );
        assert_eq!(Stream::EvalSampling.seed(7), 7 ^ 0x5EED_E7A1);
        assert_eq!(Stream::StudyEnv { person: 2 }.seed(7), derive_seed(7, 1020));
    }

    #[test]
    fn the_old_teachers_streams_collided() {
        // What the registry replaced: judge i at stream + 1 + 2i, faults at
        // stream + 2 + 2i, learner at stream + 7, stream = 1000 + 10 p.
        let judge = |p: u64, i: u64| 1000 + 10 * p + 1 + 2 * i;
        let learner = |p: u64| 1000 + 10 * p + 7;
        assert_eq!(judge(0, 3), learner(0));
        let new_judge = Stream::StudyJudge { person: 0, copy: 3 }.seed(0);
        assert_ne!(new_judge, Stream::StudyLearner { person: 0 }.seed(0));
    }
}
