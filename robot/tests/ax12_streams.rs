//! The AX-12W unwrapper on synthetic reading streams: 0.1–3 rev/s, 20–200 Hz, jittered sample
//! times, quantised and noisy positions, a present-speed register that saturates, and garbage
//! in the 300–360° blind zone. The accumulated angle must stay within 1° per revolution
//! (tighter at ≤ 2 rev/s and 50 Hz, the wheel loop's operating range).

use std::f64::consts::TAU;

use swarm_protocols::Stamp;
use swarm_robot::encoders::{Ax12Config, Ax12Unwrapper, ReadingOutcome};

mod support;

use support::ax12_stream::{reading, run, Rng, ZONE_AND_GUARDS_DEG};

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
