//! Several cameras in the lockstep runner: `--cameras` picks and adds cameras, the shipped
//! two-camera file's side camera is the one `--cameras 2` adds, and the occluded hold —
//! the sphere between the first camera and the upper arm — blocks the shoulder and elbow
//! with one camera but not with two, where the TCP retreats as in the unoccluded hold.

use dapf_apf::ControllerKind;
use dapf_report::Metrics;
use dapf_scenario::{side_camera, Options, RunSpec, Runner, Scenarios, StageConfigs};

fn config(name: &str) -> StageConfigs {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config");
    StageConfigs::load(&root.join(name)).unwrap()
}

fn holding(base: &StageConfigs, variant: &str) -> RunSpec {
    let options = Options {
        controller: ControllerKind::Dapf,
        seed: 1,
        cycles: 1,
    };
    Scenarios::new(base, options)
        .unwrap()
        .runs("holding")
        .unwrap()
        .into_iter()
        .find(|r| r.name == format!("holding/{variant}"))
        .unwrap()
}

fn metrics(spec: &RunSpec) -> Metrics {
    let trace = Runner::new(spec).unwrap().run(|_| {}).unwrap();
    Metrics::from_trace(&trace, &spec.stages.scenario.thresholds)
}

#[test]
fn cameras_are_picked_and_the_side_camera_is_the_shipped_one() {
    let one = config("default.toml");
    assert!(one.other_cameras.is_empty());
    let two = config("two-cameras.toml");
    assert_eq!(two.other_cameras.len(), 1);
    assert_eq!(two.other_cameras[0].name, "side");
    // The shipped file's cameras: the default camera and its side view.
    assert_eq!(two.camera.position, one.camera.position);
    assert_eq!(two.camera.rotation, one.camera.rotation);
    let side = side_camera(&one.camera);
    assert_eq!(two.other_cameras[0].config.position, side.position);
    assert_eq!(two.other_cameras[0].config.rotation, side.rotation);
    // `--cameras 2` on the one-camera file adds that camera; `--cameras 1` drops it.
    let mut added = one.clone();
    added.set_cameras(2).unwrap();
    assert_eq!(added.other_cameras[0].config.position, side.position);
    let views = added.camera_views();
    assert_eq!(views.len(), 2);
    assert_eq!(views[1].operator, added.camera.operator, "one scene");
    assert_ne!(
        views[1].noise.seed, views[0].noise.seed,
        "independent noise"
    );
    let mut dropped = two.clone();
    dropped.set_cameras(1).unwrap();
    assert!(dropped.other_cameras.is_empty());
    for n in [0, 3, 5] {
        let err = one.clone().set_cameras(n).unwrap_err().to_string();
        assert!(err.contains(&format!("--cameras {n}")), "{err}");
    }
}

#[test]
fn the_occluded_hold_blocks_shoulder_and_elbow_with_one_camera_and_not_with_two() {
    let one = config("default.toml");
    let mut two = one.clone();
    two.set_cameras(2).unwrap();
    let open = metrics(&holding(&one, "pivoting-off"));
    let hidden_one = metrics(&holding(&one, "occluded"));
    let hidden_two = metrics(&holding(&two, "occluded"));
    for (name, m) in [
        ("pivoting-off, 1 camera", &open),
        ("occluded, 1 camera", &hidden_one),
        ("occluded, 2 cameras", &hidden_two),
    ] {
        println!(
            "{name:<24} min sep {:.3} m  TCP displacement {:.3} m  blocked q1 {:.2} s q2 {:.2} s q3 {:.2} s",
            m.min_separation_m,
            m.tcp_max_displacement_m,
            m.blocked_s[0],
            m.blocked_s[1],
            m.blocked_s[2]
        );
    }
    // Unoccluded, nothing is blocked; one camera behind the sphere blocks q1 and q2 for
    // seconds; two cameras do not.
    assert!(
        open.blocked_s[..3].iter().all(|&b| b < 0.1),
        "{:?}",
        open.blocked_s
    );
    assert!(
        hidden_one.blocked_s[0] > 1.0 && hidden_one.blocked_s[1] > 1.0,
        "{:?}",
        hidden_one.blocked_s
    );
    assert!(
        hidden_two.blocked_s[..3].iter().all(|&b| b < 0.1),
        "{:?}",
        hidden_two.blocked_s
    );
    // With two cameras the TCP retreats as far as in the unoccluded hold (within 25 %),
    // and keeps as much separation (within 2 cm).
    let ratio = hidden_two.tcp_max_displacement_m / open.tcp_max_displacement_m;
    assert!(
        (0.75..=1.25).contains(&ratio),
        "displacement ratio {ratio:.3}"
    );
    assert!(
        hidden_two.min_separation_m > open.min_separation_m - 0.02,
        "{} against {}",
        hidden_two.min_separation_m,
        open.min_separation_m
    );
}
