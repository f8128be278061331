//! The real supervisor (`dapf start`) with real stage processes (`dapf-teststage`, built
//! on dapf-runtime, standing in for the pipeline stages that do not exist yet): start,
//! kill -9 detection and restart, heartbeat loss, stop, live and structural reloads, a
//! rejected config and a second start.
//!
//! Each test has its own state directory and iceoryx2 prefix, so tests run in parallel.
//! Every command runs under a watchdog; every wait has a deadline; a test that fails
//! still stops its supervisor and kills what is left (see `Instance`'s `Drop`). Times are
//! printed, never asserted.

use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use dapf_runtime::{iceoryx2_config, list_nodes, monotonic_ns};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::Value;

mod common;

use common::{config_line, is_zombie, run_with_watchdog, text, Instance, DAPF, WATCHDOG};

/// The configuration every test starts from; `{state}` and `{prefix}` are filled in. The
/// test stages read `[*_stage]` sections: `[camera]` and `[driver]` are the real stages'
/// sections, checked by their schemas.
const CONFIG: &str = r#"# supervisor integration test
[supervisor]
state_dir = "{state}"
iceoryx2_prefix = "{prefix}"
heartbeat_timeout_periods = 3
start_timeout_ms = 20000
stop_timeout_ms = 3000

[processes.camera]
binary = "dapf-teststage"
args = ["camera_stage"]
sections = ["camera_stage"]
live = ["camera_stage.gain"]
backoff_initial_ms = 10

[processes.apf]
binary = "dapf-teststage"
args = ["apf_stage"]
depends_on = ["camera"]
sections = ["apf_stage"]
backoff_initial_ms = 10

[processes.driver]
binary = "dapf-teststage"
args = ["driver_stage"]
depends_on = ["apf"]
sections = ["driver_stage"]
backoff_initial_ms = 10

[processes.driver.rt]
priority = 10
mlock = true

[camera_stage]
rate_hz = 30.0
gain = 1.0

[apf_stage]
rate_hz = 200.0

[driver_stage]
rate_hz = 500.0
"#;

const NAMES: [&str; 3] = ["camera", "apf", "driver"];

#[test]
fn start_kill_each_process_restart_and_stop() {
    let it = Instance::new("kill");
    let begin = Instant::now();
    it.start();
    println!("start → all healthy: {:?}", begin.elapsed());
    let status = it.status();
    assert!(Instance::all_healthy(&status), "{status:#}");
    assert_eq!(status["supervisor"]["phase"], "running");
    // Rates are measured over at least 50 ms: wait for the first.
    let status = it.wait_for("measured rates", |s| {
        NAMES
            .iter()
            .all(|n| Instance::row(s, n)["rate_hz"].as_f64().unwrap_or(0.0) > 0.0)
    });
    for name in NAMES {
        let row = Instance::row(&status, name);
        assert!(row["rate_hz"].as_f64().unwrap_or(0.0) > 0.0, "{row}");
        assert!(row["heartbeat_age_ms"].as_f64().is_some(), "{row}");
        assert_eq!(row["restarts"], 0);
    }

    let mut all_pids = Vec::new();
    for name in NAMES {
        let before = it.status();
        let old = Instance::pid(&before, name);
        all_pids.push(old);
        let killed_ns = monotonic_ns();
        kill(Pid::from_raw(old), Signal::SIGKILL).expect("kill -9");
        let after = it.wait_for(&format!("{name} restarted"), |s| {
            let row = Instance::row(s, name);
            row["state"] == "healthy"
                && row["pid"].as_i64().is_some_and(|p| p as i32 != old)
                && Instance::all_healthy(s)
        });
        let row = Instance::row(&after, name);
        assert_eq!(row["restarts"], 1, "{row}");
        // The driver's own error wins when its real-time set-up was refused (not root).
        let error = row["last_error"].as_str().unwrap_or_default();
        assert!(
            error == "killed by SIGKILL" || (name == "driver" && error.contains("denied")),
            "{row}"
        );
        let detected_ns = row["last_failure_mono_ns"].as_u64().expect("failure stamp");
        let healthy_ns = row["healthy_since_mono_ns"]
            .as_u64()
            .expect("healthy stamp");
        println!(
            "{name}: kill -9 detected after {:.2} ms, healthy again after {:.1} ms",
            (detected_ns - killed_ns) as f64 / 1e6,
            (healthy_ns - killed_ns) as f64 / 1e6
        );
        for other in NAMES.iter().filter(|n| **n != name) {
            assert_eq!(
                Instance::pid(&after, other),
                Instance::pid(&before, other),
                "killing {name} restarted {other}"
            );
        }
        let config = iceoryx2_config(&it.prefix).expect("iceoryx2 config");
        let census = list_nodes(&config);
        assert_eq!(
            census.dead, 0,
            "stale nodes after restarting {name}: {census:?}"
        );
        assert_eq!(census.alive.len(), NAMES.len() + 1, "{census:?}");
        all_pids.push(Instance::pid(&after, name));
    }
    let supervisor = it.status()["supervisor"]["pid"].as_i64().expect("pid") as i32;

    let output = it.dapf(&["stop"]);
    assert!(output.status.success(), "{}", text(&output.stderr));
    all_pids.push(supervisor);
    it.assert_nothing_left(&all_pids);
    // The driver stops first, then the rest in reverse dependency order.
    let log = it.supervisor_log();
    let order: Vec<usize> = ["driver: stopping", "apf: stopping", "camera: stopping"]
        .iter()
        .map(|line| {
            log.find(line)
                .unwrap_or_else(|| panic!("{line:?} in {log}"))
        })
        .collect();
    assert!(order.is_sorted(), "stop order {order:?}: {log}");
    let output = it.dapf(&["status"]);
    assert_eq!(output.status.code(), Some(3));
    assert!(
        text(&output.stderr).contains("no supervisor is running"),
        "{}",
        text(&output.stderr)
    );
}

