//! A deterministic simulation of the swarm's protocol: task nodes on a seeded network that
//! loses, duplicates, delays (with a heavy tail) and reorders messages, cuts links both ways and
//! one way and delivers what crossed them late; robots whose clocks run at their own rates,
//! whose processes stall, crash and restart with or without their state file; abstract bodies
//! that reach their slot after driving long enough; and a global [`observer`] that judges
//! safety from what happened. `consensus-sim` runs it for many seeds.

pub mod faults;
pub mod observer;

use std::cmp::Reverse;
use std::collections::{BTreeMap, BTreeSet, BinaryHeap};

use swarm_protocols::Stamp;

pub use crate::task::Mutation;
use crate::task::{Body as MessageBody, Command, Id, Message, Persistent, State, TaskConfig, TaskNode};
use faults::{delay_us, Rng};
pub use faults::{Clock, Faults, FAULT_NAMES};
use observer::Observer;
pub use observer::{Violation, ViolationKind};

/// What a run looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunConfig {
    /// Robots in the swarm.
    pub robots: usize,
    /// Probability that a delivery is lost.
    pub loss: f64,
    /// The faults on.
    pub faults: Faults,
    /// Seed.
    pub seed: u64,
    /// Every fault starts before this time, milliseconds (stalls and restarts may end later).
    pub faults_end_ms: u64,
    /// Give up at this time, milliseconds.
    pub deadline_ms: u64,
    /// Driving this long (in total) brings a robot to its slot, milliseconds.
    pub travel_ms: u64,
    /// Message delay without jitter, milliseconds.
    pub base_delay_ms: u64,
    /// A stalled process's wheels stop this long after its last command: the agent's wheel
    /// watchdog runs on the device thread, which keeps running while the task loop stalls
    /// (milliseconds).
    pub wheel_watchdog_ms: u64,
    /// This long after the first command of the run (mid-task: the robots are driving) the
    /// master (the robot commanding, else the lowest that thinks itself master) dies for good,
    /// and every other robot sees its liveliness token vanish, milliseconds.
    pub kill_master_after_command_ms: Option<u64>,
    /// A deliberate break of the protocol (for the checker's tests).
    pub mutation: Mutation,
    /// Keep the steps before the first violation ([`RunReport::trace`]).
    pub trace: bool,
}

impl RunConfig {
    /// A run with the defaults for `robots`, `loss`, `faults`, `seed`.
    pub fn new(robots: usize, loss: f64, faults: Faults, seed: u64) -> Self {
        RunConfig {
            robots,
            loss,
            faults,
            seed,
            faults_end_ms: 8_000,
            deadline_ms: 120_000,
            travel_ms: 2_000,
            base_delay_ms: 5,
            wheel_watchdog_ms: 200,
            kill_master_after_command_ms: None,
            mutation: Mutation::None,
            trace: false,
        }
    }
}

/// What a run did.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct RunReport {
    /// The first safety violations (up to 20).
    pub violations: Vec<Violation>,
    /// Every safety violation, counted by kind.
    pub violation_counts: BTreeMap<ViolationKind, u64>,
    /// With [`RunConfig::trace`], the steps before the first violation.
    pub trace: Vec<String>,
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
    /// Deliveries held at a cut link and delivered after it healed.
    pub late_deliveries: u64,
    /// Restarts, and those of them without the state file.
    pub restarts: (u32, u32),
    /// Process stalls.
    pub stalls: u32,
    /// Crashes right after a vote in a contested term.
    pub crashes_after_vote: u32,
    /// The final master.
    pub master: Option<Id>,
    /// The master killed for good (`RunConfig::kill_master_after_command_ms`).
    pub killed: Option<Id>,
    /// Its term.
    pub term: u64,
    /// Every state change any robot made.
    pub transitions: BTreeSet<(State, State)>,
}

