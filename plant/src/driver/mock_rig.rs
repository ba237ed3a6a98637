//! `mock-rig`: another driver (the model, in practice) seen through the
//! imperfections of a real rig, each one a scene key and off by default:
//! a stretch sensor with Gaussian noise, a resolution, a delay in ticks and
//! dropped readings, and an amplifier with a saturation and a slew-rate limit.
//! The sensor reads λ1 only (a stretch sensor has no rate output). Seeded:
//! the same scene gives the same run.

use super::{Driver, DriverError, ReadStatus, Reading};
use balloon_core::model::State;
use rand::rngs::Xoshiro256PlusPlus;
use rand::{RngExt, SeedableRng};
use rand_distr::{Distribution, Normal};
use std::collections::VecDeque;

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
    pub fn of(scene: &balloon_core::scene::Scene) -> Self {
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

pub struct MockRig<D> {
    inner: D,
    rig: Imperfections,
    tick_seconds: f64,
    safe_volts: f64,
    rng: Xoshiro256PlusPlus,
    noise: Option<Normal<f64>>,
    /// The inner device's last `delay_ticks + 1` readings, oldest first.
    seen: VecDeque<Reading>,
    last_good: Option<Reading>,
    /// The amplifier's output, V.
    output: f64,
}

impl<D: Driver> MockRig<D> {
    /// `tick_seconds`: the loop's tick in seconds (the slew limit's time step).
    pub fn new(inner: D, rig: Imperfections, tick_seconds: f64, safe_volts: f64) -> Self {
        Self {
            inner,
            rig,
            tick_seconds,
            safe_volts,
            rng: Xoshiro256PlusPlus::seed_from_u64(rig.seed),
            // Validated ≥ 0 and finite, so `Normal::new` cannot fail.
            noise: (rig.noise > 0.0).then(|| Normal::new(0.0, rig.noise).expect("finite σ ≥ 0")),
            seen: VecDeque::with_capacity(rig.delay_ticks + 1),
            last_good: None,
            output: safe_volts,
        }
    }

    pub fn inner(&self) -> &D {
        &self.inner
    }

    /// The amplifier: saturation first, then the slew limit over one tick.
    fn amplify(&self, volts: f64) -> f64 {
        let target = self.rig.saturation_volts.map_or(volts, |max| volts.min(max));
        match self.rig.slew_volts_per_second {
            Some(rate) => {
                let step = rate * self.tick_seconds;
                self.output + (target - self.output).clamp(-step, step)
            }
            None => target,
        }
    }
}

impl<D: Driver> Driver for MockRig<D> {
    fn activate(&mut self) -> Result<(), DriverError> {
        self.inner.activate()?;
        self.output = self.safe_volts;
        Ok(())
    }

    fn read(&mut self) -> Result<Reading, DriverError> {
        self.seen.push_back(self.inner.read()?);
        if self.seen.len() > self.rig.delay_ticks + 1 {
            self.seen.pop_front();
        }
        // Before `delay_ticks` have passed the sensor shows the first stretch.
        let seen = self.seen[0];
        let dropped = self.rig.dropout > 0.0 && self.rng.random::<f64>() < self.rig.dropout;
        if let (true, Some(last)) = (dropped, self.last_good) {
            return Ok(Reading {
                status: ReadStatus::Dropped,
                ..last
            });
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
        Ok(reading)
    }

    fn write(&mut self, volts: f64) -> Result<f64, DriverError> {
        let out = self.amplify(volts);
        self.output = self.inner.write(out)?;
        Ok(self.output)
    }

    /// The safe voltage goes on at once, past the slew limit and the
    /// saturation: a real amplifier's disable input switches its output
    /// stage to the discharge path rather than ramping it.
    fn deactivate(&mut self) -> Result<f64, DriverError> {
        self.output = self.inner.deactivate()?;
        Ok(self.output)
    }

    fn truth(&self) -> Option<State> {
        self.inner.truth()
    }

    fn truth_ahead(&self, dt: f64) -> Option<State> {
        self.inner.truth_ahead(dt)
    }
}
