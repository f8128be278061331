//! Two cameras, live: `dapf start` on `config/two-cameras.toml` (with its own state
//! directory and iceoryx2 prefix, and a 4 s restart back-off for the camera processes so
//! that a killed camera stays away long enough to be seen) starts a camera and a
//! segmentation process per camera, the apf and the driver. The test proves, from
//! `dapf status --json` and the APF's own `apf/state`, that
//!
//! - all six processes run healthy and the APF fuses both cameras;
//! - killing one camera process leaves the APF running on the other: the scene stays
//!   known, `dapf status` shows the APF as `partial` naming the camera in use, and the
//!   robot keeps moving; once the supervisor has restarted the camera, both are in use
//!   again;
//! - killing both camera processes makes the scene unknown;
//! - the two cameras' frames interleave, half a frame period apart, also after a restart.

mod common;

use std::time::{Duration, Instant};

use common::system::{depth_reader, joint_reader, latest_reader, shipped_config_with};
use common::Instance;
use dapf_ipc_types::services::CameraServices;
use dapf_ipc_types::{services, ApfState};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use serde_json::Value;

/// Only `[supervisor]` is templated: the test writes `config/two-cameras.toml` itself.
const CONFIG: &str = "[supervisor]\nstate_dir = \"{state}\"\niceoryx2_prefix = \"{prefix}\"\n";
const NAMES: [&str; 6] = common::system::TWO_CAMERA_PROCESSES;

const OVERRIDES: &str = r#"
[processes.camera_front]
backoff_initial_ms = 4000
backoff_max_ms = 8000

[processes.camera_side]
backoff_initial_ms = 4000
backoff_max_ms = 8000
"#;

