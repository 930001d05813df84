//! The global observer of a simulated run: it sees, on the simulation's true time, every message
//! sent and handled and every robot's wheels, and judges safety from what happened rather than
//! from what the robots believe. It never asks a node; a lease is judged from the causal chain
//! of requests and answers and the master's own clock.

use std::collections::{BTreeMap, BTreeSet, VecDeque};
use std::fmt;

use crate::task::{Body, Command, Id, Message};

use super::faults::Clock;

/// What went wrong.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ViolationKind {
    /// Two robots sent `path_following` for one term.
    TwoCommanders,
    /// A `path_following` was sent while its master did not hold a majority lease: fewer than a
    /// majority (the master included) had answered a request the master sent within its lease,
    /// measured on the master's clock.
    CommandWithoutLease,
    /// A robot started driving for a master without handling a command of that master's term
    /// (or, for the master itself, without sending one).
    DroveWithoutCommand,
    /// At one instant, robots drove under the commands of two different masters.
    TwoMastersDriving,
}

impl ViolationKind {
    /// Its name in reports.
    pub fn name(self) -> &'static str {
        match self {
            ViolationKind::TwoCommanders => "two_commanders_in_a_term",
            ViolationKind::CommandWithoutLease => "command_without_majority_lease",
            ViolationKind::DroveWithoutCommand => "drove_without_command",
            ViolationKind::TwoMastersDriving => "two_masters_driving_at_once",
        }
    }
}

/// One violation.
#[derive(Debug, Clone, PartialEq)]
pub struct Violation {
    /// Which property.
    pub kind: ViolationKind,
    /// When, milliseconds of true time.
    pub at_ms: f64,
    /// What happened.
    pub detail: String,
}

impl fmt::Display for Violation {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} at {:.1} ms: {}", self.kind.name(), self.at_ms, self.detail)
    }
}

/// A message as the observer saw it leave.
#[derive(Debug, Clone)]
struct Sent {
    from: Id,
    term: u64,
    at_us: u64,
    kind: &'static str,
    /// For a granted vote or a progress: the robot answered and the true send time of the request
    /// it answers (the message being handled when it was sent).
    answers: Option<(Id, u64)>,
    /// For a `path_following`: whether its master held a majority lease when it left.
    leased: bool,
}

/// The observer.
#[derive(Debug)]
pub struct Observer {
    majority: usize,
    master_lease_ns: u64,
    clocks: BTreeMap<Id, Clock>,
    sent: Vec<Sent>,
    commanders: BTreeMap<u64, Id>,
    /// Per master and term, per robot: the latest true send time of a request of the master's
    /// that the robot answered and whose answer the master handled.
    answered: BTreeMap<(Id, u64), BTreeMap<Id, u64>>,
    violations: Vec<Violation>,
    counts: BTreeMap<ViolationKind, u64>,
    /// The last steps, when tracing.
    trace: Option<VecDeque<String>>,
    first_trace: Vec<String>,
    driving_masters: BTreeSet<Id>,
}

/// Steps kept in the trace before the first violation.
const TRACE_STEPS: usize = 80;
/// Violations kept in full (all are counted).
const KEPT_VIOLATIONS: usize = 20;

/// A message's kind, as the wire names it.
pub fn kind(body: &Body) -> &'static str {
    match body {
        Body::ObjectDetected { .. } => "object_detected",
        Body::Task { .. } => "task",
        Body::Vote { granted: true, .. } => "task_vote(granted)",
        Body::Vote { granted: false, .. } => "task_vote(refused)",
        Body::TaskConflict { .. } => "task_conflict",
        Body::TaskSuccessful { .. } => "task_successful",
        Body::PathFollowing { .. } => "path_following",
        Body::Progress { .. } => "task_progress",
        Body::TaskDone => "task_done",
    }
}

impl Observer {
    /// An observer of a swarm of robots with these clocks; a majority is of `swarm_size`.
    pub fn new(clocks: BTreeMap<Id, Clock>, swarm_size: usize, master_lease_ms: u64, trace: bool) -> Self {
        Observer {
            majority: swarm_size / 2 + 1,
            master_lease_ns: master_lease_ms * 1_000_000,
            clocks,
            sent: Vec::new(),
            commanders: BTreeMap::new(),
            answered: BTreeMap::new(),
            violations: Vec::new(),
            counts: BTreeMap::new(),
            trace: trace.then(VecDeque::new),
            first_trace: Vec::new(),
            driving_masters: BTreeSet::new(),
        }
    }

    fn violate(&mut self, kind: ViolationKind, at_us: u64, detail: String) {
        *self.counts.entry(kind).or_default() += 1;
        if self.violations.is_empty() {
            if let Some(trace) = &self.trace {
                self.first_trace = trace.iter().cloned().collect();
            }
        }
        if self.violations.len() < KEPT_VIOLATIONS {
            self.violations.push(Violation { kind, at_ms: at_us as f64 / 1_000.0, detail });
        }
    }

    fn local_ns(&self, robot: Id, t_us: u64) -> u64 {
        self.clocks.get(&robot).copied().unwrap_or(Clock::TRUE).local_ns(t_us)
    }

