//! A stage run by the real runtime in this process, observed over real iceoryx2 services
//! from another thread: heartbeats at 10 Hz with the stage's rate, live configuration
//! applied and reported, a shutdown that ends with a "stopped" heartbeat, no node left.
//!
//! The observer gives up after `WATCHDOG` and then requests the shutdown itself, so the
//! test never hangs.

use std::sync::mpsc;
use std::thread;
use std::time::{Duration, Instant};

use dapf_ipc_types::services::{self, create_publisher, open_live_config_service};
use dapf_ipc_types::{warnings, Health, LiveConfig, ProcessState, SampleHeader};
use dapf_runtime::{
    iceoryx2_config, list_nodes, monotonic_ns, remove_instance_segment, request_shutdown, Cycle,
    LatestReader, Runtime, RuntimeOptions, Stage, StageError, StopProgress, Trust,
};
use dapf_testkit::IsolatedIox;
use iceoryx2::prelude::*;

const WATCHDOG: Duration = Duration::from_secs(20);

struct Gain {
    gain: f64,
    stop_cycles: u32,
}

impl Stage for Gain {
    fn period_ns(&self) -> u64 {
        2_000_000 // 500 Hz
    }

    fn apply_live(&mut self, toml: &str) -> Result<(), StageError> {
        let doc: toml::Table = toml.parse()?;
        let gain = doc
            .get("gain_stage")
            .and_then(|s| s.get("gain"))
            .and_then(toml::Value::as_float)
            .ok_or("no gain_stage.gain")?;
        self.gain = gain;
        Ok(())
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        cycle.set_probe(self.gain);
        Ok(())
    }

    fn stop_step(&mut self, _cycle: &mut Cycle<'_>) -> StopProgress {
        self.stop_cycles += 1;
        if self.stop_cycles < 5 {
            StopProgress::Continue
        } else {
            StopProgress::Done
        }
    }
}

fn wait_for(
    reader: &mut LatestReader<Health>,
    what: &str,
    mut done: impl FnMut(&Health) -> bool,
) -> Result<Health, String> {
    let start = Instant::now();
    while start.elapsed() < WATCHDOG {
        if let Some(h) = reader.poll() {
            if done(h) {
                return Ok(*h);
            }
        }
        thread::sleep(Duration::from_millis(2));
    }
    Err(format!(
        "timed out waiting for {what}; last {:?}",
        reader.latest()
    ))
}

fn observe(prefix: String, report: mpsc::Sender<Result<Vec<Health>, String>>) {
    let result = (|| {
        let config = iceoryx2_config(&prefix).map_err(|e| e.to_string())?;
        let node = NodeBuilder::new()
            .config(&config)
            .create::<ipc::Service>()
            .map_err(|e| format!("{e:?}"))?;
        let mut health =
            LatestReader::<Health>::new(&node, &services::health_service("gain"), Trust::Any)
                .map_err(|e| e.to_string())?;
        let live =
            open_live_config_service(&node, services::CONFIG_LIVE).map_err(|e| e.to_string())?;
        let publisher = create_publisher(&live).map_err(|e| e.to_string())?;
        let healthy = wait_for(&mut health, "healthy", |h| {
            h.state() == Ok(ProcessState::Healthy) && h.cycles > 50
        })?;
        let text = "[gain_stage]\ngain = 2.5\n";
        let sample = LiveConfig::new(SampleHeader::origin(1, monotonic_ns()), 7, text)
            .map_err(|e| e.to_string())?;
        publisher.send_copy(sample).map_err(|e| format!("{e:?}"))?;
        let applied = wait_for(&mut health, "generation 7", |h| h.config_generation == 7)?;
        request_shutdown();
        let stopped = wait_for(&mut health, "stopped", |h| {
            h.state() == Ok(ProcessState::Stopped)
        })?;
        Ok(vec![healthy, applied, stopped])
    })();
    if result.is_err() {
        request_shutdown();
    }
    let _ = report.send(result);
}

#[test]
fn a_stage_heartbeats_applies_live_config_and_stops() {
    let iox = IsolatedIox::new("rt_test");
    let prefix = iox.prefix.clone();
    let (tx, rx) = mpsc::channel();
    let observer = {
        let prefix = prefix.clone();
        thread::spawn(move || observe(prefix, tx))
    };
    let mut options = RuntimeOptions::new("gain");
    options.iceoryx2_prefix = prefix.clone();
    // No machine has this core: the affinity request is refused, which must only warn.
    options.rt.cpus = vec![100_000];
    let mut runtime = Runtime::new(options).expect("runtime");
    let mut stage = Gain {
        gain: 1.0,
        stop_cycles: 0,
    };
    runtime.run(&mut stage).expect("run");
    drop(runtime);
    let reports = rx
        .recv_timeout(WATCHDOG * 4)
        .expect("observer report")
        .expect("observer");
    observer.join().expect("observer thread");

    let [healthy, applied, stopped] = reports.as_slice() else {
        panic!("three reports expected: {reports:?}");
    };
    assert_eq!(healthy.name(), Ok("gain"));
    assert_eq!(healthy.pid, std::process::id());
    assert!(healthy.rate_hz > 100.0, "{healthy:?}");
    assert!(healthy.cycle_max_us >= healthy.cycle_p99_us);
    assert!(healthy.cycle_p99_us >= healthy.cycle_p50_us);
    assert_eq!(healthy.probe, 1.0);
    assert_eq!(healthy.warnings, warnings::AFFINITY_DENIED, "{healthy:?}");
    assert!(
        healthy.last_error().is_ok_and(|e| e.contains("affinity")),
        "{healthy:?}"
    );
    assert_eq!(applied.probe, 2.5, "{applied:?}");
    assert_eq!(stage.gain, 2.5);
    assert!(
        stage.stop_cycles >= 5,
        "the stage's shutdown ran to completion"
    );
    assert_eq!(stopped.config_generation, 7);

    let config = &iox.config;
    let census = list_nodes(config);
    assert!(census.is_empty(), "nodes left behind: {census:?}");
    assert!(
        remove_instance_segment(config),
        "the instance segment existed"
    );
    assert!(!remove_instance_segment(config), "and is gone");
}