#[test]
fn a_silent_process_is_detected_by_missed_heartbeats() {
    let it = Instance::new("silent");
    it.start();
    let before = it.status();
    let old = Instance::pid(&before, "apf");
    let stopped_ns = monotonic_ns();
    kill(Pid::from_raw(old), Signal::SIGSTOP).expect("SIGSTOP");
    let after = it.wait_for("apf replaced", |s| {
        let row = Instance::row(s, "apf");
        row["state"] == "healthy" && row["pid"].as_i64().is_some_and(|p| p as i32 != old)
    });
    let row = Instance::row(&after, "apf");
    assert!(
        row["last_error"]
            .as_str()
            .is_some_and(|e| e.starts_with("missed heartbeats")),
        "{row}"
    );
    println!(
        "apf: heartbeat loss detected after {:.1} ms (timeout 300 ms)",
        (row["last_failure_mono_ns"].as_u64().expect("stamp") - stopped_ns) as f64 / 1e6
    );
    assert!(it.dapf(&["stop"]).status.success());
    it.assert_nothing_left(&[old]);
}

#[test]
fn a_second_start_does_not_start_a_second_supervisor() {
    let it = Instance::new("twice");
    let output = it.dapf(&["status"]);
    assert_eq!(output.status.code(), Some(3), "no supervisor yet");
    assert!(text(&output.stderr).contains("no supervisor is running"));
    it.start();
    let first = it.status();
    let output = it.dapf(&["start"]);
    assert_eq!(output.status.code(), Some(4));
    assert!(
        text(&output.stderr).contains("already running"),
        "{}",
        text(&output.stderr)
    );
    // Even a daemon started behind the CLI's back refuses to run.
    let mut command = Command::new(DAPF);
    command.arg("supervise").arg("-c").arg(&it.config);
    let output = run_with_watchdog(&mut command);
    assert_eq!(output.status.code(), Some(3), "{}", text(&output.stderr));
    let second = it.status();
    assert_eq!(first["supervisor"]["pid"], second["supervisor"]["pid"]);
    for name in NAMES {
        assert_eq!(Instance::pid(&first, name), Instance::pid(&second, name));
    }
    assert!(it.dapf(&["stop"]).status.success());
    it.assert_nothing_left(&[]);
}

#[test]
fn a_live_key_changes_behaviour_without_a_restart() {
    let it = Instance::new("live");
    it.start();
    let before = it.wait_for("gain 1 applied", |s| {
        Instance::row(s, "camera")["probe"].as_f64() == Some(1.0)
    });
    it.write_config(&it.template().replace("gain = 1.0", "gain = 2.5"));
    let output = it.dapf(&["reload"]);
    assert!(output.status.success(), "{}", text(&output.stderr));
    let after = it.wait_for("gain 2.5 applied", |s| {
        Instance::row(s, "camera")["probe"].as_f64() == Some(2.5)
    });
    let camera = Instance::row(&after, "camera");
    assert_eq!(camera["config_generation"], 2, "{camera}");
    assert_eq!(after["supervisor"]["config_generation"], 2);
    for name in NAMES {
        assert_eq!(
            Instance::pid(&after, name),
            Instance::pid(&before, name),
            "{name} restarted"
        );
        assert_eq!(Instance::row(&after, name)["restarts"], 0);
    }
    assert!(it.dapf(&["stop"]).status.success());
    it.assert_nothing_left(&[]);
}