    /// Whether `master` held a majority lease for `term` at true time `t_us`.
    fn leased(&self, master: Id, term: u64, t_us: u64) -> bool {
        let now = self.local_ns(master, t_us);
        let fresh = self.answered.get(&(master, term)).map_or(0, |robots| {
            robots
                .iter()
                .filter(|(&robot, &h_us)| {
                    robot != master && now.saturating_sub(self.local_ns(master, h_us)) <= self.master_lease_ns
                })
                .count()
        });
        fresh + 1 >= self.majority
    }

    /// Registers a message sent at true time `at_us` (its index is the next slot) by a robot
    /// that was handling message `handling` (a slot), if any.
    pub fn sent(&mut self, message: &Message, at_us: u64, handling: Option<usize>) -> usize {
        let request = handling.and_then(|slot| self.sent.get(slot)).map(|s| (s.from, s.term, s.kind, s.at_us));
        let answers = match &message.body {
            Body::Vote { candidate, granted: true, .. } => {
                request.filter(|r| r.0 == *candidate && r.1 == message.term && r.2 == "task").map(|r| (r.0, r.3))
            }
            Body::Progress { master, .. } => request
                .filter(|r| {
                    r.0 == *master && r.1 == message.term && matches!(r.2, "task_successful" | "path_following")
                })
                .map(|r| (r.0, r.3)),
            _ => None,
        };
        let mut leased = true;
        if let Body::PathFollowing { .. } = message.body {
            match self.commanders.get(&message.term) {
                Some(&other) if other != message.from => self.violate(
                    ViolationKind::TwoCommanders,
                    at_us,
                    format!("robots {other} and {} both sent path_following for term {}", message.from, message.term),
                ),
                Some(_) => {}
                None => {
                    self.commanders.insert(message.term, message.from);
                }
            }
            leased = self.leased(message.from, message.term, at_us);
            if !leased {
                let answered: Vec<String> = self
                    .answered
                    .get(&(message.from, message.term))
                    .map(|m| m.iter().map(|(r, h)| format!("{r}@{:.1}ms", *h as f64 / 1e3)).collect())
                    .unwrap_or_default();
                self.violate(
                    ViolationKind::CommandWithoutLease,
                    at_us,
                    format!(
                        "robot {} commanded term {} with answers handled from [{}] (a majority is {})",
                        message.from,
                        message.term,
                        answered.join(", "),
                        self.majority
                    ),
                );
            }
        }
        self.sent.push(Sent {
            from: message.from,
            term: message.term,
            at_us,
            kind: kind(&message.body),
            answers,
            leased,
        });
        self.sent.len() - 1
    }

    /// Robot `robot` handled the message in `slot` at true time `at_us`.
    pub fn handled(&mut self, robot: Id, slot: usize, at_us: u64) {
        let Some(sent) = self.sent.get(slot) else { return };
        if let Some((to, h_us)) = sent.answers {
            if to == robot {
                let latest = self.answered.entry((robot, sent.term)).or_default().entry(sent.from).or_insert(h_us);
                *latest = (*latest).max(h_us);
            }
        }
        if self.trace.is_some() {
            let line = format!(
                "{:9.1} ms  robot {robot} handles {} of robot {} (term {}, sent at {:.1} ms)",
                at_us as f64 / 1e3,
                sent.kind,
                sent.from,
                sent.term,
                sent.at_us as f64 / 1e3
            );
            self.note(line);
        }
    }

    /// The commands robot `robot` gave its wheels in a step at `at_us`, in which it handled
    /// `handling` (if any) and sent the messages in `sent_slots`.
    pub fn commands(
        &mut self,
        robot: Id,
        at_us: u64,
        handling: Option<usize>,
        sent_slots: &[usize],
        commands: &[Command],
    ) {
        for command in commands {
            let Command::Drive { master, term } = *command else { continue };
            let cause = if master == robot {
                sent_slots
                    .iter()
                    .filter_map(|&s| self.sent.get(s))
                    .find(|s| s.kind == "path_following" && s.term == term && s.from == robot)
            } else {
                handling
                    .and_then(|s| self.sent.get(s))
                    .filter(|s| s.kind == "path_following" && s.term == term && s.from == master)
            };
            match cause.map(|c| c.leased) {
                None => self.violate(
                    ViolationKind::DroveWithoutCommand,
                    at_us,
                    format!("robot {robot} drove for master {master} of term {term} without its command"),
                ),
                Some(false) => self.violate(
                    ViolationKind::CommandWithoutLease,
                    at_us,
                    format!("robot {robot} drove on a command master {master} sent for term {term} without a lease"),
                ),
                Some(true) => {}
            }
        }
        if self.trace.is_some() {
            let sent: Vec<&str> = sent_slots.iter().filter_map(|&s| self.sent.get(s)).map(|s| s.kind).collect();
            if !sent.is_empty() || !commands.is_empty() {
                let line =
                    format!("{:9.1} ms  robot {robot} sends {sent:?}, commands {commands:?}", at_us as f64 / 1e3);
                self.note(line);
            }
        }
    }

