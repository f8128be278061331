//! `DriverCore::step` (attractive PID + limits + rsruckig velocity interface) on the
//! default UR10e task, beside the official Ruckig's per-cycle velocity-interface update
//! (C++ through the `ruckig` crate) as the baseline, in the same run.
//!
//! Besides criterion's estimate, a manual loop times 10⁵ single steps of each and prints
//! the median, p99 and max (DESIGN budget for the core step: median ≤ 10 µs, max ≤ 100 µs).

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use dapf_driver::{
    ApfTerms, DriverConfig, DriverCore, DriverInput, DriverOutput, Task, TaskConfig,
};

const STEPS: usize = 100_000;

/// The core tracking the task on an ideal robot (measurement = last command).
struct CoreRig {
    task: Task,
    core: DriverCore,
    input: DriverInput,
    out: DriverOutput,
    dt_ns: u64,
}

impl CoreRig {
    fn new() -> Self {
        let cfg = DriverConfig::default();
        let model = dapf_kinematics::builtin("ur10e").unwrap();
        let tc = TaskConfig::default();
        let task = Task::new(&model, &tc, &cfg).unwrap();
        let core = DriverCore::new(&cfg, &task, tc.home).unwrap();
        let input = DriverInput {
            t_ns: 0,
            measured_q: tc.home,
            measured_dq: [0.0; 6],
            apf: None,
            robot_hold: None,
        };
        Self {
            task,
            core,
            input,
            out: DriverOutput::default(),
            dt_ns: (1e9 / cfg.rate_hz) as u64,
        }
    }

    fn step(&mut self) {
        let t = self.input.t_ns;
        // A mild, time-varying repulsion and limits, as the APF would send.
        let phase = t as f64 * 1e-9;
        self.input.apf = Some(ApfTerms {
            stamp_ns: t,
            q_dot_rep: [0.05 * phase.sin(), 0.0, -0.03 * phase.cos(), 0.0, 0.0, 0.0],
            q_dot_min: [-2.0; 6],
            q_dot_max: [2.0; 6],
        });
        self.core.step(&self.task, &self.input, &mut self.out);
        self.input.measured_q = self.out.q_cmd;
        self.input.measured_dq = self.out.dq_cmd;
        self.input.t_ns += self.dt_ns;
    }
}

/// The official Ruckig, velocity interface, a new target velocity every cycle.
struct OfficialRig {
    otg: ruckig::Ruckig,
    input: ruckig::InputParameter,
    output: ruckig::OutputParameter,
    k: u64,
}

impl OfficialRig {
    fn new() -> Self {
        let cfg = DriverConfig::default();
        let mut input = ruckig::InputParameter::new(6);
        input.control_interface = ruckig::ControlInterface::Velocity;
        input.synchronization = ruckig::Synchronization::None;
        input.max_velocity = cfg.velocity_limit_rad_s.to_vec();
        input.max_acceleration = cfg.acceleration_limit_rad_s2.to_vec();
        input.max_jerk = cfg.jerk_limit_rad_s3.to_vec();
        Self {
            otg: ruckig::Ruckig::new_direct(6, cfg.dt_s()),
            input,
            output: ruckig::OutputParameter::new_direct(6),
            k: 0,
        }
    }

    fn step(&mut self) {
        let phase = self.k as f64 * 0.002;
        for j in 0..6 {
            self.input.target_velocity[j] = (phase + j as f64).sin();
        }
        black_box(self.otg.update(&mut self.input, &mut self.output));
        self.output.pass_to_input(&mut self.input);
        self.k += 1;
    }
}

fn percentiles(mut ns: Vec<u64>) -> (f64, f64, f64) {
    ns.sort_unstable();
    let at = |q: f64| ns[((ns.len() - 1) as f64 * q) as usize] as f64 / 1e3;
    (at(0.5), at(0.99), *ns.last().unwrap() as f64 / 1e3)
}

fn manual(name: &str, mut step: impl FnMut()) {
    for _ in 0..1000 {
        step();
    }
    let mut ns = Vec::with_capacity(STEPS);
    for _ in 0..STEPS {
        let t0 = Instant::now();
        step();
        ns.push(t0.elapsed().as_nanos() as u64);
    }
    let (median, p99, max) = percentiles(ns);
    println!("{name}: {STEPS} steps, median {median:.2} µs, p99 {p99:.2} µs, max {max:.2} µs");
}

fn bench(c: &mut Criterion) {
    let mut core = CoreRig::new();
    let mut official = OfficialRig::new();
    manual("driver_core_step", || core.step());
    manual("official_ruckig_velocity_update (baseline)", || {
        official.step()
    });
    let mut g = c.benchmark_group("driver_step");
    g.bench_function("driver_core_step", |b| b.iter(|| core.step()));
    g.bench_function("official_ruckig_velocity_update", |b| {
        b.iter(|| official.step())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
