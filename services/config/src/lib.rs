//! The typed schema of dapf's TOML configuration, with validation and reload planning.
//!
//! A configuration file has three kinds of top-level tables:
//!
//! - `[supervisor]` ([`SupervisorSection`]): where the supervisor keeps its state and
//!   logs, heartbeat timeout, start and stop timeouts, the iceoryx2 prefix.
//! - `[processes.<name>]` ([`ProcessSpec`]): the stage processes: binary, arguments,
//!   dependencies, restart policy, real-time set-up, and which stage sections the process
//!   reads and which of their keys are *live* (applied without a restart).
//! - Any other table is a *stage section* that stages parse themselves (for example
//!   `[apf]`, see [`apf`], or a test stage's `[teststage]`).
//!
//! Unknown keys in `[supervisor]` and `[processes.*]` are rejected; every error names the
//! file, the line and column of the key itself and the key, `file:line:column: key: reason
//! (allowed: …)`:
//!
//! ```
//! let text = "[processes.camera]\nbinary = \"dapf-camera\"\nrestart = \"sometimes\"\n";
//! let err = dapf_config::Config::parse(text, "config/default.toml", &[]).unwrap_err();
//! assert_eq!(
//!     err.to_string(),
//!     "config/default.toml:3:1: processes.camera.restart: unknown variant \"sometimes\" \
//!      (allowed: never, on-failure, always)"
//! );
//! ```
//!
//! [`Config::plan_reload`] compares two configurations: changed live keys go out on
//! `config/live` ([`Config::live_toml`]); any other change restarts only the processes
//! that use the changed key.

#![warn(missing_docs)]

pub mod apf;
pub mod schema;
pub mod stage;

pub use schema::{SchemaError, SectionSchema, Sections};

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use toml::de::{DeTable, DeValue};
use toml::{Spanned, Table, Value};

/// Longest process name: the capacity of `Health::name`.
pub const MAX_PROCESS_NAME_LEN: usize = 32;

/// Longest live TOML text: the capacity of `LiveConfig::toml`.
pub const MAX_LIVE_TOML_LEN: usize = 4096;

/// The sections each of dapf's stage binaries reads, which its process's `sections` must
/// list so that a change of them restarts it: the APF and the driver read the tool of
/// `[task]` (the TCP), every stage the robot. `"cameras"` or `"cameras.<name>"` stands for
/// `"camera"`.
pub const STAGE_SECTIONS: &[(&str, &[&str])] = &[
    ("dapf-camera", &["camera", "robot"]),
    ("dapf-segmentation", &["segmentation", "camera", "robot"]),
    ("dapf-apf", &["apf", "robot", "task"]),
    ("dapf-driver", &["driver", "task", "robot"]),
];

/// The whole configuration.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
pub struct Config {
    /// `[supervisor]`.
    #[serde(default)]
    pub supervisor: SupervisorSection,
    /// `[processes.<name>]`, by name.
    #[serde(default)]
    pub processes: BTreeMap<String, ProcessSpec>,
    /// Every other top-level table: stage sections, parsed by the stages themselves.
    /// `[apf]` is one of them and is also checked against [`apf::ApfSection`] (see
    /// [`Config::apf`]), so `dapf config check` and `dapf reload` reject a bad APF value.
    #[serde(flatten)]
    pub sections: BTreeMap<String, Table>,
}

/// `[supervisor]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorSection {
    /// Directory of the pid file, lock, status file and running configuration. Relative
    /// paths are relative to the configuration file's directory.
    pub state_dir: PathBuf,
    /// Directory of the log files; empty = `<state_dir>/log`.
    pub log_dir: PathBuf,
    /// Prefix of every iceoryx2 resource of this instance, so two instances (or tests)
    /// never share services.
    pub iceoryx2_prefix: String,
    /// Missed heartbeat periods (100 ms each) after which a process is unhealthy.
    pub heartbeat_timeout_periods: u32,
    /// Longest wait for a process to report healthy after it was spawned, ms.
    pub start_timeout_ms: u64,
    /// Longest wait for a process to exit after SIGTERM before SIGKILL, ms.
    pub stop_timeout_ms: u64,
    /// Processes stopped first, in this order, before the rest (the driver brings the
    /// robot to a controlled stop while its inputs still run).
    pub stop_first: Vec<String>,
    /// Reload automatically when the configuration file changes.
    pub watch: bool,
    /// Rotated log files kept per process.
    pub log_max_files: usize,
}

impl Default for SupervisorSection {
    fn default() -> Self {
        Self {
            state_dir: PathBuf::from("/tmp/dapf"),
            log_dir: PathBuf::new(),
            iceoryx2_prefix: "dapf_".into(),
            heartbeat_timeout_periods: 3,
            start_timeout_ms: 10_000,
            stop_timeout_ms: 3_000,
            stop_first: vec!["driver".into()],
            watch: true,
            log_max_files: 5,
        }
    }
}

