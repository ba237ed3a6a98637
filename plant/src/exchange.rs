//! One exchange per tick: publish the sample, collect the answer.
//!
//! The pacing and the accounting above this ([`Lockstep`](crate::lockstep),
//! [`Realtime`](crate::realtime)) see the link and the clock only through a
//! [`Port`], so that they run in unit tests against a fake clock and a
//! scripted controller, with no process and no sleep.

use crate::cycle::LinkStatus;
use crate::watchdog::Watchdog;
use balloon_core::control::ControlTerms;
use balloon_core::ipc::{LinkError, PeerWait, PlantLink, Received};
use balloon_core::output::Latency;
use balloon_core::pacing::{Pacer, Wake};
use balloon_core::scene::{LoopMode, Scene, WaitStrategy};
use balloon_core::tick::SourceStop;
use balloon_core::wire::{CommandMsg, SampleMsg, ServiceNames, COMMAND_FROZEN, SAMPLE_END, SAMPLE_OUTAGE};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// The plant's view of the link and of the clock.
pub trait Port {
    /// Now, on the clock the loop is paced by.
    fn now(&self) -> Instant;
    /// Wait until `t` (a tick's instant); an error stops the run (a signal).
    fn sleep_until(&mut self, t: Instant) -> Result<(), SourceStop>;
    /// Publish a sample.
    fn publish(&mut self, sample: SampleMsg) -> Result<(), SourceStop>;
    /// The next command to arrive before `deadline` (the oldest waiting
    /// first); `None` once the deadline has passed without one.
    fn recv_until(&mut self, deadline: Instant) -> Result<Option<CommandMsg>, SourceStop>;
    /// The oldest command waiting, without waiting.
    fn try_recv(&mut self) -> Result<Option<CommandMsg>, SourceStop>;
    /// How often the commands came from another controller process than
    /// before (a restart).
    fn peer_restarts(&self) -> u64 {
        0
    }
}

/// The real port: the plant's iceoryx2 link and the wall clock.
pub struct IpcPort<'n> {
    pub node: &'n Node<ipc::Service>,
    link: PlantLink,
    wait: WaitStrategy,
    pacer: Pacer,
}

impl<'n> IpcPort<'n> {
    pub fn open(node: &'n Node<ipc::Service>, names: &ServiceNames, scene: &Scene) -> Result<Self, LinkError> {
        // Lockstep has no schedule to pace by: paced waits as hybrid there.
        let wait = match (scene.run.mode, scene.realtime.wait) {
            (LoopMode::Lockstep, WaitStrategy::Paced) => WaitStrategy::Hybrid,
            (_, wait) => wait,
        };
        let link = PlantLink::open_plant(node, names, wait.notifies())?;
        let period = Duration::from_secs_f64(scene.realtime_period_seconds());
        Ok(Self {
            node,
            link,
            wait,
            pacer: Pacer::new(wait, period).at_priority(scene.realtime.priority, period),
        })
    }

    pub fn wait_for_peer(&self, timeout: Duration) -> Result<PeerWait, LinkError> {
        self.link.wait_for_peer(self.node, timeout)
    }
}

impl Port for IpcPort<'_> {
    fn now(&self) -> Instant {
        Instant::now()
    }

    fn sleep_until(&mut self, t: Instant) -> Result<(), SourceStop> {
        match self.pacer.wait_until(self.node, t) {
            Wake::Interrupted => Err(SourceStop::Interrupted),
            Wake::Due => Ok(()),
        }
    }

    fn publish(&mut self, sample: SampleMsg) -> Result<(), SourceStop> {
        self.link.send(sample).map_err(lost)
    }

    fn recv_until(&mut self, deadline: Instant) -> Result<Option<CommandMsg>, SourceStop> {
        let left = deadline.saturating_duration_since(Instant::now());
        match self.link.recv(self.node, self.wait, left).map_err(lost)? {
            Received::Message(cmd) => Ok(Some(cmd)),
            Received::TimedOut => Ok(None),
            Received::Interrupted => Err(SourceStop::Interrupted),
        }
    }

    fn try_recv(&mut self) -> Result<Option<CommandMsg>, SourceStop> {
        self.link.try_recv().map_err(lost)
    }

    fn peer_restarts(&self) -> u64 {
        self.link.peer_restarts()
    }
}

