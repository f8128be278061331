//! The driver control law on constructed cases.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

mod common;

use common::{free, setup, Ideal};
use dapf_driver::{
    worst_case_stop_time_s, DriveMode, DriverConfig, DriverConfigError, DriverCore, DriverInput,
    DriverOutput, FaultReason, StopReason,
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

#[test]
fn repulsion_moves_a_joint_against_the_attraction() {
    let cfg = DriverConfig {
        ki: [0.0; 6],
        ..DriverConfig::default()
    };
    let (task, tc) = setup(&cfg);
    let mut core = DriverCore::new(&cfg, &task, tc.home).unwrap();
    let mut robot = Ideal::new(tc.home, &cfg);
    let mut out = DriverOutput::default();
    for _ in 0..2000 {
        let mut apf = free(robot.t_ns);
        apf.q_dot_rep[4] = 0.5;
        robot.step(&mut core, &task, Some(apf), &mut out);
    }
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
    let frozen = core_task_time(core, robot, task, stamp, &mut out);
    let mut steps = 0;
    loop {
        let before = out.ddq_cmd;
        robot.step(core, task, Some(free(stamp)), &mut out);
        steps += 1;
        assert_eq!(
            out.task_time_s, frozen,
            "the timeline is frozen while stopping"
        );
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
    assert!(core.is_stopped());
    StopStats { stop_steps: steps }
}

/// The task time now (one probe step would change state, so read it from the last output).
fn core_task_time(
    core: &mut DriverCore,
    robot: &mut Ideal,
    task: &dapf_driver::Task,
    stamp: u64,
    out: &mut DriverOutput,
) -> f64 {
    // The first stale step already freezes the timeline: run it and return its time.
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
    // Stays stopped while stale.
    for _ in 0..200 {
        robot.step(&mut core, &task, Some(free(stamp)), &mut o);
        assert_eq!(o.mode, DriveMode::Stopped(StopReason::StaleCommand));
        assert_eq!(o.dq_cmd, [0.0; 6]);
    }
    let frozen = o.task_time_s;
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
    let t0 = out.task_time_s;
    for _ in 0..500 {
        let s = robot.t_ns;
        robot.step(&mut core, &task, Some(free(s)), &mut out);
        assert!(out.time_scale <= 0.25);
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
