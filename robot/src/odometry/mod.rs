//! Odometry: how far the robot moved, from its wheels (and, with issue 4, from its LiDAR).
//! Sans-IO.

pub mod wheel;

pub use wheel::{OdometryStep, WheelOdometry, WheelOdometryConfig, WheelOdometryError};
