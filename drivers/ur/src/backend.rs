//! The `ur` hardware backend: a UR e-Series arm (or `dapf ur sim`) driven over RTDE
//! (state) and the reverse interface (commands), behind [`HardwareBackend`].
//!
//! Two I/O threads do all socket work; the driver loop only exchanges with them through
//! wait-free single-slot buffers (`triple_buffer`) and atomics, so a cycle never blocks
//! on a socket and never allocates:
//!
//! - the **RTDE thread** connects to `host:rtde_port`, negotiates protocol version 2, sets
//!   up the recipe [`STATE_NAMES`] at the driver's rate (at most 500 Hz) and writes every
//!   data package, stamped with its `CLOCK_MONOTONIC` arrival, into the state slot; a lost
//!   stream is logged and reconnected every [`RECONNECT_INTERVAL`];
//! - the **reverse thread** listens on `reverse_port` for the control script
//!   ([`crate::script`]), sends it to `host:primary_port` when `upload_script` is on and
//!   the arm is ready for it (running, safety normal, no program playing; at most every
//!   [`UPLOAD_INTERVAL`]), and, once the script is connected, sends each command the driver
//!   writes into the command slot (it is woken by `unpark`) as one 32-byte message.
//!
//! [`HardwareBackend::read`] takes the latest state and says in [`RobotState::hold`] why
//! the arm takes no commands, if it does not: a state older than `command_timeout_ms`
//! ([`RobotHold::StateStale`]), the safety mode (protective, emergency or safeguard stop),
//! the robot mode (not running), the program (not playing, or the script not connected).
//! The driver core then stops its own commands and resumes once the hold clears.
//! [`HardwareBackend::write`] puts the command's joint velocities in the slot with mode
//! SPEEDJ and `command_timeout_ms` as the script's deadman; without a connected script
//! nothing is sent. `deactivate` sends STOPPED (the script stops the arm and ends).

use std::io::{self, ErrorKind, Read, Write};
use std::net::{TcpListener, TcpStream, ToSocketAddrs};
use std::sync::atomic::{AtomicBool, AtomicI32, AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::{self, JoinHandle, Thread};
use std::time::{Duration, Instant};

use dapf_driver::{
    BackendError, BackendErrorKind, BackendOp, DriverConfig, HardwareBackend, Lifecycle,
    RobotCommand, RobotHold, RobotState, Severity, UrConfig, N,
};

use crate::client::{ClientError, RtdeClient};
use crate::reverse::{self, ControlMode};
use crate::rtde::{field, DataType};
use crate::script::ScriptParams;
use crate::state::{self, robot_mode, runtime_state, safety_mode};

/// The output recipe the backend reads, in this order.
pub const STATE_NAMES: &str =
    "timestamp,actual_q,actual_qd,target_q,robot_mode,safety_mode,runtime_state,speed_scaling";

/// The types [`STATE_NAMES`] must have.
const STATE_TYPES: [DataType; 8] = [
    DataType::Double,
    DataType::Vector6d,
    DataType::Vector6d,
    DataType::Vector6d,
    DataType::Int32,
    DataType::Int32,
    DataType::Uint32,
    DataType::Double,
];

/// Pause between two attempts to reach the RTDE server.
pub const RECONNECT_INTERVAL: Duration = Duration::from_millis(500);
/// Shortest time between two uploads of the control script.
pub const UPLOAD_INTERVAL: Duration = Duration::from_secs(3);
/// How long the first command may take after the script connected, s.
const FIRST_COMMAND_TIMEOUT_S: f64 = 1.0;
/// How long a read of the RTDE stream may block before the stream counts as lost.
const RTDE_READ_TIMEOUT: Duration = Duration::from_millis(250);
/// How long a command may wait for room in the socket before the connection counts as
/// stalled and is closed (the script's deadman has stopped the arm by then).
const SEND_STALL: Duration = Duration::from_millis(50);

/// The controller's state, as the last RTDE data package gave it.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UrState {
    /// Packages received since the backend was configured (0: none yet).
    pub seq: u64,
    /// `CLOCK_MONOTONIC` arrival of the package, ns.
    pub recv_ns: u64,
    /// The controller's `timestamp`, s since it started.
    pub timestamp_s: f64,
    /// `actual_q`, rad.
    pub q: [f64; N],
    /// `actual_qd`, rad/s.
    pub qd: [f64; N],
    /// `target_q`, rad.
    pub target_q: [f64; N],
    /// `robot_mode` ([`crate::state::robot_mode`]).
    pub robot_mode: i32,
    /// `safety_mode` ([`crate::state::safety_mode`]).
    pub safety_mode: i32,
    /// `runtime_state` ([`crate::state::runtime_state`]).
    pub runtime_state: u32,
    /// `speed_scaling`: the share of the commanded speed the arm runs at (speed slider,
    /// reduced mode), in [0, 1].
    pub speed_scaling: f64,
}

