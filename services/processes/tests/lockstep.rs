//! The process shells over iceoryx2 are the lockstep runner: the four stage shells, built
//! by the constructors their `main`s use, each on its own iceoryx2 node, exchanging every
//! joint state, command and frame through real shared-memory services, driven on a
//! simulated clock in the runner's cycle order, give exactly the runner's trace
//! (`dapf-scenario`, which binds the same `dapf-pipeline` cycles to memory). An edit to a
//! shell — a conversion, a precondition, an order — or to the runner's binding breaks the
//! equality.
//!
//! Also here, on the same short run: the runner is deterministic, and its perception delay
//! holds each obstacle frame back by whole camera frames.

use dapf_apf::ControllerKind;
use dapf_config::Config;
use dapf_pipeline::period_ns;
use dapf_processes::apf::ApfProcess;
use dapf_processes::camera::CameraProcess;
use dapf_processes::driver::DriverProcess;
use dapf_processes::segmentation::SegmentationProcess;
use dapf_runtime::{Runtime, RuntimeOptions, Stage};
use dapf_scenario::{Options, RunSpec, Runner, Scenarios, StageConfigs, START_NS};
use serde::Serialize;

fn root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// A short `holding` run whose sphere reaches the arm within its 3 s, with obstacle frames
/// `delay` camera frames late.
fn short_holding(controller: ControllerKind, resize: Option<(u32, u32)>, delay: u32) -> RunSpec {
    let mut base = StageConfigs::load(&root().join("config/default.toml")).unwrap();
    base.scenario.perception_delay_frames = delay;
    if let Some((w, h)) = resize {
        // Another frame size: the intrinsics scaled with it.
        let s = f64::from(w) / f64::from(base.camera.width);
        let c = &mut base.camera;
        (c.width, c.height) = (w, h);
        (c.fx, c.fy, c.cx, c.cy) = (c.fx * s, c.fy * s, c.cx * s, c.cy * s);
    }
    let options = Options {
        controller,
        seed: 3,
        cycles: 1,
    };
    let mut spec = Scenarios::new(&base, options)
        .unwrap()
        .runs("holding")
        .unwrap()[0]
        .clone();
    let op = &mut spec.stages.camera.operator;
    op.start_s = 0.2;
    for w in &mut op.path {
        w.t_s *= 0.4;
    }
    spec.duration_s = 3.0;
    spec
}

fn table<T: Serialize>(section: &T) -> toml::Table {
    toml::Table::try_from(section).unwrap()
}

/// The configuration file the supervisor would hand the processes for `spec`.
fn config_of(spec: &RunSpec) -> Config {
    let mut config = Config::load(&root().join("config/default.toml"), &[]).unwrap();
    let s = &spec.stages;
    for (name, section) in [
        ("robot", table(&s.robot)),
        ("camera", table(&s.camera)),
        ("segmentation", table(&s.segmentation)),
        ("apf", table(&s.apf)),
        ("driver", table(&s.driver)),
        ("task", table(&s.task)),
    ] {
        config.sections.insert(name.to_owned(), section);
    }
    config
}

fn runtime(name: &str, prefix: &str, config: &Config) -> Runtime {
    let mut options = RuntimeOptions::new(name);
    options.iceoryx2_prefix = prefix.to_owned();
    options.config = Some(config.clone());
    Runtime::new(options).unwrap()
}

/// Per driver cycle: (q, dq, dq_cmd, q_dot_rep), as the runner records them.
type Row = ([f64; 6], [f64; 6], [f64; 6], [f64; 6]);

/// Where the APF shell prepares its obstacle frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Frames {
    /// In the cycle ([`ApfProcess::inline`]).
    Inline,
    /// In its frame worker thread ([`ApfProcess::new`], what the process runs): each
    /// frame is waited for until the worker has handed it over, so that the next cycle
    /// takes it in, as the runner does.
    Worker,
}

