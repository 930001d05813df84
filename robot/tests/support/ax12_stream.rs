//! Synthetic AX-12W reading streams, shared by the stream tests (tests/ax12_streams.rs) and the
//! accuracy evaluation (examples/ax12_accuracy.rs): a wheel ramping to a speed with a wobble,
//! jittered sample times, quantised and noisy positions, a present-speed register that
//! saturates, and any value at all in the 300–360° blind zone.

use std::f64::consts::TAU;

use swarm_protocols::{Stamp, WheelReading};
use swarm_robot::encoders::{Ax12Config, Ax12Unwrapper, ReadingOutcome};

/// A small xorshift generator: the streams depend on nothing but their seed.
pub struct Rng(pub u64);
impl Rng {
    /// Uniform in [0, 1).
    pub fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }
}

/// What the servo would report for a wheel at `angle` turning at `speed`.
pub fn reading(rng: &mut Rng, stamp: Stamp, angle: f64, speed: f64) -> WheelReading {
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
    WheelReading { stamp, position_raw, speed_raw, load_raw: 0 }
}

/// The blind zone (300–360°) and the 3° guard bands either side of it.
pub const ZONE_AND_GUARDS_DEG: f64 = 66.0;

/// What one stream did to the unwrapper.
pub struct RunResult {
    /// Revolutions the wheel turned.
    pub revolutions: f64,
    /// Largest error of the accumulated angle at a reading the unwrapper took.
    pub max_error_deg: f64,
    /// Largest error while bridging (the blind zone), where only the speed estimate speaks.
    pub max_bridged_error_deg: f64,
    /// Error at the last reading taken.
    pub final_error_deg: f64,
}

/// Runs a wheel that ramps up to `rev_s` (negative: backwards) with a ±10 % wobble, sampled at
/// `rate_hz` with ±10 % jitter, for `revolutions` turns (at least 10 s).
pub fn run(rev_s: f64, rate_hz: f64, revolutions: f64, seed: u64) -> RunResult {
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
