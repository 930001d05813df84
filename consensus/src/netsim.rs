//! A deterministic simulation of the swarm's protocol: task nodes on a seeded network that
//! loses, duplicates, delays and reorders messages, partitions and heals, and crashes and
//! restarts robots; abstract robot bodies that reach their slot after driving long enough; and
//! the safety checks over the whole run. `consensus-sim` runs it for many seeds.

use std::cmp::Reverse;
use std::collections::{BTreeMap, BinaryHeap};

use swarm_protocols::Stamp;

use crate::task::{Command, Id, Message, Persistent, TaskConfig, TaskNode};

/// What a run looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunConfig {
    /// Robots in the swarm.
    pub robots: usize,
    /// Probability that a delivery is lost.
    pub loss: f64,
    /// Faults on: duplicates, delays, reordering, partitions, crashes.
    pub faults: bool,
    /// Seed.
    pub seed: u64,
    /// Every fault ends by this time, milliseconds.
    pub faults_end_ms: u64,
    /// Give up at this time, milliseconds.
    pub deadline_ms: u64,
    /// Driving this long (in total) brings a robot to its slot, milliseconds.
    pub travel_ms: u64,
    /// Message delay without faults, milliseconds.
    pub base_delay_ms: u64,
    /// This long after the first command of the run (mid-task: the robots are driving) the
    /// master (the robot commanding, else the lowest that thinks itself master) dies for good,
    /// and every other robot sees its liveliness token vanish, milliseconds.
    pub kill_master_after_command_ms: Option<u64>,
}

