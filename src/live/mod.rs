//! `balloon launch --foxglove [ADDR]`: the running loop served over the
//! Foxglove WebSocket protocol, on the channels of `run.mcap`
//! ([`crate::output::channels`]: same topics, schemas and encodings, so one
//! layout serves both). docs/foxglove.md is the user's side.
//!
//! - [`addr`]: `host:port`, and whether it is loopback.
//! - [`feed`]: telemetry messages in, channel messages out (decimation,
//!   stroboscopic samples, faults), pure.
//!
//! The data comes from the plant's telemetry service, read by a thread of
//! the supervisor's process ([`Live::start`]), never by the tick loop; the
//! plant drops telemetry a reader does not take in time rather than wait.
//! The server (the Foxglove SDK on a one-thread tokio runtime of its own)
//! queues each client's messages in a bounded queue that drops the oldest
//! when the client does not read: nothing here waits for a client. Both
//! threads run at nice 19, so on a busy machine they, not the loop, give way.

pub mod addr;
pub mod feed;

pub use addr::{ListenAddr, DEFAULT_ADDR};

use crate::exit;
use crate::ipc::telemetry::{AttachError, TelemetryReader};
use crate::ipc::LinkError;
use crate::output::channels::{
    Channel, LogClock, CHANNELS, FAULTS, MESSAGE_ENCODING, POINCARE, SCHEMA_ENCODING, STATE, SUMMARY,
};
use crate::scene::{LoopMode, Scene};
use crate::wire::{NodeNames, ServiceNames};
use feed::{Feed, Outgoing};
use foxglove::{Context, PartialMetadata, RawChannel, Schema, WebSocketServer, WebSocketServerHandle};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant, SystemTime};

/// How often the telemetry is drained, and the loop looked for until it is
/// there (the reader's buffer holds 64 messages: over a second of a 1.6 kHz
/// loop, 40 ms of a lockstep one at full speed; a reader that attaches
/// late gets the last 64 at once).
pub const DRAIN: Duration = Duration::from_millis(10);
/// How long the clients get to receive the summary before the server stops.
pub const LINGER: Duration = Duration::from_millis(200);
/// How long the server's shutdown may take (a stalled client's connection
/// is then dropped).
const SHUTDOWN: Duration = Duration::from_millis(500);

/// Why `--foxglove` cannot serve.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error("--foxglove {addr}: {why}")]
    Address { addr: String, why: String },
    #[error("--foxglove {addr}: cannot listen there")]
    Listen {
        addr: ListenAddr,
        #[source]
        source: std::io::Error,
    },
    #[error("--foxglove serves the plant's telemetry, and the scene sets ipc.telemetry = false")]
    NoTelemetry,
    #[error("--foxglove: cannot start the server")]
    Server(#[source] Box<dyn std::error::Error + Send + Sync>),
}

impl LiveError {
    pub fn exit_code(&self) -> u8 {
        match self {
            Self::Server(_) => exit::INTERNAL,
            _ => exit::BAD_INPUT,
        }
    }
}

/// What a live message's log time is: the recording's physical time in
/// lockstep; in realtime the wall clock (UNIX ns) when it is published.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LiveClock {
    Physical(LogClock),
    Wall,
}

impl LiveClock {
    pub fn of(scene: &Scene) -> Self {
        match scene.run.mode {
            LoopMode::Realtime => Self::Wall,
            LoopMode::Lockstep => Self::Physical(LogClock::Physical {
                t0_seconds: scene.time_unit_seconds(),
            }),
        }
    }

    /// The log time of a message about time `t` of the run, published now.
    pub fn at(&self, t: f64) -> u64 {
        match self {
            Self::Physical(clock) => clock.at(t),
            Self::Wall => SystemTime::now()
                .duration_since(SystemTime::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64),
        }
    }
}

/// The SDK's channels, in [`CHANNELS`]' order.
struct Channels {
    raw: Vec<Arc<RawChannel>>,
    clock: LiveClock,
}

impl Channels {
    fn create(context: &Arc<Context>, clock: LiveClock) -> Result<Self, LiveError> {
        let raw = CHANNELS
            .iter()
            .map(|c| {
                context
                    .channel_builder(c.topic)
                    .message_encoding(MESSAGE_ENCODING)
                    .schema(Schema::new(c.schema_name, SCHEMA_ENCODING, c.schema.as_bytes()))
                    .build_raw()
            })
            .collect::<Result<Vec<_>, _>>()
            .map_err(|e| LiveError::Server(Box::new(e)))?;
        Ok(Self { raw, clock })
    }