/// One command for the reverse thread.
#[derive(Clone, Copy, Debug, Default)]
struct Outgoing {
    /// 0: none yet.
    seq: u64,
    /// The driver's `t_ns` of the write.
    stamp_ns: u64,
    /// [`ControlMode::code`].
    mode: i32,
    qd: [f64; N],
}

/// What the I/O threads tell the driver loop and each other.
#[derive(Default)]
struct Shared {
    stop: AtomicBool,
    rtde_connected: AtomicBool,
    script_connected: AtomicBool,
    robot_mode: AtomicI32,
    safety_mode: AtomicI32,
    runtime_state: AtomicU32,
    /// Sequence number of the last command written to the socket.
    sent_seq: AtomicU64,
    /// The driver's stamp of that command, and when it was written (`CLOCK_MONOTONIC`).
    sent_stamp_ns: AtomicU64,
    sent_at_ns: AtomicU64,
    /// The local address of the RTDE connection.
    local_ip: Mutex<Option<String>>,
    /// The RTDE thread's last error, for `configure`'s message.
    rtde_error: Mutex<Option<String>>,
}

struct Links {
    shared: Arc<Shared>,
    state_out: triple_buffer::Output<UrState>,
    cmd_in: triple_buffer::Input<Outgoing>,
    reverse: Thread,
    handles: Vec<JoinHandle<()>>,
}

impl Links {
    fn shut_down(mut self) {
        self.shared.stop.store(true, Ordering::Release);
        self.reverse.unpark();
        for h in self.handles.drain(..) {
            let _ = h.join();
        }
    }
}

/// The `ur` backend (module docs).
pub struct UrBackend {
    cfg: UrConfig,
    frequency_hz: f64,
    script: ScriptParams,
    lifecycle: Lifecycle,
    links: Option<Links>,
    stale_ns: u64,
    cmd_seq: u64,
    last: UrState,
}

/// `CLOCK_MONOTONIC`, ns: the clock of the driver's `t_ns`.
#[must_use]
pub fn monotonic_ns() -> u64 {
    use nix::time::{clock_gettime, ClockId};
    let t = clock_gettime(ClockId::CLOCK_MONOTONIC).unwrap_or(nix::sys::time::TimeSpec::new(0, 0));
    (t.tv_sec() as u64) * 1_000_000_000 + t.tv_nsec() as u64
}

fn lifecycle_error(op: BackendOp, state: Lifecycle) -> BackendError {
    BackendError {
        severity: Severity::Fatal,
        kind: BackendErrorKind::Lifecycle { op, state },
    }
}

fn setup_error(reason: String) -> BackendError {
    BackendError {
        severity: Severity::Fatal,
        kind: BackendErrorKind::Setup { reason },
    }
}

impl UrBackend {
    /// A backend for `[driver]` `cfg` (its `[driver.ur]`, rate and acceleration limits);
    /// nothing is connected before `configure`.
    #[must_use]
    pub fn new(cfg: &DriverConfig) -> UrBackend {
        let accel = cfg
            .acceleration_limit_rad_s2
            .iter()
            .copied()
            .fold(0.0, f64::max);
        UrBackend {
            cfg: cfg.ur.clone(),
            frequency_hz: cfg.rate_hz.min(500.0),
            script: ScriptParams {
                host: cfg.ur.reverse_host.clone(),
                port: cfg.ur.reverse_port,
                accel_rad_s2: accel,
                stop_accel_rad_s2: accel,
                first_timeout_s: FIRST_COMMAND_TIMEOUT_S,
            },
            lifecycle: Lifecycle::Unconfigured,
            links: None,
            stale_ns: u64::from(cfg.ur.command_timeout_ms) * 1_000_000,
            cmd_seq: 0,
            last: UrState::default(),
        }
    }

    /// The control script the backend sends (its host is `reverse_host`, or the local
    /// address of the RTDE connection once there is one).
    #[must_use]
    pub fn script(&self) -> ScriptParams {
        let mut s = self.script.clone();
        if s.host.is_empty() {
            if let Some(links) = &self.links {
                s.host = links
                    .shared
                    .local_ip
                    .lock()
                    .map(|g| g.clone())
                    .ok()
                    .flatten()
                    .unwrap_or_default();
            }
        }
        s
    }

