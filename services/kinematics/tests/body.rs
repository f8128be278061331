//! The robot body checked against UR's published offsets, URDF round trips, hand-written
//! collision cylinders and finite differences.

use std::f64::consts::{FRAC_PI_2, PI};

use dapf_kinematics::*;
use nalgebra::{Matrix3xX, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// `task.home` of the default configuration.
const HOME: [f64; 6] = [
    FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, -PI,
];

/// (model, shoulder_offset, elbow_offset) as published in Universal_Robots_ROS2_Description
/// 2.4.5, `config/<model>/physical_parameters.yaml`.
const PUBLISHED: [(&str, f64, f64); 4] = [
    ("ur3e", 0.120, 0.027),
    ("ur5e", 0.138, 0.007),
    ("ur10e", 0.1762, 0.0393),
    ("ur16e", 0.176, 0.040),
];

fn body_of(name: &str) -> (Model, BodyModel) {
    let model = builtin(name).unwrap();
    let body = BodyModel::builtin(name, &model).unwrap();
    (model, body)
}

fn world(model: &Model, body: &BodyModel, q: &[f64]) -> Vec<WorldCapsule> {
    let mut ws = Workspace::new(model);
    forward_kinematics(model, &mut ws, q).unwrap();
    let mut out = [WorldCapsule::default(); MAX_CAPSULES];
    let n = body.world_capsules(&ws, &mut out);
    out[..n].to_vec()
}

fn capsule<'a>(body: &BodyModel, world: &'a [WorldCapsule], name: &str) -> &'a WorldCapsule {
    let k = body.capsules().iter().position(|c| c.name == name).unwrap();
    &world[k]
}

/// Control points in the base frame: (link, position, radius).
fn points(model: &Model, body: &BodyModel, q: &[f64]) -> Vec<(usize, Vector3<f64>, f64)> {
    let mut ws = Workspace::new(model);
    forward_kinematics(model, &mut ws, q).unwrap();
    let mut cps = [ControlPoint {
        link: 0,
        local: Vector3::zeros(),
        radius_m: 0.0,
    }; 32];
    let n = body.control_points(&[1, 4, 4, 1, 1, 1], true, &mut cps);
    let mut jac = Matrix3xX::zeros(model.dof());
    cps[..n]
        .iter()
        .map(|&cp| {
            (
                cp.link,
                control_point_jacobian(model, &ws, cp, &mut jac),
                cp.radius_m,
            )
        })
        .collect()
}

fn random_q(rng: &mut ChaCha8Rng) -> [f64; 6] {
    std::array::from_fn(|_| rng.random_range(-PI..PI))
}

#[test]
fn ur_links_sit_at_the_published_offsets_at_home() {
    for (name, shoulder_offset, elbow_offset) in PUBLISHED {
        let (model, body) = body_of(name);
        let caps = world(&model, &body, &HOME);
        let mut ws = Workspace::new(&model);
        forward_kinematics(&model, &mut ws, &HOME).unwrap();
        let along = |p: &Vector3<f64>, joint: usize| {
            (p - ws.axis_point(joint)).dot(&ws.axis_direction(joint))
        };
        let upper = capsule(&body, &caps, "upper_arm");
        let fore = capsule(&body, &caps, "forearm");
        for (what, p) in [("a", &upper.a), ("b", &upper.b)] {
            let d = along(p, 1);
            assert!(
                (d - shoulder_offset).abs() <= 0.002,
                "{name} upper arm {what}: {d} m along the shoulder-lift axis, published \
                 {shoulder_offset}"
            );
        }
        for (what, p) in [("a", &fore.a), ("b", &fore.b)] {
            let d = along(p, 2);
            assert!(
                (d - elbow_offset).abs() <= 0.002,
                "{name} forearm {what}: {d} m along the elbow axis, published {elbow_offset}"
            );
        }
        // The forearm is offset to the side the wrist's d4 goes to (ur_macro.xacro:
        // forearm visual at +elbow_offset, wrist_1_joint at +d4 in forearm_link).
        assert!(along(&ws.axis_point(4), 2) > 0.1, "{name}: d4 side");
        // The upper arm runs the length of a2 between the two joint planes.
        let length = (upper.b - upper.a).norm();
        let a2 = (ws.axis_point(2) - ws.axis_point(1)).norm();
        assert!((length - a2).abs() < 1e-9, "{name}: {length} vs {a2}");
    }
    // The issue's point: the UR10e upper arm at task.home passes through (0.1762, 0, 0.49).
    let (model, body) = body_of("ur10e");
    let caps = world(&model, &body, &HOME);
    let upper = capsule(&body, &caps, "upper_arm");
    let p = Vector3::new(0.1762, 0.0, 0.49);
    let t = (p - upper.a).dot(&(upper.b - upper.a)) / (upper.b - upper.a).norm_squared();
    let on_axis = upper.a + (upper.b - upper.a) * t;
    assert!((0.0..=1.0).contains(&t));
    assert!((on_axis - p).norm() < 1e-3, "{on_axis:?}");
}

