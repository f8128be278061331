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
