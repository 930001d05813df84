//! One valid message of every kind, with the key it travels on: the source of the examples in
//! docs/protocol.md, the seeds of the fuzz corpus and the subjects of the round-trip tests.

use crate::error::EncodeError;
use crate::keys::{EstopAction, SwarmName, Topic};
use crate::messages::sim::{
    RobotPose, Scan, ScanPoint, ScanPoints, SimClock, SimMessage, TruePoses, WheelCommands, WheelReading, WheelReadings,
};
use crate::messages::swarm::{
    Estop, GroundTruth, ObjectDetected, PathFollowing, PoseSource, Probe, RobotPath, SwarmMessage, Task, TaskAck,
    TaskConflict, TaskDone, TaskProgress, TaskSuccessful, TaskVote,
};
use crate::types::{Covariance, Point2, Pose2, RobotId, Stamp};

const T0: u64 = 1_765_000_000_000_000_000;

fn covariance3() -> Covariance<3> {
    Covariance([[4.0e-4, 1.0e-5, 0.0], [1.0e-5, 3.0e-4, -2.0e-6], [0.0, -2.0e-6, 1.5e-3]])
}

/// One swarm message of every kind, each with its topic.
pub fn swarm_examples() -> Vec<(Topic, SwarmMessage)> {
    let r3 = RobotId(3);
    vec![
        (
            Topic::Probe(r3),
            Probe {
                robot_id: r3,
                incarnation: 1_765_000_000,
                message_id: 1_042,
                stamp: Stamp(T0),
                pose: Pose2::new(0.742, -0.311, std::f64::consts::FRAC_PI_2),
                covariance: covariance3(),
                source: PoseSource::Fused,
            }
            .into(),
        ),
        (
            Topic::GroundTruth(r3),
            GroundTruth {
                robot_id: r3,
                marker_id: 23,
                camera_id: 0,
                incarnation: 1_764_999_990,
                message_id: 88_211,
                stamp: Stamp(T0 - 80_000_000),
                pose: Pose2::new(0.7405, -0.3102, 1.571),
                covariance: Covariance([[2.5e-5, 0.0, 0.0], [0.0, 2.5e-5, 0.0], [0.0, 0.0, 1.0e-4]]),
            }
            .into(),
        ),
        (
            Topic::Task(r3),
            ObjectDetected {
                robot_id: r3,
                incarnation: 1_765_000_000,
                message_id: 1_043,
                term: 0,
                stamp: Stamp(T0),
                position: Point2::new(1.05, 0.7),
                position_covariance: Covariance([[1.0e-4, 0.0], [0.0, 1.0e-4]]),
                radius_m: 0.1,
                radius_variance_m2: 4.0e-6,
            }
            .into(),
        ),
        (
            Topic::Task(r3),
            Task {
                robot_id: r3,
                incarnation: 1_765_000_000,
                message_id: 1_044,
                term: 1,
                stamp: Stamp(T0 + 5_000_000),
                object: Point2::new(1.05, 0.7),
            }
            .into(),
        ),
        (
            Topic::Task(RobotId(1)),
            TaskConflict {
                robot_id: RobotId(1),
                incarnation: 1_764_999_000,
                message_id: 977,
                term: 1,
                stamp: Stamp(T0 + 7_000_000),
                priority_queue: vec![RobotId(1), RobotId(3)],
            }
            .into(),
        ),
        (
            Topic::Task(RobotId(1)),
            TaskSuccessful {
                robot_id: RobotId(1),
                incarnation: 1_764_999_000,
                message_id: 978,
                term: 1,
                stamp: Stamp(T0 + 9_000_000),
                task_master: RobotId(1),
            }
            .into(),
        ),
        (
            Topic::Task(RobotId(1)),
            PathFollowing {
                robot_id: RobotId(1),
                incarnation: 1_764_999_000,
                message_id: 979,
                term: 1,
                stamp: Stamp(T0 + 12_000_000),
                paths: vec![
                    RobotPath {
                        depart_ns: Stamp(T0 + 12_000_000),
                        robot_id: RobotId(2),
                        waypoints: vec![Pose2::new(0.3, 0.3, 0.0), Pose2::new(0.75, 0.7, 0.0)],
                    },
                    RobotPath {
                        robot_id: r3,
                        depart_ns: Stamp(T0 + 512_000_000),
                        waypoints: vec![Pose2::new(1.2, 0.44, 2.094)],
                    },
                ],
                acks: vec![
                    TaskAck { robot_id: RobotId(2), stamp: Stamp(T0 + 10_500_000) },
                    TaskAck { robot_id: r3, stamp: Stamp(T0 + 11_000_000) },
                ],
            }
            .into(),
        ),
        (
            Topic::Task(RobotId(2)),
            TaskVote {
                robot_id: RobotId(2),
                incarnation: 1_764_999_100,
                message_id: 311,
                term: 1,
                stamp: Stamp(T0 + 8_000_000),
                candidate: RobotId(1),
                granted: true,
                answers: Stamp(T0 + 7_000_000),
            }
            .into(),
        ),
        (
            Topic::Task(RobotId(2)),
            TaskProgress {
                robot_id: RobotId(2),
                incarnation: 1_764_999_100,
                message_id: 312,
                term: 1,
                stamp: Stamp(T0 + 13_000_000),
                task_master: RobotId(1),
                arrived: false,
                answers: Stamp(T0 + 12_000_000),
            }
            .into(),
        ),
        (
            Topic::Task(RobotId(1)),
            TaskDone {
                robot_id: RobotId(1),
                incarnation: 1_764_999_000,
                message_id: 990,
                term: 1,
                stamp: Stamp(T0 + 2_500_000_000),
            }
            .into(),
        ),
        (
            Topic::Estop(EstopAction::Engage),
            Estop {
                robot_id: RobotId(2),
                incarnation: 1_764_999_100,
                message_id: 400,
                stamp: Stamp(T0 + 3_000_000_000),
                engaged: true,
            }
            .into(),
        ),
    ]
}