#[test]
fn every_builtin_body_round_trips_through_its_urdf() {
    let mut rng = ChaCha8Rng::seed_from_u64(17);
    for name in BUILTIN_ROBOTS {
        let (model, body) = body_of(name);
        let text = body.to_urdf(&model);
        let model2 = Model::from_urdf_str(&text, "exported", None).unwrap();
        let body2 = BodyModel::from_urdf_str(&text, "exported", &model2).unwrap();
        assert_eq!(body.capsules().len(), body2.capsules().len(), "{name}");
        for _ in 0..20 {
            let q = random_q(&mut rng);
            same_body(&model, &body, &model2, &body2, &q, name);
        }
    }
}

/// Same capsules (by name) and control points in the base frame at `q`.
fn same_body(m1: &Model, b1: &BodyModel, m2: &Model, b2: &BodyModel, q: &[f64], what: &str) {
    let (w1, w2) = (world(m1, b1, q), world(m2, b2, q));
    for (c, w) in b1.capsules().iter().zip(&w1) {
        let other = capsule(b2, &w2, &c.name);
        let err = (w.a - other.a)
            .norm()
            .max((w.b - other.b).norm())
            .max((w.radius_m - other.radius_m).abs());
        assert!(
            err < 1e-9,
            "{what} capsule {} differs by {err} at {q:?}",
            c.name
        );
    }
    let (p1, p2) = (points(m1, b1, q), points(m2, b2, q));
    assert_eq!(p1.len(), p2.len());
    for ((l1, x1, r1), (l2, x2, r2)) in p1.iter().zip(&p2) {
        assert_eq!(l1, l2, "{what}");
        assert!(
            (x1 - x2).norm() < 1e-9,
            "{what} link {l1}: {x1:?} vs {x2:?}"
        );
        assert!((r1 - r2).abs() < 1e-12, "{what}");
    }
}

#[test]
fn the_hand_written_ur10e_urdf_has_the_builtin_body() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../config/robots/ur10e.urdf"
    );
    let urdf_model = Model::from_urdf_file(path.as_ref(), None).unwrap();
    let urdf_body = BodyModel::from_urdf_file(path.as_ref(), &urdf_model).unwrap();
    let (model, body) = body_of("ur10e");
    assert_eq!(urdf_body.capsules().len(), body.capsules().len());
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    for q in std::iter::once(HOME).chain((0..20).map(|_| random_q(&mut rng))) {
        same_body(&model, &body, &urdf_model, &urdf_body, &q, "ur10e.urdf");
    }
}

