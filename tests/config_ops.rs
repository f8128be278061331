//! Operations that must not lie: every bad value of every section is refused by
//! `dapf config check`, `dapf start` and `dapf reload` alike, with the file, the line and
//! the key; a live value that a process rejects after the check is rolled back everywhere;
//! only the supervised stages may command the driver.

mod common;

use std::time::{Duration, Instant};

use common::system::{default_config_with, joint_reader};
use common::{text, Instance};
use dapf_driver::DriverConfig;
use dapf_ipc_types::services::{self, create_publisher, open_apf_command_service};
use dapf_ipc_types::{ApfCommand, ControllerKind, SampleHeader};
use dapf_runtime::{iceoryx2_config, monotonic_ns};
use iceoryx2::prelude::*;
use serde_json::Value;

/// Two test stages, each with its own section and live gain (the probe of its heartbeat).
const CONFIG: &str = r#"
[supervisor]
state_dir = "{state}"
iceoryx2_prefix = "{prefix}"
watch = false

[processes.ta]
binary = "dapf-teststage"
sections = ["ta"]
live = ["ta.gain"]

[processes.tb]
binary = "dapf-teststage"
sections = ["tb"]
live = ["tb.gain"]

[ta]
gain = 1.0

[tb]
gain = 1.0
"#;
const NAMES: [&str; 2] = ["ta", "tb"];

/// A bad value: `old` (text of `config/default.toml`) replaced by `new`; the error must
/// name `key` on the line that holds `at`.
struct Bad {
    old: &'static str,
    new: &'static str,
    key: &'static str,
    at: &'static str,
}

const fn bad(old: &'static str, new: &'static str, key: &'static str, at: &'static str) -> Bad {
    Bad { old, new, key, at }
}

