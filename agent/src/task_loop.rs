//! The robot's part in the swarm's task, sans-IO: its LiDAR cylinder detector confirms the
//! target over a few scans, its task node (swarm-consensus) takes part in the election, as
//! master it plans the formation from the peers' shared poses, and it follows the path its
//! master sent, through the robot's wheel loop when it has one; the emergency stop pauses it all
//! and brakes the wheels. Scans, probes, liveliness, task messages, wheel readings and time in;
//! task messages, the body twist and wheel commands out.

use std::collections::BTreeMap;

use swarm_consensus::follow::{FollowStatus, FollowerConfig, PathFollower, Twist};
use swarm_consensus::formation::{plan, FormationConfig};
use swarm_consensus::paths::{ArenaMap, FreeGrid, Obstacle, PlannerConfig};
use swarm_consensus::peers::{GoneReason, PeerConfig, PeerEvent, PeerTable};
use swarm_consensus::task::{Command, Persistent, State, TaskConfig, TaskNode};
use swarm_consensus::wire::{from_wire, to_wire, Outgoing};
use swarm_protocols::{
    Covariance2, MessageCounter, Pose2, Probe, RobotId, RobotPath, Stamp, SwarmMessage, WheelCommands, WheelReadings,
};

use swarm_robot::control::TwistDrive;
use swarm_robot::kinematics::BodyTwist;

use crate::lidar::cylinders::{classify, detect, fit_circle, fuse, CylinderConfig, Identity};

/// Everything the task loop needs to know.
#[derive(Debug, Clone)]
pub struct TaskLoopConfig {
    /// The configured swarm (a majority of it elects the master).
    pub swarm: Vec<u32>,
    /// The target's radius, metres.
    pub target_radius_m: f64,
    /// How far a fitted radius may be from it, metres.
    pub radius_tolerance_m: f64,
    /// A circle within this of a peer's shared pose is that peer, metres.
    pub peer_gate_m: f64,
    /// Sightings fused before the target counts as detected.
    pub sightings: usize,
    /// The arena for planning.
    pub arena: ArenaMap,
    /// Formation parameters.
    pub formation: FormationConfig,
    /// Path planner parameters.
    pub planner: PlannerConfig,
    /// Path follower parameters.
    pub follower: FollowerConfig,
    /// Election timing.
    pub task: TaskConfig,
    /// Peer table parameters.
    pub peers: PeerConfig,
    /// Detector parameters.
    pub detector: CylinderConfig,
    /// With no target known this long after the first step, the robot searches for it
    /// (milliseconds; `None`: it waits where it stands).
    pub search_after_ms: Option<u64>,
}

/// Search waypoints lie on a grid of this pitch over the arena's free floor, metres.
pub const SEARCH_PITCH_M: f64 = 0.6;
/// A search waypoint counts as seen once the robot has been this close to it, metres.
pub const SEARCH_SEEN_M: f64 = 0.35;

/// The robot's search for the target: the waypoints still to visit and the leg driven now.
#[derive(Debug)]
struct Search {
    unseen: Vec<[f64; 2]>,
    leg: Option<PathFollower>,
}

/// One robot's task loop.
#[derive(Debug)]
pub struct TaskLoop {
    me: RobotId,
    config: TaskLoopConfig,
    node: TaskNode,
    peers: PeerTable,
    counter: MessageCounter,
    sightings: Vec<([f64; 2], [[f64; 2]; 2])>,
    object_estimate: (Covariance2, f64, f64),
    /// As master: the paths planned for each term.
    plans: BTreeMap<u64, Vec<RobotPath>>,
    /// The path the master of each term sent for this robot.
    paths: BTreeMap<u64, RobotPath>,
    follower: Option<(u64, PathFollower)>,
    driving: Option<u64>,
    last_step: Option<Stamp>,
    status: Option<FollowStatus>,
    outgoing: Vec<SwarmMessage>,
    own_pose: Option<Pose2>,
    /// The robot's wheel loop, when the loop drives the wheels itself.
    drive: Option<TwistDrive>,
    /// The emergency stop is engaged.
    paused: bool,
    /// The first step's time: robots not seen at all by `MISSING_AFTER_MS` later are out.
    first_step: Option<Stamp>,
    /// After a failed formation plan: not again before this time.
    plan_retry_at: Option<Stamp>,
    plan_failures: u64,
    search: Option<Search>,
}

