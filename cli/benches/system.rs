//! The whole system under load: `dapf start` on `config/default.toml` (its own state
//! directory and iceoryx2 prefix) with the driver at 500 Hz, then at 1 kHz, each rate
//! twice in the same run: recorder off, then recorder on (`dapf record` of the running
//! instance into an MCAP file in the instance's temporary directory). Each phase starts
//! its own instance, waits for the pipeline to be healthy and is then read from the outside
//! for a window of `DAPF_BENCH_SECONDS` (default 20):
//!
//! - driver period error: the spacing of consecutive `robot/joint_state` stamps (taken at
//!   each cycle's start) minus the period; and the driver's wake-up latency, what
//!   `cyclictest` reports of its own loop: each stamp minus the release it was due at
//!   (the grid's phase estimated from the window's earliest wake-up); beside both,
//!   `cyclictest` at the driver's rate and priority over the same window (when installed,
//!   Debian's `rt-tests`) and the ratios of the p99.9 figures;
//! - camera stamp → command latency: for each obstacle frame, the first `apf/command`
//!   computed from it, its stamp minus the camera's exposure stamp;
//! - every process's cycle time (p50 / p99 of its last heartbeat window, max since its
//!   start), deadline misses in the window (and since start) and resident memory;
//! - with the recorder on: its throughput (MB/s of samples, MB/s of file written), the
//!   depth frames per second it recorded (`/camera/depth` messages over the file's span,
//!   `dapf record info --json`), its CPU share (utime + stime of `/proc/<pid>/stat` over
//!   the recording, as % of one core), its memory, and what it dropped or missed.
//!
//! The two phases of a rate are printed side by side. `DAPF_BENCH_RECORD=0` skips the
//! recorder-on phases (for a soak: about 84 MB/s of samples, 2 MB/s of file).
//!
//! Then `config/two-cameras.toml` (a camera and a segmentation process per camera, six
//! processes) at 500 Hz, recorder off, beside a one-camera phase of `config/default.toml`
//! run right before it: the same figures for both, the latency over the frames of both
//! cameras. `DAPF_BENCH_CAMERAS=0` skips it.
//!
//! `cargo bench -p dapf --bench system`. Without `--bench` (as `cargo test --benches`
//! runs it) it does nothing.

#[path = "../../tests/common/mod.rs"]
mod common;

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Read};
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{self, Receiver};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use common::system::{recorder, shipped_config_with, Record};
use common::{run_with_watchdog, text, Instance, DAPF, WATCHDOG};
use dapf_runtime::monotonic_ns;
use serde_json::Value;

const CONFIG: &str = "[supervisor]\nstate_dir = \"{state}\"\niceoryx2_prefix = \"{prefix}\"\n";
const NAMES: [&str; 4] = ["camera", "segmentation", "apf", "driver"];

/// Clock ticks per second of `/proc/<pid>/stat` (`USER_HZ`, 100 on Linux).
const USER_HZ: f64 = 100.0;

/// Median, p99, p99.9 and max of `values` (sorted in place).
fn stats(values: &mut [f64]) -> [f64; 4] {
    values.sort_by(f64::total_cmp);
    let at = |q: f64| values[((values.len() - 1) as f64 * q).round() as usize];
    [at(0.5), at(0.99), at(0.999), values[values.len() - 1]]
}

fn row(what: &str, unit: &str, s: [f64; 4], n: usize) {
    println!(
        "  {what:<40} {:>9.3} {:>9.3} {:>9.3} {:>9.3} {unit}  (n = {n})",
        s[0], s[1], s[2], s[3]
    );
}

/// A `/proc/<pid>/status` figure in kB, e.g. `VmRSS:` (0 when it cannot be read).
fn status_kb(pid: i32, key: &str) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix(key))
                .and_then(|v| v.trim().trim_end_matches("kB").trim().parse().ok())
        })
        .unwrap_or(0)
}

/// Resident set size of `pid`, kB (0 when it cannot be read).
fn rss_kb(pid: i32) -> u64 {
    status_kb(pid, "VmRSS:")
}

