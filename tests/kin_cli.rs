//! `dapf kin` as a user runs it: the real binary, its JSON shapes, its errors, and every
//! example in the README.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};

use serde_json::Value;

fn dapf() -> &'static str {
    env!("CARGO_BIN_EXE_dapf")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn run(args: &[&str], stdin: &str) -> Output {
    let mut child = Command::new(dapf())
        .args(args)
        .current_dir(root())
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn dapf");
    // Written from a thread: a large input would otherwise fill the pipes both ways.
    let mut pipe = child.stdin.take().unwrap();
    let input = stdin.to_owned();
    let writer = std::thread::spawn(move || pipe.write_all(input.as_bytes()));
    let out = child.wait_with_output().unwrap();
    writer.join().unwrap().unwrap();
    out
}

fn json_lines(out: &Output) -> Vec<Value> {
    assert!(
        out.status.success(),
        "exit {:?}: {}",
        out.status,
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout.clone())
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per line"))
        .collect()
}

fn numbers(v: &Value) -> Vec<f64> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect()
}

const Q: &str = "0.3,-1.2,1.4,-1.0,1.2,0.5";

#[test]
fn fk_json_shape_and_stdin_batch() {
    let one = json_lines(&run(&["kin", "fk", "--json", "--q", Q], ""));
    assert_eq!(one.len(), 1);
    let o = &one[0];
    assert_eq!(numbers(&o["q"]), vec![0.3, -1.2, 1.4, -1.0, 1.2, 0.5]);
    assert_eq!(numbers(&o["tcp"]["position"]).len(), 3);
    let rot = o["tcp"]["rotation"].as_array().unwrap();
    assert_eq!(rot.len(), 3);
    assert!(rot.iter().all(|r| numbers(r).len() == 3));
    assert_eq!(numbers(&o["decoupling_point"]).len(), 3);
    let batch = json_lines(&run(
        &["kin", "fk", "--json"],
        "[0.3,-1.2,1.4,-1.0,1.2,0.5]\n\n[0,0,0,0,0,0]\n[1,1,1,1,1,1]\n",
    ));
    assert_eq!(batch.len(), 3, "one object per non-empty input line");
    assert_eq!(batch[0], one[0]);
    // q = 0: the pendant's zero pose.
    let p = numbers(&batch[1]["tcp"]["position"]);
    for (a, b) in p.iter().zip([-1.18425, -0.2907, 0.06085]) {
        assert!((a - b).abs() < 1e-12);
    }
}

#[test]
fn ik_round_trips_through_fk() {
    let fk = json_lines(&run(&["kin", "fk", "--json", "--q", Q], ""));
    let pose = serde_json::json!({
        "position": fk[0]["tcp"]["position"],
        "rotation": fk[0]["tcp"]["rotation"],
    });
    let ik = json_lines(&run(&["kin", "ik", "--json"], &format!("{pose}\n")));
    let sols = ik[0]["solutions"].as_array().unwrap();
    assert_eq!(sols.len(), 8);
    let input: String = sols.iter().map(|s| format!("{s}\n")).collect();
    for back in json_lines(&run(&["kin", "fk", "--json"], &input)) {
        let (p, q) = (
            numbers(&back["tcp"]["position"]),
            numbers(&pose["position"]),
        );
        assert!(p.iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-9));
    }
}

#[test]
fn jacobian_and_singularity_shapes() {
    for model in ["decoupled", "tcp"] {
        let j = json_lines(&run(
            &["kin", "jacobian", "--json", "--model", model, "--q", Q],
            "",
        ));
        assert_eq!(j[0]["model"], model);
        let m = j[0]["matrix"].as_array().unwrap();
        assert_eq!(m.len(), 6);
        assert!(m.iter().all(|r| numbers(r).len() == 6));
        assert!(j[0]["det"].as_f64().unwrap().is_finite());
        if model == "decoupled" {
            // J12 = 0: the wrist joints do not move B.
            for r in &m[..3] {
                assert_eq!(&numbers(r)[3..], &[0.0, 0.0, 0.0]);
            }
        }
    }
    let s = json_lines(&run(&["kin", "singularity", "--json", "--q", Q], ""));
    let s = &s[0];
    for k in ["f_q3", "h_q2q3", "g_q5"] {
        assert!(s["factors"][k].as_f64().is_some(), "{k}");
    }
    assert_eq!(numbers(&s["d_sing"]).len(), 6);
    let det = s["det_j11"].as_f64().unwrap() * s["det_j22"].as_f64().unwrap();
    let j = json_lines(&run(&["kin", "jacobian", "--json", "--q", Q], ""));
    assert!((det - j[0]["det"].as_f64().unwrap()).abs() < 1e-12);
}

