//! `dapf ur sim`: a simulated UR e-Series controller, the robot side of the protocols the
//! `ur` backend speaks, to test against where no URSim runs.
//!
//! - **RTDE server** ([`SimOptions::rtde_port`], UR: 30004), protocol version 2, any
//!   number of clients, each streaming its output recipe at its own frequency (≤ 500 Hz,
//!   every `500 / frequency` control ticks). Outputs: see [`output_type`]; inputs: the
//!   general-purpose input registers and the speed slider. Other names are `NOT_FOUND`,
//!   an input another client set up is `IN_USE`.
//! - **Dashboard server** (29999): the text commands of UR's dashboard server that a
//!   driver uses (`PolyscopeVersion`, `robotmode`, `safetymode`, `safetystatus`,
//!   `programState`, `running`, `is in remote control`, `play`, `stop`, `power on`,
//!   `power off`, `brake release`, `unlock protective stop`, `close safety popup`,
//!   `quit`), and the fault injections of the simulator, `sim …` ([`Fault`]).
//! - **Primary port** (30001): takes a script. A dapf control script
//!   ([`crate::script`]) is run by the simulator's model of it: it connects back to the
//!   driver, follows SPEEDJ commands with `speedj`'s acceleration, and stops the arm and
//!   ends on a STOPPED command or when no command arrives within the last command's
//!   timeout (the deadman). Any other script is refused (logged): the simulator runs no
//!   URScript interpreter.
//! - **The arm**: a UR10e joint-velocity loop at 500 Hz. The target velocity moves to the
//!   program's `speedj` velocity (times the speed slider) at `speedj`'s acceleration,
//!   within UR's joint speed limits; the target position is its integral; the actual joint
//!   velocity follows the target through a first-order lag of [`SimOptions::lag_s`].
//!   Without a playing program, or in a protective or emergency stop, the target velocity
//!   brakes to 0 at [`SimOptions::stop_accel_rad_s2`]. A protective stop, an emergency
//!   stop and power off also end the program (the reverse connection closes), as on a
//!   real controller run headless.

use std::collections::HashMap;
use std::f64::consts::FRAC_PI_2;
use std::io::{self, BufRead, BufReader, ErrorKind, Read, Write};
use std::net::{Shutdown, TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::{self, JoinHandle};
use std::time::{Duration, Instant};

use crate::reverse::{self, ControlMode, MESSAGE_LEN};
use crate::rtde::{
    decode_client, encode_server, field, frame, split_names, ClientPackage, DataType,
    ServerPackage, Text,
};
use crate::script::ScriptParams;
use crate::state::{robot_mode, runtime_state, safety_mode};

/// The controller's control rate, Hz.
pub const CONTROL_HZ: f64 = 500.0;
/// The controller version the simulator reports.
pub const VERSION: (u32, u32, u32, u32) = (5, 15, 0, 0);
/// UR10e joint speed limits, rad/s (120°/s for base and shoulder, 180°/s for the others).
#[allow(clippy::approx_constant)]
pub const UR10E_SPEED_LIMITS: [f64; 6] = [2.0944, 2.0944, 3.1416, 3.1416, 3.1416, 3.1416];

/// How the simulator starts.
#[derive(Clone, Debug, PartialEq)]
pub struct SimOptions {
    /// The address its servers listen on.
    pub host: String,
    /// RTDE port.
    pub rtde_port: u16,
    /// Dashboard port.
    pub dashboard_port: u16,
    /// Primary port.
    pub primary_port: u16,
    /// Joint positions at start, rad.
    pub initial_q: [f64; 6],
    /// Time constant of the actual velocity's lag behind the target, s.
    pub lag_s: f64,
    /// Deceleration of a stop (no program, protective stop, deadman), rad/s².
    pub stop_accel_rad_s2: f64,
    /// How long after a protective stop it may be unlocked, s (UR: 5).
    pub unlock_delay_s: f64,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            host: "127.0.0.1".into(),
            rtde_port: 30004,
            dashboard_port: 29999,
            primary_port: 30001,
            // The default task's home (config/default.toml [task] home).
            initial_q: [0.0, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, -FRAC_PI_2, 0.0],
            lag_s: 0.004,
            stop_accel_rad_s2: 10.0,
            unlock_delay_s: 5.0,
        }
    }
}

/// A fault the simulator can be told to produce (dashboard `sim …` commands).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Fault {
    /// `sim protective stop`.
    ProtectiveStop,
    /// `sim estop`: robot emergency stop, power off.
    EmergencyStop,
    /// `sim estop release`: safety back to normal (power still off).
    ReleaseEmergencyStop,
    /// `sim drop rtde N`: the next N ticks send no data package to any client.
    DropRtde(u32),
    /// `sim stall reverse MS`: the program reads no command for MS ms.
    StallReverse(u32),
    /// `sim speed F`: the speed slider, in [0, 1].
    SpeedSlider(f64),
}

