//! The driver process (`dapf-driver`): the hard-real-time loop.
//!
//! Every `driver.rate_hz` on absolute deadlines (the runtime's `clock_nanosleep`
//! `TIMER_ABSTIME` clock, RT priority from `[processes.driver.rt]`):
//! [`dapf_pipeline::DriverCycle`] reads the hardware backend, takes the latest
//! `apf/command` (polled without blocking), runs [`dapf_driver::DriverCore::step`] (task
//! reference + PID, repulsion, limits, Ruckig) and writes the backend; the measured state
//! goes out on `robot/joint_state`. All safety logic (stale command → jerk-limited stop,
//! resume on fresh commands) lives in the core; SIGTERM (or the supervisor's death, which
//! the supervisor turns into SIGTERM) runs the core's controlled stop before the process
//! exits. After start-up a cycle allocates nothing. The health probe is the number of
//! completed task loops.
//!
//! Backend faults (the cycle decides, [`dapf_pipeline::BackendStatus`]; docs/safety.md
//! "Backend faults"): the shell logs each change of the backend's status — a retry burst
//! (warn) and its end, the fault that stops the robot, the deactivation (error). While a
//! burst is ridden through, and during the controlled stop, the process stays healthy and
//! allocates nothing; once the backend is deactivated every cycle returns an error, so the
//! heartbeat says unhealthy with the fault as its last error (the supervisor only marks
//! an unhealthy process), and the process stays up commanding nothing until it is stopped
//! or restarted. A fatal error is logged, the runtime is asked to shut down (no controlled
//! stop: the backend is given up) and [`main`] returns the error, so the process exits
//! non-zero and the supervisor restarts it (`restart = "always"` for the driver).

use std::fmt::Write as _;

use dapf_driver::{
    BackendError, BackendKind, DriverConfig, HardwareBackend, RobotHold, SimBackend, TaskConfig,
};
use dapf_ipc_types::{services, warnings, ApfCommand, JointState};
use dapf_pipeline::{period_ns, BackendStatus, DriverCycle, MAX_CONSECUTIVE_RETRIES};
use dapf_runtime::{
    request_shutdown, Cycle, LatestReader, Runtime, RuntimeOptions, Stage, StageError, StopProgress,
};
use dapf_ur::UrBackend;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::{apply_live_section, config_err, robot, ProcessError};

/// The driver shell: [`DriverCycle`] bound to `apf/command` and `robot/joint_state`.
pub struct DriverProcess<B: HardwareBackend> {
    cycle: DriverCycle<B>,
    commands: LatestReader<ApfCommand>,
    joints: Publisher<ipc::Service, JointState, ()>,
    rejected: u64,
    /// The backend status last logged.
    logged: BackendStatus,
    /// Once the backend is deactivated after a fault: the fault, as every later cycle
    /// reports it (formatted once).
    deactivated: Option<String>,
    /// The robot's hold last logged.
    logged_hold: Option<RobotHold>,
    /// The robot's speed scaling last reported, percent, while below [`SLOWED_BELOW`].
    slowed_percent: Option<u32>,
    /// Its message (capacity reserved at start: formatting it does not allocate).
    slowed_message: String,
}

/// A robot whose controller scales its speed below this share is reported as slowed.
const SLOWED_BELOW: f64 = 0.995;

impl<B: HardwareBackend> DriverProcess<B> {
    /// The cycle (core, task, backend).
    #[must_use]
    pub fn cycle(&self) -> &DriverCycle<B> {
        &self.cycle
    }

    /// The fatal backend error that ends the process, once there was one.
    #[must_use]
    pub fn fatal_error(&self) -> Option<&BackendError> {
        match (
            &self.cycle.backend_health().status,
            &self.cycle.backend_health().fault,
        ) {
            (BackendStatus::Failed, Some(dapf_pipeline::BackendFault::Error(e))) => Some(e),
            _ => None,
        }
    }

    /// The first half of a cycle: read the robot, publish its joint state (when the read
    /// got one).
    ///
    /// # Errors
    /// The backend's fatal error or the port's.
    pub fn read(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        let js = match self.cycle.read(cycle.now_ns) {
            Ok(js) => js,
            Err(e) => return Err(self.fatal(e)),
        };
        if self.cycle.state_is_fresh() {
            self.joints
                .send_copy(js)
                .map_err(|e| format!("robot/joint_state could not be sent: {e:?}"))?;
        }
        Ok(())
    }