    /// The controller's state as last read.
    #[must_use]
    pub fn ur_state(&self) -> &UrState {
        &self.last
    }

    /// Whether the control script is connected.
    #[must_use]
    pub fn script_connected(&self) -> bool {
        self.links
            .as_ref()
            .is_some_and(|l| l.shared.script_connected.load(Ordering::Acquire))
    }

    /// The last command written to the socket: (its sequence number, the driver's `t_ns`
    /// of its write, when the reverse thread wrote it to the socket, `CLOCK_MONOTONIC` ns).
    #[must_use]
    pub fn last_sent(&self) -> Option<(u64, u64, u64)> {
        let s = &self.links.as_ref()?.shared;
        let seq = s.sent_seq.load(Ordering::Acquire);
        (seq > 0).then(|| {
            (
                seq,
                s.sent_stamp_ns.load(Ordering::Acquire),
                s.sent_at_ns.load(Ordering::Acquire),
            )
        })
    }

    fn put(&mut self, t_ns: u64, mode: ControlMode, qd: [f64; N]) -> u64 {
        let Some(links) = self.links.as_mut() else {
            return 0;
        };
        self.cmd_seq += 1;
        links.cmd_in.write(Outgoing {
            seq: self.cmd_seq,
            stamp_ns: t_ns,
            mode: mode.code(),
            qd,
        });
        links.reverse.unpark();
        self.cmd_seq
    }

    fn shut_down(&mut self) {
        if let Some(links) = self.links.take() {
            links.shut_down();
        }
    }
}

impl Drop for UrBackend {
    fn drop(&mut self) {
        self.shut_down();
    }
}

impl HardwareBackend for UrBackend {
    fn configure(&mut self) -> Result<(), BackendError> {
        if self.lifecycle != Lifecycle::Unconfigured {
            return Err(lifecycle_error(BackendOp::Configure, self.lifecycle));
        }
        let listener = TcpListener::bind(("0.0.0.0", self.cfg.reverse_port)).map_err(|e| {
            setup_error(format!(
                "driver.ur.reverse_port = {}: cannot listen for the control script: {e}",
                self.cfg.reverse_port
            ))
        })?;
        listener
            .set_nonblocking(true)
            .map_err(|e| setup_error(format!("driver.ur.reverse_port: {e}")))?;
        let shared = Arc::new(Shared::default());
        let (state_in, state_out) = triple_buffer::triple_buffer(&UrState::default());
        let (cmd_in, cmd_out) = triple_buffer::triple_buffer(&Outgoing::default());
        let spawn_err = |e: io::Error| setup_error(format!("cannot start the UR I/O threads: {e}"));
        let rtde = {
            let (cfg, shared, hz) = (self.cfg.clone(), shared.clone(), self.frequency_hz);
            thread::Builder::new()
                .name("ur-rtde".into())
                .spawn(move || rtde_thread(&cfg, hz, state_in, &shared))
                .map_err(spawn_err)?
        };
        let reverse = {
            let (cfg, shared, script) = (self.cfg.clone(), shared.clone(), self.script.clone());
            thread::Builder::new()
                .name("ur-reverse".into())
                .spawn(move || reverse_thread(&cfg, &listener, cmd_out, &shared, script))
                .map_err(spawn_err)?
        };
        let mut links = Links {
            shared,
            state_out,
            cmd_in,
            reverse: reverse.thread().clone(),
            handles: vec![rtde, reverse],
        };
        let deadline =
            Instant::now() + Duration::from_millis(u64::from(self.cfg.connect_timeout_ms));
        while links.state_out.read().seq == 0 {
            if Instant::now() > deadline {
                let why = links
                    .shared
                    .rtde_error
                    .lock()
                    .ok()
                    .and_then(|g| g.clone())
                    .unwrap_or_else(|| "no data package".into());
                links.shut_down();
                return Err(setup_error(format!(
                    "driver.ur.host = {}: no RTDE state within driver.ur.connect_timeout_ms = {} ms: {why}",
                    self.cfg.host, self.cfg.connect_timeout_ms
                )));
            }
            thread::sleep(Duration::from_millis(5));
        }
        self.last = *links.state_out.read();
        self.links = Some(links);
        self.lifecycle = Lifecycle::Inactive;
        Ok(())
    }