#[test]
fn study_json_shape() {
    let r = json_lines(&run(
        &[
            "kin",
            "singularity-study",
            "--json",
            "--samples",
            "500",
            "--seed",
            "3",
        ],
        "",
    ));
    let r = &r[0];
    assert_eq!(r["samples"], 500);
    assert_eq!(r["s0"].as_f64(), Some(1e-4));
    for set in ["f", "g", "h"] {
        for model in ["decoupled", "tcp"] {
            for k in ["singular_pct", "mean", "std", "max", "min"] {
                assert!(
                    r["sets"][set][model][k].as_f64().is_some(),
                    "{set} {model} {k}"
                );
            }
        }
        assert_eq!(
            r["sets"][set]["decoupled"]["singular_pct"].as_f64(),
            Some(100.0)
        );
    }
}

#[test]
fn urdf_file_and_builtin_agree() {
    let a = json_lines(&run(&["kin", "fk", "--json", "--q", Q], ""));
    let b = json_lines(&run(
        &[
            "kin",
            "fk",
            "--json",
            "--urdf",
            "config/robots/ur10e.urdf",
            "--q",
            Q,
        ],
        "",
    ));
    let (pa, pb) = (
        numbers(&a[0]["tcp"]["position"]),
        numbers(&b[0]["tcp"]["position"]),
    );
    assert!(pa.iter().zip(&pb).all(|(x, y)| (x - y).abs() < 1e-9));
}

#[test]
fn tool_offset_moves_the_tcp_along_the_flange_axis() {
    let a = json_lines(&run(&["kin", "fk", "--json", "--q", Q], ""));
    let b = json_lines(&run(
        &["kin", "fk", "--json", "--tool", "0,0,0.1", "--q", Q],
        "",
    ));
    let (pa, pb) = (
        numbers(&a[0]["tcp"]["position"]),
        numbers(&b[0]["tcp"]["position"]),
    );
    let z: Vec<f64> = a[0]["tcp"]["rotation"]
        .as_array()
        .unwrap()
        .iter()
        .map(|r| numbers(r)[2])
        .collect();
    for i in 0..3 {
        assert!((pb[i] - pa[i] - 0.1 * z[i]).abs() < 1e-12);
    }
}

/// The tool of issue 16: off joint 6's axis and turned about all three axes.
const TOOL: &str = "0.1,-0.04,0.2,0.3,0.5236,-1.1";

