//! The per-robot agent: omni-wheel kinematics, encoder handling, LiDAR odometry, EKF fusion,
//! the RPLidar and Dynamixel drivers and the agent runtime.
//!
//! Here so far: [`kinematics`], [`se2`], [`encoders`], [`control`] (the wheel speed loop),
//! [`odometry`] (wheel odometry), [`lidar`] (LiDAR odometry and the cylinder detector),
//! [`fusion`] (the EKF), [`localizer`] (one robot's pipeline), [`task_loop`] (its part in the
//! swarm's task), the drivers of the real robot's devices ([`rplidar`], [`dynamixel`], over
//! [`serial`] ports) and the `swarm-agent` binary.
#![warn(missing_docs)]

pub mod ax12w;
pub mod control;
pub mod dynamixel;
pub mod encoders;
pub mod fusion;
pub mod kinematics;
pub mod lidar;
pub mod localizer;
pub mod odometry;
pub mod rplidar;
pub mod se2;
pub mod serial;
pub mod task_loop;
