//! The controller's modes as RTDE reports them (`robot_mode`, `safety_mode`,
//! `runtime_state`), and what they mean for the driver ([`hold`]).

use dapf_driver::RobotHold;

/// `robot_mode` values (RTDE guide).
pub mod robot_mode {
    /// No controller.
    pub const NO_CONTROLLER: i32 = -1;
    /// Disconnected.
    pub const DISCONNECTED: i32 = 0;
    /// Confirm safety.
    pub const CONFIRM_SAFETY: i32 = 1;
    /// Booting.
    pub const BOOTING: i32 = 2;
    /// Power off.
    pub const POWER_OFF: i32 = 3;
    /// Power on.
    pub const POWER_ON: i32 = 4;
    /// Idle: powered, brakes engaged.
    pub const IDLE: i32 = 5;
    /// Backdrive.
    pub const BACKDRIVE: i32 = 6;
    /// Running: powered, brakes released.
    pub const RUNNING: i32 = 7;
    /// Updating firmware.
    pub const UPDATING_FIRMWARE: i32 = 8;

    /// The name PolyScope and the dashboard server use.
    #[must_use]
    pub fn name(mode: i32) -> &'static str {
        match mode {
            NO_CONTROLLER => "NO_CONTROLLER",
            DISCONNECTED => "DISCONNECTED",
            CONFIRM_SAFETY => "CONFIRM_SAFETY",
            BOOTING => "BOOTING",
            POWER_OFF => "POWER_OFF",
            POWER_ON => "POWER_ON",
            IDLE => "IDLE",
            BACKDRIVE => "BACKDRIVE",
            RUNNING => "RUNNING",
            UPDATING_FIRMWARE => "UPDATING_FIRMWARE",
            _ => "UNKNOWN",
        }
    }
}

/// `safety_mode` values (RTDE guide).
pub mod safety_mode {
    /// Normal.
    pub const NORMAL: i32 = 1;
    /// Reduced (slower limits; motion allowed).
    pub const REDUCED: i32 = 2;
    /// Protective stop.
    pub const PROTECTIVE_STOP: i32 = 3;
    /// Recovery.
    pub const RECOVERY: i32 = 4;
    /// Safeguard stop.
    pub const SAFEGUARD_STOP: i32 = 5;
    /// System emergency stop.
    pub const SYSTEM_EMERGENCY_STOP: i32 = 6;
    /// Robot emergency stop.
    pub const ROBOT_EMERGENCY_STOP: i32 = 7;
    /// Violation.
    pub const VIOLATION: i32 = 8;
    /// Fault.
    pub const FAULT: i32 = 9;
    /// Validate joint id.
    pub const VALIDATE_JOINT_ID: i32 = 10;
    /// Undefined safety mode.
    pub const UNDEFINED_SAFETY_MODE: i32 = 11;
    /// Automatic mode safeguard stop.
    pub const AUTOMATIC_MODE_SAFEGUARD_STOP: i32 = 12;
    /// System three-position enabling stop.
    pub const SYSTEM_THREE_POSITION_ENABLING_STOP: i32 = 13;

    /// The name the dashboard server uses.
    #[must_use]
    pub fn name(mode: i32) -> &'static str {
        match mode {
            NORMAL => "NORMAL",
            REDUCED => "REDUCED",
            PROTECTIVE_STOP => "PROTECTIVE_STOP",
            RECOVERY => "RECOVERY",
            SAFEGUARD_STOP => "SAFEGUARD_STOP",
            SYSTEM_EMERGENCY_STOP => "SYSTEM_EMERGENCY_STOP",
            ROBOT_EMERGENCY_STOP => "ROBOT_EMERGENCY_STOP",
            VIOLATION => "VIOLATION",
            FAULT => "FAULT",
            VALIDATE_JOINT_ID => "VALIDATE_JOINT_ID",
            UNDEFINED_SAFETY_MODE => "UNDEFINED_SAFETY_MODE",
            AUTOMATIC_MODE_SAFEGUARD_STOP => "AUTOMATIC_MODE_SAFEGUARD_STOP",
            SYSTEM_THREE_POSITION_ENABLING_STOP => "SYSTEM_THREE_POSITION_ENABLING_STOP",
            _ => "UNKNOWN",
        }
    }
}

/// `runtime_state` values (RTDE guide).
pub mod runtime_state {
    /// Stopping.
    pub const STOPPING: u32 = 0;
    /// Stopped.
    pub const STOPPED: u32 = 1;
    /// Playing.
    pub const PLAYING: u32 = 2;
    /// Pausing.
    pub const PAUSING: u32 = 3;
    /// Paused.
    pub const PAUSED: u32 = 4;
    /// Resuming.
    pub const RESUMING: u32 = 5;

    /// The name the dashboard server's `programState` uses.
    #[must_use]
    pub fn name(state: u32) -> &'static str {
        match state {
            STOPPING => "STOPPING",
            STOPPED => "STOPPED",
            PLAYING => "PLAYING",
            PAUSING => "PAUSING",
            PAUSED => "PAUSED",
            RESUMING => "RESUMING",
            _ => "UNKNOWN",
        }
    }
}

/// Why the arm does not take the driver's commands, if it does not: the safety system
/// first (a protective stop also stops the program), then the arm's power and brakes,
/// then the control script (the program playing and connected back to the driver).
#[must_use]
pub fn hold(robot: i32, safety: i32, runtime: u32, script_connected: bool) -> Option<RobotHold> {
    use self::safety_mode as s;
    match safety {
        s::NORMAL | s::REDUCED => {}
        s::PROTECTIVE_STOP => return Some(RobotHold::ProtectiveStop),
        s::SYSTEM_EMERGENCY_STOP | s::ROBOT_EMERGENCY_STOP => {
            return Some(RobotHold::EmergencyStop)
        }
        s::SAFEGUARD_STOP
        | s::AUTOMATIC_MODE_SAFEGUARD_STOP
        | s::SYSTEM_THREE_POSITION_ENABLING_STOP => return Some(RobotHold::SafeguardStop),
        _ => return Some(RobotHold::SafetyFault),
    }
    if robot != robot_mode::RUNNING {
        return Some(RobotHold::NotRunning);
    }
    if runtime != runtime_state::PLAYING || !script_connected {
        return Some(RobotHold::ProgramNotRunning);
    }
    None
}
