//! Closes the loop on wheel speed for servos with no speed loop of their own. An AX-12W in wheel
//! mode takes a moving-speed word that is an output ratio (bits 0–9, 1023 = full power; bit 10
//! the direction), so the speed it reaches depends on load and battery voltage. This PI
//! controller with feed-forward turns a target wheel speed and the encoder's speed estimate
//! into that word.

use crate::ax12w::{signed_word, word_value, MAGNITUDE_MAX, NO_LOAD_SPEED_RAD_S};

/// Tuning of the controller.
#[derive(Debug, Clone, PartialEq)]
pub struct WheelSpeedConfig {
    /// Wheel speed at full output with no load and nominal voltage, rad/s (AX-12W: about
    /// 470 rpm at 12 V, 49 rad/s): the feed-forward's scale.
    pub nominal_full_speed_rad_s: f64,
    /// Proportional gain, output ratio per rad/s of error.
    pub kp: f64,
    /// Integral gain, output ratio per rad of accumulated error.
    pub ki: f64,
    /// The integral term's correction is kept within ± this output ratio.
    pub integral_limit: f64,
    /// The sign that makes the wheel turn the positive way: +1 when a counter-clockwise
    /// (bit 10 clear) word turns it positively, −1 when mounted the other way round.
    pub direction: f64,
}

impl Default for WheelSpeedConfig {
    fn default() -> Self {
        Self { nominal_full_speed_rad_s: NO_LOAD_SPEED_RAD_S, kp: 0.01, ki: 0.2, integral_limit: 0.5, direction: 1.0 }
    }
}

/// One wheel's speed controller.
#[derive(Debug, Clone)]
pub struct WheelSpeedController {
    config: WheelSpeedConfig,
    integral: f64,
}

/// The moving-speed word for a signed output ratio in [−1, 1]: CCW (bit 10 clear) for
/// positive, CW (bit 10 set) for negative.
pub fn moving_speed_word(ratio: f64) -> u16 {
    let clamped = if ratio.is_finite() { ratio.clamp(-1.0, 1.0) } else { 0.0 };
    signed_word((clamped * f64::from(MAGNITUDE_MAX)).round() as i32)
}

/// The signed output ratio a moving-speed word stands for.
pub fn output_ratio(word: u16) -> f64 {
    f64::from(word_value(word)) / f64::from(MAGNITUDE_MAX)
}

impl WheelSpeedController {
    /// A controller at rest.
    pub fn new(config: WheelSpeedConfig) -> Self {
        Self { config, integral: 0.0 }
    }

    /// Forgets the integral (after an emergency stop, say).
    pub fn reset(&mut self) {
        self.integral = 0.0;
    }

    /// The word for `target_rad_s` on feed-forward alone, for a wheel whose encoder has no
    /// estimate yet (it may have stopped in the blind zone: only turning it will tell).
    pub fn open_loop(&mut self, target_rad_s: f64) -> u16 {
        self.integral = 0.0;
        if !target_rad_s.is_finite() {
            return 0;
        }
        moving_speed_word(self.config.direction * target_rad_s / self.config.nominal_full_speed_rad_s)
    }

    /// One control step: the word to send for `target_rad_s` when the encoder says
    /// `measured_rad_s`, `dt_s` after the previous step.
    pub fn step(&mut self, target_rad_s: f64, measured_rad_s: f64, dt_s: f64) -> u16 {
        if !(target_rad_s.is_finite() && measured_rad_s.is_finite()) || target_rad_s == 0.0 {
            // Stop means stop: no integral pushing a wheel that should stand still.
            self.integral = 0.0;
            return 0;
        }
        let error = target_rad_s - measured_rad_s;
        let feed_forward = target_rad_s / self.config.nominal_full_speed_rad_s;
        let proportional = self.config.kp * error;
        let candidate = self.integral + self.config.ki * error * dt_s.clamp(0.0, 0.5);
        let limited = candidate.clamp(-self.config.integral_limit, self.config.integral_limit);
        let ratio = feed_forward + proportional + limited;
        // Anti-windup: integrate only while the output is not saturated the same way.
        if ratio.abs() <= 1.0 || ratio.signum() != error.signum() {
            self.integral = limited;
        }
        moving_speed_word(self.config.direction * (feed_forward + proportional + self.integral))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn words_follow_the_ax12_wheel_mode_layout() {
        assert_eq!(moving_speed_word(1.0), 1023);
        assert_eq!(moving_speed_word(-1.0), 1023 | 1024);
        assert_eq!(moving_speed_word(0.0), 0);
        assert_eq!(moving_speed_word(-0.0001), 0, "no direction bit without magnitude");
        assert_eq!(moving_speed_word(f64::NAN), 0);
        assert!((output_ratio(moving_speed_word(-0.5)) + 0.5).abs() < 1e-3);
    }

    #[test]
    fn open_loop_is_the_feed_forward_alone() {
        let mut controller = WheelSpeedController::new(WheelSpeedConfig::default());
        let word = controller.open_loop(-0.5 * NO_LOAD_SPEED_RAD_S);
        assert!((output_ratio(word) + 0.5).abs() < 1e-3);
        assert_eq!(controller.open_loop(f64::NAN), 0);
    }

    #[test]
    fn zero_target_stops_at_once() {
        let mut controller = WheelSpeedController::new(WheelSpeedConfig::default());
        controller.step(10.0, 0.0, 0.02);
        assert_eq!(controller.step(0.0, 8.0, 0.02), 0);
    }
}
