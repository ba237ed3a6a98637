//! When the plant's next sample will come, for the paced wait: in realtime
//! the samples are one tick period apart from the plant's tick 0, so the
//! controller can sleep until shortly before the next one and be polling
//! when it lands.
//!
//! The plant's tick 0 is learned as the earliest `arrival − seq·period` seen:
//! a sample can come later than its tick (a late plant, a late wake-up) but
//! never before it, so the minimum converges on the schedule and a late
//! sample never moves it. Record 0 is left out: the plant starts its clock
//! when sample 0 is answered, so sample 0 is not on the schedule.

use std::time::{Duration, Instant};

/// A forward jump of the sequence larger than this starts a new schedule.
const MAX_JUMP: u64 = 1000;

#[derive(Debug, Clone)]
pub struct Arrivals {
    period: Duration,
    /// The plant's tick 0 as seen from here (plus the link's latency).
    origin: Option<Instant>,
    last_seq: Option<u64>,
}

impl Arrivals {
    pub fn new(period: Duration) -> Self {
        Self {
            period,
            origin: None,
            last_seq: None,
        }
    }

    /// Sample `seq` arrived at `at`. A sequence that starts again (a new
    /// plant) forgets the old schedule.
    pub fn saw(&mut self, seq: u64, at: Instant) {
        // A sequence that starts again, or jumps further than any catching
        // up does: not the schedule learned so far.
        if self.last_seq.is_some_and(|last| seq <= last || seq - last > MAX_JUMP) {
            self.origin = None;
        }
        self.last_seq = Some(seq);
        if seq == 0 {
            return;
        }
        let Some(origin) = self.after(seq).and_then(|d| at.checked_sub(d)) else {
            self.origin = None;
            return;
        };
        self.origin = Some(self.origin.map_or(origin, |o| o.min(origin)));
    }

    /// When the sample after the last one seen is due, if known.
    pub fn next_due(&self) -> Option<Instant> {
        let next = self.last_seq?.checked_add(1)?;
        self.origin?.checked_add(self.after(next)?)
    }

    /// `seq` periods, if that is a time.
    fn after(&self, seq: u64) -> Option<Duration> {
        Duration::try_from_secs_f64(self.period.as_secs_f64() * seq as f64).ok()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: Duration = Duration::from_millis(1);
    const US: Duration = Duration::from_micros(1);

    #[test]
    fn the_schedule_is_the_earliest_arrival_and_a_late_sample_does_not_move_it() {
        let t0 = Instant::now();
        let mut a = Arrivals::new(MS);
        assert_eq!(a.next_due(), None);
        // Sample 0 is answered before the plant's clock starts: off schedule.
        a.saw(0, t0);
        assert_eq!(a.next_due(), None);
        a.saw(1, t0 + MS + 3 * US);
        assert_eq!(a.next_due(), Some(t0 + 2 * MS + 3 * US));
        // Sample 2 came 400 µs late: sample 3 is still due on schedule.
        a.saw(2, t0 + 2 * MS + 400 * US);
        assert_eq!(a.next_due(), Some(t0 + 3 * MS + 3 * US));
        // An earlier arrival refines the schedule.
        a.saw(3, t0 + 3 * MS + US);
        assert_eq!(a.next_due(), Some(t0 + 4 * MS + US));
        // A plant that starts again from 0, later: a new schedule.
        let t1 = t0 + 50 * MS;
        a.saw(0, t1);
        assert_eq!(a.next_due(), None);
        a.saw(1, t1 + MS);
        assert_eq!(a.next_due(), Some(t1 + 2 * MS));
        // A sequence number from nowhere starts a schedule of its own; none
        // of it overflows (the last one has no next).
        a.saw(1 << 50, t1 + 2 * MS);
        let due = a.next_due().unwrap();
        // (2^50 periods in f64 seconds: rounded to some 30 µs.)
        assert!(due.max(t1 + 3 * MS) - due.min(t1 + 3 * MS) < 100 * US, "{due:?}");
        a.saw(u64::MAX, t1 + 3 * MS);
        assert_eq!(a.next_due(), None);
    }
}
