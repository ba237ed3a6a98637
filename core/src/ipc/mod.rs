//! The iceoryx2 link between the plant and controller daemons.
//!
//! One [`Link`] per side: it publishes one message type and subscribes to the
//! other, each on a publish-subscribe service with exactly one publisher and
//! one subscriber (a second controller is refused by iceoryx2 itself), plus
//! an event service of the same name whose notifications wake a reader that
//! blocks. How a side waits is a [`WaitStrategy`].

pub mod probe;
pub mod telemetry;

use crate::scene::WaitStrategy;
use crate::wire::{CommandMsg, SampleMsg, ServiceNames};
use iceoryx2::identifiers::UniquePublisherId;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use std::fmt::Debug;
use std::time::{Duration, Instant};

/// How long a hybrid wait spins before it blocks. Long enough to catch a
/// lockstep reply on a busy-polling peer (about 2 µs here), short enough not
/// to burn a core while the peer is descheduled.
pub const HYBRID_SPIN: Duration = Duration::from_micros(50);

/// Below this the listener's timed wait is too coarse (it overshoots sub-ms
/// timeouts by milliseconds here): a blocking wait sleeps in short steps.
const LISTENER_MIN_WAIT: Duration = Duration::from_millis(4);

/// The step of such a sleep.
const SHORT_SLEEP: Duration = Duration::from_micros(50);

/// How often a spinning wait checks for SIGINT / SIGTERM, in polls. The count
/// runs on across waits: a peer that answers at once (lockstep at full
/// speed) takes one poll per wait, and must not keep the check from coming.
pub(crate) const SIGNAL_CHECK_POLLS: u32 = 1 << 14;

/// An iceoryx2 error, kept as the cause of a [`LinkError`].
pub type Cause = Box<dyn std::error::Error + Send + Sync>;

/// A process's iceoryx2 node ([`node`]), for the crates that name it
/// without depending on iceoryx2.
pub type IpcNode = Node<ipc::Service>;

/// What went wrong on the link; the iceoryx2 error is kept as the source.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    #[error("cannot create the iceoryx2 node `{name}`")]
    Node {
        name: String,
        #[source]
        source: Cause,
    },
    #[error("cannot open the service `{service}`")]
    Service {
        service: String,
        #[source]
        source: Cause,
    },
    /// The service already has as many ports of this kind as it allows (one):
    /// another daemon serves this side of the instance.
    #[error("the {port} of `{service}` is held by another process")]
    PortTaken {
        port: &'static str,
        service: String,
        #[source]
        source: Cause,
    },
    /// Every slot of a service that takes several ports of a kind is taken
    /// (telemetry's readers).
    #[error("all {slots} {port} slots of `{service}` are taken: one frees when a {port} detaches")]
    SlotsTaken {
        port: &'static str,
        service: String,
        slots: usize,
        #[source]
        source: Cause,
    },
    #[error("cannot create the {port} of `{service}`")]
    Port {
        port: &'static str,
        service: String,
        #[source]
        source: Cause,
    },
    /// Sending, receiving or waiting on an open link failed.
    #[error("cannot {op} on the link")]
    Transfer {
        op: &'static str,
        #[source]
        source: Cause,
    },
    #[error("no peer on the instance's services after {0:?}")]
    NoPeer(Duration),
}

/// A failed `op` on an open link.
fn transfer<E: std::error::Error + Send + Sync + 'static>(op: &'static str) -> impl FnOnce(E) -> LinkError {
    move |e| LinkError::Transfer {
        op,
        source: Box::new(e),
    }
}

/// The port `port` of `service` could not be created: taken if the service
/// has no room for another (`taken`), otherwise another failure.
fn port_error<E: std::error::Error + Send + Sync + 'static>(
    port: &'static str,
    service: &str,
    taken: bool,
    e: E,
) -> LinkError {
    let (service, source) = (service.to_string(), Box::new(e));
    if taken {
        LinkError::PortTaken { port, service, source }
    } else {
        LinkError::Port { port, service, source }
    }
}

/// What a wait for a message ended with.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received<T> {
    Message(T),
    TimedOut,
    /// SIGINT or SIGTERM arrived: stop, keep what was recorded.
    Interrupted,
}

