//! The whole pipeline, end to end: `dapf start` on `config/default.toml` (with its own
//! state directory and iceoryx2 prefix, the scripted operator standing where the task's
//! reference path would run into them, and a 1.5 s restart back-off for the apf process)
//! starts the real camera, segmentation, apf and driver processes; the same again on
//! `config/two-cameras.toml` (a camera and a segmentation process per camera, the APF
//! fusing both). From the published joint states, the (first) camera's frames' scenario
//! time and the configured scene, each test proves that
//!
//! - the reference task alone would come closer to the operator than the safety distance
//!   (so avoidance is needed), while the robot, with the product's default controller
//!   (d-APF, whole-body repulsion, speed and separation monitoring), keeps more than it
//!   from the operator throughout, while they walk in towards the task included;
//! - no joint leaves its position or velocity limits;
//! - the robot completes pick & place loops while the operator comes and goes;
//! - `dapf camera record` writes frames that the replay source plays back;
//! - killing the apf process brings the robot to a jerk-limited stop within
//!   `driver.apf_timeout_ms + driver.max_stop_time_s`, and it moves on once the supervisor
//!   has restarted the apf process.
//!
//! Times and figures are printed; only behaviour is asserted.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use common::system::{joint_reader, recorder, shipped_config_with};
use common::Instance;
use dapf_camera::{CameraConfig, FrameOut, Operator, ReplaySource, SourceKind};
use dapf_driver::{DriverConfig, Task, TaskConfig};
use dapf_ipc_types::JointState;
use dapf_kinematics::{builtin, Model};
use dapf_runtime::monotonic_ns;
use dapf_scene::{min_separation, RobotBody};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::Value;

/// Only `[supervisor]` is templated: each test writes its configuration itself.
const CONFIG: &str = "[supervisor]\nstate_dir = \"{state}\"\niceoryx2_prefix = \"{prefix}\"\n";
/// The processes of `config/default.toml`.
const NAMES: [&str; 4] = ["camera", "segmentation", "apf", "driver"];

/// A 1.5 s restart back-off for the apf process (so that the whole stop can be seen), and
/// an operator who walks in at 3 s, stands 0.4 m beside the place area for 8 s and leaves.
const SCENARIO: &str = r#"
[processes.apf]
backoff_initial_ms = 1500

[camera.operator]
start_s = 3.0
repeat = false
path = [
  { t_s = 0.0, position = [-2.5, -0.75, 0.0] },
  { t_s = 2.0, position = [-0.85, -0.75, 0.0] },
  { t_s = 10.0, position = [-0.85, -0.75, 0.0] },
  { t_s = 12.0, position = [-2.5, -0.75, 0.0] },
]
"#;

/// Closest the robot may come to the operator, surface to surface, m.
const SAFETY_DISTANCE_M: f64 = 0.10;

/// Scenario time of the camera at monotonic `stamp_ns`: frame `seq` shows
/// `t = (seq − 1) / rate`, and time runs on between frames (at most one period).
fn scenario_time(frames: &[(u64, u64)], rate_hz: f64, stamp_ns: u64) -> Option<f64> {
    let i = frames.partition_point(|&(_, s)| s <= stamp_ns);
    let &(seq, s) = frames.get(i.checked_sub(1)?)?;
    let since = ((stamp_ns - s) as f64 / 1e9).min(1.0 / rate_hz);
    Some((seq - 1) as f64 / rate_hz + since)
}

struct Scene {
    model: Model,
    /// The first camera: its name (`""` for `[camera]`) and configuration.
    camera_name: String,
    camera: CameraConfig,
    driver: DriverConfig,
    task_cfg: TaskConfig,
}

impl Scene {
    fn load(it: &Instance) -> Self {
        let config =
            dapf_config::Config::load(&it.config, &dapf_scenario::SCHEMAS).expect("test config");
        let section =
            |name: &str| toml::Value::Table(config.sections.get(name).cloned().unwrap_or_default());
        let first = dapf_pipeline::cameras(&config.sections)
            .expect("cameras")
            .swap_remove(0);
        Self {
            model: builtin("ur10e").expect("ur10e"),
            camera_name: first.name,
            camera: first.config,
            driver: section("driver").try_into().expect("[driver]"),
            task_cfg: section("task").try_into().expect("[task]"),
        }
    }
}

fn joint_q(js: &JointState) -> [f64; 6] {
    std::array::from_fn(|j| js.position[j])
}

fn driver_loops(status: &Value) -> f64 {
    Instance::row(status, "driver")["probe"]
        .as_f64()
        .unwrap_or(0.0)
}

