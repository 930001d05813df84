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
//!
//! Every lease is measured on one clock, from the sending of a request to the handling of its
//! answer: an answer names the stamp of the request it answers (a vote the candidate's `task`, a
//! `progress` the master's command), and a command names, per robot, the stamp of that robot's
//! latest answer. So a message delivered late, or handled late by a process that stalled, can
//! only shorten a lease, never lengthen it, and no two robots' clocks are ever compared.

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
        /// The stamp of the candidate's `task` it answers (the candidate's clock).
        answers: Stamp,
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
        /// Per robot, the stamp (that robot's clock) of its latest answer the master has: a robot
        /// drives for at most its follower lease from there.
        acks: Vec<(Id, Stamp)>,
    },
    /// A robot's answer to the master: it is following, and whether it is in its slot.
    Progress {
        /// The master answered.
        master: Id,
        /// In its slot.
        arrived: bool,
        /// The stamp of the master's message it answers (the master's clock).
        answers: Stamp,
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
    /// When it was sent, on the sender's clock.
    pub stamp: Stamp,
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
    /// The longest a robot's wheels keep turning after its task loop's last command: the wheel
    /// watchdog, which stops them when a stalled loop sends nothing.
    pub wheel_stop_ms: u64,
}

impl TaskConfig {
    /// How long a new master of a term after the first waits before its first command: long
    /// enough that a previous master has lost its lease and every robot driving for it has
    /// stopped (its lease, the followers' lease, the wheels' stop, a heartbeat and two message
    /// delays). Leases run from the sending of what they answer, so this holds whatever the
    /// delays: a previous master's last command was sent within its lease of a heartbeat that one
    /// of the new master's voters answered before voting, a robot drives within its follower
    /// lease of its own answer before that command, and its wheels stop within the wheel stop of
    /// its loop's last command (a loop that stalls sends none). The margin beyond those three
    /// (a heartbeat and two delays, 160 ms by default) covers clock rates up to 10 % apart.
    pub fn takeover_wait_ms(&self) -> u64 {
        self.master_lease_ms + self.follower_lease_ms + self.wheel_stop_ms + self.heartbeat_ms + 2 * self.max_delay_ms
    }

    /// How long a robot that started without its persisted state (a first start and a lost disk
    /// look alike) neither votes, nor answers a master, nor stands: every candidacy it may have
    /// voted in has ended by then (an election timeout is longer than a candidacy), and every
    /// lease its earlier answers gave has run out. Afterwards it votes only in terms above the
    /// highest it heard meanwhile.
    pub fn amnesia_wait_ms(&self) -> u64 {
        self.election_timeout_ms + self.master_lease_ms.max(self.follower_lease_ms)
    }
}

/// Ways to break the protocol on purpose, to show that the netsim's checker catches them. The
/// robots never set one; [`Mutation::None`] is the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Default)]
pub enum Mutation {
    /// The protocol as specified.
    #[default]
    None,
    /// A restarted robot comes back with a blank state and no wait, as if it had persisted
    /// nothing (the netsim's restarts honour it; the node does not look at it).
    NoPersistence,
    /// A restarted robot without its state votes and answers at once.
    NoAmnesiaWait,
    /// A new master commands at once, without waiting for the previous master's robots to stop.
    NoTakeoverWait,
    /// A master commands whether or not a majority answered within its lease.
    NoLeaseCheck,
    /// A robot grants its vote to every candidate of its term that asks.
    VoteTwice,
    /// Leases run from when an answer or a command is handled, on the receiver's clock, not from
    /// the sending of what it answers: answers that queued during a stall, or arrived late, look
    /// fresh.
    LocalClockLease,
}