#[test]
fn ik_with_an_offset_tool_round_trips_a_thousand_random_poses_through_fk() {
    use rand::{Rng, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(16);
    let qs: Vec<[f64; 6]> = (0..1000)
        .map(|_| std::array::from_fn(|_| rng.random_range(-3.1..3.1)))
        .collect();
    let input: String = qs
        .iter()
        .map(|q| format!("{}\n", serde_json::json!(q)))
        .collect();
    let tool = ["--tool", TOOL];
    let poses = json_lines(&run(
        &[&["kin", "fk", "--json"][..], &tool].concat(),
        &input,
    ));
    assert_eq!(poses.len(), qs.len());
    let targets: String = poses.iter().map(|p| format!("{}\n", p["tcp"])).collect();
    let ik = json_lines(&run(
        &[&["kin", "ik", "--json"][..], &tool].concat(),
        &targets,
    ));
    assert_eq!(ik.len(), qs.len());
    // Every solution of every pose back through fk with the same tool.
    let mut solutions = String::new();
    let mut owner = Vec::new();
    for (k, line) in ik.iter().enumerate() {
        assert!(line.get("error").is_none(), "pose {k}: {line}");
        let sols = line["solutions"].as_array().unwrap();
        assert!(!sols.is_empty(), "pose {k}");
        // The configuration the pose came from is among them.
        assert!(
            sols.iter().any(|s| numbers(s)
                .iter()
                .zip(&qs[k])
                .all(|(a, b)| (a - b).abs() < 1e-6)),
            "pose {k}: {:?} not among {sols:?}",
            qs[k]
        );
        for s in sols {
            solutions.push_str(&format!("{s}\n"));
            owner.push(k);
        }
    }
    let back = json_lines(&run(
        &[&["kin", "fk", "--json"][..], &tool].concat(),
        &solutions,
    ));
    assert_eq!(back.len(), owner.len());
    let mut worst: f64 = 0.0;
    for (b, &k) in back.iter().zip(&owner) {
        let target = &poses[k]["tcp"];
        let rows = |v: &Value| -> Vec<f64> {
            v["rotation"]
                .as_array()
                .unwrap()
                .iter()
                .flat_map(numbers)
                .collect()
        };
        let d = numbers(&b["tcp"]["position"])
            .iter()
            .zip(numbers(&target["position"]))
            .chain(rows(&b["tcp"]).iter().zip(rows(target)))
            .map(|(x, y)| (x - y).abs())
            .fold(0.0, f64::max);
        worst = worst.max(d);
    }
    assert!(worst < 1e-6, "worst pose error {worst:e}");
    // Most poses keep all eight branches: the tool did not cost solutions.
    assert!(owner.len() > 6 * qs.len(), "{} solutions", owner.len());
}

#[test]
fn ik_takes_the_rotation_or_the_rpy_that_fk_printed() {
    let text = String::from_utf8(run(&["kin", "fk", "--tool", TOOL, "--q", Q], "").stdout).unwrap();
    // The rows after "tcp": position, three rotation rows and rpy, 5 decimals each.
    let printed: Vec<Vec<f64>> = text
        .lines()
        .skip(1)
        .take(5)
        .map(|l| {
            let inner = &l[l.find('[').unwrap() + 1..l.find(']').unwrap()];
            inner
                .split(',')
                .map(|t| t.trim().parse().unwrap())
                .collect()
        })
        .collect();
    let q: Vec<f64> = Q.split(',').map(|t| t.parse().unwrap()).collect();
    for pose in [
        serde_json::json!({"position": printed[0], "rotation": &printed[1..4]}),
        serde_json::json!({"position": printed[0], "rpy": printed[4]}),
    ] {
        let out = run(
            &[
                "kin",
                "ik",
                "--json",
                "--tool",
                TOOL,
                "--pose",
                &pose.to_string(),
            ],
            "",
        );
        let line = json_lines(&out).remove(0);
        let sols = line["solutions"].as_array().unwrap();
        // 5 decimals of the pose move the solution by about 1e-5 rad.
        assert!(
            sols.iter()
                .any(|s| numbers(s).iter().zip(&q).all(|(a, b)| (a - b).abs() < 1e-4)),
            "{pose}: {sols:?}"
        );
    }
}

#[test]
fn an_offset_tool_keeps_the_decoupled_model() {
    // Issue 16 item 1: the stock UR10e with a gripper off the flange axis.
    let plain = json_lines(&run(&["kin", "fk", "--json", "--q", Q], ""));
    for cmd in ["fk", "jacobian", "singularity"] {
        let tooled = json_lines(&run(
            &["kin", cmd, "--json", "--tool", "0.1,0,0.2", "--q", Q],
            "",
        ));
        if cmd == "fk" {
            // B belongs to the arm, not to the tool.
            assert_eq!(tooled[0]["decoupling_point"], plain[0]["decoupling_point"]);
        }
    }
    let text =
        String::from_utf8(run(&["kin", "fk", "--tool", "0.1,0,0.2", "--q", Q], "").stdout).unwrap();
    assert!(text.contains("|BE| = 0.16718 m"), "{text}");
}

fn fails(args: &[&str], stdin: &str, code: i32, message: &str) {
    let out = run(args, stdin);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
    assert!(err.contains(message), "{args:?}: '{err}' lacks '{message}'");
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_input_gives_clear_errors() {
    fails(
        &["kin", "fk", "--q", "1,2"],
        "",
        2,
        "expected 6 joint values, got 2",
    );
    fails(&["kin", "fk", "--q", "1,2,x"], "", 2, "'x' is not a number");
    fails(
        &["kin", "fk"],
        "[0,0,0,0,0,0]\n[1,2,3]\n",
        2,
        "stdin line 2",
    );
    fails(
        &["kin", "fk"],
        "not json\n",
        2,
        "stdin line 1: expected a JSON array",
    );
    fails(
        &["kin", "fk", "--robot", "ur99", "--q", Q],
        "",
        2,
        "unknown robot 'ur99'",
    );
    fails(
        &["kin", "fk", "--urdf", "/nonexistent.urdf", "--q", Q],
        "",
        2,
        "/nonexistent.urdf",
    );
    fails(&["kin", "ik", "--pose", "{}"], "", 2, "--pose: expected");
    // Not a rotation: bad input (exit 2), not "no IK solution" (exit 1).
    fails(
        &[
            "kin",
            "ik",
            "--pose",
            r#"{"position":[0.5,0,0.5],"rotation":[[1,1,0],[0,1,0],[0,0,1]]}"#,
        ],
        "",
        2,
        "--pose: \"rotation\" is not a rotation matrix: its orthonormality error (largest of \
         |RᵀR − I| and |det R − 1|) is 1.00e0, beyond the tolerance 1e-3",
    );
    fails(
        &["kin", "ik"],
        "{\"position\":[0.5,0,0.5],\"rpy\":[0,0,0],\"rotation\":[[1,0,0],[0,1,0],[0,0,1]]}\n",
        2,
        "stdin line 1: the pose has both \"rotation\" and \"rpy\": give one",
    );
    fails(
        &["kin", "ik", "--pose", r#"{"position":[0.5,0,0.5]}"#],
        "",
        2,
        "--pose: the pose has neither \"rotation\" nor \"rpy\"",
    );
    // Joint values outside the limits (degrees by mistake): exit 2, naming the joint.
    fails(
        &["kin", "fk", "--q", "0,-90,90,0,0,0"],
        "",
        2,
        "--q: joint values for ur10e: q[1] (joint 'joint_2') = -90 rad lies outside its \
         limits [-6.283185, 6.283185] rad; radians expected (-90 degrees would be -1.570796 rad)",
    );
    fails(
        &["kin", "singularity"],
        "[0,0,0,0,0,0]\n[0,0,0,0,0,6.3]\n",
        2,
        "stdin line 2: joint values for ur10e: q[5] (joint 'joint_6') = 6.3 rad lies outside",
    );
    // An unreachable pose: exit 1, the line still printed with its reason.
    let out = run(
        &["kin", "ik", "--json"],
        "{\"position\":[3,0,0],\"rotation\":[[1,0,0],[0,1,0],[0,0,1]]}\n",
    );
    assert_eq!(out.status.code(), Some(1));
    let v: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["solutions"].as_array().unwrap().len(), 0);
    assert!(v["error"].as_str().unwrap().contains("unreachable"));
}

/// Compares two outputs token by token, numbers within a relative 1e-6 (absolute 1e-12),
/// so round-off in the last digits of 1e-17-sized determinants does not fail the test.
fn same_output(expected: &str, got: &str) -> bool {
    let (e, g): (Vec<&str>, Vec<&str>) = (
        expected.split_whitespace().collect(),
        got.split_whitespace().collect(),
    );
    e.len() == g.len()
        && e.iter().zip(&g).all(|(a, b)| {
            let strip = |s: &str| s.trim_matches(|c| "[],".contains(c)).to_string();
            match (strip(a).parse::<f64>(), strip(b).parse::<f64>()) {
                (Ok(x), Ok(y)) => (x - y).abs() <= 1e-12 + 1e-6 * x.abs().max(y.abs()),
                _ => a == b,
            }
        })
}

#[test]
fn readme_examples_run_as_shown() {
    let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
    let bin_dir = Path::new(dapf()).parent().unwrap();
    let path = format!("{}:{}", bin_dir.display(), std::env::var("PATH").unwrap());
    let mut examples = 0;
    let mut in_block = false;
    let mut current: Option<(String, String)> = None;
    let check = |cmd: &str, expected: &str| {
        let out = Command::new("sh")
            .arg("-c")
            .arg(cmd)
            .current_dir(root())
            .env("PATH", &path)
            .output()
            .unwrap();
        assert!(out.status.success(), "README: `{cmd}` failed: {:?}", out);
        let got = String::from_utf8_lossy(&out.stdout);
        assert!(
            same_output(expected, &got),
            "README: `{cmd}`\n--- shown:\n{expected}\n--- got:\n{got}"
        );
    };
    for line in readme.lines() {
        if line.starts_with("```console") {
            in_block = true;
            continue;
        }
        if in_block && line.starts_with("```") {
            in_block = false;
            if let Some((c, e)) = current.take() {
                check(&c, &e);
                examples += 1;
            }
            continue;
        }
        if !in_block {
            continue;
        }
        if let Some(cmd) = line.strip_prefix("$ ") {
            if let Some((c, e)) = current.take() {
                check(&c, &e);
                examples += 1;
            }
            current = Some((cmd.to_string(), String::new()));
        } else if let Some((_, e)) = current.as_mut() {
            e.push_str(line);
            e.push('\n');
        }
    }
    assert!(examples >= 5, "found only {examples} README examples");
}

/// `task.home` of the default configuration.
const HOME: &str = "1.5707963267948966,-1.5707963267948966,1.5707963267948966,\
                    -1.5707963267948966,-1.5707963267948966,-3.141592653589793";

/// (name, a, b, radius) of every capsule of a `kin body --json` line.
fn capsules(line: &Value) -> Vec<(String, Vec<f64>, Vec<f64>, f64)> {
    line["capsules"]
        .as_array()
        .unwrap()
        .iter()
        .map(|c| {
            (
                c["name"].as_str().unwrap().to_owned(),
                numbers(&c["a"]),
                numbers(&c["b"]),
                c["radius_m"].as_f64().unwrap(),
            )
        })
        .collect()
}

fn same_capsules(x: &Value, y: &Value, what: &str) {
    let (cx, cy) = (capsules(x), capsules(y));
    assert_eq!(cx.len(), cy.len(), "{what}");
    for (a, b) in cx.iter().zip(&cy) {
        assert_eq!(a.0, b.0, "{what}");
        let d =
            a.1.iter()
                .zip(&b.1)
                .chain(a.2.iter().zip(&b.2))
                .map(|(p, q)| (p - q).abs())
                .fold((a.3 - b.3).abs(), f64::max);
        assert!(d < 1e-9, "{what}: capsule {} differs by {d}", a.0);
    }
    let (px, py) = (
        x["control_points"].as_array().unwrap(),
        y["control_points"].as_array().unwrap(),
    );
    assert_eq!(px.len(), py.len(), "{what}");
    for (p, q) in px.iter().zip(py) {
        assert_eq!((&p["link"], &p["tcp"]), (&q["link"], &q["tcp"]), "{what}");
        let d = numbers(&p["position"])
            .iter()
            .zip(numbers(&q["position"]))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(d < 1e-9, "{what}: control point differs by {d}");
        assert!((p["radius_m"].as_f64().unwrap() - q["radius_m"].as_f64().unwrap()).abs() < 1e-12);
    }
}

#[test]
fn body_places_the_ur10e_links_at_the_published_offsets() {
    let line = json_lines(&run(&["kin", "body", "--json", "--q", HOME], "")).remove(0);
    let caps = capsules(&line);
    let get = |name: &str| caps.iter().find(|c| c.0 == name).unwrap().clone();
    // At task.home the shoulder-lift axis is base +x through (0, 0, d1 = 0.1807) and the
    // elbow axis base +x through (0, 0, 0.1807 + 0.6127); UR publishes shoulder_offset
    // 0.1762 and elbow_offset 0.0393 along them.
    let (_, a, b, r) = get("upper_arm");
    for p in [&a, &b] {
        assert!((p[0] - 0.1762).abs() <= 0.002, "upper arm {p:?}");
    }
    assert!((a[2] - 0.1807).abs() < 1e-9 && (b[2] - 0.7934).abs() < 1e-9);
    assert_eq!(r, 0.075);
    let (_, a, b, _) = get("forearm");
    for p in [&a, &b] {
        assert!((p[0] - 0.0393).abs() <= 0.002, "forearm {p:?}");
        assert!((p[2] - 0.7934).abs() < 1e-9, "forearm {p:?}");
    }
    // The default layout: [0, 5, 5, 1, 1, 1] and the TCP, last (wrist 3's point, at the
    // flange, is the TCP's).
    let cps = line["control_points"].as_array().unwrap();
    assert_eq!(cps.len(), 13);
    assert!(cps[..12].iter().all(|c| c["tcp"] == false));
    assert_eq!(
        (cps[12]["tcp"].clone(), cps[12]["link"].clone()),
        (true.into(), 5.into())
    );
    for c in &cps[..5] {
        assert_eq!(c["link"], 1);
        assert!((numbers(&c["position"])[0] - 0.1762).abs() < 1e-9);
        assert_eq!(c["radius_m"], 0.075);
    }
    let few = json_lines(&run(
        &[
            "kin",
            "body",
            "--json",
            "--per-link",
            "1,1,1,0,0,0",
            "--no-tcp",
            "--q",
            HOME,
        ],
        "",
    ));
    assert_eq!(few[0]["control_points"].as_array().unwrap().len(), 3);
    // Text: one row per capsule.
    let text = String::from_utf8(run(&["kin", "body", "--q", HOME], "").stdout).unwrap();
    assert!(text.contains("upper_arm   link 1  [  0.17620"), "{text}");
    assert!(text.contains("tcp (link 5)"), "{text}");
}

#[test]
fn body_from_urdf_collision_cylinders_equals_the_builtin() {
    let q = "0.3,-1.2,1.4,-1.0,1.2,0.5";
    for name in ["ur10e", "ur3e", "supsi"] {
        let builtin = json_lines(&run(
            &["kin", "body", "--json", "--robot", name, "--q", q],
            "",
        ));
        let export = run(&["kin", "body", "--robot", name, "--export-urdf"], "");
        assert!(export.status.success());
        let path =
            std::env::temp_dir().join(format!("dapf-body-{name}-{}.urdf", std::process::id()));
        std::fs::write(&path, &export.stdout).unwrap();
        let path_str = path.to_str().unwrap();
        let back = json_lines(&run(
            &["kin", "body", "--json", "--urdf", path_str, "--q", q],
            "",
        ));
        same_capsules(&builtin[0], &back[0], &format!("{name} exported"));
        std::fs::remove_file(&path).unwrap();
    }
    let builtin = json_lines(&run(&["kin", "body", "--json", "--q", q], ""));
    let hand = json_lines(&run(
        &[
            "kin",
            "body",
            "--json",
            "--urdf",
            "config/robots/ur10e.urdf",
            "--q",
            q,
        ],
        "",
    ));
    same_capsules(&builtin[0], &hand[0], "config/robots/ur10e.urdf");
}

#[test]
fn body_refuses_meshes_naming_the_file_and_link() {
    let text = std::fs::read_to_string(root().join("config/robots/ur10e.urdf"))
        .unwrap()
        .replace(
            r#"<cylinder radius="0.065" length="0.57155"/>"#,
            r#"<mesh filename="package://ur_description/meshes/ur10e/collision/forearm.stl"/>"#,
        );
    let path = std::env::temp_dir().join(format!("dapf-body-mesh-{}.urdf", std::process::id()));
    std::fs::write(&path, text).unwrap();
    let out = run(
        &["kin", "body", "--urdf", path.to_str().unwrap(), "--q", Q],
        "",
    );
    std::fs::remove_file(&path).unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "{}: link 'forearm_link': collision mesh \
             'package://ur_description/meshes/ur10e/collision/forearm.stl' is not supported \
             (meshes are not loaded)",
            path.display()
        )),
        "{err}"
    );
}
