//! The simulated arena: the world file, robot motion, the LiDAR and encoder models, overhead
//! frame rendering, the world server and the demo launcher.
//!
//! Here so far (issue 3, in progress): [`world`] (TOML world files), [`geometry`] (ray
//! casting), [`lidar`] (the RPLidar S3 model), [`motor`] and [`encoder`] (the AX-12W in wheel
//! mode) and [`rng`] (seeded randomness).
#![warn(missing_docs)]

pub mod encoder;
pub mod engine;
pub mod geometry;
pub mod lidar;
pub mod logs;
pub mod motor;
pub mod record;
pub mod rng;
pub mod robot;
pub mod script;
pub mod world;
