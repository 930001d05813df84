//! One robot's task state machine and its part in the task-master election (seed 003's states
//! idle, consensus, path_finding, path_following, task, reassign). Sans-IO: messages, time and
//! the robot's own progress in; messages to broadcast and drive commands out.
//!
//! The election is majority voting per term, as in Raft: a candidate stands for a new term and
//! asks for votes (`task`); every robot votes at most once per term (its term and vote survive a
//! restart); a majority of the configured swarm makes the master, who announces itself
//! (`task_successful`) and commands (`path_following`). Candidates stand after a delay that grows
//! with their rank, so without loss one candidate stands and wins in three message rounds. A
//! master commands only while a majority has answered it within its lease; a robot drives only
//! while its master's commands keep coming, so a master cut off in a minority stops, its robots
//! stop, and only then can a new master (elected by the majority) command them.

use std::collections::{BTreeMap, BTreeSet};

use swarm_protocols::Stamp;

/// A robot's number.
pub type Id = u32;

/// The states of seed 003.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum State {
    /// No task known.
    Idle,
    /// A task is known; the swarm is electing its master.
    Consensus,
    /// Master: planning the formation.
    PathFinding,
    /// Driving to the slot the master assigned.
    PathFollowing,
    /// In the slot (the task proper).
    Task,
    /// The master was lost mid-task: electing a new one.
    Reassign,
}

/// What a message says.
#[derive(Debug, Clone, PartialEq)]
pub enum Body {
    /// A robot saw the object.
    ObjectDetected {
        /// Where, in the `map` frame.
        object: [f64; 2],
    },
    /// The sender stands as master for the message's term (a vote request).
    Task {
        /// The object.
        object: [f64; 2],
    },
    /// A vote in the message's term.
    Vote {
        /// Who it is for.
        candidate: Id,
        /// Granted or refused.
        granted: bool,
    },
    /// The sender saw two candidates in one term (it voted for the first).
    TaskConflict {
        /// The candidates, the one it voted for first.
        priority_queue: Vec<Id>,
    },
    /// The sender is master of the message's term.
    TaskSuccessful {
        /// The object, when the sender attaches it (the wire message does not carry it).
        object: Option<[f64; 2]>,
    },
    /// The master's command, repeated as its heartbeat: every robot to its slot.
    PathFollowing {
        /// The robots the master counts in the formation, by slot.
        slots: Vec<Id>,
    },
    /// A robot's answer to the master: it is following, and whether it is in its slot.
    Progress {
        /// The master answered.
        master: Id,
        /// In its slot.
        arrived: bool,
    },
    /// The master: every robot is in its slot, the formation is complete.
    TaskDone,
}

/// A message of the swarm.
#[derive(Debug, Clone, PartialEq)]
pub struct Message {
    /// Sender.
    pub from: Id,
    /// The sender's term.
    pub term: u64,
    /// Causal depth: one more than the deepest message the sender had handled (for counting
    /// message rounds).
    pub depth: u32,
    /// What it says.
    pub body: Body,
}

/// What the robot must do.
#[derive(Debug, Clone, PartialEq)]
pub enum Command {
    /// Drive to the slot the master of `term` assigned.
    Drive {
        /// The master.
        master: Id,
        /// Its term.
        term: u64,
    },
    /// Stop the wheels.
    Stop,
}

/// Timing (milliseconds of the robot's clock).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaskConfig {
    /// Resend unanswered requests every this long.
    pub retry_ms: u64,
    /// The master repeats its command every this long.
    pub heartbeat_ms: u64,
    /// The master commands only while a majority answered within this.
    pub master_lease_ms: u64,
    /// A robot drives only while its master's command is this fresh.
    pub follower_lease_ms: u64,
    /// Without a master for this long (plus `rank_step_ms` per rank), a robot stands.
    pub election_timeout_ms: u64,
    /// Extra wait per rank (robots ranked by id).
    pub rank_step_ms: u64,
    /// A candidate without a majority after this long gives the term up.
    pub candidacy_ms: u64,
    /// Longest a message takes, milliseconds (network bound assumed by the safety waits).
    pub max_delay_ms: u64,
    /// A robot whose own detector saw the object stands after this much per rank, unless a
    /// lower-ranked detector's candidacy reached it first (more than a message delay apart, so
    /// robots that detect together do not split the vote).
    pub detect_rank_step_ms: u64,
}

