//! A headless telemetry reader: attaches to `<instance>/telemetry` (waiting
//! for the loop to start), reads every message until the run's last one,
//! and prints what it got as one JSON line. `benches/telemetry.sh` runs 0, 1
//! or 8 of them against a launch; it is also the smallest example of a
//! reader (docs/wire.md, "Telemetry").
//!
//! Usage: `telemetry_reader INSTANCE`

use balloon::ipc::telemetry::TelemetryReader;
use balloon::wire::ServiceNames;
use std::process::ExitCode;
use std::time::{Duration, Instant};

fn main() -> ExitCode {
    let Some(instance) = std::env::args().nth(1) else {
        eprintln!("usage: telemetry_reader INSTANCE");
        return ExitCode::from(2);
    };
    match read(&instance) {
        Ok(line) => {
            println!("{line}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("telemetry_reader: {e}");
            ExitCode::FAILURE
        }
    }
}

fn read(instance: &str) -> Result<String, Box<dyn std::error::Error>> {
    let node = balloon::ipc::node(&format!("{}-reader-{}", instance.replace('/', "-"), std::process::id()))?;
    let name = ServiceNames::new(instance).telemetry;
    let started = Instant::now();
    let reader = TelemetryReader::open_waiting(&node, &name, Duration::from_secs(60))?;
    let (mut messages, mut records, mut gaps, mut last_batch) = (0u64, 0u64, 0u64, None::<u64>);
    loop {
        let Some(m) = reader.try_recv()? else {
            if !reader.plant_attached() && started.elapsed() > Duration::from_secs(1) {
                return Err("the plant is gone without ending its run".into());
            }
            std::thread::sleep(Duration::from_millis(1));
            continue;
        };
        messages += 1;
        records += u64::from(m.records_len);
        if let Some(b) = last_batch {
            gaps += m.batch.saturating_sub(b + 1);
        }
        last_batch = Some(m.batch);
        if m.ended() {
            let s = &m.status;
            return Ok(format!(
                "{{\"messages\":{messages},\"records\":{records},\"batches_lost\":{gaps},\"ticks\":{},\"records_dropped\":{}}}",
                s.ticks, s.records_dropped
            ));
        }
    }
}
