//! The driver control law on constructed cases.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

mod common;

use common::{free, setup, Ideal};
use dapf_driver::{
    worst_case_stop_time_s, ApfTerms, DriveMode, DriverConfig, DriverConfigError, DriverCore,
    DriverInput, DriverOutput, FaultReason, StopReason,
};

fn norm(v: &[f64; 6]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

#[test]
fn default_config_validates_and_parses() {
    let cfg = DriverConfig::default();
    cfg.validate().unwrap();
    let parsed: DriverConfig =
        toml::from_str("kp = [5.0, 5.0, 5.0, 5.0, 5.0, 5.0]\n[sim]\ntau_s = 0.02\n").unwrap();
    assert_eq!(parsed.kp, [5.0; 6]);
    assert_eq!(parsed.sim.tau_s, 0.02);
    assert_eq!(parsed.rate_hz, cfg.rate_hz);
    assert!(toml::from_str::<DriverConfig>("kq = 1").is_err());
    assert!(toml::from_str::<DriverConfig>("[sim]\nlag = 1").is_err());
}

#[test]
fn invalid_keys_are_named() {
    let bad = |f: fn(&mut DriverConfig)| {
        let mut c = DriverConfig::default();
        f(&mut c);
        c.validate().unwrap_err().to_string()
    };
    assert_eq!(
        bad(|c| c.rate_hz = 50.0),
        "driver.rate_hz = 50: must lie in [100, 2000]"
    );
    assert_eq!(
        bad(|c| c.jerk_limit_rad_s3[3] = -1.0),
        "driver.jerk_limit_rad_s3[3] = -1: must be finite and > 0"
    );
    assert_eq!(
        bad(|c| c.speed_scale = 0.0),
        "driver.speed_scale = 0: must lie in (0, 1]"
    );
    assert_eq!(
        bad(|c| c.kd[5] = f64::NAN),
        "driver.kd[5] = NaN: must be finite and >= 0"
    );
    assert_eq!(
        bad(|c| c.sim.latency_cycles = 17),
        "driver.sim.latency_cycles = 17: must be <= 16"
    );
    let c = DriverConfig {
        rate_hz: 1000.0,
        ..DriverConfig::default()
    };
    c.validate().unwrap();
}

#[test]
fn a_stop_longer_than_max_stop_time_is_rejected() {
    // The brief's first guess (a = 5, j = 50) cannot stop 3.1416 rad/s within 0.6 s.
    let mut c = DriverConfig {
        acceleration_limit_rad_s2: [5.0; 6],
        jerk_limit_rad_s3: [50.0; 6],
        ..DriverConfig::default()
    };
    let err = c.validate().unwrap_err();
    match err {
        DriverConfigError::StopTooLong {
            joint, stop_time_s, ..
        } => {
            assert_eq!(joint, 0);
            // 0.1 s ramp + 2.0944/5 + 0.1 s.
            assert!((stop_time_s - (0.1 + 2.0944 / 5.0 + 0.1)).abs() < 1e-12);
        }
        other => panic!("{other}"),
    }
    let msg = c.validate().unwrap_err().to_string();
    assert!(
        msg.starts_with("driver.max_stop_time_s = 0.6: joint 0 needs 0.6189 s"),
        "{msg}"
    );
    assert!(msg.contains("driver.jerk_limit_rad_s3[0] = 50"), "{msg}");
    c.max_stop_time_s = 0.9;
    c.validate().unwrap();
    // Short-stroke branch: v < a²/j.
    assert!(
        (worst_case_stop_time_s(0.1, 10.0, 100.0) - (0.1 + 2.0 * (0.001f64).sqrt())).abs() < 1e-12
    );
}

#[test]
fn no_command_means_stopped_and_the_timeline_waits() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut out = DriverOutput::default();
    for _ in 0..100 {
        robot.step(&mut core, &task, None, &mut out);
        assert_eq!(out.mode, DriveMode::Stopped(StopReason::NoCommand));
        assert_eq!(out.dq_cmd, [0.0; 6]);
        assert_eq!(out.task_time_s, 0.0);
    }
    assert!(core.is_stopped());
}

