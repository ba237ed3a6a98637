//! A box's own clock (`[plant.modbus.clock]`): a counter the device keeps
//! and serves beside the sensor (LabJack's `CORE_TIMER`, 32 bits at 40 MHz),
//! mapped to the loop's clock from the two-way exchange, as NTP and PTP map
//! a server's clock.
//!
//! Without it a reading is stamped with the middle of its request's round
//! trip: right on average only if the way out and the way back take as long,
//! and off by half the difference of the two legs reading by reading (tens
//! of µs on loopback, where a thread's wake-up is one leg; more on a
//! network). With it, the counter says where between two readings each was
//! taken, exactly, and the exchange only has to say once where the counter
//! stands against the loop's clock.
//!
//! The estimate: each exchange gives a point (the counter, unwrapped to
//! seconds; on the loop's clock, when the exchange says the box took it:
//! the middle of its round trip on a network) whose error is at most half
//! its round trip. NTP's lesson is that the fastest exchanges
//! are the truest, so of every [`BLOCK`] exchanges only the fastest is kept,
//! and a line — offset and drift, the box's crystal against the host's —
//! is fitted by least squares through the last [`BLOCKS`] of those. Until
//! two blocks are in, the best point so far is used with no drift. The
//! counter's wrap (every 107 s at 40 MHz) is undone by taking each count's
//! difference from the last modulo 2³², so any wrap between two readings
//! less than a wrap apart is handled.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

/// Exchanges of which the fastest makes one point of the fit.
pub const BLOCK: usize = 16;

/// Points the fit is made through: with a reading a tick at 823 Hz, the
/// last 1.2 s.
pub const BLOCKS: usize = 64;

/// One exchange: the box's time (s) against the loop's (s since `epoch`),
/// and the round trip it came from (s).
#[derive(Debug, Clone, Copy, PartialEq)]
struct Point {
    boxed: f64,
    host: f64,
    round_trip: f64,
}

/// The box's counter, mapped onto the loop's clock.
#[derive(Debug, Clone)]
pub struct BoxClock {
    hz: f64,
    epoch: Option<Instant>,
    /// The last count and the counts before it, unwrapped.
    last: Option<(u32, u64)>,
    /// The fastest exchange of the block being filled, and how many it has.
    block: (Option<Point>, usize),
    points: VecDeque<Point>,
    /// `host = offset + rate·(boxed − pivot)`, refitted with each block.
    fit: Option<(f64, f64, f64)>,
}

impl BoxClock {
    /// A counter counting `hz` a second.
    pub fn new(hz: f64) -> Self {
        Self {
            hz,
            epoch: None,
            last: None,
            block: (None, 0),
            points: VecDeque::with_capacity(BLOCKS),
            fit: None,
        }
    }

    /// Take an exchange: the count the box served, when the exchange alone
    /// says the box took it (on a network, the middle of the round trip) and
    /// the round trip, the measure of that estimate's error. Returns when
    /// the box took it, on the loop's clock.
    pub fn stamp(&mut self, count: u32, estimate: Instant, round_trip: Duration) -> Instant {
        let epoch = *self.epoch.get_or_insert(estimate);
        let total = match self.last {
            Some((prev, total)) => total + u64::from(count.wrapping_sub(prev)),
            None => u64::from(count),
        };
        self.last = Some((count, total));
        let boxed = total as f64 / self.hz;
        let round_trip = round_trip.as_secs_f64();
        let host = estimate.saturating_duration_since(epoch).as_secs_f64();
        self.take(Point {
            boxed,
            host,
            round_trip,
        });
        let at = self.host_at(boxed);
        if at >= 0.0 {
            epoch + Duration::from_secs_f64(at)
        } else {
            epoch.checked_sub(Duration::from_secs_f64(-at)).unwrap_or(epoch)
        }
    }

    fn take(&mut self, p: Point) {
        let (best, n) = &mut self.block;
        if best.is_none_or(|b| p.round_trip < b.round_trip) {
            *best = Some(p);
        }
        *n += 1;
        if *n < BLOCK {
            return;
        }
        if let Some(b) = best.take() {
            if self.points.len() == BLOCKS {
                self.points.pop_front();
            }
            self.points.push_back(b);
        }
        *n = 0;
        self.fit = fit(&self.points);
    }

    /// How many parts per million the box's counter runs fast against the
    /// loop's clock, once fitted.
    pub fn drift_ppm(&self) -> Option<f64> {
        self.fit.map(|(_, rate, _)| (1.0 / rate - 1.0) * 1e6)
    }