/// What the simulated arm and controller are doing.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Snapshot {
    /// Controller time, s.
    pub t_s: f64,
    /// Control ticks since start.
    pub tick: u64,
    /// Actual joint positions, rad.
    pub q: [f64; 6],
    /// Actual joint velocities, rad/s.
    pub qd: [f64; 6],
    /// Target joint positions, rad.
    pub target_q: [f64; 6],
    /// Target joint velocities, rad/s.
    pub target_qd: [f64; 6],
    /// `robot_mode`.
    pub robot_mode: i32,
    /// `safety_mode`.
    pub safety_mode: i32,
    /// `runtime_state`.
    pub runtime_state: u32,
    /// The speed slider.
    pub speed_fraction: f64,
    /// Programs started so far.
    pub programs: u64,
    /// Times the deadman stopped the arm.
    pub deadman_stops: u64,
    /// Commands the program received.
    pub commands: u64,
    /// `CLOCK_MONOTONIC` time the last command was received, ns (0: none yet).
    pub last_command_ns: u64,
}

#[derive(Debug)]
struct Robot {
    t_s: f64,
    tick: u64,
    q: [f64; 6],
    qd: [f64; 6],
    target_q: [f64; 6],
    target_qd: [f64; 6],
    target_qdd: [f64; 6],
    speedj: [f64; 6],
    accel: f64,
    robot_mode: i32,
    safety_mode: i32,
    runtime_state: u32,
    speed_fraction: f64,
    protective_at: f64,
    /// Identifies the playing program; bumped when one starts or is stopped.
    program_gen: u64,
    programs: u64,
    deadman_stops: u64,
    commands: u64,
    last_command_ns: u64,
    last_script: Option<ScriptParams>,
    drop_ticks: u32,
    stall: Option<Duration>,
    int_in: [i32; 48],
    double_in: [f64; 48],
    bits_in: [u32; 2],
    input_owner: HashMap<String, u64>,
}

struct Shared {
    opts: SimOptions,
    robot: Mutex<Robot>,
    tick: Condvar,
    stop: AtomicBool,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Robot> {
        self.robot
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner)
    }
}

/// A running simulator; [`UrSim::stop`] (or drop) ends it.
pub struct UrSim {
    shared: Arc<Shared>,
    handles: Vec<JoinHandle<()>>,
}

fn listen(host: &str, port: u16, what: &str) -> io::Result<TcpListener> {
    let l = TcpListener::bind((host, port))
        .map_err(|e| io::Error::new(e.kind(), format!("{what} on {host}:{port}: {e}")))?;
    l.set_nonblocking(true)?;
    Ok(l)
}

impl UrSim {
    /// Binds the three ports and starts the controller.
    ///
    /// # Errors
    /// A port cannot be bound (the message names it).
    pub fn start(opts: SimOptions) -> io::Result<UrSim> {
        let rtde = listen(&opts.host, opts.rtde_port, "RTDE")?;
        let dash = listen(&opts.host, opts.dashboard_port, "dashboard")?;
        let primary = listen(&opts.host, opts.primary_port, "primary")?;
        let q = opts.initial_q;
        let shared = Arc::new(Shared {
            robot: Mutex::new(Robot {
                t_s: 0.0,
                tick: 0,
                q,
                qd: [0.0; 6],
                target_q: q,
                target_qd: [0.0; 6],
                target_qdd: [0.0; 6],
                speedj: [0.0; 6],
                accel: opts.stop_accel_rad_s2,
                robot_mode: robot_mode::RUNNING,
                safety_mode: safety_mode::NORMAL,
                runtime_state: runtime_state::STOPPED,
                speed_fraction: 1.0,
                protective_at: f64::NEG_INFINITY,
                program_gen: 0,
                programs: 0,
                deadman_stops: 0,
                commands: 0,
                last_command_ns: 0,
                last_script: None,
                drop_ticks: 0,
                stall: None,
                int_in: [0; 48],
                double_in: [0.0; 48],
                bits_in: [0; 2],
                input_owner: HashMap::new(),
            }),
            opts,
            tick: Condvar::new(),
            stop: AtomicBool::new(false),
        });
        let mut handles = Vec::new();
        let s = shared.clone();
        handles.push(thread::spawn(move || control_loop(&s)));
        for (listener, kind) in [(rtde, 0u8), (dash, 1), (primary, 2)] {
            let s = shared.clone();
            handles.push(thread::spawn(move || accept_loop(&s, &listener, kind)));
        }
        Ok(UrSim { shared, handles })
    }

    /// What the arm and the controller are doing now.
    #[must_use]
    pub fn snapshot(&self) -> Snapshot {
        snapshot(&self.shared.lock())
    }

    /// Produces a fault; the reply the dashboard would give.
    pub fn inject(&self, fault: Fault) -> String {
        inject(&self.shared, fault)
    }

    /// Stops every thread and closes the ports.
    pub fn stop(mut self) {
        self.halt();
    }

