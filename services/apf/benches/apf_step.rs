//! The APF step on a 640×480 obstacle frame with a person-sized obstacle near the arm and
//! 13 control points: both controllers, with the preprocessed depth space and with the
//! plain full-ROI scan in the same run (docs/benchmarks.md budget: median ≤ 40 µs, max ≤ 250 µs over
//! 10⁵ steps; ≥ 5× faster than the plain scan). Criterion gives the medians; a second pass
//! prints median, p99 and max over 10⁵ single steps (10³ for the slow plain scan).
//!
//! Then the stage as the apf process runs it ([`ApfStage::step`]) with 1, 2 and 3 cameras
//! looking at the same scene (in front, at the side, behind; every frame fresh, so every
//! control point is queried in every camera and fused), and each camera's frame update
//! beside it (budget: ≤ 40 µs median with two cameras).

use std::hint::black_box;
use std::time::Instant;

use criterion::{criterion_group, criterion_main, Criterion};
use dapf_apf::{
    ApfController, ApfInput, ApfOutput, ApfSection, ApfStage, ControllerKind, DistanceField,
    FrameStamp, ReferenceScan, RepulsionMode, Scene, SsmSection,
};
use dapf_depth_space::{Camera, DepthImage, DepthSpace};
use dapf_kinematics::builtin;
use dapf_scene::{RenderTarget, Renderer, SceneObject, Shape};
use dapf_testkit::{front_view, look_at, mm_camera, VGA};
use nalgebra::Vector3;

const Q: [f64; 6] = [0.3, -1.2, 1.4, -1.0, 1.2, 0.5];

fn camera() -> Camera {
    // 3 m in front of the robot, looking at it along +y.
    mm_camera(VGA, front_view(3.0))
}

/// A person (capsule torso, ball head) standing 0.2–0.3 m from the forearm and the TCP.
fn person_frame(camera: &Camera) -> Vec<u16> {
    let shapes: Vec<Shape> = serde_json::from_str(
        r#"[{"capsule":{"a":[-0.75,-0.95,0.0],"b":[-0.75,-0.95,1.25],"radius":0.18}},
            {"sphere":{"center":[-0.75,-0.95,1.5],"radius":0.11}}]"#,
    )
    .unwrap();
    let objects: Vec<SceneObject> = shapes
        .into_iter()
        .map(|s| SceneObject::new(s, [0, 255, 0], 1))
        .collect();
    let mut depth = vec![0u16; 640 * 480];
    Renderer::new(camera)
        .render(
            &objects,
            RenderTarget {
                depth: &mut depth,
                color: None,
                labels: None,
            },
        )
        .unwrap();
    depth
}

fn bench(c: &mut Criterion) {
    let cam = camera();
    let depth = person_frame(&cam);
    let image = DepthImage::new(640, 480, &depth).unwrap();
    let mut space = DepthSpace::new(640, 480).unwrap();
    space.update(&cam, &image).unwrap();
    let reference = ReferenceScan {
        camera: &cam,
        image: &image,
    };
    let mut controller = ApfController::new(builtin("ur10e").unwrap(), &ur10e_body()).unwrap();
    let mut out = ApfOutput::default();
    let mut t = 0u64;
    let mut run = |params: &ApfSection, field: &dyn DistanceField, out: &mut ApfOutput| {
        t += 2_000_000;
        controller
            .step(
                params,
                &ApfInput {
                    t_ns: t,
                    q: &Q,
                    dq: &[0.0; 6],
                    scene: Scene::Known { field, frame_ns: 0 },
                },
                out,
            )
            .unwrap();
    };
    // The product default (whole-body repulsion, speed and separation monitoring) beside
    // the thesis's TCP-only law.
    let dapf = ApfSection::default();
    let dapf_tcp = ApfSection {
        repulsion: RepulsionMode::Tcp,
        ssm: SsmSection {
            enabled: false,
            ..Default::default()
        },
        ..Default::default()
    };
    let dls = ApfSection {
        controller: ControllerKind::Dls,
        ..Default::default()
    };
    // The scene must actually exercise the controller.
    run(&dapf, &space, &mut out);
    let near = out
        .control_points()
        .iter()
        .filter(|cp| cp.d_min.is_finite())
        .count();
    assert!(
        near >= 3,
        "the person must be within ρ of several control points ({near})"
    );
    println!(
        "scene: {near} of {} control points within rho, |v_rep| = {:.3} m/s",
        out.n_control_points,
        Vector3::from(out.tcp_repulsion).norm()
    );

    let mut g = c.benchmark_group("apf_step");
    for (name, params) in [("dapf", &dapf), ("dapf-tcp", &dapf_tcp), ("dls", &dls)] {
        g.bench_function(format!("{name}/depth_space"), |b| {
            b.iter(|| run(params, &space, black_box(&mut out)))
        });
        g.bench_function(format!("{name}/plain_scan"), |b| {
            b.iter(|| run(params, &reference, black_box(&mut out)))
        });
    }
    g.bench_function("depth_space_update_per_frame", |b| {
        b.iter(|| space.update(&cam, black_box(&image)).unwrap())
    });
    g.finish();

    let report = |name: &str, n: usize, f: &mut dyn FnMut()| {
        let mut times = Vec::with_capacity(n);
        for _ in 0..n {
            let start = Instant::now();
            f();
            times.push(start.elapsed().as_nanos() as u64);
        }
        times.sort_unstable();
        println!(
            "{name:<28} median {:>8.1} µs   p99 {:>8.1} µs   max {:>8.1} µs   ({n} steps)",
            times[n / 2] as f64 / 1e3,
            times[n * 99 / 100] as f64 / 1e3,
            times[n - 1] as f64 / 1e3
        );
    };
    for (name, params) in [("dapf", &dapf), ("dapf-tcp", &dapf_tcp), ("dls", &dls)] {
        report(&format!("{name}/depth_space"), 100_000, &mut || {
            run(params, &space, &mut out)
        });
        report(&format!("{name}/plain_scan"), 1_000, &mut || {
            run(params, &reference, &mut out)
        });
    }
}