    fn activate(&mut self) -> Result<(), BackendError> {
        if self.lifecycle != Lifecycle::Inactive {
            return Err(lifecycle_error(BackendOp::Activate, self.lifecycle));
        }
        self.lifecycle = Lifecycle::Active;
        Ok(())
    }

    fn deactivate(&mut self) -> Result<(), BackendError> {
        if self.lifecycle != Lifecycle::Active {
            return Err(lifecycle_error(BackendOp::Deactivate, self.lifecycle));
        }
        self.lifecycle = Lifecycle::Inactive;
        if self.script_connected() {
            // The script stops the arm and ends; wait briefly for the message to go out.
            let seq = self.put(monotonic_ns(), ControlMode::Stopped, [0.0; N]);
            let deadline = Instant::now() + SEND_STALL;
            while self.last_sent().map_or(0, |s| s.0) < seq && Instant::now() < deadline {
                thread::sleep(Duration::from_millis(1));
            }
        }
        Ok(())
    }

    fn on_error(&mut self) -> Result<(), BackendError> {
        self.shut_down();
        self.lifecycle = Lifecycle::Unconfigured;
        Ok(())
    }

    fn lifecycle(&self) -> Lifecycle {
        self.lifecycle
    }

    fn read(&mut self, t_ns: u64, dt_s: f64, state: &mut RobotState) -> Result<(), BackendError> {
        if !matches!(self.lifecycle, Lifecycle::Inactive | Lifecycle::Active) {
            return Err(lifecycle_error(BackendOp::Read, self.lifecycle));
        }
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(BackendError {
                severity: Severity::Retry,
                kind: BackendErrorKind::InvalidDt { dt_s },
            });
        }
        let Some(links) = self.links.as_mut() else {
            return Err(lifecycle_error(BackendOp::Read, self.lifecycle));
        };
        let s = *links.state_out.read();
        self.last = s;
        let connected = links.shared.script_connected.load(Ordering::Acquire);
        let fresh = links.shared.rtde_connected.load(Ordering::Acquire)
            && t_ns.saturating_sub(s.recv_ns) <= self.stale_ns;
        let finite = s.q.iter().chain(&s.qd).all(|v| v.is_finite());
        *state = RobotState {
            q: s.q,
            dq: s.qd,
            hold: if !fresh || !finite {
                Some(RobotHold::StateStale)
            } else {
                state::hold(s.robot_mode, s.safety_mode, s.runtime_state, connected)
            },
            speed_scaling: Some(s.speed_scaling),
        };
        Ok(())
    }

    fn write(&mut self, t_ns: u64, dt_s: f64, cmd: &RobotCommand) -> Result<(), BackendError> {
        if self.lifecycle != Lifecycle::Active {
            return Err(lifecycle_error(BackendOp::Write, self.lifecycle));
        }
        if !(dt_s.is_finite() && dt_s >= 0.0) {
            return Err(BackendError {
                severity: Severity::Retry,
                kind: BackendErrorKind::InvalidDt { dt_s },
            });
        }
        cmd.check_finite()?;
        if self.script_connected() {
            self.put(t_ns, ControlMode::Speedj, cmd.dq);
        }
        Ok(())
    }
}

fn set_error(shared: &Shared, e: &str) {
    if let Ok(mut g) = shared.rtde_error.lock() {
        *g = Some(e.to_owned());
    }
}

/// Sleeps `d` in small steps; false when asked to stop meanwhile.
fn nap(shared: &Shared, d: Duration) -> bool {
    let end = Instant::now() + d;
    while Instant::now() < end {
        if shared.stop.load(Ordering::Acquire) {
            return false;
        }
        thread::sleep(Duration::from_millis(10).min(end - Instant::now()));
    }
    !shared.stop.load(Ordering::Acquire)
}

fn rtde_thread(cfg: &UrConfig, hz: f64, mut input: triple_buffer::Input<UrState>, shared: &Shared) {
    let mut seq = 0;
    let mut last_error = String::new();
    while !shared.stop.load(Ordering::Acquire) {
        match rtde_session(cfg, hz, &mut input, shared, &mut seq) {
            Ok(()) => break,
            Err(e) => {
                shared.rtde_connected.store(false, Ordering::Release);
                let msg = e.to_string();
                if msg != last_error {
                    tracing::warn!(
                        "UR RTDE: {msg}; reconnecting every {} ms",
                        RECONNECT_INTERVAL.as_millis()
                    );
                    last_error.clone_from(&msg);
                }
                set_error(shared, &msg);
                if !nap(shared, RECONNECT_INTERVAL) {
                    break;
                }
            }
        }
    }
}