/// At least 40 bad values, from every section of the default configuration.
const BAD: &[Bad] = &[
    // [supervisor]
    bad(
        "heartbeat_timeout_periods = 3",
        "heartbeat_timeout_periods = 0",
        "supervisor.heartbeat_timeout_periods",
        "heartbeat_timeout_periods = 0",
    ),
    bad(
        "stop_first = [\"driver\"]",
        "stop_first = [\"drivr\"]",
        "supervisor.stop_first",
        "stop_first",
    ),
    bad(
        "log_max_files = 5",
        "log_max_file = 5",
        "supervisor.log_max_file",
        "log_max_file",
    ),
    // [processes.*]
    bad(
        "restart = \"on-failure\"",
        "restart = \"sometimes\"",
        "processes.camera.restart",
        "sometimes",
    ),
    bad(
        "depends_on = [\"camera\"]",
        "depends_on = [\"kamera\"]",
        "processes.segmentation.depends_on",
        "kamera",
    ),
    bad(
        "live = [\"driver.kp\",",
        "live = [\"driver.rate_hz\",",
        "processes.driver.live",
        "driver.rate_hz",
    ),
    bad(
        "live = [\"segmentation.hsv\",",
        "live = [\"segmentation.mode\",",
        "processes.segmentation.live",
        "segmentation.mode",
    ),
    bad(
        "priority = 80",
        "priority = 120",
        "processes.driver.rt.priority",
        "priority = 120",
    ),
    // [robot]
    bad(
        "model = \"ur10e\"",
        "model = \"ur99\"",
        "robot.model",
        "ur99",
    ),
    bad(
        "model = \"ur10e\"",
        "model = \"ur10e\"\ntip = 3",
        "robot.tip",
        "tip = 3",
    ),
    // [camera]
    bad(
        "rate_hz = 30.0",
        "rate_hz = nan",
        "camera.rate_hz",
        "rate_hz = nan",
    ),
    bad(
        "rate_hz = 30.0",
        "rate_hz = 200.0",
        "camera.rate_hz",
        "rate_hz = 200.0",
    ),
    bad("width = 640", "width = 0", "camera.width", "width = 0"),
    bad(
        "height = 480",
        "height = -480",
        "camera.height",
        "height = -480",
    ),
    bad("fx = 615.0", "fx = -615.0", "camera.fx", "fx = -615.0"),
    bad("fy = 615.0", "fy = 0.0", "camera.fy", "fy = 0.0"),
    bad("cx = 319.5", "cx = -5.0", "camera.cx", "cx = -5.0"),
    bad("cy = 239.5", "cy = 1e9", "camera.cy", "cy = 1e9"),
    bad(
        "position = [-0.5, -3.0, 0.8]",
        "position = [-0.5, -3.0, inf]",
        "camera.position[2]",
        "inf]",
    ),
    bad(
        "[0.0, -1.0, 0.0]]",
        "[0.0, -2.0, 0.0]]",
        "camera.rotation",
        "rotation =",
    ),
    bad(
        "depth_scale_m = 0.001",
        "depth_scale_m = 0.0",
        "camera.depth_scale_m",
        "depth_scale_m = 0.0",
    ),
    bad(
        "source = \"sim\"",
        "source = \"magic\"",
        "camera.source",
        "magic",
    ),
    bad(
        "depth_scale_m = 0.001",
        "depth_scal_m = 0.001",
        "camera.depth_scal_m",
        "depth_scal_m",
    ),
    bad(
        "sigma_at_1m_m = 0.001",
        "sigma_at_1m_m = -1.0",
        "camera.noise.sigma_at_1m_m",
        "sigma_at_1m_m = -1.0",
    ),
    bad(
        "dropout = 0.0",
        "dropout = 2.0",
        "camera.noise.dropout",
        "dropout = 2.0",
    ),
    bad("seed = 0", "seed = -1", "camera.noise.seed", "seed = -1"),
    bad(
        "start_s = 3.0",
        "start_s = nan",
        "camera.operator.start_s",
        "start_s = nan",
    ),
    bad(
        "repeat = true",
        "repeat = \"yes\"",
        "camera.operator.repeat",
        "repeat = \"yes\"",
    ),
    // [segmentation]
    bad(
        "mode = \"hsv\"",
        "mode = \"magic\"",
        "segmentation.mode",
        "magic",
    ),
    bad(
        "mode = \"hsv\"",
        "mode = \"hsv\"\nopen_px = 500",
        "segmentation.open_px",
        "open_px = 500",
    ),
    bad(
        "mode = \"hsv\"",
        "mode = \"hsv\"\nmin_area_px = -3",
        "segmentation.min_area_px",
        "min_area_px = -3",
    ),
    // [driver]
    bad(
        "rate_hz = 500.0              # structural;",
        "rate_hz = 50.0 #",
        "driver.rate_hz",
        "rate_hz = 50.0",
    ),
    bad(
        "apf_timeout_ms = 50.0",
        "apf_timeout_ms = 100000.0",
        "driver.apf_timeout_ms",
        "apf_timeout_ms = 100000.0",
    ),
    bad(
        "apf_timeout_ms = 50.0",
        "apf_timeout_ms = 0.0",
        "driver.apf_timeout_ms",
        "apf_timeout_ms = 0.0",
    ),
    bad(
        "max_stop_time_s = 0.6",
        "max_stop_time_s = -1.0",
        "driver.max_stop_time_s",
        "max_stop_time_s = -1.0",
    ),
    bad(
        "max_stop_time_s = 0.6",
        "max_stop_time_s = 5.0",
        "driver.max_stop_time_s",
        "max_stop_time_s = 5.0",
    ),
    bad(
        "speed_scale = 1.0            # live:",
        "speed_scale = nan #",
        "driver.speed_scale",
        "speed_scale = nan",
    ),
    bad(
        "speed_scale = 1.0            # live:",
        "speed_scale = 1.5 #",
        "driver.speed_scale",
        "speed_scale = 1.5",
    ),
    bad(
        "speed_scale = 1.0            # live:",
        "kp = [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0] #",
        "driver.kp[0]",
        "kp = [-1.0",
    ),
    bad(
        "tau_s = 0.01",
        "tau_s = -5.0",
        "driver.sim.tau_s",
        "tau_s = -5.0",
    ),
    bad(
        "latency_cycles = 1",
        "latency_cycles = 99",
        "driver.sim.latency_cycles",
        "latency_cycles = 99",
    ),
    // [task]
    bad(
        "speed_scale = 0.5 ",
        "speed_scale = 7.0 ",
        "task.speed_scale",
        "speed_scale = 7.0",
    ),
    bad(
        "replan_error_rad = 0.05",
        "replan_error_rad = -1.0",
        "task.replan_error_rad",
        "replan_error_rad = -1.0",
    ),
    bad(
        "replan_error_rad = 0.05",
        "replan_eror_rad = 0.05",
        "task.replan_eror_rad",
        "replan_eror_rad",
    ),
    // [apf]
    bad(
        "controller = \"dapf\"",
        "controller = \"pid\"",
        "apf.controller",
        "\"pid\"",
    ),
    bad("rho_m = 0.4", "rho_m = -0.4", "apf.rho_m", "rho_m = -0.4"),
    bad("alpha = 6.0", "alpha = 0.0", "apf.alpha", "alpha = 0.0"),
    bad(
        "frame_timeout_ms = 150.0",
        "frame_timeout_ms = 10.0",
        "apf.frame_timeout_ms",
        "frame_timeout_ms = 10.0",
    ),
    bad(
        "repulsion = \"whole-body\"",
        "repulsion = \"all\"",
        "apf.repulsion",
        "\"all\"",
    ),
    bad(
        "lower = 0.890",
        "lower = 0.999",
        "apf.singularity.lower",
        "lower = 0.999",
    ),
    bad(
        "reaction_time_s = 0.1",
        "reaction_time_s = -0.1",
        "apf.ssm.reaction_time_s",
        "reaction_time_s = -0.1",
    ),
    bad(
        "max_damping = 0.05",
        "max_damping = -1.0",
        "apf.dls.max_damping",
        "max_damping = -1.0",
    ),
    // [scenario] and a section nobody reads
    bad(
        "random_runs = 100",
        "random_runs = 0",
        "scenario.random_runs",
        "random_runs = 0",
    ),
    bad("[scenario]", "[scenaro]", "scenaro", "[scenaro]"),
];