impl<T> Received<T> {
    /// A timed-out wait is an interrupted one if SIGINT or SIGTERM came
    /// during it. The listener's wait does not always report the signal
    /// (it can retry its receive and time out instead), so a peer that
    /// has gone (nothing ever arrives) would otherwise hide every signal:
    /// a controller whose plant was killed ignored SIGTERM until the
    /// supervisor killed it, and its node was left dead with its services.
    fn or_interrupted(self, node: &Node<ipc::Service>) -> Self {
        match self {
            Received::TimedOut if node.wait(Duration::ZERO).is_err() => Received::Interrupted,
            other => other,
        }
    }
}

/// How a wait for the peer ended (no peer in time is a [`LinkError::NoPeer`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PeerWait {
    Connected,
    /// SIGINT or SIGTERM arrived first.
    Interrupted,
}

/// The explicit configuration every node uses (no config-file search, so no
/// warning about a missing file; dead nodes are cleaned when a node starts).
pub fn config() -> Config {
    let mut config = Config::default();
    config.global.node.cleanup_dead_nodes_on_creation = true;
    config.global.service.cleanup_dead_nodes_on_open = true;
    config
}

/// A node named `name` that turns SIGINT/SIGTERM into interruptions of its
/// waits. The calling thread (a daemon's tick loop) gets [`precise_timers`].
pub fn node(name: &str) -> Result<Node<ipc::Service>, LinkError> {
    precise_timers();
    build_node(name, SignalHandlingMode::HandleTerminationRequests).inspect(|node| {
        // iceoryx2 installs its SIGINT/SIGTERM handlers on a node's first
        // wait; without them a signal during a listener wait kills the
        // process before it can flush its record.
        let _ = node.wait(Duration::ZERO);
    })
}

/// A node for a process that only looks on (the fault campaign's telemetry
/// readers): it leaves SIGINT and SIGTERM to the process. A [`node`]'s
/// handlers, once installed, swallow them for the whole process, so a
/// campaign that had attached a reader could no longer be stopped.
pub fn observer_node(name: &str) -> Result<Node<ipc::Service>, LinkError> {
    build_node(name, SignalHandlingMode::Disabled)
}

fn build_node(name: &str, signals: SignalHandlingMode) -> Result<Node<ipc::Service>, LinkError> {
    let failed = |source: Cause| LinkError::Node {
        name: name.to_string(),
        source,
    };
    NodeBuilder::new()
        .name(&NodeName::new(name).map_err(|e| failed(Box::new(e)))?)
        .config(&config())
        .signal_handling_mode(signals)
        .create::<ipc::Service>()
        .map_err(|e| failed(Box::new(e)))
}

/// One side of the loop: publishes `Tx`, receives `Rx`.
pub struct Link<Tx: Debug + ZeroCopySend + 'static, Rx: Debug + ZeroCopySend + 'static> {
    tx_service: PubSubFactory<ipc::Service, Tx, ()>,
    rx_service: PubSubFactory<ipc::Service, Rx, ()>,
    publisher: Publisher<ipc::Service, Tx, ()>,
    subscriber: Subscriber<ipc::Service, Rx, ()>,
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    /// The event services of what this side sends, and of what it receives.
    events: [EventFactory<ipc::Service>; 2],
    notify: bool,
    /// Polls of the spinning waits so far (see [`SIGNAL_CHECK_POLLS`]).
    polls: std::cell::Cell<u32>,
    /// The publisher of the last message received, and how often it changed:
    /// another peer process (a restarted controller).
    peer: std::cell::Cell<Option<UniquePublisherId>>,
    peer_restarts: std::cell::Cell<u64>,
}

fn pubsub<T: Debug + ZeroCopySend>(
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<PubSubFactory<ipc::Service, T, ()>, LinkError> {
    let service = ServiceName::new(name).map_err(|e| service_error(name, e))?;
    retry_open(name, || {
        node.service_builder(&service)
            .publish_subscribe::<T>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(4)
            .subscriber_max_borrowed_samples(1)
            .enable_safe_overflow(true)
            .open_or_create()
    })
}

fn event(node: &Node<ipc::Service>, name: &str) -> Result<EventFactory<ipc::Service>, LinkError> {
    let service = ServiceName::new(name).map_err(|e| service_error(name, e))?;
    retry_open(name, || {
        node.service_builder(&service)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .open_or_create()
    })
}

fn service_error<E: std::error::Error + Send + Sync + 'static>(name: &str, e: E) -> LinkError {
    LinkError::Service {
        service: name.to_string(),
        source: Box::new(e),
    }
}

