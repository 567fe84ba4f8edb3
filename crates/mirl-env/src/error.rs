//! Every way the world can refuse its input.
//!
//! A configuration, a task, a layout or an action comes from a user (a TOML
//! file, a recorded episode, a key press), so none of them may panic the
//! world: each mistake has a variant of its own whose message names the field
//! at fault and says what to write instead.

use thiserror::Error;

/// What the Fruit-Picking world could not accept.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum EnvError {
    #[error(
        "world.width and world.height must both be at least 1 (got {width} x {height}); \
         set them to the grid size you want, e.g. 8 and 8"
    )]
    EmptyGrid { width: usize, height: usize },

    #[error(
        "world.width x world.height = {cells} cells is more than the {limit} this world supports; \
         use a smaller grid"
    )]
    GridTooLarge { cells: usize, limit: usize },

    #[error("world.fruit_types is empty; list at least one fruit type, e.g. [\"strawberry\"]")]
    NoFruitTypes,

    #[error(
        "world.fruit_types has {count} types, more than the {limit} supported; list fewer types"
    )]
    TooManyFruitTypes { count: usize, limit: usize },

    #[error("world.fruit_types[{index}] is an empty name; give every fruit type a name")]
    EmptyFruitName { index: usize },

    #[error("world.fruit_types lists \"{name}\" twice; every fruit type needs its own name")]
    DuplicateFruitType { name: String },

    #[error(
        "world.fruits_per_type is 0, so every episode would end before it starts; set it to 1 or more"
    )]
    NoFruits,

    #[error(
        "the world needs {fruits} fruits ({types} types x world.fruits_per_type {per_type}) plus a \
         cell for the robot, but has only {free_cells} free cells; lower world.fruits_per_type, \
         remove walls or enlarge the grid"
    )]
    TooManyFruits { fruits: usize, types: usize, per_type: usize, free_cells: usize },

    #[error("world.max_steps is 0; set it to the episode length you want (the paper uses 50)")]
    ZeroMaxSteps,

    #[error(
        "world.capacity is 0, so the basket is full before the first pick; \
         leave it out for no limit or set it to 1 or more"
    )]
    ZeroCapacity,

    #[error("{field} is {value}, not a finite number; write an ordinary number such as -0.1")]
    NonFiniteNumber { field: String, value: f32 },

    #[error(
        "world.walls lists ({x}, {y}) twice (entries {first} and {second}); remove one of them"
    )]
    DuplicateWall { x: u32, y: u32, first: usize, second: usize },

    #[error(
        "{what} has {got} entries but the world has {expected} fruit types; \
         give exactly one entry per fruit type, in the order of world.fruit_types"
    )]
    TaskLength { what: String, expected: usize, got: usize },

    #[error("a task set needs at least one task; give the vectorised env one or more tasks")]
    EmptyTaskSet,

    #[error(
        "the weight range low = {low}, high = {high} is not a range: give finite bounds with \
         low <= high, e.g. low = -1.0, high = 1.0"
    )]
    BadWeightRange { low: f32, high: f32 },

    #[error(
        "{what} at ({x}, {y}) lies outside the {width} x {height} grid; \
         cells run from (0, 0) to ({max_x}, {max_y})",
        max_x = width.saturating_sub(1),
        max_y = height.saturating_sub(1)
    )]
    OutsideGrid { what: String, x: u32, y: u32, width: usize, height: usize },

    #[error("{what} at ({x}, {y}) is on a wall; move it to a free cell")]
    LayoutOnWall { what: String, x: u32, y: u32 },

    #[error(
        "layout: fruit {index} has type {kind}, but the world has only {types} fruit types \
         (0 to {max}); use a type index from world.fruit_types",
        max = types.saturating_sub(1)
    )]
    UnknownFruitType { index: usize, kind: usize, types: usize },

    #[error(
        "layout: fruits {first} and {second} are both on cell ({x}, {y}); \
         a cell holds at most one fruit"
    )]
    TwoFruitsOnCell { first: usize, second: usize, x: u32, y: u32 },

    #[error(
        "action {action} is out of range; the world has {count} actions \
         (0 up, 1 down, 2 left, 3 right, 4 pick)"
    )]
    ActionOutOfRange { action: usize, count: usize },

    #[error(
        "the observation buffer has {got} entries but this world writes {expected}; \
         allocate it with observation_len()"
    )]
    ObservationLength { expected: usize, got: usize },

    #[error("{got} actions were given for {expected} environment copies; give one action per copy")]
    ActionsLength { expected: usize, got: usize },

    #[error("a vectorised env needs at least one copy; set the number of copies to 1 or more")]
    NoCopies,

    #[error("the episode has ended (or never started); call reset before stepping again")]
    NeedsReset,

    #[error("copy {copy}'s episode has ended; reset that copy before stepping again")]
    CopyNeedsReset { copy: usize },

    #[error("there is no copy {copy}: the env has {copies} copies (0 to {last})", last = copies.saturating_sub(1))]
    NoSuchCopy { copy: usize, copies: usize },

    #[error(
        "a saved env state does not fit together ({reason}); it was damaged or made by \
         another version of mirl: make the env afresh"
    )]
    DamagedState { reason: String },

    #[error(
        "the oracle plans exactly over at most {limit} fruits worth picking, and this episode \
         has {fruits}: use fewer fruits (world.fruits_per_type) for studies that report % of \
         oracle"
    )]
    OracleTooManyFruits { fruits: usize, limit: usize },

    #[error(
        "the heuristic planners plan over at most {limit} fruits worth picking, and this \
         episode has {fruits}: use fewer fruits (world.fruits_per_type)"
    )]
    PlannerTooManyFruits { fruits: usize, limit: usize },

    #[error("a planner was given {problem}: give one weight per fruit type")]
    PlannerInput { problem: String },
}
