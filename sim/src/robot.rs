//! One simulated robot's body: four AX-12W motors through the omni kinematics, wheel slip,
//! exact SE(2) motion, and the contact rule (a robot that would move into a wall, an obstacle,
//! a cylinder or another robot stops, its wheels stalled).

use swarm_protocols::{Point2, Pose2, RobotId, Stamp, WheelReading};
use swarm_robot::kinematics::{BodyTwist, Drive, KinematicsError};
use swarm_robot::se2;

use crate::encoder::{Encoder, EncoderConfig};
use crate::geometry::{Circle, Scene};
use crate::motor::{Motor, MotorConfig};
use crate::rng::SimRng;

/// Wheel slip: the ground moves each wheel's contact by `(1 − s)` of what the wheel turns, with
/// `s` a mean plus a slowly varying random part per wheel (an Ornstein–Uhlenbeck process).
#[derive(Debug, Clone, PartialEq)]
pub struct SlipConfig {
    /// Mean slip fraction (0.02: the ground moves 2 % less than the wheel turns).
    pub mean_fraction: f64,
    /// Standard deviation of the varying part, as a fraction.
    pub sigma_fraction: f64,
    /// How long the varying part takes to change, seconds.
    pub correlation_time_s: f64,
}

impl Default for SlipConfig {
    fn default() -> Self {
        Self { mean_fraction: 0.02, sigma_fraction: 0.02, correlation_time_s: 0.5 }
    }
}

/// The body of seed 003's robot.
#[derive(Debug, Clone, PartialEq)]
pub struct RobotConfig {
    /// Omni wheel radius, metres.
    pub wheel_radius_m: f64,
    /// Centre of the base to each wheel's contact, metres.
    pub centre_to_wheel_m: f64,
    /// Wheel slip.
    pub slip: SlipConfig,
    /// Each wheel's servo as a motor.
    pub motor: MotorConfig,
    /// Each wheel's servo registers.
    pub encoder: EncoderConfig,
}

impl Default for RobotConfig {
    fn default() -> Self {
        Self {
            wheel_radius_m: swarm_robot::kinematics::SEED_003_WHEEL_RADIUS_M,
            centre_to_wheel_m: swarm_robot::kinematics::SEED_003_CENTRE_TO_WHEEL_M,
            slip: SlipConfig::default(),
            motor: MotorConfig::default(),
            encoder: EncoderConfig::default(),
        }
    }
}

impl RobotConfig {
    /// The drive these dimensions make.
    pub fn drive(&self) -> Result<Drive, KinematicsError> {
        Drive::omni4_x(self.wheel_radius_m, self.centre_to_wheel_m)
    }
}

struct Wheel {
    motor: Motor,
    encoder: Encoder,
    /// Accumulated true angle, radians (the servo's sense).
    angle_rad: f64,
    /// Varying part of the slip.
    slip_noise: f64,
}

/// One robot.
pub struct SimRobot {
    id: RobotId,
    radius_m: f64,
    drive: Drive,
    slip: SlipConfig,
    wheels: Vec<Wheel>,
    words: Vec<u16>,
    map_from_base: Pose2,
    twist: BodyTwist,
    stalled: bool,
    contacts: u64,
    rng: SimRng,
}

impl std::fmt::Debug for SimRobot {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SimRobot").field("id", &self.id).field("pose", &self.map_from_base).finish_non_exhaustive()
    }
}

impl SimRobot {
    /// A robot at rest at `start`, its wheels at random angles.
    pub fn new(
        id: RobotId,
        start: Pose2,
        radius_m: f64,
        config: &RobotConfig,
        mut rng: SimRng,
    ) -> Result<Self, KinematicsError> {
        let drive = config.drive()?;
        let wheels = (0..drive.wheel_count())
            .map(|i| Wheel {
                motor: Motor::new(config.motor.clone()),
                encoder: Encoder::new(config.encoder.clone(), rng.fork(100 + i as u64)),
                angle_rad: rng.uniform() * std::f64::consts::TAU,
                slip_noise: 0.0,
            })
            .collect();
        Ok(Self {
            id,
            radius_m,
            words: vec![0; drive.wheel_count()],
            drive,
            slip: config.slip.clone(),
            wheels,
            map_from_base: start,
            twist: BodyTwist::default(),
            stalled: false,
            contacts: 0,
            rng,
        })
    }