/// Publishes samples and collects their answers, measuring round trips in
/// fixed memory.
pub struct Answers {
    /// Sample published → its answer received, one per answered sample.
    pub round_trips: Latency,
    /// Commands that could not be applied (non-finite voltage).
    pub refused: u64,
    /// The last sample's round trip, ns, if it was answered in time.
    pub last_round_trip: Option<u64>,
    published_at: Option<Instant>,
}

impl Answers {
    pub fn new() -> Self {
        Self {
            round_trips: Latency::new(),
            refused: 0,
            last_round_trip: None,
            published_at: None,
        }
    }

    /// Publish `sample`, flagged [`SAMPLE_OUTAGE`] during an outage.
    pub fn publish<P: Port>(&mut self, port: &mut P, sample: &SampleMsg, outage: bool) -> Result<(), SourceStop> {
        let mut sample = *sample;
        if outage {
            sample.flags |= SAMPLE_OUTAGE;
        }
        self.published_at = Some(port.now());
        self.last_round_trip = None;
        port.publish(sample)
    }

    /// Hand every command already waiting to `older`: none of them can
    /// answer a sample not sent yet (a controller that timed out publishes
    /// the safe voltage under the next sample's number before it has seen it).
    pub fn drain<P: Port>(&mut self, port: &mut P, mut older: impl FnMut(&CommandMsg)) -> Result<(), SourceStop> {
        while let Some(cmd) = port.try_recv()? {
            older(&cmd);
        }
        Ok(())
    }

    /// Wait until `deadline` for the answer to sample `n` (`None`: not in
    /// time); older answers that arrive meanwhile are passed to `older`.
    pub fn await_answer<P: Port>(
        &mut self,
        port: &mut P,
        n: u64,
        deadline: Instant,
        mut older: impl FnMut(&CommandMsg),
    ) -> Result<Option<CommandMsg>, SourceStop> {
        while let Some(cmd) = port.recv_until(deadline)? {
            if cmd.seq != n {
                older(&cmd);
                continue;
            }
            if let Some(at) = self.published_at {
                let ns = port.now().duration_since(at).as_nanos() as u64;
                self.round_trips.record(ns);
                self.last_round_trip = Some(ns);
            }
            return Ok(Some(cmd));
        }
        Ok(None)
    }

    /// The terms of an answer, or `None` for one whose voltage cannot be
    /// applied (not a number: counted, logged once).
    pub fn usable(&mut self, cmd: &CommandMsg) -> Option<ControlTerms> {
        match cmd.terms() {
            Ok(terms) => Some(terms),
            Err(e) => {
                self.refused += 1;
                if self.refused == 1 {
                    tracing::warn!("refused command for sample {}: {e} (logged once)", cmd.seq);
                }
                None
            }
        }
    }

    /// Tell the controller the run is over (after the `last` sample).
    pub fn end<P: Port>(&mut self, port: &mut P, last: &SampleMsg) {
        let end = SampleMsg {
            seq: last.seq + 1,
            lambda1: f64::NAN,
            lambda1_dot: f64::NAN,
            flags: SAMPLE_END,
            ..*last
        };
        if let Err(e) = port.publish(end) {
            tracing::warn!("could not tell the controller the run ended: {e}");
        }
    }
}

/// The link's figures both pacings share: the last round trip, restarts,
/// the watchdog's outage and faults, whether the applied command's law
/// learned (the realtime pacing adds its schedule's figures).
pub fn link_status<P: Port>(
    port: &P,
    answers: &Answers,
    watchdog: &Watchdog,
    applied: Option<&CommandMsg>,
) -> LinkStatus {
    LinkStatus {
        round_trip_ns: answers.last_round_trip,
        peer_restarts: port.peer_restarts(),
        outage: watchdog.outage(),
        faults: watchdog.faults(),
        frozen: applied.is_some_and(|c| c.flags & COMMAND_FROZEN != 0),
        ..LinkStatus::default()
    }
}

