//! Backend faults (docs/safety.md, "Backend faults"): a hardware backend that fails on a
//! schedule — the simulated robot of the driver process underneath — wrapped in the real
//! [`DriverCycle`], driven cycle by cycle as the process drives it, with a fresh APF command
//! that neither limits nor repels in every cycle.
//!
//! - short `Retry` bursts (of reads, of writes, and one of exactly
//!   [`MAX_CONSECUTIVE_RETRIES`] cycles) are ridden through: no stop, the arm keeps its
//!   task within a few cycles of the fault-free run;
//! - a `Retry` storm one cycle longer escalates to the controlled stop and deactivate: the
//!   commanded and the robot's joint speeds fall to zero within the acceleration and jerk
//!   limits of the `DriverConfig` and `max_stop_time_s`; nothing is written afterwards;
//! - a `Deactivate` stops and deactivates the same way; a backend that cannot be written
//!   any more is deactivated at once;
//! - a `Fatal` returns the error (and keeps returning it), calls `on_error` once and
//!   touches the backend no more.
//!
//! A failed read fills the caller's state with NaN: a cycle that used it would put the core
//! in `Fault` — so every cycle here also shows that no bad data reaches the core, and the
//! backend checks that no write ever carries a non-finite value.

use dapf_driver::{
    BackendError, BackendErrorKind, BackendOp, DriveMode, DriverConfig, HardwareBackend, Lifecycle,
    RobotCommand, RobotState, Severity, SimBackend, StopReason, TaskConfig,
};
use dapf_ipc_types::{ApfCommand, ControllerKind, SampleHeader};
use dapf_pipeline::{BackendFault, BackendStatus, DriverCycle, MAX_CONSECUTIVE_RETRIES};

/// Driver period at the default 500 Hz, ns.
const DT_NS: u64 = 2_000_000;

/// Cycles of each run (6 s).
const CYCLES: u64 = 3000;

/// Relative tolerance of the limit checks (Ruckig's profiles are exact to rounding).
const TOL: f64 = 1e-6;

/// One scheduled failure: `op` fails with `severity` in cycles `from..=to`.
#[derive(Clone, Copy, Debug)]
struct Fault {
    op: BackendOp,
    from: u64,
    to: u64,
    severity: Severity,
}

fn fault(op: BackendOp, from: u64, to: u64, severity: Severity) -> Fault {
    Fault {
        op,
        from,
        to,
        severity,
    }
}

/// The simulated robot, failing on a schedule. The robot moves whether or not its read
/// fails (a lost answer, not a frozen robot); a failed write is lost.
struct Flaky {
    inner: SimBackend,
    faults: Vec<Fault>,
    /// Every command that reached the robot, with its cycle.
    writes: Vec<(u64, RobotCommand)>,
    /// The robot's true state at every read, with its cycle.
    truth: Vec<(u64, RobotState)>,
    /// Cycles at which `deactivate` was called.
    deactivations: Vec<u64>,
    on_error_calls: usize,
    /// Calls of any kind after `on_error`.
    calls_after_on_error: usize,
    /// The cycle of the last read or write.
    k: u64,
}

impl Flaky {
    fn new(faults: Vec<Fault>, cfg: &DriverConfig, home: [f64; 6]) -> Self {
        Self {
            inner: SimBackend::new(&cfg.sim, home).unwrap(),
            faults,
            writes: Vec::new(),
            truth: Vec::new(),
            deactivations: Vec::new(),
            on_error_calls: 0,
            calls_after_on_error: 0,
            k: 0,
        }
    }

    fn failure(&self, op: BackendOp, k: u64) -> Option<BackendError> {
        self.faults
            .iter()
            .find(|f| f.op == op && (f.from..=f.to).contains(&k))
            .map(|f| BackendError {
                severity: f.severity,
                kind: BackendErrorKind::Communication {
                    op,
                    reason: "scheduled test failure",
                },
            })
    }

    fn touched(&mut self) {
        if self.on_error_calls > 0 {
            self.calls_after_on_error += 1;
        }
    }
}

impl HardwareBackend for Flaky {
    fn configure(&mut self) -> Result<(), BackendError> {
        self.inner.configure()
    }

    fn activate(&mut self) -> Result<(), BackendError> {
        self.inner.activate()
    }

    fn deactivate(&mut self) -> Result<(), BackendError> {
        self.touched();
        self.deactivations.push(self.k);
        self.inner.deactivate()
    }

    fn on_error(&mut self) -> Result<(), BackendError> {
        self.on_error_calls += 1;
        self.inner.on_error()
    }