/// One simulator message of every kind, each with its topic.
pub fn sim_examples() -> Vec<(Topic, SimMessage)> {
    let r3 = RobotId(3);
    let points = (0..4u32)
        .map(|i| ScanPoint {
            angle_rad: i as f32 * std::f32::consts::FRAC_PI_2,
            range_m: if i == 2 { 0.0 } else { 0.5 + i as f32 * 0.25 },
            offset_ns: i * 25_000_000,
            intensity: if i == 2 { 0 } else { 47 },
        })
        .collect();
    vec![
        (
            Topic::SimScan(r3),
            Scan {
                robot_id: r3,
                incarnation: 7,
                message_id: 310,
                stamp: Stamp(T0),
                range_min_m: 0.05,
                range_max_m: 40.0,
                points: ScanPoints(points),
            }
            .into(),
        ),
        (
            Topic::SimWheels(r3),
            WheelReadings {
                robot_id: r3,
                incarnation: 7,
                message_id: 6_200,
                stamp: Stamp(T0),
                wheels: (0..4u16)
                    .map(|i| WheelReading {
                        stamp: Stamp(T0 + u64::from(i) * 400_000),
                        position_raw: 100 + 200 * i,
                        speed_raw: if i % 2 == 0 { 300 } else { 1024 + 300 },
                        load_raw: 40,
                    })
                    .collect(),
            }
            .into(),
        ),
        (
            Topic::SimCommand(r3),
            WheelCommands {
                robot_id: r3,
                incarnation: 1_765_000_000,
                message_id: 5_000,
                stamp: Stamp(T0),
                moving_speed_raw: vec![512, 1024 + 512, 512, 1024 + 512],
            }
            .into(),
        ),
        (Topic::SimClock, SimClock { incarnation: 7, message_id: 90_000, stamp: Stamp(T0) }.into()),
        (
            Topic::SimTruth,
            TruePoses {
                incarnation: 7,
                message_id: 9_000,
                stamp: Stamp(T0),
                robots: vec![
                    RobotPose { robot_id: RobotId(1), pose: Pose2::new(0.3, 0.3, 0.0) },
                    RobotPose { robot_id: r3, pose: Pose2::new(0.742, -0.311, std::f64::consts::FRAC_PI_2) },
                ],
            }
            .into(),
        ),
    ]
}

/// Every example as (key in `swarm`, JSON payload). The examples are valid by construction;
/// an error here means one was edited into breaking a rule.
pub fn encoded_examples(swarm: &SwarmName) -> Result<Vec<(String, Vec<u8>)>, EncodeError> {
    let swarm_payloads = swarm_examples().into_iter().map(|(topic, m)| Ok((topic.key(swarm), m.encode()?)));
    let sim_payloads = sim_examples().into_iter().map(|(topic, m)| Ok((topic.key(swarm), m.encode()?)));
    swarm_payloads.chain(sim_payloads).collect()
}