#[test]
fn a_structural_key_restarts_exactly_one_process() {
    let it = Instance::new("structural");
    it.start();
    let before = it.status();
    it.write_config(&it.template().replace("rate_hz = 200.0", "rate_hz = 100.0"));
    let output = it.dapf(&["reload"]);
    assert!(output.status.success(), "{}", text(&output.stderr));
    let old_apf = Instance::pid(&before, "apf");
    let after = it.wait_for("apf restarted", |s| {
        Instance::pid(s, "apf") != old_apf && Instance::all_healthy(s)
    });
    for name in ["camera", "driver"] {
        assert_eq!(
            Instance::pid(&after, name),
            Instance::pid(&before, name),
            "{name} restarted"
        );
    }
    // The new apf runs at the new rate (its measured rate converges to 100 Hz).
    it.wait_for("apf at 100 Hz", |s| {
        Instance::row(s, "apf")["rate_hz"]
            .as_f64()
            .is_some_and(|r| (80.0..120.0).contains(&r))
    });
    assert!(it.dapf(&["stop"]).status.success());
    it.assert_nothing_left(&[old_apf]);
}

#[test]
fn a_broken_config_is_rejected_with_its_line_and_the_old_one_keeps_running() {
    let it = Instance::new("broken");
    it.start();
    let before = it.status();
    let good = it.template();
    let broken = good.replacen(
        "live = [\"camera_stage.gain\"]",
        "live = [\"camera_stage.gain\"]\nrestart = \"sometimes\"",
        1,
    );
    it.write_config(&broken.replace("gain = 1.0", "gain = 9.0"));
    let line = config_line(&it.config, "restart = \"sometimes\"");
    let expected = format!(
        "{}:{line}:1: processes.camera.restart: unknown variant \"sometimes\" (allowed: never, on-failure, always)",
        it.config.display()
    );

    let output = it.dapf(&["reload"]);
    assert!(!output.status.success());
    assert!(
        text(&output.stderr).contains(&expected),
        "expected {expected:?} in {}",
        text(&output.stderr)
    );
    let output = it.check();
    assert_eq!(output.status.code(), Some(2));
    assert!(
        text(&output.stderr).contains(&expected),
        "{}",
        text(&output.stderr)
    );

    // The watcher saw the file too and rejected it: nothing changed.
    let after = it.wait_for("watcher reload rejected", |s| {
        s["supervisor"]["last_reload"]
            .as_str()
            .is_some_and(|m| m.starts_with("rejected"))
    });
    let message = after["supervisor"]["last_reload"]
        .as_str()
        .unwrap_or_default();
    assert!(message.contains(&format!(":{line}:1: ")), "{message}");
    std::thread::sleep(Duration::from_millis(300));
    let after = it.status();
    assert!(Instance::all_healthy(&after), "{after:#}");
    assert_eq!(after["supervisor"]["config_generation"], 1);
    for name in NAMES {
        assert_eq!(Instance::pid(&after, name), Instance::pid(&before, name));
    }
    assert_eq!(Instance::row(&after, "camera")["probe"].as_f64(), Some(1.0));

    // The fixed file is accepted.
    it.write_config(&good);
    let output = it.check();
    assert!(output.status.success(), "{}", text(&output.stderr));
    assert!(it.dapf(&["stop"]).status.success());
    it.assert_nothing_left(&[]);
}

