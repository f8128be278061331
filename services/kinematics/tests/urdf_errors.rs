//! Bad robot descriptions give clear errors, never a panic.

use dapf_kinematics::{DecoupleError, DecoupledModel, Model, ModelBuildError};

fn joint(name: &str, kind: &str, parent: &str, child: &str, extra: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>
           <origin xyz="0 0 0.1" rpy="0 0 0"/>{extra}</joint>"#
    )
}

fn robot(body: &str) -> String {
    format!(r#"<robot name="t"><link name="a"/><link name="b"/><link name="c"/>{body}</robot>"#)
}

const LIMIT: &str = r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="1" effort="1"/>"#;

fn err(text: &str) -> String {
    let e = Model::from_urdf_str(text, "test.urdf", None).unwrap_err();
    e.to_string()
}

#[test]
fn malformed_xml() {
    let e = err("<robot name='x'><link name='a'>");
    assert!(e.starts_with("test.urdf: not a valid URDF"), "{e}");
}

#[test]
fn missing_file_names_the_path() {
    let e =
        Model::from_urdf_file(std::path::Path::new("/nonexistent/robot.urdf"), None).unwrap_err();
    assert!(matches!(e, ModelBuildError::Io { .. }));
    assert!(e.to_string().contains("/nonexistent/robot.urdf"), "{e}");
}

#[test]
fn prismatic_joint_is_unsupported() {
    let e = err(&robot(&joint("slide", "prismatic", "a", "b", LIMIT)));
    assert!(e.contains("joint 'slide' is prismatic"), "{e}");
    assert!(
        e.starts_with("test.urdf: ") && !e.contains("Isometry"),
        "{e}"
    );
}

#[test]
fn zero_axis() {
    let e = err(&robot(&joint(
        "j",
        "revolute",
        "a",
        "b",
        r#"<axis xyz="0 0 0"/><limit lower="-1" upper="1" velocity="1" effort="1"/>"#,
    )));
    assert!(e.contains("zero-length axis"), "{e}");
}

#[test]
fn inverted_limits_and_zero_speed() {
    let e = err(&robot(&joint(
        "j",
        "revolute",
        "a",
        "b",
        r#"<axis xyz="0 0 1"/><limit lower="1" upper="-1" velocity="1" effort="1"/>"#,
    )));
    assert!(
        e.contains("joint 'j'") && e.contains("not an interval"),
        "{e}"
    );
    let e = err(&robot(&joint(
        "j",
        "revolute",
        "a",
        "b",
        r#"<axis xyz="0 0 1"/><limit lower="-1" upper="1" velocity="0" effort="1"/>"#,
    )));
    assert!(e.contains("velocity limit 0 must be > 0"), "{e}");
}

#[test]
fn branching_tree_needs_a_tip() {
    let text = robot(&format!(
        "{}{}",
        joint("j1", "revolute", "a", "b", LIMIT),
        joint("j2", "revolute", "a", "c", LIMIT)
    ));
    let e = err(&text);
    assert!(e.contains("2 leaf links (b, c)"), "{e}");
    let m = Model::from_urdf_str(&text, "test.urdf", Some("c")).unwrap();
    assert_eq!(m.dof(), 1);
    let e = Model::from_urdf_str(&text, "test.urdf", Some("nope")).unwrap_err();
    assert!(e.to_string().contains("tip link 'nope'"), "{e}");
}

#[test]
fn no_joints_and_only_fixed_joints() {
    assert!(err(&robot("")).contains("no joints"));
    let e = err(&robot(&joint("f", "fixed", "a", "b", "")));
    assert!(e.contains("0 movable joints"), "{e}");
}

#[test]
fn non_ur_chain_cannot_be_decoupled() {
    // A planar 6R arm: all axes parallel, no wrist.
    let mut body = String::new();
    let links = ["a", "b", "c", "d", "e", "f", "g"];
    for i in 0..6 {
        body += &joint(&format!("j{i}"), "revolute", links[i], links[i + 1], LIMIT);
    }
    let text = format!(
        r#"<robot name="planar">{}{body}</robot>"#,
        links
            .iter()
            .map(|l| format!(r#"<link name="{l}"/>"#))
            .collect::<String>()
    );
    let m = Model::from_urdf_str(&text, "planar.urdf", None).unwrap();
    let e = DecoupledModel::new(&m).unwrap_err();
    assert!(matches!(e, DecoupleError::Structure { .. }), "{e}");
    assert!(
        e.to_string()
            .starts_with("not a UR-type arm: it needs that joint 1 is perpendicular to joint 2"),
        "{e}"
    );
    let short =
        Model::from_urdf_str(&robot(&joint("j", "revolute", "a", "b", LIMIT)), "x", None).unwrap();
    assert_eq!(
        DecoupledModel::new(&short).unwrap_err(),
        DecoupleError::JointCount { got: 1 }
    );
}
