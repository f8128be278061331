//! Service names and capacities, in one place, and the helpers that open services and
//! create publishers with them.
//!
//! iceoryx2 checks, when a process opens an existing service, that the service offers at
//! least the capacities the process asks for. Every process therefore opens a service with
//! the same [`ServiceLimits`] constant, through [`open_service`] or
//! [`open_frame_service`] (and their typed wrappers), and creates publishers with
//! [`create_publisher`] or [`create_frame_publisher`].
//!
//! All services keep only the latest sample: each subscriber buffers one sample and a new
//! one replaces an unread one (iceoryx2's safe overflow), so a publisher never blocks and a
//! consumer never reads a backlog. `factory.subscriber_builder().create()` gives a
//! subscriber with exactly that buffer. Message services keep a history of one sample, so a
//! subscriber that connects late gets the latest state, configuration or heartbeat once the
//! publisher next sends (or calls `update_connections()`); frame services keep none.
//!
//! A publisher preallocates [`ServiceLimits::preallocated_samples`] samples. For frames
//! that is 10 frames, 6.1 MB at 640 × 480 depth, where iceoryx2's defaults would take 34
//! (21 MB). The open and create helpers need the crate's `iceoryx2` feature; the names
//! and limits do not.

#[allow(unused_imports)] // the doc links
use crate::{ApfCommand, ApfState, FrameHeader, Health, JointState, LiveConfig};

/// Depth frames of the camera: `[u16]` with a [`FrameHeader`], depth in
/// [`FrameHeader::depth_scale_m`] units, 0 = no measurement.
pub const CAMERA_DEPTH: &str = "camera/depth";
/// Colour frames of the camera: `[u8]` BGR8 with a [`FrameHeader`].
pub const CAMERA_COLOR: &str = "camera/color";
/// Obstacle-only depth from segmentation: `[u16]` with a [`FrameHeader`], 0 = empty.
pub const SCENE_OBSTACLES: &str = "scene/obstacles";
/// Workpiece-only depth from segmentation: `[u16]` with a [`FrameHeader`], 0 = empty.
pub const SCENE_WORKPIECES: &str = "scene/workpieces";
/// [`ApfCommand`]s of the APF process.
pub const APF_COMMAND: &str = "apf/command";
/// [`ApfState`]s of the APF process: control-point distances, repulsion, singularity
/// terms, one per command.
pub const APF_STATE: &str = "apf/state";
/// [`JointState`]s of the driver.
pub const ROBOT_JOINT_STATE: &str = "robot/joint_state";
/// [`JointState`]s recorded with the frames of an MCAP replay (`camera.source = "mcap"`),
/// published by the camera: the robot those frames show, for the segmentation's robot
/// filter. Same limits as `robot/joint_state`.
pub const REPLAY_JOINT_STATE: &str = "replay/joint_state";
/// [`LiveConfig`] of the supervisor.
pub const CONFIG_LIVE: &str = "config/live";
/// Prefix of the [`Health`] services, see [`health_service`].
pub const HEALTH_PREFIX: &str = "health/";

/// Most cameras a configuration may have (`[cameras.<name>]`).
pub const MAX_CAMERAS: usize = 4;

/// Longest camera name (`[cameras.<name>]`).
pub const MAX_CAMERA_NAME_LEN: usize = 16;

/// The frame services of one camera: its depth and colour frames and what its
/// segmentation makes of them. The single camera of `[camera]` (name `""`) has the plain
/// names ([`CAMERA_DEPTH`], …); camera `<name>` of `[cameras.<name>]` has
/// `camera/<name>/depth`, `camera/<name>/color`, `scene/<name>/obstacles` and
/// `scene/<name>/workpieces`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct CameraServices {
    /// Depth frames of the camera.
    pub depth: String,
    /// Colour frames of the camera.
    pub color: String,
    /// Obstacle-only depth of its segmentation.
    pub obstacles: String,
    /// Workpiece-only depth of its segmentation.
    pub workpieces: String,
}

impl CameraServices {
    /// The services of camera `name` (`""`: the single camera).
    #[must_use]
    pub fn of(name: &str) -> Self {
        if name.is_empty() {
            return Self {
                depth: CAMERA_DEPTH.into(),
                color: CAMERA_COLOR.into(),
                obstacles: SCENE_OBSTACLES.into(),
                workpieces: SCENE_WORKPIECES.into(),
            };
        }
        Self {
            depth: format!("camera/{name}/depth"),
            color: format!("camera/{name}/color"),
            obstacles: format!("scene/{name}/obstacles"),
            workpieces: format!("scene/{name}/workpieces"),
        }
    }
}

/// The name of the [`Health`] service of process `process_name`: `health/<name>`.
#[must_use]
pub fn health_service(process_name: &str) -> String {
    format!("{HEALTH_PREFIX}{process_name}")
}

/// The capacities a publish-subscribe service is created (or opened) with, and the loans
/// its publishers may hold.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct ServiceLimits {
    /// Publishers the service supports at once. Single-writer services allow 2, so a
    /// restarted process can connect before its dead predecessor is cleaned up.
    pub max_publishers: usize,
    /// Subscribers the service supports at once.
    pub max_subscribers: usize,
    /// Nodes (≈ processes) that may have the service open at once.
    pub max_nodes: usize,
    /// Samples a publisher keeps for subscribers that connect later.
    pub history_size: usize,
    /// Samples a subscriber buffers before the oldest is replaced.
    pub subscriber_max_buffer_size: usize,
    /// Samples a subscriber may hold (borrow) at once, e.g. the current one while it polls
    /// for a newer one.
    pub subscriber_max_borrowed_samples: usize,
    /// Samples a publisher may have loaned (being written) at once.
    pub publisher_max_loaned_samples: usize,
}

