//! The messages between the page and the server, and the bounds on them.
//!
//! Every message is one JSON object with a `type`. The page's are parsed
//! strictly (unknown types and fields refused) and checked for range; a
//! message that fails gets an `error` reply and the session goes on, on the
//! same connection (one over [`MAX_MESSAGE_BYTES`] too, unless it is over
//! the transport's limit, [`transport_limit`]: then an error and a close
//! frame, code 1009). The rate limit is the participant's, over all their
//! connections.
//!
//! Times are seconds on the page's clock (`performance.now()` since the
//! page loaded); [`super::clock`] checks them, in one place.

use mirl::learn::stop_estimate::StopEstimate;
use serde::{Deserialize, Serialize};

use super::clock::{MAX_PAGE_TIME, page_time_in_range};
use mirl::study::design::{MAX_SPEED, MIN_SPEED};

/// The largest message the server takes, in bytes (the questionnaire's
/// answers may be larger: [`mirl::study::design::Study::max_answers_bytes`]).
pub const MAX_MESSAGE_BYTES: usize = 1024;

/// The largest answers (or start) message taken in `study`, whose
/// conditions' fruit types are `fruit_types`: a full questionnaire's
/// ([`mirl::study::design::Study::max_answers_bytes`]), and never under the
/// limit of every other message.
pub fn answers_limit(study: &mirl::study::design::Study, fruit_types: &[Vec<String>]) -> usize {
    study.max_answers_bytes(fruit_types).max(MAX_MESSAGE_BYTES)
}

/// The largest message the websocket reads at all: `largest` (what the
/// session takes) and a margin to read a message that is too large and
/// answer it, at least 64 KiB.
pub fn transport_limit(largest: usize) -> usize {
    largest.saturating_add(1024).max(64 * 1024)
}
/// Messages a connection may send per second, sustained.
pub const MESSAGES_PER_SECOND: f64 = 30.0;
/// And in one burst.
pub const MESSAGE_BURST: f64 = 60.0;

/// What the page sends.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(tag = "type", rename_all = "snake_case", deny_unknown_fields)]
pub enum FromPage {
    /// The page opened its connection at `t` on its clock.
    Hello { t: f64 },
    /// Frame `frame`, received at `received`, was drawn at `t`.
    Shown {
        frame: u64,
        t: f64,
        #[serde(default)]
        received: Option<f64>,
    },
    /// The person approved (`value` 1) or disapproved (-1) at `t`.
    Signal { value: i8, t: f64 },
    /// Steps a second from now on.
    Speed { steps_per_second: f64 },
    /// Stop or go on.
    Pause { paused: bool },
    /// The person is done: the session ends and its robot is saved.
    Finish,
    /// The participant agrees (or not) to the study's consent text.
    Consent { agree: bool },
    /// The participant has read the instructions: the robot starts. With
    /// `[study.stated]`, how much they like each fruit type before
    /// teaching (type name -> scale label).
    Start {
        #[serde(default)]
        stated: Option<std::collections::BTreeMap<String, String>>,
    },
    /// The questionnaire's answers, by question id; with `[study.stated]`,
    /// how much they like each fruit type at the end.
    Answers {
        answers: std::collections::BTreeMap<String, String>,
        #[serde(default)]
        stated: Option<std::collections::BTreeMap<String, String>>,
    },
}

impl FromPage {
    /// Parses and checks one message of at most [`MAX_MESSAGE_BYTES`]
    /// (answers: at most `answers_bytes`); the error says what was wrong.
    pub fn parse_within(text: &str, answers_bytes: usize) -> Result<Self, String> {
        let too_large = |limit: usize| {
            format!(
                "that message was {} bytes, over the limit of {limit}: it was dropped, and the \
                 session goes on",
                text.len()
            )
        };
        let largest = answers_bytes.max(MAX_MESSAGE_BYTES);
        if text.len() > largest {
            return Err(too_large(largest));
        }
        let message = Self::parse(text)?;
        let answering = matches!(message, FromPage::Answers { .. } | FromPage::Start { .. });
        if text.len() > MAX_MESSAGE_BYTES && !answering {
            return Err(too_large(MAX_MESSAGE_BYTES));
        }
        Ok(message)
    }