/// utime + stime of `pid` (all its threads), clock ticks (0 when it cannot be read).
fn cpu_ticks(pid: i32) -> u64 {
    std::fs::read_to_string(format!("/proc/{pid}/stat"))
        .ok()
        .and_then(|s| {
            // Fields after the command name: state is field 3, utime 14, stime 15.
            let fields: Vec<&str> = s.rsplit_once(')')?.1.split_whitespace().collect();
            let utime: u64 = fields.get(11)?.parse().ok()?;
            let stime: u64 = fields.get(12)?.parse().ok()?;
            Some(utime + stime)
        })
        .unwrap_or(0)
}

/// What `dapf record` reported and cost.
struct Recorded {
    /// Its summary line, as printed.
    line: String,
    messages: u64,
    /// Seconds it recorded (from its line).
    seconds: f64,
    /// MB of samples (from its line).
    sample_mb: f64,
    frames_dropped: u64,
    messages_dropped: u64,
    joint_states_missed: u64,
    /// File size, bytes.
    file_bytes: u64,
    /// The file's message span, s.
    span_s: f64,
    /// `/camera/depth` messages in the file, and their span (first to last), s.
    depth_frames: u64,
    depth_span_s: f64,
    /// `/camera/depth` rate as `dapf record info` computes it.
    depth_rate_hz: f64,
    /// CPU of the recording, s; and of its start-up before the first poll, s.
    cpu_s: f64,
    setup_cpu_s: f64,
    /// Wall time from "recording to" to its summary line, s.
    wall_s: f64,
    /// Resident memory near the end of the window, and its peak, kB.
    rss_kb: u64,
    peak_rss_kb: u64,
}

/// `dapf record -c <config> --out <dir>/bench.mcap --seconds <window>` as a child process.
struct RecorderRun {
    child: Child,
    lines: Receiver<String>,
    stdout: Vec<String>,
    stderr: Option<JoinHandle<String>>,
    file: PathBuf,
}

impl RecorderRun {
    /// Starts recording `it` for `seconds`; returns once it prints `recording to`.
    fn start(it: &Instance, seconds: u64) -> Self {
        let file = it.dir.join("bench.mcap");
        let mut child = Command::new(DAPF)
            .arg("record")
            .arg("-c")
            .arg(&it.config)
            .arg("--out")
            .arg(&file)
            .arg("--seconds")
            .arg(seconds.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn dapf record");
        let (tx, lines) = mpsc::channel();
        let out = child.stdout.take().expect("recorder stdout");
        std::thread::spawn(move || {
            for line in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(line).is_err() {
                    break;
                }
            }
        });
        let mut err = child.stderr.take().expect("recorder stderr");
        let stderr = std::thread::spawn(move || {
            let mut s = String::new();
            let _ = err.read_to_string(&mut s);
            s
        });
        let mut run = Self {
            child,
            lines,
            stdout: Vec::new(),
            stderr: Some(stderr),
            file,
        };
        run.wait_line("recording to", WATCHDOG);
        run
    }

    fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// The first line (from now) that contains `needle`; panics with what it printed when
    /// none comes within `limit`.
    fn wait_line(&mut self, needle: &str, limit: Duration) -> String {
        let deadline = Instant::now() + limit;
        loop {
            match self
                .lines
                .recv_timeout(deadline.saturating_duration_since(Instant::now()))
            {
                Ok(line) => {
                    self.stdout.push(line.clone());
                    if line.contains(needle) {
                        return line;
                    }
                }
                Err(_) => {
                    let _ = self.child.kill();
                    let status = self.child.wait();
                    let stderr = self
                        .stderr
                        .take()
                        .map(|h| h.join().unwrap_or_default())
                        .unwrap_or_default();
                    panic!(
                        "dapf record printed no line with {needle:?} ({status:?}):\n{}\n{stderr}",
                        self.stdout.join("\n")
                    );
                }
            }
        }
    }

