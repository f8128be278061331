//! What the tests and the bench of `dapf-ur` share: a simulated controller and a `ur`
//! driver configuration that reaches it, on loopback ports of their own.

use dapf_driver::{BackendKind, DriverConfig};
use dapf_ur::{SimOptions, UrSim};

/// A simulator on ports `base` (RTDE), `base + 1` (dashboard), `base + 2` (primary), with
/// `unlock_delay_s`, and a validated `[driver]` with `backend = "ur"` reaching it, its
/// reverse port `base + 3`.
pub fn loopback(base: u16, unlock_delay_s: f64) -> (UrSim, DriverConfig) {
    let sim = UrSim::start(SimOptions {
        rtde_port: base,
        dashboard_port: base + 1,
        primary_port: base + 2,
        unlock_delay_s,
        ..SimOptions::default()
    })
    .expect("the simulator starts");
    let mut cfg = DriverConfig {
        backend: BackendKind::Ur,
        ..DriverConfig::default()
    };
    cfg.ur.host = "127.0.0.1".into();
    cfg.ur.rtde_port = base;
    cfg.ur.dashboard_port = base + 1;
    cfg.ur.primary_port = base + 2;
    cfg.ur.reverse_port = base + 3;
    cfg.validate().expect("a valid [driver]");
    (sim, cfg)
}
