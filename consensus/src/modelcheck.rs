//! Exhaustive exploration of a small swarm's protocol: every interleaving, up to a bounded
//! depth, of the real task nodes' steps (each robot's clock advancing a tick at a time, on its
//! own), every in-flight message delivered in any order or lost, and one robot crashing and
//! restarting from its state file (or, with `amnesia`, without it). States are told apart by a
//! hash of the whole world, nodes included. Safety: no term ever has two robots sending
//! `path_following`.

use std::collections::hash_map::DefaultHasher;
use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::hash::{Hash, Hasher};

use swarm_protocols::Stamp;

use crate::task::{Body, Id, Message, Mutation, Persistent, TaskConfig, TaskNode};

/// What to explore.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ModelConfig {
    /// Robots in the swarm.
    pub robots: usize,
    /// How many of them see the object at the start (the lowest ids), and so stand.
    pub candidates: usize,
    /// Steps explored from the start.
    pub max_depth: usize,
    /// A message in flight may be lost.
    pub loss: bool,
    /// One robot may crash once and restart.
    pub crash: bool,
    /// The restart loses the state file.
    pub amnesia: bool,
    /// A robot's clock advances this much per tick, milliseconds.
    pub tick_ms: u64,
    /// A deliberate break of the protocol.
    pub mutation: Mutation,
}

/// What the exploration found.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelReport {
    /// Distinct states reached.
    pub states: u64,
    /// The depth every path was explored to.
    pub depth: usize,
    /// The first violation found, with the steps that led to it.
    pub violation: Option<(String, Vec<String>)>,
}

#[derive(Debug, Clone)]
struct World {
    nodes: Vec<Option<TaskNode>>,
    disks: Vec<Option<Persistent>>,
    clocks: Vec<u64>,
    in_flight: Vec<(usize, Message)>,
    crash_left: bool,
    commanders: BTreeMap<u64, BTreeSet<Id>>,
}

impl World {
    fn key(&self) -> u64 {
        let mut flight: Vec<String> = self.in_flight.iter().map(|m| format!("{m:?}")).collect();
        flight.sort_unstable();
        let mut hasher = DefaultHasher::new();
        format!(
            "{:?}|{:?}|{:?}|{flight:?}|{}|{:?}",
            self.nodes, self.disks, self.clocks, self.crash_left, self.commanders
        )
        .hash(&mut hasher);
        hasher.finish()
    }

    /// After robot `i` acted: its state file, what it sent (to every other robot alive), what
    /// it commanded. Returns a violation, if any.
    fn settle(&mut self, i: usize) -> Option<String> {
        let node = self.nodes[i].as_mut()?;
        if let Some(state) = node.durable_state() {
            self.disks[i] = Some(state.clone());
        }
        node.take_commands();
        node.take_transitions();
        let messages = node.take_messages();
        let mut violation = None;
        for message in messages {
            if let Body::PathFollowing { .. } = message.body {
                let senders = self.commanders.entry(message.term).or_default();
                senders.insert(message.from);
                if senders.len() > 1 {
                    violation = Some(format!("term {}: robots {senders:?} both sent path_following", message.term));
                }
            }
            for to in 0..self.nodes.len() {
                if to != i && self.nodes[to].is_some() {
                    self.in_flight.push((to, message.clone()));
                }
            }
        }
        violation
    }
}

