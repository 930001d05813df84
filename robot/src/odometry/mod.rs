//! Wheel odometry: how far the robot moved by its wheels, in its `odom` frame, as the base
//! reports it. Sans-IO.

pub mod traction;
pub mod wheel;

pub use wheel::{OdometryStep, WheelOdometry, WheelOdometryConfig, WheelOdometryError};