/// When a process that exited is started again.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    /// Never; the process stays failed.
    Never,
    /// When it exited with an error, was killed by a signal or stopped heartbeating.
    #[default]
    OnFailure,
    /// Whenever it exited, even cleanly.
    Always,
}

/// Real-time set-up of a process. Where the system refuses it, the process warns in its
/// health and log and runs without it.
#[derive(Debug, Clone, PartialEq, Eq, Deserialize, Serialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct RtSpec {
    /// SCHED_FIFO priority in `[1, 99]`; 0 = normal scheduling.
    pub priority: u8,
    /// CPU cores to pin the process to; empty = any.
    pub cpus: Vec<usize>,
    /// Lock all current and future memory (`mlockall`).
    pub mlock: bool,
}

/// `[processes.<name>]`.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// The executable: a bare name is looked up next to the `dapf` binary, then on
    /// `PATH`; a path is relative to the configuration file's directory.
    pub binary: String,
    /// Arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// Processes that must be healthy before this one starts.
    #[serde(default)]
    pub depends_on: Vec<String>,
    /// Restart policy.
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Restarts allowed within `restart_window_s`; one more and the process is failed.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// The window of `max_restarts`, s.
    #[serde(default = "default_restart_window_s")]
    pub restart_window_s: u64,
    /// First restart delay, ms; doubled on each further restart within the window.
    #[serde(default = "default_backoff_initial_ms")]
    pub backoff_initial_ms: u64,
    /// Longest restart delay, ms.
    #[serde(default = "default_backoff_max_ms")]
    pub backoff_max_ms: u64,
    /// Real-time set-up.
    #[serde(default)]
    pub rt: RtSpec,
    /// Stage sections this process reads; a structural change in one restarts it.
    #[serde(default)]
    pub sections: Vec<String>,
    /// Dotted keys (`section.key`) of those sections that apply live, without a restart.
    #[serde(default)]
    pub live: Vec<String>,
}

fn default_max_restarts() -> u32 {
    5
}
fn default_restart_window_s() -> u64 {
    60
}
fn default_backoff_initial_ms() -> u64 {
    100
}
fn default_backoff_max_ms() -> u64 {
    5_000
}

impl ProcessSpec {
    /// The delay before restart number `attempt` (1-based) within the window:
    /// `backoff_initial_ms · 2^(attempt−1)`, at most `backoff_max_ms`.
    #[must_use]
    pub fn backoff_ms(&self, attempt: u32) -> u64 {
        let shift = attempt.saturating_sub(1).min(32);
        self.backoff_initial_ms
            .saturating_mul(1_u64 << shift)
            .min(self.backoff_max_ms)
    }
}

/// A configuration error: file, line (when known), dotted key and reason.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[non_exhaustive]
pub struct ConfigError {
    /// The file, as given.
    pub file: String,
    /// 1-based line of the offending key (of the value when it has no key), when known.
    pub line: Option<usize>,
    /// 1-based column (in characters) of that key on its line, when known.
    pub column: Option<usize>,
    /// Dotted key (`processes.camera.restart`); empty for syntax errors outside a key.
    pub key: String,
    /// What is wrong.
    pub reason: String,
}

impl fmt::Display for ConfigError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
            if let Some(column) = self.column {
                write!(f, ":{column}")?;
            }
        }
        // A reason that starts with its key (`apf.rho_m = -0.5: …`) names it already.
        if !self.key.is_empty() && !self.reason.starts_with(&self.key) {
            write!(f, ": {}", self.key)?;
        }
        write!(f, ": {}", self.reason)
    }
}

/// What applying a new configuration takes, from [`Config::plan_reload`].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
#[must_use]
pub struct ReloadPlan {
    /// Some live key changed: publish the new [`Config::live_toml`].
    pub live_changed: bool,
    /// Running processes whose structural keys changed: restart them.
    pub restart: Vec<String>,
    /// Processes that are new: start them.
    pub start: Vec<String>,
    /// Processes that are gone: stop them.
    pub stop: Vec<String>,
    /// `[supervisor]` changed; it applies only from the next `dapf start`.
    pub supervisor_changed: bool,
}

