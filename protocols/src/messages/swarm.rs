//! Swarm messages: what robots and the overhead camera say to each other on `swarm/…` keys.

use serde_json::Value;

use crate::codec::{message_family, SWARM_PAYLOAD_LIMIT_BYTES};
use crate::error::DecodeError;
use crate::types::{Covariance2, Covariance3, Point2, Pose2, RobotId, Stamp};
use crate::wire::{check_len, wire_struct, wrong_type, FieldPath, Validate, Wire};

/// The most waypoints one robot's path may hold.
pub const MAX_PATH_WAYPOINTS: usize = 1_000;
/// The most robots a list of robots (a priority queue, a set of paths) may name.
pub const MAX_SWARM_ROBOTS: usize = 64;

/// What produced the pose of a [`Probe`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PoseSource {
    /// The agent's EKF (wheel and LiDAR odometry, corrected by ground truth).
    Fused,
    /// Wheel odometry alone.
    WheelOdometry,
    /// LiDAR odometry alone.
    LidarOdometry,
    /// The overhead camera's ground truth, relayed.
    GroundTruth,
    /// The simulator's true pose (test harnesses only).
    SimTruth,
}

impl PoseSource {
    /// Every source, for docs and tests.
    pub const ALL: [PoseSource; 5] =
        [Self::Fused, Self::WheelOdometry, Self::LidarOdometry, Self::GroundTruth, Self::SimTruth];

    /// The wire name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Fused => "fused",
            Self::WheelOdometry => "wheel_odometry",
            Self::LidarOdometry => "lidar_odometry",
            Self::GroundTruth => "ground_truth",
            Self::SimTruth => "sim_truth",
        }
    }
}

impl Wire for PoseSource {
    fn write(&self, _path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        Ok(Value::from(self.as_str()))
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        let name = value.as_str().ok_or_else(|| wrong_type(path, "a string"))?;
        Self::ALL.into_iter().find(|s| s.as_str() == name).ok_or_else(|| DecodeError::OutOfRange {
            field: path.render(),
            value: format!("{name:?}"),
            expected: "one of fused, wheel_odometry, lidar_odometry, ground_truth, sim_truth",
        })
    }
}

/// A variance in the unit squared of what it describes: finite and non-negative.
fn check_variance(value: f64, path: &FieldPath<'_>) -> Result<(), DecodeError> {
    if value < 0.0 {
        Err(DecodeError::NegativeVariance { field: path.render(), value })
    } else {
        Ok(())
    }
}

wire_struct! {
    /// A robot's pose in the `map` frame (REP-105; the swarm's shared frame), broadcast at
    /// 10–50 Hz for its peers.
    pub struct Probe {
        /// The robot whose pose this is (and who sends it).
        pub robot_id: RobotId,
        /// The sender's process incarnation: grows at every start.
        pub incarnation: u64,
        /// Grows by one per message within an incarnation.
        pub message_id: u64,
        /// When the pose was valid.
        pub stamp: Stamp,
        /// The pose in the `map` frame.
        pub pose: Pose2,
        /// Its covariance.
        pub covariance: Covariance3,
        /// What produced it.
        pub source: PoseSource,
    }
}

impl Validate for Probe {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// A robot's pose measured by the overhead camera from its marker.
    pub struct GroundTruth {
        /// The robot the marker belongs to.
        pub robot_id: RobotId,
        /// The marker's id in its family.
        pub marker_id: u32,
        /// The camera that saw it (several cameras may cover one arena).
        pub camera_id: u32,
        /// The camera service's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the camera service's incarnation.
        pub message_id: u64,
        /// When the frame was captured (not when it was processed).
        pub stamp: Stamp,
        /// The robot's pose in the `map` frame.
        pub pose: Pose2,
        /// Its covariance, from the corner residuals.
        pub covariance: Covariance3,
    }
}

impl Validate for GroundTruth {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// A robot found the target object (seed 003: `object_detected`).
    pub struct ObjectDetected {
        /// The robot that saw it.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The highest task term the sender has seen.
        pub term: u64,
        /// When the object was seen.
        pub stamp: Stamp,
        /// The object's centre in the `map` frame.
        pub position: Point2,
        /// Covariance of the centre, m².
        pub position_covariance: Covariance2,
        /// The fitted radius in metres.
        pub radius_m: f64,
        /// Variance of the radius, m².
        pub radius_variance_m2: f64,
    }
}