    /// `channel` (one of [`CHANNELS`]) gets `payload`, about time `t`.
    fn log(&self, channel: Channel, payload: &[u8], t: f64) {
        if let Some(raw) = CHANNELS.iter().position(|c| *c == channel).map(|i| &self.raw[i]) {
            raw.log_with_meta(payload, PartialMetadata::with_log_time(self.clock.at(t)));
        }
    }

    fn publish(&self, message: &Outgoing, json: &mut Vec<u8>) {
        json.clear();
        let (channel, printed) = match message {
            Outgoing::State(m) => (STATE, m.print(json)),
            Outgoing::Poincare(m) => (POINCARE, m.print(json)),
            Outgoing::Fault(m) => (FAULTS, m.print(json)),
        };
        // Structs of numbers and strings: printing cannot fail.
        if printed.is_ok() {
            self.log(channel, json, message.t());
        }
    }
}

/// The server of a launch, and the thread that feeds it.
pub struct Live {
    /// Dropped last: the server's tasks run on it.
    runtime: Option<tokio::runtime::Runtime>,
    server: Option<WebSocketServerHandle>,
    /// Held: the channels close when their context goes.
    _context: Arc<Context>,
    channels: Arc<Channels>,
    stop: Arc<AtomicBool>,
    follower: Option<JoinHandle<()>>,
    summary_at: Option<Instant>,
    /// `ws://host:port`, the port as bound.
    pub url: String,
}

impl Live {
    /// Listen on `addr` (`--foxglove`'s value, [`DEFAULT_ADDR`] without one)
    /// for `scene`'s loop on `instance`, and start the thread that will
    /// follow it. Call before the daemons start: an address that cannot be
    /// bound is refused here, and the thread waits for the loop.
    pub fn start(addr: &str, scene: &Scene, instance: &str) -> Result<Self, LiveError> {
        let addr = ListenAddr::parse(addr).map_err(|why| LiveError::Address {
            addr: addr.to_string(),
            why,
        })?;
        if !scene.ipc.telemetry {
            return Err(LiveError::NoTelemetry);
        }
        let runtime = tokio::runtime::Builder::new_multi_thread()
            .worker_threads(1)
            .thread_name("foxglove")
            .on_thread_start(lower_priority)
            .enable_all()
            .build()
            .map_err(|e| LiveError::Server(Box::new(e)))?;
        let context = Context::new();
        let channels = Arc::new(Channels::create(&context, LiveClock::of(scene))?);
        let server = runtime
            .block_on(
                WebSocketServer::new()
                    .name(concat!("balloon ", env!("CARGO_PKG_VERSION")))
                    .bind(&addr.host, addr.port)
                    .context(&context)
                    .start(),
            )
            .map_err(|e| match e {
                foxglove::FoxgloveError::Bind(source) => LiveError::Listen {
                    addr: addr.clone(),
                    source,
                },
                other => LiveError::Server(Box::new(other)),
            })?;
        if !addr.is_loopback() {
            eprintln!(
                "warning: --foxglove {addr} is not a loopback address: every channel is served to anyone who can reach port {}, without authentication or TLS (docs/foxglove.md)",
                server.port()
            );
        }
        let url = format!("ws://{}:{}", addr.host, server.port());
        init_signal_handling();
        let stop = Arc::new(AtomicBool::new(false));
        let follower = {
            let (channels, stop) = (channels.clone(), stop.clone());
            let name = ServiceNames::new(instance).telemetry;
            let node_name = NodeNames::new(instance).foxglove(std::process::id());
            let since = SystemTime::now()
                .duration_since(SystemTime::UNIX_EPOCH)
                .map_or(0, |d| d.as_nanos() as u64);
            let feed = Feed::new(
                scene.output.foxglove_rate,
                scene.load.period(),
                scene.run.tick,
                since,
                Instant::now(),
            );
            std::thread::Builder::new()
                .name("foxglove-feed".into())
                .spawn(move || {
                    lower_priority();
                    if let Err(e) = follow(&node_name, &name, feed, &channels, &stop) {
                        tracing::warn!("--foxglove: no more telemetry: {}", crate::daemon::Chain(&e));
                    }
                })
                .map_err(|e| LiveError::Server(Box::new(e)))?
        };
        Ok(Self {
            runtime: Some(runtime),
            server: Some(server),
            _context: context,
            channels,
            stop,
            follower: Some(follower),
            summary_at: None,
            url,
        })
    }

