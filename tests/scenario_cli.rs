//! `dapf scenario` as a user runs it: determinism of the written metrics, the seed's effect
//! on the random scenario, and errors that name the bad argument or key.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn scenario(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_dapf"))
        .arg("scenario")
        .args(args)
        .current_dir(root())
        .output()
        .unwrap()
}

fn ok(out: &Output) -> String {
    assert!(
        out.status.success(),
        "stdout:\n{}\nstderr:\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// A scratch directory under the target dir, emptied.
fn scratch(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

/// config/default.toml with short random runs.
fn short_config(dir: &Path) -> PathBuf {
    let text = std::fs::read_to_string(root().join("config/default.toml")).unwrap();
    let path = dir.join("short.toml");
    let short = text
        .replacen("\nrandom_runs = 100 ", "\nrandom_runs = 2 ", 1)
        .replacen("\nrandom_duration_s = 6.0", "\nrandom_duration_s = 3.5", 1);
    assert!(short.contains("\nrandom_runs = 2 ") && short.contains("\nrandom_duration_s = 3.5"));
    std::fs::write(&path, short).unwrap();
    path
}

fn metrics(out: &Path, run: &str) -> Vec<u8> {
    std::fs::read(out.join(run).join("dapf/metrics.json"))
        .unwrap_or_else(|e| panic!("{run}/dapf/metrics.json: {e}"))
}

#[test]
fn same_seed_same_metrics_other_seed_other_random_paths() {
    let dir = scratch("scenario_seed");
    let cfg = short_config(&dir);
    let cfg = cfg.to_str().unwrap();
    let mut outs = Vec::new();
    for (tag, seed) in [("a", "5"), ("b", "5"), ("c", "6")] {
        let out = dir.join(tag);
        let stdout = ok(&scenario(&[
            "random",
            "--controller",
            "dapf",
            "--seed",
            seed,
            "-c",
            cfg,
            "--jobs",
            "2",
            "--out",
            out.to_str().unwrap(),
        ]));
        // One summary line per run.
        assert_eq!(stdout.lines().count(), 2, "{stdout}");
        assert!(
            stdout.lines().all(|l| l.starts_with("random/00")),
            "{stdout}"
        );
        for f in ["metrics.json", "timing.json"] {
            assert!(out.join("random/000/dapf").join(f).is_file(), "{f}");
        }
        outs.push(out);
    }
    for run in ["random/000", "random/001"] {
        let (a, b, c) = (
            metrics(&outs[0], run),
            metrics(&outs[1], run),
            metrics(&outs[2], run),
        );
        assert_eq!(a, b, "{run}: the same seed gave different metrics.json");
        assert_ne!(a, c, "{run}: another seed gave the same metrics.json");
    }
}

#[test]
fn bad_arguments_and_keys_are_named() {
    let out = scenario(&["walking"]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("walking") && err.contains("tracking-repulsion"),
        "{err}"
    );

    let out = scenario(&["holding", "--controller", "pid"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--controller"));

    let out = scenario(&["pickplace", "--cycles", "0"]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--cycles"));

    let dir = scratch("scenario_bad_key");
    for (section, key) in [
        (
            "[scenario]\nperception_delay_frames = 99\n",
            "scenario.perception_delay_frames",
        ),
        (
            "[scenario]\nsafety_distance_m = -1.0\n",
            "scenario.safety_distance_m",
        ),
        ("[scenario]\nunknown_key = 1\n", "unknown_key"),
        ("[apf]\nrho_m = -1.0\n", "apf.rho_m"),
    ] {
        let cfg = dir.join("bad.toml");
        std::fs::write(&cfg, section).unwrap();
        let out = scenario(&["holding", "-c", cfg.to_str().unwrap()]);
        assert_eq!(out.status.code(), Some(2), "{section}");
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(err.contains(key), "{section}: {err}");
    }
}

#[test]
fn a_scene_file_runs_into_its_out_dir_and_bad_keys_name_file_and_line() {
    let dir = scratch("scenario_run");
    let out = dir.join("right");
    let stdout = ok(&scenario(&[
        "run",
        "examples/scenario/sphere_from_the_right.toml",
        "--controller",
        "dls",
        "--seed",
        "3",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(stdout.starts_with("sphere_from_the_right "), "{stdout}");
    // Metrics and plots straight in --out.
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    for f in [
        "timing.json",
        "separation.svg",
        "tcp_displacement.png",
        "joints.svg",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }
    // [run]: 9 s, holding home (no task loop).
    assert_eq!(m["duration_s"], 9.0, "{text}");
    assert_eq!(m["loops_completed"], 0, "{text}");
    // The sphere came within the APF's range of the tool, which is the nearest part.
    let (body, tool) = (
        m["min_separation_m"].as_f64().unwrap(),
        m["min_tcp_separation_m"].as_f64().unwrap(),
    );
    assert!(body > 0.0 && body < 0.4 && tool >= body, "{text}");
    assert!(m["final_tcp_error_m"].as_f64().unwrap() < 0.01, "{text}");

    // An unknown key: the file, its line and the dotted key.
    let bad = dir.join("bad.toml");
    std::fs::write(
        &bad,
        "[run]\nduration_s = 2.0\n\n[camera.operator]\nstart_s = 1.0\ncolour = 3\n",
    )
    .unwrap();
    let out = scenario(&["run", bad.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains(&format!(
            "{}:6:1: camera.operator.colour: unknown key (allowed: ",
            bad.display()
        )),
        "{err}"
    );
    // `[run]` is required, and its duration checked.
    std::fs::write(&bad, "[run]\nduration_s = 0.0\n").unwrap();
    let out = scenario(&["run", bad.to_str().unwrap(), "--out", dir.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !out.status.success() && err.contains("run.duration_s = 0"),
        "{err}"
    );
    // `run` needs its file.
    let out = scenario(&["run"]);
    assert_eq!(out.status.code(), Some(2));
}

#[test]
fn the_pick_and_place_loop_runs_with_an_offset_tilted_gripper() {
    // examples/scenario/gripper_pick_place.toml: task.tool 0.05 m off the flange axis,
    // 0.15 m out, 30° about y; the task loop once, no obstacle.
    let dir = scratch("scenario_gripper");
    let out = dir.join("gripper");
    let stdout = ok(&scenario(&[
        "run",
        "examples/scenario/gripper_pick_place.toml",
        "--controller",
        "dapf",
        "--out",
        out.to_str().unwrap(),
    ]));
    assert!(stdout.starts_with("gripper_pick_place "), "{stdout}");
    let text = std::fs::read_to_string(out.join("metrics.json")).unwrap();
    let m: serde_json::Value = serde_json::from_str(&text).unwrap();
    assert_eq!(m["loops_completed"], 1, "{text}");
    assert_eq!(m["joint_limit_violations"], 0, "{text}");
    assert_eq!(m["protective_stops"]["events"], 0, "{text}");
    // The TCP (the gripper's) followed its reference.
    assert!(m["final_tcp_error_m"].as_f64().unwrap() < 0.01, "{text}");
    assert!(
        m["tcp_max_displacement_m"].as_f64().unwrap() < 0.02,
        "{text}"
    );
}
