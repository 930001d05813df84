//! What a robot is, with no estimator and no I/O in it: SE(2) and its Jacobians ([`se2`]), the
//! drive kinematics and the body twist ([`kinematics`]), the AX-12W servos' registers
//! ([`ax12w`]), their encoders ([`encoders`]), the wheel loop that turns a twist into
//! moving-speed words ([`control`]) and the wheel odometry the base reports ([`odometry`], as a
//! ROS 2 drive controller reports it), and the wire codecs of the devices: Dynamixel protocol
//! 1.0 ([`dynamixel`]) and the RPLidar S3 ([`rplidar`]).
//!
//! The agent (the estimator) and the simulator (the world) both build on it. It must not import
//! the agent, the simulator, zenoh, tokio or OpenCV: `cargo tree -p swarm-robot` shows none.
#![warn(missing_docs)]

pub mod ax12w;
pub mod control;
pub mod dynamixel;
pub mod encoders;
pub mod kinematics;
pub mod odometry;
pub mod rplidar;
pub mod se2;