/// Both daemons open the same services at about the same time; one of them
/// may find a service half created. Retry for a short while.
fn retry_open<T, E: std::error::Error + Send + Sync + 'static>(
    name: &str,
    mut open: impl FnMut() -> Result<T, E>,
) -> Result<T, LinkError> {
    let started = Instant::now();
    loop {
        match open() {
            Ok(v) => return Ok(v),
            Err(e) if started.elapsed() > Duration::from_secs(2) => return Err(service_error(name, e)),
            Err(_) => std::thread::sleep(Duration::from_millis(2)),
        }
    }
}

/// The plant's side of the loop: publishes samples, receives commands.
pub type PlantLink = Link<SampleMsg, CommandMsg>;
/// The controller's side of the loop: publishes commands, receives samples.
pub type ControllerLink = Link<CommandMsg, SampleMsg>;

// The two sides' openers are not generic, so iceoryx2's service and port
// creation (its static configuration's TOML (de)serialisers among them) is
// compiled here once, not again in each daemon that opens a side: a generic
// function is compiled in every crate that calls it (docs/build-profile.md).
impl PlantLink {
    /// Open (or create) the plant's side of instance `names`' loop; see [`Link::open`].
    pub fn open_plant(node: &Node<ipc::Service>, names: &ServiceNames, notify: bool) -> Result<Self, LinkError> {
        Self::open(node, &names.sample, &names.command, notify)
    }
}

impl ControllerLink {
    /// Open (or create) the controller's side of instance `names`' loop; see [`Link::open`].
    pub fn open_controller(node: &Node<ipc::Service>, names: &ServiceNames, notify: bool) -> Result<Self, LinkError> {
        Self::open(node, &names.command, &names.sample, notify)
    }
}

impl<Tx: Debug + ZeroCopySend + Copy + 'static, Rx: Debug + ZeroCopySend + Copy + 'static> Link<Tx, Rx> {
    /// Open (or create) the services `tx` and `rx` and this side's ports.
    /// With `notify`, every message also wakes the peer (needed when the peer
    /// blocks; a spinning pair saves the system call).
    fn open(node: &Node<ipc::Service>, tx: &str, rx: &str, notify: bool) -> Result<Self, LinkError> {
        let tx_service = pubsub::<Tx>(node, tx)?;
        let rx_service = pubsub::<Rx>(node, rx)?;
        let tx_event = event(node, tx)?;
        let rx_event = event(node, rx)?;
        // One port of each kind per service: a service with no room for
        // another means another daemon serves this side of the instance.
        use iceoryx2::port::listener::ListenerCreateError;
        use iceoryx2::port::notifier::NotifierCreateError;
        use iceoryx2::port::publisher::PublisherCreateError;
        use iceoryx2::port::subscriber::SubscriberCreateError;
        Ok(Self {
            publisher: tx_service.publisher_builder().create().map_err(|e| {
                let taken = e == PublisherCreateError::ExceedsMaxSupportedPublishers;
                port_error("publisher", tx, taken, e)
            })?,
            subscriber: rx_service.subscriber_builder().create().map_err(|e| {
                let taken = e == SubscriberCreateError::ExceedsMaxSupportedSubscribers;
                port_error("subscriber", rx, taken, e)
            })?,
            notifier: tx_event.notifier_builder().create().map_err(|e| {
                let taken = e == NotifierCreateError::ExceedsMaxSupportedNotifiers;
                port_error("notifier", tx, taken, e)
            })?,
            listener: rx_event.listener_builder().create().map_err(|e| {
                let taken = e == ListenerCreateError::ExceedsMaxSupportedListeners;
                port_error("listener", rx, taken, e)
            })?,
            tx_service,
            rx_service,
            events: [tx_event, rx_event],
            notify,
            polls: std::cell::Cell::new(0),
            peer: std::cell::Cell::new(None),
            peer_restarts: std::cell::Cell::new(0),
        })
    }

    /// Whether all the peer's ports are there: its subscriber and listener
    /// for what this side sends (a wake-up sent before its listener exists
    /// is lost), and its publisher for what this side receives.
    pub fn peer_connected(&self) -> bool {
        self.tx_service.dynamic_config().number_of_subscribers() >= 1
            && self.rx_service.dynamic_config().number_of_publishers() >= 1
            && self.events[0].dynamic_config().number_of_listeners() >= 1
    }

    /// Wait until the peer is connected (messages sent before are lost).
    pub fn wait_for_peer(&self, node: &Node<ipc::Service>, timeout: Duration) -> Result<PeerWait, LinkError> {
        let started = Instant::now();
        while !self.peer_connected() {
            if node.wait(Duration::from_millis(1)).is_err() {
                return Ok(PeerWait::Interrupted);
            }
            if started.elapsed() > timeout {
                return Err(LinkError::NoPeer(timeout));
            }
        }
        Ok(PeerWait::Connected)
    }

