//! A stage that reports a standing fault (`Cycle::report_fault`), run by the real
//! runtime: its heartbeat says unhealthy with the fault as its last error while it lasts,
//! and healthy again after.

use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use dapf_ipc_types::services;
use dapf_ipc_types::{Health, ProcessState};
use dapf_runtime::{
    iceoryx2_config, remove_instance_segment, request_shutdown, Cycle, LatestReader, Runtime,
    RuntimeOptions, Stage, StageError, Trust,
};
use dapf_testkit::IsolatedIox;
use iceoryx2::prelude::*;

const WATCHDOG: Duration = Duration::from_secs(20);
const FAULT: &str = "backend deactivated after a fault";

/// Faulted from cycle 200 to cycle 600 (at 500 Hz: 0.4 s to 1.2 s).
struct Faulty;

impl Stage for Faulty {
    fn period_ns(&self) -> u64 {
        2_000_000
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        if (200..600).contains(&cycle.index) {
            cycle.report_fault(FAULT);
        }
        Ok(())
    }
}

fn observe(prefix: String, report: mpsc::Sender<Result<(Health, Health), String>>) {
    let result = (|| {
        let config = iceoryx2_config(&prefix).map_err(|e| e.to_string())?;
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| format!("{e:?}"))?;
        let mut health =
            LatestReader::<Health>::new(&node, &services::health_service("faulty"), Trust::Any)
                .map_err(|e| e.to_string())?;
        let start = Instant::now();
        let mut faulted = None;
        while start.elapsed() < WATCHDOG {
            if let Some(h) = health.poll() {
                match (faulted, h.state()) {
                    (None, Ok(ProcessState::Unhealthy)) => faulted = Some(*h),
                    (Some(f), Ok(ProcessState::Healthy)) => return Ok((f, *h)),
                    _ => {}
                }
            }
            thread::sleep(Duration::from_millis(2));
        }
        Err(format!("no fault and recovery; last {:?}", health.latest()))
    })();
    request_shutdown();
    let _ = report.send(result);
}

#[test]
fn a_reported_fault_makes_the_process_unhealthy_until_it_clears() {
    let iox = IsolatedIox::new("fault_test");
    let prefix = iox.prefix.clone();
    let (tx, rx) = mpsc::channel();
    let observer = {
        let prefix = prefix.clone();
        thread::spawn(move || observe(prefix, tx))
    };
    let mut options = RuntimeOptions::new("faulty");
    options.iceoryx2_prefix = prefix;
    let mut runtime = Runtime::new(options).expect("runtime");
    runtime.run(&mut Faulty).expect("run");
    drop(runtime);
    let (faulted, recovered) = rx
        .recv_timeout(WATCHDOG * 2)
        .expect("observer report")
        .expect("observer");
    observer.join().expect("observer thread");
    assert_eq!(faulted.last_error(), Ok(FAULT), "{faulted:?}");
    assert!(faulted.cycles >= 200, "{faulted:?}");
    assert!(recovered.cycles >= 600, "{recovered:?}");
    assert!(remove_instance_segment(&iox.config));
}