    /// Waits for the recording to end, then reads what it printed and wrote, and removes
    /// the file. `begin` and `setup_ticks`: when and at what CPU it began recording.
    fn finish(mut self, seconds: u64, begin: Instant, setup_ticks: u64, rss_kb: u64) -> Recorded {
        let pid = self.pid();
        let line = self.wait_line(
            "messages written in",
            Duration::from_secs(seconds) + WATCHDOG,
        );
        // Sampled at its summary line: the recording, its queue drained and the file
        // closed, before it reads the file back for its summary.
        let wall_s = begin.elapsed().as_secs_f64();
        let ticks = cpu_ticks(pid);
        let peak_rss_kb = status_kb(pid, "VmHWM:");
        let deadline = Instant::now() + WATCHDOG;
        let status = loop {
            if let Some(status) = self.child.try_wait().expect("try_wait dapf record") {
                break status;
            }
            assert!(
                Instant::now() < deadline,
                "dapf record did not exit within {WATCHDOG:?}"
            );
            std::thread::sleep(Duration::from_millis(10));
        };
        while let Ok(l) = self.lines.recv_timeout(Duration::from_secs(1)) {
            self.stdout.push(l);
        }
        let stderr = self
            .stderr
            .take()
            .map(|h| h.join().unwrap_or_default())
            .unwrap_or_default();
        assert!(
            status.success(),
            "dapf record failed ({status}):\n{}\n{stderr}",
            self.stdout.join("\n")
        );
        // "N messages written in S s (M MB of samples); dropped: F frames, G messages;
        // joint states missed: J"
        let n: Vec<f64> = line
            .split(|c: char| !(c.is_ascii_digit() || c == '.'))
            .filter_map(|s| s.parse().ok())
            .collect();
        assert_eq!(n.len(), 6, "unexpected summary line: {line}");

        let mut info = Command::new(DAPF);
        info.args(["record", "info", "--json"]).arg(&self.file);
        let output = run_with_watchdog(&mut info);
        assert!(
            output.status.success(),
            "dapf record info failed: {}",
            text(&output.stderr)
        );
        let info: Value = serde_json::from_slice(&output.stdout).expect("record info JSON");
        let depth = info["channels"]
            .as_array()
            .into_iter()
            .flatten()
            .find(|c| c["topic"] == "/camera/depth");
        let _ = std::fs::remove_file(&self.file);
        Recorded {
            line,
            messages: n[0] as u64,
            seconds: n[1],
            sample_mb: n[2],
            frames_dropped: n[3] as u64,
            messages_dropped: n[4] as u64,
            joint_states_missed: n[5] as u64,
            file_bytes: info["bytes"].as_u64().unwrap_or(0),
            span_s: info["span_s"].as_f64().unwrap_or(f64::NAN),
            depth_frames: depth.and_then(|c| c["messages"].as_u64()).unwrap_or(0),
            depth_span_s: depth
                .and_then(|c| {
                    Some(
                        c["last_ns"]
                            .as_u64()?
                            .saturating_sub(c["first_ns"].as_u64()?),
                    )
                })
                .map_or(f64::NAN, |ns| ns as f64 * 1e-9),
            depth_rate_hz: depth
                .and_then(|c| c["rate_hz"].as_f64())
                .unwrap_or(f64::NAN),
            cpu_s: ticks.saturating_sub(setup_ticks) as f64 / USER_HZ,
            setup_cpu_s: setup_ticks as f64 / USER_HZ,
            wall_s,
            rss_kb,
            peak_rss_kb,
        }
    }
}

