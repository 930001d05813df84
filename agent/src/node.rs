//! The agent's decision core as a sans-IO state machine: what each input does (admission, spoof
//! checks, the emergency stop, the localizer, task routing) and what the robot must send or
//! log because of it. The binary owns the select loop, the bus and the devices.
//!
//! Admission, in the order it is applied:
//! - a bus sample must decode on its key: the key in this swarm, the kind allowed there, the
//!   key's robot id the payload's, within the size limit, every number finite (else `malformed`
//!   or `spoofed`, and the decoder's reason in `dropped`);
//! - scans, wheel readings and ground truths must be this robot's (`wrong_robot`);
//! - every sender's messages must be fresh on their topic: a new incarnation, or a message id
//!   above the last one seen (`out_of_sequence`);
//! - a probe or task message with this robot's id must be one this process sent (`spoofed`);
//! - with a task, probes and task messages must come from the configured swarm (`unknown_robot`).

use std::collections::BTreeMap;
use std::fmt;

use nalgebra::Matrix3;
use serde::Serialize;
use swarm_protocols::{
    decode_on_key, Covariance3, DecodeErrorKind, Estop, GroundTruth, MessageCounter, Pose2, PoseSource, Probe,
    Received, RobotId, Scan, SequenceTracker, SimMessage, Stamp, SwarmMessage, SwarmName, Topic, WheelCommands,
    WheelReadings,
};
use swarm_robot::control::{TwistDrive, WheelSpeedConfig};

use crate::fix_guard::{Decision, FixGuard, FixGuardConfig};
use crate::fusion::Rejection;
use crate::lidar::cloud::{transformer, Cloud};
use crate::localizer::{LocalizeError, Localizer, LocalizerConfig};
use crate::source_watch::{SourceWatch, SourceWatchConfig, Verdict};
use crate::task_loop::{TaskLoop, TaskLoopConfig};
use swarm_consensus::task::Persistent;

/// What the node is built from.
#[derive(Debug, Clone)]
pub struct NodeConfig {
    /// This robot.
    pub id: RobotId,
    /// The swarm it belongs to.
    pub swarm: SwarmName,
    /// This process's incarnation (in every message it sends).
    pub incarnation: u64,
    /// The localizer.
    pub localizer: LocalizerConfig,
    /// Probes per second of the robot's clock.
    pub probe_rate_hz: f64,
    /// The swarm's task, if the robot takes part in one.
    pub task: Option<TaskLoopConfig>,
    /// Whether the task drives the wheels.
    pub drive: bool,
    /// What the task's state file held (`None`: there was none, so the task's node waits out
    /// its amnesia wait before it votes, answers or stands).
    pub task_state: Option<Persistent>,
}

/// How far ahead of the robot's clock a fix may be stamped: the clocks of the camera host and
/// the robots agree within milliseconds under chrony (docs/DEPLOY.md); a second is generous.
const MAX_FIX_AHEAD_NS: u64 = 1_000_000_000;

/// One input to the node.
#[derive(Debug, Clone, PartialEq)]
pub enum Input {
    /// A scan of this robot's LiDAR (its device, or the simulator's).
    Scan(Scan),
    /// A reading of this robot's wheels.
    Wheels(WheelReadings),
    /// The overhead camera's fix of a robot.
    GroundTruth(GroundTruth),
    /// A robot's shared pose.
    Probe(Probe),
    /// A message of the swarm's task protocol.
    Task(SwarmMessage),
    /// An emergency stop, engaged or released.
    Estop(Estop),
    /// A robot's liveliness token appeared (`alive`) or went, by its key.
    Liveliness {
        /// The token's key.
        key: String,
        /// Whether it appeared.
        alive: bool,
    },
    /// The robot's clock: the simulator's, or the wall clock with real devices. It only moves
    /// forward.
    Tick(Stamp),
    /// A device failed for good (the reason).
    DeviceFault(String),
}

/// What the node asks of the outside.
#[derive(Debug, Clone, PartialEq)]
pub enum Output {
    /// Publish this robot's probe.
    Probe(Probe),
    /// Publish this task message on the robot's task key.
    Task(SwarmMessage),
    /// Send this command to the wheels.
    WheelCommand(WheelCommands),
    /// The emergency stop changed: the servos' own brake is to engage (true) or let go.
    Estop(bool),
    /// Something to log.
    Event(Event),
    /// Stop the agent: a device failed (the reason).
    Shutdown(String),
}

