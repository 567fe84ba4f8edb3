//! A robot for any preference that reads the world as entities
//! ([`mirl_env::entities`]) through a set network ([`SetNet`]), and the
//! file it lives in.
//!
//! Its input grows with neither the world nor the number of fruit types,
//! so one robot acts in any world: the file says which worlds it was
//! trained on ([`TrainedOn`]), and a world outside them is served
//! zero-shot, which `mirl eval` says. The file is a safetensors checkpoint
//! of its own format (`mirl-set-robot`), written atomically like the
//! network robots' ([`crate::robot::checkpoint`]), with the network's sizes, the
//! walls view, the recipe that made it and the config it was made from.

use std::collections::HashMap;
use std::path::Path;

use mirl_env::entities::{EPISODE_FEATURES, Entities, EntityView};
use mirl_env::{FruitWorld, WorldConfig};
use serde::{Deserialize, Serialize};

use crate::nn::Tensor;
use crate::nn::sets::{SetCache, SetHead, SetNet, SetShape};
use crate::robot::checkpoint::{
    CheckpointError, check_format, meta_field, parse_field, read_raw, serialize, write_atomically,
};
use crate::robot::policy::greedy_action;

/// The file format's name.
pub const FORMAT_NAME: &str = crate::robot::checkpoint::SET_ROBOT_FORMAT;
/// The version this build writes and reads.
pub const FORMAT_VERSION: u32 = 1;
/// The widest layer a robot's file may ask for (as `[distill]` allows):
/// a file's sizes are checked before anything is allocated for them.
const MAX_WIDTH: usize = 4096;
/// The most layers each of φ, ρ and ψ may have in a robot's file.
const MAX_LAYERS: usize = 8;

/// The worlds a robot was trained on: each number's range over them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct TrainedOn {
    /// Columns.
    pub width: (usize, usize),
    /// Rows.
    pub height: (usize, usize),
    /// Fruit types.
    pub types: (usize, usize),
    /// Fruits of each type.
    pub fruits_per_type: (usize, usize),
    /// Steps an episode.
    pub max_steps: (u32, u32),
    /// Whether some had walls.
    pub walls: bool,
}

impl TrainedOn {
    /// One world.
    pub fn world(world: &WorldConfig) -> Self {
        let k = world.fruit_type_count();
        Self {
            width: (world.width, world.width),
            height: (world.height, world.height),
            types: (k, k),
            fruits_per_type: (world.fruits_per_type, world.fruits_per_type),
            max_steps: (world.max_steps, world.max_steps),
            walls: !world.walls.is_empty(),
        }
    }

    /// What of `world` lies outside these worlds (empty: it is one of
    /// them, by every number).
    pub fn outside(&self, world: &WorldConfig) -> Vec<String> {
        fn check<T: PartialOrd + std::fmt::Display>(
            out: &mut Vec<String>,
            what: &str,
            value: T,
            (low, high): (T, T),
        ) {
            if value < low || value > high {
                out.push(format!("{what} {value} (trained on {low} to {high})"));
            }
        }
        let mut out = Vec::new();
        check(&mut out, "width", world.width, self.width);
        check(&mut out, "height", world.height, self.height);
        check(&mut out, "fruit types", world.fruit_type_count(), self.types);
        check(&mut out, "fruits per type", world.fruits_per_type, self.fruits_per_type);
        check(&mut out, "steps", world.max_steps, self.max_steps);
        if !world.walls.is_empty() && !self.walls {
            out.push("walls (trained on none)".into());
        }
        out
    }
}

/// A set robot: its network, how it reads the world, and where it came from.
#[derive(Debug, Clone)]
pub struct SetRobot {
    /// The network.
    pub net: SetNet,
    /// The walls view it reads.
    pub view: EntityView,
    /// The worlds it was trained on.
    pub trained_on: TrainedOn,
    /// The recipe that made it (`distill`).
    pub recipe: String,
    /// The recipe's seed.
    pub seed: u64,
    /// The labelled states (distillation) or environment steps it learned from.
    pub experience: u64,
    /// The config it was made from, as TOML (a personalised robot's: the
    /// session's).
    pub config_toml: String,
    /// What it is to be told the person wants, one weight per type, when it
    /// was personalised (`teach-infer`: the posterior mean); none for a
    /// robot as pre-trained.
    pub preference: Option<Vec<f32>>,
    /// How it acts: alone (none), or proposing fruits to a rollout
    /// ([`Self::act_rolling_out`]). A choice of whoever runs it (`mirl eval
    /// --rollout`), not part of the robot: its file does not keep it.
    pub rollout: Option<Rollout>,
}

/// A rollout's settings: the robot's `top` best-scored fruits are the
/// candidates, and each is valued by picking it first and going on
/// greedily (`width` 0) or by the beam search of `width`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Rollout {
    /// Candidates a step.
    pub top: usize,
    /// The base policy: 0 greedy, else a beam of this width.
    pub width: usize,
}

