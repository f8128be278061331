//! Cycle-time and frame statistics without allocation after construction.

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

/// The frames a stage reported ([`crate::Cycle::frame_processed`]): how many, how many it
/// never saw (gaps in their sequence numbers) and how many per second.
///
/// The rate is counted per heartbeat window and measured over the windows of about the
/// last [`FrameStats::RATE_SPAN_NS`]: a 30 Hz camera puts 3 ± 1 frames into a 100 ms
/// window, which alone would read 20 to 40 Hz.
#[derive(Debug, Clone)]
pub struct FrameStats {
    frames: u64,
    misses: u64,
    last_seq: Option<u64>,
    /// `(time, frames)` at the start of each of the latest windows, oldest first from
    /// `oldest`; `len` of them are set.
    windows: [(u64, u64); Self::WINDOWS],
    oldest: usize,
    len: usize,
    rate_hz: f64,
}

/// A summary from [`FrameStats::report`].
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct FrameReport {
    /// Frames since start.
    pub frames: u64,
    /// Frames per second over about the last [`FrameStats::RATE_SPAN_NS`].
    pub rate_hz: f64,
    /// Frames never processed because a newer one came first, since start.
    pub misses: u64,
}

impl FrameStats {
    /// The span the rate is measured over, ns (at least one window, at most this plus one).
    pub const RATE_SPAN_NS: u64 = 1_000_000_000;

    /// Windows kept: windows are at least [`CycleStats::MIN_RATE_INTERVAL_NS`] long, so
    /// these cover more than [`FrameStats::RATE_SPAN_NS`].
    const WINDOWS: usize = 32;

    /// No frames yet; `now_ns` starts the first window.
    #[must_use]
    pub fn new(now_ns: u64) -> Self {
        let mut windows = [(0, 0); Self::WINDOWS];
        windows[0] = (now_ns, 0);
        Self {
            frames: 0,
            misses: 0,
            last_seq: None,
            windows,
            oldest: 0,
            len: 1,
            rate_hz: 0.0,
        }
    }

    /// Records the processed frame `seq`; `false` (nothing recorded) when it is the frame
    /// recorded last. A `seq` more than one past the previous one counts the frames in
    /// between as missed; the first frame and one whose `seq` went back (its source
    /// restarted) count none.
    pub fn record(&mut self, seq: u64) -> bool {
        match self.last_seq {
            Some(last) if seq == last => return false,
            Some(last) if seq > last => self.misses += seq - last - 1,
            _ => {}
        }
        self.last_seq = Some(seq);
        self.frames += 1;
        true
    }

    /// The summary at `now_ns`. Closes the current window once it is at least
    /// [`CycleStats::MIN_RATE_INTERVAL_NS`] long (a report sooner repeats the previous
    /// rate) and measures the rate from the newest window start at least
    /// [`FrameStats::RATE_SPAN_NS`] before `now_ns` (the oldest one kept while there is
    /// none that old).
    pub fn report(&mut self, now_ns: u64) -> FrameReport {
        let newest = self.windows[(self.oldest + self.len - 1) % Self::WINDOWS];
        if now_ns.saturating_sub(newest.0) >= CycleStats::MIN_RATE_INTERVAL_NS {
            let mut base = self.windows[self.oldest];
            for i in 1..self.len {
                let w = self.windows[(self.oldest + i) % Self::WINDOWS];
                if now_ns.saturating_sub(w.0) < Self::RATE_SPAN_NS {
                    break;
                }
                base = w;
            }
            self.rate_hz = (self.frames - base.1) as f64 * 1e9 / (now_ns - base.0) as f64;
            if self.len == Self::WINDOWS {
                self.oldest = (self.oldest + 1) % Self::WINDOWS;
            } else {
                self.len += 1;
            }
            self.windows[(self.oldest + self.len - 1) % Self::WINDOWS] = (now_ns, self.frames);
        }
        FrameReport {
            frames: self.frames,
            rate_hz: self.rate_hz,
            misses: self.misses,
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

    #[test]
    fn sequence_gaps_are_misses() {
        let mut frames = FrameStats::new(0);
        assert!(
            frames.record(5),
            "the first frame: no gap counted before it"
        );
        assert!(frames.record(6));
        assert!(!frames.record(6), "the same frame again is not a new one");
        assert!(frames.record(9), "7 and 8 were never processed");
        assert!(frames.record(10));
        let r = frames.report(1_000_000_000);
        assert_eq!((r.frames, r.misses), (4, 2));
        assert!(frames.record(1), "the source restarted: no misses");
        assert!(frames.record(3));
        let r = frames.report(1_100_000_000);
        assert_eq!((r.frames, r.misses), (6, 3));
    }

    #[test]
    fn the_frame_rate_spans_the_windows_of_the_last_second() {
        let mut frames = FrameStats::new(0);
        let mut seq = 0;
        let mut t = 0;
        // 30 frames/s, reported every 100 ms: 3 or 4 frames per window alternately would
        // read 30 and 40 Hz; over a second it is steady.
        for window in 0..50_u64 {
            for _ in 0..(3 + window % 2) {
                seq += 1;
                frames.record(seq);
            }
            t += 100_000_000;
            let r = frames.report(t);
            if window >= 10 {
                assert!((r.rate_hz - 35.0).abs() <= 0.5, "{window}: {}", r.rate_hz);
            }
        }
        assert_eq!(frames.report(t).misses, 0);
        // Before a second has passed the rate is over what there is.
        let mut frames = FrameStats::new(0);
        for seq in 1..=3 {
            frames.record(seq);
        }
        let r = frames.report(100_000_000);
        assert!((r.rate_hz - 30.0).abs() < 1e-9, "{}", r.rate_hz);
        // Too short a window repeats the rate.
        frames.record(4);
        assert_eq!(frames.report(120_000_000).rate_hz, r.rate_hz);
        assert_eq!(frames.report(120_000_000).frames, 4);
    }

    #[test]
    fn the_frame_rate_falls_to_zero_when_frames_stop() {
        let mut frames = FrameStats::new(0);
        let mut t = 0;
        for seq in 1..=30 {
            frames.record(seq);
            t += 33_333_333;
            frames.report(t);
        }
        let r = frames.report(t);
        assert!((r.rate_hz - 30.0).abs() < 1.5, "{}", r.rate_hz);
        for _ in 0..11 {
            t += 100_000_000;
            frames.report(t);
        }
        assert_eq!(frames.report(t + 100_000_000).rate_hz, 0.0);
    }

    #[test]
    fn no_frames_no_rate() {
        let mut frames = FrameStats::new(0);
        assert_eq!(frames.report(1_000_000_000), FrameReport::default());
    }
}
