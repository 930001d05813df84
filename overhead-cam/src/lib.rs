//! Overhead camera ground truth: ArUco/AprilTag detection, camera calibration, arena
//! registration, parallax-corrected planar marker poses, the renderer that stands in for the
//! camera in the simulator and the tests, and the ground-truth service.
//!
//! It takes the wire's types from swarm-protocols and SE(2) from swarm-robot; it must not import
//! the agent or the simulator.
#![warn(missing_docs)]

pub mod baselines;
pub mod calibration;
pub mod camera;
pub mod cv;
pub mod detect;
pub mod effects;
pub mod eval;
pub mod gate;
pub mod image;
pub mod lens;
pub mod marker_history;
pub mod pipeline;
pub mod planar;
pub mod profile;
pub mod registration;
pub mod render;
pub mod rig;
pub mod service;
pub mod shutter;
pub mod sim_camera;
pub mod tracker;
