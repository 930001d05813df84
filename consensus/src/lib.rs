//! Swarm coordination, sans-IO: it will own the peer table, the task state machine of seed 003,
//! the task-master election, formation and path planning, and path following (issue 6).
//!
//! Nothing lives here yet; the crate exists so the workspace has its final shape.
#![warn(missing_docs)]