    fn halt(&mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.shared.tick.notify_all();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

impl Drop for UrSim {
    fn drop(&mut self) {
        self.halt();
    }
}

fn snapshot(r: &Robot) -> Snapshot {
    Snapshot {
        t_s: r.t_s,
        tick: r.tick,
        q: r.q,
        qd: r.qd,
        target_q: r.target_q,
        target_qd: r.target_qd,
        robot_mode: r.robot_mode,
        safety_mode: r.safety_mode,
        runtime_state: r.runtime_state,
        speed_fraction: r.speed_fraction,
        programs: r.programs,
        deadman_stops: r.deadman_stops,
        commands: r.commands,
        last_command_ns: r.last_command_ns,
    }
}

/// Ends the playing program, if any (its connection closes).
fn end_program(r: &mut Robot, why: &str) {
    if r.runtime_state == runtime_state::PLAYING {
        tracing::info!("dapf ur sim: program stopped: {why}");
    }
    r.runtime_state = runtime_state::STOPPED;
    r.program_gen += 1;
    r.speedj = [0.0; 6];
}

fn inject(shared: &Shared, fault: Fault) -> String {
    let mut r = shared.lock();
    match fault {
        Fault::ProtectiveStop => {
            r.safety_mode = safety_mode::PROTECTIVE_STOP;
            r.protective_at = r.t_s;
            end_program(&mut r, "protective stop");
            "protective stop".into()
        }
        Fault::EmergencyStop => {
            r.safety_mode = safety_mode::ROBOT_EMERGENCY_STOP;
            r.robot_mode = robot_mode::POWER_OFF;
            end_program(&mut r, "emergency stop");
            "emergency stop".into()
        }
        Fault::ReleaseEmergencyStop => {
            if matches!(
                r.safety_mode,
                safety_mode::ROBOT_EMERGENCY_STOP | safety_mode::SYSTEM_EMERGENCY_STOP
            ) {
                r.safety_mode = safety_mode::NORMAL;
                "emergency stop released".into()
            } else {
                "no emergency stop to release".into()
            }
        }
        Fault::DropRtde(n) => {
            r.drop_ticks = n;
            format!("dropping the next {n} RTDE data packages")
        }
        Fault::StallReverse(ms) => {
            r.stall = Some(Duration::from_millis(u64::from(ms)));
            format!("stalling the reverse connection for {ms} ms")
        }
        Fault::SpeedSlider(f) => {
            r.speed_fraction = f.clamp(0.0, 1.0);
            format!("speed slider {:.2}", r.speed_fraction)
        }
    }
}

fn control_loop(shared: &Shared) {
    let dt = 1.0 / CONTROL_HZ;
    let period = Duration::from_secs_f64(dt);
    let lag = 1.0 - (-dt / shared.opts.lag_s.max(1e-6)).exp();
    let start = Instant::now();
    let mut next = start + period;
    while !shared.stop.load(Ordering::Acquire) {
        let now = Instant::now();
        if next > now {
            thread::sleep(next - now);
        }
        next += period;
        {
            let mut r = shared.lock();
            let moving = r.runtime_state == runtime_state::PLAYING
                && r.robot_mode == robot_mode::RUNNING
                && matches!(r.safety_mode, safety_mode::NORMAL | safety_mode::REDUCED);
            let (goal, accel) = if moving {
                let f = r.speed_fraction;
                (r.speedj.map(|v| v * f), r.accel)
            } else {
                ([0.0; 6], shared.opts.stop_accel_rad_s2)
            };
            for j in 0..6 {
                let lim = UR10E_SPEED_LIMITS[j];
                let want = goal[j].clamp(-lim, lim);
                let dv = (want - r.target_qd[j]).clamp(-accel * dt, accel * dt);
                r.target_qdd[j] = dv / dt;
                r.target_qd[j] += dv;
                r.target_q[j] += r.target_qd[j] * dt;
                let qd = r.qd[j] + (r.target_qd[j] - r.qd[j]) * lag;
                r.qd[j] = qd;
                r.q[j] += qd * dt;
            }
            r.t_s = start.elapsed().as_secs_f64();
            r.tick += 1;
            r.drop_ticks = r.drop_ticks.saturating_sub(1);
        }
        shared.tick.notify_all();
    }
}

fn accept_loop(shared: &Arc<Shared>, listener: &TcpListener, kind: u8) {
    let mut client_id = 0u64;
    while !shared.stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, _)) => {
                client_id += 1;
                let (s, id) = (shared.clone(), client_id);
                let _ = stream.set_nonblocking(false);
                thread::spawn(move || {
                    let result = match kind {
                        0 => rtde_client(&s, stream, id),
                        1 => dashboard_client(&s, stream),
                        _ => primary_client(&s, stream),
                    };
                    if let Err(e) = result {
                        tracing::debug!("dapf ur sim: connection ended: {e}");
                    }
                });
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => thread::sleep(Duration::from_millis(5)),
            Err(e) => {
                tracing::warn!("dapf ur sim: accept: {e}");
                thread::sleep(Duration::from_millis(50));
            }
        }
    }
}