/// The shells over iceoryx2 on the runner's schedule.
fn shells(spec: &RunSpec, prefix: &str, frames_at: Frames) -> Vec<Row> {
    let config = config_of(spec);
    let mut rt_driver = runtime("driver", prefix, &config);
    let mut rt_apf = runtime("apf", prefix, &config);
    let mut rt_camera = runtime("camera", prefix, &config);
    let mut rt_segmentation = runtime("segmentation", prefix, &config);
    let mut driver = DriverProcess::new(&rt_driver).unwrap();
    let mut apf = match frames_at {
        Frames::Inline => ApfProcess::inline(&rt_apf).unwrap(),
        Frames::Worker => ApfProcess::new(&rt_apf).unwrap(),
    };
    let mut obstacles = rt_apf
        .frame_reader::<u16>(dapf_ipc_types::services::SCENE_OBSTACLES)
        .unwrap();
    let mut handed_over = 0;
    let mut camera = CameraProcess::new(&rt_camera, "").unwrap();
    let mut segmentation = SegmentationProcess::new(&rt_segmentation, "").unwrap();

    let s = &spec.stages;
    let (drv, apf_period, cam) = (
        period_ns(s.driver.rate_hz),
        period_ns(s.apf.rate_hz),
        period_ns(s.camera.rate_hz),
    );
    let cycles = (spec.duration_s * 1e9 / drv as f64).round() as u64;
    let (mut next_apf, mut frames) = (START_NS, 0u64);
    let mut rows = Vec::new();
    // APF steps with something within ρ, and with nothing.
    let mut probes = [0usize; 2];
    for k in 0..cycles {
        let now = START_NS + k * drv;
        rt_driver.cycle_at(now, k, |c| driver.read(c)).unwrap();
        if now >= next_apf {
            next_apf += apf_period;
            rt_apf.cycle_at(now, k, |c| apf.step(c)).unwrap();
            probes[usize::from(probe_of(&rt_apf, &apf, s.apf.rho_m))] += 1;
        }
        rt_driver.cycle_at(now, k, |c| driver.control(c)).unwrap();
        let (state, out) = (driver.cycle().state(), driver.cycle().output());
        rows.push((
            state.q,
            state.dq,
            out.dq_cmd,
            apf.cycle().output().q_dot_rep,
        ));
        while START_NS + frames * cam <= now {
            let stamp = START_NS + frames * cam;
            rt_camera
                .cycle_at(stamp, frames, |c| camera.step(c))
                .unwrap();
            rt_segmentation
                .cycle_at(stamp, frames, |c| segmentation.step(c))
                .unwrap();
            frames += 1;
            obstacles.poll();
            let published = obstacles.latest().map(|(h, _)| h.header.seq);
            if frames_at == Frames::Worker && published.is_some() {
                let waited = std::time::Instant::now();
                while apf.frame_handled(0) != published {
                    assert!(
                        waited.elapsed().as_secs() < 10,
                        "the frame worker never handled frame {published:?}"
                    );
                    std::thread::sleep(std::time::Duration::from_micros(100));
                }
                handed_over += 1;
            }
        }
    }
    assert!(
        probes[0] > 0 && probes[1] > 0,
        "steps with something within ρ and with nothing: {probes:?}"
    );
    if frames_at == Frames::Worker {
        assert!(handed_over > 50, "{handed_over} frames handed over");
    }
    rows
}

/// Whether the APF's heartbeat says nothing is within ρ (the `NO_PROBE` bit, shown as "-"
/// by `dapf status`); when something is, its probe is the smallest control-point distance.
fn probe_of(rt: &Runtime, apf: &ApfProcess, rho: f64) -> bool {
    let h = rt.health();
    let d = apf
        .cycle()
        .output()
        .control_points()
        .iter()
        .map(|c| c.d_min)
        .fold(f64::INFINITY, f64::min);
    let none = h.warnings & dapf_ipc_types::warnings::NO_PROBE != 0;
    assert_eq!(none, d >= rho, "d = {d}, ρ = {rho}, {h:?}");
    if !none {
        assert_eq!(h.probe, d);
    }
    none
}

