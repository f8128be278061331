//! The driver core in closed loop with the simulated robot (lag and latency) over two
//! task loops.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

mod common;

use common::{free, setup};
use dapf_driver::{
    DriveMode, DriverConfig, DriverCore, DriverInput, DriverOutput, HardwareBackend, RobotCommand,
    RobotState, SimBackend,
};

#[test]
fn core_and_sim_backend_complete_two_loops_with_small_error() {
    for rate in [500.0, 1000.0] {
        let cfg = DriverConfig {
            rate_hz: rate,
            ..DriverConfig::default()
        };
        let (task, tc) = setup(&cfg);
        let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
        let mut robot = SimBackend::new(&cfg.sim, tc.home).unwrap();
        robot.configure().unwrap();
        robot.activate().unwrap();
        let dt = cfg.dt_s();
        let dt_ns = (dt * 1e9).round() as u64;
        let mut state = RobotState::default();
        let mut out = DriverOutput::default();
        let mut t_ns = 0;
        let mut max_err: f64 = 0.0;
        let mut sum_err = 0.0;
        let mut n = 0usize;
        let mut visited = vec![false; task.joint_waypoints().len()];
        while out.loop_index < 2 {
            robot.read(t_ns, dt, &mut state).unwrap();
            let input = DriverInput {
                t_ns,
                measured_q: state.q,
                measured_dq: state.dq,
                apf: Some(free(t_ns)),
                robot_hold: None,
            };
            core.step(&task, &input, &mut out);
            assert_eq!(out.mode, DriveMode::Tracking);
            let cmd = RobotCommand {
                q: out.q_cmd,
                dq: out.dq_cmd,
                ddq: out.ddq_cmd,
            };
            robot.write(t_ns, dt, &cmd).unwrap();
            let e = out.tracking_error.iter().map(|x| x * x).sum::<f64>().sqrt();
            max_err = max_err.max(e);
            sum_err += e;
            n += 1;
            visited[task.sample(out.task_time_s).waypoint] = true;
            t_ns += dt_ns;
            assert!(
                n < (10.0 * task.loop_duration_s() * rate) as usize,
                "two loops take far too long"
            );
        }
        let mean = sum_err / n as f64;
        let wall = n as f64 * dt;
        println!("rate {rate}: 2 loops in {wall:.2} s (task {:.2} s), error mean {mean:.5} max {max_err:.5} rad", 2.0 * task.loop_duration_s());
        assert!(visited.iter().all(|v| *v));
        // The lagging robot tracks within a few hundredths of a radian...
        assert!(max_err < 0.05, "max error {max_err}");
        assert!(mean < 0.01, "mean error {mean}");
        // ... so the timeline hardly ever pauses.
        assert!(wall < 2.0 * task.loop_duration_s() * 1.05);
    }
}
