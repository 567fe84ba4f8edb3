//! A study with people, as `mirl serve --study` runs it: its design (the
//! study file: consent, conditions, questions, stages: [`design`]), a
//! participant's files ([`folder`]), and the study's report ([`report`]: each robot
//! rebuilt from its log and scored by the stated weights, the statistics,
//! and teacher twins fitted to each log).

pub mod design;
pub mod folder;
pub mod report;