impl Validate for ObjectDetected {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        if self.radius_m < 0.0 {
            return Err(DecodeError::OutOfRange {
                field: path.field("radius_m").render(),
                value: self.radius_m.to_string(),
                expected: "a radius of zero or more metres",
            });
        }
        check_variance(self.radius_variance_m2, &path.field("radius_variance_m2"))
    }
}

wire_struct! {
    /// A robot proposes itself as task master for `term` (seed 003: `task`).
    pub struct Task {
        /// The candidate.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The term the candidate stands for.
        pub term: u64,
        /// When the proposal was made.
        pub stamp: Stamp,
        /// The object the task is about, in the `map` frame.
        pub object: Point2,
    }
}

impl Validate for Task {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// Two candidates claim one term; the priority queue orders who should lead
    /// (seed 003: `task_conflict`).
    pub struct TaskConflict {
        /// The robot reporting the conflict.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The contested term.
        pub term: u64,
        /// When the conflict was seen.
        pub stamp: Stamp,
        /// Candidates, most preferred first.
        pub priority_queue: Vec<RobotId>,
    }
}

impl Validate for TaskConflict {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        check_len(&self.priority_queue, MAX_SWARM_ROBOTS, &path.field("priority_queue"))
    }
}

wire_struct! {
    /// The task master of `term` is settled (seed 003: `task_successful`).
    pub struct TaskSuccessful {
        /// The robot announcing it.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The term settled.
        pub term: u64,
        /// When it was settled.
        pub stamp: Stamp,
        /// The master of the term.
        pub task_master: RobotId,
    }
}

impl Validate for TaskSuccessful {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// A vote in the task-master election: granted or refused to `candidate` for `term`. Each
    /// robot grants at most one vote per term.
    pub struct TaskVote {
        /// The voter.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The voter's term.
        pub term: u64,
        /// When the vote was cast.
        pub stamp: Stamp,
        /// The candidate voted on.
        pub candidate: RobotId,
        /// Granted or refused.
        pub granted: bool,
        /// The `stamp` of the candidate's `task` this answers (the candidate's clock): the
        /// candidate's lease runs from there.
        pub answers: Stamp,
    }
}

impl Validate for TaskVote {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// A robot's answer to its master's `path_following` (or `task_successful`): it follows,
    /// and whether it is in its slot. The master's majority lease counts these.
    pub struct TaskProgress {
        /// The robot answering.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The robot's term.
        pub term: u64,
        /// When it answered.
        pub stamp: Stamp,
        /// The master answered.
        pub task_master: RobotId,
        /// In its slot.
        pub arrived: bool,
        /// The `stamp` of the master's `task_successful` or `path_following` this answers (the
        /// master's clock): the master's lease runs from there.
        pub answers: Stamp,
    }
}

impl Validate for TaskProgress {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// The master: every robot is in its slot, the formation of `term` is complete.
    pub struct TaskDone {
        /// The master.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The master's term.
        pub term: u64,
        /// When the formation was complete.
        pub stamp: Stamp,
    }
}

impl Validate for TaskDone {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// The emergency stop: every agent that hears `engaged` sets its wheels to zero and pauses
    /// its task at once, until it hears a release. Any peer or operator tool may send it.
    pub struct Estop {
        /// The sender (an agent's id, or the id an operator tool was given).
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// When it was sent.
        pub stamp: Stamp,
        /// Stop (true) or release (false).
        pub engaged: bool,
    }
}

impl Validate for Estop {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// One robot's path: waypoints in the `map` frame, each with the heading to hold there, and
    /// when to leave (the master times the departures so that no two robots meet).
    pub struct RobotPath {
        /// The robot that must follow it.
        pub robot_id: RobotId,
        /// When to leave the first waypoint (0: at once), on the swarm's clock.
        pub depart_ns: Stamp,
        /// At most [`MAX_PATH_WAYPOINTS`] poses, first to last.
        pub waypoints: Vec<Pose2>,
    }
}

impl Validate for RobotPath {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        check_len(&self.waypoints, MAX_PATH_WAYPOINTS, &path.field("waypoints"))
    }
}

wire_struct! {
    /// A robot's latest answer as its master holds it: the robot drives for at most its follower
    /// lease from `stamp` (its own clock).
    pub struct TaskAck {
        /// The robot that answered.
        pub robot_id: RobotId,
        /// The `stamp` of its latest `task_vote` or `task_progress` the master has.
        pub stamp: Stamp,
    }
}

