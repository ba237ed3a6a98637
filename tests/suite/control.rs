//! Closed loop: the Table 1 scenes' steady errors, the gain of learning, the
//! clamp, and the estimated derivative's convergence to the measured one.
//!
//! The expected values are this implementation's, converged in the tick: the
//! tolerances are about three times the change when the tick halves from 0.01
//! to 0.005 (docs/reproduction.md). Where they differ from the paper, the
//! page says why.

use crate::common::{scene, Keep};
use balloon::control::metrics::PeriodErrors;
use balloon::control::{ControlTerms, Reference};
use balloon::job::observe;
use balloon::model::State;
use balloon::scene::Scene;
use balloon::tick::{ClosedLoop, Observer, Record};
use balloon::units::Scales;

/// The steady max error in % of A for a scene.
fn steady_pct(s: &Scene) -> f64 {
    let mut errors = PeriodErrors::new(s.load.period(), s.whole_periods());
    let report = observe(s, &mut errors).unwrap();
    assert!(report.outcome.error.is_none(), "{:?}", report.outcome.error);
    let [first, last] = s.steady_periods();
    100.0 * errors.steady_max(first, last).unwrap() / s.control.amplitude
}

#[test]
fn table1_pd_steady_errors() {
    for (file, expected, tolerance) in [
        ("fig3-pd-g3.toml", 10.5410, 0.002),
        ("fig3-pd-g5.toml", 45.4552, 0.003),
        ("fig3-pd-g7.toml", 21.4197, 0.001),
    ] {
        let pct = steady_pct(&scene(file, &[]));
        eprintln!("{file}: {pct:.5} % of A");
        assert!((pct - expected).abs() < tolerance, "{file}: {pct} % vs {expected} %");
    }
}

#[test]
fn table1_ilc_pd_steady_errors() {
    for (file, expected, tolerance) in [
        ("fig4-ilc-g3.toml", 8.0936, 0.002),
        ("fig4-ilc-g5.toml", 0.011493, 0.0005),
        ("fig4-ilc-g7.toml", 0.0005761, 0.00002),
    ] {
        let pct = steady_pct(&scene(file, &[]));
        eprintln!("{file}: {pct:.7} % of A");
        assert!((pct - expected).abs() < tolerance, "{file}: {pct} % vs {expected} %");
    }
}

#[test]
fn learning_lowers_the_error_by_two_orders_of_magnitude() {
    for g in [5, 7] {
        let pd = steady_pct(&scene(&format!("fig3-pd-g{g}.toml"), &[]));
        let ilc = steady_pct(&scene(&format!("fig4-ilc-g{g}.toml"), &[]));
        assert!(pd / ilc > 100.0, "G = {g}: PD {pd} %, ILC-PD {ilc} %");
    }
}

#[test]
fn pd_phase_of_ilc_pd_equals_pd() {
    // Before ilc_start the learned term is zero: the two runs coincide.
    let mut pd = Keep::default();
    let mut ilc = Keep::default();
    let short = ["run.duration=100", "metrics.steady_periods=[1, 2]"];
    observe(&scene("fig3-pd-g5.toml", &short), &mut pd).unwrap();
    observe(&scene("fig4-ilc-g5.toml", &short), &mut ilc).unwrap();
    assert_eq!(pd.samples.len(), ilc.samples.len());
    for (a, b) in pd.samples.iter().zip(&ilc.samples) {
        assert_eq!(a.state, b.state, "T = {}", a.t);
    }
}

#[test]
fn no_negative_voltage_ever_reaches_the_plant() {
    for file in [
        "fig3-pd-g3.toml",
        "fig4-ilc-g3.toml",
        "fig4-ilc-g5.toml",
        "fig3-pd-g7.toml",
    ] {
        let mut keep = Keep::default();
        observe(&scene(file, &[]), &mut keep).unwrap();
        let min = keep.samples.iter().map(|s| s.voltage).fold(f64::MAX, f64::min);
        assert!(min >= 0.0, "{file}: {min}");
        if file == "fig4-ilc-g3.toml" {
            // Here the controller asks for less than zero (docs/reproduction.md): the clamp acts.
            let clamped = keep.samples.iter().filter(|s| s.voltage == 0.0).count();
            assert!(clamped > 1000, "{file}: the clamp acted on {clamped} ticks only");
        }
    }
    // With an upper limit, nothing above it either.
    let mut keep = Keep::default();
    observe(&scene("fig3-pd-g5.toml", &["control.v_max=0.12"]), &mut keep).unwrap();
    let max = keep.samples.iter().map(|s| s.voltage).fold(f64::MIN, f64::max);
    assert!(max <= 0.12 && max > 0.119, "max {max}");
}

