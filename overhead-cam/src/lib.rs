//! Overhead camera ground truth: it will own ArUco/AprilTag detection, camera calibration, arena
//! registration, parallax-corrected planar marker poses and the ground-truth service (issue 5).
//!
//! Nothing lives here yet; the crate exists so the workspace has its final shape.
#![warn(missing_docs)]