#[test]
fn control_point_jacobians_match_finite_differences() {
    let mut rng = ChaCha8Rng::seed_from_u64(0x5eed);
    let h = 1e-8;
    for name in BUILTIN_ROBOTS {
        let (model, body) = body_of(name);
        let body = with_tool(&body, &model, 0.1);
        let mut cps = [ControlPoint {
            link: 0,
            local: Vector3::zeros(),
            radius_m: 0.0,
        }; 32];
        let n = body.control_points(&[2, 4, 4, 2, 2, 2], true, &mut cps);
        // Wrist 3's far end is the flange, the TCP's place without a model tool: one point.
        assert_eq!(n, 16);
        let mut ws = Workspace::new(&model);
        let mut jac = Matrix3xX::zeros(6);
        let mut scratch = Matrix3xX::zeros(6);
        for _ in 0..20 {
            let q = random_q(&mut rng);
            for &cp in &cps[..n] {
                cp.validate(&model).unwrap();
                forward_kinematics(&model, &mut ws, &q).unwrap();
                let _ = control_point_jacobian(&model, &ws, cp, &mut jac);
                for i in 0..6 {
                    let (mut qp, mut qm) = (q, q);
                    qp[i] += h;
                    qm[i] -= h;
                    forward_kinematics(&model, &mut ws, &qp).unwrap();
                    let pp = control_point_jacobian(&model, &ws, cp, &mut scratch);
                    forward_kinematics(&model, &mut ws, &qm).unwrap();
                    let pm = control_point_jacobian(&model, &ws, cp, &mut scratch);
                    let fd = (pp - pm) / (2.0 * h);
                    let err = (jac.column(i) - fd).abs().max();
                    assert!(err < 1e-6, "{name} link {} column {i}: {err}", cp.link);
                }
            }
        }
    }
    let model = builtin("ur10e").unwrap();
    let bad = |link, local: Vector3<f64>, radius_m| {
        ControlPoint {
            link,
            local,
            radius_m,
        }
        .validate(&model)
        .unwrap_err()
        .to_string()
    };
    assert!(bad(6, Vector3::zeros(), 0.0).contains("links 0 to 5"));
    assert_eq!(
        bad(1, Vector3::new(0.0, f64::NAN, 0.0), 0.0),
        "control point local[1] = NaN must be finite"
    );
    assert_eq!(
        bad(1, Vector3::zeros(), -0.1),
        "control point radius_m = -0.1 must be finite and >= 0"
    );
}

#[test]
fn control_points_lie_on_the_link_capsules() {
    let (model, body) = body_of("ur10e");
    let caps = world(&model, &body, &HOME);
    let pts = points(&model, &body, &HOME);
    // [1, 4, 4, 1, 1, 1] + TCP, wrist 3's point (the flange) merged into the TCP's.
    assert_eq!(pts.len(), 12);
    let on = |p: &Vector3<f64>, c: &WorldCapsule| {
        let ab = c.b - c.a;
        let t = ((p - c.a).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        (c.a + ab * t - p).norm()
    };
    let names = [
        "shoulder",
        "upper_arm",
        "forearm",
        "wrist_1",
        "wrist_2",
        "wrist_3",
    ];
    for (link, p, r) in &pts[..11] {
        let c = capsule(&body, &caps, names[*link]);
        assert!(on(p, c) < 1e-12, "link {link}");
        assert_eq!(*r, c.radius_m);
    }
    // The upper arm's points run end to end: the first at its shoulder end, the last at its
    // elbow end.
    assert!((pts[1].1 - capsule(&body, &caps, "upper_arm").a).norm() < 1e-12);
    assert!((pts[4].1 - capsule(&body, &caps, "upper_arm").b).norm() < 1e-12);
    let mut ws = Workspace::new(&model);
    forward_kinematics(&model, &mut ws, &HOME).unwrap();
    let (link, tcp, r) = pts[11];
    assert_eq!((link, r), (5, capsule(&body, &caps, "wrist_3").radius_m));
    assert!((tcp - ws.tcp().translation.vector).norm() < 1e-12);
}

#[test]
fn overrides_change_radii_and_add_a_tool() {
    let (model, body) = body_of("ur10e");
    let over = BodyOverrides {
        radii_m: vec![("upper_arm".into(), 0.08)],
        tool: Some(ToolCapsule {
            length_m: 0.15,
            radius_m: 0.045,
        }),
    };
    let b = body.with_overrides(&model, &over).unwrap();
    let ua = b.capsules().iter().find(|c| c.name == "upper_arm").unwrap();
    assert_eq!(ua.radius_m, 0.08);
    let tool = b
        .capsules()
        .iter()
        .find(|c| c.name == TOOL_CAPSULE)
        .unwrap();
    assert_eq!(tool.frame, BodyFrame::Link(5));
    assert!(((tool.b - tool.a).norm() - 0.15).abs() < 1e-12);
    // The TCP (the model's, at the flange) and link 5's point (the wrist's far end, the
    // flange) are one place: one point, with the larger of the wrist's and the tool's radii.
    let mut cps = [ControlPoint {
        link: 0,
        local: Vector3::zeros(),
        radius_m: 0.0,
    }; 4];
    assert_eq!(b.control_points(&[0, 0, 0, 0, 0, 1], true, &mut cps), 1);
    assert_eq!(cps[0].radius_m, 0.05);
    let e = body
        .with_overrides(
            &model,
            &BodyOverrides {
                radii_m: vec![("upperarm".into(), 0.08)],
                tool: None,
            },
        )
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("radii_m: the body has no capsule 'upperarm'; its capsules: base,"));
    let e = body
        .with_overrides(
            &model,
            &BodyOverrides {
                radii_m: vec![("forearm".into(), 0.0)],
                tool: None,
            },
        )
        .unwrap_err()
        .to_string();
    assert_eq!(e, "capsule 'forearm': radius_m = 0 must be finite and > 0");
    let e = body
        .with_overrides(
            &model,
            &BodyOverrides {
                radii_m: Vec::new(),
                tool: Some(ToolCapsule {
                    length_m: -0.1,
                    radius_m: 0.05,
                }),
            },
        )
        .unwrap_err()
        .to_string();
    assert_eq!(e, "capsule 'tool': length_m = -0.1 must be finite and >= 0");
    // Points beyond the buffer are dropped, never written out of bounds.
    let mut two = [cps[0]; 2];
    assert_eq!(body.control_points(&[0, 4, 4, 1, 1, 1], true, &mut two), 2);
}