fn default_text(it: &Instance) -> String {
    let default = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../config/default.toml"
    ))
    .expect("config/default.toml");
    default
        .replacen(
            "state_dir = \"/tmp/dapf\"",
            &format!("state_dir = \"{}\"", it.dir.join("state").display()),
            1,
        )
        .replacen(
            "iceoryx2_prefix = \"dapf_\"",
            &format!("iceoryx2_prefix = \"{}\"", it.prefix),
            1,
        )
        .replacen("watch = true", "watch = false", 1)
}

/// `file:line: key` of the line of `bad` that holds `at`.
fn expected(file: &std::path::Path, text: &str, b: &Bad) -> String {
    let (index, at) = text
        .lines()
        .enumerate()
        .find(|(_, l)| l.contains(b.at))
        .unwrap_or_else(|| panic!("`{}` is in no line of the bad file", b.at));
    // The column of the key's own name (its last part, without an index) on that line.
    let name = b.key.rsplit('.').next().unwrap_or(b.key);
    let name = name.split('[').next().unwrap_or(name);
    let column = at.find(name).map_or(1, |i| at[..i].chars().count() + 1);
    format!("{}:{}:{column}: {}", file.display(), index + 1, b.key)
}

#[test]
fn bad_values_of_every_section_are_refused_by_check_start_and_reload() {
    assert!(BAD.len() >= 40, "{} bad values", BAD.len());
    let it = Instance::new("config-table");
    let good = default_text(&it);
    it.write_config(&good);
    it.start();
    let before = it.status();
    for b in BAD {
        assert!(
            good.contains(b.old),
            "`{}` is not in config/default.toml",
            b.old
        );
        let bad_text = good.replacen(b.old, b.new, 1);
        it.write_config(&bad_text);
        let want = expected(&it.config, &bad_text, b);
        for (what, output) in [
            ("config check", it.check()),
            ("start", it.dapf(&["start"])),
            ("reload", it.dapf(&["reload"])),
        ] {
            let stderr = text(&output.stderr);
            assert_eq!(
                output.status.code(),
                Some(2),
                "dapf {what} with `{}`: {stderr}",
                b.new
            );
            assert!(
                stderr.contains(&want),
                "dapf {what} with `{}` should say `{want}`: {stderr}",
                b.new
            );
        }
    }
    // Nothing reached the running system: same processes, same configuration generation.
    let after = it.status();
    assert_eq!(
        after["supervisor"]["reload_seq"],
        before["supervisor"]["reload_seq"]
    );
    assert_eq!(after["supervisor"]["config_generation"], 1);
    for name in ["camera", "segmentation", "apf", "driver"] {
        assert_eq!(
            Instance::pid(&after, name),
            Instance::pid(&before, name),
            "{name} was restarted"
        );
        assert_eq!(
            Instance::row(&after, name)["config_generation"],
            1,
            "{name}"
        );
    }
    it.write_config(&good);
    assert!(it.dapf(&["stop"]).status.success());
}

