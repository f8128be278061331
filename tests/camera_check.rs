//! `dapf camera check`, live: `dapf start` on `config/two-cameras.toml` (with its own state
//! directory and iceoryx2 prefix). The test proves that
//!
//! - with the configuration the instance runs, both cameras see the robot where the
//!   configuration puts it (overlap ≥ 0.8, exit 0, `--json` rows);
//! - with a copy of that configuration (same `[supervisor]`, so the same instance) whose
//!   side camera is moved by 0.15 m and turned by 3°, the side camera's overlap drops
//!   (< 0.5) and the check fails (exit 1) naming `[cameras.side]`, the front camera still
//!   passing; moved by 0.15 m alone, it fails too;
//! - `--camera nope` is bad input (exit 2) naming the cameras, and so is `dapf camera
//!   record` without `--camera` on this two-camera file, while `--camera front` records.

mod common;

use std::process::{Command, Output};

use common::system::shipped_config_with;
use common::{run_with_watchdog, text, Instance, DAPF};
use serde_json::Value;

/// Only `[supervisor]` is templated: the test writes `config/two-cameras.toml` itself.
const CONFIG: &str = "[supervisor]\nstate_dir = \"{state}\"\niceoryx2_prefix = \"{prefix}\"\n";
const NAMES: [&str; 6] = common::system::TWO_CAMERA_PROCESSES;

fn all_healthy(status: &Value) -> bool {
    NAMES
        .iter()
        .all(|n| Instance::row(status, n)["state"] == "healthy")
}

/// `dapf ARGS` (no `-c` added).
fn dapf(args: &[&str]) -> Output {
    run_with_watchdog(Command::new(DAPF).args(args))
}

/// The `--json` rows by camera: (overlap, predicted, matched, ok).
fn rows(out: &Output) -> Vec<(String, f64, u64, u64, bool)> {
    let json: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "not JSON ({e}): {}\n{}",
            text(&out.stdout),
            text(&out.stderr)
        )
    });
    json.as_array()
        .expect("an array")
        .iter()
        .map(|r| {
            (
                r["camera"].as_str().expect("camera").to_owned(),
                r["overlap"].as_f64().expect("overlap"),
                r["predicted_px"].as_u64().expect("predicted_px"),
                r["matched_px"].as_u64().expect("matched_px"),
                r["ok"].as_bool().expect("ok"),
            )
        })
        .collect()
}

fn overlap_of(rows: &[(String, f64, u64, u64, bool)], camera: &str) -> f64 {
    rows.iter()
        .find(|r| r.0 == camera)
        .unwrap_or_else(|| panic!("no row {camera} in {rows:?}"))
        .1
}

/// `text` (a configuration) with `[cameras.side]` moved by `shift_m` along the base's y axis
/// (across the side camera's image) and turned by `turn_deg` about the base's z axis.
fn side_moved(text: &str, shift_m: f64, turn_deg: f64) -> String {
    let mut doc: toml::Table = text.parse().expect("config TOML");
    let side = doc["cameras"]["side"].as_table().expect("[cameras.side]");
    let position: Vec<f64> = side["position"]
        .as_array()
        .expect("position")
        .iter()
        .map(|v| v.as_float().expect("float"))
        .collect();
    let rotation: Vec<Vec<f64>> = side["rotation"]
        .as_array()
        .expect("rotation")
        .iter()
        .map(|row| {
            row.as_array()
                .expect("row")
                .iter()
                .map(|v| v.as_float().expect("float"))
                .collect()
        })
        .collect();
    let (s, c) = turn_deg.to_radians().sin_cos();
    let rz = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
    let turned: Vec<Vec<f64>> = (0..3)
        .map(|i| {
            (0..3)
                .map(|j| (0..3).map(|k| rz[i][k] * rotation[k][j]).sum())
                .collect()
        })
        .collect();
    let moved = [position[0], position[1] + shift_m, position[2]];
    let side = doc
        .get_mut("cameras")
        .and_then(|c| c.get_mut("side"))
        .and_then(|s| s.as_table_mut())
        .expect("[cameras.side]");
    side.insert(
        "position".into(),
        toml::Value::try_from(moved).expect("position"),
    );
    side.insert(
        "rotation".into(),
        toml::Value::try_from(turned).expect("rotation"),
    );
    toml::to_string(&doc).expect("config as TOML")
}

