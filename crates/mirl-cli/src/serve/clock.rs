//! The two clocks of a participant's session: their page's (its times
//! held to the server's, so no page can put a time in the log that the
//! log cannot hold) and the time limit's (the server's, counting teaching
//! only). The page's times are checked here and nowhere else: their range
//! when a message is read ([`page_time_in_range`]), then against the
//! server's clock and the log's order ([`PageClock::session_time`]).
//!
//! Times are seconds on the page's clock (`performance.now()` since the
//! page loaded): the server maps them onto the session's timeline, so
//! credit goes by when the person saw a step and when they pressed, not by
//! when the messages arrived. The page's clock is held to the server's: the
//! first time a connection sends anchors it, and a later time more than
//! [`PAGE_CLOCK_TOLERANCE`] ahead of the server's clock since then (or
//! before the anchor by as much) is refused with an error and not logged.
//! The anchoring message may have been slow on its way, so the page's clock
//! may be found ahead of the anchor's reckoning: by up to [`MAX_PAGE_LEAD`]
//! in all, each time by at most the tolerance beyond the lead found so far.
//! A time before the last one logged is refused when it is more than
//! [`OUT_OF_ORDER_TOLERANCE`] earlier; within it (a key press handled just
//! after a frame was reported drawn) it is logged at the last time, so the
//! log's times never go back.

use std::time::Instant;

/// The largest page time taken, seconds (a page open for 31 years).
pub const MAX_PAGE_TIME: f64 = 1e9;
/// How far a page's clock may run ahead of the server's, or before its
/// anchor, seconds (the network's delay on the anchoring message, and
/// some).
pub const PAGE_CLOCK_TOLERANCE: f64 = 2.0;
/// How far ahead of the anchor's reckoning a page's clock may be found in
/// all, seconds (a first message up to this late on a slow network).
pub const MAX_PAGE_LEAD: f64 = 10.0;
/// How far before the last logged time a page time is still logged (at
/// the last time), seconds.
pub const OUT_OF_ORDER_TOLERANCE: f64 = 0.5;

/// Whether `t` can be a time on a page's clock at all: finite, 0 to
/// [`MAX_PAGE_TIME`] (a message's fields are refused otherwise).
pub fn page_time_in_range(t: f64) -> bool {
    t.is_finite() && (0.0..=MAX_PAGE_TIME).contains(&t)
}

/// A page's clock on one connection, mapped onto the session's timeline.
#[derive(Debug, Clone)]
pub struct PageClock {
    /// The session's time (the front end's clock) the page time
    /// `anchor.0` maps to.
    base: f64,
    /// The first page time the page sent, and when it arrived: the page's
    /// clock is held to the server's from there.
    anchor: Option<(f64, Instant)>,
    /// The latest page time the page sent, and when it arrived: where the
    /// page's clock stood when its connection ended.
    last_heard: Option<(f64, Instant)>,
    /// How far ahead of the anchor's reckoning the page's clock has been
    /// found (the anchoring message's delay on the network), seconds.
    lead: f64,
}

impl PageClock {
    /// A page whose first time will map to session time `base`.
    pub fn new(base: f64) -> Self {
        Self { base, anchor: None, last_heard: None, lead: 0.0 }
    }

    /// The session time of the page's clock now, from the last time it sent.
    pub fn now(&self) -> Option<f64> {
        let (t, at) = self.last_heard?;
        let zero = self.anchor.map_or(t, |a| a.0);
        Some(self.base + (t - zero).max(0.0) + at.elapsed().as_secs_f64())
    }

    /// Page time `t` held to the server's clock: anchors the connection on
    /// its first time; refused ahead of the server's clock since then by
    /// more than [`PAGE_CLOCK_TOLERANCE`] beyond the lead found so far (at
    /// most [`MAX_PAGE_LEAD`] in all), or before the anchor by more than
    /// the tolerance. The session's time for it, unchecked against the log.
    pub fn held(&mut self, t: f64) -> Result<f64, String> {
        let (zero, at) = *self.anchor.get_or_insert((t, Instant::now()));
        // How far the page's clock is ahead of the anchor's reckoning.
        let ahead = t - (zero + at.elapsed().as_secs_f64());
        if ahead > self.lead + PAGE_CLOCK_TOLERANCE || ahead > MAX_PAGE_LEAD {
            let server = t - ahead + self.lead;
            return Err(format!(
                "a time of {t:.3} s on the page's clock is {:.1} s ahead of the server's clock \
                 for this page ({server:.3} s): it was not recorded",
                t - server
            ));
        }
        if t < zero - PAGE_CLOCK_TOLERANCE {
            return Err(format!(
                "a time of {t:.3} s on the page's clock is before this page's first time \
                 ({zero:.3} s): it was not recorded"
            ));
        }
        self.lead = self.lead.max(ahead).min(MAX_PAGE_LEAD);
        self.last_heard = Some((t, Instant::now()));
        Ok(self.base + (t - zero).max(0.0))
    }

