//! `dapf ur sim | check | dashboard | script` from the outside, on ports of their own
//! (the standard ones belong to `tests/ur_e2e.rs`): the simulator starts and stops on
//! SIGTERM, `check` says ready (exit 0) or not reachable (exit 3), the dashboard answers
//! and takes a fault, `check` then says not ready (exit 1) naming the protective stop,
//! `script` prints a control script the simulator's parser accepts.

mod common;

/// What `tests/common` expects of its test binary (this test starts no instance).
const CONFIG: &str = "";
const NAMES: [&str; 0] = [];

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::time::Duration;

use common::{run_with_watchdog, text, DAPF};
use dapf_ur::script::ScriptParams;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

struct Sim(Child);

impl Drop for Sim {
    fn drop(&mut self) {
        let _ = kill(Pid::from_raw(self.0.id() as i32), Signal::SIGKILL);
        let _ = self.0.wait();
    }
}

fn dapf(args: &[&str]) -> std::process::Output {
    run_with_watchdog(Command::new(DAPF).args(args))
}

#[test]
fn ur_tools_from_the_command_line() {
    let mut child = Command::new(DAPF)
        .args([
            "ur",
            "sim",
            "--rtde-port",
            "34004",
            "--dashboard-port",
            "34005",
            "--primary-port",
            "34006",
        ])
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("dapf ur sim");
    let mut banner = String::new();
    BufReader::new(child.stdout.take().expect("stdout"))
        .read_line(&mut banner)
        .expect("banner");
    assert!(
        banner.starts_with("dapf ur sim:") && banner.contains("127.0.0.1:34004"),
        "{banner}"
    );
    let mut sim = Sim(child);

    let out = dapf(&[
        "ur",
        "check",
        "127.0.0.1",
        "--rtde-port",
        "34004",
        "--dashboard-port",
        "34005",
    ]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}{}", text(&out.stderr));
    for needle in [
        "controller version      5.15.0.0",
        "robot mode              RUNNING",
        "RTDE round trip",
        "ready",
    ] {
        assert!(stdout.contains(needle), "{needle}: {stdout}");
    }

    let out = dapf(&[
        "ur",
        "dashboard",
        "127.0.0.1",
        "robotmode",
        "--port",
        "34005",
    ]);
    assert_eq!(text(&out.stdout).trim(), "Robotmode: RUNNING");
    let out = dapf(&[
        "ur",
        "dashboard",
        "127.0.0.1",
        "sim protective stop",
        "--port",
        "34005",
    ]);
    assert_eq!(text(&out.stdout).trim(), "protective stop");
    std::thread::sleep(Duration::from_millis(50));
    let out = dapf(&[
        "ur",
        "check",
        "127.0.0.1",
        "--rtde-port",
        "34004",
        "--dashboard-port",
        "34005",
    ]);
    let stdout = text(&out.stdout);
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(
        stdout.contains("not ready: robot in protective stop"),
        "{stdout}"
    );

    // SIGTERM ends the simulator cleanly.
    kill(Pid::from_raw(sim.0.id() as i32), Signal::SIGTERM).expect("SIGTERM");
    let status = sim.0.wait().expect("wait");
    assert!(status.success(), "{status:?}");

    let out = dapf(&[
        "ur",
        "check",
        "127.0.0.1",
        "--rtde-port",
        "34004",
        "--dashboard-port",
        "34005",
    ]);
    assert_eq!(out.status.code(), Some(3), "{}", text(&out.stdout));
    assert!(
        text(&out.stdout).contains("not reachable"),
        "{}",
        text(&out.stdout)
    );

    let config = concat!(env!("CARGO_MANIFEST_DIR"), "/../config/ur10e-ursim.toml");
    let out = dapf(&["ur", "script", "-c", config, "--reverse-host", "10.1.2.3"]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    let params = ScriptParams::parse(&text(&out.stdout)).expect("a dapf control script");
    assert_eq!(params.host, "10.1.2.3");
    assert_eq!(params.port, 50001);
    let out = dapf(&["ur", "script", "-c", config]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        text(&out.stderr).contains("--reverse-host"),
        "{}",
        text(&out.stderr)
    );
}
