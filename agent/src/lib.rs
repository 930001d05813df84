//! The per-robot agent: omni-wheel kinematics, encoder handling, LiDAR odometry, EKF fusion,
//! the RPLidar and Dynamixel drivers and the agent runtime.
//!
//! Here so far: [`kinematics`], [`se2`], [`encoders`], [`control`] (the wheel speed loop),
//! [`odometry`] (wheel odometry), [`lidar`] (LiDAR odometry and the cylinder detector),
//! [`fusion`] (the EKF), [`localizer`] (one robot's pipeline), [`task_loop`] (its part in the
//! swarm's task) and the `swarm-agent` binary for the simulator. The RPLidar and Dynamixel
//! drivers come with issue 8.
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
pub mod task_loop;
