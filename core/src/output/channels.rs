//! What a run publishes to the robotics tools: the channels of `run.mcap`
//! (`output.mcap`) and of the live Foxglove connection (`balloon launch
//! --foxglove`), one definition for both, so a layout made on a recording
//! works live and the other way round.
//!
//! Every channel is JSON with a JSON schema (MCAP's `json` message and
//! `jsonschema` schema encodings): Foxglove's plot panel then reads fields
//! by name (`/balloon/state.lambda1`), and a reader in any language needs no
//! generated code. Numbers are printed as `trace.csv` prints them (the
//! shortest text that reads back to the same `f64`), so a state message and
//! its trace row are the same numbers.

use crate::model::State;
use crate::tick::Record;
use crate::wire::telemetry::{
    EventMsg, RecordMsg, EVENT_CONTROLLER_RESTART, EVENT_FAULT_END, EVENT_FAULT_START, RECORD_SAFE,
};
use serde::Serialize;
use std::io;

/// MCAP's name for messages that are UTF-8 JSON text.
pub const MESSAGE_ENCODING: &str = "json";
/// MCAP's name for schemas that are JSON Schema documents.
pub const SCHEMA_ENCODING: &str = "jsonschema";

/// A channel: its topic, and its schema's name and text.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Channel {
    pub topic: &'static str,
    pub schema_name: &'static str,
    pub schema: &'static str,
}

/// One message per recorded tick (every `output.decimate`-th, as in
/// `trace.csv`; live, decimated to `output.foxglove_rate`).
pub const STATE: Channel = Channel {
    topic: "/balloon/state",
    schema_name: "balloon.State",
    schema: r#"{
  "title": "balloon.State",
  "description": "One tick of the loop, as trace.csv records it. Times are in units of t0, voltages in units of the scene's voltage scale, stretches dimensionless. The controller's fields are there in closed loop only.",
  "type": "object",
  "properties": {
    "n": {"type": "integer", "description": "tick index"},
    "t": {"type": "number", "description": "time, t0"},
    "lambda1": {"type": "number", "description": "the stretch λ1"},
    "lambda1_dot": {"type": "number", "description": "its rate dλ1/dt"},
    "voltage": {"type": "number", "description": "the voltage applied over the tick"},
    "lambda_d": {"type": "number", "description": "the desired stretch λ1d"},
    "error": {"type": "number", "description": "λ1d − λ1"},
    "phi_pd": {"type": "number", "description": "the applied command's PD term"},
    "phi_ilc": {"type": "number", "description": "the applied command's learned term"},
    "safe": {"type": "boolean", "description": "the safe voltage was applied"}
  },
  "required": ["n", "t", "lambda1", "lambda1_dot", "voltage"]
}"#,
};

/// The stroboscopic samples at `t = k·2π/Ω` (`poincare.csv`).
pub const POINCARE: Channel = Channel {
    topic: "/balloon/poincare",
    schema_name: "balloon.Poincare",
    schema: r#"{
  "title": "balloon.Poincare",
  "description": "The state at the excitation's period k, as poincare.csv records it.",
  "type": "object",
  "properties": {
    "k": {"type": "integer", "description": "period index"},
    "t": {"type": "number", "description": "k·2π/Ω, t0"},
    "lambda1": {"type": "number"},
    "lambda1_dot": {"type": "number"}
  },
  "required": ["k", "t", "lambda1", "lambda1_dot"]
}"#,
};

/// Faults as they start and end, and controller restarts.
pub const FAULTS: Channel = Channel {
    topic: "/balloon/faults",
    schema_name: "balloon.Fault",
    schema: r#"{
  "title": "balloon.Fault",
  "description": "A fault starting or ending, a controller restart, or (live) the run's end. summary.json lists the faults of the whole run.",
  "type": "object",
  "properties": {
    "t": {"type": "number", "description": "when it happened, t0"},
    "event": {"type": "string", "enum": ["fault-start", "fault-end", "controller-restart", "run-end"]},
    "since": {"type": ["number", "null"], "description": "a fault's start, t0"},
    "text": {"type": "string", "description": "what happened, and what the plant did"}
  },
  "required": ["t", "event", "text"]
}"#,
};