    /// Publish `msg` (zero-copy: loan, write, send) and wake the peer.
    pub fn send(&self, msg: Tx) -> Result<(), LinkError> {
        let sample = self.publisher.loan_uninit().map_err(transfer("loan a sample"))?;
        sample.write_payload(msg).send().map_err(transfer("send"))?;
        if self.notify {
            self.notifier.notify().map_err(transfer("notify the peer"))?;
        }
        Ok(())
    }

    /// The oldest message waiting, if any, copied out of shared memory.
    pub fn try_recv(&self) -> Result<Option<Rx>, LinkError> {
        let Some(sample) = self.subscriber.receive().map_err(transfer("receive"))? else {
            return Ok(None);
        };
        let origin = sample.origin();
        if self.peer.get().is_some_and(|p| p != origin) {
            self.peer_restarts.set(self.peer_restarts.get() + 1);
        }
        self.peer.set(Some(origin));
        Ok(Some(*sample))
    }

    /// How often the messages received came from another publisher than the
    /// ones before: the peer was restarted (a new process).
    pub fn peer_restarts(&self) -> u64 {
        self.peer_restarts.get()
    }

    /// Wait up to `timeout` for a message, the way `strategy` says.
    pub fn recv(
        &self,
        node: &Node<ipc::Service>,
        strategy: WaitStrategy,
        timeout: Duration,
    ) -> Result<Received<Rx>, LinkError> {
        match strategy {
            WaitStrategy::Spin => self
                .spin_until(node, Instant::now() + timeout)
                .map(|r| r.or_interrupted(node)),
            WaitStrategy::Block => self.block_until(node, Instant::now() + timeout),
            WaitStrategy::Hybrid => self.spin_then_block(node, HYBRID_SPIN, timeout),
            // An answer due within a tick fraction: a sleep would overrun it.
            WaitStrategy::Paced if timeout <= PACED_SPIN_LIMIT => self
                .spin_until(node, Instant::now() + timeout)
                .map(|r| r.or_interrupted(node)),
            WaitStrategy::Paced => self.spin_then_block(node, HYBRID_SPIN, timeout),
        }
    }

    /// Poll for up to `spin`, then block, `timeout` in all.
    pub fn spin_then_block(
        &self,
        node: &Node<ipc::Service>,
        spin: Duration,
        timeout: Duration,
    ) -> Result<Received<Rx>, LinkError> {
        let now = Instant::now();
        let deadline = now + timeout;
        match self.spin_until(node, deadline.min(now + spin))? {
            Received::TimedOut => self.block_until(node, deadline),
            other => Ok(other),
        }
    }

    fn spin_until(&self, node: &Node<ipc::Service>, deadline: Instant) -> Result<Received<Rx>, LinkError> {
        loop {
            let polls = self.polls.get().wrapping_add(1);
            self.polls.set(polls);
            if polls.is_multiple_of(SIGNAL_CHECK_POLLS) && node.wait(Duration::ZERO).is_err() {
                return Ok(Received::Interrupted);
            }
            if let Some(msg) = self.try_recv()? {
                return Ok(Received::Message(msg));
            }
            if polls.is_multiple_of(64) && Instant::now() >= deadline {
                return Ok(Received::TimedOut);
            }
            std::hint::spin_loop();
        }
    }

    fn block_until(&self, node: &Node<ipc::Service>, deadline: Instant) -> Result<Received<Rx>, LinkError> {
        loop {
            if let Some(msg) = self.try_recv()? {
                // Drain the wake-ups that announced it (the listener is level-triggered).
                self.listener.try_wait(|_| {}).map_err(transfer("drain the wake-ups"))?;
                return Ok(Received::Message(msg));
            }
            let now = Instant::now();
            if now >= deadline {
                return Ok(Received::TimedOut.or_interrupted(node));
            }
            let left = deadline - now;
            if left > LISTENER_MIN_WAIT {
                // A wake-up may be stale (its message already taken): loop and
                // re-check. The listener's timeout overshoots by up to
                // milliseconds, so it is asked to wake early.
                match self.listener.timed_wait(|_| {}, left - LISTENER_MIN_WAIT / 2) {
                    Ok(_) => {}
                    // Any signal interrupts the wait; only SIGINT/SIGTERM stop us.
                    Err(ListenerWaitError::InterruptSignal) => {
                        if node.wait(Duration::ZERO).is_err() {
                            return Ok(Received::Interrupted);
                        }
                    }
                    Err(e) => return Err(transfer("wait for a wake-up")(e)),
                }
            } else {
                // Short deadlines: timed sleeps, precise to their slack (~60 µs).
                std::thread::sleep(left.min(SHORT_SLEEP));
                if node.wait(Duration::ZERO).is_err() {
                    return Ok(Received::Interrupted);
                }
            }
        }
    }
}