/// An output variable of a recipe.
#[derive(Clone, Copy, Debug)]
enum Out {
    Timestamp,
    TargetQ,
    TargetQd,
    TargetQdd,
    ActualQ,
    ActualQd,
    RobotMode,
    JointMode,
    SafetyMode,
    SafetyStatus,
    RuntimeState,
    SpeedScaling,
    TargetSpeedFraction,
    RobotStatusBits,
    SafetyStatusBits,
    DigitalBits,
    ZeroInt,
    ZeroDouble,
    ZeroBits,
    InInt(usize),
    InDouble(usize),
    InBits(usize),
}

/// An input variable of a recipe.
#[derive(Clone, Copy, Debug)]
enum In {
    Int(usize),
    Double(usize),
    Bits(usize),
    SliderMask,
    SliderFraction,
}

fn register(name: &str, prefix: &str) -> Option<usize> {
    name.strip_prefix(prefix)?
        .parse::<usize>()
        .ok()
        .filter(|i| *i < 48)
}

fn bits_register(name: &str, prefix: &str) -> Option<usize> {
    match name.strip_prefix(prefix)? {
        "0_to_31" => Some(0),
        "32_to_63" => Some(1),
        _ => None,
    }
}

/// The type of an output variable the simulator has: `timestamp`, `target_q`,
/// `target_qd`, `target_qdd`, `actual_q`, `actual_qd`, `robot_mode`, `joint_mode`,
/// `safety_mode`, `safety_status`, `runtime_state`, `speed_scaling`,
/// `target_speed_fraction`, `robot_status_bits`, `safety_status_bits`,
/// `actual_digital_input_bits`, `actual_digital_output_bits`, `output_int_register_N`,
/// `output_double_register_N`, `output_bit_registers0_to_31` / `32_to_63` (0: no program
/// writes them), and the input registers (what clients wrote).
#[must_use]
pub fn output_type(name: &str) -> Option<DataType> {
    out_var(name).map(|(t, _)| t)
}

fn out_var(name: &str) -> Option<(DataType, Out)> {
    use DataType as T;
    Some(match name {
        "timestamp" => (T::Double, Out::Timestamp),
        "target_q" => (T::Vector6d, Out::TargetQ),
        "target_qd" => (T::Vector6d, Out::TargetQd),
        "target_qdd" => (T::Vector6d, Out::TargetQdd),
        "actual_q" => (T::Vector6d, Out::ActualQ),
        "actual_qd" => (T::Vector6d, Out::ActualQd),
        "robot_mode" => (T::Int32, Out::RobotMode),
        "joint_mode" => (T::Vector6Int32, Out::JointMode),
        "safety_mode" => (T::Int32, Out::SafetyMode),
        "safety_status" => (T::Int32, Out::SafetyStatus),
        "runtime_state" => (T::Uint32, Out::RuntimeState),
        "speed_scaling" => (T::Double, Out::SpeedScaling),
        "target_speed_fraction" => (T::Double, Out::TargetSpeedFraction),
        "robot_status_bits" => (T::Uint32, Out::RobotStatusBits),
        "safety_status_bits" => (T::Uint32, Out::SafetyStatusBits),
        "actual_digital_input_bits" | "actual_digital_output_bits" => (T::Uint64, Out::DigitalBits),
        _ => {
            if register(name, "output_int_register_").is_some() {
                (T::Int32, Out::ZeroInt)
            } else if register(name, "output_double_register_").is_some() {
                (T::Double, Out::ZeroDouble)
            } else if bits_register(name, "output_bit_registers").is_some() {
                (T::Uint32, Out::ZeroBits)
            } else if let Some(i) = register(name, "input_int_register_") {
                (T::Int32, Out::InInt(i))
            } else if let Some(i) = register(name, "input_double_register_") {
                (T::Double, Out::InDouble(i))
            } else if let Some(i) = bits_register(name, "input_bit_registers") {
                (T::Uint32, Out::InBits(i))
            } else {
                return None;
            }
        }
    })
}

fn in_var(name: &str) -> Option<(DataType, In)> {
    Some(match name {
        "speed_slider_mask" => (DataType::Uint32, In::SliderMask),
        "speed_slider_fraction" => (DataType::Double, In::SliderFraction),
        _ => {
            if let Some(i) = register(name, "input_int_register_") {
                (DataType::Int32, In::Int(i))
            } else if let Some(i) = register(name, "input_double_register_") {
                (DataType::Double, In::Double(i))
            } else if let Some(i) = bits_register(name, "input_bit_registers") {
                (DataType::Uint32, In::Bits(i))
            } else {
                return None;
            }
        }
    })
}

