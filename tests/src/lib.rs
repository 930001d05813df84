//! Multi-process integration tests that start the real binaries on loopback Zenoh, and the small
//! helpers they share: free loopback endpoints, child processes that are always reaped, and the
//! Zenoh command-line flags of our test binaries.
#![warn(missing_docs)]

pub mod liveliness;
pub mod net;
pub mod process;
pub mod zenoh_args;