#[test]
fn estimated_derivative_converges_to_measured() {
    for file in ["fig3-pd-g5.toml", "fig4-ilc-g7.toml"] {
        let gaps: Vec<f64> = ["0.02", "0.01", "0.005"]
            .iter()
            .map(|tick| {
                let tick = format!("run.tick={tick}");
                let measured = steady_pct(&scene(file, &[&tick]));
                let estimated = steady_pct(&scene(file, &[&tick, "control.derivative=estimated"]));
                (estimated - measured).abs()
            })
            .collect();
        eprintln!("{file}: |estimated − measured| in % of A for ticks 0.02, 0.01, 0.005: {gaps:?}");
        assert!(gaps[1] < 0.6 * gaps[0] && gaps[2] < 0.6 * gaps[1], "{file}: {gaps:?}");
    }
}

// ILC-PD's robustness tools (Bristow, Tharayil & Alleyne 2006,
// `u_{j+1} = Q(u_j + L·e_j)`): the filter Q over the period memory, with
// `H(k) = 1/(1 + (k/k_c)^4)` at harmonic k, and the learning gain γ.

use balloon::control::{from_scene, Controller, QFilter, Sample};

/// The period of fig4-ilc-g5 in ticks (P = 50, tick 0.01).
const N: usize = 5000;

/// `cos(2πk(i − peak)/N)` over one period: harmonic `k`, its maximum at slot `peak`.
fn cosine(k: f64, peak: f64) -> Vec<f64> {
    (0..N)
        .map(|i| (2.0 * std::f64::consts::PI * k * (i as f64 - peak) / N as f64).cos())
        .collect()
}

fn filtered(q: &mut QFilter, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; x.len()];
    q.apply(x, &mut y);
    y
}

fn max_gap(a: &[f64], b: impl IntoIterator<Item = f64>) -> f64 {
    a.iter().zip(b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max)
}

#[test]
fn q_filter_passes_dc_and_low_harmonics() {
    let mut q = QFilter::new(N, 10.0);
    // H(0) = 1: a constant comes out as it went in, up to the FFT's rounding.
    let constant = vec![0.1234; N];
    assert!(max_gap(&constant, filtered(&mut q, &constant)) < 1e-14);
    // H(2) = 1/(1 + 0.2^4) = 0.99840…: the 2nd harmonic loses 1 − H(2) = 1.6e-3 of
    // its amplitude, no more.
    let h2 = q.response(2.0);
    assert!((1.0 - h2 - 0.2f64.powi(4) / (1.0 + 0.2f64.powi(4))).abs() < 1e-15);
    let x = cosine(2.0, 0.0);
    let y = filtered(&mut q, &x);
    assert!(max_gap(&x, y.iter().copied()) <= 1.0 - h2 + 1e-12, "{}", max_gap(&x, y));
    // At the cut-off itself, half.
    assert_eq!(q.response(10.0), 0.5);
}

#[test]
fn q_filter_attenuates_high_harmonics_by_its_response() {
    let mut q = QFilter::new(N, 10.0);
    for k in [10.0, 40.0, 200.0, 2500.0] {
        let h = q.response(k);
        let x = cosine(k, 17.0);
        let y = filtered(&mut q, &x);
        assert!(max_gap(&y, x.iter().map(|v| h * v)) < 1e-12, "k = {k}");
    }
    // H(200) = 1/(1 + 20^4) ≈ 6.2e-6; the filter is linear: in a mix, each
    // harmonic goes by its own factor.
    let (low, high) = (cosine(2.0, 0.0), cosine(200.0, 3.0));
    let (h_low, h_high) = (q.response(2.0), q.response(200.0));
    let mix: Vec<f64> = (0..N).map(|i| 0.3 + low[i] + 0.5 * high[i]).collect();
    let expected = (0..N).map(|i| 0.3 + h_low * low[i] + 0.5 * h_high * high[i]);
    assert!(max_gap(&filtered(&mut q, &mix), expected) < 1e-12);
}

