//! Recording and replay, end to end, against the real processes.
//!
//! `dapf start` on `config/default.toml` (own state directory and iceoryx2 prefix), then:
//!
//! - `dapf record --seconds 5` writes an MCAP file that an independent reader — the PyPI
//!   `mcap` package with Foxglove's protobuf decoder `mcap-protobuf-support`, in a Python
//!   process of its own (`tests/interop/check_mcap.py`) — reads back: every channel with
//!   its schema (`foxglove.RawImage`, `dapf.JointState`, …), every message decodes against
//!   its schema, the joint states come at the driver's 500 Hz with no gap in `seq`, the
//!   camera's depth and colour frames at its 30 Hz, and no frame of the four streams is
//!   missing (their `seq`);
//! - `dapf record info --json` reports the same channels;
//! - `dapf record start` / `stop` records in the background;
//! - replaying that file through `[camera] source = "mcap"` in a new instance gives the
//!   same obstacle frames as the recording, frame for frame (by the camera frame each was
//!   segmented from) and bit for bit, and the replayed camera frames keep their recorded
//!   sequence numbers and the exact spacing of their recorded stamps.
//!
//! And with the recorder process (`[processes.recorder]`, `recorder.view = true`): a
//! Foxglove WebSocket client of its own (PyPI `websockets`, `tests/interop/
//! check_foxglove_ws.py`) sees the channels advertised with their schemas, receives the
//! joint states (decoded against the advertised schema), APF states, depth frames and
//! transforms, and fetches the body's URDF; at `dapf stop` the recorder closes a complete,
//! indexed file.
//!
//! Times and figures are printed; only behaviour is asserted.

mod common;

use std::collections::BTreeMap;
use std::path::Path;
use std::process::Command;
use std::time::Duration;

use common::system::default_config_with;
use common::venv::{python_venv, run_within};
use common::{text, Instance, DAPF};
use dapf_recording::{FrameKind, Replay, ReplayItem};
use serde_json::Value;

const CONFIG: &str = "[supervisor]\nstate_dir = \"{state}\"\niceoryx2_prefix = \"{prefix}\"\n";
const NAMES: [&str; 4] = ["camera", "segmentation", "apf", "driver"];

/// The independent reader, pinned.
const READER: [&str; 3] = [
    "mcap==1.6.0",
    "mcap-protobuf-support==0.6.0",
    "websockets==15.0.1",
];

/// The reader's venv: its python.
fn reader() -> std::path::PathBuf {
    let (python, versions) = python_venv(
        "mcap-venv",
        &READER,
        &["protobuf"],
        "import mcap.reader, mcap_protobuf.decoder, websockets",
    );
    println!("third-party clients: {versions:?}");
    python
}

fn script(name: &str) -> String {
    format!("{}/../tests/interop/{name}", env!("CARGO_MANIFEST_DIR"))
}

fn dapf(it: &Instance, args: &[&str]) -> std::process::Output {
    let out = it.dapf(args);
    assert!(
        out.status.success(),
        "dapf {args:?}: {}{}\n{}",
        text(&out.stdout),
        text(&out.stderr),
        it.logs()
    );
    println!("$ dapf {}\n{}", args.join(" "), text(&out.stdout));
    out
}

/// The tests of this file run one at a time: two instances at once would share the two
/// cores, and a segmentation that falls behind its camera is not what they test.
static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

/// Starts `it` and waits for its `n` processes to be healthy.
fn start_healthy(it: &Instance, n: usize) {
    it.start();
    it.wait_for("every process healthy", |status| {
        let rows = status["processes"].as_array().expect("processes");
        rows.len() == n && rows.iter().all(|p| p["state"] == "healthy")
    });
}

/// The frames of `kind` in `file`, by the camera frame they come from (`source_seq`):
/// their header and pixels.
fn frames(file: &Path, kind: FrameKind) -> BTreeMap<u64, (dapf_ipc_types::FrameHeader, Vec<u8>)> {
    let mut replay = Replay::open(file, &[kind]).expect("open the recording");
    let mut frames = BTreeMap::new();
    while let Some(item) = replay.next_item().expect("a readable recording") {
        if let ReplayItem::Frame(f) = item {
            frames.insert(f.header.header.source_seq, (f.header, f.data));
        }
    }
    frames
}

