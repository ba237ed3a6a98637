//! The rig's imperfections: a stretch sensor with Gaussian noise, a
//! resolution, a delay in ticks and dropped readings, and an amplifier with a
//! saturation and a slew-rate limit. Each is a scene key (`plant.noise`, …,
//! `plant.seed`) and off by default.
//!
//! One implementation for the two places they run: the plant daemon's
//! `mock-rig` driver puts a [`Rig`] between its loop and the model device;
//! the in-process engine (`balloon simulate`, the studies, the tuner) puts
//! the same [`Rig`] between the model and its controller
//! ([`ClosedLoop`](crate::tick::ClosedLoop)). Both hand it the same readings
//! in the same order, so a study of `plant.noise × plant.seed` gives what a
//! lockstep launch of the mock rig gives, bit for bit.
//!
//! Units are SI, as at the plant's driver boundary. The sensor reads λ1 only
//! (a stretch sensor has no rate output). Seeded: the same scene gives the
//! same run.

use crate::scene::{DriverKind, Scene};
use crate::units::Scales;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::collections::VecDeque;

/// Whether a reading is new.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ReadStatus {
    /// A fresh measurement.
    Fresh,
    /// The sensor delivered nothing this tick: the values are the last good
    /// reading again (a controller should not learn from it).
    Dropped,
}

/// One measurement, in SI units.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reading {
    /// Stretch λ1 (no unit).
    pub stretch: f64,
    /// dλ1/dt in 1/s, when the device measures it.
    pub stretch_rate: Option<f64>,
    /// When the measured stretch was there, s of the balloon's time since
    /// tick 0 (tick n is at `n·tick·t0`; a sensor's delay or a network's
    /// round trip shows as a timestamp older than the tick). The controller
    /// compares the stretch with its reference at this instant.
    pub time: f64,
    pub status: ReadStatus,
}

impl Reading {
    /// When the stretch was there, in t0, read at the tick at `t`: `t` itself,
    /// bit for bit, for a device read at the tick (its time is
    /// `to_seconds(t)` exactly, so the age is 0), earlier for an older
    /// reading (a sensor's delay, a DAQ box's round trip).
    pub fn taken_at(&self, t: f64, scales: &Scales) -> f64 {
        let age = scales.to_seconds(t) - self.time;
        t - age / scales.seconds
    }
}

/// What makes the rig imperfect, in SI units; zero or `None` turns one off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Imperfections {
    /// Standard deviation of the sensor's noise, stretch.
    pub noise: f64,
    /// Sensor resolution, stretch (0: none).
    pub quantisation: f64,
    /// Readings are this many ticks old.
    pub delay_ticks: usize,
    /// Probability that a reading is dropped.
    pub dropout: f64,
    /// Amplifier's largest output, V.
    pub saturation_volts: Option<f64>,
    /// Amplifier's slew-rate limit, V/s.
    pub slew_volts_per_second: Option<f64>,
    pub seed: u64,
}

impl Imperfections {
    /// The rig's settings of a scene.
    pub fn of(scene: &Scene) -> Self {
        let p = &scene.plant;
        Self {
            noise: p.noise,
            quantisation: p.quantisation,
            delay_ticks: p.delay_ticks as usize,
            dropout: p.dropout,
            saturation_volts: p.saturation_kv.map(|kv| kv * 1e3),
            slew_volts_per_second: p.slew_kv_per_s.map(|kv| kv * 1e3),
            seed: p.seed,
        }
    }
}

/// The imperfect sensor and amplifier between a loop and its balloon.
#[derive(Debug, Clone)]
pub struct Rig {
    rig: Imperfections,
    tick_seconds: f64,
    rng: Xoshiro256PlusPlus,
    noise: Option<Normal<f64>>,
    /// The device's last `delay_ticks + 1` readings, oldest first.
    seen: VecDeque<Reading>,
    last_good: Option<Reading>,
    /// The amplifier's output, V.
    output: f64,
}