/// Explores the protocol breadth first up to `config.max_depth` steps.
pub fn explore(config: &ModelConfig, task: &TaskConfig) -> ModelReport {
    let ids: Vec<Id> = (1..=config.robots as Id).collect();
    let mut start = World {
        nodes: ids
            .iter()
            .map(|&id| {
                Some(
                    TaskNode::new(id, &ids, *task, Some(Persistent::default()), Stamp(0))
                        .with_mutation(config.mutation),
                )
            })
            .collect(),
        disks: vec![Some(Persistent::default()); config.robots],
        clocks: vec![0; config.robots],
        in_flight: Vec::new(),
        crash_left: config.crash,
        commanders: BTreeMap::new(),
    };
    for i in 0..config.candidates.min(config.robots) {
        if let Some(node) = start.nodes[i].as_mut() {
            node.on_object_detected([0.45, 0.2], Stamp(0));
        }
        start.settle(i);
    }
    let mut seen = HashSet::from([start.key()]);
    let mut frontier = vec![(start, Vec::<String>::new())];
    let mut report = ModelReport::default();
    for depth in 0..config.max_depth {
        let mut next = Vec::new();
        for (world, trace) in &frontier {
            for (step, (successor, violation)) in successors(world, config, task, &ids) {
                let mut trace = trace.clone();
                trace.push(step);
                if let Some(violation) = violation {
                    report.violation = Some((violation, trace));
                    report.states = seen.len() as u64;
                    report.depth = depth + 1;
                    return report;
                }
                if seen.insert(successor.key()) {
                    next.push((successor, trace));
                }
            }
        }
        report.depth = depth + 1;
        frontier = next;
        if frontier.is_empty() {
            break;
        }
    }
    report.states = seen.len() as u64;
    report
}

type Successor = (World, Option<String>);

fn successors(world: &World, config: &ModelConfig, task: &TaskConfig, ids: &[Id]) -> Vec<(String, Successor)> {
    let mut out = Vec::new();
    for (k, (to, message)) in world.in_flight.iter().enumerate() {
        let mut w = world.clone();
        w.in_flight.remove(k);
        let now = Stamp::from_millis(w.clocks[*to]);
        if let Some(node) = w.nodes[*to].as_mut() {
            node.on_message(message, now);
        }
        let violation = w.settle(*to);
        out.push((
            format!("robot {} handles {:?} of robot {} (term {})", to + 1, message.body, message.from, message.term),
            (w, violation),
        ));
        if config.loss {
            let mut w = world.clone();
            w.in_flight.remove(k);
            out.push((format!("lost: {:?} of robot {} to robot {}", message.body, message.from, to + 1), (w, None)));
        }
    }
    for i in 0..world.nodes.len() {
        let mut w = world.clone();
        w.clocks[i] += config.tick_ms;
        let now = Stamp::from_millis(w.clocks[i]);
        match w.nodes[i].as_mut() {
            Some(node) => {
                node.on_tick(now);
                let violation = w.settle(i);
                out.push((format!("robot {} ticks to {} ms", i + 1, w.clocks[i]), (w, violation)));
            }
            None => {
                // A crashed robot comes back from its state file (or without one).
                let disk = if config.amnesia { None } else { w.disks[i].clone() };
                w.nodes[i] = Some(TaskNode::new(ids[i], ids, *task, disk, now).with_mutation(config.mutation));
                out.push((format!("robot {} restarts", i + 1), (w, None)));
            }
        }
        if world.crash_left && world.nodes[i].is_some() {
            let mut w = world.clone();
            w.crash_left = false;
            w.nodes[i] = None;
            w.in_flight.retain(|(to, _)| *to != i);
            if config.amnesia {
                w.disks[i] = None;
            }
            out.push((format!("robot {} crashes", i + 1), (w, None)));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Depth 6 takes 17 s and 1.1 GB here; depth 7, 147 s and 7.7 GB (docs/ACCURACY.md).
    fn config(mutation: Mutation) -> ModelConfig {
        ModelConfig {
            robots: 3,
            candidates: 2,
            max_depth: 6,
            loss: true,
            crash: true,
            amnesia: false,
            tick_ms: 100,
            mutation,
        }
    }

    #[test]
    fn three_robots_two_candidates_loss_and_a_crash_never_have_two_masters() {
        let report = explore(&config(Mutation::None), &TaskConfig::default());
        println!("{} states to depth {}", report.states, report.depth);
        assert!(report.violation.is_none(), "{:?}", report.violation);
        // 278,495 states when measured: the bound catches an exploration that went shallow.
        assert!(report.states >= 200_000, "{report:?}");
    }

    #[test]
    fn the_model_check_catches_a_robot_that_votes_twice() {
        let report = explore(&config(Mutation::VoteTwice), &TaskConfig::default());
        let (violation, trace) = report.violation.expect("a violation");
        println!("{violation} after {} steps:\n{}", trace.len(), trace.join("\n"));
        assert!(violation.contains("both sent path_following"));
    }
}
