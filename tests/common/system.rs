//! Running the whole pipeline of a shipped configuration (`config/default.toml`,
//! `config/ur10e-ursim.toml`, ...) and reading it from the outside: the configuration
//! with a test's own state directory, prefix and overrides, and a recorder of every joint
//! state, camera frame header and APF command.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use dapf_ipc_types::services;
use dapf_ipc_types::{ApfCommand, JointState};
use dapf_runtime::{iceoryx2_config, LatestFrameReader, LatestReader, QueueReader, Trust};
use iceoryx2::prelude::*;

use super::Instance;

/// The processes of `config/two-cameras.toml`, in its start order.
pub const TWO_CAMERA_PROCESSES: [&str; 6] = [
    "camera_front",
    "camera_side",
    "segmentation_front",
    "segmentation_side",
    "apf",
    "driver",
];

/// `config/default.toml` with `it`'s state directory and iceoryx2 prefix, and the TOML
/// tables of `overrides` laid over it (a key in `overrides` replaces the default's).
pub fn default_config_with(it: &Instance, overrides: &str) -> String {
    shipped_config_with("default.toml", it, overrides)
}

/// The shipped configuration `config/<name>` with `it`'s state directory and iceoryx2
/// prefix, and the TOML tables of `overrides` laid over it (a key in `overrides` replaces
/// the shipped file's).
pub fn shipped_config_with(name: &str, it: &Instance, overrides: &str) -> String {
    let path = format!("{}/../config/{name}", env!("CARGO_MANIFEST_DIR"));
    let shipped = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{path}: {e}"));
    let mut doc: toml::Table = shipped
        .parse()
        .unwrap_or_else(|e| panic!("{path} is not TOML: {e}"));
    let instance: toml::Table = format!(
        "[supervisor]\nstate_dir = \"{}\"\niceoryx2_prefix = \"{}\"\n",
        it.dir.join("state").display(),
        it.prefix
    )
    .parse()
    .expect("instance table");
    merge(&mut doc, instance);
    merge(&mut doc, overrides.parse().expect("overrides are TOML"));
    toml::to_string(&doc).expect("config as TOML")
}

fn merge(base: &mut toml::Table, top: toml::Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) => merge(b, t),
            (_, value) => {
                base.insert(key, value);
            }
        }
    }
}

/// What a test reads of the running system.
#[derive(Default)]
pub struct Record {
    /// Every joint state.
    pub joints: Vec<JointState>,
    /// (seq, stamp) of the camera frames seen.
    pub frames: Vec<(u64, u64)>,
    /// Every APF command.
    pub commands: Vec<ApfCommand>,
}

fn node(prefix: &str) -> Node<ipc::Service> {
    let config = iceoryx2_config(prefix).expect("iceoryx2 config");
    NodeBuilder::new()
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .expect("test node")
}

/// Subscribes to the joint states (every one), the APF commands (every one) and, with
/// `frames` (a depth service, e.g. [`services::CAMERA_DEPTH`]), that camera's frames, and
/// records them until `stop` is set. Without `frames` it takes no frame subscriber slot
/// (a recorder may need it).
pub fn recorder(prefix: &str, stop: Arc<AtomicBool>, frames: Option<&str>) -> JoinHandle<Record> {
    let prefix = prefix.to_owned();
    let frames = frames.map(str::to_owned);
    std::thread::spawn(move || {
        let node = node(&prefix);
        let mut joints: QueueReader<JointState> =
            QueueReader::new(&node, services::ROBOT_JOINT_STATE, Trust::Any).expect("joint states");
        let mut commands: QueueReader<ApfCommand> =
            QueueReader::new(&node, services::APF_COMMAND, Trust::Any).expect("apf commands");
        let mut camera: Option<LatestFrameReader<u16>> = frames.map(|service| {
            LatestFrameReader::new(&node, &service, Trust::Any)
                .unwrap_or_else(|e| panic!("{service}: {e:?}"))
        });
        let mut record = Record::default();
        while !stop.load(Ordering::Relaxed) {
            joints.drain(|js| record.joints.push(*js));
            commands.drain(|c| record.commands.push(*c));
            if let Some(camera) = camera.as_mut() {
                if camera.poll() {
                    let (h, _) = camera.latest().expect("frame");
                    record.frames.push((h.header.seq, h.header.stamp_ns));
                }
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        assert_eq!(
            joints.rejected() + commands.rejected(),
            0,
            "invalid samples published"
        );
        record
    })
}

/// A latest-frame reader of the instance's depth frame service `service` (with its node).
pub fn depth_reader(prefix: &str, service: &str) -> (Node<ipc::Service>, LatestFrameReader<u16>) {
    let node = node(prefix);
    let reader = LatestFrameReader::new(&node, service, Trust::Any)
        .unwrap_or_else(|e| panic!("{service}: {e:?}"));
    (node, reader)
}

/// A latest-joint-state reader of the instance (with its node).
pub fn joint_reader(prefix: &str) -> (Node<ipc::Service>, LatestReader<JointState>) {
    latest_reader(prefix, services::ROBOT_JOINT_STATE)
}

/// A latest-sample reader of the instance's message service `service` (with its node).
pub fn latest_reader<T: services::Message>(
    prefix: &str,
    service: &str,
) -> (Node<ipc::Service>, LatestReader<T>) {
    let node = node(prefix);
    let reader = LatestReader::new(&node, service, Trust::Any)
        .unwrap_or_else(|e| panic!("{service}: {e:?}"));
    (node, reader)
}
