//! The held scenes are laid out as the thesis's 8.4 needs, for the UR10e and the SUPSI arm:
//! at every stop of the sphere's path (arrived, pushed in) the aimed part is the nearest
//! part of the body (every body capsule's distance computed), and no robot pixel is hidden
//! by the sphere in the camera's view (rendered with and without it).

use dapf_apf::ControllerKind;
use dapf_camera::Operator;
use dapf_kinematics::{forward_kinematics, DecoupledModel, Workspace};
use dapf_scenario::{robot_body, Options, RunSpec, Scenarios, StageConfigs};
use dapf_scene::{shape_distance, RenderTarget, Renderer, SceneObject, Shape, LABEL_ROBOT};
use nalgebra::Vector3;

/// The default configuration on `robot`; the SUPSI arm holds a home of its own (the
/// UR10e's home is singular for it: f(q3) = −cos q3 = 0 and g(q5) = 0).
fn base(robot: &str) -> StageConfigs {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    let mut base = StageConfigs::load(&root.join("config/default.toml")).unwrap();
    base.robot.model = robot.to_owned();
    if robot == "supsi" {
        base.task.home = [std::f64::consts::PI, -0.4, 0.4, -0.5, 0.6, 0.0];
    }
    base
}

fn runs(base: &StageConfigs, scenario: &str) -> Vec<RunSpec> {
    let options = Options {
        controller: ControllerKind::Dapf,
        seed: 1,
        cycles: 1,
    };
    Scenarios::new(base, options)
        .unwrap()
        .runs(scenario)
        .unwrap()
}

/// Distance from `p` to the axis of capsule `object` (or to a sphere's centre).
fn axis_distance(object: &SceneObject, p: &Vector3<f64>) -> f64 {
    match object.shape {
        Shape::Capsule(c) => {
            let (a, b) = (Vector3::from(c.a), Vector3::from(c.b));
            let t = ((p - a).dot(&(b - a)) / (b - a).norm_squared().max(1e-18)).clamp(0.0, 1.0);
            (a + (b - a) * t - p).norm()
        }
        Shape::Sphere(s) => (Vector3::from(s.center) - p).norm(),
        Shape::Box(b) => (Vector3::from(b.center) - p).norm(),
    }
}

/// Robot pixels of a rendering of `objects`.
fn robot_pixels(renderer: &mut Renderer, objects: &[SceneObject], n: usize) -> Vec<bool> {
    let (mut depth, mut labels) = (vec![0u16; n], vec![0u8; n]);
    renderer
        .render(
            objects,
            RenderTarget {
                depth: &mut depth,
                color: None,
                labels: Some(&mut labels),
            },
        )
        .unwrap();
    labels.iter().map(|&l| l == LABEL_ROBOT).collect()
}

/// Checks run `spec`, aimed at `target` (the aimed part: the body within `within` of it).
fn check(spec: &RunSpec, target: Vector3<f64>, within: f64) {
    let s = &spec.stages;
    let model = dapf_pipeline::load_model(&s.robot, None).unwrap();
    let mut body = robot_body(&model, s).unwrap();
    let arm = body.update(&s.task.home).to_vec();
    let camera = s.camera.camera().unwrap();
    let mut renderer = Renderer::new(&camera);
    let n = s.camera.pixels();
    let visible = robot_pixels(&mut renderer, &arm, n);
    assert!(
        visible.iter().filter(|v| **v).count() > 1000,
        "{}",
        spec.name
    );
    let mut operator = Operator::new(&s.camera.operator).unwrap();
    let path = &s.camera.operator.path;
    // Arrived, still there, pushed in.
    for w in &path[1..4] {
        let t = s.camera.operator.start_s + w.t_s;
        let sphere = operator.shapes_at(t).to_vec();
        let distances: Vec<(f64, f64)> = arm
            .iter()
            .map(|o| {
                (
                    shape_distance(&o.shape, &sphere[0].shape),
                    axis_distance(o, &target),
                )
            })
            .collect();
        let aimed = distances
            .iter()
            .filter(|(_, a)| *a <= within)
            .map(|(d, _)| *d)
            .fold(f64::INFINITY, f64::min);
        let other = distances
            .iter()
            .filter(|(_, a)| *a > within)
            .map(|(d, _)| *d)
            .fold(f64::INFINITY, f64::min);
        assert!(
            aimed + 0.01 < other,
            "{} at t = {t}: aimed part {aimed:.3} m, the rest {other:.3} m away",
            spec.name
        );
        let mut scene = arm.clone();
        scene.extend(sphere);
        let seen = robot_pixels(&mut renderer, &scene, n);
        let hidden = visible
            .iter()
            .zip(&seen)
            .filter(|(v, s)| **v && !**s)
            .count();
        assert_eq!(
            hidden, 0,
            "{} at t = {t}: robot pixels in the sphere's shadow",
            spec.name
        );
    }
}