#[test]
fn a_recording_reads_back_in_the_reference_reader_and_replays_to_the_same_obstacle_frames() {
    let _one = ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let it = Instance::new("record");
    it.write_config(&default_config_with(&it, ""));
    start_healthy(&it, NAMES.len());
    let file = it.dir.join("five.mcap");
    let file_arg = file.display().to_string();
    dapf(&it, &["record", "--out", &file_arg, "--seconds", "5"]);

    // The independent reader.
    let checked = run_within(
        Command::new(reader()).args([&script("check_mcap.py"), &file_arg, "500", "30"]),
        Duration::from_secs(120),
    );
    println!("{}", text(&checked.stdout));
    assert!(
        checked.status.success(),
        "check_mcap.py failed: {}{}",
        text(&checked.stdout),
        text(&checked.stderr)
    );
    let found: Value = serde_json::from_slice(&checked.stdout).expect("the checker's JSON");
    assert!(
        found["joint_states"].as_u64().unwrap_or(0) >= 2000,
        "{found}"
    );

    // dapf's own summary agrees on the channels.
    let info = run_within(
        Command::new(DAPF).args(["record", "info", &file_arg, "--json"]),
        Duration::from_secs(60),
    );
    assert!(info.status.success(), "{}", text(&info.stderr));
    let info: Value = serde_json::from_slice(&info.stdout).expect("info JSON");
    let joints = info["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .find(|c| c["topic"] == "/robot/joint_state")
        .expect("the joint state channel");
    assert_eq!(joints["messages"], found["joint_states"]);
    assert_eq!(joints["schema"], "dapf.JointState");

    // In the background.
    let background = it.dir.join("background.mcap");
    let background_arg = background.display().to_string();
    dapf(&it, &["record", "start", "--out", &background_arg]);
    let again = it.dapf(&["record", "start"]);
    assert_eq!(
        again.status.code(),
        Some(4),
        "a second background recording"
    );
    assert!(
        text(&again.stderr).contains("already recording"),
        "{}",
        text(&again.stderr)
    );
    std::thread::sleep(Duration::from_secs(2));
    let stopped = dapf(&it, &["record", "stop"]);
    assert!(text(&stopped.stdout).contains("/robot/joint_state"));
    assert!(!frames(&background, FrameKind::Depth).is_empty());
    dapf(&it, &["stop"]);

    // Replay through a new instance, recording what it makes.
    let replay = Instance::new("replay");
    replay.write_config(&default_config_with(
        &replay,
        &format!("[camera]\nsource = \"mcap\"\n[camera.mcap]\nfile = \"{file_arg}\"\n"),
    ));
    start_healthy(&replay, NAMES.len());
    let replayed = replay.dir.join("replayed.mcap");
    let replayed_arg = replayed.display().to_string();
    dapf(
        &replay,
        &["record", "--out", &replayed_arg, "--seconds", "6"],
    );
    dapf(&replay, &["stop"]);

    let recorded = frames(&file, FrameKind::Obstacles);
    let again = frames(&replayed, FrameKind::Obstacles);
    let common: Vec<u64> = again
        .keys()
        .filter(|s| recorded.contains_key(s))
        .copied()
        .collect();
    let differ: Vec<u64> = common
        .iter()
        .filter(|s| recorded[s].1 != again[s].1)
        .copied()
        .collect();
    println!(
        "obstacle frames: {} recorded, {} replayed, {} of the same camera frame, {} differ",
        recorded.len(),
        again.len(),
        common.len(),
        differ.len()
    );
    assert!(
        common.len() >= 75,
        "only {} common obstacle frames",
        common.len()
    );
    assert!(
        differ.is_empty(),
        "obstacle frames differ for camera frames {differ:?}"
    );

    // The replayed camera frames: recorded seqs, recorded spacing.
    let depth = frames(&file, FrameKind::Depth);
    let replayed_depth = frames(&replayed, FrameKind::Depth);
    assert!(replayed_depth.len() >= 75);
    let mut pairs = 0;
    for (a, b) in replayed_depth.keys().zip(replayed_depth.keys().skip(1)) {
        let live = replayed_depth[b].0.header.stamp_ns - replayed_depth[a].0.header.stamp_ns;
        let orig = depth[b].0.header.stamp_ns - depth[a].0.header.stamp_ns;
        assert_eq!(live, orig, "camera frames {a} → {b}");
        pairs += 1;
    }
    println!("{pairs} consecutive replayed camera frames spaced exactly as recorded");
}

#[test]
fn the_recorder_process_serves_foxglove_clients_and_closes_its_file_at_stop() {
    let _one = ONE_AT_A_TIME
        .lock()
        .unwrap_or_else(std::sync::PoisonError::into_inner);
    let it = Instance::new("recorder");
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port();
    let dir = it.dir.join("recordings");
    it.write_config(&default_config_with(
        &it,
        &format!(
            "[processes.recorder]\nbinary = \"dapf-recorder\"\ndepends_on = [\"driver\"]\n\
             sections = [\"recorder\", \"robot\"]\n\
             [recorder]\ndir = \"{}\"\nview = true\nview_port = {port}\n",
            dir.display()
        ),
    ));
    start_healthy(&it, NAMES.len() + 1);
    let python = reader();
    let checked = run_within(
        Command::new(python).args([
            &script("check_foxglove_ws.py"),
            &format!("ws://127.0.0.1:{port}"),
            "2",
        ]),
        Duration::from_secs(60),
    );
    println!("{}", text(&checked.stdout));
    assert!(
        checked.status.success(),
        "check_foxglove_ws.py failed: {}{}\n{}",
        text(&checked.stdout),
        text(&checked.stderr),
        it.logs()
    );
    dapf(&it, &["stop"]);
    let files: Vec<_> = std::fs::read_dir(&dir)
        .expect("the recording directory")
        .flatten()
        .map(|e| e.path())
        .collect();
    assert_eq!(files.len(), 1, "{files:?}");
    let info = dapf_recording::FileInfo::read(&files[0]).expect("a readable recording");
    print!("{info}");
    assert!(info.indexed, "the recorder finished the file");
    let joints = info
        .channels
        .iter()
        .find(|c| c.topic == "/robot/joint_state")
        .expect("joint states");
    assert!(joints.messages > 500, "{joints:?}");
}
