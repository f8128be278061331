//! The scenario definitions: every scenario builds valid runs over the default
//! configuration, the seed drives the random paths, and the two controllers compared on a
//! short hold (printed, not asserted: which one keeps the larger separation is a result).

use dapf_apf::{ControllerKind, RepulsionMode};
use dapf_camera::{Operator, OperatorShape};
use dapf_report::Metrics;
use dapf_scenario::{Options, Runner, ScenarioBuildError, Scenarios, StageConfigs, SCENARIOS};

fn base() -> StageConfigs {
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
    StageConfigs::load(&root.join("config/default.toml")).unwrap()
}

fn options(controller: ControllerKind, seed: u64) -> Options {
    Options {
        controller,
        seed,
        cycles: 2,
    }
}

#[test]
fn every_scenario_builds_its_variants_over_the_default_configuration() {
    let mut base = base();
    base.scenario.random_runs = 7;
    let scenarios = Scenarios::new(&base, options(ControllerKind::Dls, 9)).unwrap();
    let expected: [(&str, &[&str]); 8] = [
        (
            "holding",
            &["pivoting-off", "pivoting-on", "occluded", "stretched"],
        ),
        ("link-aimed", &["forearm-tcp", "forearm-whole-body"]),
        ("tracking", &["speed-30", "speed-100"]),
        ("tracking-repulsion", &["one", "two"]),
        ("pickplace", &["none", "static", "dynamic"]),
        ("reach-30", &["none", "static", "operator"]),
        ("reach-100", &["none", "static", "operator"]),
        ("random", &["000", "001", "002", "003", "004", "005", "006"]),
    ];
    for (name, (scenario, variants)) in SCENARIOS.iter().zip(expected) {
        assert_eq!(*name, scenario);
        let runs = scenarios.runs(name).unwrap();
        let names: Vec<String> = runs.iter().map(|r| r.name.clone()).collect();
        let want: Vec<String> = variants.iter().map(|v| format!("{scenario}/{v}")).collect();
        assert_eq!(names, want);
        for run in &runs {
            assert_eq!(
                run.stages.apf.controller,
                ControllerKind::Dls,
                "{}",
                run.name
            );
            assert_eq!(run.stages.camera.noise.seed, 9, "{}", run.name);
            assert!(run.duration_s > 1.0, "{}", run.name);
            assert!(!run.purpose.is_empty(), "{}", run.name);
            run.stages.validate().unwrap();
            Operator::new(&run.stages.camera.operator).unwrap();
            // Each run builds (IK of its task, every stage).
            Runner::new(run).unwrap();
        }
    }
    let run = |n: &str| scenarios.runs(n).unwrap();
    // The thesis's settings: 30 % / 100 %, pivoting off / on.
    let tracking = run("tracking");
    assert_eq!(tracking[0].stages.task.speed_scale, 0.3);
    assert_eq!(tracking[1].stages.task.speed_scale, 1.0);
    assert!(tracking[0].stages.camera.operator.path.is_empty());
    let holding = run("holding");
    assert!(!holding[0].stages.apf.pivoting && holding[1].stages.apf.pivoting);
    // The thesis's experiments repel the TCP only; the others take the configured mode.
    assert_eq!(base.apf.repulsion, RepulsionMode::WholeBody);
    for thesis in ["tracking", "tracking-repulsion", "pickplace"] {
        assert!(run(thesis)
            .iter()
            .all(|r| r.stages.apf.repulsion == RepulsionMode::Tcp));
    }
    assert!(holding[..3]
        .iter()
        .all(|r| r.stages.apf.repulsion == RepulsionMode::Tcp));
    assert_eq!(holding[3].stages.apf.repulsion, RepulsionMode::WholeBody);
    let link = run("link-aimed");
    assert_eq!(link[0].stages.apf.repulsion, RepulsionMode::Tcp);
    assert_eq!(link[1].stages.apf.repulsion, RepulsionMode::WholeBody);
    assert_eq!(
        link[0].stages.camera.operator,
        link[1].stages.camera.operator
    );
    assert_eq!(holding[0].stages.task.waypoints.len(), 1);
    let repulsion = run("tracking-repulsion");
    assert_eq!(repulsion[0].stages.camera.operator.path.len(), 4);
    assert_eq!(repulsion[1].stages.camera.operator.path.len(), 8);
    let pickplace = run("pickplace");
    assert!(pickplace[0].stages.camera.operator.path.is_empty());
    assert!(matches!(
        pickplace[1].stages.camera.operator.shape,
        OperatorShape::Sphere { .. }
    ));
    assert!(pickplace[2].stages.camera.operator.repeat);
    // Near-singular pick & place: placed at 95 % of the reach, 30 % and 100 % speed.
    for (name, speed) in [("reach-30", 0.3), ("reach-100", 1.0)] {
        let reach = run(name);
        assert!(reach.iter().all(|r| r.stages.task.speed_scale == speed));
        assert!(reach[0].stages.camera.operator.path.is_empty());
        assert_eq!(reach[1].stages.camera.operator.path.len(), 1);
        let person = &reach[2].stages.camera.operator;
        assert!(person.repeat && matches!(person.shape, OperatorShape::Person { .. }));
        let place = &reach[0].stages.task.waypoints[4];
        assert_eq!(place.name, "place");
        // Beyond the default place, the far side of the stretched set's 95 %.
        let r = place.position[0].hypot(place.position[1]);
        assert!(r > 1.0, "place at {r} m from the base axis");
    }
    assert!(matches!(
        scenarios.runs("walking"),
        Err(ScenarioBuildError::Unknown(_))
    ));
}

