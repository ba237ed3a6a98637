//! The plant's last line of defence: every command is clamped to
//! `[0, v_max]`, a tick without a usable command gets what the last one
//! planned for it (or that command held, beyond its plan), and
//! after `safety.command_timeout` (in ticks) of such ticks in a row the safe voltage is
//! applied until a controller answers again. Each outage is logged once when
//! it starts and once when it ends, and recorded as a [`Fault`].

use crate::cycle::TickCommand;
use balloon_core::control::{Clamp, ControlTerms};
use balloon_core::output::Fault;
use balloon_core::scene::Scene;
use balloon_core::tick::Served;
use balloon_core::wire::CommandMsg;

/// A single tick without a command is a late command (counted by the
/// realtime figures), not yet an outage to log and record.
const MIN_OUTAGE_TICKS: u64 = 2;

/// Outages listed one by one in `summary.json`; later ones are only
/// counted, so a day of scheduler stalls at 8 kHz (about 25 a second here)
/// does not grow the plant's memory.
pub const LISTED_FAULTS: usize = 1000;

pub struct Watchdog {
    timeout_ticks: u64,
    safe_voltage: f64,
    clamp: Clamp,
    held: Option<ControlTerms>,
    /// Consecutive ticks without a usable command.
    silent_ticks: u64,
    /// When the current outage began, and whether the safe voltage is on.
    outage: Option<(f64, bool)>,
    clamped: u64,
    faults: Vec<Fault>,
    /// Outages past [`LISTED_FAULTS`], counted only.
    unlisted: u64,
}

impl Watchdog {
    pub fn new(scene: &Scene) -> Self {
        Self {
            timeout_ticks: scene.command_timeout_ticks(),
            safe_voltage: scene.safety.safe_voltage,
            clamp: Clamp {
                v_max: scene.control.v_max,
            },
            held: None,
            silent_ticks: 0,
            outage: None,
            clamped: 0,
            faults: Vec::new(),
            unlisted: 0,
        }
    }

    /// Whether the plant is in an outage (no usable command lately).
    pub fn in_outage(&self) -> bool {
        self.outage.is_some()
    }

    /// Whether the safe voltage is on: the samples then are flagged, and the
    /// controller learns nothing from them or the transient after.
    pub fn safe_applied(&self) -> bool {
        self.outage.is_some_and(|(_, safe)| safe)
    }

    /// A usable command arrived for the tick at `t`: clamp it, close any outage.
    pub fn fresh(&mut self, t: f64, mut terms: ControlTerms) -> ControlTerms {
        let clamped = self.clamp.apply(terms.voltage);
        if clamped != terms.voltage {
            self.clamped += 1;
            if self.clamped == 1 {
                tracing::warn!(
                    t,
                    voltage = terms.voltage,
                    applied = clamped,
                    "command out of [0, v_max]: clamped (logged once)"
                );
            }
            terms.voltage = clamped;
        }
        if let Some((start, safe_applied)) = self.outage.take().filter(|_| self.silent_ticks >= MIN_OUTAGE_TICKS) {
            tracing::warn!(t, "controller answering again after {} silent ticks", self.silent_ticks);
            let action = if safe_applied {
                format!(
                    "applied the last command's plan (held it beyond) for {} ticks, then the safe voltage {} until the controller answered",
                    self.timeout_ticks - 1,
                    self.safe_voltage
                )
            } else {
                "applied the last command's plan (held it beyond) until the controller answered".to_string()
            };
            self.record(Fault {
                kind: "controller-silent".into(),
                start_t: Some(start),
                end_t: Some(t),
                action,
            });
        }
        self.silent_ticks = 0;
        self.held = Some(terms);
        terms
    }

    /// No usable command for tick `n` at `t`: what `last`, the command
    /// applied last, planned for it (clamped), else that command held, or
    /// after the timeout the safe voltage.
    pub fn silent(&mut self, n: u64, t: f64, last: Option<&CommandMsg>) -> TickCommand {
        let (held_seq, planned) = (last.map(|c| c.seq), last.and_then(|c| c.planned(n)));
        self.silent_ticks += 1;
        let silent_ticks = self.silent_ticks;
        let outage = self.outage.get_or_insert((t, false));
        if silent_ticks == MIN_OUTAGE_TICKS {
            tracing::warn!(
                t = outage.0,
                "no command from the controller: applying the last one's plan"
            );
        }
        match self.held {
            Some(held) if self.silent_ticks < self.timeout_ticks => match planned {
                Some(v) => TickCommand {
                    terms: ControlTerms {
                        voltage: self.clamp.apply(v),
                        ..held
                    },
                    served: Served::Planned,
                    seq: held_seq,
                },
                None => TickCommand {
                    terms: held,
                    served: Served::Held,
                    seq: held_seq,
                },
            },
            _ => {
                if !outage.1 {
                    outage.1 = true;
                    tracing::warn!(
                        t,
                        voltage = self.safe_voltage,
                        "controller silent for {} ticks: safe voltage applied",
                        self.silent_ticks
                    );
                }
                TickCommand {
                    terms: ControlTerms::safe(self.safe_voltage),
                    served: Served::Safe,
                    seq: None,
                }
            }
        }
    }

    fn record(&mut self, fault: Fault) {
        if self.faults.len() < LISTED_FAULTS {
            self.faults.push(fault);
        } else {
            self.unlisted += 1;
        }
    }

    /// Close the books at the end of the run (an outage still open is
    /// recorded): the outages listed, and how many more there were.
    pub fn finish(&mut self) -> (Vec<Fault>, u64) {
        if let Some((start, safe_applied)) = self.outage.take().filter(|_| self.silent_ticks >= MIN_OUTAGE_TICKS) {
            let action = if safe_applied {
                "safe voltage applied until the end of the run"
            } else {
                "applied the last command's plan (held it beyond) until the end of the run"
            };
            self.record(Fault {
                kind: "controller-silent".into(),
                start_t: Some(start),
                end_t: None,
                action: action.into(),
            });
        }
        (std::mem::take(&mut self.faults), self.unlisted)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn outages_past_the_listed_ones_are_counted_not_kept() {
        let mut w = Watchdog::new(&Scene::builtin(&[]).unwrap());
        let command = ControlTerms {
            voltage: 0.1,
            safe: false,
            ..ControlTerms::safe(0.0)
        };
        let extra = 5;
        let last = CommandMsg::from_terms(0, 0.0, &command).with_plan(&[0.2]);
        for k in 0..(LISTED_FAULTS + extra) {
            let t = 10.0 * k as f64;
            w.fresh(t, command);
            w.silent(1, t + 1.0, Some(&last));
            w.silent(2, t + 2.0, Some(&last));
        }
        w.fresh(1e9, command);
        let (listed, unlisted) = w.finish();
        assert_eq!((listed.len(), unlisted), (LISTED_FAULTS, extra as u64));
        assert_eq!((listed[0].start_t, listed[0].end_t), (Some(1.0), Some(10.0)));
    }
}