    /// Its id.
    pub fn id(&self) -> RobotId {
        self.id
    }

    /// Its footprint's radius.
    pub fn radius_m(&self) -> f64 {
        self.radius_m
    }

    /// Its true pose.
    pub fn map_from_base(&self) -> Pose2 {
        self.map_from_base
    }

    /// Its true body twist over the last step.
    pub fn twist(&self) -> BodyTwist {
        self.twist
    }

    /// Whether it is pressed against something, wheels stalled.
    pub fn stalled(&self) -> bool {
        self.stalled
    }

    /// How many times it has run into something.
    pub fn contacts(&self) -> u64 {
        self.contacts
    }

    /// Its footprint now.
    pub fn footprint(&self) -> Circle {
        Circle { center: Point2::new(self.map_from_base.x, self.map_from_base.y), radius_m: self.radius_m }
    }

    /// Number of wheels.
    pub fn wheel_count(&self) -> usize {
        self.wheels.len()
    }

    /// Sets the moving-speed words, one per wheel (kept until the next command, as the servos
    /// keep them).
    pub fn command(&mut self, words: &[u16]) {
        self.words.iter_mut().zip(words).for_each(|(w, &v)| *w = v);
    }

    /// The moving-speed words in force.
    pub fn words(&self) -> &[u16] {
        &self.words
    }

    /// Each wheel's true angle and speed (tests and diagnostics).
    pub fn wheel_states(&self) -> Vec<(f64, f64)> {
        self.wheels.iter().map(|w| (w.angle_rad, w.motor.speed_rad_s())).collect()
    }

    /// Advances `dt_s`. `others` are the other robots' footprints.
    pub fn step(&mut self, dt_s: f64, scene: &Scene, others: &[Circle]) {
        // Slip: each wheel's varying part relaxes towards zero with fresh noise.
        let decay = (-dt_s / self.slip.correlation_time_s.max(1e-6)).exp();
        let kick = self.slip.sigma_fraction * (1.0 - decay * decay).sqrt();
        for wheel in &mut self.wheels {
            wheel.slip_noise = decay * wheel.slip_noise + kick * self.rng.gaussian();
        }
        let here = Point2::new(self.map_from_base.x, self.map_from_base.y);
        let before = scene.clearance(here, self.radius_m, others);
        if self.stalled {
            // Pressed against something: it stays put while the commands push it that way.
            let steady: Vec<f64> =
                self.wheels.iter().zip(&self.words).map(|(w, &word)| w.motor.steady_speed_rad_s(word)).collect();
            let pushing = self.drive.forward(&steady).map(|s| s.twist).unwrap_or_default();
            let probe = se2::compose(&self.map_from_base, &se2::twist_motion(&pushing, 1e-3));
            if scene.clearance(Point2::new(probe.x, probe.y), self.radius_m, others) <= before {
                for (wheel, &word) in self.wheels.iter_mut().zip(&self.words) {
                    wheel.motor.step(word, dt_s, true);
                }
                return;
            }
            self.stalled = false;
        }
        // Where the wheels would take the robot if nothing were in the way.
        let wheel_speeds: Vec<f64> =
            self.wheels.iter().zip(&self.words).map(|(w, &word)| w.motor.next_speed(word, dt_s, false)).collect();
        let ground: Vec<f64> = wheel_speeds
            .iter()
            .zip(&self.wheels)
            .map(|(&speed, w)| speed * (1.0 - self.slip.mean_fraction - w.slip_noise))
            .collect();
        let twist = self.drive.forward(&ground).map(|s| s.twist).unwrap_or_default();
        let next = se2::compose(&self.map_from_base, &se2::twist_motion(&twist, dt_s));
        let after = scene.clearance(Point2::new(next.x, next.y), self.radius_m, others);
        let blocked = after < 0.0 && after < before;
        if blocked {
            self.contacts += 1;
            self.stalled = true;
            self.twist = BodyTwist::default();
            for (wheel, &word) in self.wheels.iter_mut().zip(&self.words) {
                wheel.motor.step(word, dt_s, true);
            }
        } else {
            self.stalled = false;
            self.twist = twist;
            self.map_from_base = next;
            for (wheel, &speed) in self.wheels.iter_mut().zip(&wheel_speeds) {
                wheel.motor.set_speed(speed);
                wheel.angle_rad += speed * dt_s;
            }
        }
    }

