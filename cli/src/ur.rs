//! `dapf ur …`: a simulated UR e-Series controller (`sim`), a readiness check of a real
//! or simulated controller (`check`), and the control script (`script`). docs/ur.md.

use std::io::{BufRead, BufReader, Write};
use std::net::{TcpStream, ToSocketAddrs};
use std::process::ExitCode;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};
use clap::{Args, Subcommand};
use dapf_driver::DriverConfig;
use dapf_ur::backend::STATE_NAMES;
use dapf_ur::client::RtdeClient;
use dapf_ur::rtde::field;
use dapf_ur::state::{hold, robot_mode, runtime_state, safety_mode};
use dapf_ur::{SimOptions, UrBackend, UrSim};

use crate::exit::{NO, NO_INSTANCE};
use crate::supervise::Instance;

/// `dapf ur …`.
#[derive(Args, Debug)]
pub struct UrArgs {
    #[command(subcommand)]
    command: UrCommand,
}

#[derive(Subcommand, Debug)]
enum UrCommand {
    /// Runs a simulated UR e-Series controller (RTDE, dashboard, primary port and the
    /// control script's model, moving a simulated UR10e) until Ctrl-C or SIGTERM.
    Sim(SimArgs),
    /// Connects to a UR controller; prints its version, robot, safety and program state
    /// and the RTDE round trip. Exit 0: ready for dapf; 1: reachable, not ready; 3: not
    /// reachable.
    Check(CheckArgs),
    /// Prints dapf's control script for a configuration's `[driver.ur]`, to run it from
    /// a program on the robot (`driver.ur.upload_script = false`).
    Script(ScriptArgs),
    /// Sends one command to a controller's dashboard server (e.g. `unlock protective
    /// stop`; `dapf ur sim` also takes `sim protective stop`, …) and prints the answer.
    Dashboard(DashboardArgs),
}

#[derive(Args, Debug)]
struct DashboardArgs {
    /// The controller's address.
    host: String,
    /// The command, as one argument (quote it).
    command: String,
    /// Dashboard port.
    #[arg(long, default_value_t = 29999)]
    port: u16,
}

#[derive(Args, Debug)]
struct SimArgs {
    /// Address the servers listen on.
    #[arg(long, default_value = "127.0.0.1")]
    host: String,
    /// RTDE port.
    #[arg(long, default_value_t = 30004)]
    rtde_port: u16,
    /// Dashboard port.
    #[arg(long, default_value_t = 29999)]
    dashboard_port: u16,
    /// Primary port (takes the control script).
    #[arg(long, default_value_t = 30001)]
    primary_port: u16,
    /// Joint positions at start, rad, six comma-separated numbers (default: the default
    /// task's home).
    #[arg(long, allow_hyphen_values = true)]
    q: Option<String>,
    /// Seconds after a protective stop before it may be unlocked (UR: 5).
    #[arg(long, default_value_t = 5.0, allow_negative_numbers = true)]
    unlock_delay_s: f64,
}

#[derive(Args, Debug)]
struct CheckArgs {
    /// The controller's address.
    host: String,
    /// RTDE port.
    #[arg(long, default_value_t = 30004)]
    rtde_port: u16,
    /// Dashboard port.
    #[arg(long, default_value_t = 29999)]
    dashboard_port: u16,
    /// RTDE requests timed for the round trip, 1 to 100000.
    #[arg(long, default_value_t = 50, allow_negative_numbers = true,
          value_parser = clap::value_parser!(u32).range(1..=100_000))]
    samples: u32,
}

#[derive(Args, Debug)]
struct ScriptArgs {
    #[command(flatten)]
    instance: Instance,
    /// The address the robot connects back to (default: `driver.ur.reverse_host`).
    #[arg(long)]
    reverse_host: Option<String>,
}