/// Pure tracking (no repulsion, no limits) on an ideal robot follows the task closely.
#[test]
fn pure_tracking_follows_the_task() {
    for rate in [500.0, 1000.0] {
        let cfg = DriverConfig {
            rate_hz: rate,
            ..DriverConfig::default()
        };
        let (task, tc) = setup(&cfg);
        let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
        let mut robot = Ideal::new(tc.home, &cfg);
        let mut out = DriverOutput::default();
        let steps = (task.loop_duration_s() * 1.2 * rate) as usize;
        let mut max_err: f64 = 0.0;
        for _ in 0..steps {
            let stamp = robot.t_ns;
            robot.step(&mut core, &task, Some(free(stamp)), &mut out);
            assert_eq!(out.mode, DriveMode::Tracking);
            max_err = max_err.max(norm(&out.tracking_error));
        }
        // Feed-forward plus PID on an ideal robot: the error stays at the Ruckig lag.
        assert!(max_err < 0.02, "rate {rate}: max error {max_err}");
        assert!(out.loop_index >= 1);
        // With small errors the timeline runs at full speed: task time ≈ wall time.
        let wall = steps as f64 / rate;
        assert!(
            (out.task_time_s - wall).abs() < 0.01 * wall,
            "{} vs {wall}",
            out.task_time_s
        );
        // ... and the reference was reached: error at the end is tiny.
        assert!(norm(&out.tracking_error) < 0.02);
    }
}

/// An arm started away from the reference converges to it (timeline paused meanwhile).
#[test]
fn tracking_converges_from_an_offset_start() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut start = tc.home;
    start[0] += 0.3;
    start[3] -= 0.2;
    let mut core = DriverCore::new(&cfg, &task, start).unwrap();
    let mut robot = Ideal::new(start, &cfg);
    let mut out = DriverOutput::default();
    robot.step(&mut core, &task, Some(free(0)), &mut out);
    assert_eq!(
        out.time_scale, 0.0,
        "error 0.36 rad > pause_error_rad: timeline waits"
    );
    for _ in 0..1500 {
        let stamp = robot.t_ns;
        robot.step(&mut core, &task, Some(free(stamp)), &mut out);
    }
    assert!(norm(&out.tracking_error) < 0.01, "{:?}", out.tracking_error);
    assert!(out.task_time_s > 1.0);
}

#[test]
fn apf_limits_clamp_the_velocity_and_repulsion_adds() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut out = DriverOutput::default();
    let mut max_dq0: f64 = 0.0;
    let mut max_dq1: f64 = 0.0;
    for _ in 0..3000 {
        let mut apf = free(robot.t_ns);
        apf.q_dot_max[0] = 0.05;
        apf.q_dot_min[0] = -0.05;
        apf.q_dot_rep[1] = 0.2;
        robot.step(&mut core, &task, Some(apf), &mut out);
        assert!(out.dq_target[0].abs() <= 0.05);
        max_dq0 = max_dq0.max(out.dq_cmd[0].abs());
        max_dq1 = max_dq1.max(out.dq_cmd[1].abs());
    }
    // Joint 1 of the task moves by 0.3 rad at up to ~1 rad/s; clamped it never exceeds 0.05.
    assert!(max_dq0 <= 0.05 + 1e-9, "{max_dq0}");
    // The clamped joint lags: the tracking error grows and pauses the timeline.
    assert!(out.time_scale < cfg.speed_scale);
    assert!(max_dq1 > 0.0);
}

/// The task held with the wrist joint (5) repelled at 0.5 rad/s for `cycles`, PID without
/// its integral; `apf_change` may change each command further, `each` sees each output.
fn wrist_repelled(
    cycles: usize,
    apf_change: impl Fn(&DriverConfig, &mut ApfTerms),
    mut each: impl FnMut(&DriverConfig, &DriverOutput),
) -> (DriverConfig, DriverOutput) {
    let cfg = DriverConfig {
        ki: [0.0; 6],
        ..DriverConfig::default()
    };
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut out = DriverOutput::default();
    for _ in 0..cycles {
        let mut apf = free(robot.t_ns);
        apf.q_dot_rep[4] = 0.5;
        apf_change(&cfg, &mut apf);
        robot.step(&mut core, &task, Some(apf), &mut out);
        each(&cfg, &out);
    }
    (cfg, out)
}

#[test]
fn the_apf_limits_hold_the_attraction_back_not_the_repulsion() {
    // The wrist joint repelled at 0.5 rad/s while the APF allows only 2 % of the safe speed
    // back towards the obstacle: the attraction is clamped to that, the repulsion is not,
    // so the joint yields far beyond the P equilibrium kp·e = q̇_rep (0.05 rad) — with the
    // sum clamped (before), the attraction cancelled the repulsion there.
    let (_, out) = wrist_repelled(
        1000,
        |cfg, apf| apf.q_dot_min[4] = -0.02 * cfg.velocity_limit_rad_s[4],
        |cfg, out| assert!(out.dq_target[4] <= 0.5 + cfg.velocity_limit_rad_s[4] + 1e-12),
    );
    // 2 s at 0.5 − 0.063 rad/s: about 0.87 rad.
    assert!(out.tracking_error[4] < -0.6, "{}", out.tracking_error[4]);
}

