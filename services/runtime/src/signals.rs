//! SIGTERM/SIGINT (and SIGHUP) handling through flags: the handlers only store, the loop
//! reads.

use std::sync::atomic::{AtomicBool, Ordering};

use nix::sys::signal::{sigaction, SaFlags, SigAction, SigHandler, SigSet, Signal};

static SHUTDOWN: AtomicBool = AtomicBool::new(false);
static HANGUP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(signal: nix::libc::c_int) {
    if signal == Signal::SIGHUP as nix::libc::c_int {
        HANGUP.store(true, Ordering::SeqCst);
    } else {
        SHUTDOWN.store(true, Ordering::SeqCst);
    }
}

/// Installs the handlers: SIGTERM and SIGINT request a shutdown, SIGHUP a reload. Without
/// `SA_RESTART`, so a sleep or wait ends early and the loop sees the request at once.
pub fn install_signal_handlers() -> nix::Result<()> {
    let action = SigAction::new(
        SigHandler::Handler(on_signal),
        SaFlags::empty(),
        SigSet::empty(),
    );
    for signal in [Signal::SIGTERM, Signal::SIGINT, Signal::SIGHUP] {
        // SAFETY: the handler only stores to atomics, which is async-signal-safe.
        unsafe { sigaction(signal, &action) }?;
    }
    Ok(())
}

/// Whether SIGTERM or SIGINT arrived (or [`request_shutdown`] was called).
#[must_use]
pub fn shutdown_requested() -> bool {
    SHUTDOWN.load(Ordering::SeqCst)
}

/// Requests a shutdown from inside the process.
pub fn request_shutdown() {
    SHUTDOWN.store(true, Ordering::SeqCst);
}

/// Whether SIGHUP arrived since the last call; clears the flag.
#[must_use]
pub fn take_hangup() -> bool {
    HANGUP.swap(false, Ordering::SeqCst)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sighup_sets_the_hangup_flag_once() {
        install_signal_handlers().expect("handlers");
        nix::sys::signal::raise(Signal::SIGHUP).expect("raise");
        assert!(take_hangup());
        assert!(!take_hangup());
        assert!(!shutdown_requested());
    }
}
