//! The driver loop on the `ur` backend against `dapf ur sim`'s controller, over loopback,
//! beside the same loop on the `sim` backend, in one run:
//!
//! - latency from an RTDE state's arrival (the backend's RTDE thread, `CLOCK_MONOTONIC`)
//!   to the command computed from it being written to the reverse-interface socket, and
//!   to its receipt by the controller (the simulator's script model); it is the state's
//!   age at the cycle's start (the phase between the controller's 500 Hz and the
//!   driver's, constant within a run, anywhere in one period from run to run) plus the
//!   cycle start → socket time, both reported;
//! - the driver cycle's own time (read, core step, write);
//! - the loop's wake-up latency (actual − programmed start of each 2 ms cycle) with the
//!   `ur` backend, then with the `sim` backend, and `cyclictest` (Debian `rt-tests`) at
//!   the same rate and priority over both.
//!
//! `cargo bench -p dapf-ur --bench ur_loop` (`DAPF_BENCH_SECONDS`, default 20: the time of
//! each backend). SCHED_FIFO 80 and mlockall when allowed (as root), else normal
//! scheduling (said in the output). Without `--bench` (as `cargo test --benches` runs it)
//! it does nothing.

use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use dapf_driver::{DriverConfig, HardwareBackend, SimBackend, TaskConfig};
use dapf_ipc_types::{ApfCommand, ControllerKind, SampleHeader};
use dapf_pipeline::DriverCycle;
use dapf_runtime::{apply_rt, monotonic_ns, PeriodicClock, RtRequest};
use dapf_ur::{UrBackend, UrSim};

#[path = "../tests/common/mod.rs"]
mod common;

const RATE_HZ: f64 = 500.0;
const PRIORITY: u8 = 80;

fn stats(v: &mut [f64]) -> (f64, f64, f64) {
    v.sort_by(f64::total_cmp);
    let at = |q: f64| v[((v.len() - 1) as f64 * q).round() as usize];
    (at(0.5), at(0.99), v[v.len() - 1])
}

fn row(what: &str, v: &mut [f64]) {
    if v.is_empty() {
        println!("  {what:<52} no samples");
        return;
    }
    let (m, p, x) = stats(v);
    println!(
        "  {what:<52} {m:>9.1} {p:>9.1} {x:>9.1} us  (n = {})",
        v.len()
    );
}

fn command(k: u64, t: u64) -> ApfCommand {
    ApfCommand::from_slices(
        SampleHeader::origin(k, t),
        ControllerKind::DApf,
        &[0.0; 6],
        &[-4.0; 6],
        &[4.0; 6],
        0.0,
        false,
    )
    .expect("command")
}

#[derive(Default)]
struct Figures {
    wake_us: Vec<f64>,
    cycle_us: Vec<f64>,
    to_socket_us: Vec<f64>,
    cycle_to_socket_us: Vec<f64>,
    to_robot_us: Vec<f64>,
    state_age_us: Vec<f64>,
}

/// One block of `secs` on `cycle`; `after` runs after each cycle (at time `t`).
fn block<B: HardwareBackend>(
    cycle: &mut DriverCycle<B>,
    secs: f64,
    f: &mut Figures,
    mut after: impl FnMut(&DriverCycle<B>, u64, &mut Figures),
) {
    let mut clock = PeriodicClock::new((1e9 / RATE_HZ) as u64);
    let end = Instant::now() + Duration::from_secs_f64(secs);
    let mut k = 0;
    while Instant::now() < end {
        let tick = clock.wait();
        let t = monotonic_ns();
        f.wake_us.push((t - tick.release_ns) as f64 / 1e3);
        k += 1;
        cycle.read(t).expect("read");
        cycle.control(t, Some(&command(k, t))).expect("control");
        f.cycle_us.push((monotonic_ns() - t) as f64 / 1e3);
        after(cycle, t, f);
    }
}

/// After a cycle on the `ur` backend at `t`: the age of the state it used, and when its
/// command reached the socket and the controller (waiting at most 1.5 ms).
fn command_path(sim: &UrSim, cycle: &DriverCycle<UrBackend>, t: u64, f: &mut Figures) {
    let recv = cycle.backend().ur_state().recv_ns;
    f.state_age_us.push(t.saturating_sub(recv) as f64 / 1e3);
    let wait_end = t + 1_500_000;
    let mut on_socket = None;
    while monotonic_ns() < wait_end {
        if let Some((_, stamp, at)) = cycle.backend().last_sent() {
            if stamp == t {
                on_socket = Some(at);
                break;
            }
        }
        // Every thread here runs SCHED_FIFO at one priority: spinning would keep the
        // reverse thread off this core.
        std::thread::yield_now();
    }
    let Some(at) = on_socket else { return };
    f.to_socket_us.push(at.saturating_sub(recv) as f64 / 1e3);
    f.cycle_to_socket_us.push(at.saturating_sub(t) as f64 / 1e3);
    while monotonic_ns() < wait_end {
        let s = sim.snapshot();
        if s.last_command_ns >= at {
            f.to_robot_us
                .push(s.last_command_ns.saturating_sub(recv) as f64 / 1e3);
            break;
        }
        std::thread::yield_now();
    }
}