#[test]
fn repulsion_moves_a_joint_against_the_attraction() {
    let (cfg, out) = wrist_repelled(2000, |_, _| {}, |_, _| {});
    // P equilibrium of the wrist joint's offset: kp·e = −q̇_rep → e = −0.05 rad (the
    // reference of joint 5 is constant over the whole loop).
    assert!(
        (out.tracking_error[4] + 0.5 / cfg.kp[4]).abs() < 2e-3,
        "{}",
        out.tracking_error[4]
    );
}

struct StopStats {
    stop_steps: usize,
}

/// Checks the commanded motion against the limits every step while stopping.
fn run_stop(
    core: &mut DriverCore,
    robot: &mut Ideal,
    task: &dapf_driver::Task,
    cfg: &DriverConfig,
    stamp: u64,
    expect: StopReason,
) -> StopStats {
    let dt = 1.0 / cfg.rate_hz;
    let mut out = DriverOutput::default();
    let mut prev_ddq = None::<[f64; 6]>;
    let mut tau = core_task_time(core, robot, task, stamp, &mut out);
    let mut rate = out.time_scale;
    let mut steps = 0;
    loop {
        let before = out.ddq_cmd;
        robot.step(core, task, Some(free(stamp)), &mut out);
        steps += 1;
        // The reference brakes with the arm (issue 18): its rate only falls, to 0 at rest.
        assert!(
            out.time_scale <= rate + 1e-12 && out.task_time_s >= tau,
            "the timeline slows while stopping: rate {} after {rate}",
            out.time_scale
        );
        (tau, rate) = (out.task_time_s, out.time_scale);
        for j in 0..6 {
            assert!(out.dq_cmd[j].abs() <= cfg.velocity_limit_rad_s[j] + 1e-9);
            assert!(out.ddq_cmd[j].abs() <= cfg.acceleration_limit_rad_s2[j] + 1e-9);
            let p = prev_ddq.unwrap_or(before);
            assert!(
                (out.ddq_cmd[j] - p[j]).abs() / dt
                    <= cfg.jerk_limit_rad_s3[j] * (1.0 + 1e-6) + 1e-6,
                "joint {j}: jerk {}",
                (out.ddq_cmd[j] - p[j]) / dt
            );
        }
        prev_ddq = Some(out.ddq_cmd);
        match out.mode {
            DriveMode::Stopping(r) => assert_eq!(r, expect),
            DriveMode::Stopped(r) => {
                assert_eq!(r, expect);
                break;
            }
            other => panic!("{other:?}"),
        }
        assert!(
            steps as f64 * dt <= cfg.max_stop_time_s + dt,
            "not stopped within max_stop_time_s"
        );
    }
    assert_eq!(out.dq_cmd, [0.0; 6]);
    assert_eq!(out.time_scale, 0.0);
    assert!(core.is_stopped());
    StopStats { stop_steps: steps }
}

/// The task time after the first stale step (one probe step would change state, so run it
/// and read it from its output).
fn core_task_time(
    core: &mut DriverCore,
    robot: &mut Ideal,
    task: &dapf_driver::Task,
    stamp: u64,
    out: &mut DriverOutput,
) -> f64 {
    robot.step(core, task, Some(free(stamp)), out);
    out.task_time_s
}

/// Tracks until the arm moves fast, returning the last output.
fn track_until_fast(
    core: &mut DriverCore,
    robot: &mut Ideal,
    task: &dapf_driver::Task,
    speed: f64,
) -> DriverOutput {
    let mut out = DriverOutput::default();
    for _ in 0..20_000 {
        let stamp = robot.t_ns;
        robot.step(core, task, Some(free(stamp)), &mut out);
        if norm(&out.dq_cmd) > speed {
            return out;
        }
    }
    panic!("the task never reached {speed} rad/s");
}

