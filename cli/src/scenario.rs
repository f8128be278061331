//! `dapf scenario NAME`: the chapter 8 experiments in the lockstep runner (dapf-scenario),
//! written per run to `OUT/<scenario>/<variant>/<controller>/` (`metrics.json`,
//! `timing.json`, plots; dapf-report), one summary line per run on stdout; `all` runs every
//! scenario for both controllers and writes `OUT/summary.md`. `dapf scenario run FILE.toml`
//! runs a user-written scene (FILE laid over `-c`, plus `[run]`) into `OUT` itself.

use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use anyhow::{Context, Result};
use clap::builder::TypedValueParser;
use clap::Args;
use dapf_apf::ControllerKind;
use dapf_report::{Metrics, RunMeta, StepTimes};
use dapf_scenario::{Options, RunSpec, Runner, Scenarios, SceneFile, StageConfigs, SCENARIOS};
use indicatif::{ProgressBar, ProgressStyle};

use crate::exit::{NO, OK};
use crate::recording::check_writable_dir;

/// Arguments of `dapf scenario`.
#[derive(Args, Debug)]
pub struct ScenarioArgs {
    /// A scenario (holding, link-aimed, tracking, tracking-repulsion, pickplace, reach-30,
    /// reach-100, random), all, or run (a scene file, FILE).
    #[arg(value_parser = scenario_name)]
    name: String,
    /// With `run`: the scene file, laid over `-c` (same tables and keys) plus `[run]`
    /// (`duration_s`, `hold`). Metrics and plots go straight into `--out`.
    #[arg(required_if_eq("name", "run"))]
    file: Option<PathBuf>,
    /// The controller (`dapf`: the dual APF, thesis ch. 6; `dls`: the reference DLS-APF,
    /// ch. 5); `all` runs both unless this is given. Default dapf.
    #[arg(long, value_parser = clap::builder::PossibleValuesParser::new(ControllerKind::NAMES)
        .try_map(|s| s.parse::<ControllerKind>()))]
    controller: Option<ControllerKind>,
    /// Seed of the camera noise and of the random scenario's paths, 0 to 2^64 - 1.
    #[arg(long, default_value_t = 1, allow_negative_numbers = true,
          value_parser = crate::input::whole(0, u64::MAX))]
    seed: u64,
    /// Output directory.
    #[arg(long, default_value = "report")]
    out: PathBuf,
    /// Task loops of the pickplace scenario.
    #[arg(long, default_value_t = 3, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u32).range(1..=1000))]
    cycles: u32,
    /// The configuration whose stage sections every scenario starts from.
    #[arg(short = 'c', long = "config", default_value = "config/default.toml")]
    config: PathBuf,
    /// Cameras every run renders and fuses: the first N of the configuration's (`[camera]`
    /// or `[cameras.*]`); 2 with a one-camera configuration adds a second camera at the
    /// robot's side (that of config/two-cameras.toml). Default: the configuration's.
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=4))]
    cameras: Option<u32>,
    /// Runs at once (each is single-threaded). Default: the machine's cores.
    #[arg(long, allow_negative_numbers = true, value_parser = clap::value_parser!(u32).range(1..=64))]
    jobs: Option<u32>,
    /// One JSON object per run on stdout ({"scenario", "controller", "dir", "wall_s",
    /// "metrics"}) instead of the summary line.
    #[arg(long)]
    json: bool,
}

fn scenario_name(s: &str) -> Result<String, String> {
    if s == "all" || s == "run" || SCENARIOS.contains(&s) {
        Ok(s.to_owned())
    } else {
        Err(format!(
            "expected one of {}, all, run",
            SCENARIOS.join(", ")
        ))
    }
}

/// `OUT/<scenario>/<variant>/<controller>`.
fn run_dir(out: &Path, meta: &RunMeta) -> PathBuf {
    let mut dir = out.to_path_buf();
    dir.extend(meta.scenario.split('/'));
    dir.join(&meta.controller)
}