impl Config {
    /// Reads and validates the file at `path` (see [`Config::parse`]).
    pub fn load(path: &Path, schemas: &[SectionSchema]) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.display().to_string(),
            line: None,
            column: None,
            key: String::new(),
            reason: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, &path.display().to_string(), schemas)
    }

    /// Parses and validates `text`; `file` names it in errors.
    ///
    /// `schemas` are the stage sections' schemas: each section that has one is checked
    /// by it, each process's live keys of that section must be ones it declares live, and
    /// (when `schemas` is not empty) a section that neither has a schema nor is read by a
    /// process is an error. The supervisor and the CLI pass every dapf stage's schema; a
    /// stage process, which checks its own sections, may pass none.
    pub fn parse(text: &str, file: &str, schemas: &[SectionSchema]) -> Result<Self, ConfigError> {
        let spanned = DeTable::parse(text).map_err(|e| syntax_error(text, file, &e))?;
        // A key above the first table belongs to no section.
        if let Some((key, _)) = spanned
            .get_ref()
            .iter()
            .find(|(_, v)| !matches!(v.get_ref(), DeValue::Table(_)))
        {
            return Err(ConfigError::at(
                text,
                file,
                Some(key.span().start),
                key.get_ref().to_string(),
                "a key above the first [table] belongs to no section".into(),
            ));
        }
        if let Some((key, span)) = too_large_integer(spanned.get_ref(), "") {
            return Err(ConfigError::at(
                text,
                file,
                Some(span),
                key,
                format!("an integer must lie in [{}, {}]", i64::MIN, i64::MAX),
            ));
        }
        let config: Config = parse_as(text, file)?;
        config
            .validate(schemas, Path::new(file))
            .map_err(|(key, reason)| {
                let offset = offset_of_key(spanned.get_ref(), &key);
                ConfigError::at(text, file, offset, key, reason)
            })?;
        Ok(config)
    }

    /// Checks what serde cannot: names, references, dependency cycles, live keys, sizes.
    /// On error, returns the dotted key and the reason.
    fn validate(&self, schemas: &[SectionSchema], file: &Path) -> Result<(), (String, String)> {
        let s = &self.supervisor;
        if s.heartbeat_timeout_periods == 0 {
            return Err((
                "supervisor.heartbeat_timeout_periods".into(),
                "must be at least 1".into(),
            ));
        }
        if s.iceoryx2_prefix.is_empty()
            || s.iceoryx2_prefix.len() > 64
            || !s.iceoryx2_prefix.bytes().all(name_byte)
        {
            return Err((
                "supervisor.iceoryx2_prefix".into(),
                format!(
                    "\"{}\" must be 1 to 64 characters of a-z, 0-9, '_' and '-'",
                    s.iceoryx2_prefix
                ),
            ));
        }
        for name in &s.stop_first {
            if !self.processes.contains_key(name) && name != "driver" {
                return Err((
                    "supervisor.stop_first".into(),
                    format!("\"{name}\" is not a process"),
                ));
            }
        }
        for (name, p) in &self.processes {
            let key = |k: &str| format!("processes.{name}.{k}");
            if name.is_empty() || name.len() > MAX_PROCESS_NAME_LEN || !name.bytes().all(name_byte)
            {
                return Err((
                    format!("processes.{name}"),
                    format!("process names are 1 to {MAX_PROCESS_NAME_LEN} characters of a-z, 0-9, '_' and '-'"),
                ));
            }
            if p.binary.is_empty() {
                return Err((key("binary"), "must not be empty".into()));
            }
            for dep in &p.depends_on {
                if !self.processes.contains_key(dep) {
                    return Err((key("depends_on"), format!("\"{dep}\" is not a process")));
                }
            }
            if p.rt.priority > 99 {
                return Err((
                    key("rt.priority"),
                    format!("{} is outside [0, 99]", p.rt.priority),
                ));
            }
            if p.backoff_initial_ms == 0 {
                return Err((key("backoff_initial_ms"), "must be > 0".into()));
            }
            if p.backoff_max_ms < p.backoff_initial_ms {
                return Err((
                    key("backoff_max_ms"),
                    format!(
                        "{} must be >= backoff_initial_ms = {}",
                        p.backoff_max_ms, p.backoff_initial_ms
                    ),
                ));
            }
            for section in &p.sections {
                if self.section(section).is_none() {
                    return Err((key("sections"), format!("no [{section}] section")));
                }
            }
            let binary = std::path::Path::new(&p.binary)
                .file_name()
                .and_then(|n| n.to_str())
                .unwrap_or_default();
            if let Some((_, reads)) = STAGE_SECTIONS.iter().find(|(b, _)| *b == binary) {
                // `[cameras.<name>]` tables stand for `[camera]` (laid over it).
                let lists = |r: &str| {
                    p.sections.iter().any(|s| {
                        s == r || (r == "camera" && s.split('.').next() == Some("cameras"))
                    })
                };
                let missing: Vec<&str> = reads.iter().copied().filter(|r| !lists(r)).collect();
                if !missing.is_empty() {
                    return Err((
                        key("sections"),
                        format!(
                            "{binary} reads [{}] too: add {} (else a change there would not restart it)",
                            missing.join("], ["),
                            missing
                                .iter()
                                .map(|m| format!("\"{m}\""))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                    ));
                }
            }
            for live in &p.live {
                let section = live.split('.').next().unwrap_or_default();
                if !p.sections.iter().any(|s| s == section) || !live.contains('.') {
                    return Err((
                        key("live"),
                        format!("\"{live}\" is not a key of one of this process's sections"),
                    ));
                }
                if let Some(schema) = schemas.iter().find(|s| s.name == section) {
                    if !schema.is_live(live) {
                        return Err((
                            key("live"),
                            format!(
                                "\"{live}\" does not apply live; the live keys of [{section}] are {}",
                                schema.live.join(", ")
                            ),
                        ));
                    }
                }
            }
        }
        // A cycle is reported at the `depends_on` of its first process (every process left
        // over waits for another one left over).
        self.order_or_rest().map_err(|rest| {
            (
                format!("processes.{}.depends_on", rest[0]),
                cycle_reason(&rest),
            )
        })?;
        let live = self.live_toml();
        if live.len() > MAX_LIVE_TOML_LEN {
            return Err((
                "processes".into(),
                format!(
                    "the live keys take {} bytes of TOML, at most {MAX_LIVE_TOML_LEN} fit",
                    live.len()
                ),
            ));
        }
        for name in self.sections.keys() {
            match schemas.iter().find(|s| s.name == name) {
                Some(schema) => {
                    (schema.check)(&self.sections, file).map_err(|e| (e.key, e.reason))?
                }
                None if !schemas.is_empty()
                    && !self.processes.values().any(|p| p.sections.contains(name)) =>
                {
                    let known: Vec<&str> = schemas.iter().map(|s| s.name).collect();
                    return Err((
                        name.clone(),
                        format!(
                            "unknown section [{name}]: no process reads it and it is none of {}",
                            known.join(", ")
                        ),
                    ));
                }
                None => {}
            }
        }
        Ok(())
    }

    /// Process names in dependency order (each after everything it depends on); on a
    /// cycle, the reason.
    pub fn start_order(&self) -> Result<Vec<String>, String> {
        self.order_or_rest().map_err(|rest| cycle_reason(&rest))
    }

    /// [`Config::start_order`], or on a cycle the processes that cannot start (never
    /// empty).
    fn order_or_rest(&self) -> Result<Vec<String>, Vec<String>> {
        let mut order = Vec::new();
        let mut done = BTreeSet::new();
        while order.len() < self.processes.len() {
            let ready: Vec<&String> = self
                .processes
                .iter()
                .filter(|(name, p)| {
                    !done.contains(*name) && p.depends_on.iter().all(|d| done.contains(d))
                })
                .map(|(name, _)| name)
                .collect();
            if ready.is_empty() {
                return Err(self
                    .processes
                    .keys()
                    .filter(|n| !done.contains(*n))
                    .cloned()
                    .collect());
            }
            for name in ready {
                done.insert(name.clone());
                order.push(name.clone());
            }
        }
        Ok(order)
    }

    /// Process names in stop order: `supervisor.stop_first` first, then the reverse of
    /// [`Config::start_order`].
    #[must_use]
    pub fn stop_order(&self) -> Vec<String> {
        let mut order: Vec<String> = self
            .supervisor
            .stop_first
            .iter()
            .filter(|n| self.processes.contains_key(*n))
            .cloned()
            .collect();
        let mut rest = self.start_order().unwrap_or_default();
        rest.reverse();
        for name in rest {
            if !order.contains(&name) {
                order.push(name);
            }
        }
        order
    }

    /// The live keys of every process with their values, as a TOML document of stage
    /// sections (`[teststage]\ngain = 2.0\n`): what the supervisor publishes on
    /// `config/live`.
    #[must_use]
    pub fn live_toml(&self) -> String {
        let mut doc = Table::new();
        for p in self.processes.values() {
            for key in &p.live {
                if let Some(value) = self.lookup(key) {
                    insert_path(&mut doc, key, value.clone());
                }
            }
        }
        toml::to_string(&doc).unwrap_or_default()
    }

    /// The stage section `name`: a top-level table (`camera`) or, dotted, a table inside
    /// one (`cameras.left`: a process may read one camera of `[cameras.*]`, so that only a
    /// change of that camera restarts it).
    #[must_use]
    pub fn section(&self, name: &str) -> Option<&Table> {
        let mut parts = name.split('.');
        let mut table = self.sections.get(parts.next()?)?;
        for part in parts {
            table = table.get(part)?.as_table()?;
        }
        Some(table)
    }

    /// The value at a dotted key of the stage sections (`teststage.gain`).
    #[must_use]
    pub fn lookup(&self, dotted: &str) -> Option<&Value> {
        let mut parts = dotted.split('.');
        let table = self.sections.get(parts.next()?)?;
        let mut value = table.get(parts.next()?)?;
        for part in parts {
            value = value.as_table()?.get(part)?;
        }
        Some(value)
    }

    /// Resolves `path` (relative to the directory of the configuration file `file`).
    #[must_use]
    pub fn resolve(file: &Path, path: &Path) -> PathBuf {
        if path.is_absolute() {
            path.to_owned()
        } else {
            file.parent().unwrap_or(Path::new(".")).join(path)
        }
    }

    /// What moving from `self` to `new` takes.
    pub fn plan_reload(&self, new: &Config) -> ReloadPlan {
        let mut plan = ReloadPlan {
            supervisor_changed: self.supervisor != new.supervisor,
            live_changed: self.live_toml() != new.live_toml(),
            ..ReloadPlan::default()
        };
        let mut changed = BTreeSet::new();
        let sections: BTreeSet<&String> = self.sections.keys().chain(new.sections.keys()).collect();
        for section in sections {
            diff_tables(
                section,
                self.sections.get(section),
                new.sections.get(section),
                &mut changed,
            );
        }
        for (name, spec) in &new.processes {
            let Some(old) = self.processes.get(name) else {
                plan.start.push(name.clone());
                continue;
            };
            let structural = changed.iter().any(|key| {
                let uses = spec.sections.iter().any(|s| is_under(key, s))
                    || old.sections.iter().any(|s| is_under(key, s));
                uses && !(spec.live.contains(key) && old.live.contains(key))
            });
            if old != spec || structural {
                plan.restart.push(name.clone());
            }
        }
        plan.stop = self
            .processes
            .keys()
            .filter(|n| !new.processes.contains_key(*n))
            .cloned()
            .collect();
        plan
    }
}

