//! [`Health`], the heartbeat every process publishes on `health/<name>`.

use core::fmt;

#[cfg(feature = "iceoryx2")]
use iceoryx2::prelude::*;

use crate::error::{check_integer, check_range, check_reserved, Field, Range, ValidationError};
use crate::header::SampleHeader;
use crate::text;

/// Capacity of [`Health::name`], bytes.
pub const HEALTH_NAME_LEN: usize = 32;

/// Capacity of [`Health::last_error`], bytes.
pub const HEALTH_ERROR_LEN: usize = 128;

/// Largest process id accepted in [`Health::pid`] (`i32::MAX`, the range of `pid_t`).
pub const MAX_PID: u32 = i32::MAX as u32;

/// Bits of [`Health::warnings`]: conditions that let a process run, but not as configured.
pub mod warnings {
    /// The requested real-time scheduling priority was denied.
    pub const RT_PRIORITY_DENIED: u32 = 1 << 0;
    /// Locking memory (`mlockall`) was denied.
    pub const MLOCK_DENIED: u32 = 1 << 1;
    /// Pinning to the requested CPU cores was denied.
    pub const AFFINITY_DENIED: u32 = 1 << 2;
    /// The robot takes no commands (a protective or emergency stop, no program running on
    /// its controller): the driver runs and holds; `Health::last_error` says why.
    pub const ROBOT_HELD: u32 = 1 << 3;
    /// The robot runs slower than commanded (a UR arm's speed slider or reduced mode);
    /// `Health::last_error` gives the factor.
    pub const ROBOT_SLOWED: u32 = 1 << 4;
    /// The APF fuses fewer cameras than configured (the frames of some are stale or
    /// missing); `Health::last_error` names the cameras in use and those left out.
    pub const CAMERAS_PARTIAL: u32 = 1 << 5;
    /// Not a warning: `Health::probe` holds no figure this cycle (the APF: nothing within
    /// ρ of any control point), so `dapf status` shows "-" rather than a number.
    pub const NO_PROBE: u32 = 1 << 6;
    /// Every known bit; any other bit is rejected by validation.
    pub const ALL: u32 = RT_PRIORITY_DENIED
        | MLOCK_DENIED
        | AFFINITY_DENIED
        | ROBOT_HELD
        | ROBOT_SLOWED
        | CAMERAS_PARTIAL
        | NO_PROBE;
}

/// Lifecycle state of a process, stored as `u32` in [`Health::state`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
#[repr(u32)]
pub enum ProcessState {
    /// Initialising: configuring, opening services, waiting for first inputs.
    Starting = 0,
    /// Running at its rate with fresh inputs.
    Healthy = 1,
    /// Running, but missing deadlines, lacking fresh inputs or failing; see
    /// [`Health::last_error`].
    Unhealthy = 2,
    /// Shutting down (the driver: bringing the robot to a stop).
    Stopping = 3,
    /// Stopped; the last heartbeat of a process that exits cleanly.
    Stopped = 4,
}

impl ProcessState {
    const ALLOWED: &'static str =
        "0 = Starting, 1 = Healthy, 2 = Unhealthy, 3 = Stopping, 4 = Stopped";

    fn from_u32(value: u32) -> Option<Self> {
        match value {
            0 => Some(ProcessState::Starting),
            1 => Some(ProcessState::Healthy),
            2 => Some(ProcessState::Unhealthy),
            3 => Some(ProcessState::Stopping),
            4 => Some(ProcessState::Stopped),
            _ => None,
        }
    }
}

impl TryFrom<u32> for ProcessState {
    type Error = ValidationError;

    fn try_from(value: u32) -> Result<Self, Self::Error> {
        Self::from_u32(value).ok_or(ValidationError::UnknownDiscriminant {
            field: Field::new("ProcessState"),
            value,
            allowed: Self::ALLOWED,
        })
    }
}

impl From<ProcessState> for u32 {
    fn from(value: ProcessState) -> Self {
        value as u32
    }
}

impl fmt::Display for ProcessState {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            ProcessState::Starting => "starting",
            ProcessState::Healthy => "healthy",
            ProcessState::Unhealthy => "unhealthy",
            ProcessState::Stopping => "stopping",
            ProcessState::Stopped => "stopped",
        })
    }
}

