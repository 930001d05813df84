//! The AX-12W in wheel mode as a motor: the moving-speed word is an output ratio, not a speed,
//! so the wheel's speed follows the ratio scaled by battery voltage and reduced by load, through
//! a first-order lag, with a dead band where static friction holds the wheel.

use swarm_robot::ax12w::NO_LOAD_SPEED_RAD_S;
use swarm_robot::control::wheel_speed::output_ratio;

/// How one simulated servo behaves.
#[derive(Debug, Clone, PartialEq)]
pub struct MotorConfig {
    /// No-load speed at full output and nominal voltage, rad/s (AX-12W: ≈ 470 rpm at 12 V).
    pub no_load_speed_rad_s: f64,
    /// The voltage `no_load_speed_rad_s` is quoted at.
    pub nominal_voltage_v: f64,
    /// The battery's voltage now (a 3S LiPo sags from 12.6 V to about 10.5 V).
    pub battery_voltage_v: f64,
    /// Fraction of speed lost to the robot's weight and rolling friction.
    pub load_fraction: f64,
    /// Time constant of the speed response.
    pub time_constant_s: f64,
    /// Output ratios below this do not overcome static friction.
    pub dead_band_ratio: f64,
}

impl Default for MotorConfig {
    fn default() -> Self {
        Self {
            no_load_speed_rad_s: NO_LOAD_SPEED_RAD_S,
            nominal_voltage_v: 12.0,
            battery_voltage_v: 11.1,
            load_fraction: 0.15,
            time_constant_s: 0.05,
            dead_band_ratio: 0.01,
        }
    }
}

/// One servo's motor.
#[derive(Debug, Clone)]
pub struct Motor {
    config: MotorConfig,
    speed_rad_s: f64,
}

impl Motor {
    /// A motor at rest.
    pub fn new(config: MotorConfig) -> Self {
        Self { config, speed_rad_s: 0.0 }
    }

    /// The wheel's speed now, rad/s (counter-clockwise positive, the servo's own sense).
    pub fn speed_rad_s(&self) -> f64 {
        self.speed_rad_s
    }

    /// Sets the speed a `next_speed` computed (the step was taken).
    pub(crate) fn set_speed(&mut self, speed_rad_s: f64) {
        self.speed_rad_s = speed_rad_s;
    }

    /// Changes the battery voltage (it sags as the run goes on).
    pub fn set_battery_voltage(&mut self, volts: f64) {
        self.config.battery_voltage_v = volts;
    }

    /// The speed the wheel settles at for `word`.
    pub fn steady_speed_rad_s(&self, word: u16) -> f64 {
        let ratio = output_ratio(word);
        if ratio.abs() < self.config.dead_band_ratio {
            return 0.0;
        }
        let c = &self.config;
        ratio * c.no_load_speed_rad_s * (c.battery_voltage_v / c.nominal_voltage_v) * (1.0 - c.load_fraction)
    }

    /// The speed `dt_s` from now under `word`, without moving there. A stalled wheel (its robot
    /// against a wall) stops.
    pub fn next_speed(&self, word: u16, dt_s: f64, stalled: bool) -> f64 {
        if stalled {
            return 0.0;
        }
        let target = self.steady_speed_rad_s(word);
        let blend =
            if self.config.time_constant_s > 0.0 { 1.0 - (-dt_s / self.config.time_constant_s).exp() } else { 1.0 };
        self.speed_rad_s + (target - self.speed_rad_s) * blend
    }

    /// Advances `dt_s` under `word`; returns the new speed.
    pub fn step(&mut self, word: u16, dt_s: f64, stalled: bool) -> f64 {
        self.speed_rad_s = self.next_speed(word, dt_s, stalled);
        self.speed_rad_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_robot::control::wheel_speed::moving_speed_word;

    #[test]
    fn the_same_word_is_slower_on_a_flat_battery() {
        let mut motor = Motor::new(MotorConfig::default());
        let word = moving_speed_word(0.5);
        let fresh = motor.steady_speed_rad_s(word);
        motor.set_battery_voltage(10.0);
        assert!(motor.steady_speed_rad_s(word) < 0.95 * fresh);
    }

    #[test]
    fn speed_follows_with_a_lag() {
        let mut motor = Motor::new(MotorConfig::default());
        let word = moving_speed_word(-0.3);
        let target = motor.steady_speed_rad_s(word);
        let after_tau = (0..50).map(|_| motor.step(word, 0.001, false)).last().unwrap_or(0.0);
        assert!((after_tau / target - (1.0 - (-1.0f64).exp())).abs() < 0.02, "{after_tau} vs {target}");
        assert!(target < 0.0, "bit 10 turns the wheel clockwise");
    }
}