    /// The second half: the latest `apf/command`, the core, the robot written.
    ///
    /// # Errors
    /// The backend's fatal error. Once the backend was deactivated after a fault, every
    /// cycle reports that fault ([`Cycle::report_fault`]: unhealthy, no allocation).
    pub fn control(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        let now = cycle.now_ns;
        self.commands.poll();
        let rejected = self.commands.rejected();
        cycle.count_rejected(&mut self.rejected, rejected);
        let result = self.cycle.control(now, self.commands.latest());
        self.log_status();
        if let Err(e) = result {
            return Err(self.fatal(e));
        }
        cycle.set_probe(self.cycle.output().loop_index as f64);
        let hold = self.cycle.state().hold;
        if hold != self.logged_hold {
            match hold {
                Some(h) => tracing::warn!("driver: {}", h.describe()),
                None => tracing::info!("driver: the robot takes commands again"),
            }
            self.logged_hold = hold;
        }
        // The process runs as it should while its robot is held or slowed: healthy, with
        // the reason in its heartbeat (`dapf status` shows the driver as held, and why).
        let scaling = self
            .cycle
            .state()
            .speed_scaling
            .filter(|f| hold.is_none() && *f < SLOWED_BELOW);
        // Percent, so that the message is formatted (into its own buffer, no allocation)
        // only when the figure changes.
        let percent = scaling.map(|f| (f * 100.0).round() as u32);
        if percent != self.slowed_percent {
            self.slowed_percent = percent;
            self.slowed_message.clear();
            if let Some(p) = percent {
                let _ = write!(
                    self.slowed_message,
                    "robot speed scaling {p} % (speed slider or reduced mode): the arm runs slower than commanded"
                );
                tracing::warn!("driver: {}", self.slowed_message);
            }
        }
        if hold.is_some() {
            cycle.report_condition(warnings::ROBOT_SLOWED, None);
            cycle.report_condition(warnings::ROBOT_HELD, hold.map(RobotHold::describe));
        } else {
            cycle.report_condition(warnings::ROBOT_HELD, None);
            cycle.report_condition(
                warnings::ROBOT_SLOWED,
                percent.map(|_| self.slowed_message.as_str()),
            );
        }
        if self.cycle.backend_health().status == BackendStatus::Deactivated {
            let message = self.deactivated.get_or_insert_with(|| {
                deactivated_message(self.cycle.backend_health().fault.as_ref())
            });
            cycle.report_fault(message);
        }
        Ok(())
    }

    /// A cycle: the read, then the control even when the joint state could not be sent.
    fn run_cycle(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        let sent = self.read(cycle);
        if self.cycle.backend_health().status == BackendStatus::Failed {
            return sent;
        }
        let controlled = self.control(cycle);
        controlled.and(sent)
    }

    /// Logs a fatal error (once) and asks the runtime to shut down; [`main`] then returns
    /// it.
    fn fatal(&mut self, e: BackendError) -> StageError {
        if self.logged != BackendStatus::Failed {
            self.logged = BackendStatus::Failed;
            tracing::error!(
                "driver backend failed: {e}; exiting for the supervisor to restart the driver"
            );
            request_shutdown();
        }
        format!("driver backend failed: {e}").into()
    }

    /// Logs a change of the backend's status (at most a few lines per fault).
    fn log_status(&mut self) {
        let health = self.cycle.backend_health();
        if health.status == self.logged {
            return;
        }
        let last = health.last_error.as_ref();
        match health.status {
            BackendStatus::Active => tracing::info!(
                failed_cycles = health.failed_cycles,
                "driver backend recovered"
            ),
            BackendStatus::Retrying => {
                if let Some(e) = last {
                    tracing::warn!(
                        "driver backend: {e}; holding (up to {MAX_CONSECUTIVE_RETRIES} cycles)"
                    );
                }
            }
            BackendStatus::Stopping => {
                if let Some(fault) = &health.fault {
                    tracing::error!(
                        "driver backend fault: {fault}; controlled stop, then deactivate"
                    );
                }
            }
            BackendStatus::Deactivated => tracing::error!(
                q = ?self.cycle.state().q,
                "driver backend deactivated after a fault; commanding nothing until restarted"
            ),
            // Logged by `fatal`.
            BackendStatus::Failed => return,
        }
        self.logged = health.status;
    }
}

impl<B: HardwareBackend> Stage for DriverProcess<B> {
    fn period_ns(&self) -> u64 {
        period_ns(self.cycle.config().rate_hz)
    }

    fn apply_live(&mut self, toml: &str) -> Result<(), StageError> {
        let mut next = self.cycle.config().clone();
        if apply_live_section(&mut next, "driver", toml, DriverConfig::validate)? {
            self.cycle.apply_config(next)?;
            tracing::info!(config = ?self.cycle.config(), "driver parameters applied");
        }
        Ok(())
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        self.run_cycle(cycle)
    }