/// `dapf camera record` writes frames of the running camera `name` (`""`: `[camera]`)
/// that the replay source plays back: the size of the camera, with the scene (a fifth of
/// the view) in depth.
fn record_and_replay(it: &Instance, name: &str, camera: &CameraConfig) {
    let dir = it.dir.join("recorded");
    let mut args = vec![
        "camera",
        "record",
        "--frames",
        "3",
        "--out",
        dir.to_str().expect("utf-8 path"),
    ];
    if !name.is_empty() {
        args.extend(["--camera", name]);
    }
    let out = it.dapf(&args);
    assert!(out.status.success(), "{}", common::text(&out.stderr));
    let mut replay_cfg = camera.clone();
    replay_cfg.source = SourceKind::Replay;
    replay_cfg.replay.dir = dir;
    let mut replay = ReplaySource::open(&replay_cfg).expect("replay of the recording");
    assert_eq!(replay.len(), 3);
    let mut depth = vec![0u16; camera.pixels()];
    let mut color = vec![0u8; camera.pixels() * 3];
    for _ in 0..3 {
        let _ = replay
            .step(FrameOut::new(&mut depth, &mut color))
            .expect("replayed frame");
        let seen = depth.iter().filter(|&&d| d > 0).count();
        assert!(seen > camera.pixels() / 10, "{seen} pixels with depth");
        assert!(color.iter().any(|&c| c > 0));
    }
}

#[test]
fn the_pipeline_avoids_the_operator_completes_the_task_and_stops_without_apf() {
    let it = Instance::new("pipeline");
    it.write_config(&shipped_config_with("default.toml", &it, SCENARIO));
    run(&it, &NAMES);
}

#[test]
fn the_two_camera_pipeline_does_the_same() {
    let it = Instance::new("pipeline2");
    it.write_config(&shipped_config_with("two-cameras.toml", &it, SCENARIO));
    run(&it, &common::system::TWO_CAMERA_PROCESSES);
}

