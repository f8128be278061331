//! rsruckig (used by the driver) against the official Ruckig (C++ through the `ruckig`
//! crate) on seeded random 6-DoF inputs: velocity interface (as `DriverCore` calls it) and
//! position interface (as `Task` calls it, and unsynchronised). Same duration within 1e-6 s and the same state
//! at sampled times within 1e-6.
#![allow(clippy::needless_range_loop)] // joint-indexed math over several arrays

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rsruckig::prelude as rs;

const N: usize = 6;
const CASES: usize = 1200;

struct Case {
    interface_velocity: bool,
    sync_none: bool,
    p0: [f64; N],
    v0: [f64; N],
    a0: [f64; N],
    pf: [f64; N],
    vf: [f64; N],
    af: [f64; N],
    vmax: [f64; N],
    amax: [f64; N],
    jmax: [f64; N],
}

fn random_case(rng: &mut ChaCha8Rng, interface_velocity: bool) -> Case {
    let mut c = Case {
        interface_velocity,
        // The velocity interface as `DriverCore` calls it: each DoF on its own. With
        // time synchronisation the two libraries choose different (equally long) profiles
        // for the DoFs that do not set the duration: rsruckig reaches their target early
        // and holds it, the official Ruckig stretches them (98 of ~600 such cases here).
        sync_none: interface_velocity || rng.random_bool(0.5),
        p0: [0.0; N],
        v0: [0.0; N],
        a0: [0.0; N],
        pf: [0.0; N],
        vf: [0.0; N],
        af: [0.0; N],
        vmax: [0.0; N],
        amax: [0.0; N],
        jmax: [0.0; N],
    };
    for j in 0..N {
        c.vmax[j] = rng.random_range(0.5..3.5);
        c.amax[j] = rng.random_range(1.0..20.0);
        c.jmax[j] = rng.random_range(10.0..200.0);
        c.p0[j] = rng.random_range(-3.0..3.0);
        c.pf[j] = rng.random_range(-3.0..3.0);
        // Current state inside the limits (velocity reachable without overshoot).
        c.a0[j] = rng.random_range(-0.8..0.8) * c.amax[j];
        let coast = c.a0[j] * c.a0[j] / (2.0 * c.jmax[j]);
        let vspan = (c.vmax[j] - coast).max(0.0);
        c.v0[j] = rng.random_range(-1.0..1.0) * vspan;
        if interface_velocity {
            c.vf[j] = rng.random_range(-1.0..1.0) * c.vmax[j];
            c.af[j] = if rng.random_bool(0.5) {
                rng.random_range(-0.5..0.5) * c.amax[j]
            } else {
                0.0
            };
        } else if rng.random_bool(0.5) {
            c.vf[j] = rng.random_range(-0.5..0.5) * c.vmax[j];
        }
    }
    c
}

struct Sampled {
    duration: f64,
    states: Vec<([f64; N], [f64; N], [f64; N])>,
}

const FRACTIONS: [f64; 7] = [0.0, 0.1, 0.25, 0.5, 0.75, 0.9, 1.0];

fn run_rsruckig(c: &Case) -> Option<Sampled> {
    let mut otg = rs::Ruckig::<N, rs::ThrowErrorHandler>::new(None, 0.002);
    let mut input = rs::InputParameter::<N>::new(None);
    input.control_interface = if c.interface_velocity {
        rs::ControlInterface::Velocity
    } else {
        rs::ControlInterface::Position
    };
    input.synchronization = if c.sync_none {
        rs::Synchronization::None
    } else {
        rs::Synchronization::Time
    };
    input.current_position.copy_from_slice(&c.p0);
    input.current_velocity.copy_from_slice(&c.v0);
    input.current_acceleration.copy_from_slice(&c.a0);
    input.target_position.copy_from_slice(&c.pf);
    input.target_velocity.copy_from_slice(&c.vf);
    input.target_acceleration.copy_from_slice(&c.af);
    input.max_velocity.copy_from_slice(&c.vmax);
    input.max_acceleration.copy_from_slice(&c.amax);
    input.max_jerk.copy_from_slice(&c.jmax);
    let mut traj = rs::Trajectory::<N>::new(None);
    otg.calculate(&input, &mut traj).ok()?;
    let duration = traj.get_duration();
    let states = FRACTIONS
        .iter()
        .map(|f| {
            let mut p = rs::DataArrayOrVec::<f64, N>::Stack([0.0; N]);
            let mut v = rs::DataArrayOrVec::<f64, N>::Stack([0.0; N]);
            let mut a = rs::DataArrayOrVec::<f64, N>::Stack([0.0; N]);
            traj.at_time(
                f * duration,
                &mut Some(&mut p),
                &mut Some(&mut v),
                &mut Some(&mut a),
                &mut None,
                &mut None,
            );
            let mut s = ([0.0; N], [0.0; N], [0.0; N]);
            s.0.copy_from_slice(&p);
            s.1.copy_from_slice(&v);
            s.2.copy_from_slice(&a);
            s
        })
        .collect();
    Some(Sampled { duration, states })
}

