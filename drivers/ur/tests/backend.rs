//! The `ur` backend against the simulated controller, in one process over loopback: the
//! script upload, the reverse connection, commands moving the arm, the deadman, a
//! protective stop and the re-upload after its unlock, a lost RTDE stream.

mod common;

use std::io::{BufRead, BufReader, Write};
use std::net::TcpStream;
use std::thread;
use std::time::{Duration, Instant};

use dapf_driver::{
    BackendKind, DriverConfig, HardwareBackend, RobotCommand, RobotHold, RobotState,
};
use dapf_ur::rtde::{decode_server, encode_client, frame, ClientPackage, ServerPackage};
use dapf_ur::sim::Fault;
use dapf_ur::{UrBackend, UrSim};

fn setup(base: u16) -> (UrSim, DriverConfig) {
    common::loopback(base, 0.2)
}

/// Runs the backend at 500 Hz for at most `timeout`, writing `dq` every cycle (None:
/// nothing), until `until` holds for the state read.
fn cycle(
    b: &mut UrBackend,
    timeout: Duration,
    dq: Option<[f64; 6]>,
    mut until: impl FnMut(&RobotState) -> bool,
) -> Option<RobotState> {
    let start = Instant::now();
    let mut state = RobotState::default();
    while start.elapsed() < timeout {
        let t = dapf_ur::backend::monotonic_ns();
        b.read(t, 0.002, &mut state).expect("read");
        if until(&state) {
            return Some(state);
        }
        if let Some(dq) = dq {
            let cmd = RobotCommand {
                q: state.q,
                dq,
                ddq: [0.0; 6],
            };
            b.write(t, 0.002, &cmd).expect("write");
        }
        thread::sleep(Duration::from_millis(2));
    }
    None
}

fn dashboard(port: u16, cmd: &str) -> String {
    let s = TcpStream::connect(("127.0.0.1", port)).expect("dashboard");
    let mut r = BufReader::new(s);
    let mut line = String::new();
    r.read_line(&mut line).expect("welcome");
    r.get_mut()
        .write_all(format!("{cmd}\n").as_bytes())
        .expect("send");
    line.clear();
    r.read_line(&mut line).expect("answer");
    line.trim_end().to_owned()
}

/// The script is uploaded, connects back, commands move the arm at the commanded speed,
/// and when the commands stop the deadman stops the arm within the timeout plus the
/// stop time.
#[test]
fn commands_move_the_arm_and_the_deadman_stops_it() {
    let (sim, cfg) = setup(32004);
    let mut b = UrBackend::new(&cfg);
    b.configure().expect("configure");
    b.activate().expect("activate");
    let ready = cycle(&mut b, Duration::from_secs(5), Some([0.0; 6]), |s| {
        s.hold.is_none()
    });
    assert!(
        ready.is_some(),
        "the script did not connect: {:?}",
        sim.snapshot()
    );
    let q0 = sim.snapshot().q[0];
    let t0 = Instant::now();
    cycle(
        &mut b,
        Duration::from_millis(1000),
        Some([0.2, 0.0, 0.0, 0.0, 0.0, -0.1]),
        |_| false,
    );
    let moved = sim.snapshot();
    let secs = t0.elapsed().as_secs_f64();
    let dq0 = (moved.q[0] - q0) / secs;
    eprintln!("joint 1 moved at {dq0:.4} rad/s over {secs:.3} s (0.2 commanded)");
    assert!((dq0 - 0.2).abs() < 0.02, "joint 1 at {dq0} rad/s");
    assert!(
        (moved.qd[5] + 0.1).abs() < 0.01,
        "joint 6 at {} rad/s",
        moved.qd[5]
    );
    // No more commands: the deadman.
    let stop_at = Instant::now();
    let deadline = Duration::from_millis(u64::from(cfg.ur.command_timeout_ms))
        + Duration::from_secs_f64(0.2 / 10.0)
        + Duration::from_millis(100);
    loop {
        let s = sim.snapshot();
        if s.deadman_stops == 1 && s.qd.iter().all(|v| v.abs() < 1e-3) {
            eprintln!(
                "arm at rest {:.0} ms after the last command",
                stop_at.elapsed().as_secs_f64() * 1e3
            );
            assert!(
                stop_at.elapsed() < deadline,
                "stopped after {:?}",
                stop_at.elapsed()
            );
            break;
        }
        assert!(
            stop_at.elapsed() < Duration::from_secs(2),
            "the deadman did not stop the arm: {s:?}"
        );
        thread::sleep(Duration::from_millis(1));
    }
    b.deactivate().expect("deactivate");
}

