//! One robot driven by body twists, as the agent drives it on hardware: its wheel odometry
//! tracks each wheel's speed, the inverse kinematics turn the twist into wheel speeds, and one
//! wheel speed loop per wheel turns those into AX-12W moving-speed words.

use swarm_protocols::{MessageCounter, RobotId, Stamp, WheelCommands, WheelReadings};

use crate::control::{WheelSpeedConfig, WheelSpeedController};
use crate::kinematics::{BodyTwist, Drive};
use crate::odometry::{OdometryStep, WheelOdometry, WheelOdometryConfig};

/// A robot's wheel loop.
pub struct TwistDrive {
    id: RobotId,
    incarnation: u64,
    drive: Drive,
    odometry: WheelOdometry,
    controllers: Vec<WheelSpeedController>,
    last_stamp: Option<f64>,
    counter: MessageCounter,
}

impl std::fmt::Debug for TwistDrive {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("TwistDrive").field("id", &self.id).finish_non_exhaustive()
    }
}

impl TwistDrive {
    /// The loop for robot `id` with its drive, sending commands of process `incarnation`.
    pub fn new(id: RobotId, drive: Drive, incarnation: u64, wheel_speed: &WheelSpeedConfig) -> Self {
        let wheels = drive.wheel_count();
        TwistDrive {
            id,
            incarnation,
            odometry: WheelOdometry::new(drive.clone(), WheelOdometryConfig::new(wheels)),
            drive,
            controllers: (0..wheels).map(|_| WheelSpeedController::new(wheel_speed.clone())).collect(),
            last_stamp: None,
            counter: MessageCounter::new(incarnation),
        }
    }

    /// The robot.
    pub fn id(&self) -> RobotId {
        self.id
    }

    /// When the wheel odometry's frame started (`None` until enough wheels are tracked).
    pub fn odometry_origin(&self) -> Option<Stamp> {
        self.odometry.origin()
    }

    /// Below this wheel speed the emergency stop lets the wheel rest (word 0), rad/s.
    const BRAKE_BELOW_RAD_S: f64 = 0.3;

    /// The words that stop every wheel as fast as the motors allow: each wheel still turning
    /// gets the opposite of its speed (plug braking: the motor's lag then crosses zero in
    /// ln 2 of its time constant instead of decaying to it), a wheel nearly at rest gets 0.
    fn braking_words(&mut self) -> Vec<u16> {
        let speeds: Vec<Option<f64>> =
            self.odometry.unwrappers().iter().map(|u| u.state().map(|s| s.speed_rad_s)).collect();
        self.controllers
            .iter_mut()
            .zip(speeds)
            .map(|(c, speed)| match speed {
                Some(s) if s.abs() > Self::BRAKE_BELOW_RAD_S => c.open_loop(-s),
                _ => {
                    c.reset();
                    0
                }
            })
            .collect()
    }

    /// Takes the robot's wheel readings while the wheels must stand (the emergency stop): the
    /// odometry keeps tracking, the speed loops forget what they had built up, and every wheel
    /// is braked to rest and then held at a moving speed of zero.
    pub fn hold(&mut self, readings: &WheelReadings) -> WheelCommands {
        let (mut command, _) = self.command(readings, &BodyTwist::default());
        command.moving_speed_raw = self.braking_words();
        command
    }

    /// The braking command now, from the last wheel speeds the odometry knows (no readings
    /// needed: the emergency stop does not wait for the next ones).
    pub fn stop_now(&mut self, stamp: Stamp) -> WheelCommands {
        let words = self.braking_words();
        WheelCommands {
            robot_id: self.id,
            incarnation: self.incarnation,
            message_id: self.counter.next_id(),
            stamp,
            moving_speed_raw: words,
        }
    }

    /// Takes the robot's wheel readings and the twist wanted now; returns the wheel command to
    /// send and the odometry step the readings gave.
    pub fn command(&mut self, readings: &WheelReadings, twist: &BodyTwist) -> (WheelCommands, Option<OdometryStep>) {
        let t = readings.stamp.as_secs_f64();
        let dt = self.last_stamp.map_or(0.0, |last| t - last);
        self.last_stamp = Some(t);
        // The odometry runs the wheels' unwrappers; each wheel's own speed estimate closes its
        // loop (a wheel not tracked yet, say stopped in its blind zone, runs open loop).
        // (The sim's readings are in order and complete, so an update error cannot happen.)
        let step = self.odometry.update(readings).ok().flatten();
        let measured: Vec<Option<f64>> =
            self.odometry.unwrappers().iter().map(|u| u.state().map(|s| s.speed_rad_s)).collect();
        let targets = self.drive.inverse(twist);
        let words = self
            .controllers
            .iter_mut()
            .zip(targets.iter().zip(&measured))
            .map(|(c, (&target, speed))| match speed {
                Some(speed) if dt > 0.0 => c.step(target, *speed, dt),
                _ => c.open_loop(target),
            })
            .collect();
        let command = WheelCommands {
            robot_id: self.id,
            incarnation: self.incarnation,
            message_id: self.counter.next_id(),
            stamp: readings.stamp,
            moving_speed_raw: words,
        };
        (command, step)
    }
}
