//! The task trajectory: IK of the default waypoints, continuity, limits, wrapping, errors.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

use dapf_driver::{DriverConfig, Task, TaskBuildError, TaskConfig, WaypointConfig};
use dapf_kinematics::{builtin, forward_kinematics, Workspace};

fn ur10e() -> dapf_kinematics::Model {
    builtin("ur10e").unwrap()
}

#[test]
fn default_task_reaches_every_waypoint_pose() {
    let model = ur10e();
    let cfg = TaskConfig::default();
    let task = Task::new(&model, &cfg, &DriverConfig::default()).unwrap();
    assert_eq!(task.joint_waypoints().len(), cfg.waypoints.len() + 1);
    assert_eq!(task.joint_waypoints()[0], cfg.home);
    let mut ws = Workspace::new(&model);
    for (w, q) in cfg.waypoints.iter().zip(&task.joint_waypoints()[1..]) {
        forward_kinematics(&model, &mut ws, q).unwrap();
        let p = ws.tcp().translation.vector;
        for k in 0..3 {
            assert!((p[k] - w.position[k]).abs() < 1e-6, "{}: {p:?}", w.name);
        }
        // Tool pointing down: flange z along -z of the base.
        let z = ws.tcp().rotation * nalgebra::Vector3::z();
        assert!((z.z + 1.0).abs() < 1e-6, "{}: z axis {z:?}", w.name);
        // On or above the table.
        assert!(p.z >= 0.0);
    }
    println!("loop {} s", task.loop_duration_s());
    for (n, q) in task.waypoint_names().iter().zip(task.joint_waypoints()) {
        println!("{n:>16} {q:.3?}");
    }
}

#[test]
fn default_loop_is_continuous_within_joint_and_driver_limits() {
    let model = ur10e();
    let cfg = TaskConfig::default();
    let limits = DriverConfig::default();
    let task = Task::new(&model, &cfg, &limits).unwrap();
    let len = task.loop_duration_s();
    let dt = 1e-3;
    let steps = (len / dt) as usize;
    let mut prev = task.sample(0.0);
    assert_eq!(prev.q, cfg.home);
    let mut visited = vec![false; task.joint_waypoints().len()];
    for k in 1..=steps {
        let p = task.sample(k as f64 * dt);
        visited[p.waypoint] = true;
        for j in 0..6 {
            let joint = &model.joints()[j].limits;
            assert!(joint.contains(p.q[j]), "joint {j} at {}", p.q[j]);
            let vmax = cfg.speed_scale * limits.velocity_limit_rad_s[j];
            let amax = cfg.speed_scale * limits.acceleration_limit_rad_s2[j];
            assert!(p.dq[j].abs() <= vmax + 1e-9, "joint {j} speed {}", p.dq[j]);
            assert!(p.ddq[j].abs() <= amax + 1e-9);
            // Position continuity: one step moves no more than vmax * dt.
            assert!((p.q[j] - prev.q[j]).abs() <= vmax * dt + 1e-9);
        }
        prev = p;
    }
    assert!(visited.iter().all(|v| *v));
    // The loop closes: the end equals the start.
    let end = task.sample(len - 1e-9);
    for j in 0..6 {
        assert!((end.q[j] - cfg.home[j]).abs() < 1e-6);
    }
}

#[test]
fn sample_wraps_modulo_the_loop() {
    let model = ur10e();
    let task = Task::new(&model, &TaskConfig::default(), &DriverConfig::default()).unwrap();
    let len = task.loop_duration_s();
    for t in [0.3, 2.7, 5.1, len * 0.77] {
        let a = task.sample(t);
        let b = task.sample(t + 3.0 * len);
        assert_eq!(a.loop_index, 0);
        assert_eq!(b.loop_index, 3);
        assert_eq!(a.waypoint, b.waypoint);
        for j in 0..6 {
            assert!((a.q[j] - b.q[j]).abs() < 1e-7);
            assert!((a.dq[j] - b.dq[j]).abs() < 1e-6);
        }
    }
}

#[test]
fn slower_speed_scale_makes_a_longer_loop() {
    let model = ur10e();
    let fast = Task::new(&model, &TaskConfig::default(), &DriverConfig::default()).unwrap();
    let slow_cfg = TaskConfig {
        speed_scale: 0.25,
        ..TaskConfig::default()
    };
    let slow = Task::new(&model, &slow_cfg, &DriverConfig::default()).unwrap();
    let c = TaskConfig::default();
    let dwell: f64 = c.dwell_s
        + c.waypoints
            .iter()
            .map(|w| w.dwell_s.unwrap_or(c.dwell_s))
            .sum::<f64>();
    let (f, s) = (
        fast.loop_duration_s() - dwell,
        slow.loop_duration_s() - dwell,
    );
    // Half the velocity limit, the same v/a and a/j ratios: cruise phases take twice as long.
    assert!(s > f * 1.5 && s < f * 2.0 + 1e-9, "{s} vs {f}");
}