impl ServiceLimits {
    /// Samples each publisher preallocates in shared memory, as iceoryx2 computes it:
    /// `max_subscribers × (subscriber_max_buffer_size + subscriber_max_borrowed_samples) +
    /// history_size + publisher_max_loaned_samples`. This is the number that guarantees
    /// a loan never fails.
    #[must_use]
    pub const fn preallocated_samples(&self) -> usize {
        self.max_subscribers
            * (self.subscriber_max_buffer_size + self.subscriber_max_borrowed_samples)
            + self.history_size
            + self.publisher_max_loaned_samples
    }
}

/// `robot/joint_state`: the driver writes; camera, segmentation, APF, supervisor and tools
/// read. Stages read the latest sample (a buffer of 1); a recorder may ask for a buffer of
/// up to 64 samples (128 ms at 500 Hz) to see every cycle.
pub const JOINT_STATE_LIMITS: ServiceLimits = ServiceLimits {
    max_publishers: 2,
    max_subscribers: 8,
    max_nodes: 16,
    history_size: 1,
    subscriber_max_buffer_size: 64,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 1,
};

/// `apf/command`: the APF writes; the driver and tools read. The driver reads the latest
/// (a buffer of 1); a recorder may buffer up to 16 (32 ms at 500 Hz) to see every command.
pub const APF_COMMAND_LIMITS: ServiceLimits = ServiceLimits {
    max_publishers: 2,
    max_subscribers: 4,
    max_nodes: 8,
    history_size: 1,
    subscriber_max_buffer_size: 16,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 1,
};

/// `apf/state`: the APF writes; a recorder or viewer reads, buffering up to 16 (32 ms at
/// 500 Hz) to see every cycle.
pub const APF_STATE_LIMITS: ServiceLimits = ServiceLimits {
    max_publishers: 2,
    max_subscribers: 4,
    max_nodes: 8,
    history_size: 1,
    subscriber_max_buffer_size: 16,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 1,
};

/// Every frame service (`camera/*`, `scene/*`): one consumer (segmentation or APF) and two
/// observers (the recorder process and `dapf record` or `dapf view`), each holding the
/// current frame while polling for the next. Publishers preallocate 10 frames.
pub const FRAME_LIMITS: ServiceLimits = ServiceLimits {
    max_publishers: 2,
    max_subscribers: 3,
    max_nodes: 8,
    history_size: 0,
    subscriber_max_buffer_size: 1,
    subscriber_max_borrowed_samples: 2,
    publisher_max_loaned_samples: 1,
};

/// `config/live`: the supervisor writes; every process and the CLI read. The history
/// gives a process that starts later the current configuration.
pub const LIVE_CONFIG_LIMITS: ServiceLimits = ServiceLimits {
    max_publishers: 2,
    max_subscribers: 16,
    max_nodes: 24,
    history_size: 1,
    subscriber_max_buffer_size: 1,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
};

/// `health/<name>`: the process writes; the supervisor and `dapf status` read. The
/// history gives `dapf status` the latest heartbeat at once.
pub const HEALTH_LIMITS: ServiceLimits = ServiceLimits {
    max_publishers: 2,
    max_subscribers: 4,
    max_nodes: 8,
    history_size: 1,
    subscriber_max_buffer_size: 1,
    subscriber_max_borrowed_samples: 1,
    publisher_max_loaned_samples: 1,
};

#[cfg(feature = "iceoryx2")]
mod iox;
#[cfg(feature = "iceoryx2")]
pub use iox::*;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn health_service_names_the_process() {
        assert_eq!(health_service("driver"), "health/driver");
    }

    #[test]
    fn frame_publishers_preallocate_a_few_frames() {
        assert_eq!(FRAME_LIMITS.preallocated_samples(), 10);
        let frame_bytes = 640 * 480 * 2;
        assert!(FRAME_LIMITS.preallocated_samples() * frame_bytes < 6_200_000);
    }

    #[test]
    fn message_publishers_preallocate_what_their_readers_need() {
        // 8 readers × (64 buffered + 2 borrowed) + history + loan: about 100 kB.
        assert_eq!(JOINT_STATE_LIMITS.preallocated_samples(), 530);
        assert!(JOINT_STATE_LIMITS.preallocated_samples() * size_of::<JointState>() < 200_000);
        assert_eq!(APF_COMMAND_LIMITS.preallocated_samples(), 74);
        assert!(APF_STATE_LIMITS.preallocated_samples() * size_of::<ApfState>() < 150_000);
        assert_eq!(LIVE_CONFIG_LIMITS.preallocated_samples(), 34);
        assert_eq!(HEALTH_LIMITS.preallocated_samples(), 10);
    }

    #[test]
    fn every_service_keeps_only_the_latest_sample() {
        // Except that recorders of joint states and commands may buffer (stage readers
        // take 1).
        assert_eq!(JOINT_STATE_LIMITS.subscriber_max_buffer_size, 64);
        assert_eq!(APF_COMMAND_LIMITS.subscriber_max_buffer_size, 16);
        assert_eq!(JOINT_STATE_LIMITS.history_size, 1);
        assert_eq!(APF_COMMAND_LIMITS.history_size, 1);
        for limits in [FRAME_LIMITS, LIVE_CONFIG_LIMITS, HEALTH_LIMITS] {
            assert_eq!(limits.subscriber_max_buffer_size, 1, "{limits:?}");
            assert!(limits.history_size <= 1, "{limits:?}");
        }
    }
}