#[test]
fn a_live_value_a_process_rejects_is_rolled_back_everywhere() {
    let it = Instance::new("config-rollback");
    it.start();
    let rows = |s: &Value| {
        NAMES.map(|n| {
            let row = Instance::row(s, n);
            (row["probe"].as_f64(), row["config_generation"].as_u64())
        })
    };
    it.wait_for("both stages on generation 1", |s| {
        rows(s) == [(Some(1.0), Some(1)), (Some(1.0), Some(1))]
    });
    // ta's new gain is fine; tb's passes the file's check (a test stage's section has no
    // schema) but tb refuses it.
    let changed = it
        .template()
        .replace("[ta]\ngain = 1.0", "[ta]\ngain = 2.0")
        .replace("[tb]\ngain = 1.0", "[tb]\ngain = nan");
    it.write_config(&changed);
    let output = it.dapf(&["reload"]);
    let stderr = text(&output.stderr);
    assert_eq!(output.status.code(), Some(4), "{stderr}");
    assert!(
        stderr.contains("live configuration 2 rejected by tb: ") && stderr.contains("tb.gain"),
        "{stderr}"
    );
    assert!(
        stderr.contains("back on the previous values (generation 3)"),
        "{stderr}"
    );
    // Both run the old gain under the roll-back's generation; the running file is the old one.
    let status = it.wait_for("both stages on generation 3", |s| {
        rows(s) == [(Some(1.0), Some(3)), (Some(1.0), Some(3))]
    });
    assert_eq!(status["supervisor"]["config_generation"], 3);
    let running = std::fs::read_to_string(it.dir.join("state/running.toml")).expect("running");
    assert!(running.contains("[ta]\ngain = 1.0"), "{running}");
    // A value both accept still applies afterwards.
    it.write_config(
        &it.template()
            .replace("[ta]\ngain = 1.0", "[ta]\ngain = 3.0"),
    );
    let output = it.dapf(&["reload"]);
    assert!(output.status.success(), "{}", text(&output.stderr));
    it.wait_for("ta on gain 3", |s| rows(s)[0] == (Some(3.0), Some(4)));
    assert!(it.dapf(&["stop"]).status.success());
}

/// Fastest joint speed of the arm over `window`, as a share of that joint's limit.
fn fastest_share(prefix: &str, limits: &[f64; 6], window: Duration) -> f64 {
    let (_node, mut joints) = joint_reader(prefix);
    let begin = Instant::now();
    let mut share: f64 = 0.0;
    while begin.elapsed() < window {
        if let Some(js) = joints.poll() {
            for (v, limit) in js.velocity.iter().zip(limits) {
                share = share.max(v.abs() / limit);
            }
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    share
}

#[test]
fn commands_from_a_process_the_supervisor_did_not_start_are_refused_and_counted() {
    let it = Instance::new("config-stray");
    // No operator in view: the APF repels nothing, the arm runs its task at the planned
    // speed (task.speed_scale = 0.5 of the driver's limits).
    it.write_config(&default_config_with(
        &it,
        "[supervisor]\nwatch = false\n[camera.operator]\nstart_s = 1000.0\n",
    ));
    it.start();
    it.wait_for("the pipeline healthy", |s| {
        s["processes"]
            .as_array()
            .is_some_and(|rows| rows.len() == 4 && rows.iter().all(|p| p["state"] == "healthy"))
    });
    let limits = DriverConfig::default().velocity_limit_rad_s;
    let own = fastest_share(&it.prefix, &limits, Duration::from_secs(3));
    // This test process is a stray: it publishes well-formed commands on apf/command that
    // would drive every joint at 0.95 of its limit.
    let prefix = it.prefix.clone();
    let sending = std::thread::spawn(move || {
        let iox = iceoryx2_config(&prefix).expect("iceoryx2 config");
        let node = NodeBuilder::new()
            .config(&iox)
            .create::<ipc::Service>()
            .expect("node");
        let service = open_apf_command_service(&node, services::APF_COMMAND).expect("apf/command");
        let stray = create_publisher(&service).expect("a second publisher");
        let rep: Vec<f64> = limits.iter().map(|v| 0.95 * v).collect();
        let lo: Vec<f64> = limits.iter().map(|v| -v).collect();
        let begin = Instant::now();
        let mut sent = 0_u64;
        while begin.elapsed() < Duration::from_secs(3) {
            sent += 1;
            let command = ApfCommand::from_slices(
                SampleHeader::origin(sent, monotonic_ns()),
                ControllerKind::DApf,
                &rep,
                &lo,
                &limits,
                1.0,
                false,
            )
            .expect("a well-formed command");
            stray.send_copy(command).expect("sent");
            std::thread::sleep(Duration::from_millis(2));
        }
        sent
    });
    let share = fastest_share(&it.prefix, &limits, Duration::from_secs(3));
    let sender = (sending.join().expect("sender"), share);
    let (sent, share) = sender;
    println!(
        "fastest joint: {own:.3} of its limit on its own, {share:.3} with {sent} stray commands"
    );
    assert!(sent > 500, "{sent} stray commands");
    assert!(
        share <= own.max(0.55) + 0.05,
        "the stray commands moved the arm at {share:.3} of a joint's limit (alone: {own:.3})"
    );
    let status = it.status();
    let refused = Instance::row(&status, "driver")["rejected_samples"]
        .as_u64()
        .expect("rejected_samples");
    assert!(
        refused >= sent / 2,
        "the driver counted {refused} of {sent} stray commands"
    );
    assert!(it.dapf(&["stop"]).status.success());
}
