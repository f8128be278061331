//! The reverse interface: the connection the control script on the robot opens back to
//! the driver, and the fixed-size commands sent on it (the scheme of UR's own ROS
//! driver).
//!
//! A command is 8 big-endian int32 (32 bytes): `[0]` the time the script waits for the
//! next command, ms (its deadman: no command within it, and the script stops the arm with
//! `stopj` and ends); `[1..=6]` joint velocities × 1 000 000 (rad/s); `[7]` the control
//! mode ([`ControlMode`]).

/// Bytes of one command.
pub const MESSAGE_LEN: usize = 32;
/// Joint velocities are sent as integers: rad/s × this.
pub const MULT: f64 = 1_000_000.0;

/// `[7]` of a command.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlMode {
    /// `2`: follow the joint velocities (`speedj`).
    Speedj,
    /// `0`: hold still (`speedj` with zero velocities), keep the connection.
    Idle,
    /// `-2`: stop (`stopj`) and end the script.
    Stopped,
}

impl ControlMode {
    /// The integer on the wire.
    #[must_use]
    pub const fn code(self) -> i32 {
        match self {
            ControlMode::Speedj => 2,
            ControlMode::Idle => 0,
            ControlMode::Stopped => -2,
        }
    }

    /// The mode of `code`, if it is one.
    #[must_use]
    pub const fn from_code(code: i32) -> Option<ControlMode> {
        match code {
            2 => Some(ControlMode::Speedj),
            0 => Some(ControlMode::Idle),
            -2 => Some(ControlMode::Stopped),
            _ => None,
        }
    }
}

/// One command, decoded.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Command {
    /// How long the script waits for the next command, ms.
    pub timeout_ms: i32,
    /// Joint velocities, rad/s (resolution 1e-6).
    pub qd: [f64; 6],
    /// What to do with them.
    pub mode: ControlMode,
}

/// Encodes a command; a velocity beyond ±2147 rad/s is clamped (the driver's never
/// exceeds a few rad/s), a NaN is sent as 0 (the driver never sends one: its backend
/// refuses non-finite commands before they get here).
#[must_use]
pub fn encode(timeout_ms: i32, qd: &[f64; 6], mode: ControlMode) -> [u8; MESSAGE_LEN] {
    let mut out = [0; MESSAGE_LEN];
    out[0..4].copy_from_slice(&timeout_ms.to_be_bytes());
    for (j, v) in qd.iter().enumerate() {
        // `as` saturates and maps NaN to 0.
        let x = (v * MULT).round() as i32;
        out[4 + 4 * j..8 + 4 * j].copy_from_slice(&x.to_be_bytes());
    }
    out[28..32].copy_from_slice(&mode.code().to_be_bytes());
    out
}

/// Why 32 bytes are not a command.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum CommandError {
    /// `[7]` is not a known mode.
    #[error("reverse-interface command with unknown control mode {0}")]
    UnknownMode(i32),
    /// `[0]` is not a positive timeout.
    #[error("reverse-interface command with read timeout {0} ms (must be > 0)")]
    BadTimeout(i32),
}

/// Decodes a command (the robot side).
///
/// # Errors
/// [`CommandError`].
pub fn decode(bytes: &[u8; MESSAGE_LEN]) -> Result<Command, CommandError> {
    let word = |i: usize| {
        i32::from_be_bytes([
            bytes[4 * i],
            bytes[4 * i + 1],
            bytes[4 * i + 2],
            bytes[4 * i + 3],
        ])
    };
    let timeout_ms = word(0);
    let code = word(7);
    let mode = ControlMode::from_code(code).ok_or(CommandError::UnknownMode(code))?;
    if timeout_ms <= 0 {
        return Err(CommandError::BadTimeout(timeout_ms));
    }
    Ok(Command {
        timeout_ms,
        qd: std::array::from_fn(|j| f64::from(word(1 + j)) / MULT),
        mode,
    })
}