    /// What each servo's registers say now.
    pub fn read_wheels(&mut self, stamp: Stamp) -> Vec<WheelReading> {
        self.wheels.iter_mut().map(|w| w.encoder.read(stamp, w.angle_rad, w.motor.speed_rad_s())).collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::World;
    use swarm_robot::control::wheel_speed::moving_speed_word;

    fn arena() -> Scene {
        Scene { segments: World::default_arena().expect("valid").segments(), circles: vec![] }
    }

    fn no_slip() -> RobotConfig {
        RobotConfig {
            slip: SlipConfig { mean_fraction: 0.0, sigma_fraction: 0.0, correlation_time_s: 1.0 },
            ..Default::default()
        }
    }

    #[test]
    fn equal_words_on_all_wheels_turn_it_on_the_spot() {
        let scene = arena();
        let config = no_slip();
        let mut robot = SimRobot::new(RobotId(1), Pose2::default(), 0.1, &config, SimRng::new(1)).expect("geometry");
        robot.command(&[moving_speed_word(0.3); 4]);
        for _ in 0..1000 {
            robot.step(0.001, &scene, &[]);
        }
        let pose = robot.map_from_base();
        assert!(pose.x.hypot(pose.y) < 1e-9, "{pose:?}");
        assert!(robot.twist().omega_rad_s > 1.0, "{:?}", robot.twist());
    }

    #[test]
    fn driving_into_a_wall_stops_it_and_stalls_the_wheels() {
        let scene = arena();
        let config = no_slip();
        let drive = config.drive().expect("geometry");
        let mut robot =
            SimRobot::new(RobotId(1), Pose2::new(0.8, 0.0, 0.0), 0.1, &config, SimRng::new(1)).expect("geometry");
        // Forward (+x) towards the wall at x = 1.05.
        let speeds = drive.inverse(&BodyTwist { vx_m_s: 0.3, vy_m_s: 0.0, omega_rad_s: 0.0 });
        let full = config.motor.no_load_speed_rad_s * 11.1 / 12.0 * 0.85;
        let words: Vec<u16> = speeds.iter().map(|s| moving_speed_word(s / full)).collect();
        robot.command(&words);
        for _ in 0..3000 {
            robot.step(0.001, &scene, &[]);
        }
        let pose = robot.map_from_base();
        assert!(pose.x <= 1.05 - 0.1 + 1e-9 && pose.x > 0.9, "{pose:?}");
        assert!(robot.stalled() && robot.contacts() == 1);
        assert!(robot.wheel_states().iter().all(|&(_, speed)| speed == 0.0));
        // Backing off frees it.
        let back: Vec<u16> = speeds.iter().map(|s| moving_speed_word(-s / full)).collect();
        robot.command(&back);
        for _ in 0..200 {
            robot.step(0.001, &scene, &[]);
        }
        assert!(!robot.stalled() && robot.map_from_base().x < pose.x);
    }

    #[test]
    fn slip_makes_it_travel_less_than_its_wheels_say() {
        let scene = arena();
        let slippy = RobotConfig {
            slip: SlipConfig { mean_fraction: 0.1, sigma_fraction: 0.0, correlation_time_s: 1.0 },
            ..no_slip()
        };
        let mut distances = Vec::new();
        for config in [no_slip(), slippy] {
            let mut robot =
                SimRobot::new(RobotId(1), Pose2::default(), 0.1, &config, SimRng::new(1)).expect("geometry");
            let drive = config.drive().expect("geometry");
            let speeds = drive.inverse(&BodyTwist { vx_m_s: 0.0, vy_m_s: 0.2, omega_rad_s: 0.0 });
            robot.command(&speeds.iter().map(|s| moving_speed_word(s / 40.0)).collect::<Vec<_>>());
            for _ in 0..1000 {
                robot.step(0.001, &scene, &[]);
            }
            distances.push(robot.map_from_base().y);
        }
        assert!((distances[1] / distances[0] - 0.9).abs() < 1e-6, "{distances:?}");
    }
}