    /// The session's time for page time `t`, [`held`](Self::held) to the
    /// server's clock and to the log's order: refused when it comes more
    /// than [`OUT_OF_ORDER_TOLERANCE`] before `last_logged`, the last time
    /// the log holds (within it the session logs it at that time).
    pub fn session_time(&mut self, t: f64, last_logged: f64) -> Result<f64, String> {
        let time = self.held(t)?;
        if time < last_logged - OUT_OF_ORDER_TOLERANCE {
            return Err(format!(
                "a time of {t:.3} s on the page's clock comes {:.3} s before the last one \
                 recorded: times go forward, so it was not recorded",
                last_logged - time
            ));
        }
        Ok(time)
    }
}

/// The time limit's clock: seconds of teaching, running only while the
/// robot is on a page and not paused. The server's clock, so no page's
/// time can move it; the page is told what is left and shows it.
#[derive(Debug, Clone, Copy)]
pub struct Stopwatch {
    /// Seconds counted up to `since`.
    counted: f64,
    /// When it last started, while running.
    since: Option<Instant>,
}

impl Stopwatch {
    pub fn new(counted: f64) -> Self {
        Self { counted, since: None }
    }

    pub fn seconds(&self) -> f64 {
        self.counted + self.since.map_or(0.0, |t| t.elapsed().as_secs_f64())
    }

    /// Starts or stops it.
    pub fn run(&mut self, running: bool) {
        match (running, self.since) {
            (true, None) => self.since = Some(Instant::now()),
            (false, Some(t)) => {
                self.counted += t.elapsed().as_secs_f64();
                self.since = None;
            }
            _ => {}
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_page_time_out_of_the_logs_order_is_refused_past_the_tolerance_only() {
        let mut c = PageClock::new(50.0);
        // Page time 100 anchors at session time 50.
        assert_eq!(c.session_time(100.0, 0.0), Ok(50.0));
        // 0.3 s before the last logged time: within the tolerance.
        assert_eq!(c.session_time(100.0, 50.3), Ok(50.0));
        // 0.6 s before it: refused, saying by how much.
        let late = c.session_time(100.0, 50.6).unwrap_err();
        assert!(late.contains("comes 0.600 s before the last one recorded"), "{late}");
        // The range a message may carry at all.
        assert!(page_time_in_range(0.0) && page_time_in_range(MAX_PAGE_TIME));
        assert!(!page_time_in_range(-0.001) && !page_time_in_range(f64::NAN));
        assert!(!page_time_in_range(MAX_PAGE_TIME * 2.0));
    }
    use std::time::Duration;

    #[test]
    fn a_page_time_is_held_to_the_servers_clock_from_its_first() {
        let mut c = PageClock::new(50.0);
        // The first time anchors: page time 100 is session time 50.
        assert_eq!(c.held(100.0), Ok(50.0));
        // Within the tolerance ahead (the server's clock has hardly moved).
        assert!((c.held(101.5).unwrap() - 51.5).abs() < 1e-12);
        // 1.5 s ahead is the page's lead now; more than the tolerance past it is refused.
        let ahead = c.held(101.5 + PAGE_CLOCK_TOLERANCE + 0.5).unwrap_err();
        assert!(ahead.contains("ahead of the server's clock"), "{ahead}");
        assert!(c.held(1e9).is_err());
        // Before the anchor: a little is taken (at the anchor), more is not.
        assert_eq!(c.held(99.0), Ok(50.0));
        let before = c.held(100.0 - PAGE_CLOCK_TOLERANCE - 0.5).unwrap_err();
        assert!(before.contains("before this page's first time"), "{before}");
        // What was refused did not move where the page's clock stands.
        assert_eq!(c.last_heard.map(|h| h.0), Some(99.0));
    }

    #[test]
    fn a_late_first_message_lets_the_page_lead_but_only_so_far() {
        // The anchoring message took 5 s on the way: the page's clock is
        // found 1.5 s ahead, then 3 s, then 4.5 s (each within the
        // tolerance of the last), and is held there.
        let mut c = PageClock::new(0.0);
        assert_eq!(c.held(100.0), Ok(0.0));
        for t in [101.5, 103.0, 104.5] {
            assert!(c.held(t).is_ok(), "{t}");
        }
        assert!(c.held(104.5 + PAGE_CLOCK_TOLERANCE + 0.5).is_err(), "a jump past the tolerance");
        // Ratcheting by the tolerance each time stops at MAX_PAGE_LEAD.
        let mut t = 104.5;
        let mut taken = Vec::new();
        for _ in 0..20 {
            t += PAGE_CLOCK_TOLERANCE * 0.9;
            if c.held(t).is_ok() {
                taken.push(t);
            }
        }
        let furthest = taken.last().copied().unwrap_or(104.5);
        assert!(furthest <= 100.0 + MAX_PAGE_LEAD + 0.5, "{furthest}");
        assert!(c.held(100.0 + MAX_PAGE_LEAD + PAGE_CLOCK_TOLERANCE + 1.0).is_err());
    }

    #[test]
    fn the_time_limits_clock_counts_only_while_it_runs() {
        let mut clock = Stopwatch::new(10.0);
        assert_eq!(clock.seconds(), 10.0);
        clock.run(true);
        std::thread::sleep(Duration::from_millis(30));
        clock.run(true);
        clock.run(false);
        let counted = clock.seconds();
        assert!((10.03..10.5).contains(&counted), "{counted}");
        std::thread::sleep(Duration::from_millis(30));
        assert_eq!(clock.seconds(), counted, "stopped, it stays");
    }
}