/// How loud an event is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Level {
    /// Routine.
    Info,
    /// Worth a look.
    Warn,
    /// Something is broken.
    Error,
}

/// Something that happened, for the log.
#[derive(Debug, Clone, PartialEq)]
pub enum Event {
    /// A sample that does not decode on its key.
    Malformed {
        /// The sample's key.
        key: String,
        /// The decoder's reason.
        reason: String,
    },
    /// A message whose sender id lies.
    Spoofed {
        /// Where it came from.
        key: String,
        /// What gave it away.
        reason: String,
    },
    /// A probe or task message from a robot outside the configured swarm.
    OutsideSwarm {
        /// Where it came from.
        key: String,
        /// Its robot id.
        robot: RobotId,
    },
    /// A message the agent has no use for on that key.
    Unexpected {
        /// Where it came from.
        key: String,
        /// The message.
        what: String,
    },
    /// The filter did not fuse an input (the odometry still took it).
    NotFused {
        /// The input.
        what: &'static str,
        /// The filter's reason.
        reason: String,
    },
    /// The wheel or LiDAR odometry refused an input.
    Refused {
        /// The input.
        what: &'static str,
        /// The reason.
        reason: String,
    },
    /// The filter started again from the camera after disagreeing with it for too long.
    Refounded {
        /// The camera's pose it started from.
        pose: Pose2,
    },
    /// A fix stamped further ahead of the robot's clock than clocks can differ.
    FromTheFuture {
        /// The key.
        key: String,
        /// How far ahead, seconds.
        ahead_s: f64,
    },
    /// Two processes speak as one sender at once: an older incarnation kept speaking after a
    /// newer one appeared (a forger beside the real process, or a replay).
    TwoSources {
        /// The key.
        key: String,
        /// The newest incarnation and the older one.
        incarnations: (u64, u64),
    },
    /// A source the filter refused for a run of fixes while another source agreed with it.
    ConflictingFixes {
        /// The refused source: camera id and incarnation.
        refused: (u32, u64),
        /// The source the filter accepted.
        accepted: (u32, u64),
    },
    /// One source's fixes sat at a steady offset from the estimate for a whole run, with no
    /// other source agreeing with the filter: the filter starts again from them.
    SteadyOffset {
        /// The source: camera id and incarnation.
        source: (u32, u64),
        /// The offset, fix minus estimate (x, y in metres, heading in radians).
        offset: [f64; 3],
    },
    /// The emergency stop was engaged.
    EstopEngaged {
        /// Who engaged it.
        sender: RobotId,
    },
    /// The emergency stop was released.
    EstopReleased {
        /// Who released it.
        sender: RobotId,
    },
    /// The filter's covariance cannot be sent: no probe this time.
    InvalidCovariance {
        /// The filter's covariance.
        covariance: Matrix3<f64>,
    },
    /// A device failed.
    DeviceFault {
        /// The reason.
        why: String,
    },
}

impl Event {
    /// How loud it is.
    pub fn level(&self) -> Level {
        match self {
            Event::NotFused { .. } => Level::Info,
            Event::InvalidCovariance { .. } | Event::DeviceFault { .. } => Level::Error,
            _ => Level::Warn,
        }
    }
}

