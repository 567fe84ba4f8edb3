//! A session's times: a frame recorded when it was displayed, a time the
//! log cannot hold refused, the counts on screen the log's.

use std::time::Duration;

use mirl::Learner;
use mirl::session::log::{FeedbackLog, Record};
use mirl::session::{LiveSession, SessionError, Shown};

use super::*;

#[test]
fn a_frame_is_recorded_when_it_was_displayed_not_when_it_was_computed() {
    let dir = tempdir("displayed");
    let config = config();
    let model = model(&dir, &config, 1);
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO)).unwrap();
    // Nothing computed yet: nothing to record as displayed.
    assert!(!session.displayed(0.1).unwrap());
    let mut t = 0.0;
    let mut frames = Vec::new();
    for i in 0..120u64 {
        t += 0.5;
        let frame = session.prepare().unwrap();
        // Asked again before it is shown (a page that reconnects): the same frame.
        assert_eq!(session.prepare().unwrap(), frame);
        // A press that reaches the server between computing and drawing
        // (it was about the frame before) is logged before this frame.
        if i % 5 == 0 {
            session.signal(1.0, t + 0.05).unwrap();
        }
        // The page drew it 0.2 s after it was computed.
        assert!(session.displayed(t + 0.2).unwrap());
        frames.push((frame, t + 0.2));
        session.poll().unwrap();
    }
    // The last frame is computed, never shown: the end records it.
    session.prepare().unwrap();
    let finished = session.finish(t + 1.0).unwrap();
    let log = FeedbackLog::load(&finished.log).unwrap();
    let mut shown = log.records.iter().filter_map(|r| match r {
        Record::Episode { index, time, .. } => Some((Shown::Episode { index: *index }, *time)),
        Record::Step { index, action, time, picked } => Some((
            Shown::Step {
                index: *index,
                action: usize::from(*action),
                picked: *picked,
                done: false,
            },
            *time,
        )),
        _ => None,
    });
    for (i, (frame, when)) in frames.iter().enumerate() {
        let (logged, time) = shown.next().unwrap();
        // Steps are logged at the time they were displayed.
        assert_eq!(time, *when, "frame {i}");
        match (frame, logged) {
            (
                Shown::Step { index, action, picked, .. },
                Shown::Step { index: j, action: a, picked: p, .. },
            ) => {
                assert_eq!((*index, *action, *picked), (j, a, p));
            }
            (a, b) => assert_eq!(*a, b),
        }
    }
    // The frame never shown is there too, at the end's time.
    assert_eq!(shown.next().map(|(_, time)| time), Some(t + 1.0));
    let times: Vec<f64> = log.records.iter().filter_map(Record::time).collect();
    assert!(times.windows(2).all(|w| w[0] <= w[1]), "the log is in time order");
    // And it replays to the session's checkpoint, bit for bit.
    let (bytes, _) = replayed_bytes(&finished.log, &model, None);
    assert!(bytes == std::fs::read(&finished.checkpoint).unwrap());
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn a_time_a_log_cannot_hold_is_refused_and_the_log_still_reads() {
    // Issue 24: a page's time of 1.7e308 (twice) pushed the log's times
    // past the largest float, written as null: the log did not replay.
    let dir = tempdir("bad-time");
    let model = model(&dir, &config(), 1);
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO)).unwrap();
    let t = teach(&mut session, 0.0, 20, None);
    for bad in [f64::NAN, f64::INFINITY, 1.7e308, 2e9] {
        let e = session.signal(1.0, bad).unwrap_err();
        assert!(matches!(e, SessionError::BadTime(_)), "{bad}: {e}");
    }
    session.signal(1.0, t + 0.1).unwrap();
    let finished = session.finish(t + 0.2).unwrap();
    let log = FeedbackLog::load(&finished.log).unwrap();
    assert!(log.records.iter().filter_map(|r| r.time()).all(f64::is_finite));
    std::fs::remove_dir_all(dir).ok();
}

#[test]
fn the_counts_on_screen_are_the_logs_once_the_frame_is_displayed() {
    // What `mirl serve` draws beside a frame before it is recorded: the
    // frame's own step and pick counted, a new episode's picks at zero.
    let dir = tempdir("on-screen");
    let model = model(&dir, &config(), 1);
    let mut session =
        LiveSession::start(options(&dir, Learner::A2C, model.clone(), Duration::ZERO)).unwrap();
    let (mut t, mut episodes, mut picks) = (0.0, 0, 0);
    for _ in 0..300 {
        let shown = session.prepare().unwrap();
        let on_screen = session.stats_on_screen();
        match shown {
            Shown::Episode { .. } => episodes += 1,
            Shown::Step { picked: Some(_), .. } => picks += 1,
            Shown::Step { .. } => {}
        }
        t += 0.25;
        session.displayed(t).unwrap();
        assert_eq!(session.stats(), &on_screen);
    }
    assert!(episodes >= 2 && picks >= 1, "{episodes} episodes, {picks} picks");
    session.finish(t).unwrap();
    std::fs::remove_dir_all(dir).ok();
}
