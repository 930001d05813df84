//! Swarm coordination without a central server, sans-IO: events and time in, messages and
//! commands out. Here so far (issue 6): [`formation`] (slots around the object and the optimal
//! assignment of robots to them) and [`paths`] (collision-free, time-coordinated paths through
//! the arena) and [`follow`] (holonomic path following to a body twist). The peer table, the task
//! state machine and the election come next.
#![warn(missing_docs)]

pub mod follow;
pub mod formation;
pub mod netsim;
pub mod paths;
pub mod task;