impl Mutation {
    /// Every mutation that breaks the protocol.
    pub const ALL: [Mutation; 6] = [
        Mutation::NoPersistence,
        Mutation::NoAmnesiaWait,
        Mutation::NoTakeoverWait,
        Mutation::NoLeaseCheck,
        Mutation::VoteTwice,
        Mutation::LocalClockLease,
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Mutation::None => "none",
            Mutation::NoPersistence => "no-persistence",
            Mutation::NoAmnesiaWait => "no-amnesia-wait",
            Mutation::NoTakeoverWait => "no-takeover-wait",
            Mutation::NoLeaseCheck => "no-lease-check",
            Mutation::VoteTwice => "vote-twice",
            Mutation::LocalClockLease => "local-clock-lease",
        }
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
            wheel_stop_ms: 200,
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

/// A robot's answer as its candidate or master keeps it.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Answer {
    /// The stamp of the request it answered (our clock): the lease runs from here.
    answered: Stamp,
    /// In its slot.
    arrived: bool,
    /// Its own stamp (its clock), returned to it in our commands.
    theirs: Stamp,
}

/// What the robot drives for.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Driving {
    master: Id,
    term: u64,
    /// Stop at this time (a follower's lease); `None` for the master driving itself, which stops
    /// at the first heartbeat without a majority lease.
    until: Option<Stamp>,
}

