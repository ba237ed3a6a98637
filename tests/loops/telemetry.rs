//! The plant's telemetry read by a real subscriber during a real launch:
//! the records are the trace's rows, the last status is summary.json's, and
//! a monitored lockstep trace is byte for byte the unmonitored one.

use crate::common;

use balloon::ipc::telemetry::TelemetryReader;
use balloon::wire::telemetry::{StatusMsg, TelemetryMsg, EVENT_RUN_END};
use balloon::wire::ServiceNames;
use common::bins::{instance, run, spawn_launch, summary, Csv};
use common::scratch;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};

/// Everything one reader got of a run, until its last message.
struct Read {
    messages: Vec<TelemetryMsg>,
}

/// Attach to `instance`'s telemetry (waiting for the loop to start) and
/// read until the run's last message.
fn read_all(instance: &str) -> Read {
    let node = balloon::ipc::node(&format!("{instance}-reader")).unwrap();
    let name = ServiceNames::new(instance).telemetry;
    let started = Instant::now();
    let reader = TelemetryReader::open_waiting(&node, &name, Duration::from_secs(60)).unwrap();
    let mut messages = Vec::new();
    loop {
        match reader.try_recv().unwrap() {
            Some(m) => {
                let ended = m.ended();
                messages.push(m);
                if ended {
                    return Read { messages };
                }
            }
            None => {
                assert!(started.elapsed() < Duration::from_secs(120), "no end of the run");
                std::thread::sleep(Duration::from_micros(200));
            }
        }
    }
}

impl Read {
    fn last_status(&self) -> &StatusMsg {
        &self.messages.last().unwrap().status
    }
}