/// Runs `dapf ur`.
pub fn run(args: UrArgs) -> Result<ExitCode> {
    match args.command {
        UrCommand::Sim(a) => sim(a),
        UrCommand::Check(a) => check(&a),
        UrCommand::Script(a) => script(a),
        UrCommand::Dashboard(a) => {
            let mut reader = connect_dashboard(&a.host, a.port)
                .with_context(|| format!("dashboard {}:{}", a.host, a.port))?;
            println!("{}", ask(&mut reader, a.command.trim())?);
            let _ = reader.get_mut().write_all(b"quit\n");
            Ok(ExitCode::SUCCESS)
        }
    }
}

fn parse_q(text: &str) -> Result<[f64; 6]> {
    let v: Vec<f64> = text
        .split(',')
        .map(|x| x.trim().parse::<f64>())
        .collect::<Result<_, _>>()
        .with_context(|| format!("--q {text:?}: six comma-separated numbers (rad)"))?;
    match <[f64; 6]>::try_from(v.as_slice()) {
        Ok(q) if q.iter().all(|x| x.is_finite()) => Ok(q),
        _ => bail!("--q {text:?}: six finite comma-separated numbers (rad)"),
    }
}

fn sim(a: SimArgs) -> Result<ExitCode> {
    if !(a.unlock_delay_s.is_finite() && a.unlock_delay_s >= 0.0) {
        bail!("--unlock-delay-s = {}: must be >= 0", a.unlock_delay_s);
    }
    let mut opts = SimOptions {
        host: a.host.clone(),
        rtde_port: a.rtde_port,
        dashboard_port: a.dashboard_port,
        primary_port: a.primary_port,
        unlock_delay_s: a.unlock_delay_s,
        ..SimOptions::default()
    };
    if let Some(q) = &a.q {
        opts.initial_q = parse_q(q)?;
    }
    let _log = dapf_runtime::init_logging("ur-sim", None, 1);
    // Block the stop signals before any thread starts, then wait for one.
    let mut signals = nix::sys::signal::SigSet::empty();
    signals.add(nix::sys::signal::Signal::SIGINT);
    signals.add(nix::sys::signal::Signal::SIGTERM);
    signals.thread_block().context("blocking SIGINT/SIGTERM")?;
    let sim = UrSim::start(opts).context("dapf ur sim")?;
    println!(
        "dapf ur sim: simulated UR10e controller; RTDE {h}:{}, dashboard {h}:{}, primary {h}:{}; Ctrl-C stops it",
        a.rtde_port,
        a.dashboard_port,
        a.primary_port,
        h = a.host
    );
    let _ = std::io::stdout().flush();
    let signal = signals.wait().context("waiting for SIGINT/SIGTERM")?;
    let s = sim.snapshot();
    sim.stop();
    // Whoever started it may have stopped reading.
    let _ = writeln!(
        std::io::stdout(),
        "dapf ur sim: {signal:?}: stopped after {:.1} s, {} programs, {} commands, {} deadman stops",
        s.t_s,
        s.programs,
        s.commands,
        s.deadman_stops
    );
    Ok(ExitCode::SUCCESS)
}

/// Sends one dashboard command and returns its answer line.
fn ask(reader: &mut BufReader<TcpStream>, cmd: &str) -> Result<String> {
    reader.get_mut().write_all(format!("{cmd}\n").as_bytes())?;
    let mut line = String::new();
    reader.read_line(&mut line)?;
    Ok(line.trim_end().to_owned())
}

/// A connection to a dashboard server, its welcome line read.
fn connect_dashboard(host: &str, port: u16) -> Result<BufReader<TcpStream>> {
    let addr = (host, port)
        .to_socket_addrs()?
        .next()
        .context("no address")?;
    let stream = TcpStream::connect_timeout(&addr, Duration::from_secs(2))?;
    stream.set_read_timeout(Some(Duration::from_secs(2)))?;
    let mut reader = BufReader::new(stream);
    let mut welcome = String::new();
    reader.read_line(&mut welcome)?;
    Ok(reader)
}