fn summary_line(meta: &RunMeta, m: &Metrics, t: &StepTimes, wall_s: f64) -> String {
    let task = m
        .task_time_s
        .map_or_else(|| "-".to_owned(), |s| format!("{s:.2} s"));
    let rearm = m
        .task_time_rearm_s
        .map_or_else(|| "-".to_owned(), |s| format!("{s:.2} s"));
    let lost = m
        .time_lost_per_repulsion_s
        .map_or_else(|| "-".to_owned(), |s| format!("{s:.2} s"));
    format!(
        "{:<26} {:<4}  min sep {:>7.3} m (tcp {:.3})  <safety {:>6.2} s  moving contacts {}  \
         tcp disp {:.3} m (final {:.4})  blocked q1-q3 {:.2}/{:.2}/{:.2} s  speed ratio {:.3} (task {:.3}, repulsion {:.3}, resume overshoot {:.3})  \
         repulsions {} (lost {lost} each)  stops {:>2} (speed {}, sing {}, \
         prox {})  min|det J| {:.2e}  min|f3| {:.3}  min|h| {:.3}  min|g5| {:.3}  loops {} \
         (task {task}, with re-arms {rearm})  apf {:.1}/{:.1} us  driver {:.1}/{:.1} us \
         (median/max)  {:.1} s in {:.1} s",
        meta.scenario,
        meta.controller,
        m.min_separation_m,
        m.min_tcp_separation_m,
        m.time_below_safety_s,
        m.moving_contacts,
        m.tcp_max_displacement_m,
        m.final_tcp_error_m,
        m.blocked_s[0],
        m.blocked_s[1],
        m.blocked_s[2],
        m.max_speed_ratio,
        m.max_speed_ratio_task,
        m.max_speed_ratio_repulsion,
        m.resume_overshoot,
        m.repulsion_events,
        m.protective_stops.events,
        m.protective_stops.speed,
        m.protective_stops.singularity,
        m.protective_stops.proximity,
        m.min_abs_det_j_tcp,
        m.min_abs_f_q3,
        m.min_abs_h_q2q3,
        m.min_abs_g_q5,
        m.loops_completed,
        t.apf.median_us,
        t.apf.max_us,
        t.driver.median_us,
        t.driver.max_us,
        m.duration_s,
        wall_s,
    )
}

type Outcome = Result<(RunMeta, Metrics, StepTimes)>;

/// One run: simulate, judge, write into `dir(meta)`; its summary line (or, `json`, its
/// JSON object) on stdout.
fn execute(
    spec: &RunSpec,
    dir: &(dyn Fn(&RunMeta) -> PathBuf + Sync),
    bar: &ProgressBar,
    json: bool,
) -> Outcome {
    let started = Instant::now();
    let runner = Runner::new(spec).with_context(|| spec.name.clone())?;
    let mut done = 0;
    let trace = runner
        .run(|cycles| {
            bar.inc(cycles - done);
            done = cycles;
        })
        .with_context(|| spec.name.clone())?;
    bar.inc(trace.samples.len() as u64 - done);
    let metrics = Metrics::from_trace(&trace, &spec.stages.scenario.thresholds);
    let times = StepTimes::from_trace(&trace);
    let dir = dir(&trace.meta);
    let thresholds = &spec.stages.scenario.thresholds;
    dapf_report::write_run(&dir, &trace, &metrics, &times, thresholds)
        .with_context(|| format!("{}: writing {}", spec.name, dir.display()))?;
    let wall_s = started.elapsed().as_secs_f64();
    let line = if json {
        let metrics = serde_json::to_value(&metrics)?;
        serde_json::json!({
            "scenario": trace.meta.scenario,
            "controller": trace.meta.controller,
            "dir": dir,
            "wall_s": wall_s,
            "metrics": metrics,
        })
        .to_string()
    } else {
        summary_line(&trace.meta, &metrics, &times, wall_s)
    };
    bar.suspend(|| println!("{line}"));
    Ok((trace.meta, metrics, times))
}

