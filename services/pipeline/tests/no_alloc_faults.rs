//! No heap allocation in [`DriverCycle`]'s handling of backend errors after construction:
//! a counting global allocator over a retry burst, a retry storm with its controlled stop
//! and deactivation, reads while deactivated, and a fatal error with the calls after it.
//! (`drivers/tests/no_alloc.rs` covers the core and the simulated backend.)

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use dapf_driver::{
    BackendError, BackendErrorKind, BackendOp, DriverConfig, HardwareBackend, Lifecycle,
    RobotCommand, RobotState, Severity, SimBackend, TaskConfig,
};
use dapf_ipc_types::{ApfCommand, ControllerKind, SampleHeader};
use dapf_pipeline::{BackendStatus, DriverCycle};

thread_local! {
    static ALLOCATIONS: Cell<usize> = const { Cell::new(0) };
}

/// The system allocator, counting the allocations of the current thread.
struct Counting;

// SAFETY: every method forwards to `System` with the caller's arguments; counting touches
// only a const-initialised thread-local `Cell`, which does not allocate.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: the caller upholds `GlobalAlloc::alloc`'s contract.
        unsafe { System.alloc(layout) }
    }

    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: as for `alloc`.
        unsafe { System.alloc_zeroed(layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        let _ = ALLOCATIONS.try_with(|n| n.set(n.get() + 1));
        // SAFETY: `ptr` came from this allocator, i.e. from `System`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from this allocator, i.e. from `System`.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static A: Counting = Counting;

fn allocations() -> usize {
    ALLOCATIONS.with(Cell::get)
}

const DT_NS: u64 = 2_000_000;

/// The simulated robot; reads fail with `Retry` in cycles 500..=504 and 1000..=1100, writes
/// in 700..=704, and the read of cycle 1500 is fatal. Records nothing.
struct Scheduled(SimBackend);

fn failure(op: BackendOp, k: u64) -> Option<BackendError> {
    let severity = match (op, k) {
        (BackendOp::Read, 500..=504 | 1000..=1100) | (BackendOp::Write, 700..=704) => {
            Severity::Retry
        }
        (BackendOp::Read, 1500) => Severity::Fatal,
        _ => return None,
    };
    Some(BackendError {
        severity,
        kind: BackendErrorKind::Communication {
            op,
            reason: "scheduled test failure",
        },
    })
}

impl HardwareBackend for Scheduled {
    fn configure(&mut self) -> Result<(), BackendError> {
        self.0.configure()
    }
    fn activate(&mut self) -> Result<(), BackendError> {
        self.0.activate()
    }
    fn deactivate(&mut self) -> Result<(), BackendError> {
        self.0.deactivate()
    }
    fn on_error(&mut self) -> Result<(), BackendError> {
        self.0.on_error()
    }
    fn lifecycle(&self) -> Lifecycle {
        self.0.lifecycle()
    }
    fn read(&mut self, t_ns: u64, dt_s: f64, state: &mut RobotState) -> Result<(), BackendError> {
        self.0.read(t_ns, dt_s, state)?;
        failure(BackendOp::Read, t_ns / DT_NS).map_or(Ok(()), Err)
    }
    fn write(&mut self, t_ns: u64, dt_s: f64, cmd: &RobotCommand) -> Result<(), BackendError> {
        if let Some(e) = failure(BackendOp::Write, t_ns / DT_NS) {
            return Err(e);
        }
        self.0.write(t_ns, dt_s, cmd)
    }
}

#[test]
fn backend_fault_handling_allocates_nothing() {
    let cfg = DriverConfig::default();
    let task_cfg = TaskConfig::default();
    let model = dapf_kinematics::builtin("ur10e").unwrap();
    let backend = Scheduled(SimBackend::new(&cfg.sim, task_cfg.home).unwrap());
    let mut cycle = DriverCycle::new(cfg, &task_cfg, &model, backend).unwrap();
    let mut command = ApfCommand::from_slices(
        SampleHeader::origin(0, 0),
        ControllerKind::DApf,
        &[0.0; 6],
        &[-4.0; 6],
        &[4.0; 6],
        0.0,
        false,
    )
    .unwrap();
    let mut seen = [0usize; 5]; // active, retrying, stopping, deactivated, failed
    let mut errors = 0usize;
    let mut step = |k: u64| {
        let t_ns = k * DT_NS;
        command.header = SampleHeader::origin(k, t_ns);
        let result = cycle
            .read(t_ns)
            .and_then(|_| cycle.control(t_ns, Some(&command)));
        errors += usize::from(result.is_err());
        seen[match cycle.backend_health().status {
            BackendStatus::Active => 0,
            BackendStatus::Retrying => 1,
            BackendStatus::Stopping => 2,
            BackendStatus::Deactivated => 3,
            BackendStatus::Failed => 4,
        }] += 1;
    };
    (1..100).for_each(&mut step);
    // The allocator counts (a count of 0 must mean something).
    let probe = allocations();
    drop(std::hint::black_box(Box::new(0_u64)));
    assert_eq!(allocations(), probe + 1);
    let before = allocations();
    (100..2000).for_each(&mut step);
    let allocated = allocations() - before;
    println!("statuses {seen:?}, errors {errors}, allocations {allocated}");
    assert!(
        seen.iter().all(|n| *n > 0),
        "every status was reached: {seen:?}"
    );
    assert_eq!(errors, 500, "the fatal cycle and every one after it");
    assert_eq!(allocated, 0);
}
