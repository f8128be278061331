//! Latest-sample readers that validate what they read.

use dapf_ipc_types::services::{open_service, Message, ServiceOpenError};
use iceoryx2::port::subscriber::{Subscriber, SubscriberCreateError};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;

/// Failure to create a [`LatestReader`].
#[non_exhaustive]
#[derive(Debug, thiserror::Error)]
pub enum ReaderCreateError {
    /// The service could not be opened or created.
    #[error(transparent)]
    Service(#[from] ServiceOpenError),
    /// iceoryx2 refused the subscriber (e.g. `max_subscribers` reached).
    #[error("subscriber could not be created: {0}")]
    Subscriber(#[from] SubscriberCreateError),
}

/// A subscriber that always returns the newest valid sample and never blocks; samples that
/// fail `validate()` are dropped and counted.
pub struct LatestReader<T: Message> {
    subscriber: Subscriber<ipc::Service, T, ()>,
    latest: Option<T>,
    fresh: bool,
    rejected: u64,
}

impl<T: Message> core::fmt::Debug for LatestReader<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("LatestReader")
            .field("latest", &self.latest)
            .field("rejected", &self.rejected)
            .finish_non_exhaustive()
    }
}

impl<T: Message> LatestReader<T> {
    /// Subscribes to the message service `name` (opened with `T::LIMITS`).
    pub fn new(node: &Node<ipc::Service>, name: &str) -> Result<Self, ReaderCreateError> {
        let service = open_service::<ipc::Service, T>(node, name)?;
        let subscriber = service.subscriber_builder().create()?;
        let _ = subscriber.update_connections();
        Ok(Self {
            subscriber,
            latest: None,
            fresh: false,
            rejected: 0,
        })
    }

    /// Takes every pending sample and keeps the newest valid one; returns it when a new
    /// one arrived since the last call.
    pub fn poll(&mut self) -> Option<&T> {
        self.fresh = false;
        while let Ok(Some(sample)) = self.subscriber.receive() {
            let value = *sample.payload();
            if value.validate().is_ok() {
                self.latest = Some(value);
                self.fresh = true;
            } else {
                self.rejected += 1;
            }
        }
        if self.fresh {
            self.latest.as_ref()
        } else {
            None
        }
    }

    /// The newest valid sample seen so far (after [`LatestReader::poll`]).
    #[must_use]
    pub fn latest(&self) -> Option<&T> {
        self.latest.as_ref()
    }

    /// Samples rejected by validation.
    #[must_use]
    pub fn rejected(&self) -> u64 {
        self.rejected
    }
}
