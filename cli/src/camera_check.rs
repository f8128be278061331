//! `dapf camera check`: is each camera where the configuration says it is?
//!
//! For every camera of the configuration (or the one `--camera` names) the check takes the
//! latest depth frame from the camera's own service (`camera/depth` or
//! `camera/<name>/depth`) of the running instance, and the joint state the frame shows:
//! every `robot/joint_state` is kept for 128 ms ([`JointHistory`]) and the newest one
//! stamped at or before the frame's exposure stamp is taken; it must be at most
//! [`JOINT_MAX_AGE_NS`] (50 ms) older than the frame, else the frame is skipped and the
//! next one is waited for. The robot body (`[robot]`, `[robot.body]`, no margin) at that
//! joint state is rendered into the camera *as the configuration describes it* — its
//! `position`, `rotation` and intrinsics, not the frame header's pose — and compared with
//! the measured depth: of the pixels the rendered robot covers (the predicted silhouette),
//! the overlap is the share whose measured depth lies within the tolerance of the rendered
//! depth. A wrong configured pose moves the silhouette off the measured robot.
//!
//! The tolerance at depth z is `--tolerance-m` (default 0.03 m) + 3σ(z) + half a
//! quantisation step + one depth unit, with the camera's own `[camera.noise]` model:
//! σ(z) = `sigma_at_1m_m`·z², step(z) = z²·`subpixel_px` / (`fx`·`baseline_m`) (about
//! 3 cm + 2.7 cm + 1.2 cm = 6.9 cm at 3 m with the defaults). A measured 0 (no
//! measurement) counts as not matched, as does a person standing between the camera and
//! the robot: run the check with the view of the robot clear.
//!
//! Exit codes: 0 every checked camera has overlap ≥ `--min-overlap`; 1 one or more below
//! (named, with their `[cameras.<name>]` table); 2 bad input; 3 no frame (or no joint
//! state) within `--timeout-s`.

use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, Context, Result};
use clap::Args;
use dapf_camera::NoiseConfig;
use dapf_config::schema::typed;
use dapf_ipc_types::{services, JointState};
use dapf_pipeline::{first6, load_body, load_model, JointHistory, NamedCamera, RobotSection};
use dapf_runtime::{LatestFrameReader, QueueReader, Trust};
use dapf_scene::{RenderConfig, RenderTarget, Renderer, RobotBody};
use serde::Serialize;

use crate::exit::{NO, NO_INSTANCE};
use crate::record::tool_node;
use crate::supervise::Instance;

/// A frame is judged with a joint state at most this much older than its exposure, ns.
pub(crate) const JOINT_MAX_AGE_NS: u64 = 50_000_000;

/// `dapf camera check`.
#[derive(Args, Debug)]
pub struct CheckArgs {
    #[command(flatten)]
    instance: Instance,
    /// Check only this camera of `[cameras.<name>]` (default: every camera).
    #[arg(long)]
    camera: Option<String>,
    /// Print a JSON array of {camera, overlap, predicted_px, matched_px, ok}.
    #[arg(long)]
    json: bool,
    /// Least share of the predicted robot pixels measured at the predicted depth.
    #[arg(long, default_value_t = 0.8, allow_negative_numbers = true)]
    min_overlap: f64,
    /// Depth tolerance beyond the camera's noise, m.
    #[arg(long, default_value_t = 0.03, allow_negative_numbers = true)]
    tolerance_m: f64,
    /// Give up when a camera sends no usable frame for this long, s.
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    timeout_s: f64,
}

/// The depth tolerance of a camera: `base_m` + 3σ(z) + half a quantisation step + one
/// depth unit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Tolerance {
    /// Fixed part, m.
    pub base_m: f64,
    /// σ at 1 m, m (σ grows with z²).
    pub sigma_at_1m_m: f64,
    /// Quantisation step at 1 m, m (grows with z²).
    pub step_at_1m_m: f64,
    /// One depth unit, m.
    pub unit_m: f64,
}