#[test]
fn a_start_up_failure_is_reported_with_its_reason_and_leaves_nothing() {
    let it = Instance::new("startfail");
    it.write_config(&it.template().replace(
        "[processes.driver]\nbinary = \"dapf-teststage\"",
        "[processes.driver]\nbinary = \"/bin/false\"",
    ));
    let output = it.dapf(&["start"]);
    assert_eq!(output.status.code(), Some(4));
    let stderr = text(&output.stderr);
    assert!(
        stderr.contains("start-up failed: driver: exited with status 1"),
        "{stderr}"
    );
    let start = Instant::now();
    while it.dapf(&["status"]).status.success() {
        assert!(
            start.elapsed() < WATCHDOG,
            "the failed supervisor keeps running"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    it.assert_nothing_left(&[]);
}

#[test]
fn the_processes_stop_when_the_supervisor_dies_and_a_new_start_cleans_up() {
    let it = Instance::new("orphans");
    it.start();
    let status = it.status();
    let supervisor = status["supervisor"]["pid"].as_i64().expect("pid") as i32;
    let pids: Vec<i32> = NAMES.iter().map(|n| Instance::pid(&status, n)).collect();
    kill(Pid::from_raw(supervisor), Signal::SIGKILL).expect("kill -9 supervisor");
    // Start again as soon as the supervisor looks dead (its main thread is a zombie or
    // gone), as someone restarting it by hand would: its other threads may still hold
    // its lock, and its stages, which got their parent-death signal, may still be
    // stopping. `dapf start` waits for both; it never signals the old stages.
    let start = Instant::now();
    while kill(Pid::from_raw(supervisor), None).is_ok() && !is_zombie(supervisor) {
        assert!(
            start.elapsed() < WATCHDOG,
            "the supervisor survives SIGKILL"
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    let stages_left = pids.iter().filter(|&&p| !is_zombie(p)).count();
    let restart = Instant::now();
    let output = it.start();
    println!(
        "restart with {stages_left} old stages still running: {} ms; {}",
        restart.elapsed().as_millis(),
        text(&output.stdout).lines().next().unwrap_or_default()
    );
    // The old stages stopped by themselves, before the new system started.
    for &pid in &pids {
        assert!(
            kill(Pid::from_raw(pid), None).is_err() || is_zombie(pid),
            "old stage {pid} runs alongside the new system"
        );
    }
    let status = it.status();
    assert!(Instance::all_healthy(&status), "{status:#}");
    let config = iceoryx2_config(&it.prefix).expect("iceoryx2 config");
    let census = list_nodes(&config);
    assert_eq!(census.dead, 0, "{census:?}");
    assert!(it.dapf(&["stop"]).status.success());
    it.assert_nothing_left(&pids);
    let output = it.dapf(&["stop"]);
    assert_eq!(output.status.code(), Some(3));
    assert!(text(&output.stderr).contains("no supervisor is running"));
}

#[test]
fn a_crashing_process_is_restarted_with_back_off_until_its_limit() {
    let it = Instance::new("crashloop");
    it.start();
    // apf now crashes 50 cycles (0.25 s) after each start: two restarts, then failed.
    let crashing = it
        .template()
        .replace("rate_hz = 200.0", "rate_hz = 200.0\nexit_after_cycles = 50")
        .replace(
            "depends_on = [\"camera\"]\nsections = [\"apf_stage\"]\nbackoff_initial_ms = 10",
            "depends_on = [\"camera\"]\nsections = [\"apf_stage\"]\nbackoff_initial_ms = 50\nmax_restarts = 2",
        );
    assert!(
        crashing.contains("max_restarts = 2"),
        "the template changed: the edit did not apply"
    );
    it.write_config(&crashing);
    let output = it.dapf(&["reload"]);
    assert!(output.status.success(), "{}", text(&output.stderr));
    let status = it.wait_for("apf failed", |s| {
        Instance::row(s, "apf")["state"] == "failed"
    });
    let apf = Instance::row(&status, "apf");
    assert_eq!(apf["restarts"], 2, "{apf}");
    assert!(
        apf["last_error"]
            .as_str()
            .is_some_and(|e| e.contains("exited with status 1") && e.contains("giving up")),
        "{apf}"
    );
    assert_eq!(apf["pid"], Value::Null);
    for name in ["camera", "driver"] {
        assert_eq!(Instance::row(&status, name)["state"], "healthy");
    }
    let config = iceoryx2_config(&it.prefix).expect("iceoryx2 config");
    assert_eq!(list_nodes(&config).dead, 0, "crashed nodes were cleaned up");
    assert!(it.dapf(&["stop"]).status.success());
    it.assert_nothing_left(&[]);
}

#[test]
fn foreground_start_and_logs() {
    let it = Instance::new("foreground");
    let mut child = Command::new(DAPF)
        .args(["start", "--foreground", "-c"])
        .arg(&it.config)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .expect("dapf start --foreground");
    let start = Instant::now();
    let running = loop {
        let output = it.dapf(&["status", "--json"]);
        if output.status.success() {
            let status: Value = serde_json::from_slice(&output.stdout).expect("status JSON");
            if status["supervisor"]["phase"] == "running" {
                break status;
            }
        }
        if start.elapsed() > WATCHDOG || child.try_wait().expect("try_wait").is_some() {
            let _ = child.kill();
            let _ = child.wait();
            panic!("foreground supervisor did not come up\n{}", it.logs());
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    assert_eq!(
        running["supervisor"]["pid"].as_i64(),
        Some(i64::from(child.id()))
    );
    let output = it.dapf(&["logs", "camera"]);
    assert!(output.status.success(), "{}", text(&output.stderr));
    assert!(
        text(&output.stdout).contains("camera starting"),
        "{}",
        text(&output.stdout)
    );
    let output = it.dapf(&["logs"]);
    assert!(
        text(&output.stdout).contains("all 3 processes healthy"),
        "{}",
        text(&output.stdout)
    );
    assert!(it.dapf(&["stop"]).status.success());
    let start = Instant::now();
    let exit = loop {
        if let Some(exit) = child.try_wait().expect("try_wait") {
            break exit;
        }
        if start.elapsed() > WATCHDOG {
            let _ = child.kill();
            let _ = child.wait();
            panic!("foreground supervisor did not exit");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    assert!(exit.success(), "{exit}");
    it.assert_nothing_left(&[]);
}
