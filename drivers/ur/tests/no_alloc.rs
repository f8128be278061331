//! No heap allocation in the driver loop on the `ur` backend: the driver's cycle
//! (`dapf_pipeline::DriverCycle`: backend read, core step, backend write) against the
//! simulated controller over loopback, at 500 Hz on the real clock, counted by the
//! counting allocator on the driver's thread, while it tracks the task (commands going
//! out through the reverse interface) and through a protective stop (held).

use std::thread;
use std::time::Duration;

use dapf_driver::{DriveMode, RobotHold, StopReason, TaskConfig};
use dapf_ipc_types::{ApfCommand, ControllerKind, SampleHeader};
use dapf_pipeline::DriverCycle;
use dapf_testkit::{count_thread_allocations, CountingAlloc};
use dapf_ur::backend::monotonic_ns;
use dapf_ur::sim::Fault;
use dapf_ur::UrBackend;

mod common;

#[global_allocator]
static A: CountingAlloc = CountingAlloc;

#[test]
fn the_driver_loop_on_the_ur_backend_allocates_nothing() {
    let (sim, cfg) = common::loopback(32404, 5.0);
    let task = TaskConfig::default();
    let model = dapf_kinematics::builtin("ur10e").expect("model");
    let backend = UrBackend::new(&cfg);
    let mut cycle = DriverCycle::new(cfg, &task, &model, backend).expect("driver cycle");
    let mut command = ApfCommand::from_slices(
        SampleHeader::origin(0, 0),
        ControllerKind::DApf,
        &[0.0; 6],
        &[-4.0; 6],
        &[4.0; 6],
        0.0,
        false,
    )
    .expect("command");
    let mut k = 0;
    let mut step = |cycle: &mut DriverCycle<UrBackend>| {
        k += 1;
        let t = monotonic_ns();
        command.header = SampleHeader::origin(k, t);
        cycle.read(t).expect("read");
        cycle.control(t, Some(&command)).expect("control");
        thread::sleep(Duration::from_millis(2));
    };
    // Until the control script is connected and the program plays.
    for _ in 0..2500 {
        step(&mut cycle);
        if cycle.state().hold.is_none() && cycle.output().mode == DriveMode::Tracking {
            break;
        }
    }
    assert_eq!(
        cycle.state().hold,
        None,
        "the robot takes commands: {:?}",
        sim.snapshot()
    );
    let ((), tracking) = count_thread_allocations(|| (0..1000).for_each(|_| step(&mut cycle)));
    let sent = cycle.backend().last_sent().map_or(0, |s| s.0);
    assert_eq!(cycle.output().mode, DriveMode::Tracking);
    sim.inject(Fault::ProtectiveStop);
    let ((), held) = count_thread_allocations(|| (0..500).for_each(|_| step(&mut cycle)));
    assert_eq!(cycle.state().hold, Some(RobotHold::ProtectiveStop));
    assert_eq!(
        cycle.output().mode,
        DriveMode::Stopped(StopReason::Robot(RobotHold::ProtectiveStop))
    );
    // The allocator counts (a count of 0 must mean something).
    let ((), probe) = count_thread_allocations(|| drop(std::hint::black_box(Box::new(1u64))));
    assert_eq!(probe, 1);
    println!(
        "allocations: {tracking} in 1000 tracking cycles ({sent} commands sent), {held} in 500 cycles \
         of a protective stop"
    );
    assert_eq!(tracking, 0);
    assert_eq!(held, 0);
    assert!(sent > 500, "commands went out: {sent}");
}
