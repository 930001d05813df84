//! The RPLidar S3, sans-IO: the serial protocol (`protocol`). The serial transport that turns
//! the stream into Scan messages with a time per point comes with issue 8.

pub mod protocol;