impl fmt::Display for Event {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Event::Malformed { key, reason } => write!(f, "dropped a malformed message on {key}: {reason}"),
            Event::Spoofed { key, reason } => write!(f, "dropped a spoofed message on {key}: {reason}"),
            Event::OutsideSwarm { key, robot } => {
                write!(f, "dropped a message from robot {robot}, outside the swarm, on {key}")
            }
            Event::Unexpected { key, what } => write!(f, "unexpected message on {key}: {what}"),
            Event::NotFused { what, reason } => write!(f, "{what} not fused: {reason}"),
            Event::Refused { what, reason } => write!(f, "{what} refused: {reason}"),
            Event::Refounded { pose } => write!(
                f,
                "the estimate disagreed with the camera for too many fixes in a row: started again from the camera \
                 at x {} y {} theta {}",
                pose.x, pose.y, pose.theta
            ),
            Event::FromTheFuture { key, ahead_s } => write!(
                f,
                "dropped a fix on {key} stamped {ahead_s:.3} s ahead of this robot's clock (a clock far off, or a forger)"
            ),
            Event::TwoSources { key, incarnations: (newest, older) } => write!(
                f,
                "ALARM: two sources on {key} at once (incarnations {newest} and {older}): a second process speaks \
                 as this sender; its messages cannot re-found the filter or enter the peer table until one falls silent"
            ),
            Event::ConflictingFixes { refused, accepted } => write!(
                f,
                "ALARM: camera {} (incarnation {}) disagrees with the estimate while camera {} (incarnation {}) agrees: \
                 its fixes are refused and cannot re-found the filter",
                refused.0, refused.1, accepted.0, accepted.1
            ),
            Event::SteadyOffset { source, offset } => write!(
                f,
                "ALARM: camera {} (incarnation {}) sat at a steady offset from the estimate (x {:.3} m, y {:.3} m, \
                 theta {:.3} rad) with no other source agreeing with the filter",
                source.0, source.1, offset[0], offset[1], offset[2]
            ),
            Event::EstopEngaged { sender } => {
                write!(f, "EMERGENCY STOP from {sender}: wheels to zero, task paused")
            }
            Event::EstopReleased { sender } => write!(f, "emergency stop released by {sender}: task resumes"),
            Event::InvalidCovariance { covariance } => {
                write!(f, "the filter's covariance is not valid: {covariance:?}")
            }
            Event::DeviceFault { why } => write!(f, "a device failed: {why}"),
        }
    }
}

/// What the agent saw and did; printed in its periodic log and final summary.
#[derive(Debug, Default, Clone, PartialEq, Serialize)]
pub struct Counters {
    /// Scans admitted.
    pub scans: u64,
    /// Scans the LiDAR odometry refused.
    pub scans_refused: u64,
    /// Scans the filter did not fuse.
    pub scans_not_fused: u64,
    /// Wheel readings admitted.
    pub wheel_readings: u64,
    /// Wheel readings the wheel odometry refused.
    pub wheel_readings_refused: u64,
    /// Wheel readings the filter did not fuse.
    pub wheel_readings_not_fused: u64,
    /// Ground truths admitted.
    pub ground_truth: u64,
    /// Ground truths the filter did not fuse.
    pub ground_truth_not_fused: u64,
    /// Payloads that do not decode (syntax, size, schema, NaN, covariance, wrong kind for the
    /// key): by reason in `dropped`.
    pub malformed: u64,
    /// Messages whose sender id lies: a payload id that is not its key's, or this robot's own id
    /// on a message it did not send.
    pub spoofed: u64,
    /// Task messages and probes from a robot outside the configured swarm.
    pub unknown_robot: u64,
    /// Every message refused by the decoder, by reason.
    pub dropped: BTreeMap<&'static str, u64>,
    /// Scans, wheel readings or ground truths of another robot.
    pub wrong_robot: u64,
    /// Messages not newer than the last one of their sender on their topic.
    pub out_of_sequence: u64,
    /// Probes published.
    pub probes: u64,
    /// Probes due while the filter had no estimate yet.
    pub probes_skipped_uninitialised: u64,
    /// Peers' probes admitted.
    pub peer_probes: u64,
    /// Peers' task messages admitted.
    pub task_messages_in: u64,
    /// Peers' task messages that came before the robot's clock had started (not handled: the
    /// task runs on that clock, and its sender repeats them).
    pub task_messages_before_clock: u64,
    /// Task messages sent.
    pub task_messages_out: u64,
    /// Wheel commands sent.
    pub wheel_commands: u64,
    /// Emergency stops engaged (each message).
    pub estops: u64,
    /// Emergency stops released (each message).
    pub estop_releases: u64,
    /// Inputs ignored because a device had failed.
    pub after_fault: u64,
    /// Ground truths stamped further ahead of the robot's clock than clocks can differ.
    pub from_the_future: u64,
    /// Alarms: two processes speaking as one camera or one robot at once (each contest once).
    pub two_sources: u64,
    /// Ground truths of a contested camera (fused if the gate takes them, never re-founding).
    pub contested_fixes: u64,
    /// Probes of a contested robot (dropped).
    pub contested_probes: u64,
    /// Alarms: a camera the filter refused while another agreed with it (each run once).
    pub conflicting_fixes: u64,
    /// Alarms: a steady offset that re-founded the filter.
    pub steady_offsets: u64,
}

/// The swarm task, when the config has one.
struct TaskPart {
    task: TaskLoop,
    /// The configured swarm.
    members: Vec<u32>,
    base_from_laser: Pose2,
    range_max_m: f64,
}