fn put_outputs(r: &Robot, vars: &[Out], out: &mut Vec<u8>) {
    let f64s = |out: &mut Vec<u8>, v: &[f64]| {
        for x in v {
            out.extend_from_slice(&x.to_be_bytes());
        }
    };
    let running = r.robot_mode == robot_mode::RUNNING;
    for v in vars {
        match *v {
            Out::Timestamp => f64s(out, &[r.t_s]),
            Out::TargetQ => f64s(out, &r.target_q),
            Out::TargetQd => f64s(out, &r.target_qd),
            Out::TargetQdd => f64s(out, &r.target_qdd),
            Out::ActualQ => f64s(out, &r.q),
            Out::ActualQd => f64s(out, &r.qd),
            Out::RobotMode => out.extend_from_slice(&r.robot_mode.to_be_bytes()),
            Out::JointMode => {
                // UR joint modes: 253 running, 239 power off, 245 idle (brakes on).
                let m: i32 = match r.robot_mode {
                    robot_mode::RUNNING => 253,
                    robot_mode::IDLE => 245,
                    _ => 239,
                };
                for _ in 0..6 {
                    out.extend_from_slice(&m.to_be_bytes());
                }
            }
            Out::SafetyMode | Out::SafetyStatus => {
                out.extend_from_slice(&r.safety_mode.to_be_bytes())
            }
            Out::RuntimeState => out.extend_from_slice(&r.runtime_state.to_be_bytes()),
            Out::SpeedScaling => f64s(out, &[if running { r.speed_fraction } else { 0.0 }]),
            Out::TargetSpeedFraction => f64s(out, &[r.speed_fraction]),
            Out::RobotStatusBits => {
                let bits = u32::from(r.robot_mode >= robot_mode::POWER_ON)
                    | u32::from(r.runtime_state == runtime_state::PLAYING) << 1;
                out.extend_from_slice(&bits.to_be_bytes());
            }
            Out::SafetyStatusBits => {
                let bit = match r.safety_mode {
                    safety_mode::NORMAL => 0,
                    safety_mode::REDUCED => 1,
                    safety_mode::PROTECTIVE_STOP => 2,
                    safety_mode::RECOVERY => 3,
                    safety_mode::SAFEGUARD_STOP => 4,
                    safety_mode::SYSTEM_EMERGENCY_STOP => 5,
                    safety_mode::ROBOT_EMERGENCY_STOP => 6,
                    safety_mode::VIOLATION => 8,
                    _ => 9,
                };
                out.extend_from_slice(&(1u32 << bit).to_be_bytes());
            }
            Out::DigitalBits => out.extend_from_slice(&0u64.to_be_bytes()),
            Out::ZeroInt => out.extend_from_slice(&0i32.to_be_bytes()),
            Out::ZeroDouble => f64s(out, &[0.0]),
            Out::ZeroBits => out.extend_from_slice(&0u32.to_be_bytes()),
            Out::InInt(i) => out.extend_from_slice(&r.int_in[i].to_be_bytes()),
            Out::InDouble(i) => f64s(out, &[r.double_in[i]]),
            Out::InBits(i) => out.extend_from_slice(&r.bits_in[i].to_be_bytes()),
        }
    }
}

struct RtdeSession {
    id: u64,
    outputs: Vec<Out>,
    output_recipe: u8,
    decimation: u64,
    started: bool,
    inputs: Vec<Vec<(DataType, In)>>,
    owned: Vec<String>,
    slider_mask: u32,
}

fn rtde_client(shared: &Shared, mut stream: TcpStream, id: u64) -> io::Result<()> {
    stream.set_nodelay(true)?;
    stream.set_nonblocking(true)?;
    let mut s = RtdeSession {
        id,
        outputs: Vec::new(),
        output_recipe: 0,
        decimation: 1,
        started: false,
        inputs: Vec::new(),
        owned: Vec::new(),
        slider_mask: 0,
    };
    let result = rtde_serve(shared, &mut stream, &mut s);
    let mut r = shared.lock();
    for name in &s.owned {
        r.input_owner.remove(name);
    }
    result
}

fn write_all_blocking(stream: &mut TcpStream, mut buf: &[u8]) -> io::Result<()> {
    let start = Instant::now();
    while !buf.is_empty() {
        match stream.write(buf) {
            Ok(0) => return Err(io::Error::new(ErrorKind::WriteZero, "closed")),
            Ok(n) => buf = &buf[n..],
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if start.elapsed() > Duration::from_millis(500) {
                    return Err(io::Error::new(ErrorKind::TimedOut, "client does not read"));
                }
                thread::sleep(Duration::from_micros(200));
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(())
}

fn rtde_serve(shared: &Shared, stream: &mut TcpStream, s: &mut RtdeSession) -> io::Result<()> {
    let mut rx = vec![0u8; 2 * crate::rtde::MAX_PACKAGE_LEN];
    let mut len = 0;
    let mut tx = Vec::with_capacity(4096);
    let mut last_tick = shared.lock().tick;
    loop {
        if shared.stop.load(Ordering::Acquire) {
            return Ok(());
        }
        // Wait for the next control tick.
        let (tick, send) = {
            let mut r = shared.lock();
            while r.tick == last_tick && !shared.stop.load(Ordering::Acquire) {
                r = shared
                    .tick
                    .wait_timeout(r, Duration::from_millis(20))
                    .unwrap_or_else(std::sync::PoisonError::into_inner)
                    .0;
            }
            (r.tick, r.drop_ticks == 0)
        };
        last_tick = tick;
        // Everything the client sent.
        loop {
            match stream.read(&mut rx[len..]) {
                Ok(0) => return Ok(()),
                Ok(n) => len += n,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) => return Err(e),
            }
            if len == rx.len() {
                break;
            }
        }
        let mut used = 0;
        tx.clear();
        loop {
            match frame(&rx[used..len]) {
                Ok(Some((_, _, n))) => {
                    handle(shared, s, &rx[used..used + n], &mut tx);
                    used += n;
                }
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("dapf ur sim: RTDE client {}: {e}; closing", s.id);
                    return Ok(());
                }
            }
        }
        rx.copy_within(used..len, 0);
        len -= used;
        if s.started && send && tick % s.decimation == 0 {
            let start = tx.len();
            tx.extend_from_slice(&[0, 0, crate::rtde::kind::DATA_PACKAGE, s.output_recipe]);
            put_outputs(&shared.lock(), &s.outputs, &mut tx);
            let n = (tx.len() - start) as u16;
            tx[start..start + 2].copy_from_slice(&n.to_be_bytes());
        }
        if !tx.is_empty() {
            write_all_blocking(stream, &tx)?;
        }
    }
}

