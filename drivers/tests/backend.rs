//! Backend-generic conformance tests, run for every backend, and the simulated robot's
//! own dynamics.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

use dapf_driver::{
    BackendErrorKind, BackendOp, HardwareBackend, Lifecycle, MirrorBackend, RobotCommand,
    RobotState, Severity, SimBackend, SimConfig,
};

const Q0: [f64; 6] = [0.1, -1.2, 1.3, -0.4, 0.5, -0.6];
const DT: f64 = 0.002;
const DT_NS: u64 = 2_000_000;

fn conformance<B: HardwareBackend>(mut b: B) {
    let mut state = RobotState::default();
    let cmd = RobotCommand {
        q: Q0,
        ..RobotCommand::default()
    };
    // Lifecycle order is enforced.
    assert_eq!(b.lifecycle(), Lifecycle::Unconfigured);
    for err in [
        b.read(0, DT, &mut state).unwrap_err(),
        b.write(0, DT, &cmd).unwrap_err(),
        b.activate().unwrap_err(),
        b.deactivate().unwrap_err(),
    ] {
        assert_eq!(err.severity, Severity::Fatal);
        assert!(matches!(
            err.kind,
            BackendErrorKind::Lifecycle {
                state: Lifecycle::Unconfigured,
                ..
            }
        ));
    }
    b.configure().unwrap();
    assert_eq!(b.lifecycle(), Lifecycle::Inactive);
    assert!(b.configure().is_err());
    // Inactive: state can be read (the initial configuration, at rest); writes refused.
    b.read(0, 0.0, &mut state).unwrap();
    assert_eq!(state.q, Q0);
    assert_eq!(state.dq, [0.0; 6]);
    let err = b.write(0, DT, &cmd).unwrap_err();
    assert_eq!(
        err.kind,
        BackendErrorKind::Lifecycle {
            op: BackendOp::Write,
            state: Lifecycle::Inactive
        }
    );
    b.activate().unwrap();
    assert_eq!(b.lifecycle(), Lifecycle::Active);

    // Non-finite commands are rejected and change nothing.
    b.read(0, 0.0, &mut state).unwrap();
    let before = state;
    for (field, joint) in [("q", 2usize), ("dq", 0), ("ddq", 5)] {
        let mut bad = cmd;
        match field {
            "q" => bad.q[joint] = f64::NAN,
            "dq" => bad.dq[joint] = f64::INFINITY,
            _ => bad.ddq[joint] = f64::NEG_INFINITY,
        }
        let err = b.write(0, DT, &bad).unwrap_err();
        assert_eq!(err.severity, Severity::Deactivate);
        match err.kind {
            BackendErrorKind::NonFiniteCommand {
                field: f, joint: j, ..
            } => {
                assert_eq!((f, j), (field, joint));
            }
            other => panic!("{other}"),
        }
    }
    assert!(b.write(0, f64::NAN, &cmd).is_err());
    b.read(0, 0.0, &mut state).unwrap();
    assert_eq!(state, before, "a rejected command changes nothing");

    // Read after write is consistent: a stream of commands moving at v (positions the
    // integral of v) ends with the state moving at v, advancing v·dt per cycle, close
    // behind the command.
    let v = [0.2, -0.1, 0.3, 0.0, -0.25, 0.05];
    let mut c = RobotCommand {
        q: Q0,
        dq: v,
        ddq: [0.0; 6],
    };
    let mut t = 0;
    let mut last = state;
    for _ in 0..500 {
        t += DT_NS;
        b.read(t, DT, &mut state).unwrap();
        last = state;
        for j in 0..6 {
            c.q[j] += v[j] * DT;
        }
        b.write(t, DT, &c).unwrap();
    }
    t += DT_NS;
    b.read(t, DT, &mut state).unwrap();
    for j in 0..6 {
        assert!(
            (state.dq[j] - v[j]).abs() < 1e-6,
            "joint {j}: {} vs {}",
            state.dq[j],
            v[j]
        );
        assert!((state.q[j] - last.q[j] - v[j] * DT).abs() < 1e-8);
        assert!((state.q[j] - c.q[j]).abs() <= v[j].abs() * 0.1 + 1e-9);
    }

    // Deactivate: writes refused, the robot holds still; reactivation works.
    b.deactivate().unwrap();
    assert!(b.write(t, DT, &c).is_err());
    b.read(t + DT_NS, DT, &mut state).unwrap();
    assert_eq!(state.dq, [0.0; 6]);
    let held = state.q;
    b.read(t + 2 * DT_NS, DT, &mut state).unwrap();
    assert_eq!(state.q, held);
    b.activate().unwrap();
    // on_error returns to Unconfigured from any state.
    b.on_error().unwrap();
    assert_eq!(b.lifecycle(), Lifecycle::Unconfigured);
    assert!(b.read(0, DT, &mut state).is_err());
    b.configure().unwrap();
    b.read(0, 0.0, &mut state).unwrap();
    assert_eq!(state.q, Q0, "reconfigured at the initial configuration");
}

