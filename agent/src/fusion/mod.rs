//! Fusion: an EKF over the pose and body velocity in the map frame, predicted with wheel
//! odometry and updated with LiDAR odometry and overhead ground truth, with delayed
//! measurements applied at their capture time and every rejected input counted by reason.
//!
//! [`gate`] validates covariances and gates innovations, [`ekf`] holds the filter's algebra,
//! [`timeline`] the history that replays late measurements, and [`Fusion`] is the whole.

pub mod ekf;
pub mod gate;
pub mod timeline;

pub use ekf::{Ekf, Estimate};
pub use gate::{Rejection, Rejections};
pub use timeline::Accepted;
pub use timeline::{Fusion, FusionConfig, WheelModel};