/// The agent's decision core.
pub struct AgentNode {
    id: RobotId,
    swarm: SwarmName,
    localizer: Localizer,
    counters: Counters,
    sequences: SequenceTracker<Topic>,
    /// Who speaks as each camera, and as each robot.
    camera_sources: SourceWatch<u32>,
    probe_sources: SourceWatch<RobotId>,
    /// Fixes per camera, and of a contested camera per camera and incarnation.
    camera_sequences: SequenceTracker<u32>,
    contested_sequences: SequenceTracker<(u32, u64)>,
    /// Emergency stops per sender.
    estop_sequences: SequenceTracker<RobotId>,
    /// When the filter may start again from the camera.
    fix_guard: FixGuard,
    probe_counter: MessageCounter,
    /// The id of the last probe this process published.
    last_probe_id: Option<u64>,
    probe_period_ns: u64,
    next_probe: Stamp,
    clock: Option<Stamp>,
    task: Option<TaskPart>,
    /// The emergency stop is engaged.
    estopped: bool,
    /// A device failed: the node takes nothing more.
    fault: Option<String>,
    outputs: Vec<Output>,
}

impl fmt::Debug for AgentNode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("AgentNode").field("id", &self.id).field("counters", &self.counters).finish_non_exhaustive()
    }
}

impl AgentNode {
    /// A node in its initial state: no estimate until the first ground truth (or the configured
    /// start pose), the task, if any, from scratch.
    pub fn new(config: NodeConfig) -> Self {
        let NodeConfig { id, swarm, incarnation, localizer, probe_rate_hz, task, drive, task_state } = config;
        let fix_guard = FixGuard::new(FixGuardConfig {
            refound_after: localizer.fusion.refound_after_gated_fixes,
            ..FixGuardConfig::default()
        });
        let task = task.map(|task_config| {
            let members = task_config.swarm.clone();
            let task = TaskLoop::new(id, task_config, task_state, incarnation, Stamp(0));
            let task = if drive {
                task.with_drive(TwistDrive::new(id, localizer.drive.clone(), incarnation, &WheelSpeedConfig::default()))
            } else {
                task
            };
            TaskPart {
                task,
                members,
                base_from_laser: localizer.lidar.base_from_laser,
                range_max_m: localizer.lidar.range_max_m,
            }
        });
        Self {
            id,
            swarm,
            localizer: Localizer::new(localizer),
            counters: Counters::default(),
            sequences: SequenceTracker::new(),
            camera_sources: SourceWatch::new(SourceWatchConfig::default()),
            probe_sources: SourceWatch::new(SourceWatchConfig::default()),
            camera_sequences: SequenceTracker::new(),
            contested_sequences: SequenceTracker::new(),
            estop_sequences: SequenceTracker::new(),
            fix_guard,
            probe_counter: MessageCounter::new(incarnation),
            last_probe_id: None,
            probe_period_ns: (1e9 / probe_rate_hz).round().max(1.0) as u64,
            next_probe: Stamp(0),
            clock: None,
            task,
            estopped: false,
            fault: None,
            outputs: Vec::new(),
        }
    }

    /// The counters.
    pub fn counters(&self) -> &Counters {
        &self.counters
    }

    /// The robot's clock: the latest tick.
    pub fn clock(&self) -> Option<Stamp> {
        self.clock
    }

    /// Whether the emergency stop is engaged.
    pub fn estopped(&self) -> bool {
        self.estopped
    }

    /// The localizer.
    pub fn localizer(&self) -> &Localizer {
        &self.localizer
    }

    /// The task loop, if the robot takes part in the task.
    pub fn task(&self) -> Option<&TaskLoop> {
        self.task.as_ref().map(|p| &p.task)
    }

