//! The simulated arena: the world file, robot motion, the LiDAR and encoder models, overhead
//! frame rendering, the world server and the demo launcher.
//!
//! Here so far (issue 3): [`world`] (TOML world files), [`geometry`] (rays, the static scene),
//! [`robot`] (a body: kinematics, slip, motors, contact), [`motor`] and [`encoder`] (the AX-12W
//! in wheel mode), [`lidar`] (the RPLidar S3 model), [`engine`] (the sans-IO simulation),
//! [`script`] (scripted drives), [`logs`] (CARMEN logs and relations), [`record`] (runs written
//! to a folder) and [`rng`] (seeded randomness); the fake serial devices ([`fake_ax12`],
//! [`fake_rplidar`]) and the pseudo-terminals they answer on ([`pty_devices`]).
#![warn(missing_docs)]

pub mod dynamixel_wire;
pub mod encoder;
pub mod engine;
pub mod fake_ax12;
pub mod fake_rplidar;
pub mod geometry;
pub mod lidar;
pub mod logs;
pub mod metrics;
pub mod motor;
pub mod pty_devices;
pub mod record;
pub mod rng;
pub mod robot;
pub mod script;
pub mod world;