/// A formation plan that failed (no collision-free assignment) is tried again this much later
/// (the robots will have moved, a departed one may be back), milliseconds.
pub const PLAN_RETRY_MS: u64 = 1_000;

/// A robot of the swarm whose token and probes have not been seen this long after the loop's
/// first step is counted as departed (it rejoins with its first probe or token), milliseconds.
pub const MISSING_AFTER_MS: u64 = 3_000;

/// Where a peer was last seen: its latest probe's position.
fn last_seen(peers: &PeerTable, id: RobotId) -> Option<[f64; 2]> {
    peers.get(id).and_then(|p| p.probe.as_ref()).map(|p| [p.pose.x, p.pose.y])
}

/// A robot-sized disc to plan around.
fn disc(centre: [f64; 2], radius_m: f64) -> Obstacle {
    Obstacle::Circle { centre, radius_m }
}

fn rotate(covariance: [[f64; 2]; 2], theta: f64) -> [[f64; 2]; 2] {
    let (s, c) = theta.sin_cos();
    let r = [[c, -s], [s, c]];
    let mut out = [[0.0; 2]; 2];
    for (i, row) in out.iter_mut().enumerate() {
        for (j, value) in row.iter_mut().enumerate() {
            *value = (0..2).map(|a| (0..2).map(|b| r[i][a] * covariance[a][b] * r[j][b]).sum::<f64>()).sum();
        }
    }
    out
}

impl TaskLoop {
    /// A loop for robot `me`, its node restored from `persistent` (`None`: nothing on disk, so
    /// the node waits out its amnesia wait first), its messages of process `incarnation`.
    pub fn new(
        me: RobotId,
        config: TaskLoopConfig,
        persistent: Option<Persistent>,
        incarnation: u64,
        now: Stamp,
    ) -> Self {
        let node = TaskNode::new(me.0, &config.swarm, config.task, persistent, now);
        let peers = PeerTable::new(me, config.peers);
        let object_estimate = (Covariance2::ZERO, config.target_radius_m, 0.0);
        TaskLoop {
            me,
            config,
            node,
            peers,
            counter: MessageCounter::new(incarnation),
            sightings: Vec::new(),
            object_estimate,
            plans: BTreeMap::new(),
            paths: BTreeMap::new(),
            follower: None,
            driving: None,
            last_step: None,
            status: None,
            outgoing: Vec::new(),
            own_pose: None,
            drive: None,
            paused: false,
            first_step: None,
            plan_retry_at: None,
            plan_failures: 0,
            search: None,
        }
    }

    /// The loop drives the wheels through `drive` ([`on_wheels`](Self::on_wheels) returns its
    /// commands).
    pub fn with_drive(mut self, drive: TwistDrive) -> Self {
        self.drive = Some(drive);
        self
    }

    /// Whether the emergency stop holds the robot.
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// The emergency stop engaged or released. Engaged, the task pauses and the wheels get a
    /// braking command at once (returned, with a drive), not at the next wheel reading.
    pub fn on_estop(&mut self, engaged: bool, stamp: Stamp) -> Option<WheelCommands> {
        self.paused = engaged;
        if engaged {
            self.drive.as_mut().map(|d| d.stop_now(stamp))
        } else {
            None
        }
    }

    /// At each wheel reading (the robot's control rate), with the robot's estimate at the
    /// reading's stamp (pose, row-major covariance) if it has one: the task's step, and the
    /// wheel command for its twist (with a drive). Paused by the emergency stop, no step, and
    /// the wheels are braked and held.
    pub fn on_wheels(
        &mut self,
        readings: &WheelReadings,
        estimate: Option<(Pose2, [[f64; 3]; 3])>,
    ) -> Option<WheelCommands> {
        if self.paused {
            return self.drive.as_mut().map(|d| d.hold(readings));
        }
        let stamp = readings.stamp;
        let twist = match estimate {
            Some((pose, covariance)) => self.step(&pose, &covariance, stamp),
            None => Twist::default(),
        };
        let body = BodyTwist { vx_m_s: twist.vx_m_s, vy_m_s: twist.vy_m_s, omega_rad_s: twist.omega_rad_s };
        self.drive.as_mut().map(|d| d.command(readings, &body).0)
    }