impl Drop for RecorderRun {
    fn drop(&mut self) {
        if let Ok(None) = self.child.try_wait() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// One window of one instance.
struct Phase {
    /// `cyclictest`'s wake-up latencies over the window, µs (`None`: not installed).
    cyclictest: Option<Vec<f64>>,
    /// The window's wall time, s.
    seconds: f64,
    /// The joint states and commands stamped inside the window.
    record: Record,
    /// `dapf status --json` at the window's start, and shortly before its end.
    before: Value,
    status: Value,
    /// The processes of the configuration.
    names: &'static [&'static str],
    /// Resident memory of `names` and the supervisor shortly before the window's end, kB.
    rss: Vec<u64>,
    recorder: Option<Recorded>,
}

/// Polls `dapf status --json` until every process is healthy, for at most `limit`; says
/// so and goes on when they are not.
fn wait_healthy(it: &Instance, names: &[&str], limit: Duration) {
    let start = Instant::now();
    loop {
        let status = it.status();
        if names
            .iter()
            .all(|n| Instance::row(&status, n)["state"] == "healthy")
        {
            return;
        }
        if start.elapsed() > limit {
            println!("  (not every process healthy after {limit:?}; measuring anyway)");
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The shipped configuration of a phase and its processes.
#[derive(Clone, Copy)]
struct Setup {
    file: &'static str,
    names: &'static [&'static str],
}

const ONE_CAMERA: Setup = Setup {
    file: "default.toml",
    names: &NAMES,
};

/// `cyclictest` (Debian's `rt-tests`) at the driver's rate and priority (SCHED_FIFO 80,
/// `mlockall`) over one phase's window, beside the system: the machine's own wake-up
/// latency in the same window (docs/benchmarks.md, "Real-time figures on a shared VM").
struct Cyclictest {
    child: Child,
    histogram: PathBuf,
}

impl Cyclictest {
    /// Started for `seconds` at `rate_hz`, on the driver's CPUs when it is pinned;
    /// `None` (said) when it cannot run.
    fn start(it: &Instance, rate_hz: f64, seconds: u64, cpus: &[u64]) -> Option<Self> {
        let histogram = it.dir.join("cyclictest.txt");
        let interval_us = (1e6 / rate_hz).round() as u64;
        let mut command = Command::new("cyclictest");
        if !cpus.is_empty() {
            let list: Vec<String> = cpus.iter().map(u64::to_string).collect();
            command.arg(format!("-a{}", list.join(",")));
        }
        let child = command
            .args(["-m", "-p", "80", "-t", "1", "-q", "-h", "20000"])
            .arg(format!("-i{interval_us}"))
            .arg(format!("-D{seconds}"))
            .arg(format!("--histfile={}", histogram.display()))
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn();
        match child {
            Ok(child) => Some(Self { child, histogram }),
            Err(e) => {
                println!("  (cyclictest not run: {e}; `apt-get install rt-tests`)");
                None
            }
        }
    }

    /// Its wake-up latencies, µs, from the histogram (1 µs buckets up to 20 ms; the
    /// overflows beyond it counted at 20 ms); `None` when it failed.
    fn finish(mut self) -> Option<Vec<f64>> {
        let status = self.child.wait().ok()?;
        let text = std::fs::read_to_string(&self.histogram).ok()?;
        if !status.success() {
            println!("  (cyclictest failed: {status})");
            return None;
        }
        let mut latencies = Vec::new();
        for line in text.lines() {
            let fields: Vec<&str> = line.split_whitespace().collect();
            let count = |at: usize| fields.get(at).and_then(|c| c.parse::<usize>().ok());
            if line.starts_with("# Histogram Overflows") {
                latencies.extend(std::iter::repeat_n(20_000.0, count(3).unwrap_or(0)));
            } else if !line.starts_with('#') {
                if let (Some(us), Some(n)) =
                    (fields.first().and_then(|u| u.parse::<f64>().ok()), count(1))
                {
                    latencies.extend(std::iter::repeat_n(us, n));
                }
            }
        }
        (!latencies.is_empty()).then_some(latencies)
    }
}

/// `[processes.driver.rt] cpus` of a configuration (empty: not pinned).
fn driver_cpus(config: &str) -> Vec<u64> {
    let doc: toml::Table = config.parse().expect("the phase's configuration is TOML");
    doc.get("processes")
        .and_then(|p| p.get("driver"))
        .and_then(|d| d.get("rt"))
        .and_then(|rt| rt.get("cpus"))
        .and_then(toml::Value::as_array)
        .map(|cpus| {
            cpus.iter()
                .filter_map(toml::Value::as_integer)
                .map(|c| c as u64)
                .collect()
        })
        .unwrap_or_default()
}

fn phase(setup: Setup, rate_hz: f64, seconds: u64, record: bool) -> Phase {
    let it = Instance::new(&format!(
        "bench{rate_hz}{}{}",
        if record { "on" } else { "off" },
        setup.names.len()
    ));
    let config = shipped_config_with(
        setup.file,
        &it,
        &format!("[driver]\nrate_hz = {rate_hz:.1}\n"),
    );
    it.write_config(&config);
    // `dapf start` refuses a prefix with live nodes: the observer comes after it.
    it.start();
    let stop = Arc::new(AtomicBool::new(false));
    // No frame subscriber: the recorder phase's `dapf record` takes that slot.
    let observed = recorder(&it.prefix, stop.clone(), None);
    wait_healthy(&it, setup.names, Duration::from_secs(30));
    let mut recorder = record.then(|| RecorderRun::start(&it, seconds));
    let cyclictest = Cyclictest::start(&it, rate_hz, seconds, &driver_cpus(&config));
    let begin = Instant::now();
    let from_ns = monotonic_ns();
    let setup_ticks = recorder.as_ref().map_or(0, |r| cpu_ticks(r.pid()));
    let before = it.status();
    let window = Duration::from_secs(seconds);
    // The snapshot is taken while the recorder still runs (it stops at the window's end).
    let lead = (window / 10).min(Duration::from_millis(500));
    std::thread::sleep((begin + window - lead).saturating_duration_since(Instant::now()));
    let status = it.status();
    let rss: Vec<u64> = setup
        .names
        .iter()
        .map(|n| Instance::pid(&status, n))
        .chain(status["supervisor"]["pid"].as_i64().map(|p| p as i32))
        .map(rss_kb)
        .collect();
    let recorder_rss = recorder.as_ref().map_or(0, |r| rss_kb(r.pid()));
    std::thread::sleep((begin + window).saturating_duration_since(Instant::now()));
    let to_ns = monotonic_ns();
    let elapsed = begin.elapsed().as_secs_f64();
    stop.store(true, Ordering::Relaxed);
    let all = observed.join().expect("observer");
    let recorded = recorder
        .take()
        .map(|r| r.finish(seconds, begin, setup_ticks, recorder_rss));
    let output = it.dapf(&["stop"]);
    assert!(output.status.success(), "dapf stop failed");
    let inside = |stamp: u64| (from_ns..=to_ns).contains(&stamp);
    Phase {
        cyclictest: cyclictest.and_then(Cyclictest::finish),
        seconds: elapsed,
        record: Record {
            joints: all
                .joints
                .into_iter()
                .filter(|j| inside(j.header.stamp_ns))
                .collect(),
            frames: Vec::new(),
            commands: all
                .commands
                .into_iter()
                .filter(|c| inside(c.header.stamp_ns))
                .collect(),
        },
        before,
        status,
        names: setup.names,
        rss,
        recorder: recorded,
    }
}

/// |period error| of consecutive joint states, µs; cycles off by more than 1 ms; cycles
/// 2 ms later than due.
fn period_errors(rate_hz: f64, record: &Record) -> (Vec<f64>, usize, usize) {
    let period_ns = 1e9 / rate_hz;
    let consecutive = || {
        record
            .joints
            .windows(2)
            .filter(|w| w[1].header.seq == w[0].header.seq + 1)
    };
    let errors_us: Vec<f64> = consecutive()
        .map(|w| ((w[1].header.stamp_ns - w[0].header.stamp_ns) as f64 - period_ns).abs() / 1e3)
        .collect();
    let late = errors_us.iter().filter(|&&e| e > 1000.0).count();
    let over_2ms = consecutive()
        .filter(|w| w[1].header.stamp_ns - w[0].header.stamp_ns > 2_000_000 + period_ns as u64)
        .count();
    (errors_us, late, over_2ms)
}

/// The driver's wake-up latency, µs, per joint state, as `cyclictest` measures its own:
/// the stamp (taken at the cycle's start) minus the release it was due at. The releases lie
/// on one grid of the period (absolute deadlines), whose phase is estimated as the earliest
/// wake-up of the window: the phase just after the largest gap in the stamps' phases
/// (stamp mod period, 1 µs bins, taken round the circle; bins with at most one in a
/// thousand of the stamps count as empty in the search for the gap, which then reaches back
/// over the earliest wake-ups until 10 µs are empty). Each latency is therefore
/// measured from the window's smallest one and reads that much low (a few µs; compare
/// `cyclictest`'s minimum). A wake-up later than a whole period counts modulo the period
/// (the period error's count of cycles 2 ms later than due shows those). `None` with
/// fewer than 100 joint states.
fn wake_latencies(rate_hz: f64, record: &Record) -> Option<Vec<f64>> {
    let period_ns = (1e9 / rate_hz).round() as u64;
    let bins = (period_ns / 1000) as usize;
    if record.joints.len() < 100 || bins == 0 {
        return None;
    }
    let phase_us = |stamp: u64| ((stamp % period_ns) / 1000) as usize % bins;
    let mut count = vec![0u32; bins];
    for j in &record.joints {
        count[phase_us(j.header.stamp_ns)] += 1;
    }
    // The largest run of empty bins, round the circle; the release phase follows it. A few
    // very late wake-ups (a stall of the machine) can land anywhere on the circle and split
    // that gap, which put the phase hundreds of µs early: bins holding at most one in a
    // thousand of the stamps count as empty here.
    let sparse = (record.joints.len() / 1000) as u32;
    let (mut best_end, mut best_len, mut run) = (0, 0, 0);
    for k in 0..2 * bins {
        if count[k % bins] <= sparse {
            run += 1;
            if run > best_len && run <= bins {
                (best_len, best_end) = (run, k % bins);
            }
        } else {
            run = 0;
        }
    }
    // Back over the sparse earliest wake-ups, to the first one not followed (backwards) by
    // another within 10 µs; at most a quarter period.
    let mut release_bin = (best_end + 1) % bins;
    let mut back = 0;
    while let Some(k) = (1..=10).find(|&k| count[(release_bin + bins - k) % bins] > 0) {
        back += k;
        if back > bins / 4 {
            break;
        }
        release_bin = (release_bin + bins - k) % bins;
    }
    Some(
        record
            .joints
            .iter()
            .map(|j| ((phase_us(j.header.stamp_ns) + bins - release_bin) % bins) as f64)
            .collect(),
    )
}

/// Camera stamp → first command computed from that frame, ms, one per frame (a frame is
/// its sequence number and stamp: two cameras count their frames alike).
fn latencies(record: &Record) -> Vec<f64> {
    let mut first: BTreeMap<(u64, u64), f64> = BTreeMap::new();
    for c in record.commands.iter().filter(|c| !c.is_scene_unknown()) {
        first
            .entry((c.header.source_seq, c.header.source_stamp_ns))
            .or_insert((c.header.stamp_ns - c.header.source_stamp_ns) as f64 / 1e6);
    }
    first.into_values().collect()
}

fn report(title: &str, rate_hz: f64, phases: &[(&str, Phase)]) {
    let labels: Vec<&str> = phases.iter().map(|(l, _)| *l).collect();
    println!("{title} {}:", labels.join(" | "));
    for (label, p) in phases {
        let first = p.names[0];
        let camera = |s: &Value| Instance::row(s, first)["frames"].as_u64().unwrap_or(0);
        let at = |s: &Value| s["supervisor"]["updated_mono_ns"].as_u64().unwrap_or(0);
        let frames = camera(&p.status).saturating_sub(camera(&p.before));
        let between_s = at(&p.status).saturating_sub(at(&p.before)) as f64 * 1e-9;
        println!(
            "  {label:<3}  {:.1} s window: {} joint states, {} commands; {first} {frames} frames in the {between_s:.1} s between the status snapshots ({:.1}/s)",
            p.seconds,
            p.record.joints.len(),
            p.record.commands.len(),
            frames as f64 / between_s
        );
    }
    let mut counts = Vec::new();
    for (label, p) in phases {
        let (mut errors, late, over_2ms) = period_errors(rate_hz, &p.record);
        let what = format!("driver |period error|, {label}");
        if errors.is_empty() {
            println!("  {what}: no consecutive joint states");
        } else {
            let n = errors.len();
            row(&what, "us", stats(&mut errors), n);
        }
        counts.push(format!("{label} {late} / {over_2ms}"));
        let wake = wake_latencies(rate_hz, &p.record).map(|mut w| (w.len(), stats(&mut w)));
        if let Some((n, s)) = wake {
            row(
                &format!("driver wake-up latency (est.), {label}"),
                "us",
                s,
                n,
            );
        }
        if let Some(mut c) = p.cyclictest.clone() {
            let n = c.len();
            let machine = stats(&mut c);
            row(
                &format!("cyclictest, same window, {label}"),
                "us",
                machine,
                n,
            );
            let ratio = |p999: f64| format!("{:.2}", p999 / machine[2]);
            println!(
                "  p99.9 / cyclictest p99.9, {label}: period error {}, wake-up latency {}",
                if errors.is_empty() {
                    "-".to_owned()
                } else {
                    ratio(stats(&mut errors)[2])
                },
                wake.map_or("-".to_owned(), |(_, s)| ratio(s[2]))
            );
        }
    }
    println!(
        "  driver cycles off by more than 1 ms / a cycle 2 ms later than due: {}",
        counts.join(", ")
    );
    for (label, p) in phases {
        let mut latency_ms = latencies(&p.record);
        let what = format!("camera stamp -> first command, {label}");
        if latency_ms.is_empty() {
            println!("  {what}: no command computed from a frame");
        } else {
            let n = latency_ms.len();
            row(&what, "ms", stats(&mut latency_ms), n);
        }
    }
    let mut names: Vec<&str> = Vec::new();
    for (_, p) in phases {
        for n in p.names {
            if !names.contains(n) {
                names.push(n);
            }
        }
    }
    for name in names {
        for (label, p) in phases {
            let Some(i) = p.names.iter().position(|n| *n == name) else {
                continue;
            };
            let r = Instance::row(&p.status, name);
            let misses = |s: &Value| Instance::row(s, name)["deadline_misses"].as_u64();
            let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
            let in_window = match (misses(&p.status), misses(&p.before)) {
                (Some(end), Some(start)) => end.saturating_sub(start).to_string(),
                _ => "-".to_owned(),
            };
            println!(
                "  {name:<18} {label:<3} cycle p50 {:>8.1} us  p99 {:>8.1} us  max {:>8.1} us  rate {:>6.1} Hz  misses {in_window} ({} since start)  RSS {:.1} MB",
                f("p50_cycle_us"),
                f("p99_cycle_us"),
                f("max_cycle_us"),
                f("rate_hz"),
                r["deadline_misses"],
                p.rss[i] as f64 / 1024.0
            );
        }
    }
    let rss: Vec<String> = phases
        .iter()
        .map(|(label, p)| {
            format!(
                "{label} {:.1} MB",
                p.rss.iter().sum::<u64>() as f64 / 1024.0
            )
        })
        .collect();
    println!(
        "  all processes with the supervisor: RSS {}",
        rss.join(", ")
    );
    for (_, p) in phases {
        let Some(r) = &p.recorder else { continue };
        println!("  recorder printed: {}", r.line);
        println!(
            "  recorder throughput: {:.1} MB/s of samples ({:.1} MB in {:.1} s, {} messages), {:.1} MB/s to disk ({:.1} MB file)",
            r.sample_mb / r.seconds,
            r.sample_mb,
            r.seconds,
            r.messages,
            r.file_bytes as f64 / 1e6 / r.seconds,
            r.file_bytes as f64 / 1e6
        );
        println!(
            "  recorder frames: {:.1} frames/s recorded (/camera/depth: {} frames over their {:.2} s span; the file spans {:.2} s; info's rate {:.1} Hz)",
            r.depth_frames as f64 / r.depth_span_s,
            r.depth_frames,
            r.depth_span_s,
            r.span_s,
            r.depth_rate_hz
        );
        println!(
            "  recorder CPU: {:.1} % of one core ({:.2} s CPU in {:.2} s; {:.2} s CPU to start before recording)  RSS {:.1} MB, peak {:.1} MB",
            100.0 * r.cpu_s / r.wall_s,
            r.cpu_s,
            r.wall_s,
            r.setup_cpu_s,
            r.rss_kb as f64 / 1024.0,
            r.peak_rss_kb as f64 / 1024.0
        );
        println!(
            "  recorder dropped: {} frames, {} messages; joint states missed: {}",
            r.frames_dropped, r.messages_dropped, r.joint_states_missed
        );
    }
}

fn main() {
    if !std::env::args().any(|a| a == "--bench") {
        return;
    }
    let seconds: u64 = std::env::var("DAPF_BENCH_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20)
        .max(1);
    let with_recorder = std::env::var("DAPF_BENCH_RECORD").map_or(true, |v| v != "0");
    println!(
        "whole system, {seconds} s per phase (recorder {}) per rate; columns: median p99 p99.9 max",
        if with_recorder { "off, then on" } else { "off" }
    );
    for rate_hz in [500.0, 1000.0] {
        let mut phases = vec![("off", phase(ONE_CAMERA, rate_hz, seconds, false))];
        if with_recorder {
            phases.push(("on", phase(ONE_CAMERA, rate_hz, seconds, true)));
        }
        report(
            &format!("driver at {rate_hz} Hz, recorder"),
            rate_hz,
            &phases,
        );
    }
    if std::env::var("DAPF_BENCH_CAMERAS").map_or(true, |v| v != "0") {
        let two = Setup {
            file: "two-cameras.toml",
            names: &common::system::TWO_CAMERA_PROCESSES,
        };
        let phases = [
            ("1", phase(ONE_CAMERA, 500.0, seconds, false)),
            ("2", phase(two, 500.0, seconds, false)),
        ];
        report("driver at 500 Hz, recorder off, cameras", 500.0, &phases);
    }
}