/// Whether iceoryx2 takes every name a loop on `instance` makes of it: its
/// services' and its processes' nodes'. Checked where `--instance` is
/// parsed, so that a name iceoryx2 would refuse stops a command before
/// anything starts (not as a daemon's failure mid-launch). The message says
/// what is allowed.
pub fn check_instance(instance: &str) -> Result<(), String> {
    use crate::wire::NodeNames;
    if instance.is_empty() {
        return Err("must not be empty".into());
    }
    if !instance.bytes().all(|b| b.is_ascii_graphic()) {
        return Err("must be printable ASCII without spaces (it names iceoryx2 services)".into());
    }
    // Each name is the instance and a suffix of its own; the longest
    // instance allowed is the one the tightest of them leaves.
    let services = ServiceNames::new(instance);
    let nodes = NodeNames::new(instance);
    // The longest process id Linux gives (pid_max is at most 2^22).
    let foxglove = nodes.foxglove(4_194_304);
    let service_max = iceoryx2::constants::MAX_SERVICE_NAME_LENGTH;
    let names = [
        ("service", &services.sample, service_max),
        ("service", &services.command, service_max),
        ("service", &services.telemetry, service_max),
        ("node", &nodes.plant, NodeName::max_len()),
        ("node", &nodes.controller, NodeName::max_len()),
        ("node", &nodes.telemetry, NodeName::max_len()),
        ("node", &foxglove, NodeName::max_len()),
    ];
    let allowed = |name: &str, max: usize| max.saturating_sub(name.len() - instance.len());
    let Some((kind, name, max)) = names.into_iter().min_by_key(|(_, name, max)| allowed(name, *max)) else {
        return Ok(());
    };
    let refused = names.iter().any(|(kind, name, _)| match *kind {
        "service" => ServiceName::new(name).is_err(),
        _ => NodeName::new(name).is_err(),
    });
    if refused || instance.len() > allowed(name, max) {
        return Err(format!(
            "too long: {} characters, at most {} (iceoryx2 takes {max} for the {kind} name `<instance>{}`)",
            instance.len(),
            allowed(name, max),
            &name[instance.len()..]
        ));
    }
    Ok(())
}

/// Remove what the dead nodes of `instance` left (their ports, and the
/// services no live node holds), as a process that outlives them must: a
/// daemon killed by a signal cleans nothing, and if no other process of the
/// instance creates or drops a node after it, its resources stay. The
/// supervisor calls this when the daemons have ended. Returns how many dead
/// nodes it cleaned; a failed cleanup is logged and left for the next
/// node's own cleanup.
pub fn clean_dead_nodes(instance: &str) -> usize {
    use iceoryx2::node::NodeState;
    let mut cleaned = 0;
    for (name, node) in nodes_of(instance) {
        if let NodeState::Dead(view) = node {
            match view.try_remove_stale_resources() {
                Ok(()) => cleaned += 1,
                Err(e) => tracing::warn!("cannot remove what the dead node `{name}` left: {e:?}"),
            }
        }
    }
    cleaned
}

/// The nodes of `instance` (their names start with its node prefix,
/// [`crate::wire::NodeNames`]), with their names.
fn nodes_of(instance: &str) -> Vec<(String, iceoryx2::node::NodeState<ipc::Service>)> {
    use iceoryx2::node::{NodeState, NodeView};
    let node_prefix = instance.replace('/', "-");
    let mut found = Vec::new();
    let _ = Node::<ipc::Service>::list(&config(), |node| {
        let details = match &node {
            NodeState::Alive(v) => v.details().clone(),
            NodeState::Dead(v) => v.details().clone(),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => None,
        };
        if let Some(name) = details
            .map(|d| d.name().to_string())
            .filter(|n| n.starts_with(&node_prefix))
        {
            found.push((name, node));
        }
        CallbackProgression::Continue
    });
    found
}