    /// The node's state.
    pub fn state(&self) -> State {
        self.node.state()
    }

    /// The node (term, master, completion).
    pub fn node(&self) -> &TaskNode {
        &self.node
    }

    /// The follower's last status.
    pub fn status(&self) -> Option<FollowStatus> {
        self.status
    }

    /// One scan's points in the base frame, with the robot's pose when it was taken.
    pub fn on_scan(&mut self, points_in_base: &[[f64; 2]], map_from_base: &Pose2, now: Stamp) {
        if self.node.persistent().object.is_some() {
            return;
        }
        let (s, c) = map_from_base.theta.sin_cos();
        let to_world = |p: [f64; 2]| [map_from_base.x + c * p[0] - s * p[1], map_from_base.y + s * p[0] + c * p[1]];
        let peers: Vec<(u32, [f64; 2])> = self
            .peers
            .present(now)
            .iter()
            .filter_map(|(id, _)| last_seen(&self.peers, *id).map(|c| (id.0, c)))
            .collect();
        let d = &self.config.detector;
        for circle in detect(points_in_base, d) {
            if classify(
                to_world(circle.centre),
                &circle,
                self.config.target_radius_m,
                self.config.radius_tolerance_m,
                &peers,
                self.config.peer_gate_m,
            ) != Identity::Target
            {
                continue;
            }
            let run: Vec<[f64; 2]> = points_in_base
                .iter()
                .filter(|p| (p[0] - circle.centre[0]).hypot(p[1] - circle.centre[1]) < circle.radius_m + 0.05)
                .copied()
                .collect();
            if let Some(refined) = fit_circle(&run, Some(self.config.target_radius_m), d.range_sigma_m) {
                self.sightings.push((to_world(refined.centre), rotate(refined.centre_covariance, map_from_base.theta)));
            }
        }
        if self.sightings.len() >= self.config.sightings.max(1) {
            if let Some((centre, covariance)) = fuse(&self.sightings) {
                if let Ok(cov) = Covariance2::symmetrized(covariance) {
                    self.object_estimate = (cov, self.config.target_radius_m, 0.0);
                }
                self.node.on_object_detected(centre, now);
            }
        }
    }

    /// A peer's probe.
    pub fn on_probe(&mut self, probe: &Probe, now: Stamp) {
        self.peers.on_probe(probe, now);
    }

    /// A peer's liveliness token appeared or vanished.
    pub fn on_liveliness(&mut self, id: RobotId, alive: bool, now: Stamp) {
        self.peers.on_liveliness(id, alive, now);
    }

    /// A message from a task key.
    pub fn on_task_message(&mut self, message: &SwarmMessage, now: Stamp) {
        if let SwarmMessage::PathFollowing(m) = message {
            if let Some(path) = m.paths.iter().find(|p| p.robot_id == self.me && !p.waypoints.is_empty()) {
                self.paths.entry(m.term).or_insert_with(|| path.clone());
            }
        }
        if let Some(decoded) = from_wire(message) {
            self.node.on_message(&decoded, now);
        }
    }

