//! A stage that polls for frames, run by the real runtime: its polls are no deadline
//! misses, its frames are counted (frames/s, gaps in their sequence numbers as misses).
//!
//! The stage polls every 2 ms and "segments" a frame every 17th poll (about 30 Hz) for 5 ms,
//! longer than a poll period: with the poll period as deadline each frame would cost two
//! misses (the frame cycle and the late poll after it). Every fifth camera frame is never
//! processed (a newer one came first): one miss per four frames processed.

use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use dapf_ipc_types::services;
use dapf_ipc_types::{Health, ProcessState};
use dapf_runtime::{
    iceoryx2_config, remove_instance_segment, request_shutdown, Cycle, Deadline, LatestReader,
    Runtime, RuntimeOptions, Stage, StageError, Trust,
};
use dapf_testkit::IsolatedIox;
use iceoryx2::prelude::*;

const WATCHDOG: Duration = Duration::from_secs(20);

struct Poller {
    polls: u64,
    seq: u64,
}

impl Stage for Poller {
    fn period_ns(&self) -> u64 {
        2_000_000
    }

    fn deadline(&self) -> Deadline {
        Deadline::PerFrame {
            budget_ns: 33_000_000,
        }
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        self.polls += 1;
        if !self.polls.is_multiple_of(17) {
            return Ok(()); // No new frame: a poll.
        }
        self.seq += if self.seq % 5 == 4 { 2 } else { 1 };
        thread::sleep(Duration::from_millis(5));
        cycle.frame_processed(self.seq);
        assert!(cycle.processed_frame());
        Ok(())
    }
}

fn observe(prefix: String, report: mpsc::Sender<Result<Health, String>>) {
    let result = (|| {
        let config = iceoryx2_config(&prefix).map_err(|e| e.to_string())?;
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| format!("{e:?}"))?;
        let mut health =
            LatestReader::<Health>::new(&node, &services::health_service("poller"), Trust::Any)
                .map_err(|e| e.to_string())?;
        let start = Instant::now();
        while start.elapsed() < WATCHDOG {
            if let Some(h) = health.poll() {
                if h.state() == Ok(ProcessState::Healthy) && h.frames >= 45 {
                    return Ok(*h);
                }
            }
            thread::sleep(Duration::from_millis(2));
        }
        Err(format!("no 45 frames; last {:?}", health.latest()))
    })();
    request_shutdown();
    let _ = report.send(result);
}

#[test]
fn polls_are_not_deadline_misses_and_frames_are_counted() {
    let iox = IsolatedIox::new("poll_test");
    let prefix = iox.prefix.clone();
    let (tx, rx) = mpsc::channel();
    let observer = {
        let prefix = prefix.clone();
        thread::spawn(move || observe(prefix, tx))
    };
    let mut options = RuntimeOptions::new("poller");
    options.iceoryx2_prefix = prefix;
    let mut runtime = Runtime::new(options).expect("runtime");
    let mut stage = Poller { polls: 0, seq: 0 };
    runtime.run(&mut stage).expect("run");
    drop(runtime);
    let h = rx
        .recv_timeout(WATCHDOG * 2)
        .expect("observer report")
        .expect("observer");
    observer.join().expect("observer thread");

    assert_eq!(
        h.deadline_misses, 0,
        "polls and 5 ms frames are on time: {h:?}"
    );
    assert!(
        h.cycles > 10 * h.frames,
        "the loop rate counts polls: {h:?}"
    );
    // Seq 5, 10, 15, … are skipped: a miss per four frames.
    assert!(h.frame_misses.abs_diff(h.frames / 4) <= 1, "{h:?}");
    // 17 polls of 2 ms, the frame cycle overrunning two of them: about 1 / 34 ms.
    assert!(
        (15.0..45.0).contains(&h.frame_rate_hz),
        "frames/s {}: {h:?}",
        h.frame_rate_hz
    );
    assert!(h.rate_hz > h.frame_rate_hz * 10.0, "{h:?}");
    assert!(remove_instance_segment(&iox.config));
}