/// A two-joint URDF; `extra` goes into link `b`.
fn urdf(extra: &str) -> String {
    format!(
        r#"<robot name="t">
  <link name="a"/>
  <link name="b">{extra}</link>
  <link name="c"/>
  <link name="side"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>
  <joint name="j1" type="revolute"><parent link="a"/><child link="b"/>
    <origin xyz="0 0 0.5" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="j2" type="revolute"><parent link="b"/><child link="c"/>
    <origin xyz="0.4 0 0" rpy="0 0 0"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" velocity="1" effort="1"/></joint>
  <joint name="slider" type="prismatic"><parent link="b"/><child link="side"/>
    <origin xyz="0 0 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="0" upper="1" velocity="1" effort="1"/></joint>
</robot>"#
    )
}

#[test]
fn urdf_shapes_become_capsules_and_meshes_are_refused() {
    let text = urdf(
        r#"<collision name="box"><origin xyz="0.2 0 0" rpy="0 0 0"/>
             <geometry><box size="0.4 0.1 0.2"/></geometry></collision>
           <collision><origin xyz="0 0 0.1" rpy="0 0 0"/>
             <geometry><capsule radius="0.03" length="0.2"/></geometry></collision>"#,
    );
    let model = Model::from_urdf_str(&text, "t.urdf", Some("c")).unwrap();
    let e = BodyModel::from_urdf_str(&text, "t.urdf", &model)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "t.urdf: link 'side' with collision shapes hangs below joint 'slider', a movable \
         joint the model does not have"
    );
    let text = text.replace(r#"type="prismatic""#, r#"type="fixed""#);
    let body = BodyModel::from_urdf_str(&text, "t.urdf", &model).unwrap();
    let names: Vec<&str> = body.capsules().iter().map(|c| c.name.as_str()).collect();
    assert_eq!(names, ["box", "b[1]", "side"]);
    let bx = &body.capsules()[0];
    assert_eq!(bx.frame, BodyFrame::Link(0));
    // Longest edge x (0.4): segment x ∈ [0, 0.4], radius half the y–z diagonal.
    assert!((bx.a - Vector3::new(0.0, 0.0, 0.0)).norm() < 1e-12);
    assert!((bx.b - Vector3::new(0.4, 0.0, 0.0)).norm() < 1e-12);
    assert!((bx.radius_m - 0.1f64.hypot(0.2) / 2.0).abs() < 1e-12);
    let cap = &body.capsules()[1];
    assert!((cap.a - Vector3::new(0.0, 0.0, 0.0)).norm() < 1e-12);
    assert!((cap.b - Vector3::new(0.0, 0.0, 0.2)).norm() < 1e-12);
    let side = &body.capsules()[2];
    assert_eq!(side.frame, BodyFrame::Link(0));
    assert_eq!(
        (side.a, side.b, side.radius_m),
        (Vector3::zeros(), Vector3::zeros(), 0.1)
    );

    let mesh = urdf(
        r#"<collision><geometry><mesh filename="package://x/meshes/b.stl"/></geometry>
           </collision>"#,
    );
    let e = BodyModel::from_urdf_str(&mesh, "robots/t.urdf", &model)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "robots/t.urdf: link 'b': collision mesh 'package://x/meshes/b.stl' is not supported \
         (meshes are not loaded); give the link cylinder, capsule, sphere or box collision \
         shapes"
    );
    let bare = Model::from_urdf_str(&urdf(""), "t.urdf", Some("c")).unwrap();
    let text = urdf("").replace(
        r#"<link name="side"><collision><geometry><sphere radius="0.1"/></geometry></collision></link>"#,
        r#"<link name="side"/>"#,
    );
    let e = BodyModel::from_urdf_str(&text, "t.urdf", &bare)
        .unwrap_err()
        .to_string();
    assert!(
        e.starts_with("t.urdf: no link has a <collision> shape"),
        "{e}"
    );
    let neg =
        urdf(r#"<collision><geometry><cylinder radius="0.1" length="-1"/></geometry></collision>"#);
    let e = BodyModel::from_urdf_str(&neg, "t.urdf", &model)
        .unwrap_err()
        .to_string();
    assert_eq!(
        e,
        "t.urdf: capsule 'b': length = -1 must be finite and >= 0"
    );
}

