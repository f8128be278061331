//! `CLOCK_MONOTONIC` time and an absolute-time periodic clock.

use nix::sys::time::TimeSpec;
use nix::time::{clock_gettime, clock_nanosleep, ClockId, ClockNanosleepFlags};

/// Nanoseconds of `CLOCK_MONOTONIC`, the clock of every sample stamp.
#[must_use]
pub fn monotonic_ns() -> u64 {
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or(TimeSpec::new(0, 0));
    t.tv_sec() as u64 * 1_000_000_000 + t.tv_nsec() as u64
}

/// Sleeps until the absolute `CLOCK_MONOTONIC` time `deadline_ns` (restarting after
/// signals only when no shutdown is pending is the caller's business: an interrupted sleep
/// returns early).
pub fn sleep_until_ns(deadline_ns: u64) {
    let ts = TimeSpec::new(
        (deadline_ns / 1_000_000_000) as _,
        (deadline_ns % 1_000_000_000) as _,
    );
    // EINTR (a signal) just ends the sleep early; the caller re-checks its state.
    let _ = clock_nanosleep(
        ClockId::CLOCK_MONOTONIC,
        ClockNanosleepFlags::TIMER_ABSTIME,
        &ts,
    );
}

/// A periodic clock on absolute deadlines: period error does not accumulate, and a late
/// cycle skips the ticks it missed instead of running a burst of catch-up cycles.
#[derive(Debug, Clone)]
pub struct PeriodicClock {
    period_ns: u64,
    next_ns: u64,
}

/// One tick of a [`PeriodicClock`].
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[must_use]
pub struct Tick {
    /// The time the cycle was due to start, ns.
    pub release_ns: u64,
    /// The time the cycle must end by (the next release), ns.
    pub deadline_ns: u64,
    /// Ticks skipped because the previous cycle overran.
    pub skipped: u64,
}

impl PeriodicClock {
    /// A clock with period `period_ns` (at least 1 µs) whose first tick is now.
    #[must_use]
    pub fn new(period_ns: u64) -> Self {
        Self {
            period_ns: period_ns.max(1_000),
            next_ns: monotonic_ns(),
        }
    }

    /// A clock with period `period_ns` (at least 1 µs) whose ticks fall `phase_ns` after
    /// the multiples of the period on the monotonic clock, the first one at or after now:
    /// processes that share a period keep a fixed offset between their ticks.
    #[must_use]
    pub fn with_phase(period_ns: u64, phase_ns: u64) -> Self {
        let period_ns = period_ns.max(1_000);
        let (now, phase) = (monotonic_ns(), phase_ns % period_ns);
        let base = now - now % period_ns + phase;
        Self {
            period_ns,
            next_ns: if base < now { base + period_ns } else { base },
        }
    }

    /// The period, ns.
    #[must_use]
    pub fn period_ns(&self) -> u64 {
        self.period_ns
    }

    /// When the next tick is due, ns.
    #[must_use]
    pub fn next_release_ns(&self) -> u64 {
        self.next_ns
    }

    /// Sleeps until the next tick and returns it.
    pub fn wait(&mut self) -> Tick {
        loop {
            sleep_until_ns(self.next_ns);
            if monotonic_ns() >= self.next_ns {
                break;
            }
        }
        self.advance(monotonic_ns())
    }

    /// Like [`PeriodicClock::wait`], but returns `None` without finishing the sleep when
    /// `interrupted()` becomes true after a signal woke the sleep.
    pub fn wait_unless(&mut self, interrupted: impl Fn() -> bool) -> Option<Tick> {
        loop {
            if interrupted() {
                return None;
            }
            sleep_until_ns(self.next_ns);
            if monotonic_ns() >= self.next_ns {
                return Some(self.advance(monotonic_ns()));
            }
        }
    }

    /// A tick released now, at `now_ns`, between the periodic ones (a stage woken by a
    /// frame, [`crate::Stage::wake_on`]): its deadline is one period later; the periodic
    /// releases stay where they are.
    pub fn tick_now(&self, now_ns: u64) -> Tick {
        Tick {
            release_ns: now_ns,
            deadline_ns: now_ns + self.period_ns,
            skipped: 0,
        }
    }

    /// The tick released at `next_ns`, given the time `now_ns` after the sleep.
    fn advance(&mut self, now_ns: u64) -> Tick {
        let release_ns = self.next_ns;
        let late_ticks = now_ns.saturating_sub(release_ns) / self.period_ns;
        let release_ns = release_ns + late_ticks * self.period_ns;
        self.next_ns = release_ns + self.period_ns;
        Tick {
            release_ns,
            deadline_ns: self.next_ns,
            skipped: late_ticks,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ticks_are_on_an_absolute_grid() {
        let mut clock = PeriodicClock::new(2_000_000);
        let first = clock.wait();
        let mut last = first;
        for _ in 0..5 {
            let tick = clock.wait();
            assert_eq!((tick.release_ns - first.release_ns) % 2_000_000, 0);
            assert!(tick.release_ns > last.release_ns);
            assert!(monotonic_ns() >= tick.release_ns);
            last = tick;
        }
    }

    #[test]
    fn a_phased_clock_ticks_at_its_offset_from_the_multiples_of_its_period() {
        for phase in [0, 1_000_000, 2_999_999, 7_000_000] {
            let before = monotonic_ns();
            let mut clock = PeriodicClock::with_phase(3_000_000, phase);
            assert!(clock.next_release_ns() >= before);
            assert!(clock.next_release_ns() < before + 3_000_000 + 1);
            for _ in 0..3 {
                let tick = clock.wait();
                assert_eq!(tick.release_ns % 3_000_000, phase % 3_000_000, "{phase}");
            }
        }
    }

    #[test]
    fn a_late_cycle_skips_missed_ticks() {
        let mut clock = PeriodicClock {
            period_ns: 1_000,
            next_ns: 10_000,
        };
        let tick = clock.advance(13_500);
        assert_eq!(
            tick,
            Tick {
                release_ns: 13_000,
                deadline_ns: 14_000,
                skipped: 3
            }
        );
        let tick = clock.advance(14_100);
        assert_eq!(tick.skipped, 0);
        assert_eq!(tick.release_ns, 14_000);
    }

    #[test]
    fn wait_unless_returns_none_when_interrupted() {
        let mut clock = PeriodicClock::new(1_000_000);
        assert_eq!(clock.wait_unless(|| true), None);
    }
}
