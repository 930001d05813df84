//! Swarm coordination without a central server, sans-IO: events and time in, messages and
//! commands out: [`task`] (the task state machine and the majority election), [`netsim`] (the
//! protocol over a seeded faulty network, for `consensus-sim`), [`modelcheck`] (every
//! interleaving of a small swarm's steps to a bounded depth), [`formation`] (slots around the
//! object and the optimal assignment), [`paths`] (collision-free, time-coordinated paths),
//! [`follow`] (holonomic path following to a body twist), [`peers`] (the peer table) and
//! [`wire`] (the node's messages as the wire's). The agent's `task_loop` joins them for one
//! robot.
//!
//! It takes the wire's types from swarm-protocols (without its bus) and must not import the
//! agent, zenoh, tokio or a clock: time comes in as a `Stamp`.
#![warn(missing_docs)]

pub mod follow;
pub mod formation;
pub mod modelcheck;
pub mod netsim;
pub mod paths;
pub mod peers;
pub mod task;
pub mod wire;