fn cyclictest(secs: u64, hist: &std::path::Path) -> Option<Child> {
    Command::new("cyclictest")
        .args([
            "-m",
            "-p",
            &PRIORITY.to_string(),
            "-i",
            "2000",
            "-t",
            "1",
            "-q",
            "-h",
            "4000",
        ])
        .arg(format!("--histfile={}", hist.display()))
        .arg(format!("-D{secs}"))
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .ok()
}

/// p50, p99, max of a cyclictest histogram file (µs buckets).
fn histogram(path: &std::path::Path) -> Option<(f64, f64, f64, u64)> {
    let text = std::fs::read_to_string(path).ok()?;
    let mut buckets = Vec::new();
    let mut max = 0.0;
    for line in text.lines() {
        if let Some(m) = line.strip_prefix("# Max Latencies:") {
            max = m.split_whitespace().next()?.parse().ok()?;
        }
        if line.starts_with('#') {
            continue;
        }
        let mut it = line.split_whitespace();
        let (Some(us), Some(n)) = (it.next(), it.next()) else {
            continue;
        };
        buckets.push((us.parse::<f64>().ok()?, n.parse::<u64>().ok()?));
    }
    let total: u64 = buckets.iter().map(|b| b.1).sum();
    let pct = |q: f64| {
        let want = (total as f64 * q).ceil() as u64;
        let mut seen = 0;
        buckets
            .iter()
            .find(|b| {
                seen += b.1;
                seen >= want
            })
            .map_or(0.0, |b| b.0)
    };
    Some((pct(0.5), pct(0.99), max, total))
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let secs: f64 = std::env::var("DAPF_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20.0);
    let rt = apply_rt(&RtRequest {
        priority: PRIORITY,
        cpus: Vec::new(),
        mlock: true,
    });
    let base = 33004;
    let (sim, ur_cfg) = common::loopback(base, 5.0);
    let task = TaskConfig::default();
    let model = dapf_kinematics::builtin("ur10e").expect("model");
    let sim_cfg = DriverConfig::default();
    let mut ur =
        DriverCycle::new(ur_cfg.clone(), &task, &model, UrBackend::new(&ur_cfg)).expect("ur cycle");
    let mut local = DriverCycle::new(
        sim_cfg.clone(),
        &task,
        &model,
        SimBackend::new(&sim_cfg.sim, task.home).expect("sim backend"),
    )
    .expect("sim cycle");
    // Until the control script is connected.
    let mut warm = Figures::default();
    let start = Instant::now();
    while ur.state().hold.is_some() && start.elapsed() < Duration::from_secs(10) {
        block(&mut ur, 0.1, &mut warm, |_, _, _| {});
    }
    assert!(
        ur.state().hold.is_none(),
        "the control script did not connect: {:?}",
        sim.snapshot()
    );
    let hist = std::env::temp_dir().join(format!("dapf-ur-bench-ct-{}.txt", std::process::id()));
    let ct = cyclictest((2.0 * secs).ceil() as u64, &hist);
    let (mut fu, mut fs) = (Figures::default(), Figures::default());
    // One phase per backend: a pause of the ur loop longer than the command timeout would
    // end the control script (its deadman).
    let programs = sim.snapshot().programs;
    block(&mut ur, secs, &mut fu, |c, t, f| {
        command_path(&sim, c, t, f)
    });
    let s = sim.snapshot();
    let (programs, deadman) = (s.programs - programs, s.deadman_stops);
    block(&mut local, secs, &mut fs, |_, _, _| {});
    let ct_result = ct
        .and_then(|mut c| c.wait().ok())
        .and_then(|_| histogram(&hist));
    let _ = std::fs::remove_file(&hist);
    println!(
        "ur_loop: driver loop at {RATE_HZ} Hz, {:.0} s on the ur backend, then {:.0} s on the sim backend \
         ({programs} control-script restarts, {deadman} deadman stops); {}",
        secs,
        secs,
        if rt.messages.is_empty() {
            format!("SCHED_FIFO {PRIORITY}, mlockall")
        } else {
            format!("real-time set-up refused ({}): normal scheduling", rt.messages.join("; "))
        }
    );
    println!("  {:<52} {:>9} {:>9} {:>9}", "", "median", "p99", "max");
    row(
        "ur: RTDE state arrival -> command on the socket",
        &mut fu.to_socket_us,
    );
    row(
        "ur: RTDE state arrival -> command at the controller",
        &mut fu.to_robot_us,
    );
    row(
        "ur: cycle start -> command on the socket",
        &mut fu.cycle_to_socket_us,
    );
    row(
        "ur: age of the state at the cycle's start",
        &mut fu.state_age_us,
    );
    row("ur: driver cycle (read, core, write)", &mut fu.cycle_us);
    row("sim: driver cycle (read, core, write)", &mut fs.cycle_us);
    row("ur: wake-up latency of the loop", &mut fu.wake_us);
    row("sim: wake-up latency of the loop", &mut fs.wake_us);
    match ct_result {
        Some((p50, p99, max, n)) => println!(
            "  {:<52} {p50:>9.1} {p99:>9.1} {max:>9.1} us  (n = {n})",
            format!("cyclictest -p {PRIORITY} -i 2000, same window")
        ),
        None => println!("  cyclictest: not run (Debian: apt install rt-tests)"),
    }
    sim.stop();
}
