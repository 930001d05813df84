//! LiDAR odometry: each scan deskewed, downsampled and registered to a local voxel map by
//! robust point-to-line ICP, with an adaptive correspondence threshold, a keyframe rule that
//! keeps noise at rest out of the map, and a covariance read off the registration's geometry.
//!
//! The pieces, each sans-IO: [`cloud`] (polar returns → timed points, deskew), [`cell_means`]
//! (downsampling to cell means), [`voxel`] (hashing and the local map), [`normals`] (line
//! directions from a scan's neighbours), [`icp`] (one registration), [`search`] (a heading search for priors far off), [`threshold`] (the adaptive
//! threshold) and [`odometry`] (the per-scan pipeline).

pub mod cell_means;
pub mod cloud;
pub mod cylinders;
pub mod icp;
pub mod normals;
pub mod odometry;
pub mod search;
pub mod threshold;
pub mod voxel;

pub use cloud::{Cloud, TimedPoint};
pub use icp::{IcpConfig, Registration};
pub use odometry::{LidarError, LidarOdometry, LidarOdometryConfig, LidarStep};
pub use threshold::AdaptiveThreshold;
pub use voxel::{MapPoint, VoxelMap};