/// The reason of a dependency cycle among the processes `rest`.
fn cycle_reason(rest: &[String]) -> String {
    format!("dependency cycle among {}", rest.join(", "))
}

/// Whether the dotted `key` lies in the (possibly dotted) section `section`.
fn is_under(key: &str, section: &str) -> bool {
    key.strip_prefix(section)
        .is_some_and(|rest| rest.is_empty() || rest.starts_with('.'))
}

/// Adds the dotted keys that differ between two tables (below `prefix`) to `out`.
fn diff_tables(prefix: &str, old: Option<&Table>, new: Option<&Table>, out: &mut BTreeSet<String>) {
    let empty = Table::new();
    let (old, new) = (old.unwrap_or(&empty), new.unwrap_or(&empty));
    let keys: BTreeSet<&String> = old.keys().chain(new.keys()).collect();
    for key in keys {
        let path = format!("{prefix}.{key}");
        match (old.get(key), new.get(key)) {
            (Some(Value::Table(a)), Some(Value::Table(b))) => {
                diff_tables(&path, Some(a), Some(b), out);
            }
            (a, b) if a != b => {
                out.insert(path);
            }
            _ => {}
        }
    }
}

fn insert_path(doc: &mut Table, dotted: &str, value: Value) {
    let mut parts: Vec<&str> = dotted.split('.').collect();
    let last = parts.pop().unwrap_or_default();
    let mut table = doc;
    for part in parts {
        let entry = table
            .entry(part.to_owned())
            .or_insert_with(|| Value::Table(Table::new()));
        let Value::Table(next) = entry else { return };
        table = next;
    }
    table.insert(last.to_owned(), value);
}