/// Names of the services still registered under `prefix` (for checks after a run).
pub fn services_with_prefix(prefix: &str) -> Result<Vec<String>, LinkError> {
    Ok(leftovers(prefix)?
        .into_iter()
        .filter_map(|l| match l {
            Leftover::Service { name, .. } => Some(name),
            Leftover::Node { .. } => None,
        })
        .collect())
}

/// An iceoryx2 resource of an instance, found after its run.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Leftover {
    /// A service, with its messaging pattern (`publish-subscribe`, `event`).
    Service { name: String, pattern: &'static str },
    /// A node, with its state (`alive`, `dead`, `inaccessible`, `undefined`)
    /// and its process.
    Node {
        name: String,
        state: &'static str,
        pid: Option<u32>,
    },
}

/// Every service under `prefix` and every node whose name starts with the
/// instance's node prefix ([`crate::wire::NodeNames`]): what a run of the
/// instance left behind, with enough to say why (a dead node's services
/// are its own leftovers; services without any node are iceoryx2's).
pub fn leftovers(prefix: &str) -> Result<Vec<Leftover>, LinkError> {
    use iceoryx2::node::{NodeState, NodeView};
    let mut found = Vec::new();
    ipc::Service::list(&config(), |service| {
        let name = service.static_details.name().to_string();
        if name.starts_with(prefix) {
            let pattern = match service.static_details.messaging_pattern() {
                iceoryx2::service::static_config::messaging_pattern::MessagingPattern::PublishSubscribe(_) => {
                    "publish-subscribe"
                }
                iceoryx2::service::static_config::messaging_pattern::MessagingPattern::Event(_) => "event",
                _ => "other",
            };
            found.push(Leftover::Service { name, pattern });
        }
        CallbackProgression::Continue
    })
    .map_err(|e| service_error(prefix, e))?;
    for (name, node) in nodes_of(prefix) {
        let (state, details) = match &node {
            NodeState::Alive(v) => ("alive", v.details().clone()),
            NodeState::Dead(v) => ("dead", v.details().clone()),
            NodeState::Inaccessible(_) => ("inaccessible", None),
            NodeState::Undefined(_) => ("undefined", None),
        };
        let pid = details.map(|d| d.process_id().value() as u32);
        found.push(Leftover::Node { name, state, pid });
    }
    Ok(found)
}

impl WaitStrategy {
    /// Whether a message must also wake the peer (it may be asleep in the
    /// kernel; a spinning pair saves the system call).
    pub fn notifies(self) -> bool {
        self != WaitStrategy::Spin
    }
}

/// A paced wait for a message due within this long polls all the way: a
/// timed sleep here wakes tens of µs late, which would overrun a realtime
/// deadline of a fraction of a tick.
pub const PACED_SPIN_LIMIT: Duration = Duration::from_micros(500);

/// Ask the kernel to wake this thread's timed sleeps on time: the default
/// timer slack lets a sleep overrun by 50 µs, a twelfth of a 1.6 kHz tick.
/// Best effort: a kernel that refuses leaves the default.
pub fn precise_timers() {
    if let Err(e) = nix::sys::prctl::set_timerslack(1) {
        tracing::debug!("timer slack left at its default: {e}");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn instance_names_iceoryx2_would_refuse_are_refused_with_the_longest_allowed() {
        assert_eq!(check_instance("balloon"), Ok(()));
        assert_eq!(check_instance("rig-2_a.b/left"), Ok(()));
        assert!(check_instance("").unwrap_err().contains("empty"));
        assert!(check_instance("λ").unwrap_err().contains("ASCII"));
        assert!(check_instance("a b").unwrap_err().contains("ASCII"));
        // The longest name is the Foxglove bridge's node,
        // `<instance>-foxglove-4194304` (17 more): 128 − 17 = 111.
        assert_eq!(check_instance(&"x".repeat(111)), Ok(()));
        let refused = check_instance(&"x".repeat(112)).unwrap_err();
        assert!(refused.contains("too long: 112 characters, at most 111"), "{refused}");
        // What is allowed is what iceoryx2 takes: each name of a 111-character
        // instance is a valid node or service name.
        let longest = "x".repeat(111);
        let nodes = crate::wire::NodeNames::new(&longest);
        let foxglove = nodes.foxglove(4_194_304);
        for name in [nodes.plant, nodes.controller, nodes.telemetry, foxglove] {
            assert!(NodeName::new(&name).is_ok(), "{name}");
        }
        let refused = check_instance(&"x".repeat(300)).unwrap_err();
        assert!(refused.starts_with("too long: 300 characters"), "{refused}");
    }
}
