//! The driver process (`dapf-driver`): the hard-real-time loop.
//!
//! Every `driver.rate_hz` on absolute deadlines (the runtime's `clock_nanosleep`
//! `TIMER_ABSTIME` clock, RT priority from `[processes.driver.rt]`): read the hardware
//! backend, take the latest `apf/command` without blocking, run
//! [`dapf_driver::DriverCore::step`] (task reference + PID, repulsion, limits, Ruckig),
//! write the command to the backend and publish the measured state on
//! `robot/joint_state`. All safety logic (stale command → jerk-limited stop, resume on
//! fresh commands) lives in the core; SIGTERM (or the supervisor's death, which the
//! supervisor turns into SIGTERM) runs the core's controlled stop before the process exits.
//! After start-up a cycle allocates nothing. The health probe is the number of completed
//! task loops.

use anyhow::Result;
use dapf_driver::{
    ApfTerms, DriverConfig, DriverCore, DriverInput, DriverOutput, HardwareBackend, RobotCommand,
    RobotState, SimBackend, Task, TaskConfig,
};
use dapf_ipc_types::{services, ApfCommand, JointState, SampleHeader, MAX_JOINTS};
use dapf_runtime::{Cycle, LatestReader, Runtime, RuntimeOptions, Stage, StageError, StopProgress};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

use crate::{apply_live_section, period_ns, robot};

struct DriverProcess<B: HardwareBackend> {
    cfg: DriverConfig,
    core: DriverCore,
    task: Task,
    backend: B,
    commands: LatestReader<ApfCommand>,
    joints: Publisher<ipc::Service, JointState, ()>,
    state: RobotState,
    out: DriverOutput,
    dt_s: f64,
    seq: u64,
    rejected: u64,
}

impl<B: HardwareBackend> DriverProcess<B> {
    fn cycle(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        let now = cycle.now_ns;
        self.backend.read(now, self.dt_s, &mut self.state)?;
        self.commands.poll();
        let rejected = self.commands.rejected();
        cycle.count_rejected(&mut self.rejected, rejected);
        let apf = self.commands.latest().map(|c| ApfTerms {
            stamp_ns: c.header.stamp_ns,
            q_dot_rep: first6(&c.q_dot_rep),
            q_dot_min: first6(&c.q_dot_min),
            q_dot_max: first6(&c.q_dot_max),
        });
        self.core.step(
            &self.task,
            &DriverInput {
                t_ns: now,
                measured_q: self.state.q,
                measured_dq: self.state.dq,
                apf,
            },
            &mut self.out,
        );
        self.backend.write(
            now,
            self.dt_s,
            &RobotCommand {
                q: self.out.q_cmd,
                dq: self.out.dq_cmd,
                ddq: self.out.ddq_cmd,
            },
        )?;
        self.seq += 1;
        let mut js = JointState {
            header: SampleHeader::origin(self.seq, now),
            n_joints: 6,
            ..JointState::default()
        };
        js.position[..6].copy_from_slice(&self.state.q);
        js.velocity[..6].copy_from_slice(&self.state.dq);
        js.acceleration[..6].copy_from_slice(&self.out.ddq_cmd);
        self.joints
            .send_copy(js)
            .map_err(|e| format!("robot/joint_state could not be sent: {e:?}"))?;
        cycle.set_probe(self.out.loop_index as f64);
        Ok(())
    }
}

fn first6(v: &[f64; MAX_JOINTS]) -> [f64; 6] {
    std::array::from_fn(|j| v[j])
}

impl<B: HardwareBackend> Stage for DriverProcess<B> {
    fn period_ns(&self) -> u64 {
        period_ns(self.cfg.rate_hz)
    }

    fn apply_live(&mut self, toml: &str) -> Result<(), StageError> {
        let mut next = self.cfg.clone();
        if apply_live_section(&mut next, "driver", toml, DriverConfig::validate)? {
            self.core.apply_config(&next)?;
            self.cfg = next;
            tracing::info!(config = ?self.cfg, "driver parameters applied");
        }
        Ok(())
    }

    fn step(&mut self, cycle: &mut Cycle<'_>) -> Result<(), StageError> {
        self.cycle(cycle)
    }

    fn stop_step(&mut self, cycle: &mut Cycle<'_>) -> StopProgress {
        self.core.request_stop();
        if let Err(e) = self.cycle(cycle) {
            tracing::error!("controlled stop: {e}");
            return StopProgress::Done;
        }
        if self.core.is_stopped() {
            tracing::info!(q = ?self.state.q, "robot stopped");
            StopProgress::Done
        } else {
            StopProgress::Continue
        }
    }
}

/// Runs the driver process until SIGTERM and the robot has stopped.
pub fn main() -> Result<()> {
    let mut runtime = Runtime::new(RuntimeOptions::from_env()?)?;
    let cfg: DriverConfig = runtime.section("driver")?;
    cfg.validate()?;
    let task_cfg: TaskConfig = runtime.section("task")?;
    let (_, model) = robot(&runtime)?;
    let task = Task::new(&model, &task_cfg, &cfg)?;
    let initial_q = task_cfg.home;
    let mut backend = SimBackend::new(&cfg.sim, initial_q)?;
    backend.configure()?;
    backend.activate()?;
    let mut state = RobotState::default();
    backend.read(0, 0.0, &mut state)?;
    let mut process = DriverProcess {
        core: DriverCore::new(&cfg, &task, state.q)?,
        dt_s: 1.0 / cfg.rate_hz,
        cfg,
        task,
        backend,
        commands: runtime.reader(services::APF_COMMAND)?,
        joints: runtime.publisher(services::ROBOT_JOINT_STATE)?,
        state,
        out: DriverOutput::default(),
        seq: 0,
        rejected: 0,
    };
    runtime.run(&mut process)?;
    process.backend.deactivate()?;
    Ok(())
}