#[test]
fn q_filter_is_zero_phase() {
    let mut q = QFilter::new(N, 10.0);
    // A cosine keeps its peak at the same slot (a causal low-pass would move it
    // later by its group delay), and the values either side stay equal.
    let peak = 1234;
    let y = filtered(&mut q, &cosine(7.0, peak as f64));
    let argmax = (0..N).max_by(|&a, &b| y[a].total_cmp(&y[b])).unwrap();
    assert_eq!(argmax, peak);
    // A pulse symmetric about a slot (every harmonic present) stays symmetric
    // about it, its peak in place, circularly across the period's end too.
    for centre in [2500, 30] {
        let pulse: Vec<f64> = (0..N)
            .map(|i| {
                let d = (i as i64 - centre as i64)
                    .rem_euclid(N as i64)
                    .min((centre as i64 - i as i64).rem_euclid(N as i64));
                if d <= 40 {
                    1.0 - d as f64 / 80.0
                } else {
                    0.0
                }
            })
            .collect();
        let y = filtered(&mut q, &pulse);
        for j in 1..N / 2 {
            let (a, b) = (y[(centre + j) % N], y[(centre + N - j) % N]);
            assert!((a - b).abs() < 1e-12, "centre {centre}, ±{j}: {a} vs {b}");
        }
        let argmax = (0..N).max_by(|&a, &b| y[a].total_cmp(&y[b])).unwrap();
        assert_eq!(argmax, centre);
    }
}

#[test]
fn q_filtered_ilc_pd_still_learns_the_reference() {
    // fig4-ilc-g5's steady error unfiltered is 0.011493 % of A. With Q the
    // learning's fixed point leaves the error `(1 − H)/H`-weighted where H < 1:
    // a cut-off at the 10th or 20th harmonic costs about a tenth more, one at
    // the 5th (H(3) = 0.885) eight times as much. Tolerances: three times the
    // change when the tick halves (0.01 → 0.005: −0.00008, −0.00016, −0.00001).
    let mut pcts = Vec::new();
    for (cutoff, expected, tolerance) in [(10, 0.012441, 0.00025), (20, 0.012767, 0.0005), (5, 0.088431, 0.00004)] {
        let pct = steady_pct(&scene("fig4-ilc-g5.toml", &[&format!("control.q_filter={cutoff}")]));
        eprintln!("q_filter = {cutoff}: {pct:.7} % of A");
        assert!(
            (pct - expected).abs() < tolerance,
            "q_filter = {cutoff}: {pct} % vs {expected} %"
        );
        pcts.push(pct);
    }
    assert!(pcts[0] < 0.02 && pcts[1] < 0.02 && pcts[2] > 5.0 * pcts[0], "{pcts:?}");
}

#[test]
fn learning_gain_slows_learning_but_not_its_end() {
    let period_errors = |overrides: &[&str]| {
        let s = scene("fig4-ilc-g5.toml", overrides);
        let mut errors = PeriodErrors::new(s.load.period(), s.whole_periods());
        observe(&s, &mut errors).unwrap();
        let [first, last] = s.steady_periods();
        (
            errors.max_error.clone(),
            100.0 * errors.steady_max(first, last).unwrap() / s.control.amplitude,
        )
    };
    let (full, _) = period_errors(&[]);
    let (half, pct) = period_errors(&["control.learning_gain=0.5"]);
    // Learning is on from period 3: with γ = 0.5 it closes less of the error each period.
    assert!(
        half[5] > 10.0 * full[5],
        "period 6: γ = 1 {}, γ = 0.5 {}",
        full[5],
        half[5]
    );
    // Yet it gets there: 0.013177 % of A (tick 0.005: 0.013183).
    eprintln!("learning_gain = 0.5: {pct:.7} % of A");
    assert!((pct - 0.013177).abs() < 0.00002, "{pct} %");
}