/// `text` read as `T`, the way [`Config::parse`] reads a configuration: a syntax error, a
/// wrong type or an unknown key (for `T`s that deny them) names `file`, the line and column
/// of the key and the dotted key.
///
/// ```
/// #[derive(serde::Deserialize, Debug)]
/// #[serde(deny_unknown_fields)]
/// struct Run {
///     duration_s: f64,
/// }
/// #[derive(serde::Deserialize, Debug)]
/// struct Doc {
///     run: Run,
/// }
/// let err = dapf_config::parse_as::<Doc>("[run]\nduration = 3.0\n", "scene.toml").unwrap_err();
/// assert_eq!(
///     err.to_string(),
///     "scene.toml:2:1: run.duration: unknown key (allowed: duration_s)"
/// );
/// ```
pub fn parse_as<T: serde::de::DeserializeOwned>(text: &str, file: &str) -> Result<T, ConfigError> {
    let spanned = DeTable::parse(text).map_err(|e| syntax_error(text, file, &e))?;
    toml::from_str(text).map_err(|e| {
        let (field, reason) = plain_reason(e.message());
        let mut path = Vec::new();
        if let Some(span) = e.span() {
            key_at(spanned.get_ref(), span.start, &mut path);
        }
        // An unknown key's span may cover its table: name the key itself.
        if let Some(field) = field.filter(|f| path.last() != Some(f)) {
            path.push(field);
        }
        let key = path.join(".");
        let offset = offset_of_key(spanned.get_ref(), &key).or(e.span().map(|s| s.start));
        ConfigError::at(text, file, offset, key, reason)
    })
}

/// A serde message in the form of a configuration error: the unknown key it names, if any,
/// and the reason with what is allowed, `unknown key (allowed: a, b)`, `unknown variant
/// "x" (allowed: a, b)`, `invalid type: string "x" (allowed: f64)`, without serde's
/// backticks.
pub(crate) fn plain_reason(message: &str) -> (Option<String>, String) {
    let message = message.trim();
    let (head, allowed) = match message.split_once(", expected ") {
        Some((head, tail)) => (head, Some(tail.strip_prefix("one of ").unwrap_or(tail))),
        None => match message.split_once(", there are no fields") {
            Some((head, _)) => (head, Some("none")),
            None => (message, None),
        },
    };
    let field = head
        .strip_prefix("unknown field `")
        .and_then(|rest| rest.strip_suffix('`'))
        .map(str::to_owned);
    let head = if field.is_some() {
        "unknown key".to_owned()
    } else {
        head.replace('`', "\"")
    };
    let reason = match allowed {
        Some(allowed) => format!("{head} (allowed: {})", allowed.replace('`', "")),
        None => head,
    };
    (field, reason)
}

