//! The messages of the protocol: the swarm's own (probes, ground truth, task messages) and the
//! simulator's streams.

pub mod sim;
pub mod swarm;
