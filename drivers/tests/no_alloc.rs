//! No heap allocation in `DriverCore::step` (nor in the simulated backend's read/write)
//! after construction: a counting global allocator over >= 10 000 cycles of tracking, a
//! stale-command stop, a resume, live retuning, a repulsion and its re-join segment, and a
//! shutdown stop.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

mod common;

use common::{free, setup};
use dapf_driver::{
    DriveMode, DriverConfig, DriverCore, DriverInput, DriverOutput, HardwareBackend, RobotCommand,
    RobotState, SimBackend, StopReason,
};
use dapf_testkit::{count_thread_allocations, CountingAlloc};

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn driver_cycle_allocates_nothing_after_warm_up() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = SimBackend::new(&cfg.sim, tc.home).unwrap();
    robot.configure().unwrap();
    robot.activate().unwrap();
    let slow = DriverConfig {
        speed_scale: 0.5,
        ..DriverConfig::default()
    };
    let dt = cfg.dt_s();
    let dt_ns = 2_000_000u64;
    let mut state = RobotState::default();
    let mut out = DriverOutput::default();
    let mut modes = [0usize; 4]; // tracking, stopping(stale), stopped(stale), stopped(shutdown)
    let mut rejoining = 0usize;
    let mut last_fresh = 0u64;
    let total = 14_000u64;
    let mut cycle = |k: u64| {
        let t_ns = k * dt_ns;
        // Cycles 3000..4000: the APF is silent (stale after 50 ms); fresh otherwise.
        if !(3000..4000).contains(&k) {
            last_fresh = t_ns;
        }
        if k == 6000 {
            core.apply_config(&slow).unwrap();
        }
        if k == 12_000 {
            core.request_stop();
        }
        robot.read(t_ns, dt, &mut state).unwrap();
        let mut apf = free(last_fresh);
        // Cycles 8000..8250: a repulsion pushes the arm off the path, then a re-join.
        if (8000..8250).contains(&k) {
            apf.q_dot_rep = [0.3, -0.3, 0.4, 0.0, 0.0, 0.0];
        }
        let input = DriverInput {
            t_ns,
            measured_q: state.q,
            measured_dq: state.dq,
            apf: Some(apf),
            robot_hold: None,
        };
        core.step(&task, &input, &mut out);
        let cmd = RobotCommand {
            q: out.q_cmd,
            dq: out.dq_cmd,
            ddq: out.ddq_cmd,
        };
        robot.write(t_ns, dt, &cmd).unwrap();
        rejoining += usize::from(out.rejoining);
        match out.mode {
            DriveMode::Tracking => modes[0] += 1,
            DriveMode::Stopping(StopReason::StaleCommand) => modes[1] += 1,
            DriveMode::Stopped(StopReason::StaleCommand) => modes[2] += 1,
            DriveMode::Stopped(StopReason::Shutdown) => modes[3] += 1,
            _ => {}
        }
    };
    // Warm-up, then every allocation of this thread counts: the driver and the simulated
    // backend run on the caller's thread (a process-wide count would also see libtest's
    // main thread allocate as it starts waiting for this test).
    (0..100).for_each(&mut cycle);
    let ((), allocations) = count_thread_allocations(|| (100..total).for_each(&mut cycle));
    println!("modes {modes:?}, re-join cycles {rejoining}, allocations {allocations}");
    assert!(modes.iter().all(|m| *m > 0), "every phase ran: {modes:?}");
    // After the repulsion the arm re-joins the path with a planned segment.
    assert!(rejoining > 0);
    assert!(modes[0] > 10_000);
    assert_eq!(allocations, 0);
}
