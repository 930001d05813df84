//! The per-robot agent: omni-wheel kinematics, encoder handling, LiDAR odometry, EKF fusion,
//! the RPLidar and Dynamixel drivers and the agent runtime.
//!
//! Here so far: [`kinematics`] and [`se2`] (issue 3) and [`encoders`]. Odometry, fusion, the
//! drivers and the runtime come with issues 4 and 8.
#![warn(missing_docs)]

pub mod encoders;
pub mod kinematics;
pub mod se2;