    /// A sample from the bus: decoded and checked against its key, then handled.
    pub fn on_sample(&mut self, key: &str, payload: &[u8]) {
        if self.refuse_after_fault() {
            return;
        }
        let (topic, received) = match decode_on_key(&self.swarm, key, payload) {
            Ok(decoded) => decoded,
            Err(err) => {
                let kind = err.kind();
                *self.counters.dropped.entry(kind.as_str()).or_default() += 1;
                let (key, reason) = (key.to_owned(), err.to_string());
                if matches!(kind, DecodeErrorKind::KeyIdMismatch | DecodeErrorKind::EstopKeyMismatch) {
                    self.counters.spoofed += 1;
                    self.event(Event::Spoofed { key, reason });
                } else {
                    self.counters.malformed += 1;
                    self.event(Event::Malformed { key, reason });
                }
                return;
            }
        };
        let input = match received {
            Received::Sim(SimMessage::Scan(scan)) => Input::Scan(scan),
            Received::Sim(SimMessage::WheelReadings(readings)) => Input::Wheels(readings),
            Received::Sim(SimMessage::SimClock(clock)) => Input::Tick(clock.stamp),
            Received::Swarm(SwarmMessage::GroundTruth(truth)) => Input::GroundTruth(truth),
            Received::Swarm(SwarmMessage::Estop(estop)) => Input::Estop(estop),
            Received::Swarm(SwarmMessage::Probe(probe)) => Input::Probe(probe),
            Received::Swarm(message) => Input::Task(message),
            Received::Sim(other) => {
                self.counters.malformed += 1;
                self.event(Event::Unexpected { key: topic.key(&self.swarm), what: format!("{other:?}") });
                return;
            }
        };
        self.handle(input);
    }

    /// What one input does.
    pub fn handle(&mut self, input: Input) {
        if self.refuse_after_fault() {
            return;
        }
        match input {
            Input::Scan(scan) => self.on_scan(scan),
            Input::Wheels(readings) => self.on_wheels(readings),
            Input::GroundTruth(truth) => self.on_ground_truth(truth),
            Input::Estop(estop) => self.on_estop(estop),
            Input::Probe(probe) => self.on_probe(probe),
            Input::Task(message) => self.on_task_message(message),
            Input::Liveliness { key, alive } => self.on_liveliness(&key, alive),
            Input::Tick(stamp) => self.clock = Some(self.clock.map_or(stamp, |c| c.max(stamp))),
            Input::DeviceFault(why) => {
                self.event(Event::DeviceFault { why: why.clone() });
                self.outputs.push(Output::Shutdown(why.clone()));
                self.fault = Some(why);
            }
        }
    }

    /// What the inputs so far ask for, in order, then the probe if one is due at the clock. The
    /// probe is taken as sent.
    pub fn drain(&mut self) -> Vec<Output> {
        if self.fault.is_none() {
            if let Some(probe) = self.due_probe() {
                self.counters.probes += 1;
                self.last_probe_id = Some(probe.message_id);
                self.outputs.push(Output::Probe(probe));
            }
        }
        std::mem::take(&mut self.outputs)
    }

    fn refuse_after_fault(&mut self) -> bool {
        if self.fault.is_some() {
            self.counters.after_fault += 1;
        }
        self.fault.is_some()
    }

    fn event(&mut self, event: Event) {
        self.outputs.push(Output::Event(event));
    }

    fn key_of(&self, topic: Topic) -> String {
        topic.key(&self.swarm)
    }

    /// Whether a message is this robot's and fresh; counts it when not. Each topic is its own
    /// sequence (the sim's streams share an incarnation but count apart).
    fn admit(&mut self, topic: Topic, robot: RobotId, incarnation: u64, message_id: u64) -> bool {
        if robot != self.id {
            self.counters.wrong_robot += 1;
            return false;
        }
        if !self.sequences.observe(topic, incarnation, message_id).is_fresh() {
            self.counters.out_of_sequence += 1;
            return false;
        }
        true
    }

    fn on_scan(&mut self, scan: Scan) {
        if !self.admit(Topic::SimScan(scan.robot_id), scan.robot_id, scan.incarnation, scan.message_id) {
            return;
        }
        self.counters.scans += 1;
        let result = self.localizer.on_scan(&scan);
        match self.refusal("scan", result) {
            Some(Refused::ByFilter) => self.counters.scans_not_fused += 1,
            Some(Refused::ByOdometry) => self.counters.scans_refused += 1,
            None => {}
        }
        if let (Some(part), Some(estimate)) = (self.task.as_mut(), self.localizer.estimate_at(scan.stamp)) {
            let base_from_laser = transformer(&part.base_from_laser);
            let points: Vec<[f64; 2]> =
                Cloud::from_scan(&scan, 0.05, part.range_max_m).points.iter().map(|p| base_from_laser(p.xy)).collect();
            part.task.on_scan(&points, &estimate.pose, scan.stamp);
        }
    }

