//! The telemetry service's two ends: the plant's publisher and a reader's
//! subscriber, on `<instance>/telemetry` ([`crate::wire::telemetry`]).
//!
//! Unlike the loop's own link, this service has up to
//! [`TELEMETRY_READERS`] subscribers, a history for readers that join late,
//! and no event service: a reader polls at its own pace (a dashboard at its
//! redraw rate) and the plant never wakes anyone. Safe overflow lets the
//! publisher overwrite what a slow or dead reader left unread, so no reader
//! can block the plant.

use super::{port_error, retry_open, service_error, transfer, LinkError};
use crate::wire::telemetry::{TelemetryMsg, TELEMETRY_HISTORY, TELEMETRY_READERS};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::time::{Duration, Instant};

type Factory = PubSubFactory<ipc::Service, TelemetryMsg, ()>;

/// The plant's end.
pub struct TelemetryPublisher {
    service: Factory,
    publisher: Publisher<ipc::Service, TelemetryMsg, ()>,
}

impl TelemetryPublisher {
    /// Open (or create) the service `name` and its one publisher.
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, LinkError> {
        let service_name = ServiceName::new(name).map_err(|e| service_error(name, e))?;
        let service = retry_open(name, || {
            node.service_builder(&service_name)
                .publish_subscribe::<TelemetryMsg>()
                .max_publishers(1)
                .max_subscribers(TELEMETRY_READERS)
                .history_size(TELEMETRY_HISTORY)
                .subscriber_max_buffer_size(TELEMETRY_HISTORY)
                .subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(true)
                .open_or_create()
        })?;
        use iceoryx2::port::publisher::PublisherCreateError;
        let publisher = service.publisher_builder().create().map_err(|e| {
            let taken = e == PublisherCreateError::ExceedsMaxSupportedPublishers;
            port_error("publisher", name, taken, e)
        })?;
        Ok(Self { service, publisher })
    }

    /// Publish `msg` to every reader (and the history).
    pub fn send(&self, msg: &TelemetryMsg) -> Result<(), LinkError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(transfer("loan a telemetry sample"))?;
        sample.write_payload(*msg).send().map_err(transfer("send telemetry"))?;
        Ok(())
    }

    /// Readers attached now.
    pub fn readers(&self) -> usize {
        self.service.dynamic_config().number_of_subscribers()
    }
}

/// A reader's end.
pub struct TelemetryReader {
    service: Factory,
    subscriber: Subscriber<ipc::Service, TelemetryMsg, ()>,
}

/// Why a reader could not attach.
#[derive(Debug, thiserror::Error)]
pub enum AttachError {
    /// No loop of this instance publishes telemetry (yet).
    #[error("no loop is running on `{0}`")]
    NoLoop(String),
    #[error(transparent)]
    Link(#[from] LinkError),
}

impl TelemetryReader {
    /// Attach to the service `name` if it exists; the history comes first.
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, AttachError> {
        let service_name = ServiceName::new(name).map_err(|e| service_error(name, e))?;
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
        let service = match node
            .service_builder(&service_name)
            .publish_subscribe::<TelemetryMsg>()
            .open()
        {
            Ok(s) => s,
            Err(PublishSubscribeOpenError::DoesNotExist) => return Err(AttachError::NoLoop(name.to_string())),
            Err(e) => return Err(service_error(name, e).into()),
        };
        use iceoryx2::port::subscriber::SubscriberCreateError;
        let subscriber = service.subscriber_builder().create().map_err(|e| {
            if e == SubscriberCreateError::ExceedsMaxSupportedSubscribers {
                LinkError::SlotsTaken {
                    port: "reader",
                    service: name.to_string(),
                    slots: TELEMETRY_READERS,
                    source: Box::new(e),
                }
            } else {
                port_error("subscriber", name, false, e)
            }
        })?;
        Ok(Self { service, subscriber })
    }

    /// [`TelemetryReader::open`], waiting up to `timeout` for the loop to
    /// start (polling every 2 ms).
    pub fn open_waiting(node: &Node<ipc::Service>, name: &str, timeout: Duration) -> Result<Self, AttachError> {
        let started = Instant::now();
        loop {
            match Self::open(node, name) {
                Err(AttachError::NoLoop(_)) if started.elapsed() < timeout => {
                    std::thread::sleep(Duration::from_millis(2))
                }
                other => return other,
            }
        }
    }

    /// The oldest message waiting, copied out.
    pub fn try_recv(&self) -> Result<Option<TelemetryMsg>, LinkError> {
        Ok(self
            .subscriber
            .receive()
            .map_err(transfer("receive telemetry"))?
            .map(|s| *s))
    }

    /// Whether the plant is still there (a plant killed outright leaves the
    /// service with no publisher once its node is cleaned up).
    pub fn plant_attached(&self) -> bool {
        self.service.dynamic_config().number_of_publishers() >= 1
    }
}