#[test]
fn unit_learning_gain_without_filter_is_the_papers_law() {
    // γ = 1 multiplies exactly: the run is the paper's law bit for bit.
    let mut default = Keep::default();
    let mut unit = Keep::default();
    observe(&scene("fig4-ilc-g5.toml", &[]), &mut default).unwrap();
    observe(&scene("fig4-ilc-g5.toml", &["control.learning_gain=1.0"]), &mut unit).unwrap();
    assert_eq!(default.samples.len(), unit.samples.len());
    for (a, b) in default.samples.iter().zip(&unit.samples) {
        assert_eq!((a.state, a.voltage), (b.state, b.voltage), "T = {}", a.t);
    }
    // And the steady error is the one measured before γ and Q existed.
    let pct = steady_pct(&scene("fig4-ilc-g5.toml", &[]));
    assert!((pct - 0.0114929408).abs() < 1e-6, "{pct} %");
}

/// `ticks` samples of a made-up periodic response to `law` from tick `from`,
/// learning when `learn`: the fundamental plus a ripple at harmonic 60 (a
/// stand-in for sensor noise or an unmodelled mode).
fn feed(law: &mut dyn Controller, from: u64, ticks: u64, learn: bool) -> Vec<f64> {
    let omega = 2.0 * std::f64::consts::PI / 50.0;
    (from..from + ticks)
        .map(|n| {
            let t = n as f64 * 0.01;
            law.command(&Sample {
                n,
                t: t + 150.0, // learning on (three whole periods: the phase is the same)
                reading_t: t + 150.0,
                lambda1: 1.8 + 0.01 * (omega * t).sin() + 0.001 * (60.0 * omega * t).sin(),
                lambda1_dot: Some(0.01 * omega * (omega * t).cos() + 0.06 * omega * (60.0 * omega * t).cos()),
                learn,
                stale: false,
            })
            .voltage
        })
        .collect()
}

/// The amplitude of harmonic `k` in one period `m`.
fn harmonic(m: &[f64], k: f64) -> f64 {
    let w = 2.0 * std::f64::consts::PI * k / m.len() as f64;
    let (c, s) = m.iter().enumerate().fold((0.0, 0.0), |(c, s), (i, v)| {
        (c + v * (w * i as f64).cos(), s + v * (w * i as f64).sin())
    });
    2.0 * c.hypot(s) / m.len() as f64
}

#[test]
fn q_filtered_memory_checkpoints_at_period_ends() {
    let s = scene("fig4-ilc-g5.toml", &["control.q_filter=10"]);
    let mut law = from_scene(&s, 1.817);
    feed(law.as_mut(), 0, 2 * N as u64, true);
    // At the sample closing a period (where the daemon saves its checkpoint)
    // the memory is already filtered: what the next period reads. A restored
    // law then goes on exactly as the one that never stopped.
    let saved = law.learned().unwrap().to_vec();
    let mut restored = from_scene(&s, 1.817);
    assert!(restored.restore_learned(&saved));
    let n = 2 * N as u64;
    assert_eq!(
        feed(law.as_mut(), n, 2 * N as u64, true),
        feed(restored.as_mut(), n, 2 * N as u64, true)
    );
    assert_eq!(law.learned(), restored.learned());
    // Q keeps the ripple out of the memory: unfiltered learning adds it up
    // period after period, Q scales it by H(60) = 7.7e-4 each time.
    let mut plain = from_scene(&scene("fig4-ilc-g5.toml", &[]), 1.817);
    feed(plain.as_mut(), 0, 4 * N as u64, true);
    let (filtered, unfiltered) = (law.learned().unwrap(), plain.learned().unwrap());
    let (kept, cut) = (harmonic(unfiltered, 60.0), harmonic(filtered, 60.0));
    eprintln!("harmonic 60 of the memory: {cut:e} with Q, {kept:e} without");
    assert!(cut < 1e-2 * kept, "harmonic 60: {cut} with Q, {kept} without");
    // While the fundamental is learned alike (H(1) = 0.9999).
    let (a, b) = (harmonic(filtered, 1.0), harmonic(unfiltered, 1.0));
    eprintln!("harmonic 1 of the memory: {a:e} with Q, {b:e} without");
    assert!((a - b).abs() < 1e-2 * b, "harmonic 1: {a} with Q, {b} without");
    // A period that learns nothing (a daemon joining mid-run, learning frozen
    // for a period from mid-period on) leaves the memory exactly as it was.
    let before = restored.learned().unwrap().to_vec();
    feed(restored.as_mut(), 4 * N as u64 + 1234, N as u64, false);
    assert_eq!(restored.learned().unwrap(), &before[..]);
}

