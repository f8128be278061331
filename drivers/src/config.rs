//! The `[driver]` section: rate, command timeout, the robot's kinematic limits, the PID
//! gains of the attractive term and the time scaling of the task timeline.

use serde::{Deserialize, Serialize};

use crate::backend::{SimConfig, SimConfigError};
use crate::N;

/// The `[driver]` TOML section.
///
/// Live keys (applied between two steps by [`DriverConfig::apply_live`]): `kp`, `ki`, `kd`,
/// `integral_limit_rad`, `pause_error_rad`, `speed_scale`. Every other key is structural.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DriverConfig {
    /// Control rate, Hz, in `[100, 2000]` (structural).
    pub rate_hz: f64,
    /// An APF command older than this, ms, is stale: the driver stops (DESIGN "Safety").
    pub apf_timeout_ms: f64,
    /// Largest joint speed, rad/s (UR10e: 120°/s for joints 1–2, 180°/s for 3–6).
    pub velocity_limit_rad_s: [f64; N],
    /// Largest joint acceleration, rad/s².
    pub acceleration_limit_rad_s2: [f64; N],
    /// Largest joint jerk, rad/s³.
    pub jerk_limit_rad_s3: [f64; N],
    /// A jerk-limited stop from the worst reachable state must finish within this, s.
    pub max_stop_time_s: f64,
    /// Proportional gain of the attractive PID, 1/s (live).
    pub kp: [f64; N],
    /// Integral gain, 1/s² (live).
    pub ki: [f64; N],
    /// Derivative gain, dimensionless (live).
    pub kd: [f64; N],
    /// Bound on the integrated tracking error |∫e dt| per joint, rad·s (anti-windup, live).
    pub integral_limit_rad: [f64; N],
    /// Tracking-error norm, rad, at which the task timeline stops advancing; it advances at
    /// full rate below half of it and linearly in between (live).
    pub pause_error_rad: f64,
    /// Speed of the task timeline, in `(0, 1]` (live).
    pub speed_scale: f64,
    /// The robot the driver commands (structural): `"sim"`, the simulated robot of
    /// `[driver.sim]`, or `"ur"`, a Universal Robots e-Series arm (or `dapf ur sim`) over
    /// RTDE and the reverse interface, `[driver.ur]`.
    pub backend: BackendKind,
    /// The simulated robot (`[driver.sim]`).
    pub sim: SimConfig,
    /// The UR arm (`[driver.ur]`), used when `backend = "ur"`.
    pub ur: UrConfig,
}

/// `driver.backend`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BackendKind {
    /// The simulated robot, `[driver.sim]`.
    #[default]
    Sim,
    /// A UR e-Series arm, `[driver.ur]`.
    Ur,
}

/// Largest `driver.ur.command_timeout_ms`: the longest the arm moves on after the last
/// command before the control script stops it.
pub const MAX_UR_COMMAND_TIMEOUT_MS: u32 = 200;

/// The `[driver.ur]` section: where the arm is and how the driver reaches it (all keys
/// structural). docs/ur.md explains each.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct UrConfig {
    /// The controller's address (IP or host name).
    pub host: String,
    /// RTDE port (UR: 30004).
    pub rtde_port: u16,
    /// Primary client port, which takes the control script (UR: 30001).
    pub primary_port: u16,
    /// Dashboard server port (UR: 29999).
    pub dashboard_port: u16,
    /// Port the driver listens on for the control script's connection (UR's ROS driver:
    /// 50001).
    pub reverse_port: u16,
    /// The address the control script connects back to; empty: the local address of the
    /// driver's RTDE connection (the interface that reaches the robot).
    pub reverse_host: String,
    /// Send the control script to the primary port (headless; e-Series needs Remote
    /// Control). `false`: the script runs from a program on the robot (`dapf ur script`
    /// prints it).
    pub upload_script: bool,
    /// Each command is valid this long, ms, in [2 driver periods, 200]: if no new command
    /// arrives in time, the script on the robot stops the arm (`stopj`) and ends.
    pub command_timeout_ms: u32,
    /// How long the driver waits for the controller at start-up, ms.
    pub connect_timeout_ms: u32,
}