/// The whole test on the instance's configuration, whose processes are `names` (the first
/// a camera process, the last the driver).
fn run(it: &Instance, names: &[&str]) {
    let scene = Scene::load(it);
    let camera_row = names[0];
    // Every camera fused: the APF is not left on part of them.
    let fused = |s: &Value| {
        let apf = Instance::row(s, "apf");
        apf["state"] == "healthy" && apf["cameras_partial"] == false
    };
    let arm = dapf_kinematics::BodyModel::builtin("ur10e", &scene.model).expect("ur10e body");
    let mut body =
        RobotBody::new(&scene.model, &arm, 0.0, scene.camera.robot.color_bgr).expect("body");
    let mut operator = Operator::new(&scene.camera.operator).expect("operator");
    let task = Task::new(&scene.model, &scene.task_cfg, &scene.driver).expect("task");

    // Without avoidance, the task's reference path runs into the standing operator.
    let standing_t = 8.0;
    let reference_min = (0..(task.loop_duration_s() * 100.0) as usize)
        .map(|k| {
            let q = task.sample(k as f64 / 100.0).q;
            min_separation(body.update(&q), operator.shapes_at(standing_t))
        })
        .fold(f64::INFINITY, f64::min);
    println!("reference path to the standing operator: {reference_min:.3} m");
    assert!(
        reference_min < SAFETY_DISTANCE_M,
        "the scenario must need avoidance: {reference_min}"
    );

    it.start();
    let begin = Instant::now();
    // Frame services take one observer besides their consumer: record first.
    record_and_replay(it, &scene.camera_name, &scene.camera);
    let stop = Arc::new(AtomicBool::new(false));
    let depth = dapf_ipc_types::services::CameraServices::of(&scene.camera_name).depth;
    let rec = recorder(&it.prefix, stop.clone(), Some(&depth));
    it.wait_for("the cameras fused", fused);
    // The operator comes (3 s) and goes (15 s); two loops take about 28 s undisturbed.
    let status = it.wait_for_within("two task loops", Duration::from_secs(120), |s| {
        driver_loops(s) >= 2.0 && Instance::row(s, camera_row)["probe"].as_f64() > Some(16.0)
    });
    println!(
        "two loops after {:.1} s; {camera_row} at t = {:.1} s",
        begin.elapsed().as_secs_f64(),
        Instance::row(&status, camera_row)["probe"]
    );

    // Kill the apf process while the robot moves fast.
    let apf_pid = Instance::pid(&status, "apf");
    let mut joints = joint_reader(&it.prefix);
    let deadline = Instant::now() + Duration::from_secs(60);
    let killed_ns = loop {
        if let Some(js) = joints.1.poll() {
            if (0..6).any(|j| js.velocity[j].abs() > 0.3) {
                let now = monotonic_ns();
                kill(Pid::from_raw(apf_pid), Signal::SIGKILL).expect("kill apf");
                break now;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the robot never moved at 0.3 rad/s"
        );
        std::thread::sleep(Duration::from_millis(1));
    };
    let restarted = it.wait_for("apf restarted", |s| {
        let row = Instance::row(s, "apf");
        row["state"] == "healthy" && row["pid"].as_i64().is_some_and(|p| p as i32 != apf_pid)
    });
    let restarted_ns = monotonic_ns();
    let loops_at_restart = driver_loops(&restarted);
    it.wait_for_within("a loop after the restart", Duration::from_secs(60), |s| {
        driver_loops(s) >= loops_at_restart + 1.0
    });
    stop.store(true, Ordering::Relaxed);
    let record = rec.join().expect("recorder");
    let output = it.dapf(&["stop"]);
    assert!(output.status.success(), "{}", common::text(&output.stderr));

    // Every joint state: limits and separation.
    let limits = scene.model.joints();
    let rate = scene.camera.rate_hz;
    assert!(
        record.joints.len() > 10_000,
        "{} joint states",
        record.joints.len()
    );
    assert!(!record.frames.is_empty() && !record.commands.is_empty());
    let mut min_sep = f64::INFINITY;
    let mut min_any = f64::INFINITY;
    let mut min_at = 0.0;
    let mut near_s = 0.0;
    let mut timeline: Vec<f64> = Vec::new();
    for js in &record.joints {
        let q = joint_q(js);
        for (j, l) in limits.iter().enumerate() {
            assert!(
                l.limits.contains(q[j]),
                "joint {j} at {} outside its limits",
                q[j]
            );
            let v = js.velocity[j].abs();
            assert!(
                v <= scene.driver.velocity_limit_rad_s[j] * 1.01,
                "joint {j} at {v} rad/s"
            );
        }
        let Some(t) = scenario_time(&record.frames, rate, js.header.stamp_ns) else {
            continue;
        };
        let d = min_separation(body.update(&q), operator.shapes_at(t));
        let second = t as usize;
        if timeline.len() <= second {
            timeline.resize(second + 1, f64::INFINITY);
        }
        timeline[second] = timeline[second].min(d);
        if d < 0.4 {
            near_s += 1.0 / scene.driver.rate_hz;
        }
        // Reported apart: the closest approach once the operator has stood still for a
        // second (what the robot answers for alone).
        let here = operator.position_at(t);
        let standing =
            here == operator.position_at(t - 1.0) && here == operator.position_at(t + 0.05);
        if standing && d < min_sep {
            min_sep = d;
            min_at = t;
        }
        min_any = min_any.min(d);
    }
    println!(
        "closest approach to the standing operator {min_sep:.3} m at t = {min_at:.2} s, \
         {min_any:.3} m overall; {near_s:.1} s within 0.4 m; \
         {} joint states, {} frames, {} commands",
        record.joints.len(),
        record.frames.len(),
        record.commands.len()
    );
    let per_second: Vec<String> = timeline
        .iter()
        .enumerate()
        .filter(|(_, d)| d.is_finite())
        .map(|(t, d)| format!("{t}:{d:.2}"))
        .collect();
    println!(
        "closest approach per second of scenario time: {}",
        per_second.join(" ")
    );
    assert!(near_s > 1.0, "the operator never came near: {near_s} s");
    assert!(
        min_any > SAFETY_DISTANCE_M,
        "the robot came within {min_any} m of the operator (standing: {min_sep} m at t = \
         {min_at} s)"
    );

    // The stop after the kill: jerk-limited and within the configured time.
    let after_kill: Vec<&JointState> = record
        .joints
        .iter()
        .filter(|js| js.header.stamp_ns >= killed_ns && js.header.stamp_ns <= restarted_ns)
        .collect();
    let speed = |js: &JointState| (0..6).map(|j| js.velocity[j].abs()).fold(0.0, f64::max);
    let v0 = after_kill.first().map(|js| speed(js)).unwrap_or(0.0);
    let budget_ns =
        ((scene.driver.apf_timeout_ms * 1e-3 + scene.driver.max_stop_time_s) * 1e9) as u64;
    let stopped = after_kill
        .iter()
        .find(|js| speed(js) < 1e-3)
        .map(|js| js.header.stamp_ns - killed_ns);
    println!(
        "apf killed at {:.2} rad/s: stopped after {:?} ms (budget {} ms); restarted after {:.0} ms",
        v0,
        stopped.map(|ns| ns as f64 / 1e6),
        budget_ns / 1_000_000,
        (restarted_ns - killed_ns) as f64 / 1e6
    );
    let stopped = stopped.expect("the robot stopped after the apf was killed");
    // The sim's velocity lag (tau) and latency add to the commanded stop.
    let lag_ns = ((scene.driver.sim.tau_s * 5.0 + 0.01) * 1e9) as u64;
    assert!(stopped <= budget_ns + lag_ns, "stop took {stopped} ns");
    for w in after_kill.windows(2) {
        let dt = (w[1].header.stamp_ns - w[0].header.stamp_ns) as f64 / 1e9;
        if dt <= 0.0 || dt > 0.01 {
            continue;
        }
        for j in 0..6 {
            let jerk = (w[1].acceleration[j] - w[0].acceleration[j]).abs() / dt;
            // The commanded acceleration changes by at most jerk·dt per cycle; cycles of
            // the real clock may be a little longer or shorter than the nominal period.
            let nominal = 1.0 / scene.driver.rate_hz;
            assert!(
                jerk * dt <= scene.driver.jerk_limit_rad_s3[j] * nominal * 1.01 + 1e-9,
                "joint {j}: jerk {jerk} rad/s³ during the stop"
            );
        }
    }
    // And it moved again after the restart.
    let resumed = record
        .joints
        .iter()
        .filter(|js| js.header.stamp_ns > restarted_ns)
        .map(speed)
        .fold(0.0, f64::max);
    assert!(
        resumed > 0.1,
        "no motion after the restart: {resumed} rad/s"
    );
}