impl RunReport {
    /// Safety violations in all.
    pub fn violation_total(&self) -> u64 {
        self.violation_counts.values().sum()
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
enum Event {
    Tick(usize),
    Deliver(usize, usize),
    Detect(usize),
    Crash(usize, bool),
    Restart(usize),
    Partition(u64),
    Heal,
    Cut(usize, usize),
    Restore(usize, usize),
    StallStart(usize, u64),
    StallEnd(usize),
    Watchdog(usize),
    KillMaster,
}

/// What a robot's step handles.
#[derive(Debug, Clone, Copy)]
enum Input {
    Tick,
    Message(usize),
    Detect,
}

/// A robot's wheels: driving brings it to its slot.
#[derive(Debug, Default)]
struct Wheels {
    driven_us: u64,
    /// The master it drives for, as last commanded.
    driving: Option<Id>,
    /// Stopped by the wheel watchdog while the process stalls, until its loop's next step.
    held: bool,
    since_us: u64,
}

impl Wheels {
    fn moving(&self) -> Option<Id> {
        self.driving.filter(|_| !self.held)
    }

    fn account(&mut self, t_us: u64) {
        if self.moving().is_some() {
            self.driven_us += t_us.saturating_sub(self.since_us);
        }
        self.since_us = t_us;
    }
}

#[derive(Debug)]
struct Robot {
    id: Id,
    node: Option<TaskNode>,
    /// The state file; `None` once lost.
    disk: Option<Persistent>,
    clock: Clock,
    stalled_until: Option<u64>,
    backlog: Vec<Input>,
    tick_due: bool,
    wheels: Wheels,
    /// Dead for good.
    departed: bool,
}

/// Where the object is.
const OBJECT: [f64; 2] = [0.45, 0.2];
/// The robots' tick, milliseconds of their own clocks.
const TICK_MS: u64 = 10;

struct Sim<'a> {
    config: &'a RunConfig,
    task: &'a TaskConfig,
    rng: Rng,
    ids: Vec<Id>,
    robots: Vec<Robot>,
    queue: BinaryHeap<Reverse<(u64, u64, Event)>>,
    seq: u64,
    in_flight: Vec<Message>,
    side: Vec<u64>,
    cut: BTreeSet<(usize, usize)>,
    held: Vec<(usize, usize, usize)>,
    observer: Observer,
    report: RunReport,
    candidacies: BTreeMap<(Id, u64), u32>,
    kill_scheduled: bool,
    /// The crash after a vote is still to come this run.
    crash_after_vote: bool,
    last_fault_end_us: u64,
}

impl Sim<'_> {
    fn push(&mut self, at_us: u64, event: Event) {
        self.seq += 1;
        self.queue.push(Reverse((at_us, self.seq, event)));
    }

    fn local(&self, i: usize, t_us: u64) -> Stamp {
        Stamp(self.robots[i].clock.local_ns(t_us))
    }

    fn link_up(&self, from: usize, to: usize) -> bool {
        self.side[from] == self.side[to] && !self.cut.contains(&(from, to))
    }

    /// Hands `input` to robot `i` at `t_us`, unless it is dead (dropped) or stalled (queued).
    fn step(&mut self, i: usize, t_us: u64, input: Input) {
        if self.robots[i].node.is_none() {
            return;
        }
        if self.robots[i].stalled_until.is_some() {
            match input {
                Input::Tick => self.robots[i].tick_due = true,
                other => self.robots[i].backlog.push(other),
            }
            return;
        }
        let now = self.local(i, t_us);
        let id = self.ids[i];
        let travel_us = self.config.travel_ms * 1_000;
        let mut handling = None;
        let robot = &mut self.robots[i];
        let Some(node) = robot.node.as_mut() else { return };
        match input {
            Input::Tick => {
                robot.wheels.account(t_us);
                node.on_arrived(robot.wheels.driven_us >= travel_us, now);
                node.on_tick(now);
                // The loop's step commands the wheels again (a watchdog's stop ends here).
                robot.wheels.held = false;
            }
            Input::Message(slot) => {
                handling = Some(slot);
                node.on_message(&self.in_flight[slot], now);
            }
            Input::Detect => {
                // The agent's detector hands it over within a step; what it sends leaves at the
                // robot's next step.
                node.on_object_detected(OBJECT, now);
                return;
            }
        }
        if let Some(slot) = handling {
            self.observer.handled(id, slot, t_us);
        }
        self.after_step(i, t_us, handling);
    }

