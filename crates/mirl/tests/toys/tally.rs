//! A toy learner, the whole of it: it keeps the pre-trained robot and a
//! tally of the credit each step got, one update per signal that credited
//! any step and one per step let go with credit. `ENTRY` is what
//! registering it takes (`mirl::session::rules::register(tally::ENTRY)`).

use mirl::learn::rollout::HeldStep;
use mirl::people::credit::Credit;
use mirl::robot::{Robot, RobotRef};
use mirl::session::rules::{IsFinal, Rule, RuleEntry, ShownSteps, let_go_final};

pub const ENTRY: RuleEntry = RuleEntry {
    name: "tally",
    about: "keeps the robot; tallies the credit each step got",
    build: |seed| Ok(Box::new(Tally { robot: seed.robot, credited: 0.0, released: 0 })),
};

struct Tally {
    robot: Robot,
    credited: f64,
    released: u64,
}

impl Rule for Tally {
    fn stepped(&mut self, _: u64, _: &mut HeldStep, _: &[f32], _: bool) -> u64 {
        0
    }

    fn signal(&mut self, value: f32, credits: &[Credit], shown: &mut ShownSteps) -> u64 {
        let first = shown.front().map_or(0, |s| s.index);
        for c in credits {
            if let Some(s) = shown.get_mut((c.step - first) as usize) {
                s.credited += f64::from(value) * c.weight;
            }
        }
        u64::from(!credits.is_empty())
    }

    fn release(&mut self, shown: &mut ShownSteps, is_final: IsFinal, _steps: u64) -> u64 {
        let_go_final(shown, is_final, |s| {
            if s.credited == 0.0 {
                return 0;
            }
            self.credited += s.credited;
            self.released += 1;
            1
        })
    }

    fn robot(&self) -> RobotRef<'_> {
        self.robot.as_ref()
    }
}