/// What acting keeps between steps.
#[derive(Debug, Clone, Default)]
pub struct ActScratch {
    entities: Entities,
    context: Vec<f32>,
    cache: SetCache,
}

impl SetRobot {
    /// The action it takes in `world` now, told the person wants `told`
    /// (one weight per type): its most likely one, or with [`Self::rollout`]
    /// the rollout's choice among its best.
    pub fn act(&self, world: &FruitWorld, told: &[f32], scratch: &mut ActScratch) -> usize {
        if let Some(Rollout { top, width }) = self.rollout {
            // Where the search cannot plan (more than the planners' most
            // fruits worth picking), the robot acts alone.
            if let Ok(action) = self.act_rolling_out(world, told, top, width, scratch) {
                return action;
            }
        }
        self.view.encode(world, told, &mut scratch.entities);
        self.choose(&scratch.entities, &mut scratch.context, &mut scratch.cache)
    }

    /// The most likely action for the state `entities` describes
    /// (`context` and `cache` are reused buffers).
    pub fn choose(
        &self,
        entities: &Entities,
        context: &mut Vec<f32>,
        cache: &mut SetCache,
    ) -> usize {
        let outputs = self.scores(entities, context, cache);
        action_of(&self.net, entities, greedy_action(&outputs))
    }

    /// The network's outputs for the state `entities` describes: a score
    /// per fruit then doing nothing (or per action, for an action head).
    fn scores(
        &self,
        entities: &Entities,
        context: &mut Vec<f32>,
        cache: &mut SetCache,
    ) -> Vec<f32> {
        fill_context(entities, context);
        self.net.forward(&entities.fruits, context, cache).0
    }

    /// The action it takes in `world` now, told `told`, looking ahead: of
    /// the `top` fruits it scores highest, it goes for the one whose plan of
    /// picking it first and then going on greedily (`width` 0) or by the
    /// beam search of `width` is worth the most under `told`
    /// ([`mirl_env::planner::rollout_target`]). Where it would go
    /// for no fruit, or none of its candidates is worth a pick, it acts as
    /// [`Self::act`] does; so does a robot whose network chooses actions,
    /// not fruits.
    pub fn act_rolling_out(
        &self,
        world: &FruitWorld,
        told: &[f32],
        top: usize,
        width: usize,
        scratch: &mut ActScratch,
    ) -> Result<usize, mirl_env::EnvError> {
        let entities = &mut scratch.entities;
        self.view.encode(world, told, entities);
        let outputs = self.scores(entities, &mut scratch.context, &mut scratch.cache);
        let choice = greedy_action(&outputs);
        let n = entities.moves.len();
        if !matches!(self.net.shape().head, SetHead::Targets { .. }) || choice >= n {
            return Ok(action_of(&self.net, entities, choice));
        }
        let mut ranked: Vec<usize> = (0..n).collect();
        ranked.sort_by(|&a, &b| outputs[b].total_cmp(&outputs[a]).then(a.cmp(&b)));
        ranked.truncate(top.max(1));
        let target = mirl_env::planner::rollout_target(world, told, &ranked, width)?;
        Ok(entities.moves[target.unwrap_or(choice)])
    }

    /// Writes it to `path`, atomically.
    pub fn save(&self, path: &Path) -> Result<(), CheckpointError> {
        write_atomically(path, &self.to_bytes(path)?)
    }