    /// What a step produced: the state file written, then the wheels commanded and the
    /// messages sent (so a crash between two events never loses what was sent).
    fn after_step(&mut self, i: usize, t_us: u64, handling: Option<usize>) {
        let id = self.ids[i];
        let robot = &mut self.robots[i];
        let Some(node) = robot.node.as_mut() else { return };
        if let Some(state) = node.durable_state() {
            robot.disk = Some(state.clone());
        }
        self.report.transitions.extend(node.take_transitions());
        let commands = node.take_commands();
        let messages = node.take_messages();
        robot.wheels.account(t_us);
        for command in &commands {
            match *command {
                Command::Drive { master, .. } => robot.wheels.driving = Some(master),
                Command::Stop => robot.wheels.driving = None,
            }
        }
        // A vote granted in a term with two candidates (as their `task`s left so far).
        let contested = |term: u64| self.candidacies.keys().filter(|(_, t)| *t == term).count() >= 2;
        let voted = messages.iter().find_map(|m| match m.body {
            MessageBody::Vote { candidate, granted: true, .. } if contested(m.term) => Some((candidate, m.term)),
            _ => None,
        });
        let mut sent = Vec::with_capacity(messages.len());
        for message in messages {
            sent.push(self.send(i, t_us, handling, message));
        }
        if let Some((candidate, term)) = voted.filter(|_| self.crash_after_vote) {
            self.crash_after_vote = false;
            // The vote has left; the process dies before its next step. Meanwhile the other
            // candidates of the term stop hearing the one it voted for, so they keep asking.
            let amnesia = self.config.faults.amnesia && self.rng.chance(1.0 / 3.0);
            self.report.crashes_after_vote += 1;
            let back = t_us + (50 + self.rng.below(150)) * 1_000;
            self.push(t_us + 1, Event::Crash(i, amnesia));
            self.push(back, Event::Restart(i));
            let heal = t_us + (300 + self.rng.below(700)) * 1_000;
            let others: Vec<Id> =
                self.candidacies.keys().filter(|(c, t)| *t == term && *c != candidate).map(|(c, _)| *c).collect();
            let (from, index) = (candidate as usize - 1, |id: Id| id as usize - 1);
            for other in others {
                self.push(t_us + 1, Event::Cut(from, index(other)));
                self.push(heal, Event::Restore(from, index(other)));
            }
            self.last_fault_end_us = self.last_fault_end_us.max(back).max(heal);
        }
        self.observer.commands(id, t_us, handling, &sent, &commands);
        self.observe_bodies(t_us);
    }

    fn observe_bodies(&mut self, t_us: u64) {
        let driving: Vec<(Id, Option<Id>)> = self.robots.iter().map(|r| (r.id, r.wheels.moving())).collect();
        self.observer.bodies(t_us, &driving);
    }

    fn send(&mut self, i: usize, t_us: u64, handling: Option<usize>, message: Message) -> usize {
        match &message.body {
            MessageBody::PathFollowing { .. } => {
                if let (Some(after), false) = (self.config.kill_master_after_command_ms, self.kill_scheduled) {
                    self.kill_scheduled = true;
                    self.push(t_us + after * 1_000, Event::KillMaster);
                    self.last_fault_end_us = self.last_fault_end_us.max(t_us + after * 1_000);
                }
            }
            MessageBody::Task { .. } => {
                self.candidacies.entry((message.from, message.term)).or_insert(message.depth);
            }
            MessageBody::TaskSuccessful { .. } if self.report.election_ms.is_none() => {
                self.report.election_ms = Some((t_us / 1_000).saturating_sub(DETECT_AT_MS));
                let started = self.candidacies.get(&(message.from, message.term)).copied().unwrap_or(1);
                self.report.election_rounds = Some(message.depth + 1 - started);
            }
            _ => {}
        }
        self.report.messages += 1;
        let slot = self.observer.sent(&message, t_us, handling);
        self.in_flight.push(message);
        let n = self.robots.len();
        for to in 0..n {
            if to == i || self.robots[to].departed || self.rng.chance(self.config.loss) {
                continue;
            }
            let copies = if self.config.faults.duplicates && self.rng.chance(0.05) { 2 } else { 1 };
            for _ in 0..copies {
                if self.link_up(i, to) {
                    let delay = delay_us(&mut self.rng, &self.config.faults, self.config.base_delay_ms);
                    self.push(t_us + delay, Event::Deliver(to, slot));
                } else if self.config.faults.late_delivery {
                    self.held.push((i, to, slot));
                }
            }
        }
        slot
    }

    /// Delivers what was held at links that are up again.
    fn release(&mut self, t_us: u64) {
        let held = std::mem::take(&mut self.held);
        for (from, to, slot) in held {
            if self.link_up(from, to) {
                self.report.late_deliveries += 1;
                let delay = delay_us(&mut self.rng, &self.config.faults, self.config.base_delay_ms);
                self.push(t_us + delay, Event::Deliver(to, slot));
            } else {
                self.held.push((from, to, slot));
            }
        }
    }