/// One RTDE connection; `Ok` when asked to stop.
fn rtde_session(
    cfg: &UrConfig,
    hz: f64,
    input: &mut triple_buffer::Input<UrState>,
    shared: &Shared,
    seq: &mut u64,
) -> Result<(), ClientError> {
    let timeout = Duration::from_millis(u64::from(cfg.connect_timeout_ms));
    let mut c = RtdeClient::connect(&cfg.host, cfg.rtde_port, timeout)?;
    c.negotiate()?;
    let version = c.controller_version()?;
    let types = c.setup_outputs(hz, STATE_NAMES)?;
    if types != STATE_TYPES {
        return Err(ClientError::Refused {
            addr: c.addr().to_owned(),
            what: "the state recipe with the types of the RTDE guide (timestamp DOUBLE, actual_q \
                   VECTOR6D, ..., runtime_state UINT32, speed_scaling DOUBLE)",
        });
    }
    if let (Ok(local), Ok(mut g)) = (c.local_addr(), shared.local_ip.lock()) {
        *g = Some(local.ip().to_string());
    }
    c.start()?;
    let _ = c.set_read_timeout(RTDE_READ_TIMEOUT);
    tracing::info!(
        "UR RTDE: streaming from {} at {hz} Hz (controller {version})",
        c.addr()
    );
    shared.rtde_connected.store(true, Ordering::Release);
    let mut modes = (i32::MIN, i32::MIN, u32::MAX);
    loop {
        if shared.stop.load(Ordering::Acquire) {
            return Ok(());
        }
        let d = c.next_data()?;
        let o = d.offsets;
        *seq += 1;
        let s = UrState {
            seq: *seq,
            recv_ns: monotonic_ns(),
            timestamp_s: field::f64_at(d.fields, o[0]),
            q: field::vec6_at(d.fields, o[1]),
            qd: field::vec6_at(d.fields, o[2]),
            target_q: field::vec6_at(d.fields, o[3]),
            robot_mode: field::i32_at(d.fields, o[4]),
            safety_mode: field::i32_at(d.fields, o[5]),
            runtime_state: field::u32_at(d.fields, o[6]),
            speed_scaling: field::f64_at(d.fields, o[7]),
        };
        input.write(s);
        shared.robot_mode.store(s.robot_mode, Ordering::Release);
        shared.safety_mode.store(s.safety_mode, Ordering::Release);
        shared
            .runtime_state
            .store(s.runtime_state, Ordering::Release);
        let now = (s.robot_mode, s.safety_mode, s.runtime_state);
        if now != modes {
            tracing::info!(
                "UR: robot mode {}, safety mode {}, program {}, speed scaling {:.2}",
                robot_mode::name(s.robot_mode),
                safety_mode::name(s.safety_mode),
                runtime_state::name(s.runtime_state),
                s.speed_scaling
            );
            modes = now;
        }
    }
}

/// Whether the arm can start the control script now.
fn ready_for_script(shared: &Shared) -> bool {
    shared.rtde_connected.load(Ordering::Acquire)
        && shared.robot_mode.load(Ordering::Acquire) == robot_mode::RUNNING
        && matches!(
            shared.safety_mode.load(Ordering::Acquire),
            safety_mode::NORMAL | safety_mode::REDUCED
        )
        && shared.runtime_state.load(Ordering::Acquire) != runtime_state::PLAYING
}

fn upload(cfg: &UrConfig, shared: &Shared, mut script: ScriptParams) -> Result<String, String> {
    if script.host.is_empty() {
        script.host = shared
            .local_ip
            .lock()
            .ok()
            .and_then(|g| g.clone())
            .ok_or("the local address towards the robot is not known yet")?;
    }
    let addr = (cfg.host.as_str(), cfg.primary_port)
        .to_socket_addrs()
        .map_err(|e| format!("{}:{}: {e}", cfg.host, cfg.primary_port))?
        .next()
        .ok_or_else(|| format!("{}:{}: no address", cfg.host, cfg.primary_port))?;
    let mut s = TcpStream::connect_timeout(
        &addr,
        Duration::from_millis(u64::from(cfg.connect_timeout_ms)),
    )
    .map_err(|e| format!("{addr}: {e}"))?;
    s.write_all(script.render().as_bytes())
        .map_err(|e| format!("{addr}: {e}"))?;
    let _ = s.shutdown(std::net::Shutdown::Write);
    Ok(format!(
        "{addr} (connect back to {}:{})",
        script.host, script.port
    ))
}