    fn on_wheels(&mut self, readings: WheelReadings) {
        if !self.admit(
            Topic::SimWheels(readings.robot_id),
            readings.robot_id,
            readings.incarnation,
            readings.message_id,
        ) {
            return;
        }
        self.counters.wheel_readings += 1;
        let result = self.localizer.on_wheels(&readings);
        match self.refusal("wheel readings", result) {
            Some(Refused::ByFilter) => self.counters.wheel_readings_not_fused += 1,
            Some(Refused::ByOdometry) => self.counters.wheel_readings_refused += 1,
            None => {}
        }
        self.step_task(&readings);
    }

    /// A fix is fused if the gate takes it. The filter starts again from the camera only as
    /// `fix_guard` allows: a run of refused fixes from one uncontested source, agreeing with
    /// each other, with no other source agreeing with the filter meanwhile.
    fn on_ground_truth(&mut self, truth: GroundTruth) {
        if truth.robot_id != self.id {
            self.counters.wrong_robot += 1;
            return;
        }
        if let Some(now) = self.clock {
            // One stamped ahead of the robot's clock would move the filter's history past
            // every input to come: refused, and told.
            if truth.stamp.as_nanos() > now.as_nanos() + MAX_FIX_AHEAD_NS {
                self.counters.from_the_future += 1;
                let key = self.key_of(Topic::GroundTruth(truth.robot_id));
                self.event(Event::FromTheFuture {
                    key,
                    ahead_s: (truth.stamp.as_nanos() - now.as_nanos()) as f64 * 1e-9,
                });
                return;
            }
        }
        let source = (truth.camera_id, truth.incarnation);
        // The receiver's clock, not the sender's: a forger chooses its stamps.
        let now = self.clock.unwrap_or(truth.stamp);
        let Some(contested) = self.admit_fix(&truth, now) else { return };
        self.counters.ground_truth += 1;
        let result = self.localizer.on_ground_truth_gated(&truth);
        let gated = matches!(result, Err(LocalizeError::Fusion(Rejection::Gated)));
        let accepted = result.is_ok();
        if self.refusal("ground truth", result).is_some() {
            self.counters.ground_truth_not_fused += 1;
        }
        if accepted {
            if let Some(Decision::Conflict { refused, accepted }) = self.fix_guard.accepted(source) {
                self.counters.conflicting_fixes += 1;
                self.event(Event::ConflictingFixes { refused, accepted });
            }
            return;
        }
        if !gated {
            return;
        }
        let Some(estimate) = self.localizer.estimate_at(truth.stamp) else { return };
        let offset = [
            truth.pose.x - estimate.pose.x,
            truth.pose.y - estimate.pose.y,
            swarm_protocols::wrap_angle(truth.pose.theta - estimate.pose.theta),
        ];
        // No re-founding on one source while another incarnation of its camera spoke lately (a
        // restart, or a forger not yet caught): one source alone must have held for a while.
        let doubtful = contested || self.camera_sources.other_heard_lately(&truth.camera_id, truth.incarnation, now);
        match self.fix_guard.refused(source, offset, doubtful) {
            Decision::Wait => {}
            Decision::Conflict { .. } => {}
            Decision::Refound { offset } => {
                self.counters.steady_offsets += 1;
                self.event(Event::SteadyOffset { source, offset });
                if self.localizer.refound(&truth).is_ok() {
                    self.event(Event::Refounded { pose: truth.pose });
                }
            }
        }
    }

    /// Whether a fix is fresh in its camera's sequence (`None`: refused, counted), and whether
    /// its camera is contested (then each incarnation is its own sequence, so the older one is
    /// not silenced).
    fn admit_fix(&mut self, truth: &GroundTruth, now: Stamp) -> Option<bool> {
        let topic = Topic::GroundTruth(truth.robot_id);
        let (camera, incarnation) = (truth.camera_id, truth.incarnation);
        let verdict = self.camera_sources.observe(&camera, incarnation, now);
        self.alarm_if_started(topic, verdict);
        let contested = matches!(verdict, Verdict::Contested { .. });
        let fresh = if contested {
            self.contested_sequences.observe((camera, incarnation), incarnation, truth.message_id).is_fresh()
        } else {
            // Each camera its own sequence: several may see one robot.
            self.camera_sequences.observe(camera, incarnation, truth.message_id).is_fresh()
        };
        if !fresh {
            self.counters.out_of_sequence += 1;
            if !contested {
                // Refused again and again past a restart's grace: a second process, such as one
                // that copies the camera's incarnation with higher ids.
                let verdict = self.camera_sources.refused(&camera, now);
                self.alarm_if_started(topic, verdict);
            }
            return None;
        }
        if contested {
            self.counters.contested_fixes += 1;
        }
        Some(contested)
    }