    fn note(&mut self, t_us: u64, what: impl FnOnce() -> String) {
        if self.observer.tracing() {
            let line = format!("{:9.1} ms  {}", t_us as f64 / 1e3, what());
            self.observer.note(line);
        }
    }

    fn schedule_faults(&mut self) {
        let faults = self.config.faults;
        let n = self.robots.len() as u64;
        let end_us = self.config.faults_end_ms * 1_000;
        let half_ms = self.config.faults_end_ms / 2;
        let mut last = 0;
        if faults.partitions {
            for _ in 0..1 + self.rng.below(2) {
                let start = (200 + self.rng.below(half_ms)) * 1_000;
                let end = (start + (300 + self.rng.below(2_000)) * 1_000).min(end_us);
                let bits = self.rng.next_u64();
                self.push(start, Event::Partition(bits));
                self.push(end, Event::Heal);
                last = last.max(end);
            }
        }
        self.crash_after_vote = faults.crash_after_vote && self.rng.chance(0.5);
        if faults.crashes {
            for _ in 0..self.rng.below(3) {
                let who = self.rng.below(n) as usize;
                let start = (100 + self.rng.below(half_ms)) * 1_000;
                let end = (start + (200 + self.rng.below(2_000)) * 1_000).min(end_us);
                let amnesia = faults.amnesia && self.rng.chance(1.0 / 3.0);
                self.push(start, Event::Crash(who, amnesia));
                self.push(end, Event::Restart(who));
                last = last.max(end);
            }
        }
        if faults.asymmetric && n >= 2 {
            for _ in 0..self.rng.below(3) {
                let deaf = self.rng.below(n) as usize;
                let unheard = (deaf + 1 + self.rng.below(n - 1) as usize) % n as usize;
                let start = (200 + self.rng.below(half_ms)) * 1_000;
                let end = (start + (300 + self.rng.below(2_000)) * 1_000).min(end_us);
                self.push(start, Event::Cut(unheard, deaf));
                self.push(end, Event::Restore(unheard, deaf));
                last = last.max(end);
            }
        }
        if faults.stalls {
            for _ in 0..self.rng.below(4) {
                let who = self.rng.below(n) as usize;
                let start = (100 + self.rng.below(half_ms)) * 1_000;
                let length = (200 + self.rng.below(faults.stall_max_ms.saturating_sub(200).max(1))) * 1_000;
                self.push(start, Event::StallStart(who, length));
                last = last.max(start + length);
            }
        }
        self.last_fault_end_us = last;
    }