impl Validate for TaskAck {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// The master's paths for the robots of a task (seed 003: `path_following`).
    pub struct PathFollowing {
        /// The master sending them.
        pub robot_id: RobotId,
        /// The master's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The master's term: robots obey only the highest term they have seen.
        pub term: u64,
        /// When the paths were planned.
        pub stamp: Stamp,
        /// One path per robot.
        pub paths: Vec<RobotPath>,
        /// The robots' latest answers the master has (one per robot: a robot reads the first
        /// that names it).
        pub acks: Vec<TaskAck>,
    }
}

impl Validate for PathFollowing {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        check_len(&self.paths, MAX_SWARM_ROBOTS, &path.field("paths"))?;
        check_len(&self.acks, MAX_SWARM_ROBOTS, &path.field("acks"))
    }
}

message_family! {
    /// Every message of the `swarm/…` keys; payloads up to [`SWARM_PAYLOAD_LIMIT_BYTES`].
    pub enum SwarmMessage, limit SWARM_PAYLOAD_LIMIT_BYTES;
    "probe" => Probe(Probe),
    "ground_truth" => GroundTruth(GroundTruth),
    "object_detected" => ObjectDetected(ObjectDetected),
    "task" => Task(Task),
    "task_conflict" => TaskConflict(TaskConflict),
    "task_successful" => TaskSuccessful(TaskSuccessful),
    "path_following" => PathFollowing(PathFollowing),
    "task_vote" => TaskVote(TaskVote),
    "task_progress" => TaskProgress(TaskProgress),
    "task_done" => TaskDone(TaskDone),
    "estop" => Estop(Estop),
}

impl SwarmMessage {
    /// The robot the message is about: the sender for robot messages, the observed robot for
    /// ground truth. A key's id must equal it.
    pub fn robot_id(&self) -> RobotId {
        match self {
            Self::Probe(m) => m.robot_id,
            Self::GroundTruth(m) => m.robot_id,
            Self::ObjectDetected(m) => m.robot_id,
            Self::Task(m) => m.robot_id,
            Self::TaskConflict(m) => m.robot_id,
            Self::TaskSuccessful(m) => m.robot_id,
            Self::PathFollowing(m) => m.robot_id,
            Self::TaskVote(m) => m.robot_id,
            Self::TaskProgress(m) => m.robot_id,
            Self::TaskDone(m) => m.robot_id,
            Self::Estop(m) => m.robot_id,
        }
    }

    /// The task term, for task messages.
    pub fn term(&self) -> Option<u64> {
        match self {
            Self::Probe(_) | Self::GroundTruth(_) | Self::Estop(_) => None,
            Self::ObjectDetected(m) => Some(m.term),
            Self::Task(m) => Some(m.term),
            Self::TaskConflict(m) => Some(m.term),
            Self::TaskSuccessful(m) => Some(m.term),
            Self::PathFollowing(m) => Some(m.term),
            Self::TaskVote(m) => Some(m.term),
            Self::TaskProgress(m) => Some(m.term),
            Self::TaskDone(m) => Some(m.term),
        }
    }

    /// When the message was sent (or the ground truth observed), on its sender's clock.
    pub fn stamp(&self) -> Stamp {
        match self {
            Self::Probe(m) => m.stamp,
            Self::GroundTruth(m) => m.stamp,
            Self::ObjectDetected(m) => m.stamp,
            Self::Task(m) => m.stamp,
            Self::TaskConflict(m) => m.stamp,
            Self::TaskSuccessful(m) => m.stamp,
            Self::PathFollowing(m) => m.stamp,
            Self::TaskVote(m) => m.stamp,
            Self::TaskProgress(m) => m.stamp,
            Self::TaskDone(m) => m.stamp,
            Self::Estop(m) => m.stamp,
        }
    }

    /// (incarnation, message_id) of the sender, for de-duplication.
    pub fn sequence(&self) -> (u64, u64) {
        match self {
            Self::Probe(m) => (m.incarnation, m.message_id),
            Self::GroundTruth(m) => (m.incarnation, m.message_id),
            Self::ObjectDetected(m) => (m.incarnation, m.message_id),
            Self::Task(m) => (m.incarnation, m.message_id),
            Self::TaskConflict(m) => (m.incarnation, m.message_id),
            Self::TaskSuccessful(m) => (m.incarnation, m.message_id),
            Self::PathFollowing(m) => (m.incarnation, m.message_id),
            Self::TaskVote(m) => (m.incarnation, m.message_id),
            Self::TaskProgress(m) => (m.incarnation, m.message_id),
            Self::TaskDone(m) => (m.incarnation, m.message_id),
            Self::Estop(m) => (m.incarnation, m.message_id),
        }
    }
}
