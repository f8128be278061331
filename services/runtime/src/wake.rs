//! Frames announced as they are sent, so that their readers wait instead of polling.
//!
//! Beside each frame service runs an iceoryx2 event service of the same name
//! ([`dapf_ipc_types::services::open_frame_event`]). A frame's publisher notifies it
//! ([`FrameNotifier::notify`]) once the frame and its companions (a depth frame's colour
//! frame, an obstacle frame's workpieces) are sent; a reader blocks in
//! [`FrameWaiter::wait`] until one of its services announces a frame, or its timeout. The
//! readers keep polling at their own period as well, so a frame whose announcement is lost
//! (its reader was not yet listening) is still taken in, only later. If waiting ever fails,
//! the waiter says so once in the log and from then on sleeps out its timeouts: its reader
//! goes on polling.

use std::cell::Cell;
use std::time::Duration;

use dapf_ipc_types::services::{open_frame_event, ServiceOpenError};
use iceoryx2::port::listener::{Listener, ListenerCreateError, ListenerWaitError};
use iceoryx2::port::notifier::{Notifier, NotifierCreateError};
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSet, WaitSetAttachmentError, WaitSetCreateError, WaitSetRunError};

/// The shortest wait that blocks: iceoryx2 waits on a socket with a receive timeout in
/// whole microseconds, and a timeout of zero there means no timeout at all.
const MIN_WAIT: Duration = Duration::from_micros(10);

/// Why a [`FrameNotifier`] or a [`FrameWaiter`] could not be created.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum WakeCreateError {
    /// The event service could not be opened or created.
    #[error(transparent)]
    Service(#[from] ServiceOpenError),
    /// iceoryx2 refused the notifier (e.g. `max_notifiers` reached).
    #[error("event notifier on \"{service}\" could not be created: {source:?}")]
    Notifier {
        /// The service.
        service: String,
        /// iceoryx2's reason.
        source: NotifierCreateError,
    },
    /// iceoryx2 refused the listener (e.g. `max_listeners` reached).
    #[error("event listener on \"{service}\" could not be created: {source:?}")]
    Listener {
        /// The service.
        service: String,
        /// iceoryx2's reason.
        source: ListenerCreateError,
    },
    /// The wait set of several services could not be created.
    #[error("event wait set could not be created: {0:?}")]
    WaitSet(WaitSetCreateError),
}

/// Why a [`FrameNotifier::notify`] failed.
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum WakeError {
    /// The notification could not be sent.
    #[error("frame announcement on \"{service}\" failed: {reason}")]
    Notify {
        /// The service.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
}

/// The announcing side of a frame service.
pub struct FrameNotifier {
    service: String,
    notifier: Notifier<ipc::Service>,
}

impl FrameNotifier {
    /// A notifier on the event service beside the frame service `service`.
    ///
    /// # Errors
    /// [`WakeCreateError`] naming the service.
    pub fn new(node: &Node<ipc::Service>, service: &str) -> Result<Self, WakeCreateError> {
        let notifier = open_frame_event(node, service)?
            .notifier_builder()
            .create()
            .map_err(|source| WakeCreateError::Notifier {
                service: service.to_owned(),
                source,
            })?;
        Ok(Self {
            service: service.to_owned(),
            notifier,
        })
    }

    /// Announces that a frame was sent: every listener of the service wakes.
    ///
    /// # Errors
    /// [`WakeError::Notify`] when iceoryx2 could not notify.
    pub fn notify(&self) -> Result<(), WakeError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| WakeError::Notify {
                service: self.service.clone(),
                reason: format!("{e:?}"),
            })
    }
}

/// The waiting side of one or more frame services. Its ports stay on the thread that
/// made it (iceoryx2's `ipc` ports).
pub struct FrameWaiter {
    /// The frame services, for the log.
    services: String,
    listeners: Vec<Listener<ipc::Service>>,
    /// For more than one service: the wait set the listeners are attached to per wait.
    waitset: Option<WaitSet<ipc::Service>>,
    /// A wait failed: from then on only sleep.
    failed: Cell<bool>,
}

impl FrameWaiter {
    /// A listener on the event service beside each frame service of `services`.
    ///
    /// # Errors
    /// [`WakeCreateError`] naming the service that failed.
    pub fn new(node: &Node<ipc::Service>, services: &[&str]) -> Result<Self, WakeCreateError> {
        let listeners = services
            .iter()
            .map(|&service| {
                open_frame_event(node, service)?
                    .listener_builder()
                    .create()
                    .map_err(|source| WakeCreateError::Listener {
                        service: service.to_owned(),
                        source,
                    })
            })
            .collect::<Result<Vec<_>, _>>()?;
        let waitset = if listeners.len() > 1 {
            Some(
                WaitSetBuilder::new()
                    .signal_handling_mode(SignalHandlingMode::Disabled)
                    .create::<ipc::Service>()
                    .map_err(WakeCreateError::WaitSet)?,
            )
        } else {
            None
        };
        Ok(Self {
            services: services.join(", "),
            listeners,
            waitset,
            failed: Cell::new(false),
        })
    }

    /// Blocks until a service announces a frame (`true`; all pending announcements are
    /// taken) or `timeout` has passed (`false`). A signal ends the wait early, as a
    /// timeout. iceoryx2 may round the timeout up to whole milliseconds; below 10 µs the
    /// wait only looks, without blocking. Once iceoryx2 could not wait (said once in the
    /// log, naming the services), every wait sleeps out its timeout and returns `false`.
    pub fn wait(&self, timeout: Duration) -> bool {
        if !self.failed.get() {
            match self.try_wait(timeout) {
                Ok(woken) => return woken,
                Err(e) => {
                    tracing::warn!(
                        "waiting for frames on {} failed: {e}; polling only",
                        self.services
                    );
                    self.failed.set(true);
                }
            }
        }
        std::thread::sleep(timeout);
        false
    }

    /// [`wait`](Self::wait) as iceoryx2 does it: its reason when it fails.
    fn try_wait(&self, timeout: Duration) -> Result<bool, String> {
        let err = |e: &dyn std::fmt::Debug| format!("{e:?}");
        if timeout < MIN_WAIT {
            // A socket timeout that rounds to zero would block for ever: look only.
            let mut woken = false;
            for listener in &self.listeners {
                woken |= listener.try_wait(|_| {}).map_err(|e| err(&e))? > 0;
            }
            return Ok(woken);
        }
        match (&self.waitset, self.listeners.as_slice()) {
            (_, []) => {
                std::thread::sleep(timeout);
                Ok(false)
            }
            (None, [listener, ..]) => match listener.timed_wait(|_| {}, timeout) {
                Ok(n) => Ok(n > 0),
                Err(ListenerWaitError::InterruptSignal) => Ok(false),
                Err(e) => Err(err(&e)),
            },
            (Some(waitset), listeners) => {
                let guards = listeners
                    .iter()
                    .map(|l| waitset.attach_notification(l))
                    .collect::<Result<Vec<_>, WaitSetAttachmentError>>()
                    .map_err(|e| err(&e))?;
                let mut woken = false;
                // An interrupting signal returns as a timeout would.
                waitset
                    .wait_and_process_once_with_timeout(
                        |_| {
                            woken = true;
                            CallbackProgression::Continue
                        },
                        timeout,
                    )
                    .map_err(|e: WaitSetRunError| err(&e))?;
                drop(guards);
                // Take the announcements, so the next wait blocks again.
                for listener in listeners {
                    listener.try_wait(|_| {}).map_err(|e| err(&e))?;
                }
                Ok(woken)
            }
        }
    }
}