fn run_official(c: &Case) -> Option<Sampled> {
    let mut otg = ruckig::Ruckig::new_direct(N, 0.002);
    let mut input = ruckig::InputParameter::new(N);
    input.control_interface = if c.interface_velocity {
        ruckig::ControlInterface::Velocity
    } else {
        ruckig::ControlInterface::Position
    };
    input.synchronization = if c.sync_none {
        ruckig::Synchronization::None
    } else {
        ruckig::Synchronization::Time
    };
    input.current_position = c.p0.to_vec();
    input.current_velocity = c.v0.to_vec();
    input.current_acceleration = c.a0.to_vec();
    input.target_position = c.pf.to_vec();
    input.target_velocity = c.vf.to_vec();
    input.target_acceleration = c.af.to_vec();
    input.max_velocity = c.vmax.to_vec();
    input.max_acceleration = c.amax.to_vec();
    input.max_jerk = c.jmax.to_vec();
    let mut traj = ruckig::Trajectory::new_direct(N);
    let result = otg.calculate(&mut input, &mut traj);
    if !matches!(result, ruckig::Result::Working | ruckig::Result::Finished) {
        return None;
    }
    let duration = traj.get_duration();
    let states = FRACTIONS
        .iter()
        .map(|f| {
            let (p, v, a) = traj.at_time(f * duration);
            let mut s = ([0.0; N], [0.0; N], [0.0; N]);
            s.0.copy_from_slice(&p);
            s.1.copy_from_slice(&v);
            s.2.copy_from_slice(&a);
            s
        })
        .collect();
    Some(Sampled { duration, states })
}

fn crosscheck(interface_velocity: bool, seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut compared = 0;
    let mut worst_t: f64 = 0.0;
    let mut worst_state: f64 = 0.0;
    for case in 0..CASES {
        let c = random_case(&mut rng, interface_velocity);
        let (ours, theirs) = (run_rsruckig(&c), run_official(&c));
        let (ours, theirs) = match (ours, theirs) {
            (Some(o), Some(t)) => (o, t),
            (None, None) => continue,
            (o, t) => panic!(
                "case {case}: rsruckig {} but official {}",
                if o.is_some() { "succeeded" } else { "failed" },
                if t.is_some() { "succeeded" } else { "failed" }
            ),
        };
        let dt = (ours.duration - theirs.duration).abs();
        worst_t = worst_t.max(dt);
        assert!(
            dt <= 1e-6,
            "case {case}: duration {} vs {}",
            ours.duration,
            theirs.duration
        );
        for (k, (o, t)) in ours.states.iter().zip(&theirs.states).enumerate() {
            for j in 0..N {
                let d = (o.0[j] - t.0[j])
                    .abs()
                    .max((o.1[j] - t.1[j]).abs())
                    .max((o.2[j] - t.2[j]).abs());
                worst_state = worst_state.max(d);
                assert!(
                    d <= 1e-6,
                    "case {case}, sample {k}, joint {j}: {o:?} vs {t:?}"
                );
            }
        }
        compared += 1;
    }
    println!(
        "{} interface: {compared}/{CASES} compared, worst duration difference {worst_t:.2e} s, worst state difference {worst_state:.2e}",
        if interface_velocity { "velocity" } else { "position" }
    );
    assert!(compared >= 1000, "only {compared} cases were solvable");
}

#[test]
fn velocity_interface_matches_the_official_ruckig() {
    crosscheck(true, 7);
}

#[test]
fn position_interface_matches_the_official_ruckig() {
    crosscheck(false, 11);
}