    fn lifecycle(&self) -> Lifecycle {
        self.inner.lifecycle()
    }

    fn read(&mut self, t_ns: u64, dt_s: f64, state: &mut RobotState) -> Result<(), BackendError> {
        self.touched();
        self.k = t_ns / DT_NS;
        let mut truth = RobotState::default();
        self.inner.read(t_ns, dt_s, &mut truth)?;
        self.truth.push((self.k, truth));
        if let Some(e) = self.failure(BackendOp::Read, self.k) {
            // Garbage in the caller's buffer: it must not be used.
            *state = RobotState {
                q: [f64::NAN; 6],
                dq: [f64::NAN; 6],
                hold: None,
                speed_scaling: None,
            };
            return Err(e);
        }
        *state = truth;
        Ok(())
    }

    fn write(&mut self, t_ns: u64, dt_s: f64, cmd: &RobotCommand) -> Result<(), BackendError> {
        self.touched();
        self.k = t_ns / DT_NS;
        assert!(
            cmd.q
                .iter()
                .chain(&cmd.dq)
                .chain(&cmd.ddq)
                .all(|v| v.is_finite()),
            "a non-finite command reached the backend in cycle {}: {cmd:?}",
            self.k
        );
        if let Some(e) = self.failure(BackendOp::Write, self.k) {
            return Err(e);
        }
        self.inner.write(t_ns, dt_s, cmd)?;
        self.writes.push((self.k, *cmd));
        Ok(())
    }
}

/// What one cycle did.
#[derive(Clone, Debug)]
struct Row {
    k: u64,
    status: BackendStatus,
    mode: DriveMode,
    dq_cmd: [f64; 6],
    task_time_s: f64,
    /// Largest joint tracking error, rad.
    tracking_error: f64,
    /// The error `read` or `control` returned.
    error: Option<BackendError>,
}

/// A fresh APF command at `t_ns` that neither limits nor repels (beyond the robot's limits).
fn free_command(k: u64, t_ns: u64) -> ApfCommand {
    ApfCommand::from_slices(
        SampleHeader::origin(k, t_ns),
        ControllerKind::DApf,
        &[0.0; 6],
        &[-4.0; 6],
        &[4.0; 6],
        0.0,
        false,
    )
    .unwrap()
}

/// The default driver on the UR10e's default task over `Flaky(faults)`, `CYCLES` cycles.
fn run(faults: Vec<Fault>) -> (DriverCycle<Flaky>, Vec<Row>) {
    let cfg = DriverConfig::default();
    let task_cfg = TaskConfig::default();
    let model = dapf_kinematics::builtin("ur10e").unwrap();
    let backend = Flaky::new(faults, &cfg, task_cfg.home);
    let mut cycle = DriverCycle::new(cfg, &task_cfg, &model, backend).unwrap();
    let mut rows = Vec::new();
    for k in 1..=CYCLES {
        let t_ns = k * DT_NS;
        let error = match cycle.read(t_ns) {
            Err(e) => Some(e),
            Ok(_) => cycle.control(t_ns, Some(&free_command(k, t_ns))).err(),
        };
        let out = cycle.output();
        rows.push(Row {
            k,
            status: cycle.backend_health().status,
            mode: out.mode,
            dq_cmd: out.dq_cmd,
            task_time_s: out.task_time_s,
            tracking_error: speed(&out.tracking_error),
            error,
        });
    }
    (cycle, rows)
}