    fn stop_step(&mut self, cycle: &mut Cycle<'_>) -> StopProgress {
        // Deactivated or given up after a fault: nothing to stop.
        if matches!(
            self.cycle.backend_health().status,
            BackendStatus::Deactivated | BackendStatus::Failed
        ) {
            return StopProgress::Done;
        }
        self.cycle.request_stop();
        let result = self.run_cycle(cycle);
        if self.cycle.is_stopped() {
            tracing::info!(q = ?self.cycle.state().q, "robot stopped");
            return StopProgress::Done;
        }
        if let Err(e) = result {
            tracing::error!("controlled stop: {e}");
            return StopProgress::Done;
        }
        StopProgress::Continue
    }
}

/// What a deactivated driver reports in every cycle.
fn deactivated_message(fault: Option<&impl std::fmt::Display>) -> String {
    match fault {
        Some(fault) => format!(
            "driver backend deactivated after a fault ({fault}); commanding nothing until \
             restarted"
        ),
        None => "driver backend deactivated; commanding nothing until restarted".into(),
    }
}

impl<B: HardwareBackend> DriverProcess<B> {
    /// The shell of `runtime`'s configuration (`[driver]`, `[task]`, `[robot]`) on the
    /// backend `make` builds from the validated `[driver]` and `[task]`, its ports open.
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed.
    pub fn with_backend(
        runtime: &Runtime,
        make: impl FnOnce(&DriverConfig, &TaskConfig) -> Result<B, ProcessError>,
    ) -> Result<Self, ProcessError> {
        let cfg: DriverConfig = runtime.section("driver")?;
        cfg.validate().map_err(config_err("driver"))?;
        let task: TaskConfig = runtime.section("task")?;
        let (model, _) = robot(runtime)?;
        let backend = make(&cfg, &task)?;
        Ok(Self {
            cycle: DriverCycle::new(cfg, &task, &model, backend)?,
            commands: runtime.reader(services::APF_COMMAND)?,
            joints: runtime.publisher(services::ROBOT_JOINT_STATE)?,
            rejected: 0,
            logged: BackendStatus::Active,
            deactivated: None,
            logged_hold: None,
            slowed_percent: None,
            slowed_message: String::with_capacity(128),
        })
    }
}

impl DriverProcess<SimBackend> {
    /// The shell on the `sim` backend (`[driver.sim]`, starting at `task.home`).
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed.
    pub fn new(runtime: &Runtime) -> Result<Self, ProcessError> {
        Self::with_backend(runtime, |cfg, task| {
            SimBackend::new(&cfg.sim, task.home).map_err(config_err("driver.sim"))
        })
    }
}

impl DriverProcess<UrBackend> {
    /// The shell on the `ur` backend (`[driver.ur]`): connects to the arm at start-up.
    ///
    /// # Errors
    /// [`ProcessError`] naming the section or port that failed; the arm not reachable
    /// within `driver.ur.connect_timeout_ms`.
    pub fn new_ur(runtime: &Runtime) -> Result<Self, ProcessError> {
        Self::with_backend(runtime, |cfg, _| Ok(UrBackend::new(cfg)))
    }
}

/// Runs `process` until SIGTERM and the robot has stopped, or until a fatal backend error.
fn run<B: HardwareBackend>(
    mut runtime: Runtime,
    mut process: DriverProcess<B>,
) -> Result<(), ProcessError> {
    runtime.run(&mut process)?;
    if let Some(e) = process.fatal_error() {
        return Err(ProcessError::Backend(e.clone()));
    }
    process.cycle.deactivate()?;
    Ok(())
}

/// Runs the driver process on the backend `driver.backend` names until SIGTERM and the
/// robot has stopped, or until a fatal backend error.
///
/// # Errors
/// [`ProcessError`] naming what failed at start-up, in the loop or at shutdown; a fatal
/// backend error ([`ProcessError::Backend`]) after the runtime has shut down.
pub fn main() -> Result<(), ProcessError> {
    let runtime = Runtime::new(RuntimeOptions::from_env()?)?;
    let cfg: DriverConfig = runtime.section("driver")?;
    match cfg.backend {
        BackendKind::Sim => {
            let process = DriverProcess::new(&runtime)?;
            run(runtime, process)
        }
        BackendKind::Ur => {
            let process = DriverProcess::new_ur(&runtime)?;
            run(runtime, process)
        }
    }
}