impl Default for UrConfig {
    fn default() -> Self {
        Self {
            host: String::new(),
            rtde_port: 30004,
            primary_port: 30001,
            dashboard_port: 29999,
            reverse_port: 50001,
            reverse_host: String::new(),
            upload_script: true,
            command_timeout_ms: 20,
            connect_timeout_ms: 5000,
        }
    }
}

impl Default for DriverConfig {
    // 3.1416 rad/s is UR's published 180°/s figure, not an approximation of π.
    #[allow(clippy::approx_constant)]
    fn default() -> Self {
        Self {
            rate_hz: 500.0,
            apf_timeout_ms: 50.0,
            velocity_limit_rad_s: [2.0944, 2.0944, 3.1416, 3.1416, 3.1416, 3.1416],
            // UR publishes no acceleration limits; these let the fastest joint stop from
            // full speed in 0.51 s (see `worst_case_stop_time_s`).
            acceleration_limit_rad_s2: [10.0; N],
            jerk_limit_rad_s3: [100.0; N],
            max_stop_time_s: 0.6,
            kp: [10.0; N],
            ki: [2.0; N],
            kd: [0.0; N],
            integral_limit_rad: [0.05; N],
            pause_error_rad: 0.2,
            speed_scale: 1.0,
            backend: BackendKind::Sim,
            sim: SimConfig::default(),
            ur: UrConfig::default(),
        }
    }
}

/// Why a `[driver]` section is invalid.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum DriverConfigError {
    /// A key has a value outside its allowed range.
    #[error("driver.{key} = {value}: {allowed}")]
    OutOfRange {
        /// The key, with its index for arrays (`velocity_limit_rad_s[2]`).
        key: String,
        /// The value found.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// A `[driver.sim]` key is out of range.
    #[error(transparent)]
    Sim(#[from] SimConfigError),
    /// A `[driver.ur]` key is invalid.
    #[error("driver.ur.{key} = {value}: {allowed}")]
    Ur {
        /// The key.
        key: &'static str,
        /// The value found, as written.
        value: String,
        /// What is allowed.
        allowed: String,
    },
    /// The jerk-limited stop from the worst reachable state of one joint takes longer than
    /// `max_stop_time_s`.
    #[error(
        "driver.max_stop_time_s = {max_stop_time_s}: joint {joint} needs {stop_time_s:.4} s to stop \
         from driver.velocity_limit_rad_s[{joint}] = {velocity}, driver.acceleration_limit_rad_s2[{joint}] \
         = {acceleration}, driver.jerk_limit_rad_s3[{joint}] = {jerk}"
    )]
    StopTooLong {
        /// The joint, 0-based.
        joint: usize,
        /// Its worst-case stop time, s.
        stop_time_s: f64,
        /// The configured bound, s.
        max_stop_time_s: f64,
        /// Its velocity limit, rad/s.
        velocity: f64,
        /// Its acceleration limit, rad/s².
        acceleration: f64,
        /// Its jerk limit, rad/s³.
        jerk: f64,
    },
}

/// Time-optimal jerk-limited stop of one joint from the worst state it can reach, s.
///
/// States produced under the limits satisfy |v| ≤ v_max, |a| ≤ a_max and
/// v + a|a|/(2j) ≤ v_max (the velocity where the acceleration could first be zero). The
/// slowest stop starts at a = a_max with v = v_max − a_max²/(2j): a ramp of a_max/j to
/// a = 0 at v_max, then the bang-bang stop from (v_max, 0), which takes
/// v/a + a/j when v ≥ a²/j and 2·sqrt(v/j) otherwise.
#[must_use]
pub fn worst_case_stop_time_s(velocity: f64, acceleration: f64, jerk: f64) -> f64 {
    let ramp = acceleration / jerk;
    let from_peak = if velocity >= acceleration * acceleration / jerk {
        velocity / acceleration + acceleration / jerk
    } else {
        2.0 * (velocity / jerk).sqrt()
    };
    ramp + from_peak
}

