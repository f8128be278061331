//! Cycle-time statistics without allocation after construction.

/// Cycle times of the last [`CycleStats::WINDOW`] cycles (for p50/p99), the longest since
/// start, deadline misses and the rate since the last report.
#[derive(Debug, Clone)]
pub struct CycleStats {
    window: Box<[u32]>,
    scratch: Box<[u32]>,
    filled: usize,
    next: usize,
    max_ns: u64,
    cycles: u64,
    deadline_misses: u64,
    report_cycles: u64,
    report_ns: u64,
    rate_hz: f64,
}

/// A summary from [`CycleStats::report`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct CycleReport {
    /// Cycles since start.
    pub cycles: u64,
    /// Cycles per second since the previous report.
    pub rate_hz: f64,
    /// Median cycle time of the window, µs.
    pub p50_us: f64,
    /// 99th-percentile cycle time of the window, µs.
    pub p99_us: f64,
    /// Longest cycle time since start, µs.
    pub max_us: f64,
    /// Cycles that ended after their deadline, since start.
    pub deadline_misses: u64,
}

impl CycleStats {
    /// Cycle times kept for the percentiles.
    pub const WINDOW: usize = 1024;

    /// Empty statistics; `now_ns` starts the first rate interval.
    #[must_use]
    pub fn new(now_ns: u64) -> Self {
        Self {
            window: vec![0; Self::WINDOW].into_boxed_slice(),
            scratch: vec![0; Self::WINDOW].into_boxed_slice(),
            filled: 0,
            next: 0,
            max_ns: 0,
            cycles: 0,
            deadline_misses: 0,
            report_cycles: 0,
            report_ns: now_ns,
            rate_hz: 0.0,
        }
    }

    /// Records one cycle that took `duration_ns`; `missed` when it ended after its
    /// deadline (or skipped ticks).
    pub fn record(&mut self, duration_ns: u64, missed: bool) {
        self.window[self.next] = duration_ns.min(u64::from(u32::MAX)) as u32;
        self.next = (self.next + 1) % Self::WINDOW;
        self.filled = (self.filled + 1).min(Self::WINDOW);
        self.max_ns = self.max_ns.max(duration_ns);
        self.cycles += 1;
        self.deadline_misses += u64::from(missed);
    }

    /// Shortest interval the rate is measured over, ns; a report sooner than that repeats
    /// the previous rate.
    pub const MIN_RATE_INTERVAL_NS: u64 = 50_000_000;

    /// The summary at `now_ns`; starts a new rate interval once the current one is at
    /// least [`CycleStats::MIN_RATE_INTERVAL_NS`] long.
    pub fn report(&mut self, now_ns: u64) -> CycleReport {
        let elapsed_ns = now_ns.saturating_sub(self.report_ns);
        if elapsed_ns >= Self::MIN_RATE_INTERVAL_NS {
            self.rate_hz = (self.cycles - self.report_cycles) as f64 * 1e9 / elapsed_ns as f64;
            self.report_ns = now_ns;
            self.report_cycles = self.cycles;
        }
        let rate_hz = self.rate_hz;
        let (p50_us, p99_us) = if self.filled == 0 {
            (0.0, 0.0)
        } else {
            let values = &mut self.scratch[..self.filled];
            values.copy_from_slice(&self.window[..self.filled]);
            let at = |values: &mut [u32], q: f64| {
                let index = ((values.len() - 1) as f64 * q).round() as usize;
                f64::from(*values.select_nth_unstable(index).1) / 1e3
            };
            (at(values, 0.5), at(values, 0.99))
        };
        CycleReport {
            cycles: self.cycles,
            rate_hz,
            p50_us,
            p99_us,
            max_us: self.max_ns as f64 / 1e3,
            deadline_misses: self.deadline_misses,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles_rate_and_misses() {
        let mut stats = CycleStats::new(0);
        for i in 1..=100_u64 {
            stats.record(i * 1_000, i > 98);
        }
        let r = stats.report(1_000_000_000);
        assert_eq!(r.cycles, 100);
        assert!((r.rate_hz - 100.0).abs() < 1e-9);
        assert_eq!(r.p50_us, 51.0);
        assert_eq!(r.p99_us, 99.0);
        assert_eq!(r.max_us, 100.0);
        assert_eq!(r.deadline_misses, 2);
        stats.record(1_000, false);
        let r = stats.report(1_010_000_000);
        assert_eq!(r.rate_hz, 100.0, "too short an interval repeats the rate");
        let r = stats.report(2_000_000_000);
        assert!(
            (r.rate_hz - 1.0).abs() < 1e-9,
            "one cycle in the second second"
        );
    }

    #[test]
    fn the_window_keeps_the_latest_cycles() {
        let mut stats = CycleStats::new(0);
        for _ in 0..CycleStats::WINDOW {
            stats.record(1_000_000, false);
        }
        for _ in 0..CycleStats::WINDOW {
            stats.record(2_000, false);
        }
        let r = stats.report(1);
        assert_eq!(r.p99_us, 2.0);
        assert_eq!(r.max_us, 1_000.0, "max is since start");
    }
}
