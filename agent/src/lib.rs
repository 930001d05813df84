//! The per-robot agent: it will own omni-wheel kinematics, encoder handling, LiDAR odometry, EKF
//! fusion, the RPLidar and Dynamixel drivers and the agent runtime (issues 3, 4 and 8).
//!
//! Nothing lives here yet; the crate exists so the workspace has its final shape.
#![warn(missing_docs)]
