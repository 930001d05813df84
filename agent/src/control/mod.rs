//! Low-level control loops of the robot. Sans-IO.

pub mod wheel_speed;

pub use wheel_speed::{WheelSpeedConfig, WheelSpeedController};
