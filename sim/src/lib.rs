//! The simulated arena: it will own the world file, robot motion, the LiDAR and encoder models,
//! overhead frame rendering, the world server and the demo launcher (issues 3 and 7).
//!
//! Nothing lives here yet; the crate exists so the workspace has its final shape.
#![warn(missing_docs)]