    fn handle(&mut self, t_us: u64, event: Event) {
        match event {
            Event::Tick(i) => {
                if self.robots[i].stalled_until.is_some() {
                    // The tick chain resumes when the stall ends.
                    self.robots[i].tick_due = true;
                    return;
                }
                self.step(i, t_us, Input::Tick);
                let next = t_us + self.robots[i].clock.global_us(TICK_MS);
                self.push(next, Event::Tick(i));
            }
            Event::Deliver(to, slot) => self.step(to, t_us, Input::Message(slot)),
            Event::Detect(i) => self.step(i, t_us, Input::Detect),
            Event::Crash(i, amnesia) => {
                let id = self.ids[i];
                self.note(t_us, move || {
                    format!("robot {id} crashes{}", if amnesia { ", its state file lost" } else { "" })
                });
                let robot = &mut self.robots[i];
                if robot.node.take().is_some() {
                    robot.wheels.account(t_us);
                    robot.wheels.driving = None;
                    robot.wheels.held = false;
                    robot.stalled_until = None;
                    robot.backlog.clear();
                    if amnesia {
                        robot.disk = None;
                    }
                }
                // A tick held back by a stall keeps the chain going for the restarted process.
                if std::mem::take(&mut self.robots[i].tick_due) {
                    let next = t_us + self.robots[i].clock.global_us(TICK_MS);
                    self.push(next, Event::Tick(i));
                }
                self.observe_bodies(t_us);
            }
            Event::Restart(i) => {
                if self.robots[i].node.is_some() || self.robots[i].departed {
                    return;
                }
                let now = self.local(i, t_us);
                let persistent = match self.config.mutation {
                    Mutation::NoPersistence => Some(Persistent::default()),
                    _ => self.robots[i].disk.clone(),
                };
                let amnesia = persistent.is_none();
                self.report.restarts.0 += 1;
                self.report.restarts.1 += u32::from(amnesia);
                let mut node = TaskNode::new(self.ids[i], &self.ids, *self.task, persistent, now)
                    .with_mutation(self.config.mutation);
                // Its peer table never sees the dead robots' tokens: they are out.
                for robot in self.robots.iter().filter(|r| r.departed) {
                    node.on_peer_departed(robot.id, true);
                }
                self.robots[i].node = Some(node);
                let id = self.ids[i];
                self.note(t_us, move || {
                    format!("robot {id} restarts{}", if amnesia { " without its state" } else { "" })
                });
            }
            Event::Partition(bits) => {
                // Two sides, each robot by a bit; never everyone on one side.
                for (i, s) in self.side.iter_mut().enumerate() {
                    *s = (bits >> (i % 64)) & 1;
                }
                if self.side.iter().all(|&s| s == self.side[0]) {
                    self.side[0] ^= 1;
                }
                self.note(t_us, move || format!("partition {bits:#x}"));
            }
            Event::Heal => {
                self.side.iter_mut().for_each(|s| *s = 0);
                self.note(t_us, || "partition heals".to_owned());
                self.release(t_us);
            }
            Event::Cut(from, to) => {
                self.cut.insert((from, to));
                let (deaf, unheard) = (self.ids[to], self.ids[from]);
                self.note(t_us, move || format!("robot {deaf} stops hearing robot {unheard}"));
            }
            Event::Restore(from, to) => {
                self.cut.remove(&(from, to));
                let (deaf, unheard) = (self.ids[to], self.ids[from]);
                self.note(t_us, move || format!("robot {deaf} hears robot {unheard} again"));
                self.release(t_us);
            }
            Event::StallStart(i, length_us) => {
                let robot = &mut self.robots[i];
                if robot.node.is_none() || robot.stalled_until.is_some() {
                    return;
                }
                robot.stalled_until = Some(t_us + length_us);
                self.report.stalls += 1;
                let watchdog = t_us + self.config.wheel_watchdog_ms * 1_000;
                self.push(watchdog, Event::Watchdog(i));
                self.push(t_us + length_us, Event::StallEnd(i));
                let id = self.ids[i];
                self.note(t_us, move || format!("robot {id} stalls for {} ms", length_us / 1_000));
            }
            Event::Watchdog(i) => {
                let robot = &mut self.robots[i];
                if robot.stalled_until.is_some() && robot.wheels.moving().is_some() {
                    robot.wheels.account(t_us);
                    robot.wheels.held = true;
                    self.observe_bodies(t_us);
                }
            }
            Event::StallEnd(i) => {
                if self.robots[i].stalled_until != Some(t_us) {
                    return;
                }
                let id = self.ids[i];
                self.note(t_us, move || format!("robot {id} resumes"));
                let robot = &mut self.robots[i];
                robot.stalled_until = None;
                let backlog = std::mem::take(&mut robot.backlog);
                let tick_due = std::mem::take(&mut robot.tick_due);
                // What queued is handled in one burst; whether the overdue timer or the queued
                // messages come first is the runtime's choice.
                let tick_first = self.rng.chance(0.5);
                if tick_due && tick_first {
                    self.step(i, t_us, Input::Tick);
                }
                for input in backlog {
                    self.step(i, t_us, input);
                }
                if tick_due && !tick_first {
                    self.step(i, t_us, Input::Tick);
                }
                if tick_due {
                    let next = t_us + self.robots[i].clock.global_us(TICK_MS);
                    self.push(next, Event::Tick(i));
                }
                self.observe_bodies(t_us);
            }
            Event::KillMaster => {
                let commanding = |r: &Robot| {
                    let now = Stamp(r.clock.local_ns(t_us));
                    r.node.as_ref().is_some_and(|n| n.commanding(now))
                };
                let master = self
                    .robots
                    .iter()
                    .position(commanding)
                    .or_else(|| self.robots.iter().position(|r| r.node.as_ref().is_some_and(TaskNode::is_master)));
                self.last_fault_end_us = self.last_fault_end_us.max(t_us);
                if master.is_none() && self.report.killed.is_none() {
                    // No master just now (crashed or stepping down): try again shortly.
                    self.push(t_us + 100_000, Event::KillMaster);
                }
                if let Some(i) = master {
                    let gone = self.ids[i];
                    let robot = &mut self.robots[i];
                    robot.node = None;
                    robot.departed = true;
                    robot.wheels.driving = None;
                    for node in self.robots.iter_mut().filter_map(|r| r.node.as_mut()) {
                        node.on_peer_departed(gone, true);
                    }
                    self.report.killed = Some(gone);
                    self.note(t_us, move || format!("master {gone} dies for good"));
                    self.observe_bodies(t_us);
                }
            }
        }
    }