    /// Raises the two-sources alarm (counted, logged) for a contest that `verdict` started.
    fn alarm_if_started(&mut self, topic: Topic, verdict: Verdict) {
        if let Verdict::Contested { incarnations, started: true } = verdict {
            self.counters.two_sources += 1;
            let key = self.key_of(topic);
            self.event(Event::TwoSources { key, incarnations });
        }
    }

    /// Anyone in the swarm may engage or release the emergency stop (in a secure swarm only
    /// operators release). A release must be fresh in its sender's sequence: a replayed one
    /// does nothing. An engage always stops: stopping must never depend on a clock or a sequence.
    fn on_estop(&mut self, estop: Estop) {
        let fresh = self.estop_sequences.observe(estop.robot_id, estop.incarnation, estop.message_id).is_fresh();
        if !fresh && !estop.engaged {
            self.counters.out_of_sequence += 1;
            return;
        }
        if estop.engaged {
            self.counters.estops += 1;
        } else {
            self.counters.estop_releases += 1;
        }
        if estop.engaged != self.estopped {
            let sender = estop.robot_id;
            self.event(if estop.engaged { Event::EstopEngaged { sender } } else { Event::EstopReleased { sender } });
        }
        self.estopped = estop.engaged;
        self.outputs.push(Output::Estop(estop.engaged));
        let stamp = self.clock.unwrap_or(Stamp(0));
        if let Some(command) = self.task.as_mut().and_then(|p| p.task.on_estop(estop.engaged, stamp)) {
            self.queue_wheel_command(command);
        }
    }

    fn on_probe(&mut self, probe: Probe) {
        let key = self.key_of(Topic::Probe(probe.robot_id));
        if probe.robot_id == self.id {
            // Our own probes come back; one we did not send claims our id.
            let ours = probe.incarnation == self.probe_counter.incarnation()
                && self.last_probe_id.is_some_and(|last| probe.message_id <= last);
            if !ours {
                self.counters.spoofed += 1;
                self.event(Event::Spoofed { key, reason: "a probe that claims this robot's id".into() });
            }
            return;
        }
        if self.is_outsider(probe.robot_id) {
            self.counters.unknown_robot += 1;
            self.event(Event::OutsideSwarm { key, robot: probe.robot_id });
            return;
        }
        if self.task.is_none() {
            self.counters.malformed += 1;
            self.event(Event::Unexpected { key, what: format!("{probe:?}") });
            return;
        }
        let now = self.now();
        let topic = Topic::Probe(probe.robot_id);
        let verdict = self.probe_sources.observe(&probe.robot_id, probe.incarnation, now);
        self.alarm_if_started(topic, verdict);
        if matches!(verdict, Verdict::Contested { .. }) {
            self.counters.contested_probes += 1;
            return;
        }
        if !self.sequences.observe(topic, probe.incarnation, probe.message_id).is_fresh() {
            self.counters.out_of_sequence += 1;
            let verdict = self.probe_sources.refused(&probe.robot_id, now);
            self.alarm_if_started(topic, verdict);
            return;
        }
        self.counters.peer_probes += 1;
        if let Some(part) = self.task.as_mut() {
            part.task.on_probe(&probe, now);
        }
    }

    fn on_task_message(&mut self, message: SwarmMessage) {
        let robot = message.robot_id();
        let key = self.key_of(Topic::Task(robot));
        if message.term().is_some() && self.is_outsider(robot) {
            self.counters.unknown_robot += 1;
            self.event(Event::OutsideSwarm { key, robot });
            return;
        }
        if self.task.is_none() {
            self.counters.malformed += 1;
            self.event(Event::Unexpected { key, what: format!("{message:?}") });
            return;
        }
        let (incarnation, message_id) = message.sequence();
        if robot == self.id {
            // Our own messages come back; one of another process claims our id.
            if incarnation != self.probe_counter.incarnation() {
                self.counters.spoofed += 1;
                self.event(Event::Spoofed { key, reason: "a task message that claims this robot's id".into() });
            }
            return;
        }
        let Some(now) = self.clock else {
            self.counters.task_messages_before_clock += 1;
            return;
        };
        if !self.sequences.observe(Topic::Task(robot), incarnation, message_id).is_fresh() {
            self.counters.out_of_sequence += 1;
            return;
        }
        self.counters.task_messages_in += 1;
        if let Some(part) = self.task.as_mut() {
            part.task.on_task_message(&message, now);
        }
    }