fn speed(v: &[f64; 6]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

/// Every command that reached the robot lies within the velocity and acceleration limits,
/// and from one to the next (`n` cycles apart) the velocity changes by at most A·n·dt and
/// the acceleration by at most J·n·dt, per joint.
fn assert_within_limits(cfg: &DriverConfig, writes: &[(u64, RobotCommand)]) {
    let dt = cfg.dt_s();
    for (k, c) in writes {
        for j in 0..6 {
            let (v, a) = (
                cfg.velocity_limit_rad_s[j],
                cfg.acceleration_limit_rad_s2[j],
            );
            assert!(
                c.dq[j].abs() <= v * (1.0 + TOL),
                "cycle {k} joint {j}: {c:?}"
            );
            assert!(
                c.ddq[j].abs() <= a * (1.0 + TOL),
                "cycle {k} joint {j}: {c:?}"
            );
        }
    }
    for w in writes.windows(2) {
        let ((k0, c0), (k1, c1)) = (w[0], w[1]);
        let span = (k1 - k0) as f64 * dt;
        for j in 0..6 {
            let (a, jerk) = (cfg.acceleration_limit_rad_s2[j], cfg.jerk_limit_rad_s3[j]);
            assert!(
                (c1.dq[j] - c0.dq[j]).abs() <= a * span * (1.0 + TOL) + 1e-12,
                "cycles {k0}..{k1} joint {j}: acceleration above the limit"
            );
            assert!(
                (c1.ddq[j] - c0.ddq[j]).abs() <= jerk * span * (1.0 + TOL) + 1e-12,
                "cycles {k0}..{k1} joint {j}: jerk above the limit"
            );
        }
    }
}

/// The cycle of the fault-free run in cycles 200..2500 at which the arm is commanded
/// fastest: where a fault is worst.
fn fastest_cycle(rows: &[Row]) -> u64 {
    let row = rows[200..2500]
        .iter()
        .max_by(|a, b| speed(&a.dq_cmd).total_cmp(&speed(&b.dq_cmd)))
        .unwrap();
    assert!(
        speed(&row.dq_cmd) > 0.5,
        "the task moves fast somewhere: {row:?}"
    );
    row.k
}

/// The first cycle with `status`.
fn first(rows: &[Row], status: BackendStatus) -> u64 {
    rows.iter()
        .find(|r| r.status == status)
        .unwrap_or_else(|| panic!("never {status:?}"))
        .k
}

/// After a fault at cycle `fault_k`: a jerk-limited stop within `max_stop_time_s`, the
/// backend deactivated once, at rest, nothing written afterwards, the core never faulted;
/// returns the cycle of the deactivation.
fn assert_stopped_and_deactivated(
    cycle: &DriverCycle<Flaky>,
    rows: &[Row],
    fault_k: u64,
    speed_at_fault: f64,
) -> u64 {
    let cfg = cycle.config();
    let b = cycle.backend();
    assert_eq!(
        b.deactivations.len(),
        1,
        "deactivated once: {:?}",
        b.deactivations
    );
    let off = b.deactivations[0];
    assert_eq!(off, first(rows, BackendStatus::Deactivated));
    assert_eq!(b.inner.lifecycle(), Lifecycle::Inactive);
    assert!(rows.iter().all(|r| r.error.is_none()), "no error returned");
    assert!(rows.iter().all(|r| !matches!(r.mode, DriveMode::Fault(_))));
    // The stop: within the limits, from speed to rest, in time.
    assert_within_limits(cfg, &b.writes);
    let (last_k, last) = *b.writes.last().unwrap();
    assert!(last_k <= off, "nothing written after the deactivation");
    assert_eq!(
        speed(&last.dq),
        0.0,
        "the last command is at rest: {last:?}"
    );
    assert_eq!(speed(&last.ddq), 0.0);
    let stop_s = (off - fault_k) as f64 * cfg.dt_s();
    println!(
        "fault at cycle {fault_k} at {speed_at_fault:.3} rad/s; deactivated at cycle {off}, \
         {stop_s:.3} s later; {} commands written",
        b.writes.len()
    );
    assert!(
        stop_s <= cfg.max_stop_time_s,
        "stopped in {stop_s} s > {}",
        cfg.max_stop_time_s
    );
    assert!(
        rows.iter().filter(|r| r.k > off).all(
            |r| r.status == BackendStatus::Deactivated && r.mode == rows[off as usize - 1].mode
        ),
        "deactivated for good, the core no longer stepped"
    );
    assert_eq!(
        rows[off as usize - 1].mode,
        DriveMode::Stopped(StopReason::Shutdown)
    );
    // The robot itself: at the last read before the deactivation within 2 % of its speed
    // at the fault (what is left is the simulated robot's lag, `tau_s` and a cycle, behind
    // a command at rest), at rest once deactivated.
    let before = b.truth.iter().rfind(|(k, _)| *k <= off).unwrap().1;
    println!(
        "robot speed at the deactivation {:.2e} rad/s",
        speed(&before.dq)
    );
    assert!(speed(&before.dq) <= 0.02 * speed_at_fault);
    assert!(b
        .truth
        .iter()
        .filter(|(k, _)| *k > off)
        .all(|(_, s)| speed(&s.dq) == 0.0));
    assert!(cycle.is_stopped());
    off
}

#[test]
fn retry_bursts_are_ridden_through_and_the_task_goes_on() {
    let (_, reference) = run(Vec::new());
    let fast = fastest_cycle(&reference);
    let m = u64::from(MAX_CONSECUTIVE_RETRIES);
    let faults = vec![
        fault(BackendOp::Read, 100, 104, Severity::Retry),
        fault(BackendOp::Write, 400, 404, Severity::Retry),
        // Where the arm is fastest: reads and writes, MAX_CONSECUTIVE_RETRIES cycles.
        fault(BackendOp::Read, fast, fast + m / 2 - 1, Severity::Retry),
        fault(
            BackendOp::Write,
            fast + m / 2,
            fast + m - 1,
            Severity::Retry,
        ),
    ];
    let (cycle, rows) = run(faults);
    let held = rows
        .iter()
        .filter(|r| r.status == BackendStatus::Retrying)
        .count();
    assert_eq!(held as u64, 5 + 5 + m);
    assert_eq!(cycle.backend_health().failed_cycles, 5 + 5 + m);
    assert_eq!(cycle.backend_health().consecutive_retries, 0);
    assert_eq!(cycle.backend_health().status, BackendStatus::Active);
    assert_eq!(cycle.backend_health().fault, None);
    // No stop: tracking from the first cycle to the last, never deactivated.
    assert!(rows
        .iter()
        .all(|r| r.mode == DriveMode::Tracking && r.error.is_none()));
    assert!(cycle.backend().deactivations.is_empty());
    assert_eq!(cycle.backend().inner.lifecycle(), Lifecycle::Active);
    // The held cycles sent nothing, the others everything.
    assert_eq!(cycle.backend().writes.len() as u64, CYCLES - (5 + 5 + m));
    assert_within_limits(cycle.config(), &cycle.backend().writes);
    // The task goes on: the timeline is behind the fault-free run by at most the held
    // cycles' worth, and the arm is where that run's arm was then.
    let dt = cycle.config().dt_s();
    let (end, ref_end) = (rows.last().unwrap(), reference.last().unwrap());
    let lag_s = ref_end.task_time_s - end.task_time_s;
    println!(
        "task time {:.4} s, fault-free {:.4} s; fastest at cycle {fast}",
        end.task_time_s, ref_end.task_time_s
    );
    // A failed read skips the core's step (its timeline stands still), a failed write
    // does not.
    let skipped = 5 + m / 2;
    assert!(
        lag_s >= 0.0 && lag_s <= (skipped + 1) as f64 * dt,
        "lag {lag_s} s"
    );
    // The arm follows it: while a burst holds, the robot coasts on its last command, so
    // the tracking error grows by at most the distance coasted (held cycles × dt × the
    // speed); after the bursts the arm is as close to its reference as without them.
    let worst = |rows: &[Row]| rows.iter().map(|r| r.tracking_error).fold(0.0, f64::max);
    let (err, ref_err) = (worst(&rows), worst(&reference));
    let coast = m as f64 * dt * speed(&reference[fast as usize - 1].dq_cmd);
    let (late, ref_late) = (worst(&rows[1500..]), worst(&reference[1500..]));
    println!(
        "largest tracking error {err:.2e} rad, fault-free {ref_err:.2e}, coast {coast:.2e}; \
         after cycle 1500 {late:.2e}, fault-free {ref_late:.2e}"
    );
    assert!(
        err <= ref_err + coast,
        "the arm follows its task: {err} rad off"
    );
    assert!(late <= 1.1 * ref_late, "back on the task: {late} rad off");
}

#[test]
fn a_retry_storm_escalates_to_a_controlled_stop_and_deactivate() {
    let (_, reference) = run(Vec::new());
    let fast = fastest_cycle(&reference);
    let m = u64::from(MAX_CONSECUTIVE_RETRIES);
    // Reads fail from `fast` on for 400 ms: longer than the bound and than the stop.
    let (cycle, rows) = run(vec![fault(
        BackendOp::Read,
        fast,
        fast + 200,
        Severity::Retry,
    )]);
    // Held for MAX_CONSECUTIVE_RETRIES cycles, the next failure escalates.
    assert!(rows[fast as usize - 2].status == BackendStatus::Active);
    assert!(rows[fast as usize - 1..(fast + m - 1) as usize]
        .iter()
        .all(|r| r.status == BackendStatus::Retrying));
    let escalated = first(&rows, BackendStatus::Stopping);
    assert_eq!(escalated, fast + m);
    assert!(matches!(
        cycle.backend_health().fault,
        Some(BackendFault::RetriesExhausted(BackendError {
            severity: Severity::Retry,
            ..
        }))
    ));
    // The stop runs on the last state read (the reads keep failing) and ends at rest.
    let off = assert_stopped_and_deactivated(
        &cycle,
        &rows,
        fast,
        speed(&reference[fast as usize - 1].dq_cmd),
    );
    assert!(off < fast + 200, "deactivated while the reads still failed");
    // Once the reads work again the joint state is fresh, and still nothing is commanded.
    assert!(cycle.state_is_fresh());
    assert_eq!(speed(&cycle.state().dq), 0.0);
}

#[test]
fn one_retry_more_than_the_bound_stops() {
    let (_, reference) = run(Vec::new());
    let at = fastest_cycle(&reference);
    let m = u64::from(MAX_CONSECUTIVE_RETRIES);
    // Writes fail for MAX_CONSECUTIVE_RETRIES + 1 cycles where the arm is fastest.
    let (cycle, rows) = run(vec![fault(BackendOp::Write, at, at + m, Severity::Retry)]);
    assert_eq!(first(&rows, BackendStatus::Stopping), at + m);
    assert_eq!(cycle.backend_health().failed_cycles, m + 1);
    // The next write (the stop's first) works: the stop is written to the end.
    let moving = speed(&rows[at as usize - 2].dq_cmd);
    assert_stopped_and_deactivated(&cycle, &rows, at, moving);
}

#[test]
fn deactivate_stops_then_deactivates() {
    let (_, reference) = run(Vec::new());
    let fast = fastest_cycle(&reference);
    let (cycle, rows) = run(vec![fault(
        BackendOp::Read,
        fast,
        fast,
        Severity::Deactivate,
    )]);
    assert_eq!(first(&rows, BackendStatus::Stopping), fast);
    assert!(matches!(
        cycle.backend_health().fault,
        Some(BackendFault::Error(BackendError {
            severity: Severity::Deactivate,
            ..
        }))
    ));
    let off = assert_stopped_and_deactivated(
        &cycle,
        &rows,
        fast,
        speed(&reference[fast as usize - 1].dq_cmd),
    );
    // Reads go on after the deactivation (the joint state stays published).
    let reads_after = cycle
        .backend()
        .truth
        .iter()
        .filter(|(k, _)| *k > off)
        .count();
    assert_eq!(reads_after as u64, CYCLES - off);
}

#[test]
fn a_backend_that_cannot_be_written_is_deactivated_at_once() {
    let (_, reference) = run(Vec::new());
    let fast = fastest_cycle(&reference);
    // Every write fails from `fast` on: the stop's first write too.
    let (cycle, rows) = run(vec![fault(
        BackendOp::Write,
        fast,
        CYCLES,
        Severity::Deactivate,
    )]);
    assert_eq!(first(&rows, BackendStatus::Stopping), fast);
    assert_eq!(first(&rows, BackendStatus::Deactivated), fast + 1);
    let b = cycle.backend();
    assert_eq!(b.deactivations, vec![fast + 1]);
    assert_eq!(b.writes.last().unwrap().0, fast - 1);
    assert!(rows.iter().all(|r| r.error.is_none()));
    // The commands that did reach the robot were within the limits.
    assert_within_limits(cycle.config(), &b.writes);
}

#[test]
fn fatal_returns_the_error_and_leaves_the_backend_alone() {
    for op in [BackendOp::Read, BackendOp::Write] {
        let at = 700;
        let (cycle, rows) = run(vec![fault(op, at, at, Severity::Fatal)]);
        let failed = first(&rows, BackendStatus::Failed);
        assert_eq!(failed, at, "{op:?}");
        assert!(rows[..at as usize - 1].iter().all(|r| r.error.is_none()));
        // This cycle and every later one return the fatal error.
        for r in &rows[at as usize - 1..] {
            let e = r
                .error
                .as_ref()
                .unwrap_or_else(|| panic!("{op:?} cycle {}", r.k));
            assert_eq!(e.severity, Severity::Fatal);
            assert!(matches!(
                e.kind,
                BackendErrorKind::Communication { op: o, .. } if o == op
            ));
        }
        let b = cycle.backend();
        assert_eq!(b.on_error_calls, 1);
        assert_eq!(b.calls_after_on_error, 0, "{op:?}: nothing after on_error");
        assert_eq!(b.inner.lifecycle(), Lifecycle::Unconfigured);
        assert!(b.deactivations.is_empty());
        assert!(b.writes.iter().all(|(k, _)| *k < at));
        assert!(cycle.is_stopped());
        let mut again = cycle;
        assert!(again.deactivate().is_ok(), "nothing to deactivate at exit");
    }
}