/// At 100 % task speed the reference keeps `reference_margin` of every driver limit free
/// for the PID and the repulsion; below 1 − margin the speed scale alone sets the share.
#[test]
fn the_full_speed_reference_keeps_the_margin_below_the_driver_limits() {
    let model = ur10e();
    let limits = DriverConfig::default();
    let full = TaskConfig {
        speed_scale: 1.0,
        ..TaskConfig::default()
    };
    assert_eq!(full.reference_margin, 0.2);
    assert_eq!(full.limit_share(), 0.8);
    let task = Task::new(&model, &full, &limits).unwrap();
    let (mut speed, mut accel): (f64, f64) = (0.0, 0.0);
    let dt = 1e-3;
    for k in 0..=(task.loop_duration_s() / dt) as usize {
        let p = task.sample(k as f64 * dt);
        for j in 0..6 {
            speed = speed.max(p.dq[j].abs() / limits.velocity_limit_rad_s[j]);
            accel = accel.max(p.ddq[j].abs() / limits.acceleration_limit_rad_s2[j]);
        }
    }
    println!("100 % task speed: reference speed ratio {speed:.4}, acceleration ratio {accel:.4}");
    assert!(
        speed <= 0.8 + 1e-9 && accel <= 0.8 + 1e-9,
        "{speed} {accel}"
    );
    assert!(accel > 0.75, "the reference does use its share: {accel}");
    let unmargined = TaskConfig {
        reference_margin: 0.0,
        ..full.clone()
    };
    let at_limits = Task::new(&model, &unmargined, &limits).unwrap();
    assert!(at_limits.loop_duration_s() < task.loop_duration_s());
    // The default speed scale 0.5 lies below 1 − margin: the margin changes nothing.
    let half = Task::new(&model, &TaskConfig::default(), &limits).unwrap();
    let half_unmargined = TaskConfig {
        reference_margin: 0.0,
        ..TaskConfig::default()
    };
    let half_at_limits = Task::new(&model, &half_unmargined, &limits).unwrap();
    assert_eq!(half.loop_duration_s(), half_at_limits.loop_duration_s());
}

#[test]
fn unreachable_waypoint_is_named() {
    let model = ur10e();
    let mut cfg = TaskConfig::default();
    cfg.waypoints[2] = WaypointConfig {
        name: "far_away".into(),
        position: [3.0, 0.0, 0.5],
        rpy: [std::f64::consts::PI, 0.0, 0.0],
        dwell_s: None,
    };
    let err = Task::new(&model, &cfg, &DriverConfig::default()).unwrap_err();
    assert!(
        matches!(err, TaskBuildError::NoIk { index: 2, .. }),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.starts_with("task.waypoints[2] \"far_away\": no IK solution"),
        "{msg}"
    );
}

#[test]
fn invalid_keys_are_named() {
    let model = ur10e();
    let cfg = TaskConfig {
        speed_scale: 1.5,
        ..TaskConfig::default()
    };
    let msg = Task::new(&model, &cfg, &DriverConfig::default())
        .unwrap_err()
        .to_string();
    assert_eq!(msg, "task.speed_scale = 1.5: must lie in [0.01, 1]");
    for (margin, shown) in [(0.6, "0.6"), (-0.1, "-0.1"), (f64::NAN, "NaN")] {
        let cfg = TaskConfig {
            reference_margin: margin,
            ..TaskConfig::default()
        };
        let msg = Task::new(&model, &cfg, &DriverConfig::default())
            .unwrap_err()
            .to_string();
        assert_eq!(
            msg,
            format!("task.reference_margin = {shown}: must lie in [0, 0.5]")
        );
    }
    let mut cfg = TaskConfig::default();
    cfg.waypoints[1].dwell_s = Some(-1.0);
    let msg = Task::new(&model, &cfg, &DriverConfig::default())
        .unwrap_err()
        .to_string();
    assert!(
        msg.contains("task.waypoints[1] \"pick_1\": dwell_s = -1"),
        "{msg}"
    );
    let mut cfg = TaskConfig::default();
    cfg.waypoints[3].name = cfg.waypoints[0].name.clone();
    assert!(matches!(
        Task::new(&model, &cfg, &DriverConfig::default()),
        Err(TaskBuildError::BadName { index: 3, .. })
    ));
    let mut cfg = TaskConfig::default();
    cfg.home[1] = 7.0;
    assert!(matches!(
        Task::new(&model, &cfg, &DriverConfig::default()),
        Err(TaskBuildError::HomeOutOfLimits { joint: 1, .. })
    ));
}

#[test]
fn tcp_offset_moves_the_flange_up() {
    let model = ur10e();
    let cfg = TaskConfig {
        tcp_offset_m: 0.1,
        ..TaskConfig::default()
    };
    let task = Task::new(&model, &cfg, &DriverConfig::default()).unwrap();
    let mut ws = Workspace::new(&model);
    // pick_1 is waypoint 2 (index 1 in the config): the flange sits 0.1 m above it.
    forward_kinematics(&model, &mut ws, &task.joint_waypoints()[2]).unwrap();
    let p = ws.tcp().translation.vector;
    let w = &cfg.waypoints[1].position;
    assert!((p.z - (w[2] + 0.1)).abs() < 1e-6, "{p:?}");
    assert!((p.x - w[0]).abs() < 1e-6);
}

