//! The RPLidar S3: revolutions assembled into scans with a time per point in REP-103 (`turns`,
//! sans-IO) and the driver over a serial port (`driver`). The wire codec is
//! `swarm_robot::rplidar`.

pub mod driver;
pub mod turns;
