//! Checks an incoming sample against its key: the right family and kind for the topic, and the
//! key's robot id equal to the payload's, an emergency stop's action equal to its key's.

use crate::error::DecodeError;
use crate::keys::{EstopAction, SwarmName, Topic};
use crate::messages::sim::SimMessage;
use crate::messages::swarm::SwarmMessage;

/// A payload accepted on its key.
#[derive(Debug, Clone, PartialEq)]
pub enum Received {
    /// A swarm message.
    Swarm(SwarmMessage),
    /// A simulator message.
    Sim(SimMessage),
}

/// Which kinds may arrive on `topic`.
pub fn allowed_kinds(topic: &Topic) -> &'static [&'static str] {
    match topic {
        Topic::Probe(_) => &["probe"],
        Topic::Task(_) => &[
            "object_detected",
            "task",
            "task_conflict",
            "task_successful",
            "path_following",
            "task_vote",
            "task_progress",
            "task_done",
        ],
        Topic::GroundTruth(_) => &["ground_truth"],
        Topic::Alive(_) => &[],
        Topic::Estop(_) => &["estop"],
        Topic::SimScan(_) => &["scan"],
        Topic::SimWheels(_) => &["wheel_readings"],
        Topic::SimCommand(_) => &["wheel_commands"],
        Topic::SimClock => &["sim_clock"],
        Topic::SimTruth => &["true_poses"],
    }
}

/// Parses `key`, decodes `payload` with the limit of the key's family, and checks that the kind
/// belongs on the key and that the ids agree. Never panics, whatever the input.
pub fn decode_on_key(swarm: &SwarmName, key: &str, payload: &[u8]) -> Result<(Topic, Received), DecodeError> {
    let topic = Topic::parse(swarm, key)?;
    let (kind, payload_id, received) = if topic.is_sim() {
        let message = SimMessage::decode(payload)?;
        (message.kind(), message.robot_id(), Received::Sim(message))
    } else {
        let message = SwarmMessage::decode(payload)?;
        (message.kind(), Some(message.robot_id()), Received::Swarm(message))
    };
    if !allowed_kinds(&topic).contains(&kind) {
        return Err(DecodeError::KindNotAllowedOnKey { kind, key: key.to_owned() });
    }
    if let (Topic::Estop(action), Received::Swarm(SwarmMessage::Estop(estop))) = (&topic, &received) {
        if EstopAction::of(estop.engaged) != *action {
            return Err(DecodeError::EstopKeyMismatch { key: key.to_owned(), engaged: estop.engaged });
        }
    }
    if let (Some(key_id), Some(payload_id)) = (topic.robot_id(), payload_id) {
        if key_id != payload_id {
            return Err(DecodeError::KeyIdMismatch { key_id, payload_id });
        }
    }
    Ok((topic, received))
}