#[test]
fn mirror_backend_conforms() {
    conformance(MirrorBackend::new(Q0));
}

#[test]
fn sim_backend_conforms() {
    conformance(SimBackend::new(&SimConfig::default(), Q0).unwrap());
    conformance(
        SimBackend::new(
            &SimConfig {
                tau_s: 0.0,
                latency_cycles: 0,
            },
            Q0,
        )
        .unwrap(),
    );
    conformance(
        SimBackend::new(
            &SimConfig {
                tau_s: 0.02,
                latency_cycles: 16,
            },
            Q0,
        )
        .unwrap(),
    );
}

#[test]
fn sim_config_is_validated() {
    assert_eq!(
        SimBackend::new(
            &SimConfig {
                tau_s: -1.0,
                latency_cycles: 0
            },
            Q0
        )
        .unwrap_err()
        .to_string(),
        "driver.sim.tau_s = -1: must be finite and >= 0"
    );
    assert!(SimBackend::new(
        &SimConfig {
            tau_s: 0.0,
            latency_cycles: 17
        },
        Q0
    )
    .is_err());
}

/// The simulated velocity follows a step command after `latency_cycles` with the
/// first-order lag: v(t) = u·(1 − exp(−t/τ)); the run is deterministic.
#[test]
fn sim_backend_delays_and_lags_the_velocity() {
    let cfg = SimConfig {
        tau_s: 0.01,
        latency_cycles: 3,
    };
    let run = || {
        let mut b = SimBackend::new(&cfg, Q0).unwrap();
        b.configure().unwrap();
        b.activate().unwrap();
        let mut state = RobotState::default();
        let cmd = RobotCommand {
            q: Q0,
            dq: [1.0; 6],
            ddq: [0.0; 6],
        };
        let mut trace = Vec::new();
        for k in 0..20u64 {
            b.read(k * DT_NS, DT, &mut state).unwrap();
            trace.push(state);
            b.write(k * DT_NS, DT, &cmd).unwrap();
        }
        trace
    };
    let trace = run();
    // Write k acts from read k + 1 + latency: reads 0..=3 still see no motion.
    for s in &trace[..4] {
        assert_eq!(s.dq, [0.0; 6]);
        assert_eq!(s.q, Q0);
    }
    for (k, s) in trace.iter().enumerate().skip(4) {
        let t = (k - 3) as f64 * DT;
        let v = 1.0 - (-t / cfg.tau_s).exp();
        let q = Q0[0] + t - cfg.tau_s * (1.0 - (-t / cfg.tau_s).exp());
        assert!((s.dq[0] - v).abs() < 1e-12, "read {k}: {} vs {v}", s.dq[0]);
        assert!((s.q[0] - q).abs() < 1e-12);
    }
    assert_eq!(trace, run(), "deterministic");
}