/// `body` with a tool capsule of `length_m` (radius 4 cm) on `model`.
fn with_tool(body: &BodyModel, model: &Model, length_m: f64) -> BodyModel {
    body.with_overrides(
        model,
        &BodyOverrides {
            radii_m: Vec::new(),
            tool: Some(ToolCapsule {
                length_m,
                radius_m: 0.04,
            }),
        },
    )
    .unwrap()
}

fn tool_capsule(body: &BodyModel) -> &BodyCapsule {
    body.capsules()
        .iter()
        .find(|c| c.name == TOOL_CAPSULE)
        .unwrap()
}

/// With a tool offset from the flange axis (a gripper: 5 cm sideways, 15 cm out, 30° about
/// y), the tool capsule runs from the flange towards the TCP, so the TCP lies on its axis.
#[test]
fn the_tool_capsule_points_at_an_offset_tcp() {
    let (model, body) = body_of("ur10e");
    let tooled = model.clone().with_tool(from_xyz_rpy(
        [0.05, 0.0, 0.15],
        [0.0, 30f64.to_radians(), 0.0],
    ));
    let length = (0.05f64.powi(2) + 0.15f64.powi(2)).sqrt();
    let b = with_tool(&body, &tooled, length);
    let tool = tool_capsule(&b);
    // Link-5 frame: the capsule ends at the TCP, flange · tool.
    let tcp = tooled.last_link_to_tcp().translation.vector;
    assert!((tool.b - tcp).norm() < 1e-12, "{:?} vs {tcp:?}", tool.b);
    assert!((tool.a - model.flange().translation.vector).norm() < 1e-12);
    // Without a tool offset it keeps the flange's z axis.
    let plain = with_tool(&body, &model, 0.1);
    let t = tool_capsule(&plain);
    let z = model.flange().rotation * Vector3::z();
    assert!(((t.b - t.a) - 0.1 * z).norm() < 1e-12);
}