impl TaskConfig {
    /// How long a new master of a term after the first waits before its first command: long
    /// enough that a previous master has lost its lease and every robot driving for it has
    /// stopped (its lease, a heartbeat, the followers' lease and two message delays).
    pub fn takeover_wait_ms(&self) -> u64 {
        self.master_lease_ms + self.heartbeat_ms + self.follower_lease_ms + 2 * self.max_delay_ms
    }
}

impl Default for TaskConfig {
    fn default() -> Self {
        // The election timeout exceeds the master's lease plus the followers' lease: a new
        // master can only command once the old one and its robots have stopped.
        TaskConfig {
            retry_ms: 40,
            heartbeat_ms: 60,
            master_lease_ms: 300,
            follower_lease_ms: 250,
            election_timeout_ms: 700,
            rank_step_ms: 250,
            candidacy_ms: 400,
            max_delay_ms: 50,
            detect_rank_step_ms: 60,
        }
    }
}

/// What survives a restart (kept on disk on a robot).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Persistent {
    /// Highest term seen.
    pub term: u64,
    /// The vote cast in `term`, if any.
    pub voted_for: Option<Id>,
    /// The object, once known.
    pub object: Option<[f64; 2]>,
}

/// One robot's node.
#[derive(Debug, Clone)]
pub struct TaskNode {
    me: Id,
    swarm: Vec<Id>,
    config: TaskConfig,
    persistent: Persistent,
    state: State,
    depth: u32,
    /// Master of the current term, once known, and when it was last heard.
    master: Option<(Id, Stamp)>,
    /// Candidacy: started at, votes received.
    candidacy: Option<(Stamp, BTreeSet<Id>)>,
    last_request: Stamp,
    /// When the robot started waiting for a master.
    waiting_since: Stamp,
    /// As master: when each robot last answered, and whether it arrived.
    answers: BTreeMap<Id, (Stamp, bool)>,
    last_heartbeat: Stamp,
    /// As master: no command before this time (see `TaskConfig::takeover_wait_ms`).
    command_from: Stamp,
    /// Our own detector saw the object: stand at this time unless someone else stands first.
    stand_at: Option<Stamp>,
    /// Driving for the master of this term, since the command at this time.
    driving: Option<(Id, u64, Stamp)>,
    arrived: bool,
    done: bool,
    /// Robots whose liveliness token vanished (a process that died or left): out of every
    /// formation planned until they come back.
    departed: BTreeSet<Id>,
    /// As master: the robots of this term's formation (those not departed when it won).
    formation: Vec<Id>,
    out: Vec<Message>,
    commands: Vec<Command>,
    transitions: Vec<(State, State)>,
}

impl TaskNode {
    /// A node for robot `me` of the configured `swarm`, starting idle (or from what a previous
    /// run left on disk).
    pub fn new(me: Id, swarm: &[Id], config: TaskConfig, persistent: Persistent, now: Stamp) -> Self {
        let mut swarm = swarm.to_vec();
        swarm.sort_unstable();
        swarm.dedup();
        let state = if persistent.object.is_some() { State::Consensus } else { State::Idle };
        TaskNode {
            me,
            swarm,
            config,
            persistent,
            state,
            depth: 0,
            master: None,
            candidacy: None,
            last_request: Stamp(0),
            waiting_since: now,
            answers: BTreeMap::new(),
            last_heartbeat: Stamp(0),
            command_from: Stamp(0),
            stand_at: None,
            driving: None,
            arrived: false,
            done: false,
            departed: BTreeSet::new(),
            formation: Vec::new(),
            out: Vec::new(),
            commands: Vec::new(),
            transitions: Vec::new(),
        }
    }

    /// Robot id.
    pub fn id(&self) -> Id {
        self.me
    }

    /// The state.
    pub fn state(&self) -> State {
        self.state
    }

    /// What must survive a restart.
    pub fn persistent(&self) -> &Persistent {
        &self.persistent
    }

    /// Highest term seen.
    pub fn term(&self) -> u64 {
        self.persistent.term
    }

