//! A toy person model, the whole of it: approves every pick of the first
//! type and disapproves every other pick, half a second after the step
//! appeared, and says nothing of moves (their weights and faults aside:
//! a person who is not the learner's model). `MODEL` is what registering
//! it takes (`MODEL.register()`).

use mirl::people::person::{Person, PersonModel, Signal};
use mirl::people::teacher::Transition;

pub const MODEL: PersonModel = PersonModel {
    name: "likes-the-first",
    about: "approves picks of the first type, disapproves the others, 0.5 s late",
    build: |seed| Ok(Box::new(LikesTheFirst { step_seconds: seed.faults.step_seconds })),
};

pub struct LikesTheFirst {
    pub step_seconds: f64,
}

impl Person for LikesTheFirst {
    fn watch(&mut self, index: u64, step: &Transition) -> Option<Signal> {
        let kind = step.picked?;
        let value = if kind == 0 { 1.0 } else { -1.0 };
        Some(Signal { value, time: index as f64 * self.step_seconds + 0.5, about_step: index })
    }
}
