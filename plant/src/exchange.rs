//! One exchange per tick: publish the sample, collect the answer.

use crate::cycle::Measured;
use balloon::control::ControlTerms;
use balloon::ipc::{Link, LinkError, Received};
use balloon::scene::{Scene, WaitStrategy};
use balloon::sim::DriveStop;
use balloon::wire::{CommandMsg, ServiceNames, StretchMsg, SAMPLE_END, SAMPLE_OUTAGE, SAMPLE_STALE};
use iceoryx2::prelude::*;
use std::time::{Duration, Instant};

/// The plant's side of the link, with the round trips it measured.
pub struct Exchange<'n> {
    pub node: &'n Node<ipc::Service>,
    link: Link<StretchMsg, CommandMsg>,
    pub wait: WaitStrategy,
    /// Sample published → its answer received, ns, one per answered sample.
    pub round_trips: Vec<u64>,
    sent_at: Instant,
    /// Commands that could not be applied (non-finite voltage).
    pub refused: u64,
}

impl<'n> Exchange<'n> {
    pub fn open(node: &'n Node<ipc::Service>, names: &ServiceNames, scene: &Scene) -> Result<Self, LinkError> {
        let wait = scene.realtime.wait;
        let link = Link::open(node, &names.stretch, &names.command, wait != WaitStrategy::Spin)?;
        let ticks = scene.run.ticks() as usize + 1;
        Ok(Self {
            node,
            link,
            wait,
            round_trips: Vec::with_capacity(ticks),
            sent_at: Instant::now(),
            refused: 0,
        })
    }

    pub fn wait_for_peer(&self, timeout: Duration) -> Result<Received<()>, LinkError> {
        self.link.wait_for_peer(self.node, timeout)
    }

    /// Publish the sample of tick `n`, flagged [`SAMPLE_OUTAGE`] during an
    /// outage and [`SAMPLE_STALE`] when the driver dropped the reading.
    pub fn publish(&mut self, n: u64, t: f64, m: &Measured, outage: bool) -> Result<(), DriveStop> {
        self.sent_at = Instant::now();
        let flags = if outage { SAMPLE_OUTAGE } else { 0 } | if m.stale { SAMPLE_STALE } else { 0 };
        self.link
            .send(StretchMsg::new(n, t, m.lambda1, m.lambda1_dot, flags))
            .map_err(lost)
    }

    /// Tell the controller the run is over.
    pub fn end(&self, n: u64, t: f64) {
        if let Err(e) = self.link.send(StretchMsg::new(n, t, f64::NAN, None, SAMPLE_END)) {
            tracing::warn!("could not tell the controller the run ended: {e}");
        }
    }

    /// Hand every command already waiting to `stale`: none of them can answer
    /// a sample not sent yet (a controller that timed out publishes the safe
    /// voltage under the next sample's number before it has seen it).
    pub fn drain(&mut self, mut stale: impl FnMut(&CommandMsg)) -> Result<(), DriveStop> {
        while let Some(cmd) = self.link.try_recv().map_err(lost)? {
            stale(&cmd);
        }
        Ok(())
    }

    /// Wait until `deadline` for the answer to sample `n`; older answers
    /// that arrive meanwhile are passed to `stale`. `Ok(None)`: no answer in time.
    pub fn answer(
        &mut self,
        n: u64,
        deadline: Instant,
        mut stale: impl FnMut(&CommandMsg),
    ) -> Result<Option<ControlTerms>, DriveStop> {
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match self.link.recv(self.node, self.wait, left).map_err(lost)? {
                Received::Message(cmd) if cmd.seq == n => {
                    self.round_trips.push(self.sent_at.elapsed().as_nanos() as u64);
                    match cmd.terms() {
                        Ok(terms) => return Ok(Some(terms)),
                        Err(e) => {
                            self.refused += 1;
                            if self.refused == 1 {
                                tracing::warn!("refused command for sample {n}: {e}");
                            }
                            return Ok(None);
                        }
                    }
                }
                Received::Message(cmd) => stale(&cmd),
                Received::TimedOut => return Ok(None),
                Received::Interrupted => return Err(DriveStop::Interrupted),
            }
        }
    }
}

fn lost(e: LinkError) -> DriveStop {
    DriveStop::PeerLost(e.to_string())
}
