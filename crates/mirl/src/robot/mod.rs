//! The pre-trained robot a session starts from, whichever kind its file
//! holds, and how it acts.
//!
//! A *network robot* (`mirl-actor-critic`) reads the world's observation
//! vector through an MLP: `a2c` and `tamer` fine-tune it, `infer` tells it
//! what the person wants. A *set robot* (`mirl-set-robot`, issue 26) reads
//! the world as fruit entities and acts in a world of any size: `infer`
//! tells it what the person wants, and nothing fine-tunes it. [`Robot::load`]
//! reads either by the format its file names, so sessions, studies and
//! front ends take both without asking which.

pub mod policy;
pub mod checkpoint;
pub mod set_robot;
pub mod eval;

use std::path::Path;

use mirl_env::FruitWorld;
use rand::Rng;

use crate::nn::{ActorCritic, FusedMlp, MlpShape, OptimizerConfig};
use crate::robot::checkpoint::{CheckpointError, CheckpointMeta};
use crate::robot::policy::act;
use crate::robot::set_robot::{ActScratch, SetRobot};

/// A pre-trained robot: a network over observations, or a set robot.
#[derive(Debug, Clone)]
pub enum Robot {
    /// An actor-critic MLP over the world's observation vector.
    Network(Box<FusedMlp>),
    /// A set network over fruit entities ([`SetRobot`]).
    Set(Box<SetRobot>),
}

/// A robot, borrowed: what a learner's rule shows of the robot it holds.
#[derive(Debug, Clone, Copy)]
pub enum RobotRef<'a> {
    Network(&'a FusedMlp),
    Set(&'a SetRobot),
}

impl RobotRef<'_> {
    /// A copy of it.
    pub fn cloned(self) -> Robot {
        match self {
            RobotRef::Network(net) => Robot::Network(Box::new(net.clone())),
            RobotRef::Set(robot) => Robot::Set(Box::new(robot.clone())),
        }
    }
}

impl<'a> RobotRef<'a> {
    /// The network, for a network robot.
    pub fn network(self) -> Option<&'a FusedMlp> {
        match self {
            RobotRef::Network(net) => Some(net),
            RobotRef::Set(_) => None,
        }
    }
}

/// A robot's file, read: the robot, and the network checkpoint's metadata
/// (none for a set robot, whose file keeps its own in [`SetRobot`]).
#[derive(Debug, Clone)]
pub struct LoadedRobot {
    pub robot: Robot,
    pub meta: Option<CheckpointMeta>,
}

impl From<FusedMlp> for Robot {
    fn from(net: FusedMlp) -> Self {
        Robot::Network(Box::new(net))
    }
}

impl From<SetRobot> for Robot {
    fn from(robot: SetRobot) -> Self {
        Robot::Set(Box::new(robot))
    }
}

impl Robot {
    /// Reads the robot at `path`, of either kind: a network robot must
    /// have exactly `shape`'s sizes (and gets a fresh `optimizer`); a set
    /// robot fits any world.
    pub fn load(
        path: &Path,
        shape: &MlpShape,
        optimizer: OptimizerConfig,
    ) -> Result<LoadedRobot, CheckpointError> {
        if checkpoint::is_set_robot(path)? {
            let robot = SetRobot::load(path)?;
            return Ok(LoadedRobot { robot: Robot::Set(Box::new(robot)), meta: None });
        }
        let (net, meta) = checkpoint::load(path, shape, optimizer)?;
        Ok(LoadedRobot { robot: net.into(), meta: Some(meta) })
    }

    /// It, borrowed.
    pub fn as_ref(&self) -> RobotRef<'_> {
        match self {
            Robot::Network(net) => RobotRef::Network(net),
            Robot::Set(robot) => RobotRef::Set(robot),
        }
    }

    /// The network, for a network robot.
    pub fn network(&self) -> Option<&FusedMlp> {
        self.as_ref().network()
    }

    /// The network, for a network robot.
    pub fn into_network(self) -> Option<FusedMlp> {
        match self {
            Robot::Network(net) => Some(*net),
            Robot::Set(_) => None,
        }
    }

    /// The config a robot's file at `path` stores (the one it was made
    /// from, or a personalised robot's session's), as TOML, of either kind.
    pub fn stored_config_toml(path: &Path) -> Result<String, CheckpointError> {
        if checkpoint::is_set_robot(path)? {
            return Ok(SetRobot::load(path)?.config_toml);
        }
        Ok(checkpoint::read(path)?.0.config_toml)
    }

    /// The network, for a network robot; for a set robot, the error that
    /// `learner` (which fine-tunes a network) cannot teach it.
    pub fn network_for(self, learner: &str) -> Result<FusedMlp, NeedsNetwork> {
        self.into_network().ok_or_else(|| NeedsNetwork { learner: learner.to_string() })
    }
}

/// A learner that fine-tunes a network was given a set robot.
#[derive(Debug, Clone, thiserror::Error)]
#[error(
    "the `{learner}` learner fine-tunes a network robot, and this is a set robot (`mirl \
     pretrain --recipe distill`): teach a set robot with the `infer` learner, or pre-train a \
     network robot (`mirl pretrain`)"
)]
pub struct NeedsNetwork {
    pub learner: String,
}

/// How the robot acts now: a network robot samples a softmax over its
/// action outputs (the actor's logits for `a2c` and `infer`, H(s, a) /
/// temperature for `tamer`); a set robot takes its most likely action for
/// what the world's task tells it (its descriptor, read as weights), and
/// draws nothing.
#[derive(Debug, Clone)]
pub struct Policy {
    robot: Robot,
    temperature: f32,
    version: u64,
    scratch: Vec<f32>,
    set_scratch: ActScratch,
}

impl Policy {
    /// A policy of `robot` at `temperature` (1 samples the actor as A2C
    /// does; 0 takes the best action; a set robot always takes its best).
    pub fn new(robot: Robot, temperature: f32, version: u64) -> Self {
        Self {
            robot,
            temperature,
            version,
            scratch: Vec::new(),
            set_scratch: ActScratch::default(),
        }
    }

    /// How many updates the learner had when this policy was taken.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// The action in `world`, whose observation is `obs`.
    pub fn act(&mut self, world: &FruitWorld, obs: &[f32], rng: &mut impl Rng) -> usize {
        match &mut self.robot {
            Robot::Network(net) => {
                let (outputs, _) = net.forward(obs);
                act(outputs, self.temperature, rng, &mut self.scratch)
            }
            Robot::Set(robot) => robot.act(world, &world.task().descriptor, &mut self.set_scratch),
        }
    }
}
