//! One default 640×480 frame (static scene + robot + person + noise and quantisation)
//! beside two baselines: the same frame without the robot and without noise, and the
//! frame's ray casting as it was before the static scene became the renderer's backdrop
//! (every object, static ones included, cast per frame; no noise). docs/benchmarks.md
//! budget: 25 % of one core at 30 Hz, i.e. 8.3 ms per frame.
//!
//! Criterion gives robust medians; a second pass times 300 single frames of each kind and
//! prints median and max (criterion reports no maximum).

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use dapf_camera::{CameraConfig, FrameOut, NoiseConfig, Operator, SimCamera};
use dapf_scene::{RenderConfig, RenderTarget, Renderer, RobotBody, SceneObject};

/// A working pose over the table, the arm in full view.
const Q: [f64; 6] = [-0.6, -1.2, 1.5, -1.9, -1.57, 0.0];
/// Scenario time when the default operator stands beside the place area.
const T_STANDING_S: f64 = 7.0;

struct Buffers {
    depth: Vec<u16>,
    color: Vec<u8>,
}

impl Buffers {
    fn new(cfg: &CameraConfig) -> Self {
        Self {
            depth: vec![0; cfg.pixels()],
            color: vec![0; 3 * cfg.pixels()],
        }
    }

    fn out(&mut self) -> FrameOut<'_> {
        FrameOut::new(&mut self.depth, &mut self.color)
    }
}

fn report(name: &str, mut f: impl FnMut()) {
    let mut times: Vec<Duration> = (0..300)
        .map(|_| {
            let t = Instant::now();
            f();
            t.elapsed()
        })
        .collect();
    times.sort();
    println!(
        "{name:<40} 300 frames: median {:>7.3} ms, max {:>7.3} ms",
        times[150].as_secs_f64() * 1e3,
        times[299].as_secs_f64() * 1e3
    );
}

fn bench(c: &mut Criterion) {
    let model = dapf_kinematics::builtin("ur10e").unwrap();
    let body = dapf_kinematics::BodyModel::builtin("ur10e", &model).unwrap();
    let full_cfg = CameraConfig::default();
    let mut full = SimCamera::new(&full_cfg, &model, &body).unwrap();
    let base_cfg = CameraConfig {
        noise: NoiseConfig::off(),
        ..CameraConfig::default()
    };
    let mut base = SimCamera::new(&base_cfg, &model, &body).unwrap();
    let mut buf = Buffers::new(&full_cfg);
    let _ = full.step(T_STANDING_S, Some(&Q), buf.out()).unwrap();
    let valid = buf.depth.iter().filter(|&&d| d != 0).count();
    println!(
        "default scene at t = {T_STANDING_S} s: {valid} of {} pixels valid",
        full_cfg.pixels()
    );

    // Every object of the frame, static ones included, cast per frame: the renderer
    // without a backdrop.
    let mut all: Vec<SceneObject> = full_cfg.objects.iter().map(|o| o.scene_object()).collect();
    let mut robot = RobotBody::new(&model, &body, 0.0, full_cfg.robot.color_bgr).unwrap();
    all.extend_from_slice(robot.update(&Q));
    all.extend_from_slice(
        Operator::new(&full_cfg.operator)
            .unwrap()
            .shapes_at(T_STANDING_S),
    );
    let render = RenderConfig {
        max_range_m: full_cfg.max_range_m,
        ..RenderConfig::default()
    };
    let mut every = Renderer::with_config(&full_cfg.camera().unwrap(), render).unwrap();
    let mut cast_all = |buf: &mut Buffers| {
        every
            .render(
                black_box(&all),
                RenderTarget {
                    depth: &mut buf.depth,
                    color: Some(&mut buf.color),
                    labels: None,
                },
            )
            .unwrap()
    };

    let mut g = c.benchmark_group("camera_640x480");
    g.bench_function("frame: static + robot + person + noise", |b| {
        b.iter(|| full.step(black_box(T_STANDING_S), Some(&Q), buf.out()))
    });
    g.bench_function("baseline: static + person, no robot, no noise", |b| {
        b.iter(|| base.step(black_box(T_STANDING_S), None, buf.out()))
    });
    g.bench_function("baseline: every object cast per frame, no noise", |b| {
        b.iter(|| cast_all(&mut buf))
    });
    g.finish();

    report("frame: static + robot + person + noise", || {
        let _ = black_box(
            full.step(black_box(T_STANDING_S), Some(&Q), buf.out())
                .unwrap(),
        );
    });
    report("baseline: no robot, no noise", || {
        let _ = black_box(base.step(black_box(T_STANDING_S), None, buf.out()).unwrap());
    });
    report("baseline: every object cast, no noise", || {
        cast_all(&mut buf)
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
