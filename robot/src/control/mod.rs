//! Low-level control loops of the robot. Sans-IO.

pub mod twist_drive;
pub mod wheel_speed;

pub use twist_drive::TwistDrive;
pub use wheel_speed::{WheelSpeedConfig, WheelSpeedController};