#[test]
fn the_seed_and_only_the_seed_draws_the_random_paths() {
    let mut base = base();
    base.scenario.random_runs = 20;
    let paths = |controller, seed| {
        Scenarios::new(&base, options(controller, seed))
            .unwrap()
            .runs("random")
            .unwrap()
            .into_iter()
            .map(|r| (r.stages.camera.operator, r.stages.task.waypoints))
            .collect::<Vec<_>>()
    };
    let a = paths(ControllerKind::Dapf, 4);
    // Both controllers face the same obstacles.
    assert_eq!(a, paths(ControllerKind::Dls, 4));
    let b = paths(ControllerKind::Dapf, 5);
    assert_eq!(a.len(), 20);
    for (x, y) in a.iter().zip(&b) {
        assert_ne!(x, y);
    }
    // Within one seed, every run differs from every other.
    for i in 0..a.len() {
        for j in 0..i {
            assert_ne!(a[i], a[j], "runs {i} and {j}");
        }
    }
}

#[test]
fn bad_options_are_refused() {
    let mut o = options(ControllerKind::Dapf, 1);
    o.cycles = 0;
    assert!(matches!(
        Scenarios::new(&base(), o),
        Err(ScenarioBuildError::Cycles(0))
    ));
}

#[test]
fn dapf_and_dls_compared_on_a_short_hold() {
    let base = base();
    let mut rows = Vec::new();
    for controller in [ControllerKind::Dls, ControllerKind::Dapf] {
        let mut spec = Scenarios::new(&base, options(controller, 1))
            .unwrap()
            .runs("holding")
            .unwrap()
            .remove(0);
        spec.duration_s = 6.0;
        let trace = Runner::new(&spec).unwrap().run(|_| {}).unwrap();
        let m = Metrics::from_trace(&trace, &spec.stages.scenario.thresholds);
        // The sphere reached the arm's neighbourhood in both runs.
        assert!(
            m.min_separation_m < 0.3,
            "{controller:?}: {}",
            m.min_separation_m
        );
        assert!(trace.samples.iter().any(|s| s.repelling));
        rows.push((controller, m));
    }
    println!("holding/pivoting-off, first 6 s:");
    for (c, m) in &rows {
        println!(
            "  {c:?}: min separation {:.4} m, below safety {:.3} s, protective stops {}",
            m.min_separation_m, m.time_below_safety_s, m.protective_stops.events
        );
    }
}

