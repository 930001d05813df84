//! The task node's messages on the wire: each [`Message`] as the `SwarmMessage` that travels on
//! `swarm/{swarm}/robot/{id}/task`, and back. What the wire carries beyond the node's needs (the
//! object's covariance and radius, the master's planned paths) comes in through [`Outgoing`].

use swarm_protocols::{
    Covariance2, MessageCounter, ObjectDetected, PathFollowing, Point2, RobotId, RobotPath, Stamp, SwarmMessage, Task,
    TaskAck, TaskConflict, TaskDone, TaskProgress, TaskSuccessful, TaskVote,
};

use crate::task::{Body, Message};

/// What the wire needs on top of a node's message.
#[derive(Debug, Clone)]
pub struct Outgoing<'a> {
    /// The object's covariance, radius and the radius's variance (for `object_detected`).
    pub object_estimate: (Covariance2, f64, f64),
    /// The master's planned paths (for `path_following`); robots without one get an empty path.
    pub paths: &'a [RobotPath],
}

fn point(p: [f64; 2]) -> Point2 {
    Point2 { x: p[0], y: p[1] }
}

/// The wire form of a node's message, with the next id of the sender's counter.
pub fn to_wire(message: &Message, counter: &mut MessageCounter, outgoing: &Outgoing<'_>) -> SwarmMessage {
    let robot_id = RobotId(message.from);
    let incarnation = counter.incarnation();
    let message_id = counter.next_id();
    let (term, stamp) = (message.term, message.stamp);
    match &message.body {
        Body::ObjectDetected { object } => {
            let (position_covariance, radius_m, radius_variance_m2) = outgoing.object_estimate;
            ObjectDetected {
                robot_id,
                incarnation,
                message_id,
                term,
                stamp,
                position: point(*object),
                position_covariance,
                radius_m,
                radius_variance_m2,
            }
            .into()
        }
        Body::Task { object } => Task { robot_id, incarnation, message_id, term, stamp, object: point(*object) }.into(),
        Body::Vote { candidate, granted, answers } => TaskVote {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            candidate: RobotId(*candidate),
            granted: *granted,
            answers: *answers,
        }
        .into(),
        Body::TaskConflict { priority_queue } => TaskConflict {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            priority_queue: priority_queue.iter().map(|&id| RobotId(id)).collect(),
        }
        .into(),
        Body::TaskSuccessful { .. } => {
            TaskSuccessful { robot_id, incarnation, message_id, term, stamp, task_master: robot_id }.into()
        }
        Body::PathFollowing { slots, acks } => {
            let paths = slots
                .iter()
                .map(|&id| {
                    outgoing.paths.iter().find(|p| p.robot_id == RobotId(id)).cloned().unwrap_or(RobotPath {
                        robot_id: RobotId(id),
                        depart_ns: Stamp(0),
                        waypoints: Vec::new(),
                    })
                })
                .collect();
            let acks = acks.iter().map(|&(id, stamp)| TaskAck { robot_id: RobotId(id), stamp }).collect();
            PathFollowing { robot_id, incarnation, message_id, term, stamp, paths, acks }.into()
        }
        Body::Progress { master, arrived, answers } => TaskProgress {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            task_master: RobotId(*master),
            arrived: *arrived,
            answers: *answers,
        }
        .into(),
        Body::TaskDone => TaskDone { robot_id, incarnation, message_id, term, stamp }.into(),
    }
}

/// The node's form of a task message from the wire; `None` for messages that are not the
/// task protocol's (probes, ground truth, the emergency stop) or a `task_successful` that names someone other than
/// its sender as master (a master announces only itself).
pub fn from_wire(message: &SwarmMessage) -> Option<Message> {
    let stamp = message.stamp();
    let (from, term, body) = match message {
        SwarmMessage::Probe(_) | SwarmMessage::GroundTruth(_) | SwarmMessage::Estop(_) => return None,
        SwarmMessage::ObjectDetected(m) => {
            (m.robot_id, m.term, Body::ObjectDetected { object: [m.position.x, m.position.y] })
        }
        SwarmMessage::Task(m) => (m.robot_id, m.term, Body::Task { object: [m.object.x, m.object.y] }),
        SwarmMessage::TaskVote(m) => {
            (m.robot_id, m.term, Body::Vote { candidate: m.candidate.0, granted: m.granted, answers: m.answers })
        }
        SwarmMessage::TaskConflict(m) => (
            m.robot_id,
            m.term,
            Body::TaskConflict { priority_queue: m.priority_queue.iter().map(|id| id.0).collect() },
        ),
        SwarmMessage::TaskSuccessful(m) => {
            if m.task_master != m.robot_id {
                return None;
            }
            (m.robot_id, m.term, Body::TaskSuccessful { object: None })
        }
        SwarmMessage::PathFollowing(m) => (
            m.robot_id,
            m.term,
            Body::PathFollowing {
                slots: m.paths.iter().map(|p| p.robot_id.0).collect(),
                acks: m.acks.iter().map(|a| (a.robot_id.0, a.stamp)).collect(),
            },
        ),
        SwarmMessage::TaskProgress(m) => {
            (m.robot_id, m.term, Body::Progress { master: m.task_master.0, arrived: m.arrived, answers: m.answers })
        }
        SwarmMessage::TaskDone(m) => (m.robot_id, m.term, Body::TaskDone),
    };
    Some(Message { from: from.0, term, depth: 0, stamp, body })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_body_survives_the_wire_and_its_codec() {
        let bodies = vec![
            Body::ObjectDetected { object: [0.45, 0.2] },
            Body::Task { object: [0.45, 0.2] },
            Body::Vote { candidate: 1, granted: true, answers: Stamp(900) },
            Body::TaskConflict { priority_queue: vec![1, 3] },
            Body::TaskSuccessful { object: None },
            Body::PathFollowing { slots: vec![1, 2, 3], acks: vec![(1, Stamp(800)), (3, Stamp(700))] },
            Body::Progress { master: 1, arrived: false, answers: Stamp(600) },
            Body::TaskDone,
        ];
        let mut counter = MessageCounter::new(7);
        let paths = [RobotPath {
            robot_id: RobotId(2),
            depart_ns: Stamp(5_000),
            waypoints: vec![swarm_protocols::Pose2::new(0.1, 0.2, 0.3)],
        }];
        let outgoing = Outgoing {
            object_estimate: (Covariance2::from_diagonal([1e-4, 1e-4]).expect("valid"), 0.055, 1e-6),
            paths: &paths,
        };
        for body in bodies {
            let message = Message { from: 2, term: 4, depth: 0, stamp: Stamp(1_000), body };
            let wire = to_wire(&message, &mut counter, &outgoing);
            let bytes = wire.encode().expect("valid on the wire");
            let decoded = SwarmMessage::decode(&bytes).expect("decodes");
            assert_eq!(from_wire(&decoded), Some(message.clone()), "{wire:?}");
            if let SwarmMessage::PathFollowing(p) = &decoded {
                assert_eq!(p.paths[1].waypoints.len(), 1, "the master's planned path rides along");
            }
        }
    }

    #[test]
    fn a_task_successful_for_someone_else_is_refused() {
        let forged = TaskSuccessful {
            robot_id: RobotId(2),
            incarnation: 1,
            message_id: 1,
            term: 3,
            stamp: Stamp(0),
            task_master: RobotId(1),
        };
        assert_eq!(from_wire(&forged.into()), None);
    }
}