    /// Every robot alive (but those dead for good) is done and follows one master.
    fn complete(&self) -> Option<(Option<Id>, u64)> {
        let living: Vec<&Robot> = self.robots.iter().filter(|r| !r.departed).collect();
        if !living.iter().all(|r| r.node.as_ref().is_some_and(TaskNode::done)) {
            return None;
        }
        let masters: Vec<Option<Id>> = living.iter().map(|r| r.node.as_ref().and_then(TaskNode::master)).collect();
        if !masters.iter().all(|m| m.is_some() && *m == masters[0]) {
            return None;
        }
        let term = living.iter().filter_map(|r| r.node.as_ref()).map(TaskNode::term).max().unwrap_or(0);
        Some((masters[0], term))
    }
}

/// The first detection, milliseconds.
const DETECT_AT_MS: u64 = 50;

/// Runs one seeded simulation.
pub fn run(config: &RunConfig, task: &TaskConfig) -> RunReport {
    let n = config.robots.max(1);
    let ids: Vec<Id> = (1..=n as Id).collect();
    let mut rng = Rng::new(config.seed ^ 0x00c0_ffee);
    let robots = ids
        .iter()
        .map(|&id| Robot {
            id,
            node: None,
            disk: Some(Persistent::default()),
            clock: Clock::TRUE,
            stalled_until: None,
            backlog: Vec::new(),
            tick_due: false,
            wheels: Wheels::default(),
            departed: false,
        })
        .collect();
    let first_ticks: Vec<u64> = (0..n).map(|_| (10 + rng.below(10)) * 1_000).collect();
    let mut sim = Sim {
        config,
        task,
        rng,
        ids: ids.clone(),
        robots,
        queue: BinaryHeap::new(),
        seq: 0,
        in_flight: Vec::new(),
        side: vec![0; n],
        cut: BTreeSet::new(),
        held: Vec::new(),
        observer: Observer::new(BTreeMap::new(), n, task.master_lease_ms, config.trace),
        report: RunReport::default(),
        candidacies: BTreeMap::new(),
        kill_scheduled: false,
        crash_after_vote: false,
        last_fault_end_us: 0,
    };
    for (i, at) in first_ticks.into_iter().enumerate() {
        sim.push(at, Event::Tick(i));
    }
    sim.schedule_faults();
    // One to three robots' detectors see the object within the same 10 ms, from 50 ms on
    // (several robots seeing it at once must not split the vote).
    for k in 0..1 + sim.rng.below(3.min(n as u64)) {
        let at = DETECT_AT_MS + sim.rng.below(10) * u64::from(k > 0);
        let who = sim.rng.below(n as u64) as usize;
        sim.push(at * 1_000, Event::Detect(who));
    }
    // Clocks are drawn last, so that runs without skew draw the same numbers as before.
    let clocks = faults::clocks(&mut sim.rng, &config.faults, n);
    for (robot, clock) in sim.robots.iter_mut().zip(&clocks) {
        robot.clock = *clock;
        let now = Stamp(clock.local_ns(0));
        robot.node =
            Some(TaskNode::new(robot.id, &ids, *task, Some(Persistent::default()), now).with_mutation(config.mutation));
    }
    sim.observer = Observer::new(ids.iter().copied().zip(clocks).collect(), n, task.master_lease_ms, config.trace);
    let deadline_us = config.deadline_ms * 1_000;
    let mut completed_at = None;
    while let Some(Reverse((t_us, _, event))) = sim.queue.pop() {
        if t_us > deadline_us {
            break;
        }
        sim.handle(t_us, event);
        if t_us >= sim.last_fault_end_us {
            if let Some((master, term)) = sim.complete() {
                completed_at = Some(t_us);
                sim.report.master = master;
                sim.report.term = term;
                break;
            }
        }
    }
    let mut report = sim.report;
    let (violations, counts, trace) = sim.observer.finish();
    report.violations = violations;
    report.violation_counts = counts;
    report.trace = trace;
    report.completed = completed_at.is_some();
    let from_us = sim.last_fault_end_us.max(DETECT_AT_MS * 1_000);
    report.convergence_ms = completed_at.map(|t| t.saturating_sub(from_us) / 1_000);
    report
}

#[cfg(test)]
mod tests;