/// ILC-PD whose command is now and then not applied: every `every`-th tick
/// the balloon keeps the previous voltage (as a plant holds a late command),
/// and with `tell` the law is told what was applied, as the plant's next
/// sample tells the controller daemon.
struct Holding<C> {
    law: C,
    every: u64,
    burst: u64,
    tell: bool,
    applied: Option<ControlTerms>,
    replaced: Option<(u64, f64)>,
}

impl<C: Controller> Controller for Holding<C> {
    fn command(&mut self, s: &Sample) -> ControlTerms {
        if let Some((n, v)) = self.replaced.take().filter(|_| self.tell) {
            self.law.replaced(n, v);
        }
        let own = self.law.command(s);
        match self.applied {
            Some(held) if s.n % self.every < self.burst => {
                self.replaced = Some((s.n, held.voltage));
                held
            }
            _ => {
                self.applied = Some(own);
                own
            }
        }
    }
}

/// Max |λ1d − λ1| over a window, λ1d from the scene's reference: the
/// balloon's own error, whatever the controller says.
struct TrueError {
    reference: Reference,
    window: (f64, f64),
    max: f64,
}

impl Observer for TrueError {
    type Error = std::convert::Infallible;
    fn record(&mut self, s: &Record) -> Result<(), Self::Error> {
        if s.t >= self.window.0 && s.t <= self.window.1 {
            self.max = self.max.max((self.reference.at(s.t).0 - s.state[0]).abs());
        }
        Ok(())
    }
    fn poincare(&mut self, _: u64, _: f64, _: &State) -> Result<(), Self::Error> {
        Ok(())
    }
}

/// Steady error in % of A of ILC-PD G = 5 at tick 0.1 when every `every`-th
/// tick's command is replaced by the one before (0: never).
fn held_now_and_then(every: u64, burst: u64, tell: bool) -> f64 {
    let s = scene("fig4-ilc-g5.toml", &["run.tick=0.1", "run.substeps=2"]);
    let start = balloon::job::start(&s).unwrap();
    let lambda_eq = start.lambda_eq().unwrap();
    let law = Holding {
        law: balloon::control::from_scene(&s, lambda_eq),
        every: if every == 0 { u64::MAX } else { every },
        burst,
        tell,
        applied: None,
        replaced: None,
    };
    let mut source = ClosedLoop {
        controller: law,
        derivative: balloon::scene::DerivativeSource::Measured,
        scales: Scales::of(&s),
        rig: None,
    };
    let [first, last] = s.steady_periods();
    let mut error = TrueError {
        reference: Reference::of(&s, lambda_eq),
        window: (
            f64::from(first - 1) * s.load.period(),
            f64::from(last) * s.load.period(),
        ),
        max: 0.0,
    };
    let report = balloon::job::run_source(&s, &start, &mut source, &mut error);
    assert!(report.outcome.error.is_none());
    100.0 * error.max / s.control.amplitude
}

#[test]
fn learning_from_the_applied_input_stays_converged_under_held_ticks() {
    // Held ticks as a realtime loop loses them: singly (1 % of ticks, as at
    // 8 kHz here) and in bursts of 4–8 (scheduler stalls of 0.5–1 ms). Told
    // what was applied, the law learns the balloon's actual input and stays
    // within 1.2× of the clean loop's error (measured: 0.96–1.05×). A wrong
    // correction (its sign, its slot, its time) would let the holds pile up.
    // docs/loop-bench.md has the table against the law left untold.
    let clean = held_now_and_then(0, 0, true);
    for (every, burst) in [(97, 1), (811, 4), (1999, 5), (1499, 8)] {
        let told = held_now_and_then(every, burst, true);
        let untold = held_now_and_then(every, burst, false);
        eprintln!("{burst} held every {every}: clean {clean:.5}, told {told:.5}, untold {untold:.5} % of A");
        assert!(told < 1.2 * clean, "{burst} every {every}: {told} vs clean {clean}");
    }
}