    /// Whether a peer's message comes from outside the configured swarm (only with a task:
    /// without one the agent listens to no peers).
    fn is_outsider(&self, robot: RobotId) -> bool {
        self.task.as_ref().is_some_and(|p| !p.members.contains(&robot.0))
    }

    fn on_liveliness(&mut self, key: &str, alive: bool) {
        let Ok(Topic::Alive(id)) = Topic::parse(&self.swarm, key) else { return };
        let now = self.now();
        if let Some(part) = self.task.as_mut() {
            part.task.on_liveliness(id, alive, now);
        }
    }

    /// The robot's clock now (zero before the first tick).
    fn now(&self) -> Stamp {
        self.clock.unwrap_or_default()
    }

    /// At each wheel reading (the robot's control rate): the task loop's step, its messages, and
    /// the wheel command for its twist.
    fn step_task(&mut self, readings: &WheelReadings) {
        let Some(part) = self.task.as_mut() else { return };
        // The task takes the estimate's covariance row-major, as the wire has it.
        let estimate = self.localizer.estimate_at(readings.stamp).map(|e| {
            let rows: [[f64; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| e.covariance[(i, j)]));
            (e.pose, rows)
        });
        let command = part.task.on_wheels(readings, estimate);
        for message in part.task.take_outgoing() {
            self.counters.task_messages_out += 1;
            self.outputs.push(Output::Task(message));
        }
        if let Some(command) = command {
            self.queue_wheel_command(command);
        }
    }

    fn queue_wheel_command(&mut self, command: WheelCommands) {
        self.counters.wheel_commands += 1;
        self.outputs.push(Output::WheelCommand(command));
    }

    /// The probe due at the current clock, if one is due.
    fn due_probe(&mut self) -> Option<Probe> {
        let now = self.clock?;
        if now < self.next_probe {
            return None;
        }
        let period = self.probe_period_ns;
        self.next_probe = Stamp((now.as_nanos() / period + 1) * period);
        let Some(estimate) = self.localizer.estimate_at(now) else {
            self.counters.probes_skipped_uninitialised += 1;
            return None;
        };
        let Ok(covariance) = Covariance3::try_from(&estimate.covariance) else {
            self.event(Event::InvalidCovariance { covariance: estimate.covariance });
            return None;
        };
        Some(Probe {
            robot_id: self.id,
            incarnation: self.probe_counter.incarnation(),
            message_id: self.probe_counter.next_id(),
            stamp: now,
            pose: estimate.pose,
            covariance,
            source: PoseSource::Fused,
        })
    }

    /// Who refused `result`'s input, if anyone, after noting it as an event.
    fn refusal<T>(&mut self, what: &'static str, result: Result<T, LocalizeError>) -> Option<Refused> {
        match result.err()? {
            LocalizeError::Fusion(reason) => {
                self.event(Event::NotFused { what, reason: reason.to_string() });
                Some(Refused::ByFilter)
            }
            other => {
                self.event(Event::Refused { what, reason: other.to_string() });
                Some(Refused::ByOdometry)
            }
        }
    }

    /// The state for the periodic log and the final summary.
    pub fn report(&self) -> serde_json::Value {
        let fusion = self.localizer.fusion();
        serde_json::json!({
            "robot": self.id.0,
            "clock_s": self.clock.map(|c| c.as_secs_f64()),
            "counters": self.counters,
            "fusion_accepted": fusion.accepted(),
            "fusion_rejections": fusion.rejections(),
            "estimate": self.localizer.estimate().map(|e| [e.pose.x, e.pose.y, e.pose.theta]),
            "estopped": self.estopped,
            "fault": self.fault,
            "task": self.task.as_ref().map(|p| serde_json::json!({
                "state": format!("{:?}", p.task.state()),
                "term": p.task.node().term(),
                "master": p.task.node().master(),
                "done": p.task.node().done(),
                "object": p.task.node().persistent().object,
                "follow": p.task.status().map(|s| format!("{s:?}")),
                "plan_failures": p.task.plan_failures(),
            })),
        })
    }
}

/// Who refused an input.
enum Refused {
    /// The filter (gate, age, covariance): the odometry took it.
    ByFilter,
    /// Wheel or LiDAR odometry.
    ByOdometry,
}

#[cfg(test)]
mod tests;