    /// The loop's time (s since the epoch) of the box's time `boxed`.
    fn host_at(&self, boxed: f64) -> f64 {
        match (self.fit, self.block.0, self.points.back()) {
            (Some((offset, rate, pivot)), _, _) => offset + rate * (boxed - pivot),
            // No fit yet: the fastest exchange so far, no drift.
            (None, Some(b), last) => {
                let p = last.filter(|l| l.round_trip < b.round_trip).unwrap_or(&b);
                p.host + (boxed - p.boxed)
            }
            (None, None, Some(p)) => p.host + (boxed - p.boxed),
            (None, None, None) => 0.0,
        }
    }
}

/// Least squares `host = offset + rate·(boxed − pivot)` through `points`
/// (the pivot their mean box time, so the two are fitted independently);
/// `None` for fewer than two or all at one box time.
fn fit(points: &VecDeque<Point>) -> Option<(f64, f64, f64)> {
    if points.len() < 2 {
        return None;
    }
    let n = points.len() as f64;
    let pivot = points.iter().map(|p| p.boxed).sum::<f64>() / n;
    let mean = points.iter().map(|p| p.host).sum::<f64>() / n;
    let (mut sxy, mut sxx) = (0.0, 0.0);
    for p in points {
        let x = p.boxed - pivot;
        sxy += x * (p.host - mean);
        sxx += x * x;
    }
    (sxx > 0.0).then(|| (mean, sxy / sxx, pivot))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A box whose crystal runs `ppm` fast, whose counter starts near its
    /// wrap, read every `tick` over a link whose way out takes `out` and
    /// way back `back` (seconds, per exchange): the stamps against the
    /// instants the box really read.
    /// Also the drift the clock fitted.
    fn errors(ppm: f64, tick: f64, legs: impl Fn(usize) -> (f64, f64), n: usize) -> (Vec<f64>, Option<f64>) {
        let hz = 40e6;
        let start = Instant::now();
        let mut clock = BoxClock::new(hz);
        let first_count = u32::MAX as f64 - 0.5 * hz; // wraps half a second in
        let errors = (0..n)
            .map(|k| {
                let (out, back) = legs(k);
                let sent = k as f64 * tick;
                let read = sent + out;
                let count = (first_count + read * hz * (1.0 + ppm * 1e-6)).rem_euclid(4_294_967_296.0) as u32;
                let at = |s: f64| start + Duration::from_secs_f64(s);
                let stamp = clock.stamp(
                    count,
                    at(sent + (out + back) / 2.0),
                    Duration::from_secs_f64(out + back),
                );
                stamp.duration_since(start).as_secs_f64() - read
            })
            .collect();
        (errors, clock.drift_ppm())
    }

    #[test]
    fn a_symmetric_link_stamps_to_the_counters_resolution_through_a_wrap_and_drift() {
        // 100 µs each way, 50 ppm fast, 2 s at 823 Hz: through the wrap.
        let (e, drift) = errors(50.0, 1.0 / 823.0, |_| (100e-6, 100e-6), 1646);
        let worst = e[BLOCK * 2..].iter().fold(0.0f64, |w, x| w.max(x.abs()));
        // The counter's tick is 25 ns; the fit's arithmetic adds little.
        assert!(worst < 1e-7, "worst {worst} s");
        let drift = drift.unwrap();
        assert!((drift - 50.0).abs() < 0.1, "fitted {drift} ppm");
    }

    #[test]
    fn the_fastest_exchanges_set_the_map_and_slow_ones_do_not_move_it() {
        // The way back takes 20 µs more than the way out in the fastest
        // exchanges and up to 1 ms more in the others (a thread that wakes
        // late): a stamp from the middle of each round trip is off by half
        // of each exchange's difference; the clock's, by half the fastest's.
        let legs = |k: usize| {
            let slow = ((k * 7919) % 13) as f64 * 80e-6;
            (50e-6, 70e-6 + slow)
        };
        let (e, _) = errors(20.0, 1.0 / 823.0, legs, 1646);
        let worst = e[BLOCK * 2..].iter().fold(0.0f64, |w, x| w.max(x.abs()));
        assert!(
            (worst - 10e-6).abs() < 1e-6,
            "worst {worst} s, half the fastest asymmetry is 10 µs"
        );
        // The midpoint's own worst, for comparison: half of 1 ms + 20 µs.
        let midpoint_worst = (0..1646)
            .map(|k| {
                let (out, back) = legs(k);
                ((out + back) / 2.0 - out).abs()
            })
            .fold(0.0f64, f64::max);
        assert!(midpoint_worst > 0.4e-3, "{midpoint_worst}");
    }
}