/// Runs `dapf scenario`.
pub fn run(args: ScenarioArgs) -> Result<ExitCode> {
    if let (Some(file), "run") = (&args.file, args.name.as_str()) {
        return run_scene(&args, file);
    }
    if let Some(file) = &args.file {
        anyhow::bail!(
            "{}: a scene file goes with `dapf scenario run` only",
            file.display()
        );
    }
    let mut base = StageConfigs::load(&args.config)
        .with_context(|| format!("-c {}", args.config.display()))?;
    check_writable_dir(&args.out)?;
    if let Some(n) = args.cameras {
        base.set_cameras(n as usize)?;
    }
    let names: Vec<&str> = if args.name == "all" {
        SCENARIOS.to_vec()
    } else {
        vec![args.name.as_str()]
    };
    let controllers: Vec<ControllerKind> = match (args.controller, args.name == "all") {
        (Some(c), _) => vec![c],
        (None, true) => vec![ControllerKind::Dls, ControllerKind::Dapf],
        (None, false) => vec![ControllerKind::Dapf],
    };
    let mut specs = Vec::new();
    for name in &names {
        for &controller in &controllers {
            let options = Options {
                controller,
                seed: args.seed,
                cycles: args.cycles,
            };
            specs.extend(Scenarios::new(&base, options)?.runs(name)?);
        }
    }
    let total: u64 = specs
        .iter()
        .map(|s| (s.duration_s * s.stages.driver.rate_hz).round() as u64)
        .sum();
    let bar = ProgressBar::new(total).with_style(
        ProgressStyle::with_template(
            "{elapsed_precise} [{bar:40}] {percent:>3}% simulated, eta {eta} {msg}",
        )
        .context("progress bar template")?,
    );
    let jobs = args.jobs.map_or_else(
        || std::thread::available_parallelism().map_or(1, |n| n.get()),
        |j| j as usize,
    );
    let next = AtomicUsize::new(0);
    let results: Mutex<Vec<Option<Outcome>>> =
        Mutex::new(std::iter::repeat_with(|| None).take(specs.len()).collect());
    let started = Instant::now();
    std::thread::scope(|scope| {
        for _ in 0..jobs.min(specs.len()) {
            scope.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::Relaxed);
                let Some(spec) = specs.get(i) else { break };
                let outcome = execute(spec, &|meta| run_dir(&args.out, meta), &bar, args.json);
                if let Ok(mut r) = results.lock() {
                    r[i] = Some(outcome);
                }
            });
        }
    });
    bar.finish_and_clear();
    let results = results
        .into_inner()
        .map_err(|_| anyhow::anyhow!("a run panicked"))?;
    let mut ok = Vec::new();
    let mut failed = 0;
    for outcome in results.into_iter().flatten() {
        match outcome {
            Ok(run) => ok.push(run),
            Err(e) => {
                failed += 1;
                eprintln!("dapf: {e:#}");
            }
        }
    }
    eprintln!(
        "{} runs in {:.1} s ({} failed), written under {}",
        ok.len() + failed,
        started.elapsed().as_secs_f64(),
        failed,
        args.out.display()
    );
    if args.name == "all" {
        let path = dapf_report::write_summary(&args.out, &ok)?;
        eprintln!("summary: {}", path.display());
    }
    Ok(ExitCode::from(if failed == 0 { OK } else { NO }))
}

/// `dapf scenario run FILE`: one run of the scene into `--out` itself.
fn run_scene(args: &ScenarioArgs, file: &Path) -> Result<ExitCode> {
    let mut scene = SceneFile::load(file, &args.config)
        .with_context(|| format!("scene over -c {}", args.config.display()))?;
    if let Some(n) = args.cameras {
        scene.stages.set_cameras(n as usize)?;
    }
    let name = file
        .file_stem()
        .map_or_else(|| "scene".to_owned(), |s| s.to_string_lossy().into_owned());
    let options = Options {
        controller: args.controller.unwrap_or_default(),
        seed: args.seed,
        cycles: args.cycles,
    };
    let spec = Scenarios::new(&scene.stages, options)?.scene(&name, &scene.run)?;
    check_writable_dir(&args.out)?;
    let bar = ProgressBar::new((spec.duration_s * spec.stages.driver.rate_hz).round() as u64);
    let out = args.out.clone();
    execute(&spec, &move |_| out.clone(), &bar, args.json)?;
    bar.finish_and_clear();
    eprintln!("written under {}", args.out.display());
    Ok(ExitCode::SUCCESS)
}