fn reply(pkg: &ServerPackage<'_>, tx: &mut Vec<u8>) {
    // Replies of the simulator are short: far below the package limit.
    let _ = encode_server(pkg, tx);
}

fn handle(shared: &Shared, s: &mut RtdeSession, bytes: &[u8], tx: &mut Vec<u8>) {
    let pkg = match decode_client(bytes) {
        Ok(p) => p,
        Err(e) => {
            tracing::debug!("dapf ur sim: RTDE client {}: {e}", s.id);
            let msg = e.to_string();
            let msg = &msg[..msg.len().min(255)];
            reply(
                &ServerPackage::Text(Text {
                    message: msg,
                    source: "dapf ur sim",
                    level: 1,
                }),
                tx,
            );
            return;
        }
    };
    match pkg {
        ClientPackage::RequestProtocolVersion { version } => {
            reply(
                &ServerPackage::ProtocolVersion {
                    accepted: version == 2,
                },
                tx,
            );
        }
        ClientPackage::GetControllerVersion => reply(
            &ServerPackage::ControllerVersion {
                major: VERSION.0,
                minor: VERSION.1,
                bugfix: VERSION.2,
                build: VERSION.3,
            },
            tx,
        ),
        ClientPackage::SetupOutputs { frequency, names } => {
            let mut types = Vec::new();
            let mut vars = Vec::new();
            let mut ok = true;
            for name in split_names(names) {
                match out_var(name) {
                    Some((t, v)) => {
                        types.push(t.name());
                        vars.push(v);
                    }
                    None => {
                        types.push("NOT_FOUND");
                        ok = false;
                    }
                }
            }
            let rate_ok = frequency > 0.0 && frequency <= CONTROL_HZ;
            let id = if ok && rate_ok && !vars.is_empty() {
                s.outputs = vars;
                s.output_recipe = 1;
                s.decimation = ((CONTROL_HZ / frequency).round() as u64).max(1);
                1
            } else {
                if !rate_ok {
                    tracing::warn!(
                        "dapf ur sim: RTDE client {}: frequency {frequency} Hz refused",
                        s.id
                    );
                }
                0
            };
            let types = types.join(",");
            reply(
                &ServerPackage::OutputSetup {
                    recipe_id: id,
                    types: &types,
                },
                tx,
            );
        }
        ClientPackage::SetupInputs { names } => {
            let mut types = Vec::new();
            let mut vars = Vec::new();
            let mut ok = true;
            let r = shared.lock();
            for name in split_names(names) {
                match in_var(name) {
                    Some(_) if r.input_owner.get(name).is_some_and(|o| *o != s.id) => {
                        types.push("IN_USE");
                        ok = false;
                    }
                    Some((t, v)) => {
                        types.push(t.name());
                        vars.push((t, v, name.to_owned()));
                    }
                    None => {
                        types.push("NOT_FOUND");
                        ok = false;
                    }
                }
            }
            drop(r);
            let id = if ok && !vars.is_empty() && s.inputs.len() < 254 {
                let mut r = shared.lock();
                for (_, _, name) in &vars {
                    r.input_owner.insert(name.clone(), s.id);
                    s.owned.push(name.clone());
                }
                s.inputs
                    .push(vars.into_iter().map(|(t, v, _)| (t, v)).collect());
                // Output recipe 1; input recipes from 2.
                (s.inputs.len() + 1) as u8
            } else {
                0
            };
            let types = types.join(",");
            reply(
                &ServerPackage::InputSetup {
                    recipe_id: id,
                    types: &types,
                },
                tx,
            );
        }
        ClientPackage::Start => {
            s.started = s.output_recipe != 0;
            reply(
                &ServerPackage::Started {
                    accepted: s.started,
                },
                tx,
            );
        }
        ClientPackage::Pause => {
            s.started = false;
            reply(&ServerPackage::Paused { accepted: true }, tx);
        }
        ClientPackage::Data { recipe_id, fields } => {
            let Some(vars) = usize::from(recipe_id)
                .checked_sub(2)
                .and_then(|i| s.inputs.get(i))
            else {
                return;
            };
            let need: usize = vars.iter().map(|(t, _)| t.size()).sum();
            if fields.len() != need {
                return;
            }
            let mut r = shared.lock();
            let mut at = 0;
            let mut fraction = None;
            for (t, v) in vars {
                match *v {
                    In::Int(i) => r.int_in[i] = field::i32_at(fields, at),
                    In::Double(i) => r.double_in[i] = field::f64_at(fields, at),
                    In::Bits(i) => r.bits_in[i] = field::u32_at(fields, at),
                    In::SliderMask => s.slider_mask = field::u32_at(fields, at),
                    In::SliderFraction => fraction = Some(field::f64_at(fields, at)),
                }
                at += t.size();
            }
            if let Some(f) = fraction.filter(|f| s.slider_mask == 1 && f.is_finite()) {
                r.speed_fraction = f.clamp(0.0, 1.0);
            }
        }
        ClientPackage::Text(t) => {
            tracing::info!(
                "dapf ur sim: RTDE client {} says: {} ({})",
                s.id,
                t.message,
                t.source
            );
        }
    }
}