    /// The robots' wheels at `at_us`: the master each robot's body drives for, if it moves.
    pub fn bodies(&mut self, at_us: u64, driving: &[(Id, Option<Id>)]) {
        let masters: BTreeSet<Id> = driving.iter().filter_map(|(_, m)| *m).collect();
        if masters.len() > 1 && masters != self.driving_masters {
            let who: Vec<String> =
                driving.iter().filter_map(|(robot, m)| m.map(|m| format!("robot {robot} for {m}"))).collect();
            self.violate(ViolationKind::TwoMastersDriving, at_us, who.join(", "));
        }
        self.driving_masters = masters;
    }

    /// A line for the trace (a fault, a crash), when tracing.
    pub fn note(&mut self, line: String) {
        if let Some(trace) = self.trace.as_mut() {
            if trace.len() == TRACE_STEPS {
                trace.pop_front();
            }
            trace.push_back(line);
        }
    }

    /// Whether tracing is on (callers skip formatting notes otherwise).
    pub fn tracing(&self) -> bool {
        self.trace.is_some()
    }

    /// The violations kept, the count per kind, and the trace up to the first one.
    pub fn finish(self) -> (Vec<Violation>, BTreeMap<ViolationKind, u64>, Vec<String>) {
        (self.violations, self.counts, self.first_trace)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_protocols::Stamp;

    fn message(from: Id, term: u64, body: Body) -> Message {
        Message { from, term, depth: 0, stamp: Stamp(0), body }
    }

    fn observer() -> Observer {
        let clocks = (1..=3).map(|id| (id, Clock::TRUE)).collect();
        Observer::new(clocks, 3, 300, false)
    }

    #[test]
    fn a_command_needs_an_answer_to_a_recent_request_handled_by_the_master() {
        let mut o = observer();
        let task = o.sent(&message(1, 1, Body::Task { object: [0.0, 0.0] }), 0, None);
        o.handled(2, task, 5_000);
        let vote =
            o.sent(&message(2, 1, Body::Vote { candidate: 1, granted: true, answers: Stamp(0) }), 5_000, Some(task));
        // Not handled yet: robot 1 alone is no majority of three.
        o.sent(&message(1, 1, Body::PathFollowing { slots: vec![], acks: vec![] }), 6_000, None);
        o.handled(1, vote, 10_000);
        o.sent(&message(1, 1, Body::PathFollowing { slots: vec![], acks: vec![] }), 290_000, None);
        // 300 ms after the task left, the lease is over, whatever the vote's delay was.
        o.sent(&message(1, 1, Body::PathFollowing { slots: vec![], acks: vec![] }), 300_001, None);
        let (violations, counts, _) = o.finish();
        assert_eq!(counts.get(&ViolationKind::CommandWithoutLease), Some(&2), "{violations:?}");
        assert!((violations[0].at_ms - 6.0).abs() < 1e-9 && (violations[1].at_ms - 300.001).abs() < 1e-9);
    }

    #[test]
    fn a_refused_vote_or_an_answer_to_someone_else_gives_no_lease() {
        let mut o = observer();
        let task = o.sent(&message(1, 1, Body::Task { object: [0.0, 0.0] }), 0, None);
        let refused =
            o.sent(&message(2, 1, Body::Vote { candidate: 1, granted: false, answers: Stamp(0) }), 1_000, Some(task));
        let elsewhere =
            o.sent(&message(3, 1, Body::Progress { master: 2, arrived: false, answers: Stamp(0) }), 1_000, Some(task));
        o.handled(1, refused, 2_000);
        o.handled(1, elsewhere, 2_000);
        o.sent(&message(1, 1, Body::PathFollowing { slots: vec![], acks: vec![] }), 3_000, None);
        let (_, counts, _) = o.finish();
        assert_eq!(counts.get(&ViolationKind::CommandWithoutLease), Some(&1));
    }

    #[test]
    fn two_commanders_in_a_term_and_two_masters_driving_are_caught() {
        let mut o = observer();
        o.sent(&message(1, 2, Body::PathFollowing { slots: vec![], acks: vec![] }), 0, None);
        o.sent(&message(2, 2, Body::PathFollowing { slots: vec![], acks: vec![] }), 1_000, None);
        o.bodies(2_000, &[(1, Some(1)), (2, Some(1)), (3, None)]);
        o.bodies(3_000, &[(1, Some(1)), (2, Some(2)), (3, None)]);
        let (_, counts, _) = o.finish();
        assert_eq!(counts.get(&ViolationKind::TwoCommanders), Some(&1));
        assert_eq!(counts.get(&ViolationKind::TwoMastersDriving), Some(&1));
    }

    #[test]
    fn driving_without_a_command_is_caught() {
        let mut o = observer();
        let command = o.sent(&message(1, 3, Body::PathFollowing { slots: vec![], acks: vec![] }), 0, None);
        let drive = |master, term| [Command::Drive { master, term }];
        o.commands(2, 1_000, Some(command), &[], &drive(1, 2));
        o.commands(2, 1_000, None, &[], &drive(1, 3));
        let (_, counts, _) = o.finish();
        assert_eq!(counts.get(&ViolationKind::DroveWithoutCommand), Some(&2));
    }
}
