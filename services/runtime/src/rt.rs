//! Real-time set-up: SCHED_FIFO priority, CPU affinity, `mlockall`. What the system
//! refuses becomes a warning, never an error.

use dapf_ipc_types::warnings;
use nix::sched::{sched_setaffinity, CpuSet};
use nix::sys::mman::{mlockall, MlockAllFlags};
use nix::unistd::Pid;

/// What a process asks for.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtRequest {
    /// SCHED_FIFO priority in `[1, 99]`; 0 = keep normal scheduling.
    pub priority: u8,
    /// CPU cores to run on; empty = any.
    pub cpus: Vec<usize>,
    /// Lock current and future memory.
    pub mlock: bool,
}

/// What was refused, from [`apply_rt`].
#[derive(Debug, Clone, Default, PartialEq, Eq)]
#[must_use]
pub struct RtReport {
    /// [`dapf_ipc_types::warnings`] bits of the refused requests.
    pub warnings: u32,
    /// One message per refusal, for the log and `Health::last_error`.
    pub messages: Vec<String>,
}

/// Applies `request` to the calling process (all its threads created afterwards inherit
/// it).
pub fn apply_rt(request: &RtRequest) -> RtReport {
    let mut report = RtReport::default();
    if request.priority > 0 {
        let param = nix::libc::sched_param {
            sched_priority: i32::from(request.priority.min(99)),
        };
        // SAFETY: plain syscall on the calling process with a valid parameter struct.
        let rc = unsafe { nix::libc::sched_setscheduler(0, nix::libc::SCHED_FIFO, &param) };
        if rc != 0 {
            report.warnings |= warnings::RT_PRIORITY_DENIED;
            report.messages.push(format!(
                "SCHED_FIFO priority {} denied: {}",
                request.priority,
                std::io::Error::last_os_error()
            ));
        }
    }
    if !request.cpus.is_empty() {
        let mut set = CpuSet::new();
        let mut result = Ok(());
        for &cpu in &request.cpus {
            result = result.and(set.set(cpu));
        }
        if let Err(e) = result.and_then(|()| sched_setaffinity(Pid::from_raw(0), &set)) {
            report.warnings |= warnings::AFFINITY_DENIED;
            report
                .messages
                .push(format!("CPU affinity {:?} denied: {e}", request.cpus));
        }
    }
    if request.mlock {
        if let Err(e) = mlockall(MlockAllFlags::MCL_CURRENT | MlockAllFlags::MCL_FUTURE) {
            report.warnings |= warnings::MLOCK_DENIED;
            report.messages.push(format!("mlockall denied: {e}"));
        }
    }
    report
}

/// Puts the calling thread back on normal scheduling (SCHED_OTHER), whatever the process
/// asked for: a helper thread of a real-time process that does throughput work and must
/// not compete with the real-time loops. Threads it creates afterwards inherit it.
///
/// # Errors
/// The system's refusal.
pub fn normal_scheduling_for_this_thread() -> std::io::Result<()> {
    let param = nix::libc::sched_param { sched_priority: 0 };
    // SAFETY: plain syscall on the calling thread (pid 0) with a valid parameter struct.
    let rc = unsafe { nix::libc::sched_setscheduler(0, nix::libc::SCHED_OTHER, &param) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nothing_requested_nothing_refused() {
        assert_eq!(apply_rt(&RtRequest::default()), RtReport::default());
    }

    #[test]
    fn an_impossible_cpu_is_a_warning_not_a_crash() {
        let report = apply_rt(&RtRequest {
            cpus: vec![100_000],
            ..RtRequest::default()
        });
        assert_eq!(report.warnings, warnings::AFFINITY_DENIED);
        assert_eq!(report.messages.len(), 1);
    }

    #[test]
    fn fifo_priority_is_granted_or_warned() {
        let report = apply_rt(&RtRequest {
            priority: 10,
            ..RtRequest::default()
        });
        assert!(report.warnings & !warnings::RT_PRIORITY_DENIED == 0);
        // Back to normal scheduling so the test thread does not hog a core.
        normal_scheduling_for_this_thread().unwrap();
        // SAFETY: reads the calling thread's policy.
        assert_eq!(
            unsafe { nix::libc::sched_getscheduler(0) },
            nix::libc::SCHED_OTHER
        );
    }
}
