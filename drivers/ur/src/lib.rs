//! Universal Robots e-Series arms for dapf.
//!
//! - [`rtde`]: the RTDE protocol (state, port 30004), pure encode/decode.
//! - [`reverse`]: the reverse interface's commands (joint velocities to the control
//!   script), pure encode/decode.
//! - [`script`]: dapf's URScript control script (speedj only, with its deadman).
//! - [`state`]: robot, safety and program modes, and what they mean for the driver.
//! - [`client`]: a blocking RTDE client.
//! - [`backend`]: [`UrBackend`], the `ur` hardware backend of the driver.
//! - [`sim`]: [`UrSim`], a simulated UR controller (`dapf ur sim`).
//!
//! docs/ur.md describes how to run dapf on a real arm and against the simulator.

#![warn(missing_docs)]

pub mod backend;
pub mod client;
pub mod reverse;
pub mod rtde;
pub mod script;
pub mod sim;
pub mod state;

pub use backend::{UrBackend, UrState};
pub use sim::{SimOptions, UrSim};