impl Tolerance {
    /// The tolerance of a camera with `noise`, focal length `fx` and depth unit `unit_m`.
    pub(crate) fn new(base_m: f64, noise: &NoiseConfig, fx: f64, unit_m: f64) -> Self {
        let step_at_1m_m = if noise.subpixel_px > 0.0 && noise.baseline_m > 0.0 && fx > 0.0 {
            noise.subpixel_px / (fx * noise.baseline_m)
        } else {
            0.0
        };
        Self {
            base_m,
            sigma_at_1m_m: noise.sigma_at_1m_m.max(0.0),
            step_at_1m_m,
            unit_m,
        }
    }

    /// At depth `z_m`, m.
    pub(crate) fn at(&self, z_m: f64) -> f64 {
        let z2 = z_m * z_m;
        self.base_m + 3.0 * self.sigma_at_1m_m * z2 + 0.5 * self.step_at_1m_m * z2 + self.unit_m
    }
}

/// Predicted robot pixels and how many of them were measured at the predicted depth.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub(crate) struct Overlap {
    /// Pixels the rendered robot covers.
    pub predicted_px: u64,
    /// Of them, measured within the tolerance of the rendered depth.
    pub matched_px: u64,
}

impl Overlap {
    /// matched / predicted; 0 when nothing is predicted.
    pub(crate) fn share(&self) -> f64 {
        if self.predicted_px == 0 {
            0.0
        } else {
            self.matched_px as f64 / self.predicted_px as f64
        }
    }
}

/// Compares `rendered` (depth units of `rendered_scale_m`, 0 = no robot) with `measured`
/// (units of `measured_scale_m`, 0 = no measurement), pixel by pixel.
pub(crate) fn compare(
    rendered: &[u16],
    rendered_scale_m: f64,
    measured: &[u16],
    measured_scale_m: f64,
    tolerance: &Tolerance,
) -> Overlap {
    let mut out = Overlap::default();
    for (&r, &m) in rendered.iter().zip(measured) {
        if r == 0 {
            continue;
        }
        out.predicted_px += 1;
        if m == 0 {
            continue;
        }
        let z = f64::from(r) * rendered_scale_m;
        let measured_m = f64::from(m) * measured_scale_m;
        if (measured_m - z).abs() <= tolerance.at(z) {
            out.matched_px += 1;
        }
    }
    out
}

/// One camera's result (the `--json` row).
#[derive(Clone, Debug, Serialize)]
struct CameraResult {
    camera: String,
    overlap: f64,
    predicted_px: u64,
    matched_px: u64,
    ok: bool,
    #[serde(skip)]
    frame_seq: u64,
    #[serde(skip)]
    joint_age_ms: f64,
}

/// A camera being checked: its configuration, renderer, tolerance and frame reader.
struct Check {
    camera: NamedCamera,
    renderer: Renderer,
    rendered: Vec<u16>,
    tolerance: Tolerance,
    reader: LatestFrameReader<u16>,
    /// Frames received, and of them skipped for want of a joint state.
    frames: u64,
    result: Option<CameraResult>,
}

/// `1234567` as `1 234 567`.
fn grouped(n: u64) -> String {
    let digits = n.to_string();
    let mut out = String::new();
    for (i, c) in digits.chars().enumerate() {
        if i > 0 && (digits.len() - i).is_multiple_of(3) {
            out.push(' ');
        }
        out.push(c);
    }
    out
}

/// How a camera is named in the output: its name, or `camera` for the single one.
fn display_name(camera: &NamedCamera) -> &str {
    if camera.name.is_empty() {
        "camera"
    } else {
        &camera.name
    }
}

/// Its table in the configuration.
fn table(camera: &NamedCamera) -> String {
    if camera.name.is_empty() {
        "[camera]".into()
    } else {
        format!("[cameras.{}]", camera.name)
    }
}

/// The robot body of the configuration's `[robot]` section, margin 0.
fn robot_body(config: &dapf_config::Config, file: &Path) -> Result<RobotBody> {
    let section: RobotSection =
        typed(&config.sections, "robot").map_err(|e| anyhow!("{}: {e}", file.display()))?;
    let model = load_model(&section, Some(file))?;
    let body = load_body(&section, &model, Some(file))?;
    RobotBody::new(&model, &body, 0.0, [0, 0, 255]).map_err(|e| anyhow!("robot: {e}"))
}