/// A process's heartbeat, published at 10 Hz on `health/<name>`.
///
/// Cycle statistics cover the process's main loop since it started: every cycle, whether
/// it did work or only polled. Frame statistics cover only the frames a frame-driven stage
/// reported (the camera the frames it produced, segmentation and the APF the frames they
/// consumed); they are all 0 for a stage that reports none (the driver). Text fields are
/// NUL-padded UTF-8; use [`Health::set_name`]/[`Health::name`] and
/// [`Health::set_last_error`]/[`Health::last_error`]. The all-zero [`Default`] (empty
/// name) does not pass [`Health::validate`].
#[derive(Clone, Copy, PartialEq)]
#[cfg_attr(
    feature = "iceoryx2",
    derive(ZeroCopySend),
    type_name("dapf::Health/v2")
)]
#[repr(C)]
pub struct Health {
    /// Sequence number and stamp of the heartbeat; the source is the heartbeat itself.
    pub header: SampleHeader,
    /// Process id, in `[1, MAX_PID]`.
    pub pid: u32,
    /// A [`ProcessState`] as `u32`; read it with [`Health::state`].
    pub state: u32,
    /// Main-loop cycles completed.
    pub cycles: u64,
    /// Measured main-loop rate, Hz; `>= 0`.
    pub rate_hz: f64,
    /// Median cycle time, µs; `>= 0`.
    pub cycle_p50_us: f64,
    /// 99th-percentile cycle time, µs; `>= 0`.
    pub cycle_p99_us: f64,
    /// Longest cycle time, µs; `>= 0`.
    pub cycle_max_us: f64,
    /// Cycles that ended after their deadline. A stage that polls for frames has no
    /// deadline in a cycle that found no new frame (a poll); see `dapf_runtime::Deadline`.
    pub deadline_misses: u64,
    /// Frames processed (produced by a source, consumed by a stage) since start.
    pub frames: u64,
    /// Frames processed per second over about the last second; `>= 0`, 0 when
    /// [`Health::frames`] is 0.
    pub frame_rate_hz: f64,
    /// Frames never processed because a newer one arrived first, since start: the gaps in
    /// the sequence numbers of consecutive processed frames (`seq` 7 after 4 is 2 misses);
    /// 0 when [`Health::frames`] is 0.
    pub frame_misses: u64,
    /// Input samples rejected by validation.
    pub rejected_samples: u64,
    /// `LiveConfig::generation` the process runs with; 0 before the first one.
    pub config_generation: u64,
    /// One stage-defined figure for monitoring (the test stage reports the live gain it
    /// applies); 0 when unused. Must be finite.
    pub probe: f64,
    /// Bits of the [`warnings`] module.
    pub warnings: u32,
    /// Reserved, must be 0.
    pub reserved: u32,
    /// Process name, NUL-padded UTF-8, non-empty; the `<name>` of `health/<name>`.
    pub name: [u8; HEALTH_NAME_LEN],
    /// Last error, NUL-padded UTF-8; empty when there was none.
    pub last_error: [u8; HEALTH_ERROR_LEN],
}

impl Health {
    /// A heartbeat of process `name` with all counters 0 and no error.
    pub fn new(
        header: SampleHeader,
        pid: u32,
        name: &str,
        state: ProcessState,
    ) -> Result<Self, ValidationError> {
        let mut health = Self {
            header,
            pid,
            state: state.into(),
            ..Self::default()
        };
        health.set_name(name)?;
        health.validate()?;
        Ok(health)
    }

    /// The typed [`Health::state`].
    pub fn state(&self) -> Result<ProcessState, ValidationError> {
        ProcessState::from_u32(self.state).ok_or(ValidationError::UnknownDiscriminant {
            field: Field::new("Health.state"),
            value: self.state,
            allowed: ProcessState::ALLOWED,
        })
    }

    /// The process name.
    pub fn name(&self) -> Result<&str, ValidationError> {
        text::read("Health.name", &self.name)
    }