/// The run's summary, once, at its end (what summary.json says).
pub const SUMMARY: Channel = Channel {
    topic: "/balloon/summary",
    schema_name: "balloon.Summary",
    schema: r#"{
  "title": "balloon.Summary",
  "description": "summary.json of the run: its figures and the scene as resolved. docs/foxglove.md says which fields balloon launch adds after the recording is closed.",
  "type": "object",
  "properties": {
    "ticks": {"type": "integer"},
    "t_end": {"type": "number"},
    "lambda1_min": {"type": ["number", "null"]},
    "lambda1_max": {"type": ["number", "null"]},
    "steady_max_error": {"type": ["number", "null"]},
    "steady_max_error_pct": {"type": ["number", "null"]},
    "diverged": {"type": "boolean"},
    "error": {"type": ["string", "null"]},
    "exit_code": {"type": "integer"},
    "wall_seconds": {"type": "number"}
  },
  "required": ["ticks", "t_end", "exit_code"]
}"#,
};

/// Every channel, in the order a recording adds them.
pub const CHANNELS: [Channel; 4] = [STATE, POINCARE, FAULTS, SUMMARY];

/// A `/balloon/state` message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StateMessage {
    pub n: u64,
    pub t: f64,
    pub lambda1: f64,
    pub lambda1_dot: f64,
    pub voltage: f64,
    #[serde(flatten, skip_serializing_if = "Option::is_none")]
    pub control: Option<ControlFields>,
}

/// The closed loop's fields of a state message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ControlFields {
    pub lambda_d: f64,
    pub error: f64,
    pub phi_pd: f64,
    pub phi_ilc: f64,
    pub safe: bool,
}

impl StateMessage {
    /// The message of a recorded tick; `tracked`: its `(λ1d, λ1d − λ1)` in
    /// closed loop.
    pub fn of(r: &Record, tracked: Option<(f64, f64)>) -> Self {
        let control = r.control.zip(tracked).map(|(c, (lambda_d, error))| ControlFields {
            lambda_d,
            error,
            phi_pd: c.phi_pd,
            phi_ilc: c.phi_ilc,
            safe: c.safe,
        });
        Self {
            n: r.n,
            t: r.t,
            lambda1: r.state[0],
            lambda1_dot: r.state[1],
            voltage: r.voltage,
            control,
        }
    }

    /// The message of a tick the plant's telemetry carried (NaN λ1d: open loop).
    pub fn of_telemetry(r: &RecordMsg) -> Self {
        let control = (!r.lambda_d.is_nan()).then_some(ControlFields {
            lambda_d: r.lambda_d,
            error: r.error,
            phi_pd: r.phi_pd,
            phi_ilc: r.phi_ilc,
            safe: r.flags & RECORD_SAFE != 0,
        });
        Self {
            n: r.seq,
            t: r.t,
            lambda1: r.lambda1,
            lambda1_dot: r.lambda1_dot,
            voltage: r.voltage,
            control,
        }
    }
}

/// A `/balloon/poincare` message.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct PoincareMessage {
    pub k: u64,
    pub t: f64,
    pub lambda1: f64,
    pub lambda1_dot: f64,
}

impl PoincareMessage {
    pub fn of(k: u64, t: f64, x: &State) -> Self {
        Self {
            k,
            t,
            lambda1: x[0],
            lambda1_dot: x[1],
        }
    }
}

/// A `/balloon/faults` message.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FaultMessage {
    pub t: f64,
    pub event: &'static str,
    pub since: Option<f64>,
    pub text: String,
}

impl FaultMessage {
    /// The message of a telemetry event (the same events, the same words).
    pub fn of_event(e: &EventMsg) -> Self {
        let event = match e.kind {
            EVENT_FAULT_START => "fault-start",
            EVENT_FAULT_END => "fault-end",
            EVENT_CONTROLLER_RESTART => "controller-restart",
            _ => "run-end",
        };
        Self {
            t: e.t,
            event,
            since: (!e.since.is_nan()).then_some(e.since),
            text: e.text().to_string(),
        }
    }
}

