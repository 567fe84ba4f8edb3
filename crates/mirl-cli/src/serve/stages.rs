//! The study's stage machine: which page message a participant's stage
//! takes, what a participant reads when one is out of turn, and where each
//! stage leads. Pure, so it is tested on its own; the participant's
//! thread ([`super::participant`]) acts on it.

use super::protocol::FromPage;
use mirl::study::design::Stage;

/// Whether `message` may be acted on at `stage` (`teaching`: the
/// session is running); else what the participant reads (no internal
/// names: it is shown on their page).
pub fn admits(stage: Stage, teaching: bool, message: &FromPage) -> Result<(), &'static str> {
    let ok = match (message, stage) {
        (FromPage::Hello { .. }, _) => true,
        (FromPage::Consent { .. }, Stage::Consent)
        | (FromPage::Start { .. }, Stage::Instructions)
        | (FromPage::Answers { .. }, Stage::Questionnaire) => true,
        (FromPage::Consent { .. } | FromPage::Start { .. } | FromPage::Answers { .. }, _) => false,
        (_, Stage::Session) => teaching,
        _ => false,
    };
    if ok { Ok(()) } else { Err(out_of_turn(stage)) }
}

/// What a participant at `stage` reads when they try what it does not take.
pub fn out_of_turn(stage: Stage) -> &'static str {
    match stage {
        Stage::Consent => "Please read and answer the consent form first.",
        Stage::Instructions => "The robot starts when you press Start.",
        Stage::Session => "That is not possible while you teach the robot.",
        Stage::Questionnaire => "The teaching is over: please answer the questions.",
        Stage::Done => "The study is over: thank you. You can close this page.",
    }
}

/// The stage after `stage` (`in_study`: with a questionnaire at the end;
/// without a study a session ends at done).
pub fn after(stage: Stage, in_study: bool) -> Stage {
    match stage {
        Stage::Consent => Stage::Instructions,
        Stage::Instructions => Stage::Session,
        Stage::Session if in_study => Stage::Questionnaire,
        Stage::Session | Stage::Questionnaire | Stage::Done => Stage::Done,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAGES: [Stage; 5] =
        [Stage::Consent, Stage::Instructions, Stage::Session, Stage::Questionnaire, Stage::Done];

    fn messages() -> Vec<FromPage> {
        vec![
            FromPage::Hello { t: 0.0 },
            FromPage::Consent { agree: true },
            FromPage::Start { stated: None },
            FromPage::Answers { answers: Default::default(), stated: None },
            FromPage::Signal { value: 1, t: 0.0 },
            FromPage::Shown { frame: 1, t: 0.0, received: None },
            FromPage::Pause { paused: true },
            FromPage::Speed { steps_per_second: 2.0 },
            FromPage::Finish,
        ]
    }

    #[test]
    fn each_stage_takes_its_own_messages_and_refuses_the_rest_in_plain_words() {
        for stage in STAGES {
            for teaching in [false, true] {
                for (i, m) in messages().iter().enumerate() {
                    // By the list above: hello anywhere; consent, start and
                    // answers at their own stage; the five teaching messages
                    // only in a running session.
                    let expected = i == 0
                        || (i == 1 && stage == Stage::Consent)
                        || (i == 2 && stage == Stage::Instructions)
                        || (i == 3 && stage == Stage::Questionnaire)
                        || (i >= 4 && stage == Stage::Session && teaching);
                    let got = admits(stage, teaching, m);
                    assert_eq!(got.is_ok(), expected, "{m:?} at {stage:?}, teaching {teaching}");
                    if let Err(words) = got {
                        assert_eq!(words, out_of_turn(stage));
                        assert!(!words.contains("Consent)") && !words.contains("Stage"), "{words}");
                    }
                }
            }
        }
        // Before consent nothing teaches; a signal gets the consent words.
        let e = admits(Stage::Consent, false, &FromPage::Signal { value: 1, t: 0.0 }).unwrap_err();
        assert!(e.contains("consent form first"), "{e}");
    }

    #[test]
    fn a_study_walks_consent_to_done_and_a_plain_session_ends_at_done() {
        let mut stage = Stage::Consent;
        let mut walked = vec![stage];
        while stage != Stage::Done {
            stage = after(stage, true);
            walked.push(stage);
        }
        assert_eq!(walked, STAGES);
        assert_eq!(after(Stage::Session, false), Stage::Done);
        assert_eq!(after(Stage::Done, true), Stage::Done);
    }
}