    /// The launch is over: take the telemetry still waiting, then stop following.
    pub fn end_of_run(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(thread) = self.follower.take() {
            let _ = thread.join();
        }
    }

    /// Publish the run's final summary (`summary.json` as written) on
    /// `/balloon/summary`, once.
    pub fn publish_summary(&mut self, json: &[u8]) {
        let t_end = serde_json::from_slice::<serde_json::Value>(json)
            .ok()
            .and_then(|v| v["t_end"].as_f64())
            .unwrap_or(0.0);
        self.channels.log(SUMMARY, json, t_end);
        self.summary_at = Some(Instant::now());
    }
}

impl Drop for Live {
    /// Stop following, give the clients [`LINGER`] after the summary, stop the server.
    fn drop(&mut self) {
        self.end_of_run();
        if let Some(at) = self.summary_at {
            std::thread::sleep(LINGER.saturating_sub(at.elapsed()));
        }
        let Some(runtime) = self.runtime.take() else {
            return;
        };
        if let Some(server) = self.server.take() {
            let shutdown = server.stop();
            runtime.block_on(async {
                let _ = tokio::time::timeout(SHUTDOWN, shutdown.wait()).await;
            });
        }
        runtime.shutdown_timeout(SHUTDOWN);
    }
}

/// Attach to the telemetry service `name` (waiting for the loop), then
/// publish what `feed` makes of it until the run's last message, or until
/// `stop` (after one more drain).
fn follow(
    node_name: &str,
    name: &str,
    mut feed: Feed,
    channels: &Channels,
    stop: &AtomicBool,
) -> Result<(), LinkError> {
    let node = crate::ipc::node(node_name)?;
    let reader = loop {
        if stop.load(Ordering::Relaxed) {
            return Ok(());
        }
        match TelemetryReader::open(&node, name) {
            Ok(reader) => break reader,
            Err(AttachError::NoLoop(_)) => std::thread::sleep(DRAIN),
            Err(AttachError::Link(e)) => return Err(e),
        }
    };
    let mut out = Vec::new();
    let mut json = Vec::with_capacity(512);
    let (mut received, mut lost, mut sent, mut last_batch) = (0u64, 0u64, 0u64, None::<u64>);
    loop {
        let stopping = stop.load(Ordering::Relaxed);
        while let Some(msg) = reader.try_recv()? {
            received += 1;
            if let Some(b) = last_batch.filter(|b| msg.batch > *b) {
                lost += msg.batch - b - 1;
            }
            last_batch = Some(msg.batch);
            feed.take(&msg, &mut out);
        }
        feed.due(Instant::now(), &mut out);
        for message in out.drain(..) {
            channels.publish(&message, &mut json);
            sent += 1;
        }
        if feed.ended() || stopping {
            tracing::info!(
                "--foxglove: {received} telemetry messages read, {lost} lost, {sent} channel messages published"
            );
            return Ok(());
        }
        std::thread::sleep(DRAIN);
    }
}

/// iceoryx2 turns SIGINT and SIGTERM into interruptions of a node's waits
/// with handlers of its own, installed the first time it looks for a
/// signal, over any handler already there. The supervisor's tokio handlers
/// (installed when it starts) chain to a handler they find; so iceoryx2's
/// are installed here, before them, and both see the signals.
fn init_signal_handling() {
    if let Ok(node) = crate::ipc::node(&format!("balloon-foxglove-init-{}", std::process::id())) {
        let _ = node.wait(Duration::ZERO);
    }
}

/// This thread at the lowest priority (nice 19): on a busy machine the
/// live view, not the loop, gives way. Best effort.
fn lower_priority() {
    // SAFETY: setpriority on this thread's own id, no memory involved.
    let done = unsafe { nix::libc::setpriority(nix::libc::PRIO_PROCESS, nix::libc::gettid() as nix::libc::id_t, 19) };
    if done != 0 {
        tracing::debug!("--foxglove: thread priority left as it was");
    }
}