#[test]
fn stale_command_stops_within_limits_and_resumes_on_fresh_commands() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let out = track_until_fast(&mut core, &mut robot, &task, 1.0);
    assert_eq!(out.mode, DriveMode::Tracking);
    // The APF falls silent: its last stamp stays. Within the timeout nothing changes.
    let stamp = robot.t_ns - robot.dt_ns;
    let timeout_steps = (cfg.apf_timeout_ms * 1e-3 * cfg.rate_hz) as usize;
    let mut o = DriverOutput::default();
    for _ in 0..timeout_steps {
        robot.step(&mut core, &task, Some(free(stamp)), &mut o);
        assert_eq!(o.mode, DriveMode::Tracking);
    }
    let stats = run_stop(
        &mut core,
        &mut robot,
        &task,
        &cfg,
        stamp,
        StopReason::StaleCommand,
    );
    assert!(
        stats.stop_steps > 10,
        "a jerk-limited stop from > 1 rad/s takes time"
    );
    // Stays stopped while stale, the timeline frozen.
    robot.step(&mut core, &task, Some(free(stamp)), &mut o);
    let frozen = o.task_time_s;
    for _ in 0..200 {
        robot.step(&mut core, &task, Some(free(stamp)), &mut o);
        assert_eq!(o.mode, DriveMode::Stopped(StopReason::StaleCommand));
        assert_eq!(o.dq_cmd, [0.0; 6]);
        assert_eq!(o.task_time_s, frozen);
    }
    // Fresh commands: tracking again, smoothly back to the reference, timeline resumes.
    let mut prev = o;
    let mut max_jump: f64 = 0.0;
    for _ in 0..3000 {
        let s = robot.t_ns;
        robot.step(&mut core, &task, Some(free(s)), &mut o);
        assert_eq!(o.mode, DriveMode::Tracking);
        for j in 0..6 {
            max_jump = max_jump.max(
                (o.ddq_cmd[j] - prev.ddq_cmd[j]).abs() * cfg.rate_hz / cfg.jerk_limit_rad_s3[j],
            );
        }
        prev = o;
    }
    assert!(
        max_jump <= 1.0 + 1e-6,
        "jerk within limits on resume: {max_jump}"
    );
    assert!(o.task_time_s > frozen + 1.0);
    assert!(norm(&o.tracking_error) < 0.02);
}

#[test]
fn invalid_command_stops() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    track_until_fast(&mut core, &mut robot, &task, 0.5);
    let mut out = DriverOutput::default();
    let mut bad = free(robot.t_ns);
    bad.q_dot_rep[2] = f64::NAN;
    robot.step(&mut core, &task, Some(bad), &mut out);
    assert_eq!(out.mode, DriveMode::Stopping(StopReason::InvalidCommand));
    assert!(out.q_cmd.iter().chain(&out.dq_cmd).all(|v| v.is_finite()));
    let mut bad = free(robot.t_ns);
    bad.q_dot_min[0] = 0.5; // a lower limit above zero is out of range
    robot.step(&mut core, &task, Some(bad), &mut out);
    assert_eq!(out.mode, DriveMode::Stopping(StopReason::InvalidCommand));
}

#[test]
fn sigterm_stop_never_resumes() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    track_until_fast(&mut core, &mut robot, &task, 1.0);
    core.request_stop();
    assert!(!core.is_stopped());
    let mut out = DriverOutput::default();
    let mut steps = 0;
    loop {
        let s = robot.t_ns;
        robot.step(&mut core, &task, Some(free(s)), &mut out);
        steps += 1;
        match out.mode {
            DriveMode::Stopping(StopReason::Shutdown) => {}
            DriveMode::Stopped(StopReason::Shutdown) => break,
            other => panic!("{other:?}"),
        }
        assert!(steps as f64 / cfg.rate_hz <= cfg.max_stop_time_s + 1e-3);
    }
    for _ in 0..1000 {
        let s = robot.t_ns;
        robot.step(&mut core, &task, Some(free(s)), &mut out);
        assert_eq!(out.mode, DriveMode::Stopped(StopReason::Shutdown));
        assert_eq!(out.dq_cmd, [0.0; 6]);
    }
    assert!(core.is_stopped());
}

#[test]
fn non_finite_measurement_faults_and_holds() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let last = track_until_fast(&mut core, &mut robot, &task, 0.5);
    let mut out = DriverOutput::default();
    let input = DriverInput {
        t_ns: robot.t_ns,
        measured_q: [f64::NAN; 6],
        measured_dq: [0.0; 6],
        apf: Some(free(robot.t_ns)),
        robot_hold: None,
    };
    core.step(&task, &input, &mut out);
    assert_eq!(
        out.mode,
        DriveMode::Fault(FaultReason::NonFiniteMeasurement)
    );
    assert_eq!(out.q_cmd, last.q_cmd);
    assert_eq!(out.dq_cmd, [0.0; 6]);
    // Sticky: good inputs do not clear it.
    robot.q = last.q_cmd;
    robot.dq = [0.0; 6];
    for _ in 0..10 {
        let s = robot.t_ns;
        robot.step(&mut core, &task, Some(free(s)), &mut out);
        assert_eq!(
            out.mode,
            DriveMode::Fault(FaultReason::NonFiniteMeasurement)
        );
        assert_eq!(out.q_cmd, last.q_cmd);
    }
    assert!(core.is_stopped());
}