fn tcp_of(spec: &RunSpec) -> Vector3<f64> {
    let s = &spec.stages;
    let model = dapf_pipeline::load_model(&s.robot, None).unwrap();
    let mut ws = Workspace::new(&model);
    forward_kinematics(&model, &mut ws, &s.task.home).unwrap();
    ws.tcp().translation.vector
}

fn forearm_of(spec: &RunSpec) -> (Vector3<f64>, f64) {
    let s = &spec.stages;
    let model = dapf_pipeline::load_model(&s.robot, None).unwrap();
    let mut ws = Workspace::new(&model);
    forward_kinematics(&model, &mut ws, &s.task.home).unwrap();
    let (a, b) = (ws.axis_point(2), ws.axis_point(3));
    (0.5 * (a + b), 0.35 * (b - a).norm())
}

#[test]
fn held_scenes_aim_at_the_nearest_part_and_shadow_nothing() {
    for robot in ["ur10e", "supsi"] {
        let base = base(robot);
        let holding = runs(&base, "holding");
        assert_eq!(holding.len(), 4);
        // `holding/occluded` shadows the upper arm on purpose (tests/cameras.rs).
        for spec in holding.iter().filter(|s| s.name != "holding/occluded") {
            check(spec, tcp_of(spec), 0.08);
        }
        // The stretched hold: |f(q3)| = sin 35°, the sphere on the base side of the TCP.
        let stretched = &holding[3];
        let model = dapf_pipeline::load_model(&stretched.stages.robot, None).unwrap();
        let mut ws = Workspace::new(&model);
        forward_kinematics(&model, &mut ws, &stretched.stages.task.home).unwrap();
        let f = DecoupledModel::new(&model).unwrap().singularity(&ws).f_q3;
        assert!(
            (f.abs() - 35f64.to_radians().sin()).abs() < 0.02,
            "{robot}: f(q3) = {f}"
        );
        let p = tcp_of(stretched);
        let near = Vector3::from(stretched.stages.camera.operator.path[1].position);
        assert!(Vector3::new(p.x, p.y, 0.0).norm() > Vector3::new(near.x, near.y, 0.0).norm());
        for forearm in runs(&base, "link-aimed") {
            let (target, within) = forearm_of(&forearm);
            check(&forearm, target, within);
        }
    }
}

#[test]
fn the_push_is_a_tenth_of_a_metre_at_five_centimetres_a_second() {
    let spec = &runs(&base("ur10e"), "holding")[0];
    let path = &spec.stages.camera.operator.path;
    let tcp = tcp_of(spec);
    let gap = |k: usize| (Vector3::from(path[k].position) - tcp).norm() - 0.1;
    assert!((gap(1) - 0.2).abs() < 1e-9 && (gap(2) - 0.2).abs() < 1e-9);
    assert!((gap(3) - 0.1).abs() < 1e-9);
    assert!((path[3].t_s - path[2].t_s - 2.0).abs() < 1e-9);
    assert!(gap(0) > 0.4 + 0.1 && gap(4) > 0.4 + 0.1);
}
