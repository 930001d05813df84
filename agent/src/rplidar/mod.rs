//! The RPLidar S3: the serial protocol, sans-IO (`protocol`), revolutions assembled into scans
//! with a time per point in REP-103 (`turns`, sans-IO), and the driver over a serial port
//! (`driver`).

pub mod driver;
pub mod protocol;
pub mod turns;
