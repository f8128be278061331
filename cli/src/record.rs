//! `dapf camera record`: writes the frames of a running instance's camera as the PNG
//! directory that `[camera] source = "replay"` plays back. `dapf camera check`
//! ([`crate::camera_check`]) checks a camera's configured pose against its frames.

use std::path::PathBuf;
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use dapf_camera::write_frame_png;
use dapf_runtime::{iceoryx2_config, LatestFrameReader, Trust};
use iceoryx2::prelude::*;

use crate::exit::{fail, BAD_INPUT, NO_INSTANCE};
use crate::supervise::{load, no_supervisor, Instance};

/// `dapf camera …`.
#[derive(Args, Debug)]
pub struct CameraArgs {
    #[command(subcommand)]
    command: CameraCommand,
}

#[derive(Subcommand, Debug)]
enum CameraCommand {
    /// Records the running camera's depth and colour frames as `depth_%06d.png` (16-bit
    /// grey, depth units) and `color_%06d.png` (RGB8) for `source = "replay"`.
    Record(RecordArgs),
    /// Checks each camera's configured pose and intrinsics against its live depth: the
    /// robot body rendered where the configuration puts the camera must cover the robot the
    /// camera measures (exit 1 when a camera's overlap is below --min-overlap).
    Check(crate::camera_check::CheckArgs),
}

#[derive(Args, Debug)]
struct RecordArgs {
    #[command(flatten)]
    instance: Instance,
    /// The camera to record, of `[cameras.<name>]`; without it the single camera of
    /// `[camera]` (a configuration with several cameras needs it).
    #[arg(long)]
    camera: Option<String>,
    /// Directory to write the frames into (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// How many frames to record, at least 1.
    #[arg(long, default_value_t = 30, allow_negative_numbers = true,
          value_parser = crate::input::whole(1, u64::MAX))]
    frames: u64,
    /// Give up when no new frame arrives for this long, s (> 0).
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    timeout_s: f64,
}

/// An iceoryx2 node of a tool (no signal handling of its own) on the instance of `config`.
pub(crate) fn tool_node(config: &dapf_config::Config) -> Result<Node<ipc::Service>> {
    let iox = iceoryx2_config(&config.supervisor.iceoryx2_prefix)?;
    NodeBuilder::new()
        .config(&iox)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| anyhow::anyhow!("iceoryx2 node: {e:?}"))
}

/// Runs `dapf camera`.
pub fn run(args: CameraArgs) -> Result<ExitCode> {
    match args.command {
        CameraCommand::Record(args) => record(args),
        CameraCommand::Check(args) => crate::camera_check::run(args),
    }
}

fn record(args: RecordArgs) -> Result<ExitCode> {
    if !(args.timeout_s.is_finite() && args.timeout_s > 0.0) {
        bail!("--timeout-s = {} must be > 0", args.timeout_s);
    }
    let (config, paths) = load(&args.instance.running()?)?;
    if paths.running_daemon()?.is_none() {
        return Err(no_supervisor(&paths));
    }
    let file = &paths.config_file;
    let camera = dapf_pipeline::camera(&config.sections, args.camera.as_deref().unwrap_or(""))
        .map_err(|e| fail(BAD_INPUT, format!("{}: {e}", file.display())))?;
    let services = camera.services();
    let node = tool_node(&config)?;
    let mut depth: LatestFrameReader<u16> =
        LatestFrameReader::new(&node, &services.depth, Trust::Any)?;
    let mut color: LatestFrameReader<u8> =
        LatestFrameReader::new(&node, &services.color, Trust::Any)?;
    std::fs::create_dir_all(&args.out).with_context(|| args.out.display().to_string())?;
    let timeout = Duration::from_secs_f64(args.timeout_s);
    let mut written = 0;
    let mut last_seq = 0;
    let mut last_frame = Instant::now();
    while written < args.frames {
        depth.poll();
        color.poll();
        let fresh = depth.latest().filter(|(h, _)| h.header.seq != last_seq);
        match (fresh, color.latest()) {
            (Some((d, pixels)), Some((c, bgr))) if c.header.seq == d.header.seq => {
                let k = d.intrinsics;
                write_frame_png(&args.out, written, k.width, k.height, pixels, Some(bgr))?;
                last_seq = d.header.seq;
                written += 1;
                last_frame = Instant::now();
            }
            _ if last_frame.elapsed() > timeout => {
                return Err(fail(
                    NO_INSTANCE,
                    format!(
                        "no {} frame for {:.1} s on {}: is the camera of the instance of {} \
                         running?",
                        camera.label(),
                        args.timeout_s,
                        services.depth,
                        file.display()
                    ),
                ))
            }
            _ => std::thread::sleep(Duration::from_millis(2)),
        }
    }
    println!("{written} frames written to {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