#[test]
fn the_check_passes_the_running_cameras_and_catches_a_moved_one() {
    let it = Instance::new("camera_check");
    it.write_config(&shipped_config_with("two-cameras.toml", &it, ""));
    it.start();
    it.wait_for("all six processes healthy", all_healthy);

    // As configured: both cameras pass.
    let out = it.dapf(&["camera", "check", "--json"]);
    eprintln!("as configured:\n{}{}", text(&out.stdout), text(&out.stderr));
    let good = rows(&out);
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert_eq!(good.len(), 2, "{good:?}");
    for (camera, overlap, predicted, matched, ok) in &good {
        eprintln!("{camera}: overlap {overlap:.3} ({matched} of {predicted} px)");
        assert!(*overlap >= 0.8 && *ok && *predicted > 1000, "{good:?}");
    }
    let out = it.dapf(&["camera", "check"]);
    eprintln!("{}", text(&out.stdout));
    assert_eq!(out.status.code(), Some(0), "{}", text(&out.stderr));
    assert!(text(&out.stdout).contains("side: overlap"), "{out:?}");

    // The side camera moved in the file only: the check catches it.
    let configured = std::fs::read_to_string(&it.config).expect("config");
    let moved = it.dir.join("side-moved.toml");
    std::fs::write(&moved, side_moved(&configured, 0.15, -3.0)).expect("write moved config");
    let moved = moved.display().to_string();
    let out = dapf(&["camera", "check", "--json", "-c", &moved]);
    eprintln!(
        "side camera moved 0.15 m and turned 3 deg:\n{}{}",
        text(&out.stdout),
        text(&out.stderr)
    );
    let bad = rows(&out);
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    let (front, side) = (overlap_of(&bad, "front"), overlap_of(&bad, "side"));
    eprintln!("moved: front overlap {front:.3}, side overlap {side:.3}");
    assert!(front >= 0.8, "{bad:?}");
    assert!(side < 0.5, "{bad:?}");
    assert!(
        text(&out.stderr).contains("side") && text(&out.stderr).contains("[cameras.side]"),
        "{}",
        text(&out.stderr)
    );
    let shifted = it.dir.join("side-shifted.toml");
    std::fs::write(&shifted, side_moved(&configured, 0.15, 0.0)).expect("write shifted config");
    let out = dapf(&[
        "camera",
        "check",
        "--json",
        "-c",
        &shifted.display().to_string(),
    ]);
    let only = rows(&out);
    eprintln!(
        "side camera moved 0.15 m only: side overlap {:.3}, exit {:?}",
        overlap_of(&only, "side"),
        out.status.code()
    );
    assert_eq!(out.status.code(), Some(1), "{only:?}");
    let out = dapf(&["camera", "check", "-c", &moved, "--camera", "side"]);
    eprintln!("{}", text(&out.stdout));
    assert_eq!(out.status.code(), Some(1), "{}", text(&out.stderr));
    assert!(
        text(&out.stdout).contains("position/rotation in [cameras.side]"),
        "{}",
        text(&out.stdout)
    );

    // Bad input: an unknown camera; record without --camera on a two-camera file.
    let out = it.dapf(&["camera", "check", "--camera", "nope"]);
    let err = text(&out.stderr);
    eprintln!("--camera nope: {err}");
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("no camera \"nope\": the cameras are \"front\", \"side\""),
        "{err}"
    );
    let frames = it.dir.join("frames");
    let frames = frames.display().to_string();
    let out = it.dapf(&["camera", "record", "--out", &frames, "--frames", "2"]);
    let err = text(&out.stderr);
    eprintln!("record without --camera: {err}");
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("\"front\", \"side\"") && err.contains("--camera"),
        "{err}"
    );
    let out = it.dapf(&[
        "camera", "record", "--camera", "front", "--out", &frames, "--frames", "2",
    ]);
    assert!(out.status.success(), "{}", text(&out.stderr));
    assert!(std::path::Path::new(&frames)
        .join("depth_000001.png")
        .exists());

    let out = it.dapf(&["stop"]);
    assert!(out.status.success(), "{}", text(&out.stderr));

    // No instance: exit 3.
    let out = it.dapf(&["camera", "check", "--timeout-s", "0.5"]);
    let err = text(&out.stderr);
    eprintln!("stopped: {err}");
    assert_eq!(out.status.code(), Some(3), "{err}");
    assert!(err.contains("is an instance of"), "{err}");
}
