//! The wake-up probe of `balloon latency`: one process sleeps to each tick
//! instant and notifies, another blocks on the listener and takes how long
//! the wake-up took, over the same iceoryx2 event path the daemons use
//! between ticks. Also the timed sleep both sides use, to an absolute
//! instant as cyclictest sleeps (`clock_nanosleep(CLOCK_MONOTONIC,
//! TIMER_ABSTIME)`): a sleep to a relative time would add the time since the
//! instant was computed to every figure.

use super::{port_error, retry_open, service_error, transfer, LinkError};
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::time::Duration;

/// CLOCK_MONOTONIC now, ns: the clock every process of the machine shares,
/// so that a stamp taken in one process is compared with a reading in another.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: `ts` is a valid out-parameter; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until CLOCK_MONOTONIC reaches `instant_ns`. A signal that
/// interrupts the sleep resumes it to the same instant (the caller checks
/// for SIGINT/SIGTERM between sleeps).
pub fn sleep_until(instant_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (instant_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (instant_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: `ts` outlives the call; no remainder is asked for (absolute sleep).
        let r = unsafe { libc::clock_nanosleep(libc::CLOCK_MONOTONIC, libc::TIMER_ABSTIME, &ts, std::ptr::null_mut()) };
        if r != libc::EINTR {
            return;
        }
    }
}

/// What the notifying side sends with each wake-up: which tick, and when it
/// notified (CLOCK_MONOTONIC, ns).
#[derive(Debug, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
#[type_name("balloon::LatencyStamp")]
pub struct Stamp {
    pub tick: u64,
    pub notified_ns: u64,
}

/// Stamps the listening side may fall behind by before the oldest is lost:
/// 5 s at 1.6 kHz, far beyond any stall a machine worth running a rig on has
/// (the daemons' links keep 4; a lost stamp here would be a lost figure).
const BACKLOG: usize = 8192;

/// The probe's two services: the stamps, and the wake-ups that announce them.
type Services = (PubSubFactory<ipc::Service, Stamp, ()>, EventFactory<ipc::Service>);

fn services(node: &Node<ipc::Service>, name: &str) -> Result<Services, LinkError> {
    let service = ServiceName::new(name).map_err(|e| service_error(name, e))?;
    let stamps = retry_open(name, || {
        node.service_builder(&service)
            .publish_subscribe::<Stamp>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(BACKLOG)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .open_or_create()
    })?;
    let events = retry_open(name, || {
        node.service_builder(&service)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .open_or_create()
    })?;
    Ok((stamps, events))
}

/// The side that sleeps to each tick and wakes the other.
pub struct Waker {
    publisher: Publisher<ipc::Service, Stamp, ()>,
    notifier: Notifier<ipc::Service>,
}

impl Waker {
    /// Open the probe's services `name` (made by the [`Sleeper`]) and this side's ports.
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, LinkError> {
        let (stamps, events) = services(node, name)?;
        Ok(Self {
            publisher: stamps
                .publisher_builder()
                .create()
                .map_err(|e| port_error("publisher", name, false, e))?,
            notifier: events
                .notifier_builder()
                .create()
                .map_err(|e| port_error("notifier", name, false, e))?,
        })
    }

    /// Stamp `tick` with now, send it and wake the other side. The stamp is
    /// taken just before the send: the figure the other side takes is the
    /// whole path, publish and notify included, as a daemon's tick pays it.
    pub fn wake(&self, tick: u64) -> Result<(), LinkError> {
        let stamp = Stamp {
            tick,
            notified_ns: monotonic_ns(),
        };
        let sample = self.publisher.loan_uninit().map_err(transfer("loan a sample"))?;
        sample.write_payload(stamp).send().map_err(transfer("send"))?;
        self.notifier.notify().map_err(transfer("notify the peer"))?;
        Ok(())
    }
}

/// How a [`Sleeper::wait`] ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Woken {
    /// Woken by the other side (a stale wake-up, its stamp taken already, is one too).
    Notified,
    TimedOut,
    /// SIGINT or SIGTERM arrived.
    Interrupted,
}

/// The side that blocks until woken and measures how long that took.
pub struct Sleeper {
    stamps: PubSubFactory<ipc::Service, Stamp, ()>,
    events: EventFactory<ipc::Service>,
    subscriber: Subscriber<ipc::Service, Stamp, ()>,
    listener: Listener<ipc::Service>,
}

impl Sleeper {
    /// Create the probe's services `name` and this side's ports, before the
    /// waker starts (a wake-up sent before the listener exists is lost).
    pub fn open(node: &Node<ipc::Service>, name: &str) -> Result<Self, LinkError> {
        let (stamps, events) = services(node, name)?;
        Ok(Self {
            subscriber: stamps
                .subscriber_builder()
                .create()
                .map_err(|e| port_error("subscriber", name, false, e))?,
            listener: events
                .listener_builder()
                .create()
                .map_err(|e| port_error("listener", name, false, e))?,
            stamps,
            events,
        })
    }

    /// Whether the waker's ports are there.
    pub fn waker_connected(&self) -> bool {
        self.stamps.dynamic_config().number_of_publishers() >= 1
            && self.events.dynamic_config().number_of_notifiers() >= 1
    }

    /// Block until woken (at most `timeout`), then hand `each` every stamp
    /// that has come with how late it is: now at the wake-up minus when it
    /// was notified. A stamp notified after the wake-up (the waker ran ahead
    /// while this side was busy) is taken against the time it was received.
    pub fn wait(
        &self,
        node: &Node<ipc::Service>,
        timeout: Duration,
        mut each: impl FnMut(Stamp, u64),
    ) -> Result<Woken, LinkError> {
        match self.listener.timed_wait(|_| {}, timeout) {
            Ok(0) => return Ok(self.timed_out(node)),
            Ok(_) => {}
            // Any signal interrupts the wait; only SIGINT/SIGTERM stop us.
            Err(ListenerWaitError::InterruptSignal) => return Ok(self.timed_out(node)),
            Err(e) => return Err(transfer("wait for a wake-up")(e)),
        }
        let woke = monotonic_ns();
        while let Some(sample) = self.subscriber.receive().map_err(transfer("receive"))? {
            let stamp = *sample;
            let now = if stamp.notified_ns <= woke {
                woke
            } else {
                monotonic_ns()
            };
            each(stamp, now.saturating_sub(stamp.notified_ns));
        }
        Ok(Woken::Notified)
    }

    fn timed_out(&self, node: &Node<ipc::Service>) -> Woken {
        if node.wait(Duration::ZERO).is_err() {
            Woken::Interrupted
        } else {
            Woken::TimedOut
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sleep_to_an_instant_never_wakes_before_it() {
        let target = monotonic_ns() + 2_000_000;
        sleep_until(target);
        assert!(monotonic_ns() >= target);
        // An instant passed already returns at once.
        sleep_until(0);
    }
}