fn name_byte(b: u8) -> bool {
    b.is_ascii_lowercase() || b.is_ascii_digit() || b == b'_' || b == b'-'
}

/// The 1-based line and column (in characters) of byte `offset` of `text`.
fn position_at(text: &str, offset: usize) -> (usize, usize) {
    let mut offset = offset.min(text.len());
    while !text.is_char_boundary(offset) {
        offset -= 1;
    }
    let before = &text[..offset];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    (
        before.matches('\n').count() + 1,
        before[line_start..].chars().count() + 1,
    )
}

impl ConfigError {
    /// The error of `key` at byte `offset` of `text` (of the file `file`), when known.
    fn at(text: &str, file: &str, offset: Option<usize>, key: String, reason: String) -> Self {
        let position = offset.map(|o| position_at(text, o));
        Self {
            file: file.to_owned(),
            line: position.map(|p| p.0),
            column: position.map(|p| p.1),
            key,
            reason,
        }
    }
}

/// A [`ConfigError`] from a TOML syntax error, at its span; a duplicate key is named with
/// its table (`apf.rho_m`).
fn syntax_error(text: &str, file: &str, e: &toml::de::Error) -> ConfigError {
    let (_, reason) = plain_reason(e.message());
    let key = e
        .span()
        .filter(|_| reason.starts_with("duplicate key"))
        .map(|span| {
            let line_start = text[..span.start].rfind('\n').map_or(0, |i| i + 1);
            let line = text[line_start..].lines().next().unwrap_or_default().trim();
            let header = |l: &str| l.trim_matches(['[', ']']).trim().to_owned();
            if line.starts_with('[') {
                // A table defined twice.
                return header(line);
            }
            let name = text[span].trim().trim_matches('"');
            let table = text[..line_start]
                .lines()
                .rev()
                .map(str::trim)
                .find(|l| l.starts_with('[') && !l.starts_with("[["));
            match table {
                Some(table) if !name.contains('.') => format!("{}.{name}", header(table)),
                _ => name.to_owned(),
            }
        })
        .unwrap_or_default();
    ConfigError::at(text, file, e.span().map(|s| s.start), key, reason)
}

/// The dotted key and offset of the first integer of `table` (below `prefix`) that does not
/// fit TOML's 64-bit signed integers (serde would report it without a position).
fn too_large_integer(table: &DeTable<'_>, prefix: &str) -> Option<(String, usize)> {
    fn walk(value: &Spanned<DeValue<'_>>, path: &str) -> Option<(String, usize)> {
        match value.get_ref() {
            DeValue::Integer(i) => i64::from_str_radix(i.as_str(), i.radix())
                .is_err()
                .then(|| (path.to_owned(), value.span().start)),
            DeValue::Table(t) => too_large_integer(t, path),
            DeValue::Array(items) => items.iter().find_map(|item| walk(item, path)),
            _ => None,
        }
    }
    table.iter().find_map(|(key, value)| {
        let path = if prefix.is_empty() {
            key.get_ref().to_string()
        } else {
            format!("{prefix}.{}", key.get_ref())
        };
        walk(value, &path)
    })
}

/// The dotted key of the innermost key or value that contains `offset`.
fn key_at(table: &DeTable<'_>, offset: usize, path: &mut Vec<String>) -> bool {
    for (key, value) in table {
        let in_key = key.span().contains(&offset);
        let in_value = value.span().contains(&offset);
        if let DeValue::Table(inner) = value.get_ref() {
            path.push(key.get_ref().to_string());
            if key_at(inner, offset, path) || in_key || in_value {
                return true;
            }
            path.pop();
        } else if in_key || in_value {
            path.push(key.get_ref().to_string());
            return true;
        }
    }
    false
}