fn reverse_thread(
    cfg: &UrConfig,
    listener: &TcpListener,
    mut cmds: triple_buffer::Output<Outgoing>,
    shared: &Shared,
    script: ScriptParams,
) {
    let mut last_upload: Option<Instant> = None;
    let mut last_error = String::new();
    if !cfg.upload_script {
        tracing::info!(
            "UR: waiting for the control script on port {} (driver.ur.upload_script = false: \
             run it from a program on the robot; `dapf ur script` prints it)",
            cfg.reverse_port
        );
    }
    while !shared.stop.load(Ordering::Acquire) {
        match listener.accept() {
            Ok((stream, peer)) => {
                tracing::info!("UR: control script connected from {peer}");
                shared.script_connected.store(true, Ordering::Release);
                let why = serve(stream, &mut cmds, shared, cfg.command_timeout_ms);
                shared.script_connected.store(false, Ordering::Release);
                if !shared.stop.load(Ordering::Acquire) {
                    tracing::warn!("UR: control script connection ended: {why}");
                }
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                let due = last_upload.is_none_or(|t| t.elapsed() >= UPLOAD_INTERVAL);
                if cfg.upload_script && due && ready_for_script(shared) {
                    last_upload = Some(Instant::now());
                    match upload(cfg, shared, script.clone()) {
                        Ok(to) => tracing::info!("UR: control script sent to {to}"),
                        Err(e) if e != last_error => {
                            tracing::warn!("UR: cannot send the control script: {e}");
                            last_error = e;
                        }
                        Err(_) => {}
                    }
                }
                thread::park_timeout(Duration::from_millis(10));
            }
            Err(e) => {
                tracing::warn!("UR: accepting the control script's connection: {e}");
                if !nap(shared, Duration::from_millis(100)) {
                    break;
                }
            }
        }
    }
}

/// Serves one script connection until it ends; returns why.
fn serve(
    mut stream: TcpStream,
    cmds: &mut triple_buffer::Output<Outgoing>,
    shared: &Shared,
    timeout_ms: u32,
) -> String {
    if let Err(e) = stream
        .set_nodelay(true)
        .and_then(|()| stream.set_nonblocking(true))
    {
        return e.to_string();
    }
    let timeout = i32::try_from(timeout_ms).unwrap_or(i32::MAX);
    let mut last_seq = cmds.read().seq;
    let mut scratch = [0u8; 64];
    loop {
        if shared.stop.load(Ordering::Acquire) {
            return "the driver stopped".into();
        }
        match stream.read(&mut scratch) {
            Ok(0) => return "closed by the robot".into(),
            Ok(_) => {}
            Err(e) if e.kind() == ErrorKind::WouldBlock => {}
            Err(e) => return e.to_string(),
        }
        let c = *cmds.read();
        if c.seq != last_seq {
            last_seq = c.seq;
            let mode = ControlMode::from_code(c.mode).unwrap_or(ControlMode::Stopped);
            let msg = reverse::encode(timeout, &c.qd, mode);
            if let Err(e) = send(&mut stream, &msg) {
                return e;
            }
            // In this order: a reader that sees the new stamp (or sequence number) also
            // sees the new time.
            shared.sent_at_ns.store(monotonic_ns(), Ordering::Release);
            shared.sent_stamp_ns.store(c.stamp_ns, Ordering::Release);
            shared.sent_seq.store(c.seq, Ordering::Release);
            if mode == ControlMode::Stopped {
                return "the driver sent STOPPED".into();
            }
        }
        thread::park_timeout(Duration::from_millis(5));
    }
}

/// Writes the whole message on the non-blocking socket, waiting at most [`SEND_STALL`].
fn send(stream: &mut TcpStream, msg: &[u8]) -> Result<(), String> {
    let start = Instant::now();
    let mut done = 0;
    while done < msg.len() {
        match stream.write(&msg[done..]) {
            Ok(0) => return Err("closed by the robot".into()),
            Ok(n) => done += n,
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                if start.elapsed() > SEND_STALL {
                    return Err(format!(
                        "stalled: the robot read no command for {} ms",
                        SEND_STALL.as_millis()
                    ));
                }
                thread::sleep(Duration::from_micros(200));
            }
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e.to_string()),
        }
    }
    Ok(())
}