    /// Plans the formation as the master of the current term, once the poses of the whole swarm
    /// are known.
    fn plan_as_master(&mut self, stamp: Stamp) {
        let term = self.node.term();
        if !self.node.commanding(stamp) || self.plans.contains_key(&term) {
            return;
        }
        // A plan that failed is tried again after a while, not at every step.
        if self.plan_retry_at.is_some_and(|at| stamp < at) {
            return;
        }
        let Some(object) = self.node.persistent().object else { return };
        // Robots that departed since the term was won (never seen at all, or gone) get no path:
        // waiting for their poses would hold the plan for ever.
        let departed: Vec<u32> = self.node.departed().collect();
        let members: Vec<u32> = self.node.formation().iter().copied().filter(|id| !departed.contains(id)).collect();
        let mut starts = Vec::with_capacity(members.len());
        for &id in &members {
            let pose = if id == self.me.0 {
                self.own_pose
            } else {
                self.peers.get(RobotId(id)).and_then(|p| p.probe.as_ref()).map(|p| p.pose)
            };
            let Some(pose) = pose else { return };
            starts.push([pose.x, pose.y]);
        }
        // A departed robot stands where it was last seen: an obstacle to plan around.
        let mut arena = self.config.arena.clone();
        let r = self.config.formation.robot_radius_m;
        arena
            .obstacles
            .extend(self.node.departed().filter_map(|id| last_seen(&self.peers, RobotId(id))).map(|c| disc(c, r)));
        let Ok(formation) =
            plan(&arena, object, self.config.target_radius_m, &starts, &self.config.formation, &self.config.planner)
        else {
            self.plan_retry_at = Some(stamp.after_millis(PLAN_RETRY_MS));
            self.plan_failures += 1;
            return;
        };
        let paths: Vec<RobotPath> = members
            .iter()
            .enumerate()
            .map(|(i, &id)| {
                let slot = formation.slots[formation.slot_of[i]];
                let timed = &formation.paths[i];
                RobotPath {
                    robot_id: RobotId(id),
                    depart_ns: Stamp(stamp.0 + (timed.depart_s * 1e9) as u64),
                    waypoints: timed.waypoints.iter().map(|w| Pose2::new(w[0], w[1], slot.theta)).collect(),
                }
            })
            .collect();
        if let Some(mine) = paths.iter().find(|p| p.robot_id == self.me) {
            self.paths.insert(term, mine.clone());
        }
        self.plans.insert(term, paths);
    }

    /// Time passes: the robot at `pose` (covariance row-major) at `stamp` on the swarm's
    /// clock. Returns the twist to drive.
    pub fn step(&mut self, pose: &Pose2, covariance: &[[f64; 3]; 3], stamp: Stamp) -> Twist {
        self.own_pose = Some(*pose);
        self.peers.on_tick(stamp);
        self.track_departures(stamp);
        self.node.on_tick(stamp);
        self.plan_as_master(stamp);
        for command in self.node.take_commands() {
            match command {
                Command::Drive { term, .. } => self.driving = Some(term),
                Command::Stop => self.driving = None,
            }
        }
        let dt_s = self.last_step.map_or(0.0, |last| stamp.millis_since(last) as f64 * 1e-3);
        self.last_step = Some(stamp);
        let mut twist = Twist::default();
        if let Some(term) = self.driving {
            if self.follower.as_ref().is_none_or(|(t, _)| *t != term) {
                if let Some(path) = self.paths.get(&term) {
                    let waypoints: Vec<[f64; 2]> = path.waypoints.iter().map(|w| [w.x, w.y]).collect();
                    let heading = path.waypoints.last().map_or(pose.theta, |w| w.theta);
                    let follower =
                        PathFollower::new(self.config.follower, waypoints, heading, path.depart_ns.as_secs_f64());
                    self.follower = Some((term, follower));
                }
            }
            if let Some((_, follower)) = self.follower.as_mut() {
                let (t, status) = follower.step([pose.x, pose.y, pose.theta], covariance, stamp.as_secs_f64(), dt_s);
                twist = t;
                self.status = Some(status);
                self.node.on_arrived(status == FollowStatus::Arrived, stamp);
            }
        }
        if self.driving.is_none() {
            if let Some(t) = self.search_step(pose, covariance, stamp, dt_s) {
                twist = t;
            }
        }
        let term = self.node.term();
        let paths = self.plans.get(&term).cloned().unwrap_or_default();
        let outgoing = Outgoing { object_estimate: self.object_estimate, paths: &paths };
        for message in self.node.take_messages() {
            self.outgoing.push(to_wire(&message, &mut self.counter, &outgoing));
        }
        twist
    }

