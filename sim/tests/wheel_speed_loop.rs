//! The wheel speed loop against the AX-12W motor model: open loop, the speed a moving-speed word
//! gives depends on load and battery; closed on the encoder estimate, the wheel reaches the
//! target whatever they are.

use swarm_protocols::Stamp;
use swarm_robot::control::wheel_speed::moving_speed_word;
use swarm_robot::control::{WheelSpeedConfig, WheelSpeedController};
use swarm_robot::encoders::{Ax12Config, Ax12Unwrapper, ReadingOutcome};
use swarm_sim::encoder::{Encoder, EncoderConfig};
use swarm_sim::motor::{Motor, MotorConfig};
use swarm_sim::rng::SimRng;

/// Runs the loop for `seconds` at 100 Hz; returns the wheel's true mean speed over the last half.
fn run(motor_config: MotorConfig, target_rad_s: f64, closed: bool, seconds: f64) -> f64 {
    let mut motor = Motor::new(motor_config);
    let mut encoder = Encoder::new(EncoderConfig::default(), SimRng::new(11));
    let mut unwrapper = Ax12Unwrapper::new(Ax12Config::default());
    let controller_config = WheelSpeedConfig::default();
    let feed_forward_only = moving_speed_word(target_rad_s / controller_config.nominal_full_speed_rad_s);
    let mut controller = WheelSpeedController::new(controller_config);
    let (dt, steps) = (0.01, (seconds / 0.01) as usize);
    let (mut angle, mut measured, mut word) = (0.5f64, 0.0f64, 0u16);
    let mut late_speeds = Vec::new();
    for k in 0..steps {
        // Integrate the wheel finely between control steps.
        for _ in 0..10 {
            angle += motor.step(word, dt / 10.0, false) * dt / 10.0;
        }
        let stamp = Stamp(1_000_000_000 + (k as u64 + 1) * 10_000_000);
        let reading = encoder.read(stamp, angle, motor.speed_rad_s());
        let outcome = unwrapper.step(&reading);
        if let ReadingOutcome::Accepted(s)
        | ReadingOutcome::Bridged(s)
        | ReadingOutcome::Started(s)
        | ReadingOutcome::Reacquired(s) = outcome
        {
            measured = s.speed_rad_s;
        }
        word = if closed { controller.step(target_rad_s, measured, dt) } else { feed_forward_only };
        if k >= steps / 2 {
            late_speeds.push(motor.speed_rad_s());
        }
    }
    late_speeds.iter().sum::<f64>() / late_speeds.len() as f64
}

#[test]
fn open_loop_speed_depends_on_battery_and_load() {
    let tired = MotorConfig { battery_voltage_v: 10.5, load_fraction: 0.25, ..MotorConfig::default() };
    let speed = run(tired, 10.0, false, 3.0);
    assert!(speed < 0.8 * 10.0, "open loop on a flat battery under load reaches only {speed:.2} rad/s");
}

#[test]
fn closed_loop_reaches_the_target_whatever_the_battery_and_load() {
    for (volts, load, target) in [(12.6, 0.05, 10.0), (10.5, 0.25, 10.0), (11.1, 0.15, -6.0), (10.8, 0.3, 20.0)] {
        let config = MotorConfig { battery_voltage_v: volts, load_fraction: load, ..MotorConfig::default() };
        let speed = run(config, target, true, 4.0);
        assert!((speed / target - 1.0).abs() < 0.03, "{volts} V, load {load}: {speed:.2} rad/s for {target}");
    }
}