/// Each channel's message printed as JSON (every channel's encoding) onto
/// `json`. Concrete, not generic: run.mcap's writer and the live view print
/// with one copy of the code, compiled at the core's optimisation
/// (docs/build-profile.md).
impl StateMessage {
    /// Printed as JSON onto `json`.
    pub fn print(&self, json: &mut Vec<u8>) -> io::Result<()> {
        print(json, self)
    }
}

impl PoincareMessage {
    /// Printed as JSON onto `json` (see [`StateMessage::print`]).
    pub fn print(&self, json: &mut Vec<u8>) -> io::Result<()> {
        print(json, self)
    }
}

impl FaultMessage {
    /// Printed as JSON onto `json` (see [`StateMessage::print`]).
    pub fn print(&self, json: &mut Vec<u8>) -> io::Result<()> {
        print(json, self)
    }
}

fn print(json: &mut Vec<u8>, message: &impl Serialize) -> io::Result<()> {
    serde_json::to_writer(&mut *json, message).map_err(io::Error::other)
}

/// What a message's MCAP log time is, in nanoseconds.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LogClock {
    /// The balloon's physical time since the run's start, `t·t0` (in
    /// process and lockstep: the numbers are the same on every run).
    Physical { t0_seconds: f64 },
    /// Realtime: the wall clock (UNIX time) of the instant the schedule
    /// gives `t`, the run's start plus `t·t0·time_scale`. A tick that
    /// started late (telemetry's lateness) started after its log time.
    Wall { start_unix_ns: u64, ns_per_t0: f64 },
}

impl LogClock {
    /// The log time of time `t` of the run.
    pub fn at(&self, t: f64) -> u64 {
        match *self {
            LogClock::Physical { t0_seconds } => seconds_ns(t * t0_seconds),
            LogClock::Wall {
                start_unix_ns,
                ns_per_t0,
            } => start_unix_ns + (t * ns_per_t0).round() as u64,
        }
    }
}

fn seconds_ns(s: f64) -> u64 {
    // Times are ≥ 0 and finite here; `as` saturates if one were not.
    (s * 1e9).round() as u64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::control::ControlTerms;
    use crate::tick::Served;

    #[test]
    fn schemas_are_json_and_name_the_fields_the_messages_have() {
        for c in CHANNELS {
            let schema: serde_json::Value = serde_json::from_str(c.schema).unwrap();
            assert_eq!(schema["title"], c.schema_name);
            assert_eq!(schema["type"], "object");
        }
        let record = Record {
            n: 7,
            t: 0.07,
            state: State::new(1.25, -0.5),
            state_t: 0.07,
            voltage: 0.3,
            control: Some(ControlTerms {
                voltage: 0.3,
                lambda_d: 1.3,
                error: 0.05,
                phi_pd: 0.1,
                phi_ilc: 0.2,
                safe: false,
            }),
            served: Served::Fresh,
        };
        let message = serde_json::to_value(StateMessage::of(&record, Some((1.3, 0.05)))).unwrap();
        let schema: serde_json::Value = serde_json::from_str(STATE.schema).unwrap();
        let fields: Vec<&String> = schema["properties"].as_object().unwrap().keys().collect();
        let sent: Vec<&String> = message.as_object().unwrap().keys().collect();
        assert_eq!(sent.len(), fields.len());
        assert!(sent.iter().all(|k| fields.contains(k)), "{sent:?} against {fields:?}");
        assert_eq!(message["lambda1"], 1.25);
        assert_eq!(message["safe"], false);
        // Open loop: only the required fields.
        let open = serde_json::to_value(StateMessage::of(&record, None)).unwrap();
        let required = schema["required"].as_array().unwrap();
        assert_eq!(open.as_object().unwrap().len(), required.len());
    }

    #[test]
    fn log_times_are_physical_nanoseconds_or_the_schedules_wall_instants() {
        let physical = LogClock::Physical { t0_seconds: 1.0e-3 };
        // t = 2.5 t0 of 1 ms: 2.5 ms.
        assert_eq!(physical.at(2.5), 2_500_000);
        // t0 of 1 ms slowed 10×: t = 2.25 is 22.5 ms after the start.
        let wall = LogClock::Wall {
            start_unix_ns: 1_000_000_000,
            ns_per_t0: 1.0e7,
        };
        assert_eq!(wall.at(2.25), 1_022_500_000);
    }
}
