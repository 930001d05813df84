//! The AX-12W unwrapper on synthetic reading streams: 0.1–3 rev/s, 20–200 Hz, jittered sample
//! times, quantised and noisy positions, a present-speed register that saturates, and garbage
//! in the 300–360° blind zone. The accumulated angle must stay within 1° per revolution
//! (tighter where the issue asks: ≤ 2 rev/s at 50 Hz).

use std::f64::consts::TAU;

use swarm_agent::encoders::{Ax12Config, Ax12Unwrapper, ReadingOutcome};
use swarm_protocols::{Stamp, WheelReading};

struct Rng(u64);
impl Rng {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// What the servo would report for a wheel at `angle` turning at `speed`.
fn reading(rng: &mut Rng, stamp: Stamp, angle: f64, speed: f64) -> WheelReading {
    let wrapped_deg = angle.rem_euclid(TAU).to_degrees();
    let position_raw = if wrapped_deg <= 300.0 {
        let ideal = wrapped_deg / 300.0 * 1023.0;
        let noisy = ideal
            + if rng.next() < 0.3 {
                if rng.next() < 0.5 {
                    -1.0
                } else {
                    1.0
                }
            } else {
                0.0
            };
        noisy.round().clamp(0.0, 1023.0) as u16
    } else {
        // In the blind zone the register holds nothing meaningful: the worst case, any value.
        (rng.next() * 1023.0).round() as u16
    };
    let unit = 0.111 * TAU / 60.0;
    // The speed register reads with a few units of noise (uniform ±5: σ ≈ 2.9 units).
    let units = speed.abs() / unit + (rng.next() - 0.5) * 10.0;
    let magnitude = (units.round().max(0.0) as u16).min(1023);
    let speed_raw = if speed < 0.0 { magnitude | 0x400 } else { magnitude };
    WheelReading { stamp_ns: stamp, position_raw, speed_raw, load_raw: 0 }
}

/// The blind zone (300–360°) and the 3° guard bands either side of it.
const ZONE_AND_GUARDS_DEG: f64 = 66.0;

struct RunResult {
    revolutions: f64,
    /// Largest error of the accumulated angle at a reading the unwrapper took.
    max_error_deg: f64,
    /// Largest error while bridging (the blind zone), where only the speed estimate speaks.
    max_bridged_error_deg: f64,
    final_error_deg: f64,
}

/// Runs a wheel that ramps up to `rev_s` (negative: backwards) with a ±10 % wobble, sampled at
/// `rate_hz` with ±10 % jitter, for `revolutions` turns (at least 10 s).
fn run(rev_s: f64, rate_hz: f64, revolutions: f64, seed: u64) -> RunResult {
    let mut rng = Rng(seed);
    let mut unwrapper = Ax12Unwrapper::new(Ax12Config::default());
    let target = rev_s * TAU;
    let duration = (revolutions / rev_s.abs()).max(10.0);
    let start_angle = 1.0; // rad, inside the valid range
    let (mut t, mut angle) = (0.0f64, start_angle);
    let t0_ns = 1_000_000_000u64;
    let (mut max_error, mut max_bridged, mut final_error, mut started) = (0.0f64, 0.0f64, 0.0f64, false);
    let speed_at = |t: f64| target * (t / 0.5).min(1.0) * (1.0 + 0.1 * (t * 1.3).sin());
    while t < duration {
        let dt = (1.0 + 0.2 * (rng.next() - 0.5)) / rate_hz;
        // Integrate the true angle finely between samples.
        let substeps = 20;
        for k in 0..substeps {
            angle += speed_at(t + dt * (k as f64 + 0.5) / substeps as f64) * dt / substeps as f64;
        }
        t += dt;
        let stamp = Stamp(t0_ns + (t * 1e9) as u64);
        let outcome = unwrapper.step(&reading(&mut rng, stamp, angle, speed_at(t)));
        let (state, bridged) = match outcome {
            ReadingOutcome::Started(s) => {
                started = true;
                (s, false)
            }
            ReadingOutcome::Accepted(s) | ReadingOutcome::Reacquired(s) => (s, false),
            ReadingOutcome::Bridged(s) => (s, true),
            ReadingOutcome::Waiting | ReadingOutcome::Ignored => continue,
        };
        assert!(started);
        let error = (state.angle_rad - angle).to_degrees().abs();
        if bridged {
            max_bridged = max_bridged.max(error);
        } else {
            max_error = max_error.max(error);
            final_error = error;
        }
    }
    RunResult {
        revolutions: (angle - start_angle).abs() / TAU,
        max_error_deg: max_error,
        max_bridged_error_deg: max_bridged,
        final_error_deg: final_error,
    }
}

#[test]
fn within_one_degree_at_up_to_two_revs_per_second_at_50_hz() {
    // Ten independent streams per speed: garbage in the zone is random, and one lucky seed
    // proves little.
    for seed in 0..10u64 {
        for (i, rev_s) in [0.1, 0.25, 0.5, 1.0, 1.5, 2.0, -0.5, -2.0].into_iter().enumerate() {
            check_fifty_hz(rev_s, 0x1234 + i as u64 + 1000 * seed);
        }
    }
}

fn check_fifty_hz(rev_s: f64, seed: u64) {
    let result = run(rev_s, 50.0, 20.0, seed);
    assert!(result.revolutions > 0.9, "the wheel turned {} revolutions", result.revolutions);
    let per_rev = result.final_error_deg / result.revolutions;
    assert!(per_rev <= 1.0, "{rev_s} rev/s, seed {seed}: {per_rev:.3}°/rev");
    // Within 2° at every reading taken, all run long (the first reading after the zone
    // corrects what the bridge accumulated: above 1.9 rev/s the speed register saturates).
    assert!(result.max_error_deg <= 2.0, "{rev_s} rev/s, seed {seed}: max error {:.3}°", result.max_error_deg);
    // Inside the blind zone the position says nothing: the angle rests on the speed
    // estimate (the speed register's, or held at the zone's end without one) until
    // readings confirm the exit, so it is never off by more than the zone and its guards.
    assert!(
        result.max_bridged_error_deg <= ZONE_AND_GUARDS_DEG,
        "{rev_s} rev/s, seed {seed}: bridged {:.2}°",
        result.max_bridged_error_deg
    );
}

#[test]
fn within_one_degree_per_revolution_from_20_to_200_hz_and_up_to_3_revs_per_second() {
    let mut worst = (0.0f64, 0.0, 0.0);
    for (i, rate_hz) in [20.0, 50.0, 100.0, 200.0].into_iter().enumerate() {
        for (j, rev_s) in [0.1, 0.5, 1.0, 2.0, 3.0, -3.0].into_iter().enumerate() {
            for seed in 0..5u64 {
                let result = run(rev_s, rate_hz, 10.0, 0x9e37 + (i * 10 + j) as u64 + 1000 * seed);
                let per_rev = result.final_error_deg / result.revolutions.max(1.0);
                assert!(
                    per_rev <= 1.0,
                    "{rev_s} rev/s at {rate_hz} Hz: {per_rev:.3}°/rev (max {:.2}°)",
                    result.max_error_deg
                );
                assert!(result.max_error_deg < 2.0, "{rev_s} rev/s at {rate_hz} Hz: {:.2}°", result.max_error_deg);
                // Never off by more than the blind zone, its guards and the one reading that confirms
                // the exit (at 3 rev/s and 20 Hz the wheel turns 54° between readings, nearly the
                // zone's width): well under half a turn, so no revolution is lost.
                let step_deg = rev_s.abs() * 360.0 / rate_hz * 1.1 * 1.1; // speed wobble and jitter
                let bound = ZONE_AND_GUARDS_DEG + step_deg;
                assert!(bound < 180.0);
                assert!(
                    result.max_bridged_error_deg <= bound,
                    "{rev_s} rev/s at {rate_hz} Hz: bridged {:.1}°",
                    result.max_bridged_error_deg
                );
                if result.max_error_deg > worst.0 {
                    worst = (result.max_error_deg, rev_s, rate_hz);
                }
            }
        }
    }
    eprintln!("worst max error {:.3}° at {} rev/s, {} Hz", worst.0, worst.1, worst.2);
}

#[test]
fn variance_grows_while_bridging_the_blind_zone() {
    let mut rng = Rng(7);
    let mut unwrapper = Ax12Unwrapper::new(Ax12Config::default());
    let speed = 0.5 * TAU;
    let (mut angle, mut t) = (250f64.to_radians(), 0.0);
    let mut variance_in_zone = Vec::new();
    let mut variance_outside = Vec::new();
    for _ in 0..100 {
        t += 0.02;
        angle += speed * 0.02;
        let outcome = unwrapper.step(&reading(&mut rng, Stamp(1_000_000_000 + (t * 1e9) as u64), angle, speed));
        match outcome {
            ReadingOutcome::Bridged(s) => variance_in_zone.push(s.angle_variance_rad2),
            ReadingOutcome::Accepted(s) => variance_outside.push(s.angle_variance_rad2),
            _ => {}
        }
    }
    assert!(variance_in_zone.len() >= 5, "the wheel crossed the blind zone");
    assert!(variance_in_zone.windows(2).any(|w| w[1] > w[0]), "variance grows while bridging");
    let settled = variance_outside.last().copied().unwrap_or(f64::MAX);
    let peak = variance_in_zone.iter().copied().fold(0.0, f64::max);
    assert!(peak > 2.0 * settled, "peak {peak} vs settled {settled}");
}

#[test]
fn a_wheel_that_stops_inside_the_blind_zone_is_not_extrapolated_past_it() {
    let mut rng = Rng(99);
    let mut unwrapper = Ax12Unwrapper::new(Ax12Config::default());
    // (Started well before the zone: the unwrapper starts once a few readings agree.)
    let (mut angle, mut t) = (200f64.to_radians(), 0.0);
    let mut last = None;
    for step in 0..400 {
        t += 0.02;
        // 1 rev/s until the wheel is at 330°, then it stops there for 6 s.
        let speed = if angle < 330f64.to_radians() { TAU } else { 0.0 };
        angle += speed * 0.02;
        let outcome = unwrapper.step(&reading(&mut rng, Stamp(1_000_000_000 + (t * 1e9) as u64), angle, speed));
        if let ReadingOutcome::Bridged(s) | ReadingOutcome::Accepted(s) = outcome {
            last = Some(s);
        }
        let _ = step;
    }
    let state = last.expect("tracking");
    assert!(state.bridging);
    assert!(state.angle_rad <= TAU + 1e-9, "held within the zone, not run on: {:.1}°", state.angle_rad.to_degrees());
    assert!((state.angle_rad - angle).abs().to_degrees() <= 31.0, "within the zone's width of the truth");
}