    /// The bytes [`Self::save`] writes (the same robot, the same bytes).
    pub fn to_bytes(&self, path: &Path) -> Result<Vec<u8>, CheckpointError> {
        let mut info = HashMap::from([
            ("format".to_string(), FORMAT_NAME.to_string()),
            ("format_version".to_string(), FORMAT_VERSION.to_string()),
            ("mirl_version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
            ("recipe".to_string(), self.recipe.clone()),
            ("seed".to_string(), self.seed.to_string()),
            ("experience".to_string(), self.experience.to_string()),
            ("shape".to_string(), json(self.net.shape())),
            ("wall_radius".to_string(), self.view.wall_radius.to_string()),
            ("trained_on".to_string(), json(&self.trained_on)),
            ("config".to_string(), self.config_toml.clone()),
        ]);
        if self.view.neighbours {
            info.insert("neighbours".to_string(), "true".to_string());
        }
        if let Some(preference) = &self.preference {
            info.insert("preference".to_string(), json(preference));
        }
        let params = Tensor {
            name: "params".into(),
            shape: vec![self.net.params.len()],
            data: self.net.params.clone(),
        };
        serialize(path, &[params], info)
    }

    /// Reads a robot [`Self::save`] wrote, checking its format, version and
    /// sizes against what this build reads.
    pub fn load(path: &Path) -> Result<Self, CheckpointError> {
        let (info, tensors) = read_raw(path)?;
        check_format(path, &info, FORMAT_NAME, FORMAT_VERSION)?;
        let from_json = |key: &'static str| -> Result<serde_json::Value, CheckpointError> {
            let text = meta_field(path, &info, key)?;
            serde_json::from_str(text).map_err(|e| CheckpointError::Metadata {
                path: path.to_path_buf(),
                key,
                problem: format!("{text:?} is not JSON ({e})"),
            })
        };
        let bad = |key: &'static str, e: serde_json::Error| CheckpointError::Metadata {
            path: path.to_path_buf(),
            key,
            problem: e.to_string(),
        };
        let shape: SetShape =
            serde_json::from_value(from_json("shape")?).map_err(|e| bad("shape", e))?;
        let trained_on: TrainedOn =
            serde_json::from_value(from_json("trained_on")?).map_err(|e| bad("trained_on", e))?;
        let view = EntityView {
            wall_radius: parse_field(path, &info, "wall_radius")?,
            // Optional: files from before neighbour features have none.
            neighbours: match info.get("neighbours").map(String::as_str) {
                None | Some("false") => false,
                Some("true") => true,
                Some(other) => {
                    return Err(CheckpointError::Metadata {
                        path: path.to_path_buf(),
                        key: "neighbours",
                        problem: format!("{other:?}, not true or false"),
                    });
                }
            },
        };
        let mismatch = |what, found: usize, expected: usize| CheckpointError::Mismatch {
            path: path.to_path_buf(),
            what,
            found: found.to_string(),
            expected: format!("{expected} (this mirl reads the world so; train it again)"),
        };
        if shape.entity != view.fruit_features() {
            return Err(mismatch("the numbers per fruit", shape.entity, view.fruit_features()));
        }
        let context = view.wall_cells() + EPISODE_FEATURES;
        if shape.context != context {
            return Err(mismatch("the context's numbers", shape.context, context));
        }
        if shape.actions != mirl_env::Action::COUNT {
            return Err(mismatch("the actions", shape.actions, mirl_env::Action::COUNT));
        }
        let psi = match &shape.head {
            SetHead::Actions => &[][..],
            SetHead::Targets { psi } => psi.as_slice(),
        };
        let widths = [shape.phi.as_slice(), shape.rho.as_slice(), psi];
        if shape.phi.is_empty()
            || widths
                .iter()
                .any(|w| w.len() > MAX_LAYERS || w.iter().any(|&v| v == 0 || v > MAX_WIDTH))
        {
            return Err(CheckpointError::Metadata {
                path: path.to_path_buf(),
                key: "shape",
                problem: format!(
                    "layer widths {:?} / {:?} / {psi:?} are not a network mirl makes (1 to \
                     {MAX_WIDTH} a layer, at most {MAX_LAYERS} layers a part)",
                    shape.phi, shape.rho
                ),
            });
        }
        let mut net = SetNet::new(shape, 0);
        let params = match tensors.as_slice() {
            [t] if t.name == "params" && t.data.len() == net.params.len() => &t.data,
            _ => {
                return Err(CheckpointError::Tensors {
                    path: path.to_path_buf(),
                    problem: format!(
                        "expected one tensor `params` of {} numbers for its shape",
                        net.params.len()
                    ),
                });
            }
        };
        if let Some(i) = params.iter().position(|v| !v.is_finite()) {
            return Err(CheckpointError::Tensors {
                path: path.to_path_buf(),
                problem: format!("parameter {i} is {}, not a finite number", params[i]),
            });
        }
        net.params.copy_from_slice(params);
        Ok(Self {
            net,
            view,
            trained_on,
            recipe: meta_field(path, &info, "recipe")?.to_string(),
            seed: parse_field(path, &info, "seed")?,
            experience: parse_field(path, &info, "experience")?,
            config_toml: meta_field(path, &info, "config")?.to_string(),
            rollout: None,
            preference: match info.get("preference") {
                None => None,
                Some(_) => Some(
                    serde_json::from_value(from_json("preference")?)
                        .map_err(|e| bad("preference", e))?,
                ),
            },
        })
    }
}

/// A value as the metadata's JSON.
fn json<T: Serialize>(value: &T) -> String {
    serde_json::to_string(value).unwrap_or_default()
}

/// The action that output `choice` of `net` stands for in `entities`'
/// state: the action itself, or a step toward the fruit of that index
/// (none past the fruits: doing nothing).
pub(crate) fn action_of(net: &SetNet, entities: &Entities, choice: usize) -> usize {
    match net.shape().head {
        SetHead::Actions => choice,
        SetHead::Targets { .. } => entities.moves.get(choice).copied().unwrap_or(entities.idle),
    }
}

/// The network's context for the state `entities` describes: the walls
/// view, then the episode's numbers.
pub(crate) fn fill_context(entities: &Entities, context: &mut Vec<f32>) {
    context.clear();
    context.extend_from_slice(&entities.walls);
    context.extend_from_slice(&entities.episode);
}
