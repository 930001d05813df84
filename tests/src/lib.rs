//! Multi-process integration tests that start the real binaries on loopback Zenoh.