fn dashboard(host: &str, port: u16) -> Result<Vec<(String, String)>> {
    let mut reader = connect_dashboard(host, port)?;
    let mut out = Vec::new();
    for cmd in [
        "PolyscopeVersion",
        "robotmode",
        "safetystatus",
        "programState",
        "is in remote control",
    ] {
        out.push((cmd.to_owned(), ask(&mut reader, cmd)?));
    }
    let _ = reader.get_mut().write_all(b"quit\n");
    Ok(out)
}

fn check(a: &CheckArgs) -> Result<ExitCode> {
    println!("dapf ur check {}", a.host);
    match dashboard(&a.host, a.dashboard_port) {
        Ok(lines) => {
            for (cmd, answer) in lines {
                println!("  dashboard {cmd:<22} {answer}");
            }
        }
        Err(e) => println!(
            "  dashboard {}:{}: not reachable: {e:#}",
            a.host, a.dashboard_port
        ),
    }
    let rtde = || -> Result<_, dapf_ur::client::ClientError> {
        let mut c = RtdeClient::connect(&a.host, a.rtde_port, Duration::from_secs(2))?;
        c.negotiate()?;
        let version = c.controller_version()?;
        let mut rtt = Vec::with_capacity(a.samples as usize);
        for _ in 0..a.samples {
            let t = Instant::now();
            c.controller_version()?;
            rtt.push(t.elapsed().as_secs_f64() * 1e6);
        }
        c.setup_outputs(125.0, STATE_NAMES)?;
        c.start()?;
        let d = c.next_data()?;
        let (f, o) = (d.fields, d.offsets);
        let state = (
            field::i32_at(f, o[4]),
            field::i32_at(f, o[5]),
            field::u32_at(f, o[6]),
            field::f64_at(f, o[7]),
            field::vec6_at(f, o[1]),
        );
        Ok((version, rtt, state))
    };
    let (version, mut rtt, (robot, safety, runtime, scaling, q)) = match rtde() {
        Ok(v) => v,
        Err(e) => {
            println!("  RTDE: {e}");
            println!("not reachable");
            return Ok(ExitCode::from(NO_INSTANCE));
        }
    };
    rtt.sort_by(f64::total_cmp);
    println!("  controller version      {version}");
    println!("  robot mode              {}", robot_mode::name(robot));
    println!("  safety mode             {}", safety_mode::name(safety));
    println!("  program                 {}", runtime_state::name(runtime));
    println!("  speed scaling           {scaling:.2}");
    println!("  actual_q (rad)          {q:.4?}");
    println!(
        "  RTDE round trip         median {:.0} us, max {:.0} us ({} requests)",
        rtt[rtt.len() / 2],
        rtt[rtt.len() - 1],
        rtt.len()
    );
    // Ready for dapf: what the driver needs before its script can run (the program it
    // starts itself).
    match hold(robot, safety, runtime_state::PLAYING, true) {
        None => {
            println!("ready");
            Ok(ExitCode::SUCCESS)
        }
        Some(h) => {
            println!("not ready: {}", h.describe());
            Ok(ExitCode::from(NO))
        }
    }
}

fn script(a: ScriptArgs) -> Result<ExitCode> {
    let config = dapf_config::Config::load(&a.instance.given(), &dapf_scenario::SCHEMAS)?;
    let mut driver: DriverConfig = dapf_scenario::StageConfigs::from_config(&config)?.driver;
    if let Some(h) = a.reverse_host {
        driver.ur.reverse_host = h;
    }
    let params = UrBackend::new(&driver).script();
    if params.host.is_empty() {
        bail!(
            "{}: driver.ur.reverse_host is empty: pass --reverse-host with the address the robot \
             reaches this computer at",
            a.instance.given().display()
        );
    }
    print!("{}", params.render());
    Ok(ExitCode::SUCCESS)
}