#[test]
fn live_speed_scale_slows_the_timeline() {
    let cfg = DriverConfig::default();
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut out = DriverOutput::default();
    for _ in 0..500 {
        let s = robot.t_ns;
        robot.step(&mut core, &task, Some(free(s)), &mut out);
    }
    assert_eq!(out.time_scale, 1.0);
    let mut live = DriverConfig {
        speed_scale: 0.25,
        rate_hz: 1000.0, // structural: ignored by apply_config
        ..DriverConfig::default()
    };
    core.apply_config(&live).unwrap();
    assert_eq!(core.config().rate_hz, 500.0);
    // The rate falls to the new scale within 0.2 s (as fast as the joints can brake along
    // the path), then the timeline runs at a quarter of wall time.
    let mut t0 = 0.0;
    for k in 0..600 {
        let s = robot.t_ns;
        robot.step(&mut core, &task, Some(free(s)), &mut out);
        if k == 99 {
            t0 = out.task_time_s;
        }
        if k >= 100 {
            assert!(out.time_scale <= 0.25 + 1e-12, "{k}: {}", out.time_scale);
        }
    }
    assert!(
        (out.task_time_s - t0 - 0.25).abs() < 0.01,
        "{}",
        out.task_time_s - t0
    );
    live.kp[0] = -1.0;
    assert!(core.apply_config(&live).is_err());
    assert_eq!(core.config().speed_scale, 0.25);
}

#[test]
fn joint_limit_guard_stops_before_the_limit() {
    let cfg = DriverConfig {
        kp: [0.0; 6],
        ki: [0.0; 6],
        ..DriverConfig::default()
    };
    let (task, tc) = setup(&cfg);
    let upper = task.joint_limits()[0].1;
    let mut start = tc.home;
    start[0] = upper - 0.3;
    let mut core = DriverCore::new(&cfg, &task, start).unwrap();
    let mut robot = Ideal::new(start, &cfg);
    let mut out = DriverOutput::default();
    let mut highest = f64::MIN;
    for _ in 0..2000 {
        let mut apf = free(robot.t_ns);
        apf.q_dot_rep[0] = 2.0; // pushes joint 1 towards its upper limit
        robot.step(&mut core, &task, Some(apf), &mut out);
        highest = highest.max(out.q_cmd[0]);
        assert!(out.q_cmd[0] <= upper, "{} > {upper}", out.q_cmd[0]);
    }
    assert!(
        highest > upper - 0.05,
        "the guard lets the joint approach: {highest}"
    );
    assert!(out.dq_cmd[0].abs() < 1e-3);
}

/// The largest |q̇_cmd,j| / limit_j and jerk ratio |Δq̈_cmd,j| / (J_j·dt) over every cycle
/// (issue 10 item 7's `max_speed_ratio`).
struct SpeedWatch {
    vmax: [f64; 6],
    amax: [f64; 6],
    jerk_dt: [f64; 6],
    prev_ddq: [f64; 6],
    speed: f64,
    accel: f64,
    jerk: f64,
}

impl SpeedWatch {
    fn new(cfg: &DriverConfig) -> Self {
        Self {
            vmax: cfg.velocity_limit_rad_s,
            amax: cfg.acceleration_limit_rad_s2,
            jerk_dt: std::array::from_fn(|j| cfg.jerk_limit_rad_s3[j] / cfg.rate_hz),
            prev_ddq: [0.0; 6],
            speed: 0.0,
            accel: 0.0,
            jerk: 0.0,
        }
    }

    fn check(&mut self, out: &DriverOutput) {
        for j in 0..6 {
            assert!(out.dq_cmd[j].is_finite() && out.ddq_cmd[j].is_finite());
            self.speed = self.speed.max(out.dq_cmd[j].abs() / self.vmax[j]);
            self.accel = self.accel.max(out.ddq_cmd[j].abs() / self.amax[j]);
            self.jerk = self
                .jerk
                .max((out.ddq_cmd[j] - self.prev_ddq[j]).abs() / self.jerk_dt[j]);
        }
        self.prev_ddq = out.ddq_cmd;
    }