/// Largest `driver.apf_timeout_ms`: the longest the arm may move on one command.
pub const MAX_APF_TIMEOUT_MS: f64 = 200.0;
/// Largest `driver.max_stop_time_s`.
pub const MAX_STOP_TIME_S: f64 = 2.0;

impl DriverConfig {
    /// The keys a running driver applies without a restart ([`DriverConfig::apply_live`]).
    pub const LIVE: &'static [&'static str] = &[
        "kp",
        "ki",
        "kd",
        "integral_limit_rad",
        "pause_error_rad",
        "speed_scale",
    ];

    /// Control period, s.
    #[must_use]
    pub fn dt_s(&self) -> f64 {
        1.0 / self.rate_hz
    }

    /// Checks every key; the error names the first offending `driver.<key>` and its value.
    pub fn validate(&self) -> Result<(), DriverConfigError> {
        fn out(key: String, value: f64, allowed: &'static str) -> DriverConfigError {
            DriverConfigError::OutOfRange {
                key,
                value,
                allowed,
            }
        }
        if !(self.rate_hz.is_finite() && (100.0..=2000.0).contains(&self.rate_hz)) {
            return Err(out(
                "rate_hz".into(),
                self.rate_hz,
                "must lie in [100, 2000]",
            ));
        }
        // Safety bounds: a command older than 200 ms is no command (the arm moves up to
        // 200 ms on it), and a stop longer than 2 s is no protective stop.
        if !(self.apf_timeout_ms > 0.0 && self.apf_timeout_ms <= MAX_APF_TIMEOUT_MS) {
            return Err(out(
                "apf_timeout_ms".into(),
                self.apf_timeout_ms,
                "must lie in (0, 200]",
            ));
        }
        if !(self.max_stop_time_s > 0.0 && self.max_stop_time_s <= MAX_STOP_TIME_S) {
            return Err(out(
                "max_stop_time_s".into(),
                self.max_stop_time_s,
                "must lie in (0, 2]",
            ));
        }
        for j in 0..N {
            for (name, v) in [
                ("velocity_limit_rad_s", self.velocity_limit_rad_s[j]),
                (
                    "acceleration_limit_rad_s2",
                    self.acceleration_limit_rad_s2[j],
                ),
                ("jerk_limit_rad_s3", self.jerk_limit_rad_s3[j]),
            ] {
                if !(v.is_finite() && v > 0.0) {
                    return Err(out(format!("{name}[{j}]"), v, "must be finite and > 0"));
                }
            }
        }
        self.validate_live()?;
        self.sim.validate()?;
        if self.backend == BackendKind::Ur {
            self.ur.validate(self.dt_s())?;
        }
        for j in 0..N {
            let (v, a, jk) = (
                self.velocity_limit_rad_s[j],
                self.acceleration_limit_rad_s2[j],
                self.jerk_limit_rad_s3[j],
            );
            let t = worst_case_stop_time_s(v, a, jk);
            if t > self.max_stop_time_s {
                return Err(DriverConfigError::StopTooLong {
                    joint: j,
                    stop_time_s: t,
                    max_stop_time_s: self.max_stop_time_s,
                    velocity: v,
                    acceleration: a,
                    jerk: jk,
                });
            }
        }
        Ok(())
    }

    /// Checks the live keys only.
    pub fn validate_live(&self) -> Result<(), DriverConfigError> {
        for j in 0..N {
            for (name, v) in [
                ("kp", self.kp[j]),
                ("ki", self.ki[j]),
                ("kd", self.kd[j]),
                ("integral_limit_rad", self.integral_limit_rad[j]),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    return Err(DriverConfigError::OutOfRange {
                        key: format!("{name}[{j}]"),
                        value: v,
                        allowed: "must be finite and >= 0",
                    });
                }
            }
        }
        if !(self.pause_error_rad.is_finite() && self.pause_error_rad > 0.0) {
            return Err(DriverConfigError::OutOfRange {
                key: "pause_error_rad".into(),
                value: self.pause_error_rad,
                allowed: "must be finite and > 0",
            });
        }
        if !(self.speed_scale.is_finite() && self.speed_scale > 0.0 && self.speed_scale <= 1.0) {
            return Err(DriverConfigError::OutOfRange {
                key: "speed_scale".into(),
                value: self.speed_scale,
                allowed: "must lie in (0, 1]",
            });
        }
        Ok(())
    }

    /// Copies the live keys of `other` into `self` (after checking them); structural keys
    /// stay as they are.
    pub fn apply_live(&mut self, other: &DriverConfig) -> Result<(), DriverConfigError> {
        other.validate_live()?;
        self.kp = other.kp;
        self.ki = other.ki;
        self.kd = other.kd;
        self.integral_limit_rad = other.integral_limit_rad;
        self.pause_error_rad = other.pause_error_rad;
        self.speed_scale = other.speed_scale;
        Ok(())
    }
}