impl Rig {
    /// `tick_seconds`: the loop's tick in seconds (the slew limit's time
    /// step); the amplifier starts at `safe_volts`.
    pub fn new(rig: Imperfections, tick_seconds: f64, safe_volts: f64) -> Self {
        Self {
            rig,
            tick_seconds,
            rng: Xoshiro256PlusPlus::seed_from_u64(rig.seed),
            // Validated ≥ 0 and finite, so `Normal::new` cannot fail.
            noise: (rig.noise > 0.0).then(|| Normal::new(0.0, rig.noise).expect("finite σ ≥ 0")),
            seen: VecDeque::with_capacity(rig.delay_ticks + 1),
            last_good: None,
            output: safe_volts,
        }
    }

    /// The scene's rig, if its plant is the mock rig.
    pub fn of(scene: &Scene) -> Option<Self> {
        (scene.plant.driver == DriverKind::MockRig).then(|| {
            let scales = Scales::of(scene);
            let safe = scales.to_volts(scene.safety.safe_voltage);
            Self::new(Imperfections::of(scene), scales.to_seconds(scene.run.tick), safe)
        })
    }

    /// What the sensor delivers this tick, the device showing `now`: the
    /// reading `delay_ticks` old (the first one until then), dropped with
    /// the dropout's probability (the last good one again), else with noise
    /// and rounded to the resolution. Draws from the seeded generator in
    /// that order, every tick.
    pub fn sense(&mut self, now: Reading) -> Reading {
        self.seen.push_back(now);
        if self.seen.len() > self.rig.delay_ticks + 1 {
            self.seen.pop_front();
        }
        let seen = self.seen[0];
        let dropped = self.rig.dropout > 0.0 && self.rng.random::<f64>() < self.rig.dropout;
        if let (true, Some(last)) = (dropped, self.last_good) {
            return Reading {
                status: ReadStatus::Dropped,
                ..last
            };
        }
        let mut stretch = seen.stretch;
        if let Some(noise) = &self.noise {
            stretch += noise.sample(&mut self.rng);
        }
        if self.rig.quantisation > 0.0 {
            stretch = (stretch / self.rig.quantisation).round() * self.rig.quantisation;
        }
        let reading = Reading {
            stretch,
            stretch_rate: None,
            time: seen.time,
            status: ReadStatus::Fresh,
        };
        self.last_good = Some(reading);
        reading
    }

    /// What the amplifier puts out for `volts`: saturation first, then the
    /// slew limit over one tick from its last output. [`Rig::settle`] with
    /// what the device took.
    pub fn amplify(&self, volts: f64) -> f64 {
        let target = self.rig.saturation_volts.map_or(volts, |max| volts.min(max));
        match self.rig.slew_volts_per_second {
            Some(rate) => {
                let step = rate * self.tick_seconds;
                self.output + (target - self.output).clamp(-step, step)
            }
            None => target,
        }
    }