/// The byte offset of the dotted key `dotted` (or of its longest existing prefix).
fn offset_of_key(table: &DeTable<'_>, dotted: &str) -> Option<usize> {
    let mut table = table;
    let mut offset = None;
    for part in dotted.split('.') {
        // `position[2]`: the line of `position`.
        let part = part.split('[').next().unwrap_or(part);
        let Some((key, value)): Option<(&Spanned<_>, &Spanned<DeValue<'_>>)> =
            table.iter().find(|(k, _)| k.get_ref().as_ref() == part)
        else {
            break;
        };
        offset = Some(key.span().start);
        match value.get_ref() {
            DeValue::Table(inner) => table = inner,
            _ => break,
        }
    }
    offset
}

#[cfg(test)]
mod schema_tests {
    use super::*;

    const PROCS: &str = "[processes.apf]\nbinary = \"dapf-teststage\"\nsections = [\"apf\"]\nlive = [\"apf.rho_m\"]\n";

    const SCHEMAS: &[SectionSchema] = &[SectionSchema {
        name: "apf",
        live: apf::LIVE,
        check: |s, _| apf::check(s).map(|_| ()),
    }];

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, "c.toml", SCHEMAS)
    }

    #[test]
    fn a_section_with_a_schema_is_checked_with_its_line() {
        let ok = format!("{PROCS}[apf]\ncontroller = \"dls\"\nrho_m = 0.5\n");
        let c = parse(&ok).unwrap();
        let a = apf::check(&c.sections).unwrap();
        assert_eq!(
            (a.controller, a.rho_m, a.alpha),
            (apf::ControllerKind::Dls, 0.5, 6.0)
        );
        let bad = format!("{PROCS}[apf]\ncontroller = \"dls\"\nrho_m = -0.5\n");
        let e = parse(&bad).unwrap_err().to_string();
        assert_eq!(e, "c.toml:7:1: apf.rho_m = -0.5: must be finite and > 0");
        let unknown = format!("{PROCS}[apf]\nrho = 0.5\n");
        let e = parse(&unknown).unwrap_err().to_string();
        assert!(
            e.starts_with("c.toml:6:1: apf.rho: unknown key (allowed: controller, "),
            "{e}"
        );
        let nested = format!("{PROCS}[apf.singularity]\nlower = 0.99\nupper = 0.9\n");
        let e = parse(&nested).unwrap_err().to_string();
        assert!(e.starts_with("c.toml:6:1: apf.singularity.lower"), "{e}");
        let typo = format!("{PROCS}[apf]\nrho_m = 0.5\n[apff]\nx = 1\n");
        let e = parse(&typo).unwrap_err().to_string();
        assert!(
            e.starts_with("c.toml:7:2: apff: unknown section [apff]"),
            "{e}"
        );
        // Without schemas (a stage process's own reading) neither is checked.
        assert!(Config::parse(&typo, "c.toml", &[]).is_ok());
    }

    #[test]
    fn keys_outside_tables_and_huge_integers_have_their_line() {
        let e = parse(&format!("rho_m = 0.5\n{PROCS}[apf]\n")).unwrap_err();
        assert_eq!((e.line, e.key.as_str()), (Some(1), "rho_m"), "{e}");
        let e = parse(&format!(
            "{PROCS}[apf.dls]\nmax_damping = 18446744073709551615\n"
        ))
        .unwrap_err();
        assert_eq!(
            (e.line, e.key.as_str()),
            (Some(6), "apf.dls.max_damping"),
            "{e}"
        );
        // A key the file does not write: the line of the longest prefix it writes.
        let e = parse(
            &format!("{PROCS}[apf]\n")
                .replace("live = [\"apf.rho_m\"]", "backoff_initial_ms = 10000"),
        )
        .unwrap_err();
        assert_eq!(
            (e.line, e.key.as_str()),
            (Some(1), "processes.apf.backoff_max_ms"),
            "{e}"
        );
    }

    #[test]
    fn only_declared_live_keys_may_be_live() {
        let e = parse(&format!(
            "{}[apf]\n",
            PROCS.replace("apf.rho_m", "apf.rate_hz")
        ))
        .unwrap_err()
        .to_string();
        assert!(
            e.starts_with("c.toml:4:1: processes.apf.live: \"apf.rate_hz\" does not apply live"),
            "{e}"
        );
        assert!(parse(&format!(
            "{}[apf]\n",
            PROCS.replace("apf.rho_m", "apf.ssm.enabled")
        ))
        .is_ok());
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const BASE: &str = r#"
[supervisor]
state_dir = "/tmp/dapf-test"

[processes.camera]
binary = "dapf-teststage"
sections = ["camera"]
live = ["camera.gain"]

[processes.apf]
binary = "dapf-teststage"
depends_on = ["camera"]
sections = ["apf_test"]

[camera]
rate_hz = 30.0
gain = 1.0

[apf_test]
rate_hz = 500.0
"#;

    fn parse(text: &str) -> Result<Config, ConfigError> {
        Config::parse(text, "config/default.toml", &[])
    }

    #[test]
    fn a_valid_file_parses() {
        let c = parse(BASE).expect("valid");
        assert_eq!(c.processes.len(), 2);
        assert_eq!(c.processes["camera"].restart, RestartPolicy::OnFailure);
        assert_eq!(c.start_order().unwrap(), vec!["camera", "apf"]);
        assert_eq!(c.stop_order(), vec!["apf", "camera"]);
        assert_eq!(c.live_toml(), "[camera]\ngain = 1.0\n");
        assert_eq!(c.lookup("apf_test.rate_hz"), Some(&Value::Float(500.0)));
    }

    #[test]
    fn unknown_variants_name_file_line_and_key() {
        let text = BASE.replace(
            "binary = \"dapf-teststage\"\nsections = [\"camera\"]",
            "binary = \"dapf-teststage\"\nrestart = \"sometimes\"\nsections = [\"camera\"]",
        );
        let err = parse(&text).unwrap_err();
        assert_eq!(
            err.to_string(),
            "config/default.toml:7:1: processes.camera.restart: unknown variant \"sometimes\" \
             (allowed: never, on-failure, always)"
        );
    }

    #[test]
    fn unknown_fields_are_rejected_with_their_line() {
        let text = BASE.replace("state_dir", "stat_dir");
        let err = parse(&text).unwrap_err();
        assert_eq!((err.line, err.column), (Some(3), Some(1)), "{err}");
        assert_eq!(err.key, "supervisor.stat_dir", "{err}");
        assert!(
            err.to_string()
                .contains("unknown key (allowed: state_dir, "),
            "{err}"
        );
        let text = BASE.replace("depends_on", "depend_on");
        let err = parse(&text).unwrap_err();
        assert_eq!(err.line, Some(12), "{err}");
        assert_eq!(err.key, "processes.apf.depend_on", "{err}");
    }

    #[test]
    fn syntax_errors_have_a_line() {
        let text = BASE.replace("gain = 1.0", "gain = = 1.0");
        let err = parse(&text).unwrap_err();
        assert_eq!(err.line, Some(17), "{err}");
    }

    /// A stage binary's process lists what the binary reads; `[cameras.<name>]` stands for
    /// `[camera]`.
    #[test]
    fn a_stage_binary_lists_the_sections_it_reads() {
        let text =
            "[processes.apf]\nbinary = \"/opt/dapf/dapf-apf\"\nsections = [\"apf\", \"robot\"]\n\
                    [apf]\n[robot]\n[task]\n";
        let err = parse(text).unwrap_err();
        assert_eq!(
            err.to_string(),
            "config/default.toml:3:1: processes.apf.sections: dapf-apf reads [task] too: add \
             \"task\" (else a change there would not restart it)"
        );
        let text = text.replace("\"robot\"]", "\"robot\", \"task\"]");
        assert!(parse(&text).is_ok());
        let camera = "[processes.cam]\nbinary = \"dapf-camera\"\nsections = [\"cameras.front\"]\n\
                      [cameras.front]\nrate_hz = 30.0\n[robot]\n";
        let err = parse(camera).unwrap_err().to_string();
        assert!(err.ends_with("dapf-camera reads [robot] too: add \"robot\" (else a change there would not restart it)"), "{err}");
        assert!(
            parse(&camera.replace("\"cameras.front\"]", "\"cameras.front\", \"robot\"]")).is_ok()
        );
    }

    #[test]
    fn semantic_errors_point_at_the_key() {
        let text = BASE.replace("depends_on = [\"camera\"]", "depends_on = [\"kamera\"]");
        let err = parse(&text).unwrap_err();
        assert_eq!(
            err.to_string(),
            "config/default.toml:12:1: processes.apf.depends_on: \"kamera\" is not a process"
        );
        let text = BASE.replace(
            "sections = [\"camera\"]",
            "sections = [\"camera\"]\ndepends_on = [\"apf\"]",
        );
        let err = parse(&text).unwrap_err();
        assert!(err.reason.contains("dependency cycle"), "{err}");
        // At a `depends_on` of the cycle, not at another table.
        assert!(err.key.ends_with(".depends_on"), "{err}");
        let text = BASE.replace("live = [\"camera.gain\"]", "live = [\"apf_test.gain\"]");
        assert_eq!(parse(&text).unwrap_err().key, "processes.camera.live");
    }

    #[test]
    fn live_changes_restart_nothing() {
        let old = parse(BASE).unwrap();
        let new = parse(&BASE.replace("gain = 1.0", "gain = 2.5")).unwrap();
        let plan = old.plan_reload(&new);
        assert!(plan.live_changed);
        assert!(plan.restart.is_empty(), "{plan:?}");
        assert_eq!(new.live_toml(), "[camera]\ngain = 2.5\n");
    }

    #[test]
    fn structural_changes_restart_only_their_process() {
        let old = parse(BASE).unwrap();
        let new = parse(&BASE.replace("rate_hz = 500.0", "rate_hz = 250.0")).unwrap();
        let plan = old.plan_reload(&new);
        assert!(!plan.live_changed);
        assert_eq!(plan.restart, vec!["apf"]);
        let new = parse(&BASE.replace("rate_hz = 30.0", "rate_hz = 15.0")).unwrap();
        assert_eq!(old.plan_reload(&new).restart, vec!["camera"]);
        let new = parse(&BASE.replace(
            "depends_on = [\"camera\"]",
            "args = [\"-v\"]\ndepends_on = [\"camera\"]",
        ))
        .unwrap();
        assert_eq!(old.plan_reload(&new).restart, vec!["apf"]);
        assert_eq!(old.plan_reload(&old), ReloadPlan::default());
    }

    #[test]
    fn backoff_doubles_up_to_the_limit() {
        let c = parse(BASE).unwrap();
        let p = &c.processes["camera"];
        assert_eq!(
            (1..=8).map(|a| p.backoff_ms(a)).collect::<Vec<_>>(),
            vec![100, 200, 400, 800, 1600, 3200, 5000, 5000]
        );
    }
}
