//! The per-robot agent: omni-wheel kinematics, encoder handling, LiDAR odometry, EKF fusion,
//! the RPLidar and Dynamixel drivers and the agent runtime.
//!
//! Here so far (issue 3): [`kinematics`], [`se2`], [`encoders`], [`control`] (the wheel
//! speed loop) and [`odometry`] (wheel odometry). LiDAR odometry, fusion, the drivers and the
//! runtime come with issues 4 and 8.
#![warn(missing_docs)]

pub mod ax12w;
pub mod control;
pub mod encoders;
pub mod fusion;
pub mod kinematics;
pub mod lidar;
pub mod localizer;
pub mod odometry;
pub mod se2;