    fn assert_within(&self, case: &str) {
        println!(
            "{case}: max speed ratio {:.6}, acceleration ratio {:.6}, jerk ratio {:.6}",
            self.speed, self.accel, self.jerk
        );
        assert!(
            self.speed <= 1.0 + 1e-9,
            "{case}: max speed ratio {}",
            self.speed
        );
        assert!(
            self.accel <= 1.0 + 1e-9,
            "{case}: acceleration ratio {}",
            self.accel
        );
        assert!(self.jerk <= 1.0 + 1e-6, "{case}: jerk ratio {}", self.jerk);
    }
}

fn full_speed_task(cfg: &DriverConfig) -> (dapf_driver::Task, dapf_driver::TaskConfig) {
    full_speed_task_with_margin(cfg, dapf_driver::TaskConfig::default().reference_margin)
}

fn full_speed_task_with_margin(
    cfg: &DriverConfig,
    reference_margin: f64,
) -> (dapf_driver::Task, dapf_driver::TaskConfig) {
    let model = dapf_kinematics::builtin("ur10e").unwrap();
    let tc = dapf_driver::TaskConfig {
        speed_scale: 1.0,
        reference_margin,
        ..dapf_driver::TaskConfig::default()
    };
    (dapf_driver::Task::new(&model, &tc, cfg).unwrap(), tc)
}

/// `tracking/speed-100` in miniature: the real task at 100 % speed in closed loop with the
/// lagging, delayed sim robot never commands a joint faster than its limit, neither with
/// the reference planned at the limits (`reference_margin = 0`, the plan before the fix:
/// max speed ratio 1.046 before the fix) nor with the default margin.
#[test]
fn full_task_speed_on_the_sim_backend_keeps_every_joint_within_its_speed_limit() {
    use dapf_driver::{HardwareBackend, RobotCommand, RobotState, SimBackend};
    for rate in [500.0, 1000.0] {
        let cfg = DriverConfig {
            rate_hz: rate,
            ..DriverConfig::default()
        };
        let mut max_errors = [0.0; 2];
        for (m, margin) in [0.0, dapf_driver::TaskConfig::default().reference_margin]
            .into_iter()
            .enumerate()
        {
            let (task, tc) = full_speed_task_with_margin(&cfg, margin);
            let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
            let mut robot = SimBackend::new(&cfg.sim, tc.home).unwrap();
            robot.configure().unwrap();
            robot.activate().unwrap();
            let dt = cfg.dt_s();
            let dt_ns = (dt * 1e9).round() as u64;
            let mut state = RobotState::default();
            let mut out = DriverOutput::default();
            let mut watch = SpeedWatch::new(&cfg);
            let cycles = (2.0 * task.loop_duration_s() * rate) as u64;
            for k in 0..cycles {
                let t_ns = k * dt_ns;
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
                watch.check(&out);
                max_errors[m] = f64::max(max_errors[m], norm(&out.tracking_error));
                let cmd = RobotCommand {
                    q: out.q_cmd,
                    dq: out.dq_cmd,
                    ddq: out.ddq_cmd,
                };
                robot.write(t_ns, dt, &cmd).unwrap();
            }
            assert!(out.loop_index >= 1, "the task ran: {}", out.task_time_s);
            watch.assert_within(&format!(
                "sim backend, 100 % task speed, {rate} Hz, reference_margin {margin}: \
                 max tracking error {:.4} rad",
                max_errors[m]
            ));
        }
        // The margin leaves the PID the room to track as closely as at half speed
        // (closed_loop.rs); planned at the limits the arm falls 0.5 rad behind.
        assert!(
            max_errors[1] < 0.05 && max_errors[0] > 0.1,
            "tracking error without and with the margin: {max_errors:?}"
        );
    }
}

/// PID off and no pausing: the target velocity is exactly the reference's plus the
/// repulsion the test sets, and the feed-forward acceleration is the reference's.
fn open_loop_cfg() -> DriverConfig {
    DriverConfig {
        kp: [0.0; 6],
        ki: [0.0; 6],
        pause_error_rad: 1e3,
        ..DriverConfig::default()
    }
}

/// Repulsion that holds the target velocity of every joint at `share` × its limit while
/// the reference (read at the core's task time) moves on.
fn hold_target(
    task: &dapf_driver::Task,
    cfg: &DriverConfig,
    out: &DriverOutput,
    share: f64,
) -> [f64; 6] {
    let r = task.sample(out.task_time_s);
    std::array::from_fn(|j| share * cfg.velocity_limit_rad_s[j] - r.dq[j])
}

/// Seeded shares of the limit (just under, at and above it), held for 10–300 cycles with
/// alternating signs so the joints stay near home.
struct Shares {
    rng: rand_chacha::ChaCha8Rng,
    share: f64,
    hold: u32,
}