    /// Whether this robot is master of its term and may command (holds a majority lease).
    pub fn commanding(&self, now: Stamp) -> bool {
        self.is_master() && self.has_majority_lease(now)
    }

    /// Master of the current term, by its own count.
    pub fn is_master(&self) -> bool {
        matches!(self.state, State::PathFinding) || (self.master.map(|(m, _)| m) == Some(self.me))
    }

    /// The master this robot follows now, if any.
    pub fn master(&self) -> Option<Id> {
        self.master.map(|(m, _)| m)
    }

    /// Whether the formation is complete (as far as this robot knows).
    pub fn done(&self) -> bool {
        self.done
    }

    /// A peer's liveliness token vanished (`departed`) or came back. A departed robot is left out
    /// of the formations planned from then on, and the master does not wait for it to arrive;
    /// it rejoins at the next term.
    pub fn on_peer_departed(&mut self, id: Id, departed: bool) {
        if id == self.me {
            return;
        }
        if departed {
            self.departed.insert(id);
        } else {
            self.departed.remove(&id);
        }
    }

    /// The robots counted as departed.
    pub fn departed(&self) -> impl Iterator<Item = Id> + '_ {
        self.departed.iter().copied()
    }

    /// As master: the robots of this term's formation, in swarm order (empty otherwise).
    pub fn formation(&self) -> &[Id] {
        &self.formation
    }

    /// Messages to broadcast, in order.
    pub fn take_messages(&mut self) -> Vec<Message> {
        std::mem::take(&mut self.out)
    }

    /// Commands for the wheels, in order.
    pub fn take_commands(&mut self) -> Vec<Command> {
        std::mem::take(&mut self.commands)
    }

    /// The state changes so far (for the transition table's test).
    pub fn take_transitions(&mut self) -> Vec<(State, State)> {
        std::mem::take(&mut self.transitions)
    }

    fn majority(&self) -> usize {
        self.swarm.len() / 2 + 1
    }

    fn rank(&self) -> u64 {
        self.swarm.iter().position(|&id| id == self.me).unwrap_or(self.swarm.len()) as u64
    }

    fn set_state(&mut self, state: State) {
        if state != self.state {
            self.transitions.push((self.state, state));
            self.state = state;
        }
    }

    fn send(&mut self, body: Body) {
        self.out.push(Message { from: self.me, term: self.persistent.term, depth: self.depth + 1, body });
    }

    fn stop_driving(&mut self) {
        if self.driving.take().is_some() {
            self.commands.push(Command::Stop);
        }
    }

    /// A later term: adopt it, give up candidacy or mastership.
    fn adopt_term(&mut self, term: u64, now: Stamp) {
        if term > self.persistent.term {
            self.persistent.term = term;
            self.persistent.voted_for = None;
            self.candidacy = None;
            if self.master.map(|(m, _)| m) == Some(self.me) {
                self.answers.clear();
            }
            self.master = None;
            self.stop_driving();
            self.waiting_since = now;
            if matches!(self.state, State::PathFinding | State::PathFollowing | State::Task) {
                self.set_state(State::Reassign);
            }
        }
    }

    /// The robot's own detector saw the object: announce it (the first time) and stand after
    /// its rank's delay (at once for the lowest rank), unless a candidate or a master of the
    /// current term is heard first.
    pub fn on_object_detected(&mut self, object: [f64; 2], now: Stamp) {
        if self.persistent.object.is_none() {
            self.persistent.object = Some(object);
            self.send(Body::ObjectDetected { object });
            self.set_state(State::Consensus);
        }
        if self.master.is_some()
            || self.candidacy.is_some()
            || self.stand_at.is_some()
            || self.persistent.voted_for.is_some()
        {
            return;
        }
        let at = now.after_millis(self.rank() * self.config.detect_rank_step_ms);
        if at <= now {
            self.stand(now);
        } else {
            self.stand_at = Some(at);
        }
    }

    /// The robot reached (or left) its slot.
    pub fn on_arrived(&mut self, arrived: bool, _now: Stamp) {
        self.arrived = arrived;
        if arrived && self.state == State::PathFollowing {
            self.set_state(State::Task);
        }
    }

    fn stand(&mut self, now: Stamp) {
        self.stand_at = None;
        let Some(object) = self.persistent.object else { return };
        self.persistent.term += 1;
        self.persistent.voted_for = Some(self.me);
        self.master = None;
        self.stop_driving();
        self.answers.clear();
        self.candidacy = Some((now, BTreeSet::from([self.me])));
        self.last_request = now;
        self.waiting_since = now;
        self.send(Body::Task { object });
        self.check_majority(now);
    }

    fn check_majority(&mut self, now: Stamp) {
        let won = self.candidacy.as_ref().is_some_and(|(_, votes)| votes.len() >= self.majority());
        if !won {
            return;
        }
        let votes = self.candidacy.take().map(|(_, v)| v).unwrap_or_default();
        self.set_state(State::PathFinding);
        self.master = Some((self.me, now));
        // The voters answered just now: they start the lease.
        self.answers = votes.iter().map(|&id| (id, (now, false))).collect();
        self.formation = self.swarm.iter().copied().filter(|id| !self.departed.contains(id)).collect();
        // The first term had no master before it; later ones may have had one still driving.
        self.command_from =
            if self.persistent.term > 1 { now.after_millis(self.config.takeover_wait_ms()) } else { now };
        self.send(Body::TaskSuccessful { object: self.persistent.object });
        // Planning is instantaneous here (the formation planner runs in the agent): command.
        self.heartbeat(now);
        self.set_state(if self.arrived { State::Task } else { State::PathFollowing });
    }

    fn has_majority_lease(&self, now: Stamp) -> bool {
        let fresh = self
            .answers
            .iter()
            .filter(|(&id, (at, _))| id == self.me || now.millis_since(*at) <= self.config.master_lease_ms)
            .count();
        let me_counted = usize::from(!self.answers.contains_key(&self.me));
        fresh + me_counted >= self.majority()
    }

    fn heartbeat(&mut self, now: Stamp) {
        self.last_heartbeat = now;
        if !self.has_majority_lease(now) {
            // Cut off from the majority: command nobody, drive nowhere.
            self.stop_driving();
            return;
        }
        if now < self.command_from {
            // Taking over: announce, gather answers, command nobody yet.
            self.send(Body::TaskSuccessful { object: self.persistent.object });
            return;
        }
        self.send(Body::PathFollowing { slots: self.formation.clone() });
        // The master drives itself to its own slot.
        if self.driving.is_none() {
            self.commands.push(Command::Drive { master: self.me, term: self.persistent.term });
        }
        self.driving = Some((self.me, self.persistent.term, now));
        self.answers.insert(self.me, (now, self.arrived));
        // Everyone of the formation still here has arrived (a robot that departed during the
        // term leaves its slot empty).
        let everyone = self
            .formation
            .iter()
            .filter(|id| !self.departed.contains(id))
            .all(|id| self.answers.get(id).is_some_and(|(_, arrived)| *arrived));
        if everyone && !self.done {
            self.done = true;
        }
        if self.done {
            self.send(Body::TaskDone);
        }
    }

    /// A message from another robot.
    pub fn on_message(&mut self, message: &Message, now: Stamp) {
        if message.from == self.me || !self.swarm.contains(&message.from) {
            return;
        }
        self.depth = self.depth.max(message.depth);
        let learned = match &message.body {
            Body::ObjectDetected { object } | Body::Task { object } => Some(*object),
            Body::TaskSuccessful { object } => *object,
            _ => None,
        };
        if let Some(object) = learned {
            if self.persistent.object.is_none() {
                self.persistent.object = Some(object);
                self.waiting_since = now;
                if self.state == State::Idle {
                    self.set_state(State::Consensus);
                }
            }
        }
        self.adopt_term(message.term, now);
        let term = self.persistent.term;
        match &message.body {
            Body::ObjectDetected { .. } | Body::TaskConflict { .. } => {}
            Body::Task { .. } => {
                if message.term < term {
                    // A stale candidate: tell it the term.
                    self.send(Body::Vote { candidate: message.from, granted: false });
                    return;
                }
                let granted = match self.persistent.voted_for {
                    None => {
                        self.persistent.voted_for = Some(message.from);
                        true
                    }
                    Some(v) => v == message.from,
                };
                if granted {
                    // A live candidate: no need to stand ourselves yet.
                    self.waiting_since = now;
                    self.stand_at = None;
                } else if let Some(v) = self.persistent.voted_for {
                    self.send(Body::TaskConflict { priority_queue: vec![v, message.from] });
                }
                self.send(Body::Vote { candidate: message.from, granted });
            }
            Body::Vote { candidate, granted } => {
                if *candidate == self.me && message.term == term && *granted {
                    if let Some((_, votes)) = self.candidacy.as_mut() {
                        votes.insert(message.from);
                    }
                    self.check_majority(now);
                }
            }
            Body::TaskSuccessful { .. } | Body::PathFollowing { .. } => {
                if message.term < term {
                    return;
                }
                self.candidacy = None;
                self.stand_at = None;
                self.master = Some((message.from, now));
                self.waiting_since = now;
                if let Body::TaskSuccessful { .. } = message.body {
                    self.send(Body::Progress { master: message.from, arrived: self.arrived });
                }
                if let Body::PathFollowing { .. } = message.body {
                    if self.driving.map(|(m, t, _)| (m, t)) != Some((message.from, term)) {
                        self.commands.push(Command::Drive { master: message.from, term });
                    }
                    self.driving = Some((message.from, term, now));
                    if matches!(self.state, State::Consensus | State::Reassign | State::Idle) {
                        self.set_state(if self.arrived { State::Task } else { State::PathFollowing });
                    }
                    self.send(Body::Progress { master: message.from, arrived: self.arrived });
                }
            }
            Body::Progress { master, arrived } => {
                if message.term == term && *master == self.me && self.is_master() {
                    self.answers.insert(message.from, (now, *arrived));
                }
            }
            Body::TaskDone => {
                if message.term >= term {
                    self.done = true;
                }
            }
        }
    }

    /// Time passes.
    pub fn on_tick(&mut self, now: Stamp) {
        // A driving robot whose master went quiet stops.
        if let Some((master, _, since)) = self.driving {
            if master != self.me && now.millis_since(since) > self.config.follower_lease_ms {
                self.stop_driving();
            }
        }
        if self.persistent.object.is_none() {
            return;
        }
        if self.is_master() && self.master.map(|(m, _)| m) == Some(self.me) {
            if now.millis_since(self.last_heartbeat) >= self.config.heartbeat_ms {
                self.heartbeat(now);
            }
            // A master that lost its majority for a whole election timeout steps down.
            if !self.has_majority_lease(now) {
                let oldest = self
                    .answers
                    .iter()
                    .filter(|(&id, _)| id != self.me)
                    .map(|(_, (at, _))| *at)
                    .max()
                    .unwrap_or(Stamp(0));
                if now.millis_since(oldest) > self.config.election_timeout_ms {
                    self.master = None;
                    self.answers.clear();
                    self.waiting_since = now;
                    self.set_state(State::Reassign);
                }
            }
            return;
        }
        if let Some(at) = self.stand_at {
            if now >= at {
                self.stand(now);
            }
            return;
        }
        if let Some((started, _)) = &self.candidacy {
            if now.millis_since(*started) > self.config.candidacy_ms {
                // No majority: give the term up, wait our rank's turn again.
                self.candidacy = None;
                self.waiting_since = now;
            } else if now.millis_since(self.last_request) >= self.config.retry_ms {
                self.last_request = now;
                if let Some(object) = self.persistent.object {
                    self.send(Body::Task { object });
                }
            }
            return;
        }
        // The master went quiet, or there never was one: our rank's turn to stand.
        let heard = self.master.map(|(_, at)| at).unwrap_or(Stamp(0)).max(self.waiting_since);
        let timeout = self.config.election_timeout_ms + self.rank() * self.config.rank_step_ms;
        if now.millis_since(heard) > timeout {
            if self.master.is_some() || matches!(self.state, State::PathFollowing | State::Task) {
                self.set_state(State::Reassign);
            }
            self.stand(now);
        } else if let Some((m, at)) = self.master {
            if m != self.me
                && now.millis_since(at) > self.config.election_timeout_ms
                && matches!(self.state, State::PathFollowing | State::Task)
            {
                self.set_state(State::Reassign);
            }
        }
    }
}