    /// Tells the task node which robots left (token gone, or never seen since start-up) and
    /// which came back; a robot only silent for a while stays in.
    fn track_departures(&mut self, now: Stamp) {
        for event in self.peers.take_events() {
            match event {
                PeerEvent::Joined(id) => self.node.on_peer_departed(id.0, false),
                PeerEvent::Gone(id, GoneReason::Liveliness) => self.node.on_peer_departed(id.0, true),
                PeerEvent::Gone(_, GoneReason::Silent) => {}
            }
        }
        let first = *self.first_step.get_or_insert(now);
        // Marking a never-seen robot again is a no-op, so no flag keeps this to once.
        if now >= first.after_millis(MISSING_AFTER_MS) {
            for &id in &self.config.swarm {
                if id != self.me.0 && self.peers.get(RobotId(id)).is_none() {
                    self.node.on_peer_departed(id, true);
                }
            }
        }
    }

    /// While no target is known (and `search_after_ms` has passed): drive from one unseen
    /// waypoint of the arena's floor to the nearest next, planned around the walls, obstacles
    /// and the peers where they were last seen. Returns the twist, or `None` when not
    /// searching (the search ends for good once a target is known).
    fn search_step(&mut self, pose: &Pose2, covariance: &[[f64; 3]; 3], stamp: Stamp, dt_s: f64) -> Option<Twist> {
        let after = self.config.search_after_ms?;
        if self.node.persistent().object.is_some() || self.node.state() != State::Idle {
            self.search = None;
            return None;
        }
        if stamp < self.first_step?.after_millis(after) {
            return None;
        }
        let r = self.config.formation.robot_radius_m;
        let arena = &self.config.arena;
        let search = self.search.get_or_insert_with(|| {
            let [x0, y0, x1, y1] = arena.bounds;
            let mut unseen = Vec::new();
            let mut y = y0 + SEARCH_PITCH_M / 2.0;
            while y < y1 {
                let mut x = x0 + SEARCH_PITCH_M / 2.0;
                while x < x1 {
                    if arena.clearance([x, y]) >= r + 0.1 {
                        unseen.push([x, y]);
                    }
                    x += SEARCH_PITCH_M;
                }
                y += SEARCH_PITCH_M;
            }
            Search { unseen, leg: None }
        });
        search.unseen.retain(|w| (w[0] - pose.x).hypot(w[1] - pose.y) > SEARCH_SEEN_M);
        let arrived = match search.leg.as_mut() {
            Some(leg) => {
                let (twist, status) = leg.step([pose.x, pose.y, pose.theta], covariance, stamp.as_secs_f64(), dt_s);
                if status != FollowStatus::Arrived {
                    return Some(twist);
                }
                true
            }
            None => true,
        };
        if arrived {
            search.leg = None;
            let peers: Vec<Obstacle> = self
                .peers
                .present(stamp)
                .iter()
                .filter_map(|(id, _)| last_seen(&self.peers, *id))
                .map(|c| disc(c, r))
                .collect();
            let grid = FreeGrid::new(arena, r, &peers, &self.config.planner);
            let mut candidates = search.unseen.clone();
            candidates.sort_by(|a, b| {
                let d = |w: &[f64; 2]| (w[0] - pose.x).hypot(w[1] - pose.y);
                d(a).total_cmp(&d(b))
            });
            // The nearest reachable one; those out of reach are dropped.
            for goal in candidates {
                if let Some(path) = grid.path([pose.x, pose.y], goal) {
                    search.leg = Some(PathFollower::new(self.config.follower, path, pose.theta, stamp.as_secs_f64()));
                    break;
                }
                search.unseen.retain(|w| *w != goal);
            }
        }
        Some(Twist::default())
    }

    /// Formation plans that failed so far (as master).
    pub fn plan_failures(&self) -> u64 {
        self.plan_failures
    }

    /// Task messages to publish on this robot's task key.
    pub fn take_outgoing(&mut self) -> Vec<SwarmMessage> {
        std::mem::take(&mut self.outgoing)
    }
}
