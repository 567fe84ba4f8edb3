//! The two clocks of a participant's session: their page's (its times
//! held to the server's, so no page can put a time in the log that the
//! log cannot hold) and the time limit's (the server's, counting teaching
//! only).

use std::time::Instant;

use super::protocol::{MAX_PAGE_LEAD, PAGE_CLOCK_TOLERANCE};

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