    /// Parses and checks one message; the error says what was wrong.
    pub fn parse(text: &str) -> Result<Self, String> {
        let message: Self = serde_json::from_str(text).map_err(|e| {
            format!(
                "could not read the message ({e}); send one JSON object with a \"type\" of \
                 hello, shown, signal, speed, pause, finish, consent, start or answers"
            )
        })?;
        match &message {
            FromPage::Shown { received: Some(r), .. } if !page_time_in_range(*r) => Err(format!(
                "\"received\" must be seconds on the page's clock, 0 to {MAX_PAGE_TIME:e}, not {r}"
            )),
            FromPage::Hello { t } | FromPage::Shown { t, .. } | FromPage::Signal { t, .. }
                if !page_time_in_range(*t) =>
            {
                Err(format!(
                    "\"t\" must be seconds on the page's clock, 0 to {MAX_PAGE_TIME:e}, not {t}"
                ))
            }
            FromPage::Signal { value, .. } if *value != 1 && *value != -1 => {
                Err(format!("a signal's \"value\" is 1 (approve) or -1 (disapprove), not {value}"))
            }
            FromPage::Speed { steps_per_second: v } if !(MIN_SPEED..=MAX_SPEED).contains(v) => {
                Err(format!(
                    "the speed must be between {MIN_SPEED} and {MAX_SPEED} steps a second, not {v}"
                ))
            }
            _ => Ok(message),
        }
    }
}

/// The stated-preference question as a page shows it.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StatedForm {
    /// The question.
    pub text: String,
    /// The participant's condition's fruit types, in order.
    pub fruit_types: Vec<String>,
    /// A CSS colour per type (the board's).
    pub colours: Vec<String>,
    /// The scale's labels, in order.
    pub labels: Vec<String>,
}

/// What the server sends.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "type", rename_all = "snake_case")]
pub enum ToPage {
    /// Where the participant is in the study, and what to show there
    /// (sent on connecting and at every change of stage).
    Stage {
        stage: mirl::study::design::Stage,
        title: String,
        /// The consent text (stage `consent`).
        consent: Option<String>,
        /// The instructions (stage `instructions`).
        instructions: Option<String>,
        /// The questionnaire (stage `questionnaire`).
        questions: Vec<mirl::study::design::Question>,
        /// How much they like each fruit type, asked at the instructions
        /// and the questionnaire when the study asks it.
        stated: Option<StatedForm>,
        /// The session's time limit, seconds, and what is left of it.
        limit_seconds: Option<f64>,
        remaining_seconds: Option<f64>,
        /// The longest text answer, characters (stage `questionnaire`).
        max_answer_chars: usize,
        /// The largest answers message the server takes, bytes.
        max_answers_bytes: usize,
        /// Whether the session ended at its time limit.
        time_up: bool,
        /// Whether it ended because the robot estimated it had learnt
        /// enough (`study.stop_at_estimate`).
        learnt_enough: bool,
    },
    /// The world's fixed parts, once per connection.
    Welcome {
        participant: String,
        learner: String,
        width: usize,
        height: usize,
        walls: Vec<[u32; 2]>,
        fruit_types: Vec<String>,
        /// A CSS colour per type (the terminal's palette).
        colours: Vec<String>,
        /// Steps a second.
        speed: f64,
        paused: bool,
    },
    /// Something to draw; the page answers `shown` with its id.
    Frame {
        frame: u64,
        episode: u64,
        /// The step's index (none for an episode's first state).
        step: Option<u64>,
        robot: [u32; 2],
        /// `[x, y, type]` of each fruit left.
        fruits: Vec<[u32; 3]>,
        /// The type just picked.
        picked: Option<usize>,
        /// Fruits picked this episode, per type.
        collected: Vec<u64>,
        /// Over the session.
        collected_total: Vec<u64>,
        signals: u64,
        /// Seconds of the time limit left, as the server counts them (none
        /// without a limit); the clock runs while frames come.
        time_left: Option<f64>,
    },
    /// Signal number `signal` is on disk.
    Ack { signal: u64 },
    /// What an `infer` robot believes: per type the chance it is liked and
    /// the mean weight, what it is told this episode, and what it
    /// estimates it would reach if teaching stopped now (none before it
    /// has learnt from a signal, or when it believes nothing is liked).
    Belief {
        liked: Vec<f64>,
        mean: Vec<f64>,
        told: Option<Vec<f32>>,
        estimate: Option<StopEstimate>,
    },
    /// Speed (steps a second) or pause changed (the time limit's clock
    /// stops while paused).
    State { speed: f64, paused: bool, time_left: Option<f64> },
    /// Another page (a second tab, or a reload elsewhere) took over the
    /// session: this one is told, then closed.
    Replaced { message: String },
    /// A line to show the person.
    Notice { text: String },
    /// A message was refused; the session goes on.
    Error { message: String },
    /// The session is over (`time_up`: at its time limit; `learnt_enough`:
    /// at `study.stop_at_estimate`).
    Finished { steps: u64, episodes: u64, signals: u64, time_up: bool, learnt_enough: bool },
}