#[test]
fn random_spheres_come_at_their_speed_and_stop_short_of_the_unmoved_arm() {
    let mut base = base();
    base.scenario.random_runs = 30;
    let runs = Scenarios::new(&base, options(ControllerKind::Dapf, 2))
        .unwrap()
        .runs("random")
        .unwrap();
    let model = dapf_pipeline::load_model(&base.robot, None).unwrap();
    let mut speeds = Vec::new();
    for r in &runs {
        let op = &r.stages.camera.operator;
        let task = dapf_driver::Task::new(&model, &r.stages.task, &r.stages.driver).unwrap();
        let mut body = dapf_scenario::robot_body(&model, &r.stages).unwrap();
        let arm = body.update(&task.joint_waypoints()[1]).to_vec();
        let mut sphere = Operator::new(op).unwrap();
        // Arrived and about to leave: 0.1-0.3 m of surface gap to the arm as it was.
        for w in &op.path[1..3] {
            let gap = dapf_scene::min_separation(&arm, sphere.shapes_at(op.start_s + w.t_s));
            assert!((0.095..=0.305).contains(&gap), "{}: gap {gap}", r.name);
        }
        let p = |k: usize| nalgebra::Vector3::from(op.path[k].position);
        let speed = (p(1) - p(0)).norm() / (op.path[1].t_s - op.path[0].t_s);
        assert!((0.1..=1.0).contains(&speed), "{}: {speed} m/s", r.name);
        speeds.push(speed);
        // The run lasts until the sphere has left.
        assert!(r.duration_s >= op.start_s + op.path[3].t_s, "{}", r.name);
    }
    // The speeds spread over the range.
    let (lo, hi) = speeds
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(l, h), &v| (l.min(v), h.max(v)));
    assert!(lo < 0.3 && hi > 0.8, "{lo}..{hi}");
}

#[test]
fn pickplace_runs_with_an_offset_tilted_tool_and_measures_its_tcp() {
    // Issue 16: a gripper 0.05 m off the flange axis, 0.15 m out, turned 30° about y.
    let mut base = base();
    base.task.tool = Some(dapf_driver::ToolConfig {
        xyz: [0.05, 0.0, 0.15],
        rpy: [0.0, 30f64.to_radians(), 0.0],
    });
    let o = Options {
        cycles: 1,
        ..options(ControllerKind::Dapf, 1)
    };
    let spec = Scenarios::new(&base, o)
        .unwrap()
        .runs("pickplace")
        .unwrap()
        .remove(0);
    assert_eq!(spec.name, "pickplace/none");
    let trace = Runner::new(&spec).unwrap().run(|_| {}).unwrap();
    let m = Metrics::from_trace(&trace, &spec.stages.scenario.thresholds);
    assert_eq!(m.loops_completed, 1, "{m:?}");
    assert_eq!(m.joint_limit_violations, 0);
    assert!(m.final_tcp_error_m < 0.01, "{}", m.final_tcp_error_m);
    // The trace's TCP is the tool's: it reaches every waypoint, where the flange stays
    // about 0.16 m away.
    let model = dapf_pipeline::load_model(&base.robot, None).unwrap();
    let mut ws = dapf_kinematics::Workspace::new(&model);
    for (i, w) in spec.stages.task.waypoints.iter().enumerate() {
        let target = nalgebra::Vector3::from(w.position);
        let nearest = trace
            .samples
            .iter()
            .filter(|s| s.waypoint == i + 1)
            .min_by(|a, b| {
                let d = |s: &&dapf_report::Sample| (nalgebra::Vector3::from(s.tcp) - target).norm();
                d(a).total_cmp(&d(b))
            })
            .unwrap();
        let tcp_gap = (nalgebra::Vector3::from(nearest.tcp) - target).norm();
        assert!(
            tcp_gap < 5e-3,
            "{}: the TCP came within {tcp_gap} m",
            w.name
        );
        dapf_kinematics::forward_kinematics(&model, &mut ws, &nearest.q).unwrap();
        let flange_gap = (ws.tcp().translation.vector - target).norm();
        assert!(flange_gap > 0.15, "{}: flange {flange_gap} m", w.name);
    }
}