/// The dashboard's answer to one command line.
fn dashboard(shared: &Arc<Shared>, line: &str) -> String {
    let cmd = line.trim();
    let mut r = shared.lock();
    match cmd {
        "PolyscopeVersion" => format!(
            "URSoftware {}.{}.{}.{} (dapf ur sim {})",
            VERSION.0,
            VERSION.1,
            VERSION.2,
            VERSION.3,
            env!("CARGO_PKG_VERSION")
        ),
        "robotmode" => format!("Robotmode: {}", robot_mode::name(r.robot_mode)),
        "safetymode" => format!("Safetymode: {}", safety_mode::name(r.safety_mode)),
        "safetystatus" => format!("Safetystatus: {}", safety_mode::name(r.safety_mode)),
        "programState" => {
            let name = if r.last_script.is_some() {
                "dapf_control"
            } else {
                "<unnamed>"
            };
            format!("{} {name}", runtime_state::name(r.runtime_state))
        }
        "running" => format!(
            "Program running: {}",
            r.runtime_state == runtime_state::PLAYING
        ),
        "is in remote control" => "true".into(),
        "play" => match r.last_script.clone() {
            Some(p) if can_run(&r) => {
                drop(r);
                start_program(shared, p);
                "Starting program".into()
            }
            _ => "Failed to execute: play".into(),
        },
        "stop" => {
            end_program(&mut r, "dashboard stop");
            "Stopped".into()
        }
        "power on" => {
            if r.robot_mode == robot_mode::POWER_OFF
                && matches!(r.safety_mode, safety_mode::NORMAL | safety_mode::REDUCED)
            {
                r.robot_mode = robot_mode::IDLE;
                "Powering on".into()
            } else {
                "Failed to execute: power on".into()
            }
        }
        "power off" => {
            r.robot_mode = robot_mode::POWER_OFF;
            end_program(&mut r, "power off");
            "Powering off".into()
        }
        "brake release" => {
            if r.robot_mode == robot_mode::IDLE {
                r.robot_mode = robot_mode::RUNNING;
                "Brake releasing".into()
            } else {
                "Failed to execute: brake release".into()
            }
        }
        "unlock protective stop" => {
            if r.safety_mode != safety_mode::PROTECTIVE_STOP {
                "Protective stop releasing".into()
            } else if r.t_s - r.protective_at < shared.opts.unlock_delay_s {
                format!(
                    "Cannot unlock protective stop until {}s after occurrence. Always inspect cause of protective stop before unlocking",
                    shared.opts.unlock_delay_s
                )
            } else {
                r.safety_mode = safety_mode::NORMAL;
                "Protective stop releasing".into()
            }
        }
        "close safety popup" => "closing safety popup".into(),
        _ => {
            drop(r);
            match parse_fault(cmd) {
                Some(f) => inject(shared, f),
                None => format!("could not understand: '{cmd}'"),
            }
        }
    }
}

fn parse_fault(cmd: &str) -> Option<Fault> {
    let rest = cmd.strip_prefix("sim ")?.trim();
    let arg = |p: &str| rest.strip_prefix(p).map(str::trim);
    Some(match rest {
        "protective stop" => Fault::ProtectiveStop,
        "estop" => Fault::EmergencyStop,
        "estop release" => Fault::ReleaseEmergencyStop,
        _ => {
            if let Some(n) = arg("drop rtde") {
                Fault::DropRtde(n.parse().ok()?)
            } else if let Some(ms) = arg("stall reverse") {
                Fault::StallReverse(ms.parse().ok()?)
            } else if let Some(f) = arg("speed") {
                Fault::SpeedSlider(f.parse::<f64>().ok().filter(|f| f.is_finite())?)
            } else {
                return None;
            }
        }
    })
}

