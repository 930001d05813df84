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

    /// When the wheel odometry's frame started (`None` until every wheel is tracked).
    pub fn odometry_origin(&self) -> Option<Stamp> {
        self.odometry.origin()
    }

    /// Takes the robot's wheel readings and the twist wanted now; returns the wheel command to
    /// send and the odometry step the readings gave.
    pub fn command(&mut self, readings: &WheelReadings, twist: &BodyTwist) -> (WheelCommands, Option<OdometryStep>) {
        let t = readings.stamp_ns.as_nanos() as f64 * 1e-9;
        let dt = self.last_stamp.map_or(0.0, |last| t - last);
        self.last_stamp = Some(t);
        // The odometry runs the wheels' unwrappers; each wheel's own speed estimate closes its
        // loop (a wheel not tracked yet, say stopped in its blind zone, runs open loop).
        // (The sim's readings are in order and complete, so an update error cannot happen.)
        let step = self.odometry.update(readings).ok().flatten();
        let measured: Vec<Option<f64>> = self.odometry.unwrappers().iter().map(|u| u.state().map(|s| s.speed_rad_s)).collect();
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
            stamp_ns: readings.stamp_ns,
            moving_speed_raw: words,
        };
        (command, step)
    }
}
