//! Shared set-up of the driver tests.
#![allow(dead_code)]

use dapf_driver::{
    ApfTerms, DriverConfig, DriverCore, DriverInput, DriverOutput, Task, TaskConfig,
};

/// The UR10e, the default task and the default driver configuration.
pub fn setup(cfg: &DriverConfig) -> (Task, TaskConfig) {
    let model = dapf_kinematics::builtin("ur10e").unwrap();
    let task_cfg = TaskConfig::default();
    let task = Task::new(&model, &task_cfg, cfg).unwrap();
    (task, task_cfg)
}

/// APF terms that neither push nor limit (beyond the robot's limits).
pub fn free(stamp_ns: u64) -> ApfTerms {
    ApfTerms {
        stamp_ns,
        q_dot_rep: [0.0; 6],
        q_dot_min: [-4.0; 6],
        q_dot_max: [4.0; 6],
    }
}

/// An ideal robot: the measurement is the previous command.
pub struct Ideal {
    pub q: [f64; 6],
    pub dq: [f64; 6],
    pub t_ns: u64,
    pub dt_ns: u64,
}

impl Ideal {
    pub fn new(q: [f64; 6], cfg: &DriverConfig) -> Self {
        Self {
            q,
            dq: [0.0; 6],
            t_ns: 0,
            dt_ns: (1e9 / cfg.rate_hz).round() as u64,
        }
    }

    /// One cycle with `apf`; the robot then follows the command exactly.
    pub fn step(
        &mut self,
        core: &mut DriverCore,
        task: &Task,
        apf: Option<ApfTerms>,
        out: &mut DriverOutput,
    ) {
        let input = DriverInput {
            t_ns: self.t_ns,
            measured_q: self.q,
            measured_dq: self.dq,
            apf,
            robot_hold: None,
        };
        core.step(task, &input, out);
        self.q = out.q_cmd;
        self.dq = out.dq_cmd;
        self.t_ns += self.dt_ns;
    }
}
