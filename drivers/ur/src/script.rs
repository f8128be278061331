//! dapf's control script: a minimal URScript program, speedj only, that connects back to
//! the driver (the reverse interface, [`crate::reverse`]) and follows its joint
//! velocities, stopping the arm when a command does not arrive in time.
//!
//! The script is sent to the controller's primary port (30001) when
//! `driver.ur.upload_script` is on (headless; an e-Series arm must be in Remote Control),
//! or run from a program on the robot (`dapf ur script` prints it). Its parameters are the
//! constants at the top of its function; [`ScriptParams::parse`] reads them back (what
//! `dapf ur sim` does with a script it is sent).

use std::fmt::Write as _;

/// The name of the script's socket.
pub const SOCKET_NAME: &str = "dapf_reverse";
/// The line that marks a dapf control script.
pub const MARKER: &str = "def dapf_control():";

/// The script's constants.
#[derive(Clone, Debug, PartialEq)]
pub struct ScriptParams {
    /// Where the driver listens (the address the robot connects to).
    pub host: String,
    /// Its port.
    pub port: u16,
    /// The joint acceleration of `speedj`, rad/s² (the driver's largest acceleration
    /// limit: its commands never ask for more).
    pub accel_rad_s2: f64,
    /// The joint deceleration of the script's own `stopj` (deadman, end), rad/s².
    pub stop_accel_rad_s2: f64,
    /// How long the script waits for the first command, s.
    pub first_timeout_s: f64,
}

/// Why a text is not a dapf control script.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub enum ScriptError {
    /// The text has no `def dapf_control():`.
    #[error("not a dapf control script (no `{MARKER}`)")]
    NotDapf,
    /// A constant is missing or does not parse.
    #[error("dapf control script: constant {0} is missing or not valid")]
    Constant(&'static str),
}

impl ScriptParams {
    /// The URScript program.
    #[must_use]
    pub fn render(&self) -> String {
        let mut s = String::new();
        let _ = write!(
            s,
            "\
# dapf control script (dapf {version}): joint velocities from the dapf driver, speedj only.
# The driver at DAPF_HOST:DAPF_PORT sends commands of 8 big-endian int32:
#   [0] how long to wait for the next command, ms; [1..6] joint velocities x 1000000 (rad/s);
#   [7] mode: 2 follow the velocities, 0 hold still, -2 stop and end.
# No command within the wait: stopj and end (the deadman).
{MARKER}
  DAPF_HOST = \"{host}\"
  DAPF_PORT = {port}
  DAPF_ACCEL = {accel:?}
  DAPF_STOP_ACCEL = {stop:?}
  DAPF_FIRST_TIMEOUT = {first:?}
  textmsg(\"dapf: connecting to \", DAPF_HOST)
  if not socket_open(DAPF_HOST, DAPF_PORT, \"{SOCKET_NAME}\"):
    popup(\"dapf: cannot reach the driver\", error=True, blocking=False)
    halt
  end
  wait_s = DAPF_FIRST_TIMEOUT
  running = True
  while running:
    msg = socket_read_binary_integer(8, \"{SOCKET_NAME}\", wait_s)
    if msg[0] != 8:
      textmsg(\"dapf: no command in time, stopping\")
      stopj(DAPF_STOP_ACCEL)
      running = False
    else:
      wait_s = msg[1] / 1000.0
      mode = msg[8]
      if mode == 2:
        speedj([msg[2] / 1000000.0, msg[3] / 1000000.0, msg[4] / 1000000.0, msg[5] / 1000000.0, msg[6] / 1000000.0, msg[7] / 1000000.0], DAPF_ACCEL, get_steptime())
      elif mode == 0:
        speedj([0.0, 0.0, 0.0, 0.0, 0.0, 0.0], DAPF_ACCEL, get_steptime())
      else:
        stopj(DAPF_STOP_ACCEL)
        running = False
      end
    end
  end
  socket_close(\"{SOCKET_NAME}\")
  textmsg(\"dapf: control script ended\")
end
dapf_control()
",
            version = env!("CARGO_PKG_VERSION"),
            host = self.host,
            port = self.port,
            accel = self.accel_rad_s2,
            stop = self.stop_accel_rad_s2,
            first = self.first_timeout_s,
        );
        s
    }

    /// Reads the constants of a dapf control script.
    ///
    /// # Errors
    /// [`ScriptError`].
    pub fn parse(script: &str) -> Result<ScriptParams, ScriptError> {
        if !script.lines().any(|l| l.trim() == MARKER) {
            return Err(ScriptError::NotDapf);
        }
        let constant = |name: &'static str| -> Result<&str, ScriptError> {
            script
                .lines()
                .filter_map(|l| l.trim().strip_prefix(name))
                .filter_map(|rest| rest.trim_start().strip_prefix('='))
                .map(str::trim)
                .next()
                .ok_or(ScriptError::Constant(name))
        };
        let number = |name: &'static str| -> Result<f64, ScriptError> {
            constant(name)?
                .parse::<f64>()
                .ok()
                .filter(|v| v.is_finite() && *v > 0.0)
                .ok_or(ScriptError::Constant(name))
        };
        let host = constant("DAPF_HOST")?
            .strip_prefix('"')
            .and_then(|h| h.strip_suffix('"'))
            .filter(|h| !h.is_empty())
            .ok_or(ScriptError::Constant("DAPF_HOST"))?
            .to_owned();
        let port = constant("DAPF_PORT")?
            .parse::<u16>()
            .ok()
            .filter(|p| *p != 0)
            .ok_or(ScriptError::Constant("DAPF_PORT"))?;
        Ok(ScriptParams {
            host,
            port,
            accel_rad_s2: number("DAPF_ACCEL")?,
            stop_accel_rad_s2: number("DAPF_STOP_ACCEL")?,
            first_timeout_s: number("DAPF_FIRST_TIMEOUT")?,
        })
    }
}