/// How far the side camera's frames fall after the front camera's, ms modulo the frame
/// period, from the exposure stamps of ten frames of each.
fn camera_offset_ms(prefix: &str) -> f64 {
    let period_ns = dapf_pipeline::period_ns(30.0);
    let phase = |name: &str| {
        let service = CameraServices::of(name).depth;
        let (_node, mut reader) = depth_reader(prefix, &service);
        let (mut phases, start) = (Vec::new(), Instant::now());
        let mut last = None;
        while phases.len() < 10 {
            assert!(
                start.elapsed() < Duration::from_secs(5),
                "{service}: no frames"
            );
            reader.poll();
            if let Some((h, _)) = reader.latest() {
                if last != Some(h.header.seq) {
                    last = Some(h.header.seq);
                    phases.push(h.header.stamp_ns % period_ns);
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        phases.sort_unstable();
        phases[phases.len() / 2]
    };
    let (front, side) = (phase("front"), phase("side"));
    ((side + period_ns - front) % period_ns) as f64 * 1e-6
}

fn all_healthy(status: &Value) -> bool {
    NAMES
        .iter()
        .all(|n| Instance::row(status, n)["state"] == "healthy")
}

fn apf_partial(status: &Value) -> bool {
    Instance::row(status, "apf")["cameras_partial"] == true
}

fn apf_error(status: &Value) -> String {
    Instance::row(status, "apf")["last_error"]
        .as_str()
        .unwrap_or_default()
        .to_owned()
}

/// `apf/state` samples over `window`: (states seen, of them with the scene unknown).
fn scene_over(reader: &mut dapf_runtime::LatestReader<ApfState>, window: Duration) -> (u32, u32) {
    let start = Instant::now();
    let (mut seen, mut unknown) = (0, 0);
    let mut last = None;
    while start.elapsed() < window {
        reader.poll();
        if let Some(s) = reader.latest() {
            if last != Some(s.header.seq) {
                last = Some(s.header.seq);
                seen += 1;
                unknown += u32::from(s.flags & ApfState::SCENE_UNKNOWN != 0);
            }
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    (seen, unknown)
}

#[test]
fn one_camera_down_leaves_the_other_in_use_both_down_make_the_scene_unknown() {
    let it = Instance::new("two_cameras");
    it.write_config(&shipped_config_with("two-cameras.toml", &it, OVERRIDES));
    let check = it.check();
    assert!(check.status.success(), "{}", common::text(&check.stderr));
    let started = Instant::now();
    it.start();
    let status = it.wait_for("all six processes healthy, both cameras in use", |s| {
        all_healthy(s) && !apf_partial(s)
    });
    eprintln!(
        "all healthy, both cameras fused, {:.1} s after dapf start",
        started.elapsed().as_secs_f64()
    );
    // Interleaved: the side camera (second by name) half a period after the front one.
    let offset = camera_offset_ms(&it.prefix);
    eprintln!("the side camera's frames {offset:.2} ms after the front camera's");
    assert!((offset - 16.667).abs() < 2.0, "offset {offset} ms");
    let (_node, mut states) = latest_reader::<ApfState>(&it.prefix, services::APF_STATE);
    let (_jnode, mut joints) = joint_reader(&it.prefix);
    let (seen, unknown) = scene_over(&mut states, Duration::from_millis(500));
    assert!(
        seen > 100 && unknown == 0,
        "{seen} states, {unknown} unknown"
    );

    // One camera down: the APF goes on with the other.
    let front = Instance::pid(&status, "camera_front");
    kill(Pid::from_raw(front), Signal::SIGKILL).expect("kill camera_front");
    let killed = Instant::now();
    let status = it.wait_for_within(
        "the APF on the side camera alone",
        Duration::from_secs(3),
        apf_partial,
    );
    let error = apf_error(&status);
    eprintln!(
        "camera_front killed: apf partial after {:.0} ms: {error}",
        killed.elapsed().as_secs_f64() * 1e3
    );
    assert!(
        error.contains("cameras in use: side; no fresh frame from: front"),
        "{error}"
    );
    assert_eq!(Instance::row(&status, "apf")["state"], "healthy");
    joints.poll();
    let before = joints.latest().expect("joint state").position;
    let (seen, unknown) = scene_over(&mut states, Duration::from_millis(1000));
    joints.poll();
    let after = joints.latest().expect("joint state").position;
    let moved: f64 = (0..6).map(|j| (after[j] - before[j]).abs()).sum();
    eprintln!("one camera: {seen} states, {unknown} unknown; the arm moved {moved:.3} rad");
    assert!(
        seen > 200 && unknown == 0,
        "{seen} states, {unknown} unknown"
    );
    assert!(moved > 0.01, "the arm stood still: {moved} rad");

    // The supervisor restarts it; then both are fused again.
    let status = it.wait_for("camera_front restarted and fused again", |s| {
        all_healthy(s) && !apf_partial(s) && Instance::pid(s, "camera_front") != front
    });
    eprintln!(
        "camera_front back and fused {:.1} s after the kill",
        killed.elapsed().as_secs_f64()
    );
    let offset = camera_offset_ms(&it.prefix);
    eprintln!("after the restart: the side camera's frames {offset:.2} ms after the front's");
    assert!((offset - 16.667).abs() < 2.0, "offset {offset} ms");

    // Both down: no fresh frame, the scene is unknown.
    for name in ["camera_front", "camera_side"] {
        let pid = Instance::pid(&status, name);
        kill(Pid::from_raw(pid), Signal::SIGKILL).unwrap_or_else(|e| panic!("kill {name}: {e}"));
    }
    let killed = Instant::now();
    let status = it.wait_for_within("the scene unknown", Duration::from_secs(3), |s| {
        apf_error(s).contains("scene unknown")
    });
    eprintln!(
        "both cameras killed: {:?} after {:.0} ms",
        apf_error(&status),
        killed.elapsed().as_secs_f64() * 1e3
    );
    let (seen, unknown) = scene_over(&mut states, Duration::from_millis(500));
    eprintln!("no camera: {seen} states, {unknown} unknown");
    assert!(
        seen > 100 && unknown == seen,
        "{seen} states, {unknown} unknown"
    );

    let out = it.dapf(&["stop"]);
    assert!(out.status.success(), "{}", common::text(&out.stderr));
}