#[test]
fn a_read_lockstep_run_sends_the_trace_and_the_summary_and_is_undisturbed() {
    let _file = common::file_turn(module_path!());
    let instance = instance("telemetry-lockstep");
    let dir = scratch("telemetry-lockstep");
    let scene = "config/fig4-ilc-g5.toml";
    let mut launch = spawn_launch(&instance, &dir, &["--scene", scene, "--mode", "lockstep"]);
    let read = read_all(&instance);
    assert!(launch.wait().unwrap().success());

    // Every record received is the trace's row for its tick, exactly.
    let trace = Csv::read(&dir.join("trace.csv"));
    let columns = [
        "t",
        "lambda1",
        "lambda1_dot",
        "voltage",
        "lambda_d",
        "error",
        "phi_pd",
        "phi_ilc",
    ];
    let rows: Vec<Vec<f64>> = columns.iter().map(|c| trace.column(c)).collect();
    let mut received = BTreeMap::new();
    for m in &read.messages {
        for r in m.records() {
            let sent = [
                r.t,
                r.lambda1,
                r.lambda1_dot,
                r.voltage,
                r.lambda_d,
                r.error,
                r.phi_pd,
                r.phi_ilc,
            ];
            let n = r.seq as usize;
            for (c, v) in columns.iter().zip(sent) {
                let i = columns.iter().position(|x| x == c).unwrap();
                assert_eq!(v, rows[i][n], "tick {n}: {c}");
            }
            received.insert(r.seq, ());
        }
    }
    // Every tick is accounted for: received, dropped by the plant (its
    // telemetry thread fell behind: it yields to the loop) or in a message
    // this reader lost; the gaps between records received in messages in
    // sequence are the drops counted meanwhile.
    let ticks = rows[0].len();
    let status = read.last_status();
    let mut batches_lost = 0;
    let mut gaps = 0;
    for pair in read.messages.windows(2) {
        let (a, b) = (&pair[0], &pair[1]);
        batches_lost += b.batch - a.batch - 1;
        if b.batch == a.batch + 1 {
            let dropped = b.status.records_dropped - a.status.records_dropped;
            let seqs: Vec<u64> = a
                .records()
                .last()
                .into_iter()
                .chain(b.records())
                .map(|r| r.seq)
                .collect();
            let skipped: u64 = seqs.windows(2).map(|w| w[1] - w[0] - 1).sum();
            assert!(
                skipped <= dropped,
                "batch {}: {skipped} ticks skipped, {dropped} dropped",
                b.batch
            );
            gaps += skipped;
        }
    }
    let received = received.len() as u64;
    if batches_lost == 0 && read.messages[0].batch == 0 {
        assert_eq!(received + status.records_dropped, ticks as u64);
        assert_eq!(gaps, status.records_dropped);
    } else {
        assert!(received + status.records_dropped <= ticks as u64);
    }
    eprintln!(
        "received {received} of {ticks} ticks, {} dropped by the plant, {batches_lost} messages lost",
        status.records_dropped
    );

    // The last status says what summary.json says.
    let s = summary(&dir);
    assert_eq!(status.ticks as usize, ticks);
    let served = &s["served"];
    assert_eq!(
        [status.fresh, status.late, status.planned, status.held, status.safe],
        ["fresh", "late", "planned", "held", "safe"].map(|k| served[k].as_u64().unwrap())
    );
    let periods: Vec<f64> = s["period_max_error"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(periods.len(), 20);
    assert_eq!(status.periods().map(|(_, e)| e).collect::<Vec<_>>(), periods);
    assert_eq!(
        status.round_trip_ns.p99,
        s["ipc"]["round_trip_ns"]["p99"].as_u64().unwrap()
    );
    assert_eq!((status.faults, status.restarts, status.dropped_readings), (0, 0, 0));
    assert!(
        status.scene().starts_with("ILC-PD Kp=2 Kd=8 · G=5 · lockstep"),
        "{}",
        status.scene()
    );
    let end = read.messages.last().unwrap().events().last().copied().unwrap();
    assert_eq!((end.kind, end.text()), (EVENT_RUN_END, "the run is complete (exit 0)"));

    // Read or not, the lockstep trace is simulate's, byte for byte.
    let single = scratch("telemetry-lockstep-simulate");
    let sim = run(
        "balloon",
        &["simulate", "--scene", scene, "--out", single.to_str().unwrap()],
    );
    assert!(sim.status.success());
    assert!(
        std::fs::read(dir.join("trace.csv")).unwrap() == std::fs::read(single.join("trace.csv")).unwrap(),
        "the read lockstep trace differs from simulate's"
    );
    common::bins::assert_nothing_left(&instance);
}

#[test]
fn readers_past_the_eight_slots_are_refused_as_such() {
    let _file = common::file_turn(module_path!());
    use balloon::ipc::telemetry::{AttachError, TelemetryPublisher};
    use balloon::ipc::LinkError;
    use balloon::wire::telemetry::TELEMETRY_READERS;
    let instance = instance("slots");
    let name = ServiceNames::new(&instance).telemetry;
    let plant = balloon::ipc::node(&format!("{instance}-plant")).unwrap();
    let _publisher = TelemetryPublisher::open(&plant, &name).unwrap();
    let nodes: Vec<_> = (0..=TELEMETRY_READERS)
        .map(|i| balloon::ipc::node(&format!("{instance}-reader-{i}")).unwrap())
        .collect();
    let attached: Vec<_> = nodes[..TELEMETRY_READERS]
        .iter()
        .map(|n| TelemetryReader::open(n, &name).unwrap())
        .collect();
    match TelemetryReader::open(&nodes[TELEMETRY_READERS], &name) {
        Err(AttachError::Link(e @ LinkError::SlotsTaken { slots: 8, .. })) => {
            let message = e.to_string();
            assert!(
                message.contains("all 8 reader slots of") && message.contains(&name),
                "{message}"
            );
        }
        Err(e) => panic!("refused otherwise: {e}"),
        Ok(_) => panic!("a ninth reader attached"),
    }
    // One detaches: its slot is free again.
    drop(attached);
    TelemetryReader::open(&nodes[TELEMETRY_READERS], &name).unwrap();
}
