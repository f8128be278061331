//! Simulated-camera budget (docs/benchmarks.md: 640×480 at 30 Hz within 25 % of one core, i.e.
//! ≲ 8 ms per frame including noise): a UR10e-sized workspace seen from ~2.4 m — a table,
//! four workpieces, seven link capsules and a person (torso capsule + head sphere).
//!
//! Criterion gives robust medians; a second pass times 300 single frames of each kind and
//! prints median and max (criterion reports no maximum).

use std::hint::black_box;
use std::time::{Duration, Instant};

use criterion::{criterion_group, criterion_main, Criterion};
use dapf_depth_space::Camera;
use dapf_scene::{
    BoxShape, Capsule, DepthNoise, DepthNoiseConfig, RenderTarget, Renderer, SceneObject, Shape,
    Sphere,
};
use dapf_testkit::{look_at, mm_camera, VGA_CENTRED};
use nalgebra::Vector3;

const W: usize = 640;
const H: usize = 480;

fn camera() -> Camera {
    let pose = look_at(Vector3::new(2.4, 1.2, 1.3), Vector3::new(0.6, 0.0, 0.2));
    mm_camera(VGA_CENTRED, pose)
}

fn scene() -> Vec<SceneObject> {
    let capsule = |a: [f64; 3], b: [f64; 3], radius| Shape::Capsule(Capsule { a, b, radius });
    let mut objects = vec![SceneObject::new(
        Shape::Box(BoxShape::axis_aligned([0.7, 0.0, -0.025], [1.5, 1.0, 0.05])),
        [90, 120, 160],
        1,
    )];
    for (x, y) in [(0.4, 0.3), (0.7, -0.2), (1.0, 0.25), (1.2, -0.3)] {
        objects.push(SceneObject::new(
            Shape::Box(BoxShape::axis_aligned([x, y, 0.04], [0.1, 0.08, 0.08])),
            [30, 200, 30],
            2,
        ));
    }
    let links = [
        ([0.0, 0.0, 0.0], [0.0, 0.0, 0.18], 0.08),
        ([0.0, 0.0, 0.18], [0.0, 0.18, 0.18], 0.08),
        ([0.0, 0.18, 0.18], [0.45, 0.18, 0.6], 0.07),
        ([0.45, 0.18, 0.6], [0.45, 0.05, 0.6], 0.06),
        ([0.45, 0.05, 0.6], [0.95, 0.05, 0.35], 0.055),
        ([0.95, 0.05, 0.35], [0.95, 0.17, 0.35], 0.05),
        ([0.95, 0.17, 0.35], [0.95, 0.17, 0.23], 0.05),
    ];
    for (a, b, r) in links {
        objects.push(SceneObject::new(capsule(a, b, r), [200, 200, 200], 3));
    }
    objects.push(SceneObject::new(
        capsule([0.9, -0.8, -0.1], [0.9, -0.8, 0.45], 0.18),
        [40, 40, 220],
        4,
    ));
    objects.push(SceneObject::new(
        Shape::Sphere(Sphere {
            center: [0.9, -0.8, 0.75],
            radius: 0.11,
        }),
        [40, 40, 220],
        4,
    ));
    objects
}

struct Buffers {
    depth: Vec<u16>,
    color: Vec<u8>,
    labels: Vec<u8>,
}

impl Buffers {
    fn new() -> Self {
        Self {
            depth: vec![0; W * H],
            color: vec![0; 3 * W * H],
            labels: vec![0; W * H],
        }
    }

    fn all(&mut self) -> RenderTarget<'_> {
        RenderTarget {
            depth: &mut self.depth,
            color: Some(&mut self.color),
            labels: Some(&mut self.labels),
        }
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
        "{name:<32} 300 frames: median {:>8.3} ms, max {:>8.3} ms",
        times[150].as_secs_f64() * 1e3,
        times[299].as_secs_f64() * 1e3
    );
}

fn bench(c: &mut Criterion) {
    let camera = camera();
    let objects = scene();
    let mut renderer = Renderer::new(&camera);
    let mut noise = DepthNoise::new(DepthNoiseConfig {
        dropout: 0.01,
        ..DepthNoiseConfig::default()
    })
    .unwrap();
    // The shipped cameras' noise: no dropouts.
    let mut plain = DepthNoise::new(DepthNoiseConfig::default()).unwrap();
    let mut buf = Buffers::new();
    renderer.render(&objects, buf.all()).unwrap();
    let valid = buf.depth.iter().filter(|&&d| d != 0).count();
    println!(
        "scene: {} objects, {valid} of {} pixels hit ({:.0} %)",
        objects.len(),
        W * H,
        100.0 * valid as f64 / (W * H) as f64
    );
    let clean = buf.depth.clone();
    let scale = camera.depth_scale_m();

    let mut g = c.benchmark_group("scene_640x480");
    g.bench_function("render depth", |b| {
        b.iter(|| renderer.render(black_box(&objects), RenderTarget::depth(&mut buf.depth)))
    });
    g.bench_function("render depth+colour+labels", |b| {
        b.iter(|| renderer.render(black_box(&objects), buf.all()))
    });
    g.bench_function("noise (σ₁ 1 mm, 1 % dropout)", |b| {
        b.iter(|| {
            buf.depth.copy_from_slice(&clean);
            noise.apply(black_box(&mut buf.depth), scale)
        })
    });
    g.bench_function("frame: depth+colour+labels+noise", |b| {
        b.iter(|| {
            renderer.render(black_box(&objects), buf.all()).unwrap();
            noise.apply(&mut buf.depth, scale)
        })
    });
    g.finish();

    report("render depth", || {
        renderer
            .render(black_box(&objects), RenderTarget::depth(&mut buf.depth))
            .unwrap()
    });
    report("render depth+colour+labels", || {
        renderer.render(black_box(&objects), buf.all()).unwrap()
    });
    report("copy + noise", || {
        buf.depth.copy_from_slice(&clean);
        noise.apply(black_box(&mut buf.depth), scale)
    });
    report("copy + noise without dropouts", || {
        buf.depth.copy_from_slice(&clean);
        plain.apply(black_box(&mut buf.depth), scale)
    });
    report("copy only (noise baseline)", || {
        buf.depth.copy_from_slice(black_box(&clean));
    });
    report("frame: render all + noise", || {
        renderer.render(black_box(&objects), buf.all()).unwrap();
        noise.apply(&mut buf.depth, scale)
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
