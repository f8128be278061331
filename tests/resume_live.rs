//! The trajectory supervisor in the live pipeline (issue 18): `dapf start` on
//! `config/default.toml` (its own state directory and iceoryx2 prefix, the operator kept
//! out of view so that nothing but the frozen camera holds the arm back). While the arm
//! moves, the camera process is frozen with SIGSTOP for 0.25 s and then for 0.5 s (the
//! supervisor replaces it after 300 ms of missed heartbeats), then resumed with SIGCONT.
//! From `robot/joint_state`, read by this test's own process, the arm's speed after the
//! frames return stays within 1.02 × the task's planned speed (issue 18 asks for 1.1) (`task.speed_scale` × the
//! joint limits × `driver.speed_scale`): it resumes at its planned speed, with no sprint.
//! The APF commands show that the freeze held the arm back (scene unknown) and that no
//! repulsion acted.

mod common;

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use common::system::{default_config_with, joint_reader, recorder};
use common::Instance;
use dapf_driver::{DriverConfig, TaskConfig};
use dapf_runtime::monotonic_ns;
use nix::errno::Errno;
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;

/// Only `[supervisor]` is templated: the test writes `config/default.toml` itself.
const CONFIG: &str = "[supervisor]\nstate_dir = \"{state}\"\niceoryx2_prefix = \"{prefix}\"\n";
const NAMES: [&str; 4] = ["camera", "segmentation", "apf", "driver"];

/// The operator never enters the view.
const SCENE: &str = r#"
[camera.operator]
start_s = 1.0e6
"#;

/// Largest |v_j| / planned_j allowed after the frames return: issue 18 asks for 1.1; the
/// driver holds the attraction to the planned speed, so 1.02 leaves only the measurement's
/// rounding (the driver before the trajectory supervisor reached 1.045 and 1.074 here).
const BOUND: f64 = 1.02;

/// A freeze: when the camera was stopped and resumed, monotonic ns.
struct Freeze {
    stopped_ns: u64,
    resumed_ns: u64,
}

#[test]
fn a_frozen_camera_slows_the_arm_and_it_resumes_at_the_planned_speed() {
    let it = Instance::new("resume");
    it.write_config(&default_config_with(&it, SCENE));
    let config =
        dapf_config::Config::load(&it.config, &dapf_scenario::SCHEMAS).expect("test config");
    let section =
        |name: &str| toml::Value::Table(config.sections.get(name).cloned().unwrap_or_default());
    let driver: DriverConfig = section("driver").try_into().expect("[driver]");
    let task: TaskConfig = section("task").try_into().expect("[task]");
    let planned: [f64; 6] = std::array::from_fn(|j| {
        driver.speed_scale * task.speed_scale * driver.velocity_limit_rad_s[j]
    });

    it.start();
    let stop = Arc::new(AtomicBool::new(false));
    let rec = recorder(
        &it.prefix,
        stop.clone(),
        Some(dapf_ipc_types::services::CAMERA_DEPTH),
    );
    let mut joints = joint_reader(&it.prefix);
    let mut freezes = Vec::new();
    for hold in [Duration::from_millis(250), Duration::from_millis(500)] {
        // Freeze while the arm moves at least at half its planned speed on some joint.
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        loop {
            if let Some(js) = joints.1.poll() {
                if (0..6).any(|j| js.velocity[j].abs() > 0.5 * planned[j]) {
                    break;
                }
            }
            assert!(std::time::Instant::now() < deadline, "the arm never moved");
            std::thread::sleep(Duration::from_millis(1));
        }
        let camera = Instance::pid(&it.status(), "camera");
        let stopped_ns = monotonic_ns();
        kill(Pid::from_raw(camera), Signal::SIGSTOP).expect("SIGSTOP camera");
        std::thread::sleep(hold);
        // The supervisor may have replaced it meanwhile: then it is gone.
        match kill(Pid::from_raw(camera), Signal::SIGCONT) {
            Ok(()) | Err(Errno::ESRCH) => {}
            Err(e) => panic!("SIGCONT camera: {e}"),
        }
        freezes.push(Freeze {
            stopped_ns,
            resumed_ns: monotonic_ns(),
        });
        it.wait_for_within(
            "all healthy again",
            Duration::from_secs(30),
            Instance::all_healthy,
        );
        std::thread::sleep(Duration::from_secs(4));
    }
    stop.store(true, Ordering::Relaxed);
    let record = rec.join().expect("recorder");
    let output = it.dapf(&["stop"]);
    assert!(output.status.success(), "{}", common::text(&output.stderr));

    assert!(
        record
            .commands
            .iter()
            .all(|c| c.q_dot_rep.iter().all(|v| *v == 0.0)),
        "no repulsion acted: only the camera held the arm back"
    );
    for (k, f) in freezes.iter().enumerate() {
        let end = freezes.get(k + 1).map_or(u64::MAX, |n| n.stopped_ns);
        // The frames return: the first frame stamped after the resume.
        let back_ns = record
            .frames
            .iter()
            .map(|&(_, stamp)| stamp)
            .find(|&s| s > f.resumed_ns)
            .expect("frames returned");
        // The freeze held the arm back: the APF saw an unknown scene meanwhile.
        let unknown = record
            .commands
            .iter()
            .filter(|c| c.header.stamp_ns > f.stopped_ns && c.header.stamp_ns < back_ns)
            .filter(|c| c.scene_unknown == 1)
            .count();
        let ratio = |lo: u64, hi: u64| {
            record
                .joints
                .iter()
                .filter(|js| js.header.stamp_ns >= lo && js.header.stamp_ns < hi)
                .flat_map(|js| (0..6).map(move |j| js.velocity[j].abs() / planned[j]))
                .fold(0.0, f64::max)
        };
        let before = ratio(f.stopped_ns.saturating_sub(1_000_000_000), f.stopped_ns);
        let held = ratio(f.stopped_ns + 200_000_000, back_ns);
        let after = ratio(back_ns, end);
        let samples = record
            .joints
            .iter()
            .filter(|js| js.header.stamp_ns >= back_ns && js.header.stamp_ns < end)
            .count();
        println!(
            "freeze {k}: {:.0} ms, frames back {:.0} ms after the stop; {unknown} scene-unknown \
             commands; speed over the planned: {before:.3} before, {held:.3} held, {after:.3} \
             after the frames returned ({samples} joint states)",
            (f.resumed_ns - f.stopped_ns) as f64 / 1e6,
            (back_ns - f.stopped_ns) as f64 / 1e6,
        );
        assert!(
            unknown > 0,
            "freeze {k}: the APF never saw an unknown scene"
        );
        assert!(samples > 1000, "freeze {k}: {samples} joint states after");
        assert!(
            after <= BOUND,
            "freeze {k}: {after:.3} × the planned speed after the frames returned"
        );
    }
}