impl UrConfig {
    /// Checks every key for a driver of period `dt_s`.
    ///
    /// # Errors
    /// [`DriverConfigError::Ur`] naming the first bad key.
    pub fn validate(&self, dt_s: f64) -> Result<(), DriverConfigError> {
        fn bad(
            key: &'static str,
            value: impl ToString,
            allowed: impl Into<String>,
        ) -> DriverConfigError {
            DriverConfigError::Ur {
                key,
                value: value.to_string(),
                allowed: allowed.into(),
            }
        }
        let host = self.host.trim();
        if host.is_empty() {
            return Err(bad(
                "host",
                "\"\"",
                "the robot's address is needed with driver.backend = \"ur\"",
            ));
        }
        if host.chars().any(|c| c.is_whitespace() || c == '"') {
            return Err(bad(
                "host",
                format!("{:?}", self.host),
                "must be an IP address or a host name",
            ));
        }
        if self
            .reverse_host
            .chars()
            .any(|c| c.is_whitespace() || c == '"')
        {
            return Err(bad(
                "reverse_host",
                format!("{:?}", self.reverse_host),
                "must be empty, an IP address or a host name",
            ));
        }
        let ports = [
            ("rtde_port", self.rtde_port),
            ("primary_port", self.primary_port),
            ("dashboard_port", self.dashboard_port),
            ("reverse_port", self.reverse_port),
        ];
        for (i, (key, port)) in ports.iter().enumerate() {
            if *port == 0 {
                return Err(bad(key, port, "must lie in [1, 65535]"));
            }
            if let Some((other, _)) = ports[..i].iter().find(|(_, p)| p == port) {
                return Err(bad(key, port, format!("is also driver.ur.{other}")));
            }
        }
        let min_ms = (2.0 * dt_s * 1000.0).ceil() as u32;
        if self.command_timeout_ms < min_ms || self.command_timeout_ms > MAX_UR_COMMAND_TIMEOUT_MS {
            return Err(bad(
                "command_timeout_ms",
                self.command_timeout_ms,
                format!(
                    "must lie in [{min_ms}, {MAX_UR_COMMAND_TIMEOUT_MS}] (at least two driver periods, \
                     at most 200 ms of motion on one command)"
                ),
            ));
        }
        if !(100..=60_000).contains(&self.connect_timeout_ms) {
            return Err(bad(
                "connect_timeout_ms",
                self.connect_timeout_ms,
                "must lie in [100, 60000]",
            ));
        }
        Ok(())
    }
}