/// Whether `since` is at most `ms` milliseconds before `now` (and not after it), to the
/// nanosecond.
fn within(now: Stamp, since: Stamp, ms: u64) -> bool {
    since <= now && now.0 - since.0 <= ms.saturating_mul(1_000_000)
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
    /// The latest time handed in: messages are stamped with it.
    now: Stamp,
    /// Whether a time has been handed in since the node was made (its timers start then).
    clock_started: bool,
    /// Started without persisted state: no vote, no answer, no candidacy before this time
    /// (`Some(None)`: from the first time the node is handed, plus the wait).
    amnesia_until: Option<Option<Stamp>>,
    /// After an amnesia wait: no vote granted in a term up to this one.
    no_vote_through: u64,
    mutation: Mutation,
    /// Master of the current term, once known, and when it was last heard.
    master: Option<(Id, Stamp)>,
    /// Candidacy: started at, votes received.
    candidacy: Option<(Stamp, BTreeMap<Id, Answer>)>,
    last_request: Stamp,
    /// When the robot started waiting for a master.
    waiting_since: Stamp,
    /// As master: each robot's latest answer.
    answers: BTreeMap<Id, Answer>,
    last_heartbeat: Stamp,
    /// As master: no command before this time (see `TaskConfig::takeover_wait_ms`).
    command_from: Stamp,
    /// Our own detector saw the object: stand at this time unless someone else stands first.
    stand_at: Option<Stamp>,
    driving: Option<Driving>,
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
    /// A node for robot `me` of the configured `swarm`, starting idle, or from what a previous
    /// run left on disk. Without it (`None`: a first start, or a lost disk) the node waits
    /// [`TaskConfig::amnesia_wait_ms`] from the first time it is handed (an input's, or a
    /// tick's) before it votes, answers or stands.
    pub fn new(me: Id, swarm: &[Id], config: TaskConfig, persistent: Option<Persistent>, now: Stamp) -> Self {
        let mut swarm = swarm.to_vec();
        swarm.sort_unstable();
        swarm.dedup();
        let amnesia_until = persistent.is_none().then_some(None);
        let persistent = persistent.unwrap_or_default();
        let state = if persistent.object.is_some() { State::Consensus } else { State::Idle };
        TaskNode {
            me,
            swarm,
            config,
            persistent,
            state,
            depth: 0,
            now,
            clock_started: false,
            amnesia_until,
            no_vote_through: 0,
            mutation: Mutation::None,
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

    /// The node with `mutation` (for the checker's tests only; see [`Mutation`]).
    pub fn with_mutation(mut self, mutation: Mutation) -> Self {
        self.mutation = mutation;
        if mutation == Mutation::NoAmnesiaWait {
            self.amnesia_until = None;
        }
        self
    }

    /// Robot id.
    pub fn id(&self) -> Id {
        self.me
    }

    /// Until when the node waits after starting without its persisted state, if it still does
    /// and has been handed a time.
    pub fn amnesia_until(&self) -> Option<Stamp> {
        self.amnesia_until.flatten()
    }

    /// Whether the node started without its persisted state and still waits.
    pub fn in_amnesia_wait(&self) -> bool {
        self.amnesia_until.is_some()
    }

    fn amnesiac(&self) -> bool {
        self.amnesia_until.is_some()
    }

    /// Moves the node's clock to `now`, starts its timers (and an amnesia wait) at the first time
    /// handed, and ends an amnesia wait that is over.
    fn advance(&mut self, now: Stamp) {
        self.now = self.now.max(now);
        if !self.clock_started {
            // A node made before its robot's clock was known (the agent makes it at start) waits
            // for masters from its first time on.
            self.clock_started = true;
            self.waiting_since = self.waiting_since.max(self.now);
        }
        if self.amnesia_until == Some(None) {
            self.amnesia_until = Some(Some(self.now.after_millis(self.config.amnesia_wait_ms())));
        }
        if self.amnesia_until.flatten().is_some_and(|until| self.now >= until) {
            self.amnesia_until = None;
            self.no_vote_through = self.persistent.term;
            self.waiting_since = self.now;
        }
    }

    /// The master and term the robot drives for now, if it drives.
    pub fn driving(&self) -> Option<(Id, u64)> {
        self.driving.map(|d| (d.master, d.term))
    }

    /// The state.
    pub fn state(&self) -> State {
        self.state
    }

    /// What must survive a restart.
    pub fn persistent(&self) -> &Persistent {
        &self.persistent
    }

    /// What the state file must hold now: `None` during an amnesia wait, when nothing may be
    /// written (the node has cast no vote yet, and a file written now would let a restart skip
    /// the wait that the votes cast before the lost state still need).
    pub fn durable_state(&self) -> Option<&Persistent> {
        (!self.amnesiac()).then_some(&self.persistent)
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
        let message =
            Message { from: self.me, term: self.persistent.term, depth: self.depth + 1, stamp: self.now, body };
        self.out.push(message);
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
        self.advance(now);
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
        let at =
            now.after_millis(self.rank() * self.config.detect_rank_step_ms).max(self.amnesia_until().unwrap_or(now));
        if at <= now {
            self.stand(now);
        } else {
            self.stand_at = Some(at);
        }
    }

    /// The robot reached (or left) its slot.
    pub fn on_arrived(&mut self, arrived: bool, now: Stamp) {
        self.advance(now);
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
        let own = Answer { answered: now, arrived: self.arrived, theirs: now };
        self.candidacy = Some((now, BTreeMap::from([(self.me, own)])));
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
        // The votes start the lease, from the requests they answered.
        self.answers = votes;
        self.formation = self.swarm.iter().copied().filter(|id| !self.departed.contains(id)).collect();
        // The first term had no master before it; later ones may have had one still driving.
        self.command_from = if self.persistent.term > 1 && self.mutation != Mutation::NoTakeoverWait {
            now.after_millis(self.config.takeover_wait_ms())
        } else {
            now
        };
        self.send(Body::TaskSuccessful { object: self.persistent.object });
        // Planning is instantaneous here (the formation planner runs in the agent): command.
        self.heartbeat(now);
        self.set_state(if self.arrived { State::Task } else { State::PathFollowing });
    }

    fn has_majority_lease(&self, now: Stamp) -> bool {
        if self.mutation == Mutation::NoLeaseCheck {
            return true;
        }
        let fresh = self
            .answers
            .iter()
            .filter(|(&id, a)| id != self.me && within(now, a.answered, self.config.master_lease_ms))
            .count();
        fresh + 1 >= self.majority()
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
        let acks = self.answers.iter().filter(|(&id, _)| id != self.me).map(|(&id, a)| (id, a.theirs)).collect();
        self.send(Body::PathFollowing { slots: self.formation.clone(), acks });
        // The master drives itself to its own slot.
        let term = self.persistent.term;
        if self.driving() != Some((self.me, term)) {
            self.commands.push(Command::Drive { master: self.me, term });
        }
        self.driving = Some(Driving { master: self.me, term, until: None });
        self.answers.insert(self.me, Answer { answered: now, arrived: self.arrived, theirs: now });
        // Everyone of the formation still here has arrived (a robot that departed during the
        // term leaves its slot empty).
        let everyone = self
            .formation
            .iter()
            .filter(|id| !self.departed.contains(id))
            .all(|id| self.answers.get(id).is_some_and(|a| a.arrived));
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
        self.advance(now);
        let now = self.now;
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
                let answers = message.stamp;
                if message.term < term {
                    // A stale candidate: tell it the term.
                    self.send(Body::Vote { candidate: message.from, granted: false, answers });
                    return;
                }
                let granted = if self.amnesiac() || term <= self.no_vote_through {
                    // It may have voted in this term before it lost its state.
                    false
                } else {
                    match self.persistent.voted_for {
                        None => {
                            self.persistent.voted_for = Some(message.from);
                            true
                        }
                        Some(v) => v == message.from || self.mutation == Mutation::VoteTwice,
                    }
                };
                if granted {
                    // A live candidate: no need to stand ourselves yet.
                    self.waiting_since = now;
                    self.stand_at = None;
                } else if let Some(v) = self.persistent.voted_for {
                    self.send(Body::TaskConflict { priority_queue: vec![v, message.from] });
                }
                self.send(Body::Vote { candidate: message.from, granted, answers });
            }
            Body::Vote { candidate, granted, answers } => {
                if *candidate == self.me && message.term == term && *granted {
                    let answered = if self.mutation == Mutation::LocalClockLease { now } else { *answers };
                    if let Some((_, votes)) = self.candidacy.as_mut() {
                        if answered <= now {
                            votes.insert(message.from, Answer { answered, arrived: false, theirs: message.stamp });
                        }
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
                if let Body::PathFollowing { acks, .. } = &message.body {
                    // Drive for the follower lease from our own answer the command returns.
                    let until = if self.mutation == Mutation::LocalClockLease {
                        Some(now.after_millis(self.config.follower_lease_ms))
                    } else {
                        acks.iter()
                            .find(|(id, at)| *id == self.me && *at <= now)
                            .map(|(_, at)| at.after_millis(self.config.follower_lease_ms))
                    };
                    if let Some(until) = until.filter(|until| *until > now) {
                        let same = self.driving.filter(|d| (d.master, d.term) == (message.from, term));
                        if same.is_none() {
                            self.commands.push(Command::Drive { master: message.from, term });
                        }
                        let until = same.and_then(|d| d.until).map_or(until, |u| u.max(until));
                        self.driving = Some(Driving { master: message.from, term, until: Some(until) });
                    }
                    if matches!(self.state, State::Consensus | State::Reassign | State::Idle) {
                        self.set_state(if self.arrived { State::Task } else { State::PathFollowing });
                    }
                }
                if !self.amnesiac() {
                    self.send(Body::Progress { master: message.from, arrived: self.arrived, answers: message.stamp });
                }
            }
            Body::Progress { master, arrived, answers } => {
                if message.term == term && *master == self.me && self.is_master() {
                    let answered = if self.mutation == Mutation::LocalClockLease { now } else { *answers };
                    if answered <= now {
                        let answer = self.answers.entry(message.from).or_insert(Answer {
                            answered,
                            arrived: *arrived,
                            theirs: message.stamp,
                        });
                        answer.answered = answer.answered.max(answered);
                        if message.stamp >= answer.theirs {
                            answer.theirs = message.stamp;
                            answer.arrived = *arrived;
                        }
                    }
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
        self.advance(now);
        let now = self.now;
        // A driving robot whose master went quiet stops.
        if self.driving.is_some_and(|d| d.until.is_some_and(|until| now >= until)) {
            self.stop_driving();
        }
        if self.persistent.object.is_none() || self.amnesiac() {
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
                    .map(|(_, a)| a.answered)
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

#[cfg(test)]
mod tests {
    use super::*;

    const SWARM: [Id; 3] = [1, 2, 3];

    fn at(ms: u64) -> Stamp {
        Stamp::from_millis(ms)
    }

    fn message(from: Id, term: u64, stamp_ms: u64, body: Body) -> Message {
        Message { from, term, depth: 0, stamp: at(stamp_ms), body }
    }

    fn node(me: Id, persistent: Option<Persistent>) -> TaskNode {
        TaskNode::new(me, &SWARM, TaskConfig::default(), persistent, at(0))
    }

    fn votes(out: &[Message]) -> Vec<(Id, bool)> {
        out.iter()
            .filter_map(|m| match m.body {
                Body::Vote { candidate, granted, .. } => Some((candidate, granted)),
                _ => None,
            })
            .collect()
    }

    const OBJECT: [f64; 2] = [0.45, 0.2];

    #[test]
    fn without_its_state_a_robot_neither_votes_nor_answers_until_its_wait_is_over() {
        let mut n = node(2, None);
        assert!(n.in_amnesia_wait() && n.amnesia_until().is_none(), "the wait starts with the first time handed");
        n.on_tick(at(0));
        assert_eq!(n.amnesia_until(), Some(at(TaskConfig::default().amnesia_wait_ms())));
        n.on_message(&message(1, 4, 500, Body::Task { object: OBJECT }), at(500));
        assert_eq!(votes(&n.take_messages()), vec![(1, false)], "it may have voted in term 4 already");
        n.on_message(&message(1, 4, 600, Body::TaskSuccessful { object: None }), at(600));
        assert!(n.take_messages().is_empty(), "no answer feeds a master's lease during the wait");
        // After the wait: not in a term it heard during the wait, but in a later one.
        n.on_tick(at(1_000));
        assert!(!n.in_amnesia_wait());
        n.on_message(&message(3, 4, 1_010, Body::Task { object: OBJECT }), at(1_010));
        assert_eq!(votes(&n.take_messages()), vec![(3, false)]);
        n.on_message(&message(3, 5, 1_020, Body::Task { object: OBJECT }), at(1_020));
        assert_eq!(votes(&n.take_messages()), vec![(3, true)]);
        assert_eq!(n.persistent().voted_for, Some(3));
    }

    #[test]
    fn with_its_state_a_restarted_robot_keeps_its_vote() {
        let mut n = node(2, Some(Persistent { term: 4, voted_for: Some(1), object: Some(OBJECT) }));
        assert!(!n.in_amnesia_wait());
        n.on_message(&message(3, 4, 10, Body::Task { object: OBJECT }), at(10));
        assert_eq!(votes(&n.take_messages()), vec![(3, false)]);
        n.on_message(&message(1, 4, 20, Body::Task { object: OBJECT }), at(20));
        assert_eq!(votes(&n.take_messages()), vec![(1, true)], "the same candidate again");
    }

    /// Robot 1 stands at `t0` and robot 2's vote, answering that `task`, arrives at `vote_at`.
    fn master_elected(t0: u64, vote_at: u64) -> TaskNode {
        let mut n = node(1, Some(Persistent::default()));
        n.on_object_detected(OBJECT, at(t0));
        let task = n.take_messages().into_iter().find(|m| matches!(m.body, Body::Task { .. })).expect("stands");
        assert_eq!(task.stamp, at(t0));
        let vote = Body::Vote { candidate: 1, granted: true, answers: task.stamp };
        n.on_message(&message(2, 1, vote_at, vote), at(vote_at));
        n
    }

    fn commands_sent(out: &[Message]) -> usize {
        out.iter().filter(|m| matches!(m.body, Body::PathFollowing { .. })).count()
    }

    #[test]
    fn the_masters_lease_runs_from_the_request_its_answers_answer() {
        // The vote came back at once: the lease runs 300 ms from the task.
        let mut n = master_elected(100, 110);
        assert_eq!(commands_sent(&n.take_messages()), 1);
        n.on_tick(at(390));
        assert_eq!(commands_sent(&n.take_messages()), 1, "290 ms after the task");
        n.on_tick(at(460));
        assert_eq!(commands_sent(&n.take_messages()), 0, "360 ms after it: no majority lease");
        assert!(!n.commanding(at(460)));
        // A vote delayed by 290 ms leaves 10 ms of lease, not 300.
        let mut late = master_elected(100, 390);
        assert_eq!(commands_sent(&late.take_messages()), 1);
        late.on_tick(at(460));
        assert_eq!(commands_sent(&late.take_messages()), 0);
    }

    #[test]
    fn an_answer_naming_a_request_from_the_future_gives_no_lease() {
        let mut n = node(1, Some(Persistent::default()));
        n.on_object_detected(OBJECT, at(100));
        n.take_messages();
        let forged = Body::Vote { candidate: 1, granted: true, answers: at(10_000) };
        n.on_message(&message(2, 1, 110, forged), at(110));
        assert!(!n.is_master());
    }

    fn follower() -> TaskNode {
        let mut n = node(2, Some(Persistent { term: 1, voted_for: Some(1), object: Some(OBJECT) }));
        n.on_message(&message(1, 1, 0, Body::TaskSuccessful { object: None }), at(100));
        n.take_messages();
        n
    }

    fn drives(n: &mut TaskNode) -> Vec<Command> {
        n.take_commands()
    }

    #[test]
    fn a_robot_drives_for_its_follower_lease_from_its_own_answer() {
        let mut n = follower();
        let command = |ack_ms| Body::PathFollowing { slots: vec![1, 2, 3], acks: vec![(2, at(ack_ms))] };
        // The command returns an answer the robot sent at 100 ms: it drives until 350 ms.
        n.on_message(&message(1, 1, 105, command(100)), at(110));
        assert_eq!(drives(&mut n), vec![Command::Drive { master: 1, term: 1 }]);
        n.on_tick(at(340));
        assert!(drives(&mut n).is_empty());
        n.on_tick(at(350));
        assert_eq!(drives(&mut n), vec![Command::Stop]);
        // A command that arrives 300 ms late returns an answer older than the lease: no drive.
        n.on_message(&message(1, 1, 120, command(110)), at(420));
        assert!(drives(&mut n).is_empty(), "a late command does not drive");
        assert_eq!(n.driving(), None);
        // Without an answer of its own in it, a command does not drive either.
        n.on_message(
            &message(1, 1, 430, Body::PathFollowing { slots: vec![1, 2, 3], acks: vec![(3, at(425))] }),
            at(431),
        );
        assert!(drives(&mut n).is_empty());
        // Every command is answered, naming its stamp.
        let answers: Vec<Stamp> = n
            .take_messages()
            .iter()
            .filter_map(|m| match m.body {
                Body::Progress { answers, .. } => Some(answers),
                _ => None,
            })
            .collect();
        assert_eq!(answers, vec![at(105), at(120), at(430)]);
    }

    #[test]
    fn mutations_change_what_they_say() {
        // Vote twice.
        let mut n = node(2, Some(Persistent { term: 1, voted_for: Some(1), object: Some(OBJECT) }))
            .with_mutation(Mutation::VoteTwice);
        n.on_message(&message(3, 1, 10, Body::Task { object: OBJECT }), at(10));
        assert_eq!(votes(&n.take_messages()), vec![(3, true)]);
        // No amnesia wait.
        assert!(!node(2, None).with_mutation(Mutation::NoAmnesiaWait).in_amnesia_wait());
        // A lease from the local clock: a vote that took 290 ms still gives 300 ms of lease.
        let mut n = node(1, Some(Persistent::default())).with_mutation(Mutation::LocalClockLease);
        n.on_object_detected(OBJECT, at(100));
        n.take_messages();
        n.on_message(&message(2, 1, 390, Body::Vote { candidate: 1, granted: true, answers: at(100) }), at(390));
        n.on_tick(at(460));
        assert!(n.commanding(at(460)));
    }
}