    /// Sets the process name: non-empty, at most [`HEALTH_NAME_LEN`] bytes, no NUL.
    pub fn set_name(&mut self, name: &str) -> Result<(), ValidationError> {
        if name.is_empty() {
            return Err(ValidationError::Empty {
                field: Field::new("Health.name"),
            });
        }
        text::check_fits("Health.name", name, HEALTH_NAME_LEN)?;
        text::write(&mut self.name, name);
        Ok(())
    }

    /// The last error, empty when there was none.
    pub fn last_error(&self) -> Result<&str, ValidationError> {
        text::read("Health.last_error", &self.last_error)
    }

    /// Sets the last error (`""` clears it). A message longer than [`HEALTH_ERROR_LEN`]
    /// bytes is cut at a character boundary, one with a NUL at the NUL.
    pub fn set_last_error(&mut self, message: &str) {
        text::write(
            &mut self.last_error,
            text::truncate(message, HEALTH_ERROR_LEN),
        );
    }

    /// Rejects a pid outside `[1, MAX_PID]`, an unknown state, non-finite or negative rates
    /// and cycle times, a frame rate or frame misses without any frame, a non-finite probe,
    /// unknown warning bits, a non-zero reserved field, and a name or last error that is not
    /// NUL-padded UTF-8 (or an empty name).
    pub fn validate(&self) -> Result<(), ValidationError> {
        self.header.validate()?;
        check_integer(Field::new("Health.pid"), self.pid.into(), 1, MAX_PID.into())?;
        self.state()?;
        for (path, value) in [
            ("Health.rate_hz", self.rate_hz),
            ("Health.cycle_p50_us", self.cycle_p50_us),
            ("Health.cycle_p99_us", self.cycle_p99_us),
            ("Health.cycle_max_us", self.cycle_max_us),
            ("Health.frame_rate_hz", self.frame_rate_hz),
        ] {
            check_range(Field::new(path), value, Range::AtLeast(0.0))?;
        }
        if self.frames == 0 {
            // No frame, no frame rate and nothing skipped between frames.
            check_range(
                Field::new("Health.frame_rate_hz"),
                self.frame_rate_hz,
                Range::AtMost(0.0),
            )?;
            check_integer(Field::new("Health.frame_misses"), self.frame_misses, 0, 0)?;
        }
        check_range(
            Field::new("Health.probe"),
            self.probe,
            Range::AtLeast(f64::MIN),
        )?;
        let unknown = self.warnings & !warnings::ALL;
        if unknown != 0 {
            return Err(ValidationError::UnknownFlags {
                field: Field::new("Health.warnings"),
                value: self.warnings,
                unknown,
                known: warnings::ALL,
            });
        }
        check_reserved("Health.reserved", self.reserved.into())?;
        if self.name()?.is_empty() {
            return Err(ValidationError::Empty {
                field: Field::new("Health.name"),
            });
        }
        self.last_error()?;
        Ok(())
    }
}

impl Default for Health {
    /// All zero: pid 0, [`ProcessState::Starting`], empty name and error.
    fn default() -> Self {
        Self {
            header: SampleHeader::default(),
            pid: 0,
            state: ProcessState::Starting.into(),
            cycles: 0,
            rate_hz: 0.0,
            cycle_p50_us: 0.0,
            cycle_p99_us: 0.0,
            cycle_max_us: 0.0,
            deadline_misses: 0,
            frames: 0,
            frame_rate_hz: 0.0,
            frame_misses: 0,
            rejected_samples: 0,
            config_generation: 0,
            probe: 0.0,
            warnings: 0,
            reserved: 0,
            name: [0; HEALTH_NAME_LEN],
            last_error: [0; HEALTH_ERROR_LEN],
        }
    }
}

