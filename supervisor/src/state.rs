//! The state directory: paths, the daemon's lock, and the status file.

use std::fs::{self, File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use dapf_config::{Config, SupervisorSection};
use nix::errno::Errno;
use nix::fcntl::{fcntl, FcntlArg};
use nix::libc;
use serde::{Deserialize, Serialize};

/// How long [`Paths::running_daemon`] waits for a lock that no running supervisor holds
/// to be released: a killed supervisor's last threads close its files within tens of ms
/// (up to ~150 ms seen on a loaded machine); a starting one writes its pid right after
/// it takes the lock.
pub const LOCK_SETTLE: Duration = Duration::from_secs(5);

/// A failure on the state directory or one of its files; each names the path.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    /// The configuration file's absolute path could not be made.
    #[error("{}: cannot resolve", path.display())]
    Resolve {
        /// The configuration file, as given.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The state or log directory could not be created.
    #[error("{}: cannot create", path.display())]
    CreateDir {
        /// The directory.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The state or log directory is a symbolic link: the supervisor does not follow it
    /// (another user could point it at files of theirs or of yours).
    #[error("{}: is a symbolic link; give the directory itself", path.display())]
    SymlinkDir {
        /// The directory.
        path: PathBuf,
    },
    /// The state or log directory exists but is not a directory.
    #[error("{}: is not a directory", path.display())]
    NotADir {
        /// The path.
        path: PathBuf,
    },
    /// The lock file could not be opened (or created).
    #[error("{}: cannot open", path.display())]
    OpenLock {
        /// The lock file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// Locking (or asking who holds the lock) failed for another reason than another
    /// holder.
    #[error("{}: cannot lock", path.display())]
    Lock {
        /// The lock file.
        path: PathBuf,
        /// The reason.
        source: Errno,
    },
    /// The lock stayed held (for [`LOCK_SETTLE`]) while the pid file named no running
    /// supervisor.
    #[error(
        "{}: held for {} ms, but {} names no running supervisor ({})",
        path.display(),
        waited.as_millis(),
        pid_file.display(),
        match pid { Some(pid) => format!("pid {pid} is not running"), None => "no pid".into() }
    )]
    HeldByNoSupervisor {
        /// The lock file.
        path: PathBuf,
        /// The pid file.
        pid_file: PathBuf,
        /// The pid it names, if any.
        pid: Option<i32>,
        /// How long it was waited for.
        waited: Duration,
    },
    /// The temporary file of an atomic write could not be created.
    #[error("{}: cannot create", path.display())]
    CreateFile {
        /// The temporary file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The temporary file of an atomic write could not be written.
    #[error("{}: cannot write", path.display())]
    WriteFile {
        /// The temporary file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// The temporary file of an atomic write could not be renamed over its target.
    #[error("{}: cannot replace", path.display())]
    Replace {
        /// The target file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// `status.json` could not be read.
    #[error("{}: cannot read", path.display())]
    ReadStatus {
        /// The status file.
        path: PathBuf,
        /// The reason.
        source: std::io::Error,
    },
    /// `status.json` is not a status.
    #[error("{}: not a status", path.display())]
    ParseStatus {
        /// The status file.
        path: PathBuf,
        /// The reason.
        source: serde_json::Error,
    },
}

/// Where an instance keeps its files.
#[derive(Debug, Clone)]
pub struct Paths {
    /// The configuration file, absolute.
    pub config_file: PathBuf,
    /// `supervisor.state_dir`, resolved.
    pub state_dir: PathBuf,
    /// `supervisor.log_dir`, resolved (default `<state_dir>/log`).
    pub log_dir: PathBuf,
}

impl Paths {
    /// The paths of the instance whose `[supervisor]` is `supervisor`, read from
    /// `config_file`.
    pub fn new(config_file: &Path, supervisor: &SupervisorSection) -> Result<Self, StateError> {
        let config_file =
            std::path::absolute(config_file).map_err(|source| StateError::Resolve {
                path: config_file.to_owned(),
                source,
            })?;
        let state_dir = Config::resolve(&config_file, &supervisor.state_dir);
        let log_dir = if supervisor.log_dir.as_os_str().is_empty() {
            state_dir.join("log")
        } else {
            Config::resolve(&config_file, &supervisor.log_dir)
        };
        Ok(Self {
            config_file,
            state_dir,
            log_dir,
        })
    }

    /// The lock the daemon holds while it runs.
    pub fn lock_file(&self) -> PathBuf {
        self.state_dir.join("supervisor.lock")
    }

    /// The daemon's pid.
    pub fn pid_file(&self) -> PathBuf {
        self.state_dir.join("supervisor.pid")
    }

    /// The status the daemon publishes.
    pub fn status_file(&self) -> PathBuf {
        self.state_dir.join("status.json")
    }

    /// The accepted configuration the processes run with.
    pub fn running_config(&self) -> PathBuf {
        self.state_dir.join("running.toml")
    }

    /// Creates the state and log directories, each missing one (and missing parent) with
    /// mode 0700: the lock, the pid, the status and the running configuration are the
    /// user's own. An existing directory keeps its mode; one that is a symbolic link is
    /// refused, not followed.
    pub fn create_dirs(&self) -> Result<(), StateError> {
        use std::os::unix::fs::DirBuilderExt;
        for dir in [&self.state_dir, &self.log_dir] {
            match fs::symlink_metadata(dir) {
                Ok(meta) if meta.file_type().is_symlink() => {
                    return Err(StateError::SymlinkDir { path: dir.clone() })
                }
                Ok(meta) if !meta.is_dir() => {
                    return Err(StateError::NotADir { path: dir.clone() })
                }
                Ok(_) => {}
                Err(_) => fs::DirBuilder::new()
                    .recursive(true)
                    .mode(0o700)
                    .create(dir)
                    .map_err(|source| StateError::CreateDir {
                        path: dir.clone(),
                        source,
                    })?,
            }
        }
        Ok(())
    }

    /// Takes the daemon lock; `Ok(None)` when another holds it.
    ///
    /// The lock is an open file description lock (`F_OFD_SETLK`) on the lock file, opened
    /// close-on-exec (as [`OpenOptions`] does): the processes the daemon spawns do not
    /// inherit it, and the kernel releases it when the daemon's last thread has exited.
    /// It is not an `flock`, so that [`Paths::running_daemon`] can ask whether it is held
    /// (`F_OFD_GETLK`) without taking it.
    pub fn try_lock(&self) -> Result<Option<InstanceLock>, StateError> {
        let path = self.lock_file();
        let file = match OpenOptions::new()
            .create(true)
            .truncate(false)
            .write(true)
            .open(&path)
        {
            Ok(file) => file,
            Err(source) => return Err(StateError::OpenLock { path, source }),
        };
        match fcntl(&file, FcntlArg::F_OFD_SETLK(&whole_file(libc::F_WRLCK))) {
            Ok(_) => Ok(Some(InstanceLock { _file: file })),
            Err(Errno::EAGAIN | Errno::EACCES) => Ok(None),
            Err(source) => Err(StateError::Lock { path, source }),
        }
    }

    /// Takes the daemon lock like [`Paths::try_lock`], but first lets a supervisor that is
    /// exiting release it (see [`Paths::running_daemon`]); `Ok(None)` when a running one
    /// holds it.
    pub fn lock(&self) -> Result<Option<InstanceLock>, StateError> {
        if let Some(lock) = self.try_lock()? {
            return Ok(Some(lock));
        }
        match self.running_daemon()? {
            Some(_) => Ok(None),
            None => self.try_lock(),
        }
    }

    /// Whether some process holds the daemon lock. Only asks: a `dapf status` that looks
    /// while a daemon starts never makes it believe that another one runs.
    pub fn is_locked(&self) -> Result<bool, StateError> {
        let path = self.lock_file();
        let file = match File::open(&path) {
            Ok(file) => file,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(false),
            Err(source) => return Err(StateError::OpenLock { path, source }),
        };
        let mut query = whole_file(libc::F_WRLCK);
        match fcntl(&file, FcntlArg::F_OFD_GETLK(&mut query)) {
            Ok(_) => Ok(i32::from(query.l_type) != libc::F_UNLCK),
            Err(source) => Err(StateError::Lock { path, source }),
        }
    }

    /// The pid the pid file names, if it names one.
    fn pid(&self) -> Option<i32> {
        fs::read_to_string(self.pid_file())
            .ok()
            .and_then(|s| s.trim().parse().ok())
            .filter(|&pid| pid > 0)
    }

    /// The pid of the running daemon, or `None` when none holds the lock.
    ///
    /// The lock can be held by no running supervisor for a moment: one that was killed
    /// holds it until its last thread has exited, and its main thread is a zombie already
    /// while another one (the log writer, the file watcher) is still in the kernel closing
    /// its files; one that has just taken it has not yet written its pid. This waits, at
    /// most [`LOCK_SETTLE`], until the lock is released or its holder's pid is written.
    pub fn running_daemon(&self) -> Result<Option<i32>, StateError> {
        self.running_daemon_within(LOCK_SETTLE)
    }

    fn running_daemon_within(&self, settle: Duration) -> Result<Option<i32>, StateError> {
        let begin = Instant::now();
        loop {
            if !self.is_locked()? {
                return Ok(None);
            }
            let pid = self.pid();
            if let Some(pid) = pid.filter(|&pid| is_running(pid)) {
                return Ok(Some(pid));
            }
            if begin.elapsed() >= settle {
                return Err(StateError::HeldByNoSupervisor {
                    path: self.lock_file(),
                    pid_file: self.pid_file(),
                    pid,
                    waited: begin.elapsed(),
                });
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }
}

/// The daemon lock, held until dropped.
#[derive(Debug)]
pub struct InstanceLock {
    _file: File,
}

/// An `F_OFD_*` lock request of `kind` over the whole file.
fn whole_file(kind: i32) -> libc::flock {
    // SAFETY: `flock` is a plain C struct of integers; all zeroes is a valid value.
    let mut lock: libc::flock = unsafe { std::mem::zeroed() };
    lock.l_type = kind as libc::c_short;
    lock.l_whence = libc::SEEK_SET as libc::c_short;
    // l_start = 0 and l_len = 0: the whole file. l_pid must be 0 for the OFD commands.
    lock
}

/// Whether `pid` is a process that runs: it exists and is not a zombie (a process whose
/// main thread is a zombie is exiting, whatever its other threads still do).
pub fn is_running(pid: i32) -> bool {
    fs::read_to_string(format!("/proc/{pid}/stat")).is_ok_and(|stat| {
        let state = stat.rsplit(')').next().unwrap_or("").trim_start();
        !(state.starts_with('Z') || state.starts_with('X') || state.is_empty())
    })
}

/// The `[supervisor]` section of `config_file` even when the rest of the file is invalid
/// (so `dapf status`, `stop` and `reload` find a running instance whose file was just
/// broken); `Err` with the full validation error when `[supervisor]` itself is unusable.
pub fn locate(config_file: &Path) -> Result<SupervisorSection, dapf_config::ConfigError> {
    let error = match Config::load(config_file, &[]) {
        Ok(config) => return Ok(config.supervisor),
        Err(e) => e,
    };
    let text = fs::read_to_string(config_file).map_err(|_| error.clone())?;
    let table: toml::Table = text.parse().map_err(|_| error.clone())?;
    match table.get("supervisor") {
        Some(section) => section.clone().try_into().map_err(|_| error),
        None => Ok(SupervisorSection::default()),
    }
}

/// Writes `text` to `path` atomically (temporary file, then rename).
pub fn write_atomic(path: &Path, text: &str) -> Result<(), StateError> {
    let tmp = path.with_extension("tmp");
    let mut file = match File::create(&tmp) {
        Ok(file) => file,
        Err(source) => return Err(StateError::CreateFile { path: tmp, source }),
    };
    if let Err(source) = file.write_all(text.as_bytes()) {
        return Err(StateError::WriteFile { path: tmp, source });
    }
    fs::rename(&tmp, path).map_err(|source| StateError::Replace {
        path: path.to_owned(),
        source,
    })
}

/// The daemon's phase.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Phase {
    /// Starting the processes in dependency order.
    Starting,
    /// Everything started; supervising.
    Running,
    /// Stopping everything.
    Stopping,
    /// Start-up failed; stopping everything.
    Failed,
}

/// A process's state as `dapf status` shows it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum RowState {
    /// Spawned (or waiting for its dependencies), not yet reporting healthy.
    Starting,
    /// Heartbeating and reporting healthy.
    Healthy,
    /// Missing heartbeats or reporting an error.
    Unhealthy,
    /// Exited or killed; waiting for its restart back-off.
    Restarting,
    /// Not running, by intent.
    Stopped,
    /// Not running, and not restarted again (policy or restart limit).
    Failed,
}

/// One row of `dapf status`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessRow {
    /// Process name.
    pub name: String,
    /// State.
    pub state: RowState,
    /// Pid of the running process.
    pub pid: Option<i32>,
    /// Seconds since it was (re)started.
    pub uptime_s: f64,
    /// Restarts by the restart policy since the supervisor started.
    pub restarts: u32,
    /// Measured loop rate from its last heartbeat, Hz.
    pub rate_hz: Option<f64>,
    /// Median cycle time from its last heartbeat, µs.
    pub p50_cycle_us: Option<f64>,
    /// 99th-percentile cycle time from its last heartbeat, µs.
    pub p99_cycle_us: Option<f64>,
    /// Longest cycle time in its last heartbeat's window, µs.
    pub max_cycle_us: Option<f64>,
    /// Deadline misses from its last heartbeat (a polling stage's polls are none).
    pub deadline_misses: Option<u64>,
    /// Frames processed per second (produced by the camera, consumed by segmentation and
    /// the APF) from its last heartbeat; `None` for a process that reports no frames.
    pub frame_rate_hz: Option<f64>,
    /// Frames processed since it started; `None` as [`ProcessRow::frame_rate_hz`].
    pub frames: Option<u64>,
    /// Frames it never processed because a newer one came first, since it started; `None`
    /// as [`ProcessRow::frame_rate_hz`].
    pub frame_misses: Option<u64>,
    /// Input samples it refused since it started (failed validation, or from a publisher
    /// it does not trust), from its last heartbeat.
    pub rejected_samples: Option<u64>,
    /// Age of its last heartbeat, ms.
    pub heartbeat_age_ms: Option<f64>,
    /// The last error: its own, or why the supervisor restarted it.
    pub last_error: Option<String>,
    /// Live-configuration generation the process reports it runs with.
    pub config_generation: Option<u64>,
    /// The process's `Health::probe` figure; `None` without a heartbeat or when the
    /// heartbeat says the probe has no figure (the APF with nothing within ρ).
    pub probe: Option<f64>,
    /// The driver's robot takes no commands (protective or emergency stop, no program on
    /// its controller; `last_error` says why): the `ROBOT_HELD` warning of its heartbeat.
    #[serde(default)]
    pub robot_held: bool,
    /// The APF fuses fewer cameras than configured (`last_error` names those in use):
    /// the `CAMERAS_PARTIAL` warning of its heartbeat.
    #[serde(default)]
    pub cameras_partial: bool,
    /// `CLOCK_MONOTONIC` ns at which the supervisor last detected a failure.
    pub last_failure_mono_ns: Option<u64>,
    /// `CLOCK_MONOTONIC` ns at which the process last became healthy.
    pub healthy_since_mono_ns: Option<u64>,
}

/// The daemon itself.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SupervisorRow {
    /// The daemon's pid.
    pub pid: u32,
    /// Its phase.
    pub phase: Phase,
    /// Why start-up failed.
    pub error: Option<String>,
    /// The configuration file it runs and watches.
    pub config: PathBuf,
    /// Generation of the running configuration (1 at start, +1 per accepted change).
    pub config_generation: u64,
    /// Reloads attempted (signal or file change), accepted or not.
    pub reload_seq: u64,
    /// Outcome of the last reload.
    pub last_reload: Option<String>,
    /// `CLOCK_MONOTONIC` ns of this snapshot.
    pub updated_mono_ns: u64,
}

/// `status.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// The daemon.
    pub supervisor: SupervisorRow,
    /// One row per process, in start order.
    pub processes: Vec<ProcessRow>,
}

impl Status {
    /// Reads `status.json`.
    pub fn read(paths: &Paths) -> Result<Self, StateError> {
        let path = paths.status_file();
        let text = match fs::read_to_string(&path) {
            Ok(text) => text,
            Err(source) => return Err(StateError::ReadStatus { path, source }),
        };
        serde_json::from_str(&text).map_err(|source| StateError::ParseStatus { path, source })
    }
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    #[test]
    fn errors_name_the_file_and_keep_the_cause_as_their_source() {
        let dir = std::env::temp_dir().join(format!("dapf-state-{}-missing", std::process::id()));
        let target = dir.join("status.json");
        let e = write_atomic(&target, "{}").unwrap_err();
        assert!(matches!(e, StateError::CreateFile { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            format!("{}: cannot create", dir.join("status.tmp").display())
        );
        assert!(e.source().is_some());

        let paths = Paths {
            config_file: dir.join("dapf.toml"),
            state_dir: dir.clone(),
            log_dir: dir.join("log"),
        };
        let e = Status::read(&paths).unwrap_err();
        assert_eq!(e.to_string(), format!("{}: cannot read", target.display()));
        assert_eq!(paths.running_daemon().ok(), Some(None));
    }

    fn lock_paths(tag: &str) -> Paths {
        let dir = std::env::temp_dir().join(format!("dapf-state-{}-{tag}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        let paths = Paths {
            config_file: dir.join("dapf.toml"),
            state_dir: dir.clone(),
            log_dir: dir.join("log"),
        };
        paths.create_dirs().unwrap();
        paths
    }

    #[test]
    fn the_lock_is_exclusive_and_asking_about_it_does_not_take_it() {
        let paths = lock_paths("lock");
        assert!(!paths.is_locked().unwrap(), "no lock file yet");
        // `dapf status` asking while a daemon takes the lock: the daemon always gets it.
        let asker = {
            let paths = paths.clone();
            std::thread::spawn(move || {
                for _ in 0..5000 {
                    let _ = paths.running_daemon_within(Duration::ZERO);
                }
            })
        };
        while !asker.is_finished() {
            assert!(paths.try_lock().unwrap().is_some(), "a probe took the lock");
        }
        asker.join().unwrap();

        let lock = paths.try_lock().unwrap().expect("free");
        assert!(paths.try_lock().unwrap().is_none(), "exclusive");
        assert!(paths.is_locked().unwrap());
        fs::write(paths.pid_file(), format!("{}\n", std::process::id())).unwrap();
        assert_eq!(
            paths.running_daemon().unwrap(),
            Some(std::process::id() as i32)
        );
        drop(lock);
        assert!(!paths.is_locked().unwrap());
        assert_eq!(paths.running_daemon().unwrap(), None);
        fs::remove_dir_all(&paths.state_dir).unwrap();
    }

    #[test]
    fn a_spawned_process_does_not_hold_the_lock() {
        let paths = lock_paths("inherit");
        let lock = paths.lock().unwrap().expect("free");
        let child = crate::spawn::spawn(&crate::spawn::SpawnSpec {
            program: "/bin/sleep".into(),
            args: vec!["30".into()],
            env: Vec::new(),
            output: paths.log_dir.join("sleep.log"),
        })
        .unwrap();
        drop(lock);
        // Another test of this binary may fork at any moment, and its child holds a copy
        // of every open descriptor until it execs (which closes the close-on-exec lock
        // file): wait that out. A lock the spawned `sleep` inherited stays for its 30 s.
        let since = Instant::now();
        let mut held = paths.is_locked().unwrap();
        while held && since.elapsed() < Duration::from_secs(2) {
            std::thread::sleep(Duration::from_millis(10));
            held = paths.is_locked().unwrap();
        }
        nix::sys::signal::kill(child, nix::sys::signal::Signal::SIGKILL).unwrap();
        nix::sys::wait::waitpid(child, None).unwrap();
        assert!(!held, "the child keeps the supervisor's lock");
        fs::remove_dir_all(&paths.state_dir).unwrap();
    }

    #[test]
    fn a_lock_that_no_running_supervisor_holds_is_waited_for() {
        let paths = lock_paths("settle");
        // A pid that ran and is gone (reaped).
        let mut child = std::process::Command::new("/bin/true").spawn().unwrap();
        let dead = child.id() as i32;
        child.wait().unwrap();
        assert!(!is_running(dead));
        assert!(is_running(std::process::id() as i32));

        // A killed supervisor: its pid is gone, its lock is released a moment later.
        fs::write(paths.pid_file(), format!("{dead}\n")).unwrap();
        let lock = paths.try_lock().unwrap().expect("free");
        let release = std::thread::spawn(move || {
            std::thread::sleep(Duration::from_millis(100));
            drop(lock);
        });
        assert_eq!(paths.running_daemon().unwrap(), None);
        release.join().unwrap();
        assert!(paths.lock().unwrap().is_some(), "free once released");

        // A starting supervisor: it holds the lock, its pid comes a moment later.
        let lock = paths.try_lock().unwrap().expect("free");
        let _ = fs::remove_file(paths.pid_file());
        let write = {
            let pid_file = paths.pid_file();
            std::thread::spawn(move || {
                std::thread::sleep(Duration::from_millis(100));
                fs::write(pid_file, format!("{}\n", std::process::id())).unwrap();
            })
        };
        assert_eq!(
            paths.running_daemon().unwrap(),
            Some(std::process::id() as i32)
        );
        write.join().unwrap();
        assert!(paths.lock().unwrap().is_none(), "a running one holds it");

        // Held on and on, and the pid names no running supervisor: an error naming both.
        fs::write(paths.pid_file(), format!("{dead}\n")).unwrap();
        let e = paths
            .running_daemon_within(Duration::from_millis(50))
            .unwrap_err();
        let StateError::HeldByNoSupervisor { waited, .. } = &e else {
            panic!("{e:?}");
        };
        assert!(*waited >= Duration::from_millis(50), "{waited:?}");
        assert_eq!(
            e.to_string(),
            format!(
                "{}: held for {} ms, but {} names no running supervisor (pid {dead} is not running)",
                paths.lock_file().display(),
                waited.as_millis(),
                paths.pid_file().display()
            )
        );
        drop(lock);
        fs::remove_dir_all(&paths.state_dir).unwrap();
    }

    #[test]
    fn state_dirs_are_created_0700_and_a_symlink_is_refused() {
        use std::os::unix::fs::PermissionsExt;
        let root = std::env::temp_dir().join(format!("dapf-state-{}-dirs", std::process::id()));
        let _ = fs::remove_dir_all(&root);
        fs::create_dir_all(&root).unwrap();
        let paths = |state: &Path| Paths {
            config_file: root.join("dapf.toml"),
            state_dir: state.to_owned(),
            log_dir: state.join("log"),
        };
        let mode = |p: &Path| fs::metadata(p).unwrap().permissions().mode() & 0o777;

        // New: the state directory, a missing parent and the log directory, all 0700.
        let fresh = root.join("parent").join("state");
        paths(&fresh).create_dirs().unwrap();
        for dir in [root.join("parent"), fresh.clone(), fresh.join("log")] {
            assert_eq!(mode(&dir), 0o700, "{}", dir.display());
        }
        // Again: nothing changes.
        paths(&fresh).create_dirs().unwrap();

        // An existing directory keeps its mode (it may be shared on purpose).
        let shared = root.join("shared");
        fs::create_dir(&shared).unwrap();
        fs::set_permissions(&shared, fs::Permissions::from_mode(0o755)).unwrap();
        paths(&shared).create_dirs().unwrap();
        assert_eq!(mode(&shared), 0o755);
        assert_eq!(mode(&shared.join("log")), 0o700);

        // A symbolic link is refused, and nothing is created through it.
        let elsewhere = root.join("elsewhere");
        fs::create_dir(&elsewhere).unwrap();
        let link = root.join("link");
        std::os::unix::fs::symlink(&elsewhere, &link).unwrap();
        let e = paths(&link).create_dirs().unwrap_err();
        assert!(matches!(e, StateError::SymlinkDir { .. }), "{e:?}");
        assert_eq!(
            e.to_string(),
            format!(
                "{}: is a symbolic link; give the directory itself",
                link.display()
            )
        );
        assert!(!elsewhere.join("log").exists());

        // A file where the directory should be.
        let file = root.join("file");
        fs::write(&file, "").unwrap();
        let e = paths(&file).create_dirs().unwrap_err();
        assert_eq!(
            e.to_string(),
            format!("{}: is not a directory", file.display())
        );
        fs::remove_dir_all(&root).unwrap();
    }
}