fn dashboard_client(shared: &Arc<Shared>, stream: TcpStream) -> io::Result<()> {
    stream.set_read_timeout(Some(Duration::from_millis(200)))?;
    let mut out = stream.try_clone()?;
    out.write_all(b"Connected: Universal Robots Dashboard Server\n")?;
    let mut reader = BufReader::new(stream);
    let mut line = String::new();
    loop {
        if shared.stop.load(Ordering::Acquire) {
            return Ok(());
        }
        match reader.read_line(&mut line) {
            Ok(0) => return Ok(()),
            Ok(_) => {
                if line.trim() == "quit" {
                    out.write_all(b"Disconnected\n")?;
                    return Ok(());
                }
                let answer = dashboard(shared, &line);
                out.write_all(answer.as_bytes())?;
                out.write_all(b"\n")?;
                line.clear();
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {}
            Err(e) => return Err(e),
        }
    }
}

fn can_run(r: &Robot) -> bool {
    r.robot_mode == robot_mode::RUNNING
        && matches!(r.safety_mode, safety_mode::NORMAL | safety_mode::REDUCED)
}

fn primary_client(shared: &Arc<Shared>, mut stream: TcpStream) -> io::Result<()> {
    stream.set_read_timeout(Some(Duration::from_millis(200)))?;
    let mut text = Vec::new();
    let mut buf = [0u8; 4096];
    loop {
        match stream.read(&mut buf) {
            Ok(0) => break,
            Ok(n) => {
                text.extend_from_slice(&buf[..n]);
                if text.len() > 1 << 20 {
                    return Err(io::Error::new(ErrorKind::InvalidData, "script over 1 MB"));
                }
            }
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => break,
            Err(e) => return Err(e),
        }
    }
    let _ = stream.shutdown(Shutdown::Both);
    let text = String::from_utf8_lossy(&text);
    match ScriptParams::parse(&text) {
        Ok(p) => {
            let mut r = shared.lock();
            r.last_script = Some(p.clone());
            if can_run(&r) {
                drop(r);
                start_program(shared, p);
            } else {
                tracing::warn!(
                    "dapf ur sim: script received but not run: robot mode {}, safety mode {}",
                    robot_mode::name(r.robot_mode),
                    safety_mode::name(r.safety_mode)
                );
            }
        }
        Err(e) => tracing::warn!(
            "dapf ur sim: script refused: {e} (the simulator runs only dapf's control script)"
        ),
    }
    Ok(())
}

fn start_program(shared: &Arc<Shared>, p: ScriptParams) {
    let gen = {
        let mut r = shared.lock();
        end_program(&mut r, "a new program starts");
        r.runtime_state = runtime_state::PLAYING;
        r.programs += 1;
        r.accel = p.accel_rad_s2;
        r.program_gen
    };
    tracing::info!(
        "dapf ur sim: program started, connecting to {}:{}",
        p.host,
        p.port
    );
    let s = shared.clone();
    thread::spawn(move || {
        let why = run_program(&s, &p, gen);
        let mut r = s.lock();
        if r.program_gen == gen {
            end_program(&mut r, &why);
        } else {
            tracing::info!("dapf ur sim: program ended: {why}");
        }
    });
}

/// The simulator's model of dapf's control script (crate::script); returns why it ended.
fn run_program(shared: &Shared, p: &ScriptParams, gen: u64) -> String {
    let addr = match (p.host.as_str(), p.port)
        .to_socket_addrs()
        .map(|mut a| a.next())
    {
        Ok(Some(a)) => a,
        _ => return format!("cannot resolve {}:{}", p.host, p.port),
    };
    let mut stream = match TcpStream::connect_timeout(&addr, Duration::from_secs(1)) {
        Ok(s) => s,
        Err(e) => return format!("cannot reach the driver at {addr}: {e}"),
    };
    let _ = stream.set_nodelay(true);
    let mut wait = Duration::from_secs_f64(p.first_timeout_s);
    let mut msg = [0u8; MESSAGE_LEN];
    loop {
        let stall = shared.lock().stall.take();
        let started = Instant::now();
        if let Some(d) = stall {
            thread::sleep(d);
        }
        let left = wait.saturating_sub(started.elapsed());
        let got = if left.is_zero() {
            Err(io::Error::new(ErrorKind::TimedOut, "stalled"))
        } else {
            let _ = stream.set_read_timeout(Some(left));
            stream.read_exact(&mut msg)
        };
        let received_ns = crate::backend::monotonic_ns();
        let mut r = shared.lock();
        if r.program_gen != gen {
            return "stopped by the controller".into();
        }
        match got {
            Ok(()) => match reverse::decode(&msg) {
                Ok(c) => {
                    r.commands += 1;
                    r.last_command_ns = received_ns;
                    wait = Duration::from_millis(c.timeout_ms.unsigned_abs().into());
                    match c.mode {
                        ControlMode::Speedj => r.speedj = c.qd,
                        ControlMode::Idle => r.speedj = [0.0; 6],
                        ControlMode::Stopped => return "the driver sent STOPPED (stopj)".into(),
                    }
                }
                Err(e) => return format!("bad command: {e}"),
            },
            Err(e) if matches!(e.kind(), ErrorKind::WouldBlock | ErrorKind::TimedOut) => {
                r.deadman_stops += 1;
                return format!("deadman: no command within {} ms (stopj)", wait.as_millis());
            }
            Err(e) => return format!("connection to the driver lost: {e}"),
        }
    }
}