    /// The amplifier's output is now `volts` (what the device applies; the
    /// safe voltage after a stop, which switches past the limits).
    pub fn settle(&mut self, volts: f64) {
        self.output = volts;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn perfect() -> Imperfections {
        Imperfections {
            noise: 0.0,
            quantisation: 0.0,
            delay_ticks: 0,
            dropout: 0.0,
            saturation_volts: None,
            slew_volts_per_second: None,
            seed: 1,
        }
    }

    fn at(n: u32) -> Reading {
        Reading {
            stretch: 1.0 + f64::from(n) * 0.01,
            stretch_rate: Some(2.0),
            time: f64::from(n) * 0.5,
            status: ReadStatus::Fresh,
        }
    }

    #[test]
    fn a_perfect_rig_passes_the_stretch_and_time_and_drops_the_rate() {
        let mut rig = Rig::new(perfect(), 0.5, 0.0);
        for n in 0..5 {
            let r = rig.sense(at(n));
            assert_eq!((r.stretch, r.time, r.stretch_rate), (at(n).stretch, at(n).time, None));
        }
        assert_eq!(rig.amplify(1234.5), 1234.5);
    }

    /// The first stretch is held for the delay, then each reading is
    /// `delay_ticks` old, its own time with it.
    #[test]
    fn a_delay_shows_the_reading_of_ticks_ago() {
        let mut rig = Rig::new(
            Imperfections {
                delay_ticks: 3,
                ..perfect()
            },
            0.5,
            0.0,
        );
        let times: Vec<f64> = (0..7).map(|n| rig.sense(at(n)).time).collect();
        assert_eq!(times, [0.0, 0.0, 0.0, 0.0, 0.5, 1.0, 1.5]);
    }

    /// At a resolution of 0.004 every reading is a whole multiple of it
    /// (to rounding), within half of it of the noisy stretch.
    #[test]
    fn quantised_readings_sit_on_the_grid() {
        let q = 0.004;
        let mut rig = Rig::new(
            Imperfections {
                quantisation: q,
                ..perfect()
            },
            0.5,
            0.0,
        );
        for n in 0..50 {
            let s = rig.sense(at(n)).stretch;
            let k = (s / q).round();
            assert!(
                (s - k * q).abs() < 1e-12 && (s - at(n).stretch).abs() <= q / 2.0 + 1e-12,
                "{s}"
            );
        }
    }

    /// A dropped reading repeats the last good one, flagged; about the
    /// dropout's share of 10 000 are (binomial: 0.2 ± 4σ, σ = 0.004).
    #[test]
    fn dropped_readings_repeat_the_last_good_one_at_the_dropouts_rate() {
        let mut rig = Rig::new(
            Imperfections {
                dropout: 0.2,
                ..perfect()
            },
            0.5,
            0.0,
        );
        let mut last_good = None;
        let mut dropped = 0;
        for n in 0..10_000 {
            let r = rig.sense(at(n));
            match r.status {
                ReadStatus::Dropped => {
                    dropped += 1;
                    assert_eq!(Some((r.stretch, r.time)), last_good);
                }
                ReadStatus::Fresh => last_good = Some((r.stretch, r.time)),
            }
        }
        let share = f64::from(dropped) / 10_000.0;
        assert!((share - 0.2).abs() < 0.016, "{share}");
    }

    /// The noise's sample standard deviation over 20 000 readings is σ to
    /// 2 % (its standard error is σ/√(2n) = 0.5 %); the same seed gives the
    /// same readings, another seed others.
    #[test]
    fn noise_has_its_sigma_and_its_seed() {
        let sigma = 1e-3;
        let noisy = |seed| {
            let mut rig = Rig::new(
                Imperfections {
                    noise: sigma,
                    seed,
                    ..perfect()
                },
                0.5,
                0.0,
            );
            (0..20_000)
                .map(|n| rig.sense(at(n)).stretch - at(n).stretch)
                .collect::<Vec<f64>>()
        };
        let e = noisy(7);
        let mean = e.iter().sum::<f64>() / e.len() as f64;
        let sd = (e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (e.len() - 1) as f64).sqrt();
        assert!((sd / sigma - 1.0).abs() < 0.02, "{sd}");
        assert_eq!(e, noisy(7));
        assert_ne!(e, noisy(8));
    }

    /// Saturation clips at its voltage; the slew limit moves the output by
    /// rate·tick at most per tick, from where it was.
    #[test]
    fn the_amplifier_saturates_then_slews() {
        let mut rig = Rig::new(
            Imperfections {
                saturation_volts: Some(5000.0),
                slew_volts_per_second: Some(1000.0),
                ..perfect()
            },
            0.5,
            100.0,
        );
        let mut outputs = Vec::new();
        for _ in 0..12 {
            let out = rig.amplify(9000.0);
            rig.settle(out);
            outputs.push(out);
        }
        assert_eq!(outputs[..3], [600.0, 1100.0, 1600.0]);
        assert_eq!(outputs[11], 5000.0);
        assert_eq!(rig.amplify(0.0), 4500.0);
    }
}