impl fmt::Debug for Health {
    /// Shows the text fields as text rather than byte arrays.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Health")
            .field("header", &self.header)
            .field("pid", &self.pid)
            .field("state", &self.state)
            .field("cycles", &self.cycles)
            .field("rate_hz", &self.rate_hz)
            .field("cycle_p50_us", &self.cycle_p50_us)
            .field("cycle_p99_us", &self.cycle_p99_us)
            .field("cycle_max_us", &self.cycle_max_us)
            .field("deadline_misses", &self.deadline_misses)
            .field("frames", &self.frames)
            .field("frame_rate_hz", &self.frame_rate_hz)
            .field("frame_misses", &self.frame_misses)
            .field("rejected_samples", &self.rejected_samples)
            .field("config_generation", &self.config_generation)
            .field("probe", &self.probe)
            .field("warnings", &format_args!("{:#x}", self.warnings))
            .field("reserved", &self.reserved)
            .field("name", &self.name())
            .field("last_error", &self.last_error())
            .finish()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn health() -> Health {
        let mut h = Health::new(
            SampleHeader::origin(10, 5_000),
            4242,
            "apf",
            ProcessState::Healthy,
        )
        .expect("valid heartbeat");
        h.cycles = 100_000;
        h.rate_hz = 499.9;
        h.cycle_p50_us = 21.0;
        h.cycle_p99_us = 48.5;
        h.cycle_max_us = 180.0;
        h.frames = 900;
        h.frame_rate_hz = 30.0;
        h.frame_misses = 3;
        h.warnings = warnings::RT_PRIORITY_DENIED | warnings::MLOCK_DENIED;
        h
    }

    #[test]
    fn valid_heartbeats_pass() {
        let mut h = health();
        assert_eq!(h.validate(), Ok(()));
        assert_eq!(h.name(), Ok("apf"));
        assert_eq!(h.state(), Ok(ProcessState::Healthy));
        assert_eq!(h.last_error(), Ok(""));
        h.set_last_error("scene/obstacles older than 100 ms");
        assert_eq!(h.last_error(), Ok("scene/obstacles older than 100 ms"));
        assert_eq!(h.validate(), Ok(()));
        h.set_last_error("");
        assert_eq!(h.last_error(), Ok(""));
        let full = "x".repeat(HEALTH_NAME_LEN);
        h.set_name(&full).expect("32 bytes fit");
        assert_eq!(h.name(), Ok(full.as_str()));
        assert_eq!(h.validate(), Ok(()));
    }

    #[test]
    fn process_state_round_trips_through_u32() {
        for state in [
            ProcessState::Starting,
            ProcessState::Healthy,
            ProcessState::Unhealthy,
            ProcessState::Stopping,
            ProcessState::Stopped,
        ] {
            assert_eq!(ProcessState::try_from(u32::from(state)), Ok(state));
        }
        assert!(ProcessState::try_from(5).is_err());
    }

    #[test]
    fn set_name_rejects_empty_long_and_nul_names() {
        let mut h = health();
        assert_eq!(
            h.set_name(""),
            Err(ValidationError::Empty {
                field: Field::new("Health.name")
            })
        );
        assert_eq!(
            h.set_name(&"y".repeat(33)),
            Err(ValidationError::TooLong {
                field: Field::new("Health.name"),
                len: 33,
                max: 32
            })
        );
        assert_eq!(
            h.set_name("a\0b"),
            Err(ValidationError::ContainsNul {
                field: Field::new("Health.name"),
                offset: 1
            })
        );
        assert_eq!(h.name(), Ok("apf"), "failed sets leave the name unchanged");
    }

    #[test]
    fn long_errors_are_truncated_on_a_char_boundary() {
        let mut h = health();
        let message = "é".repeat(100); // 200 bytes
        h.set_last_error(&message);
        let stored = h.last_error().expect("valid UTF-8");
        assert_eq!(stored.len(), 128);
        assert!(message.starts_with(stored));
        assert_eq!(h.validate(), Ok(()));
    }

    #[test]
    fn non_utf8_name_is_rejected() {
        let mut h = health();
        h.name[1] = 0xc3; // a lead byte followed by 'f'
        assert_eq!(
            h.validate(),
            Err(ValidationError::InvalidUtf8 {
                field: Field::new("Health.name"),
                valid_up_to: 1
            })
        );
        let mut h = health();
        h.last_error[0] = 0xff;
        assert!(matches!(
            h.validate(),
            Err(ValidationError::InvalidUtf8 { field, .. }) if field == Field::new("Health.last_error")
        ));
    }