fn check(controller: ControllerKind, resize: Option<(u32, u32)>, prefix: &str) {
    check_frames(controller, resize, prefix, Frames::Inline);
}

fn check_frames(
    controller: ControllerKind,
    resize: Option<(u32, u32)>,
    prefix: &str,
    frames_at: Frames,
) {
    let spec = short_holding(controller, resize, 0);
    let trace = Runner::new(&spec).unwrap().run(|_| {}).unwrap();
    let prefix = format!("dapf-lockstep-{}-{prefix}-", std::process::id());
    let expected = shells(&spec, &prefix, frames_at);
    // Every shell and node is gone: the instance's management segment goes too, so the test
    // leaves nothing in /dev/shm.
    let iox = dapf_runtime::iceoryx2_config(&prefix).unwrap();
    assert!(
        dapf_runtime::remove_instance_segment(&iox),
        "{prefix}: segment left in use"
    );
    assert_eq!(trace.samples.len(), expected.len());
    let mut repelling = 0;
    for (i, (s, e)) in trace.samples.iter().zip(&expected).enumerate() {
        assert_eq!(
            (s.q, s.dq, s.dq_cmd, s.dq_rep),
            *e,
            "{controller:?} {resize:?}, cycle {i}"
        );
        repelling += usize::from(s.repelling);
    }
    // The comparison covers the obstacle's effect, not just the free hold.
    assert!(
        repelling > 100,
        "{controller:?}: only {repelling} repelling cycles"
    );
}

#[test]
fn the_shells_over_iceoryx2_give_the_runners_trace_dapf() {
    check(ControllerKind::Dapf, None, "dapf");
}

#[test]
fn the_shells_over_iceoryx2_give_the_runners_trace_dls() {
    check(ControllerKind::Dls, None, "dls");
}

/// The frame worker thread of the process (frames prepared off the control path and
/// swapped in) takes in the same frames as the cycle does inline, with the same result.
#[test]
fn the_frame_worker_gives_the_runners_trace() {
    check_frames(ControllerKind::Dapf, None, "worker", Frames::Worker);
}

/// A frame size other than 640 × 480 reaches every stage from the configuration alike, in
/// the processes and in the runner.
#[test]
fn another_frame_size_is_the_same_in_both_paths() {
    check(ControllerKind::Dapf, Some((320, 240)), "small");
}

#[test]
fn same_configuration_same_trace_but_step_times() {
    let spec = short_holding(ControllerKind::Dapf, None, 1);
    let a = Runner::new(&spec).unwrap().run(|_| {}).unwrap();
    let b = Runner::new(&spec).unwrap().run(|_| {}).unwrap();
    assert_eq!(a.meta, b.meta);
    assert_eq!(a.samples, b.samples);
    assert_eq!(a.apf_step_ns.len(), b.apf_step_ns.len());
    // One sample per driver cycle, on the driver's period.
    assert_eq!(a.samples.len(), 1500);
    assert!((a.samples[1].t_s - 0.002).abs() < 1e-12);
}

#[test]
fn the_perception_delay_holds_the_obstacle_back_by_whole_frames() {
    // The first repelling cycle comes later by the delay, within a camera period.
    let first = |delay| {
        let trace = Runner::new(&short_holding(ControllerKind::Dapf, None, delay))
            .unwrap()
            .run(|_| {})
            .unwrap();
        trace
            .samples
            .iter()
            .find(|s| s.repelling)
            .map(|s| s.t_s)
            .unwrap()
    };
    let (t0, t2) = (first(0), first(2));
    let frame_s = 1.0 / 30.0;
    assert!(
        (t2 - t0 - 2.0 * frame_s).abs() <= frame_s + 1e-9,
        "repulsion from {t0:.3} s without delay, {t2:.3} s with 2 frames"
    );
}