#[test]
fn a_tool_transform_places_its_tcp_on_every_waypoint() {
    // Issue 16: a gripper off the flange axis and tilted 30° about y.
    let model = ur10e();
    let text = "tool = { xyz = [0.05, 0.0, 0.15], rpy = [0.0, 0.5235987755982988, 0.0] }";
    let cfg: TaskConfig = toml::from_str(text).unwrap();
    let tool = dapf_kinematics::from_xyz_rpy([0.05, 0.0, 0.15], [0.0, 30f64.to_radians(), 0.0]);
    assert_eq!(cfg.tool_frame(), tool);
    let task = Task::new(&model, &cfg, &DriverConfig::default()).unwrap();
    let tooled = cfg.tooled(&model);
    let (mut ws, mut flange) = (Workspace::new(&tooled), Workspace::new(&model));
    for (w, q) in cfg.waypoints.iter().zip(&task.joint_waypoints()[1..]) {
        forward_kinematics(&tooled, &mut ws, q).unwrap();
        let want = dapf_kinematics::from_xyz_rpy(w.position, w.rpy);
        let dp = (ws.tcp().translation.vector - want.translation.vector).norm();
        let dr = (ws.tcp().rotation.matrix() - want.rotation.matrix())
            .abs()
            .max();
        assert!(dp < 1e-6 && dr < 1e-6, "{}: {dp} {dr}", w.name);
        // The flange is elsewhere: the tool is what the waypoint places.
        forward_kinematics(&model, &mut flange, q).unwrap();
        assert!(
            (flange.tcp() * tool)
                .translation
                .vector
                .metric_distance(&want.translation.vector)
                < 1e-6
        );
        assert!(
            flange
                .tcp()
                .translation
                .vector
                .metric_distance(&want.translation.vector)
                > 0.15
        );
    }
    // tcp_offset_m is z-only shorthand for the same thing.
    let short = TaskConfig {
        tcp_offset_m: 0.1,
        ..TaskConfig::default()
    };
    let long = TaskConfig {
        tool: Some(dapf_driver::ToolConfig {
            xyz: [0.0, 0.0, 0.1],
            rpy: [0.0; 3],
        }),
        ..TaskConfig::default()
    };
    assert_eq!(short.tool_frame(), long.tool_frame());
}

#[test]
fn a_tool_and_tcp_offset_m_together_or_out_of_range_are_refused() {
    let both = TaskConfig {
        tcp_offset_m: 0.1,
        tool: Some(dapf_driver::ToolConfig {
            xyz: [0.0, 0.0, 0.2],
            rpy: [0.0; 3],
        }),
        ..TaskConfig::default()
    };
    assert_eq!(
        both.validate().unwrap_err().to_string(),
        "task.tcp_offset_m = 0.1 and task.tool are both set: tcp_offset_m is shorthand for \
         tool = { xyz = [0, 0, 0.1] }; write the whole tool in task.tool and drop tcp_offset_m"
    );
    let far = TaskConfig {
        tool: Some(dapf_driver::ToolConfig {
            xyz: [0.0, 1.5, 0.0],
            rpy: [0.0; 3],
        }),
        ..TaskConfig::default()
    };
    assert_eq!(
        far.validate().unwrap_err().to_string(),
        "task.tool.xyz[1] = 1.5: must lie in [-1, 1]"
    );
    let bad: Result<TaskConfig, _> =
        toml::from_str("tool = { xyz = [0, 0, 0.1], rpx = [0, 0, 0] }");
    assert!(bad.unwrap_err().to_string().contains("rpx"));
}

#[test]
fn task_section_parses_from_toml() {
    let text = r#"
        home = [1.5708, -1.5708, 1.5708, -1.5708, -1.5708, 0.0]
        speed_scale = 0.3
        reference_margin = 0.2
        [[waypoints]]
        name = "a"
        position = [0.45, -0.75, 0.27]
        rpy = [3.14159, 0.0, 0.0]
        [[waypoints]]
        name = "b"
        position = [0.45, -0.75, 0.02]
        rpy = [3.14159, 0.0, 0.0]
        dwell_s = 0.4
    "#;
    let cfg: TaskConfig = toml::from_str(text).unwrap();
    assert_eq!(cfg.waypoints.len(), 2);
    assert_eq!(cfg.reference_margin, 0.2);
    assert_eq!(cfg.waypoints[1].dwell_s, Some(0.4));
    assert_eq!(cfg.dwell_s, TaskConfig::default().dwell_s);
    Task::new(&ur10e(), &cfg, &DriverConfig::default()).unwrap();
    assert!(toml::from_str::<TaskConfig>("speed = 1").is_err());
}