    #[test]
    fn bytes_after_the_name_are_rejected() {
        let mut h = health();
        h.name[20] = b'z';
        assert_eq!(
            h.validate(),
            Err(ValidationError::PaddingNotZero {
                field: Field::element("Health.name", 20),
                value: b'z'
            })
        );
    }

    #[test]
    fn empty_name_is_rejected() {
        let h = Health {
            name: [0; HEALTH_NAME_LEN],
            ..health()
        };
        assert_eq!(
            h.validate(),
            Err(ValidationError::Empty {
                field: Field::new("Health.name")
            })
        );
        assert!(Health::default().validate().is_err());
    }

    #[test]
    fn bad_numbers_are_rejected() {
        let h = Health { pid: 0, ..health() };
        assert!(matches!(
            h.validate(),
            Err(ValidationError::IntegerOutOfRange { field, value: 0, .. }) if field == Field::new("Health.pid")
        ));
        let h = Health {
            state: 7,
            ..health()
        };
        assert!(matches!(
            h.validate(),
            Err(ValidationError::UnknownDiscriminant { field, value: 7, .. }) if field == Field::new("Health.state")
        ));
        let h = Health {
            rate_hz: f64::NAN,
            ..health()
        };
        assert!(matches!(
            h.validate(),
            Err(ValidationError::NotFinite { field, .. }) if field == Field::new("Health.rate_hz")
        ));
        let h = Health {
            cycle_p99_us: -1.0,
            ..health()
        };
        assert_eq!(
            h.validate(),
            Err(ValidationError::OutOfRange {
                field: Field::new("Health.cycle_p99_us"),
                value: -1.0,
                allowed: Range::AtLeast(0.0)
            })
        );
        let h = Health {
            cycle_max_us: f64::INFINITY,
            ..health()
        };
        assert!(matches!(
            h.validate(),
            Err(ValidationError::NotFinite { field, .. }) if field == Field::new("Health.cycle_max_us")
        ));
    }

    #[test]
    fn frame_figures_are_checked() {
        let h = Health {
            frame_rate_hz: f64::NAN,
            ..health()
        };
        assert!(matches!(
            h.validate(),
            Err(ValidationError::NotFinite { field, .. }) if field == Field::new("Health.frame_rate_hz")
        ));
        let h = Health {
            frame_rate_hz: -0.5,
            ..health()
        };
        assert_eq!(
            h.validate(),
            Err(ValidationError::OutOfRange {
                field: Field::new("Health.frame_rate_hz"),
                value: -0.5,
                allowed: Range::AtLeast(0.0)
            })
        );
        let h = Health {
            frame_rate_hz: f64::INFINITY,
            ..health()
        };
        assert!(h.validate().is_err());
        // A stage that reports no frames (the driver) has all frame figures 0.
        let none = Health {
            frames: 0,
            frame_rate_hz: 0.0,
            frame_misses: 0,
            ..health()
        };
        assert_eq!(none.validate(), Ok(()));
        let h = Health {
            frame_rate_hz: 30.0,
            ..none
        };
        assert_eq!(
            h.validate(),
            Err(ValidationError::OutOfRange {
                field: Field::new("Health.frame_rate_hz"),
                value: 30.0,
                allowed: Range::AtMost(0.0)
            })
        );
        let h = Health {
            frame_misses: 2,
            ..none
        };
        assert!(matches!(
            h.validate(),
            Err(ValidationError::IntegerOutOfRange { field, value: 2, .. }) if field == Field::new("Health.frame_misses")
        ));
    }

    #[test]
    fn unknown_warning_bits_are_rejected() {
        let h = Health {
            warnings: warnings::AFFINITY_DENIED | 1 << 9,
            ..health()
        };
        let err = h.validate().unwrap_err();
        assert_eq!(
            err,
            ValidationError::UnknownFlags {
                field: Field::new("Health.warnings"),
                value: 0x204,
                unknown: 0x200,
                known: 0x7f
            }
        );
        assert_eq!(
            err.to_string(),
            "Health.warnings = 0x204 has unknown bits 0x200 (known: 0x7f)"
        );
    }

    #[test]
    fn debug_shows_text() {
        let text = format!("{:?}", health());
        assert!(text.contains("name: Ok(\"apf\")"), "{text}");
    }
}