/// The cameras of the fusion bench: 3 m in front of the robot, at its side, behind it.
fn cameras() -> [Camera; 3] {
    let target = Vector3::new(-0.5, -0.5, 0.8);
    [
        camera(),
        mm_camera(VGA, look_at(Vector3::new(2.5, -0.5, 0.8), target)),
        mm_camera(VGA, look_at(Vector3::new(-0.5, 2.5, 0.8), target)),
    ]
}

fn bench_cameras(c: &mut Criterion) {
    let cams = cameras();
    let frames: Vec<Vec<u16>> = cams.iter().map(person_frame).collect();
    let images: Vec<DepthImage<'_>> = frames
        .iter()
        .map(|f| DepthImage::new(640, 480, f).unwrap())
        .collect();
    let params = ApfSection::default();
    let mut out = ApfOutput::default();
    let mut g = c.benchmark_group("apf_stage_cameras");
    let mut stages = Vec::new();
    for n in 1..=3 {
        let mut stage = ApfStage::with_cameras(
            builtin("ur10e").unwrap(),
            &ur10e_body(),
            &vec![(640, 480); n],
        )
        .unwrap();
        for (i, (cam, image)) in cams.iter().zip(&images).take(n).enumerate() {
            stage
                .update_frame(i, cam, image, FrameStamp::default())
                .unwrap();
        }
        // Every camera fresh (stamps at 0, the step at 2 ms).
        let used = stage
            .step(&params, 2_000_000, &Q, &[0.0; 6], &mut out)
            .unwrap()
            .cameras_used;
        assert_eq!(used, (1 << n) - 1, "all {n} cameras fused");
        g.bench_function(format!("{n}_cameras/step"), |b| {
            b.iter(|| {
                stage
                    .step(&params, 2_000_000, &Q, &[0.0; 6], black_box(&mut out))
                    .unwrap()
            })
        });
        stages.push(stage);
    }
    let mut one =
        ApfStage::with_cameras(builtin("ur10e").unwrap(), &ur10e_body(), &[(640, 480)]).unwrap();
    for (i, (cam, image)) in cams.iter().zip(&images).enumerate() {
        g.bench_function(format!("frame_update/camera_{i}"), |b| {
            b.iter(|| {
                one.update_frame(0, cam, black_box(image), FrameStamp::default())
                    .unwrap()
            })
        });
    }
    g.finish();
    for (n, stage) in stages.iter_mut().enumerate() {
        let mut times = Vec::with_capacity(100_000);
        for _ in 0..100_000 {
            let start = Instant::now();
            let _ = stage
                .step(&params, 2_000_000, &Q, &[0.0; 6], &mut out)
                .unwrap();
            times.push(start.elapsed().as_nanos() as u64);
        }
        times.sort_unstable();
        let k = times.len();
        println!(
            "stage, {} camera(s)           median {:>8.1} µs   p99 {:>8.1} µs   max {:>8.1} µs   ({k} steps)",
            n + 1,
            times[k / 2] as f64 / 1e3,
            times[k * 99 / 100] as f64 / 1e3,
            times[k - 1] as f64 / 1e3
        );
    }
}

criterion_group!(benches, bench, bench_cameras);
criterion_main!(benches);

/// The UR10e's built-in body.
fn ur10e_body() -> dapf_kinematics::BodyModel {
    dapf_kinematics::BodyModel::builtin("ur10e", &builtin("ur10e").unwrap()).unwrap()
}