/// Runs `dapf camera check`.
pub fn run(args: CheckArgs) -> Result<ExitCode> {
    if !(args.min_overlap.is_finite() && (0.0..=1.0).contains(&args.min_overlap)) {
        bail!("--min-overlap = {} must be within [0, 1]", args.min_overlap);
    }
    if !(args.tolerance_m.is_finite() && args.tolerance_m >= 0.0) {
        bail!("--tolerance-m = {} must be >= 0", args.tolerance_m);
    }
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        bail!("--timeout-s = {} must be > 0", args.timeout_s);
    }
    let file = &args.instance.running()?;
    let config = dapf_config::Config::load(file, &dapf_scenario::SCHEMAS)?;
    let cameras = match &args.camera {
        Some(name) => vec![dapf_pipeline::camera(&config.sections, name)
            .map_err(|e| anyhow!("{}: {e}", file.display()))?],
        None => dapf_pipeline::cameras(&config.sections)
            .map_err(|e| anyhow!("{}: {e}", file.display()))?,
    };
    let mut robot = robot_body(&config, file)?;
    let node = tool_node(&config)?;
    let mut joints: QueueReader<JointState> =
        QueueReader::new(&node, services::ROBOT_JOINT_STATE, Trust::Any)
            .with_context(|| services::ROBOT_JOINT_STATE.to_owned())?;
    let mut checks = Vec::with_capacity(cameras.len());
    for camera in cameras {
        let cfg = &camera.config;
        let model = cfg
            .camera()
            .map_err(|e| anyhow!("{} of {}: {e}", table(&camera), file.display()))?;
        let render = RenderConfig {
            max_range_m: cfg.max_range_m,
            ..RenderConfig::default()
        };
        let renderer = Renderer::with_config(&model, render)
            .map_err(|e| anyhow!("{}.max_range_m: {e}", table(&camera)))?;
        let tolerance = Tolerance::new(args.tolerance_m, &cfg.noise, cfg.fx, cfg.depth_scale_m);
        let depth = camera.services().depth;
        let reader = LatestFrameReader::new(&node, &depth, Trust::Any)
            .with_context(|| format!("{} frames ({depth})", camera.label()))?;
        checks.push(Check {
            rendered: vec![0; cfg.pixels()],
            camera,
            renderer,
            tolerance,
            reader,
            frames: 0,
            result: None,
        });
    }

    let timeout = Duration::from_secs_f64(args.timeout_s);
    let start = Instant::now();
    let mut history = JointHistory::default();
    let mut any_joint = false;
    while checks.iter().any(|c| c.result.is_none()) {
        joints.drain(|js| {
            history.push(js);
            any_joint = true;
        });
        for check in checks.iter_mut().filter(|c| c.result.is_none()) {
            if !check.reader.poll() {
                continue;
            }
            let Some((header, pixels)) = check.reader.latest() else {
                continue;
            };
            check.frames += 1;
            let cfg = &check.camera.config;
            let k = header.intrinsics;
            if (k.width, k.height) != (cfg.width, cfg.height) {
                bail!(
                    "{}: the frames on {} are {}x{} px, {} of {} says {}x{}",
                    check.camera.label(),
                    check.camera.services().depth,
                    k.width,
                    k.height,
                    table(&check.camera),
                    file.display(),
                    cfg.width,
                    cfg.height
                );
            }
            let stamp = header.header.stamp_ns;
            let Some(js) = history
                .at_or_before(stamp)
                .filter(|js| js.header.stamp_ns <= stamp)
                .filter(|js| stamp - js.header.stamp_ns <= JOINT_MAX_AGE_NS)
            else {
                continue;
            };
            let q = first6(&js.position);
            if q.iter().any(|v| !v.is_finite()) {
                continue;
            }
            let objects = robot.update(&q);
            check
                .renderer
                .render(objects, RenderTarget::depth(&mut check.rendered))
                .map_err(|e| anyhow!("{}: render: {e}", check.camera.label()))?;
            let overlap = compare(
                &check.rendered,
                cfg.depth_scale_m,
                pixels,
                header.depth_scale_m,
                &check.tolerance,
            );
            let share = overlap.share();
            check.result = Some(CameraResult {
                camera: check.camera.name.clone(),
                overlap: share,
                predicted_px: overlap.predicted_px,
                matched_px: overlap.matched_px,
                ok: overlap.predicted_px > 0 && share >= args.min_overlap,
                frame_seq: header.header.seq,
                joint_age_ms: (stamp - js.header.stamp_ns) as f64 * 1e-6,
            });
        }
        if checks.iter().all(|c| c.result.is_some()) {
            break;
        }
        if start.elapsed() > timeout {
            for check in checks.iter().filter(|c| c.result.is_none()) {
                let depth = check.camera.services().depth;
                if check.frames == 0 {
                    eprintln!(
                        "dapf: no {} frame for {:.1} s on {depth}: is an instance of {} running?",
                        check.camera.label(),
                        args.timeout_s,
                        file.display()
                    );
                } else if !any_joint {
                    eprintln!(
                        "dapf: no {} for {:.1} s: is the driver of an instance of {} running?",
                        services::ROBOT_JOINT_STATE,
                        args.timeout_s,
                        file.display()
                    );
                } else {
                    eprintln!(
                        "dapf: {} frames of {depth} in {:.1} s, none with a {} at most {} ms \
                         before it: is the driver of an instance of {} running?",
                        check.frames,
                        args.timeout_s,
                        services::ROBOT_JOINT_STATE,
                        JOINT_MAX_AGE_NS / 1_000_000,
                        file.display()
                    );
                }
            }
            return Ok(ExitCode::from(NO_INSTANCE));
        }
        std::thread::sleep(Duration::from_millis(2));
    }

    let results: Vec<(&NamedCamera, CameraResult)> = checks
        .iter()
        .filter_map(|c| c.result.clone().map(|r| (&c.camera, r)))
        .collect();
    if args.json {
        let rows: Vec<&CameraResult> = results.iter().map(|(_, r)| r).collect();
        println!("{}", serde_json::to_string_pretty(&rows)?);
    } else {
        for (camera, r) in &results {
            println!(
                "{}: overlap {:.2} ({} of {} predicted robot pixels measured within {:.0} cm \
                 + noise; frame {}, joint state {:.1} ms before it)",
                display_name(camera),
                r.overlap,
                grouped(r.matched_px),
                grouped(r.predicted_px),
                args.tolerance_m * 100.0,
                r.frame_seq,
                r.joint_age_ms
            );
        }
    }
    let failed: Vec<&(&NamedCamera, CameraResult)> =
        results.iter().filter(|(_, r)| !r.ok).collect();
    if failed.is_empty() {
        if !args.json {
            println!(
                "ok: every camera checked sees the robot where {} puts it (overlap >= {:.2})",
                file.display(),
                args.min_overlap
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    for (camera, r) in failed {
        let what = if r.predicted_px == 0 {
            "the robot is not in its view as configured".to_owned()
        } else {
            format!("overlap {:.2} < {:.2}", r.overlap, args.min_overlap)
        };
        let line = format!(
            "FAIL: {}: {what}: its position/rotation in {} of {} is probably wrong",
            display_name(camera),
            table(camera),
            file.display()
        );
        if args.json {
            eprintln!("{line}");
        } else {
            println!("{line}");
        }
    }
    Ok(ExitCode::from(NO))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_overlap_counts_predicted_pixels_measured_within_the_tolerance() {
        let tolerance = Tolerance::new(0.03, &NoiseConfig::off(), 615.0, 0.001);
        assert!((tolerance.at(3.0) - 0.031).abs() < 1e-12);
        // Rendered: 2 m on three pixels; measured: right, 10 cm behind, unmeasured.
        let rendered = [0, 2000, 2000, 2000, 0];
        let measured = [1500, 2010, 2100, 0, 2000];
        let o = compare(&rendered, 0.001, &measured, 0.001, &tolerance);
        assert_eq!(
            o,
            Overlap {
                predicted_px: 3,
                matched_px: 1
            }
        );
        assert!((o.share() - 1.0 / 3.0).abs() < 1e-12);
        assert_eq!(Overlap::default().share(), 0.0);
        let noisy = Tolerance::new(0.03, &NoiseConfig::default(), 615.0, 0.001);
        assert!(noisy.at(3.0) > 0.06 && noisy.at(3.0) < 0.08, "{noisy:?}");
    }

    #[test]
    fn counts_are_grouped_by_thousands() {
        assert_eq!(grouped(0), "0");
        assert_eq!(grouped(999), "999");
        assert_eq!(grouped(20_513), "20 513");
        assert_eq!(grouped(1_234_567), "1 234 567");
    }
}