/// A protective stop holds the driver (`ProtectiveStop`), ends the program; after the
/// unlock the backend sends the script again and the arm takes commands.
#[test]
fn a_protective_stop_holds_until_unlocked_then_the_script_returns() {
    let (sim, cfg) = setup(32104);
    let mut b = UrBackend::new(&cfg);
    b.configure().expect("configure");
    b.activate().expect("activate");
    assert!(cycle(&mut b, Duration::from_secs(5), Some([0.0; 6]), |s| s
        .hold
        .is_none())
    .is_some());
    sim.inject(Fault::ProtectiveStop);
    let held = cycle(&mut b, Duration::from_secs(1), Some([0.1; 6]), |s| {
        s.hold.is_some()
    });
    assert_eq!(held.and_then(|s| s.hold), Some(RobotHold::ProtectiveStop));
    thread::sleep(Duration::from_millis(300));
    assert_eq!(
        dashboard(32105, "unlock protective stop"),
        "Protective stop releasing"
    );
    let back = cycle(&mut b, Duration::from_secs(6), Some([0.0; 6]), |s| {
        s.hold.is_none()
    });
    assert!(
        back.is_some(),
        "no program after the unlock: {:?}",
        sim.snapshot()
    );
    assert_eq!(sim.snapshot().programs, 2);
}

/// Dropped RTDE packages make the state stale (`StateStale`) and it recovers when they
/// flow again.
#[test]
fn a_lost_rtde_stream_holds_and_recovers() {
    let (sim, cfg) = setup(32204);
    let mut b = UrBackend::new(&cfg);
    b.configure().expect("configure");
    b.activate().expect("activate");
    assert!(cycle(&mut b, Duration::from_secs(5), Some([0.0; 6]), |s| s
        .hold
        .is_none())
    .is_some());
    sim.inject(Fault::DropRtde(100));
    let stale = cycle(&mut b, Duration::from_secs(1), Some([0.0; 6]), |s| {
        s.hold.is_some()
    });
    assert_eq!(stale.and_then(|s| s.hold), Some(RobotHold::StateStale));
    let back = cycle(&mut b, Duration::from_secs(3), Some([0.0; 6]), |s| {
        s.hold.is_none()
    });
    assert!(back.is_some());
}

/// No controller: `configure` fails within the connect timeout, naming the host and what
/// failed.
#[test]
fn no_controller_fails_configure_with_the_reason() {
    let mut cfg = DriverConfig {
        backend: BackendKind::Ur,
        ..DriverConfig::default()
    };
    cfg.ur.host = "127.0.0.1".into();
    cfg.ur.rtde_port = 32304;
    cfg.ur.reverse_port = 32307;
    cfg.ur.connect_timeout_ms = 300;
    let mut b = UrBackend::new(&cfg);
    let e = b.configure().expect_err("nothing listens");
    let msg = e.to_string();
    assert!(
        msg.contains("driver.ur.host = 127.0.0.1") && msg.contains("127.0.0.1:32304"),
        "{msg}"
    );
}

/// Sends one client package on `s` and returns the next reply's bytes.
fn exchange(s: &mut TcpStream, pkg: &ClientPackage<'_>) -> Vec<u8> {
    use std::io::Read;
    let mut out = Vec::new();
    encode_client(pkg, &mut out).expect("encode");
    s.write_all(&out).expect("send");
    let mut buf = vec![0u8; 4096];
    let mut len = 0;
    loop {
        if let Some((_, _, n)) = frame(&buf[..len]).expect("frame") {
            return buf[..n].to_vec();
        }
        len += s.read(&mut buf[len..]).expect("receive");
    }
}

/// The simulator's RTDE server: an output it does not have is `NOT_FOUND` (recipe 0), an
/// input another client set up is `IN_USE`, and it is free again once that client left.
#[test]
fn the_simulator_answers_not_found_and_in_use() {
    let (_sim, _cfg) = setup(32504);
    let connect = || {
        let mut s = TcpStream::connect(("127.0.0.1", 32504)).expect("RTDE");
        let v = exchange(
            &mut s,
            &ClientPackage::RequestProtocolVersion { version: 2 },
        );
        assert_eq!(
            decode_server(&v),
            Ok(ServerPackage::ProtocolVersion { accepted: true })
        );
        s
    };
    let mut a = connect();
    let reply = exchange(
        &mut a,
        &ClientPackage::SetupOutputs {
            frequency: 125.0,
            names: "timestamp,joint_temperatures,actual_q,",
        },
    );
    assert_eq!(
        decode_server(&reply),
        Ok(ServerPackage::OutputSetup {
            recipe_id: 0,
            types: "DOUBLE,NOT_FOUND,VECTOR6D"
        })
    );
    let names = "input_int_register_24,speed_slider_fraction";
    let reply = exchange(&mut a, &ClientPackage::SetupInputs { names });
    assert_eq!(
        decode_server(&reply),
        Ok(ServerPackage::InputSetup {
            recipe_id: 2,
            types: "INT32,DOUBLE"
        })
    );
    let mut b = connect();
    let reply = exchange(
        &mut b,
        &ClientPackage::SetupInputs {
            names: "speed_slider_fraction",
        },
    );
    assert_eq!(
        decode_server(&reply),
        Ok(ServerPackage::InputSetup {
            recipe_id: 0,
            types: "IN_USE"
        })
    );
    drop(a);
    let deadline = Instant::now() + Duration::from_secs(2);
    loop {
        let reply = exchange(
            &mut b,
            &ClientPackage::SetupInputs {
                names: "speed_slider_fraction",
            },
        );
        if let Ok(ServerPackage::InputSetup {
            recipe_id,
            types: "DOUBLE",
        }) = decode_server(&reply)
        {
            assert!(recipe_id >= 2);
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the input stayed in use after its client left"
        );
        thread::sleep(Duration::from_millis(20));
    }
}