impl RunConfig {
    /// A run with the defaults for `robots`, `loss`, `faults`, `seed`.
    pub fn new(robots: usize, loss: f64, faults: bool, seed: u64) -> Self {
        RunConfig {
            robots,
            loss,
            faults,
            seed,
            faults_end_ms: 8_000,
            deadline_ms: 120_000,
            travel_ms: 2_000,
            base_delay_ms: 5,
            kill_master_after_command_ms: None,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunReport {
    /// Safety violations, described.
    pub violations: Vec<String>,
    /// Every robot knows the formation complete, under one master, by the deadline.
    pub completed: bool,
    /// From the last fault's end (or the detection, without faults) to completion, ms.
    pub convergence_ms: Option<u64>,
    /// From the detection to the first master elected, ms.
    pub election_ms: Option<u64>,
    /// Message rounds of the first election: from the winner's first `task` to its
    /// `task_successful`, counted by causal depth.
    pub election_rounds: Option<u32>,
    /// Messages sent.
    pub messages: u64,
    /// The final master.
    pub master: Option<Id>,
    /// The master killed for good (`RunConfig::kill_master_at_ms`).
    pub killed: Option<Id>,
    /// Its term.
    pub term: u64,
    /// Every state change any robot made.
    pub transitions: std::collections::BTreeSet<(crate::task::State, crate::task::State)>,
}

#[derive(Debug, Clone, PartialEq, Eq, PartialOrd, Ord)]
enum Event {
    Tick(usize),
    Deliver(usize, usize),
    Crash(usize),
    Restart(usize),
    Partition(u64),
    Heal,
    KillMaster,
}

struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    fn uniform(&mut self) -> f64 {
        (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next() % n.max(1)
    }
    fn chance(&mut self, p: f64) -> bool {
        self.uniform() < p
    }
}

struct Body {
    driven_ms: u64,
    driving: Option<(Id, u64)>,
    since_ms: u64,
}

/// Runs one seeded simulation.
pub fn run(config: &RunConfig, task: &TaskConfig) -> RunReport {
    let mut rng = Rng(config.seed ^ 0x00c0_ffee);
    let n = config.robots.max(1);
    let ids: Vec<Id> = (1..=n as Id).collect();
    let mut disks: Vec<Persistent> = vec![Persistent::default(); n];
    let mut nodes: Vec<Option<TaskNode>> =
        ids.iter().map(|&id| Some(TaskNode::new(id, &ids, *task, Persistent::default(), Stamp(0)))).collect();
    let mut bodies: Vec<Body> = (0..n).map(|_| Body { driven_ms: 0, driving: None, since_ms: 0 }).collect();
    let mut queue: BinaryHeap<Reverse<(u64, u64, Event)>> = BinaryHeap::new();
    let mut in_flight: Vec<Option<Message>> = Vec::new();
    let mut seq = 0u64;
    let mut push = |queue: &mut BinaryHeap<Reverse<(u64, u64, Event)>>, at: u64, event: Event| {
        seq += 1;
        queue.push(Reverse((at, seq, event)));
    };
    for i in 0..n {
        push(&mut queue, 10 + rng.below(10), Event::Tick(i));
    }
    // Faults: partitions and crashes, all over by faults_end_ms.
    let mut last_fault_end = 0;
    if config.faults {
        for _ in 0..1 + rng.below(2) {
            let start = 200 + rng.below(config.faults_end_ms / 2);
            let length = 300 + rng.below(2_000);
            let end = (start + length).min(config.faults_end_ms);
            push(&mut queue, start, Event::Partition(rng.next()));
            push(&mut queue, end, Event::Heal);
            last_fault_end = last_fault_end.max(end);
        }
        for _ in 0..rng.below(3) {
            let who = rng.below(n as u64) as usize;
            let start = 100 + rng.below(config.faults_end_ms / 2);
            let end = (start + 200 + rng.below(2_000)).min(config.faults_end_ms);
            push(&mut queue, start, Event::Crash(who));
            push(&mut queue, end, Event::Restart(who));
            last_fault_end = last_fault_end.max(end);
        }
    }
    // Robots dead for good.
    let mut departed = vec![false; n];
    let mut kill_scheduled = false;
    // One to three robots' detectors see the object within the same 10 ms, from 50 ms on
    // (several robots seeing it at once must not split the vote).
    let mut detectors: Vec<(u64, usize)> = (0..1 + rng.below(3.min(n as u64)))
        .map(|k| (50 + rng.below(10) * u64::from(k > 0), rng.below(n as u64) as usize))
        .collect();
    detectors.sort_unstable();
    let detect_at = 50;
    // The partition in force: a side per robot.
    let mut side: Vec<u64> = vec![0; n];
    let mut report = RunReport::default();
    // Masters that commanded, per term.
    let mut commanders: BTreeMap<u64, Id> = BTreeMap::new();
    // Depth of each candidate's first `task` per term.
    let mut candidacies: BTreeMap<(Id, u64), u32> = BTreeMap::new();
    let mut completed_at = None;
    while let Some(Reverse((now, _, event))) = queue.pop() {
        if now > config.deadline_ms {
            break;
        }
        while detectors.first().is_some_and(|(at, _)| now >= *at) {
            let (_, who) = detectors.remove(0);
            if let Some(node) = nodes[who].as_mut() {
                node.on_object_detected([0.45, 0.2], Stamp::from_millis(now));
            }
        }
        let mut touched: Option<usize> = None;
        match event {
            Event::Tick(i) => {
                if let Some(node) = nodes[i].as_mut() {
                    // The body: driving brings it to its slot.
                    let body = &mut bodies[i];
                    if body.driving.is_some() {
                        body.driven_ms += now.saturating_sub(body.since_ms);
                    }
                    body.since_ms = now;
                    node.on_arrived(body.driven_ms >= config.travel_ms, Stamp::from_millis(now));
                    node.on_tick(Stamp::from_millis(now));
                    touched = Some(i);
                }
                push(&mut queue, now + 10, Event::Tick(i));
            }
            Event::Deliver(to, slot) => {
                if let (Some(node), Some(message)) = (nodes[to].as_mut(), in_flight[slot].as_ref()) {
                    node.on_message(message, Stamp::from_millis(now));
                    touched = Some(to);
                }
            }
            Event::Crash(i) => {
                if let Some(node) = nodes[i].take() {
                    disks[i] = node.persistent().clone();
                }
                bodies[i].driving = None;
            }
            Event::Restart(i) => {
                if nodes[i].is_none() && !departed[i] {
                    let mut node = TaskNode::new(ids[i], &ids, *task, disks[i].clone(), Stamp::from_millis(now));
                    // Its peer table never sees the dead robots' tokens: they are out.
                    for (&id, _) in ids.iter().zip(&departed).filter(|(_, &gone)| gone) {
                        node.on_peer_departed(id, true);
                    }
                    nodes[i] = Some(node);
                }
            }
            Event::Partition(bits) => {
                // Two sides, each robot by a bit; never everyone on one side.
                for (i, s) in side.iter_mut().enumerate() {
                    *s = (bits >> (i % 64)) & 1;
                }
                if side.iter().all(|&s| s == side[0]) {
                    side[0] ^= 1;
                }
            }
            Event::Heal => side.iter_mut().for_each(|s| *s = 0),
            Event::KillMaster => {
                let master = nodes
                    .iter()
                    .position(|node| node.as_ref().is_some_and(|n| n.commanding(Stamp::from_millis(now))))
                    .or_else(|| nodes.iter().position(|node| node.as_ref().is_some_and(TaskNode::is_master)));
                last_fault_end = last_fault_end.max(now);
                if master.is_none() && report.killed.is_none() {
                    // No master just now (crashed or stepping down): try again shortly.
                    push(&mut queue, now + 100, Event::KillMaster);
                }
                if let Some(i) = master {
                    nodes[i] = None;
                    departed[i] = true;
                    bodies[i].driving = None;
                    for node in nodes.iter_mut().flatten() {
                        node.on_peer_departed(ids[i], true);
                    }
                    report.killed = Some(ids[i]);
                }
            }
        }
        let Some(i) = touched else { continue };
        let Some(node) = nodes[i].as_mut() else { continue };
        // Keep the persistent state on "disk" as it changes.
        disks[i] = node.persistent().clone();
        report.transitions.extend(node.take_transitions());
        for command in node.take_commands() {
            match command {
                Command::Drive { master, term } => {
                    // A robot obeys only the highest term it has seen.
                    if term != node.term() {
                        report.violations.push(format!(
                            "robot {} drove for term {term} while at term {}",
                            ids[i],
                            node.term()
                        ));
                    }
                    bodies[i].driving = Some((master, term));
                    bodies[i].since_ms = now;
                }
                Command::Stop => bodies[i].driving = None,
            }
        }
        let commanding = node.commanding(Stamp::from_millis(now));
        let term = node.term();
        let messages = node.take_messages();
        for message in messages {
            if let crate::task::Body::PathFollowing { .. } = message.body {
                if let (Some(after), false) = (config.kill_master_after_command_ms, kill_scheduled) {
                    kill_scheduled = true;
                    push(&mut queue, now + after, Event::KillMaster);
                    last_fault_end = last_fault_end.max(now + after);
                }
                match commanders.get(&message.term) {
                    Some(&m) if m != message.from => report
                        .violations
                        .push(format!("term {}: robots {} and {} both commanded", message.term, m, message.from)),
                    _ => {
                        commanders.insert(message.term, message.from);
                    }
                }
                if !commanding {
                    report
                        .violations
                        .push(format!("robot {} commanded term {term} without a majority lease", message.from));
                }
            }
            if let crate::task::Body::Task { .. } = message.body {
                candidacies.entry((message.from, message.term)).or_insert(message.depth);
            }
            if let crate::task::Body::TaskSuccessful { .. } = message.body {
                if report.election_ms.is_none() {
                    report.election_ms = Some(now.saturating_sub(detect_at));
                    // Rounds of the election itself: from the winner's first `task` of the term
                    // to its announcement.
                    let started = candidacies.get(&(message.from, message.term)).copied().unwrap_or(1);
                    report.election_rounds = Some(message.depth + 1 - started);
                }
            }
            report.messages += 1;
            in_flight.push(Some(message));
            let slot = in_flight.len() - 1;
            for to in 0..n {
                if to == i || side[to] != side[i] {
                    continue;
                }
                if rng.chance(config.loss) {
                    continue;
                }
                let copies = if config.faults && rng.chance(0.05) { 2 } else { 1 };
                for _ in 0..copies {
                    let delay = if config.faults { 1 + rng.below(40) } else { config.base_delay_ms };
                    push(&mut queue, now + delay, Event::Deliver(to, slot));
                }
            }
        }
        // Robots driving under different masters at once: a stale master still drives someone.
        let drivers: Vec<Id> = bodies.iter().filter_map(|b| b.driving.map(|(m, _)| m)).collect();
        if let Some(&first) = drivers.first() {
            if drivers.iter().any(|&m| m != first) {
                report.violations.push(format!("at {now} ms robots drive for masters {drivers:?}"));
            }
        }
        // Complete: every robot alive (but those dead for good), done, following one master.
        let living = || nodes.iter().zip(&departed).filter(|(_, &gone)| !gone).map(|(node, _)| node);
        if completed_at.is_none()
            && now >= last_fault_end
            && living().all(|node| node.as_ref().is_some_and(|n| n.done()))
        {
            let masters: Vec<Option<Id>> = living().map(|node| node.as_ref().and_then(|n| n.master())).collect();
            if masters.iter().all(|m| m.is_some() && *m == masters[0]) {
                completed_at = Some(now);
                report.master = masters[0];
                report.term = living().flatten().map(TaskNode::term).max().unwrap_or(0);
                break;
            }
        }
    }
    report.violations.truncate(20);
    report.completed = completed_at.is_some();
    report.convergence_ms = completed_at.map(|t| t.saturating_sub(last_fault_end.max(detect_at)));
    report
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn without_faults_the_first_election_takes_three_rounds_and_the_task_completes() {
        for robots in 3..=9 {
            let report = run(&RunConfig::new(robots, 0.0, false, robots as u64), &TaskConfig::default());
            assert!(report.violations.is_empty(), "{:?}", report.violations);
            assert!(report.completed, "{robots} robots: {report:?}");
            assert_eq!(report.election_rounds, Some(3), "{robots} robots: {report:?}");
            assert_eq!(report.term, 1);
        }
    }

    #[test]
    fn when_the_master_dies_for_good_the_others_elect_another_and_complete_without_it() {
        for seed in 0..300 {
            let robots = 3 + (seed % 7) as usize;
            let (loss, faults) = if seed % 2 == 0 { (0.0, false) } else { (0.3, true) };
            let mut config = RunConfig::new(robots, loss, faults, seed);
            // Mid-task: the robots still driving (travel takes 2 s).
            config.kill_master_after_command_ms = Some(500 + seed % 1_000);
            let report = run(&config, &TaskConfig::default());
            assert!(report.violations.is_empty(), "seed {seed}: {:?}", report.violations);
            let killed = report.killed.expect("a master to kill");
            assert!(report.completed, "seed {seed}, {robots} robots, master {killed} killed: {report:?}");
            assert_ne!(report.master, Some(killed), "seed {seed}");
            assert!(report.term >= 2, "seed {seed}: a new term");
        }
    }

    #[test]
    fn with_loss_and_faults_every_run_ends_safely_and_complete() {
        for seed in 0..300 {
            let robots = 3 + (seed % 7) as usize;
            let report = run(&RunConfig::new(robots, 0.3, true, seed), &TaskConfig::default());
            assert!(report.violations.is_empty(), "seed {seed}: {:?}", report.violations);
            assert!(report.completed, "seed {seed}, {robots} robots: {report:?}");
        }
    }
}
