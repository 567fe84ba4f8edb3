//! The three training phases of MIRL, by name (what each does is
//! `experiment::phase`; the name is below it so every layer can say it).

use serde::Serialize;

/// A training phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Multi-task pre-training.
    Pretrain,
    /// Personalisation of the pre-trained robot from the teacher's feedback.
    Finetune,
    /// The same personalisation from a random network.
    Baseline,
}

impl Phase {
    /// Its name in files and messages.
    pub fn name(self) -> &'static str {
        match self {
            Phase::Pretrain => "pretrain",
            Phase::Finetune => "finetune",
            Phase::Baseline => "baseline",
        }
    }
}