impl ToPage {
    /// As JSON text.
    pub fn to_text(&self) -> String {
        serde_json::to_string(self).unwrap_or_else(|e| {
            format!("{{\"type\":\"error\",\"message\":\"could not encode a message: {e}\"}}")
        })
    }
}

/// A token bucket: `MESSAGES_PER_SECOND` sustained, `MESSAGE_BURST` at once.
#[derive(Debug, Clone)]
pub struct RateLimit {
    tokens: f64,
    last: f64,
}

impl RateLimit {
    /// A full bucket at time `now` (seconds).
    pub fn new(now: f64) -> Self {
        Self { tokens: MESSAGE_BURST, last: now }
    }

    /// Whether a message at `now` may pass.
    pub fn allow(&mut self, now: f64) -> bool {
        let dt = (now - self.last).max(0.0);
        self.last = now.max(self.last);
        self.tokens = (self.tokens + dt * MESSAGES_PER_SECOND).min(MESSAGE_BURST);
        if self.tokens >= 1.0 {
            self.tokens -= 1.0;
            true
        } else {
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn messages_parse_and_bad_ones_say_why() {
        assert_eq!(
            FromPage::parse(r#"{"type":"signal","value":1,"t":2.5}"#),
            Ok(FromPage::Signal { value: 1, t: 2.5 })
        );
        assert_eq!(FromPage::parse(r#"{"type":"finish"}"#), Ok(FromPage::Finish));
        // A start without stated preferences (a study that asks none, or a
        // page of before issue 28), and one with them.
        assert_eq!(FromPage::parse(r#"{"type":"start"}"#), Ok(FromPage::Start { stated: None }));
        let stated = [("apple".to_string(), "like a lot".to_string())].into_iter().collect();
        assert_eq!(
            FromPage::parse(r#"{"type":"start","stated":{"apple":"like a lot"}}"#),
            Ok(FromPage::Start { stated: Some(stated) })
        );
        for (bad, says) in [
            (r#"{"type":"signal","value":3,"t":1}"#, "\"value\" is 1"),
            (r#"{"type":"signal","value":1,"t":-1}"#, "0 to 1e9"),
            (r#"{"type":"signal","value":1,"t":1e300}"#, "0 to 1e9"),
            (r#"{"type":"shown","frame":1,"t":1e400}"#, "could not read"),
            (r#"{"type":"speed","steps_per_second":50}"#, "between 0.2 and 10"),
            (r#"{"type":"shown","frame":1,"t":2,"received":-3}"#, "\"received\""),
            (r#"{"type":"open","path":"/etc/passwd"}"#, "could not read"),
            (r#"{"type":"signal","value":1,"t":1,"extra":0}"#, "could not read"),
            ("not json", "could not read"),
        ] {
            let e = FromPage::parse(bad).unwrap_err();
            assert!(e.contains(says), "{bad}: {e}");
        }
    }

    #[test]
    fn no_message_makes_the_parser_panic() {
        // Every cut and every byte-flip of valid messages, and some noise.
        let valid = [
            r#"{"type":"signal","value":1,"t":2.5}"#,
            r#"{"type":"shown","frame":18446744073709551615,"t":0,"received":1}"#,
            r#"{"type":"answers","answers":{"fun":"4","why":"\u00e9"}}"#,
            r#"{"type":"speed","steps_per_second":2}"#,
        ];
        let mut tried = 0;
        for text in valid {
            let bytes = text.as_bytes();
            for cut in 0..bytes.len() {
                let _ = FromPage::parse(&String::from_utf8_lossy(&bytes[..cut]));
                for flip in [b'"', b'{', b'}', b'0', b'-', b'e', 0xff, b'\\'] {
                    let mut b = bytes.to_vec();
                    b[cut] = flip;
                    let _ = FromPage::parse(&String::from_utf8_lossy(&b));
                    tried += 1;
                }
            }
        }
        for deep in [1, 100, 10_000] {
            let _ = FromPage::parse(&"[".repeat(deep));
        }
        assert!(tried > 500);
    }

    #[test]
    fn the_rate_limit_lets_a_burst_through_then_the_sustained_rate() {
        let mut limit = RateLimit::new(0.0);
        let burst = (0..100).filter(|_| limit.allow(0.0)).count();
        assert_eq!(burst, MESSAGE_BURST as usize);
        // One second later, a second's worth more.
        let more = (0..100).filter(|_| limit.allow(1.0)).count();
        assert_eq!(more, MESSAGES_PER_SECOND as usize);
    }
}