impl Shares {
    fn new(seed: u64) -> Self {
        use rand::SeedableRng;
        Self {
            rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed),
            share: -1.0,
            hold: 0,
        }
    }

    fn next(&mut self) -> f64 {
        use rand::Rng;
        const SHARES: [f64; 7] = [0.99, 1.0, 1.2, 0.9, 2.0, 0.999, 0.5];
        if self.hold == 0 {
            self.hold = self.rng.random_range(10..300);
            let sign = -self.share.signum();
            self.share = sign * SHARES[self.rng.random_range(0..SHARES.len())];
        }
        self.hold -= 1;
        self.share
    }
}

/// The target velocity held just under, at or above the limit (repulsion cancelling the
/// reference's velocity, so the target stays put while the reference's feed-forward
/// acceleration swings between ±A) or stepped to twice the limit, on every joint, at every
/// phase of the task at 100 % speed: never an overshoot. Before the fix: 1.239 (a target
/// (v_t ≈ v_lim, a_t = −A) reached from below passes v_t + A²/2J).
#[test]
fn a_target_velocity_held_at_or_stepped_above_the_limit_is_met_without_overshoot() {
    let cfg = open_loop_cfg();
    let (task, tc) = full_speed_task(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut out = DriverOutput::default();
    let mut watch = SpeedWatch::new(&cfg);
    let mut shares = Shares::new(3);
    for _ in 0..(4.0 * task.loop_duration_s() * cfg.rate_hz) as usize {
        let mut apf = free(robot.t_ns);
        apf.q_dot_rep = hold_target(&task, &cfg, &out, shares.next());
        robot.step(&mut core, &task, Some(apf), &mut out);
        assert_eq!(out.mode, DriveMode::Tracking);
        watch.check(&out);
    }
    watch.assert_within("target held at or stepped above the limit");
}

/// Where braking the current acceleration at full jerk takes each joint's speed:
/// max(Φ, −Ψ) with Φ = v + max(a, 0)²/2J, Ψ = v − min(a, 0)²/2J.
fn braking_reach(cfg: &DriverConfig, out: &DriverOutput) -> [f64; 6] {
    std::array::from_fn(|j| {
        let (v, a, jk) = (out.dq_cmd[j], out.ddq_cmd[j], cfg.jerk_limit_rad_s3[j]);
        (v + a.max(0.0).powi(2) / (2.0 * jk)).max(-(v - a.min(0.0).powi(2) / (2.0 * jk)))
    })
}

/// Policy for APF limits that drop faster than the jerk and acceleration limits allow:
/// the fastest jerk-limited brake towards them. At seeded moments with every joint driven
/// near its limit, q̇⁻ = q̇⁺ = 0 arrives in one cycle: the robot's own limit holds, no speed
/// rises above where braking the current acceleration takes it, the arm is at rest within
/// the worst-case stop time and stays there; then the limits come back in one cycle.
/// Before the fix: max speed ratio 1.149 (on the way back to a target after a release).
#[test]
fn an_apf_limit_that_drops_to_zero_in_one_cycle_is_met_by_the_fastest_jerk_limited_brake() {
    use rand::{Rng, SeedableRng};
    let cfg = open_loop_cfg();
    let (task, tc) = full_speed_task(&cfg);
    let stop_cycles = (0..6)
        .map(|j| {
            worst_case_stop_time_s(
                cfg.velocity_limit_rad_s[j],
                cfg.acceleration_limit_rad_s2[j],
                cfg.jerk_limit_rad_s3[j],
            )
        })
        .fold(0.0, f64::max)
        * cfg.rate_hz;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut watch = SpeedWatch::new(&cfg);
    let mut out = DriverOutput::default();
    let mut shares = Shares::new(5);
    let mut fastest_drop: f64 = 0.0;
    for _ in 0..20 {
        for _ in 0..rng.random_range(50..600) {
            let mut apf = free(robot.t_ns);
            apf.q_dot_rep = hold_target(&task, &cfg, &out, shares.next());
            robot.step(&mut core, &task, Some(apf), &mut out);
            watch.check(&out);
        }
        let reach = braking_reach(&cfg, &out);
        fastest_drop = fastest_drop.max(
            (0..6)
                .map(|j| out.dq_cmd[j].abs() / cfg.velocity_limit_rad_s[j])
                .fold(0.0, f64::max),
        );
        let mut at_rest = None;
        for k in 0..400 {
            let mut apf = free(robot.t_ns);
            // The APF's stop: no speed allowed and nothing repelled (a repulsion would
            // come on top of the limits, module docs of the core).
            apf.q_dot_rep = [0.0; 6];
            apf.q_dot_min = [0.0; 6];
            apf.q_dot_max = [0.0; 6];
            robot.step(&mut core, &task, Some(apf), &mut out);
            watch.check(&out);
            assert_eq!(out.mode, DriveMode::Tracking);
            for j in 0..6 {
                assert!(
                    out.dq_cmd[j].abs() <= reach[j] + 1e-9,
                    "joint {j}: {} above the braking reach {}",
                    out.dq_cmd[j],
                    reach[j]
                );
            }
            let rest = out.dq_cmd.iter().all(|v| v.abs() <= 1e-9);
            match at_rest {
                None if rest => at_rest = Some(k + 1),
                Some(_) => assert!(rest, "stays at rest: {:?}", out.dq_cmd),
                None => {}
            }
        }
        let at_rest = at_rest.expect("the arm comes to rest under a zero APF limit");
        assert!(
            at_rest as f64 <= stop_cycles + 1.0,
            "at rest after {at_rest} cycles, worst case {stop_cycles}"
        );
    }
    assert!(
        fastest_drop > 0.95,
        "a drop from near the limit: {fastest_drop}"
    );
    watch.assert_within("APF limits dropping to 0 and coming back");
}

/// Flickering APF limits (each joint's q̇⁺ and q̇⁻ jump between 0, the full limit and
/// values between every 1–5 cycles, seeded) under targets held near or above the limit:
/// the robot's limit holds every cycle, and an APF limit is respected in every cycle that
/// starts from a state from which it can be respected jerk-limited (Φ ≤ q̇⁺, Ψ ≥ q̇⁻).
/// Before the fix: max speed ratio 1.216.
#[test]
fn flickering_apf_limits_hold_the_robot_limit_and_every_feasible_apf_limit() {
    use rand::{Rng, SeedableRng};
    let cfg = open_loop_cfg();
    let (task, tc) = full_speed_task(&cfg);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut watch = SpeedWatch::new(&cfg);
    let mut out = DriverOutput::default();
    let mut shares = Shares::new(9);
    let mut apf = free(0);
    let mut hold = 0;
    let mut feasible_checks = 0usize;
    for _ in 0..(4.0 * task.loop_duration_s() * cfg.rate_hz) as usize {
        if hold == 0 {
            hold = rng.random_range(1..6);
            for j in 0..6 {
                let v = cfg.velocity_limit_rad_s[j];
                let pick = |rng: &mut rand_chacha::ChaCha8Rng| match rng.random_range(0..3) {
                    0 => 0.0,
                    1 => v,
                    _ => rng.random_range(0.0..v),
                };
                apf.q_dot_max[j] = pick(&mut rng);
                apf.q_dot_min[j] = -pick(&mut rng);
            }
        }
        hold -= 1;
        apf.stamp_ns = robot.t_ns;
        apf.q_dot_rep = hold_target(&task, &cfg, &out, shares.next());
        let before = out;
        robot.step(&mut core, &task, Some(apf), &mut out);
        assert_eq!(out.mode, DriveMode::Tracking);
        watch.check(&out);
        for j in 0..6 {
            let jk = cfg.jerk_limit_rad_s3[j];
            let (v, a) = (before.dq_cmd[j], before.ddq_cmd[j]);
            // The limits bound the attraction; the repulsion comes on top.
            let rep = apf.q_dot_rep[j];
            let (lo, hi) = (
                apf.q_dot_min[j] + rep.min(0.0),
                apf.q_dot_max[j] + rep.max(0.0),
            );
            if v + a.max(0.0).powi(2) / (2.0 * jk) <= hi {
                feasible_checks += 1;
                assert!(
                    out.dq_cmd[j] <= hi + 1e-9,
                    "joint {j}: {} above a feasible q̇⁺ + q̇_rep = {hi} from (v, a) = ({v}, {a})",
                    out.dq_cmd[j],
                );
            }
            if v - a.min(0.0).powi(2) / (2.0 * jk) >= lo {
                feasible_checks += 1;
                assert!(
                    out.dq_cmd[j] >= lo - 1e-9,
                    "joint {j}: {} below a feasible q̇⁻ + q̇_rep = {lo} from (v, a) = ({v}, {a})",
                    out.dq_cmd[j],
                );
            }
        }
    }
    assert!(feasible_checks > 10_000, "{feasible_checks}");
    watch.assert_within("flickering APF limits");
}