fn lost(e: LinkError) -> SourceStop {
    SourceStop::PeerLost(e.to_string())
}

#[cfg(test)]
pub mod fake {
    //! A fake clock and a scripted controller behind the [`Port`] trait.

    use super::*;
    use balloon_core::wire::CommandMsg;
    use std::cell::RefCell;
    use std::collections::VecDeque;
    use std::rc::Rc;

    /// How the scripted controller answers a sample.
    #[derive(Debug, Clone, Copy, PartialEq)]
    pub enum Reply {
        /// This long after the sample is published.
        After(Duration),
        /// This long after, with a voltage that is not a number.
        NotANumber(Duration),
        /// Not at all.
        Never,
    }

    /// A port whose clock moves only when the loop waits, and whose
    /// controller answers each sample `n` as `script(n)` says, with the
    /// [`command`] for it (so a test can tell which answer was applied).
    pub struct FakePort<S> {
        origin: Instant,
        clock: Duration,
        script: S,
        /// Commands on their way: (arrival, command), in arrival order.
        inbox: VecDeque<(Duration, CommandMsg)>,
        /// Every sample published, shared with the test.
        pub published: Rc<RefCell<Vec<SampleMsg>>>,
    }

    impl<S: FnMut(u64) -> Reply> FakePort<S> {
        pub fn new(script: S) -> Self {
            Self {
                origin: Instant::now(),
                clock: Duration::ZERO,
                script,
                inbox: VecDeque::new(),
                published: Rc::default(),
            }
        }

        /// Move the clock on (the plant's own work, or a stall).
        pub fn advance(&mut self, by: Duration) {
            self.clock += by;
        }

        fn at(&self, t: Instant) -> Duration {
            t.saturating_duration_since(self.origin)
        }
    }

    /// The command the fake controller sends for sample `n`: the voltage
    /// `0.01·n`, planning `0.01·n + 0.001·k` for the two ticks n + k after.
    pub fn command(n: u64, t: f64) -> CommandMsg {
        let v = 0.01 * n as f64;
        let terms = ControlTerms {
            voltage: v,
            safe: false,
            ..ControlTerms::safe(0.0)
        };
        CommandMsg::from_terms(n, t, &terms).with_plan(&[v + 0.001, v + 0.002])
    }

    impl<S: FnMut(u64) -> Reply> Port for FakePort<S> {
        fn now(&self) -> Instant {
            self.origin + self.clock
        }

        fn sleep_until(&mut self, t: Instant) -> Result<(), SourceStop> {
            self.clock = self.clock.max(self.at(t));
            Ok(())
        }

        fn publish(&mut self, sample: SampleMsg) -> Result<(), SourceStop> {
            self.published.borrow_mut().push(sample);
            if sample.flags & SAMPLE_END == 0 {
                let cmd = command(sample.seq, sample.t);
                let answer = match (self.script)(sample.seq) {
                    Reply::After(delay) => Some((delay, cmd)),
                    Reply::NotANumber(delay) => Some((
                        delay,
                        CommandMsg {
                            voltage: f64::NAN,
                            ..cmd
                        },
                    )),
                    Reply::Never => None,
                };
                if let Some((delay, cmd)) = answer {
                    let arrival = self.clock + delay;
                    let at = self.inbox.partition_point(|(a, _)| *a <= arrival);
                    self.inbox.insert(at, (arrival, cmd));
                }
            }
            Ok(())
        }

        fn try_recv(&mut self) -> Result<Option<CommandMsg>, SourceStop> {
            let now = self.now();
            self.recv_until(now)
        }

        fn recv_until(&mut self, deadline: Instant) -> Result<Option<CommandMsg>, SourceStop> {
            let deadline = self.at(deadline).max(self.clock);
            match self.inbox.front() {
                Some(&(arrival, cmd)) if arrival <= deadline => {
                    self.inbox.pop_front();
                    self.clock = self.clock.max(arrival);
                    Ok(Some(cmd))
                }
                _ => {
                    self.clock = deadline;
                    Ok(None)
                }
            }
        }
    }
}
