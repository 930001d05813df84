//! Key expressions: the only place that formats or parses the protocol's Zenoh keys.
//!
//! | key | payload |
//! |---|---|
//! | `swarm/{swarm}/robot/{id}/probe` | `probe` |
//! | `swarm/{swarm}/robot/{id}/task` | `object_detected`, `task`, `task_conflict`, `task_successful`, `path_following`, `task_vote`, `task_progress`, `task_done` |
//! | `swarm/{swarm}/groundtruth/{id}` | `ground_truth` |
//! | `swarm/{swarm}/alive/{id}` | liveliness token, no payload |
//! | `swarm/{swarm}/estop/engage`, `swarm/{swarm}/estop/release` | `estop` (`engaged` true, false) |
//! | `sim/{swarm}/robot/{id}/scan` | `scan` |
//! | `sim/{swarm}/robot/{id}/wheels` | `wheel_readings` |
//! | `sim/{swarm}/robot/{id}/cmd` | `wheel_commands` |
//! | `sim/{swarm}/clock` | `sim_clock` |
//! | `sim/{swarm}/truth` | `true_poses` |

use std::fmt;

use crate::error::KeyError;
use crate::types::RobotId;

/// The longest swarm name accepted.
pub const MAX_SWARM_NAME_LEN: usize = 64;

/// The name of one swarm: the second segment of every key, so that several swarms can share a
/// network. 1–64 characters of `[A-Za-z0-9_-]` (nothing Zenoh would read as a wildcard).
#[derive(Debug, Clone, PartialEq, Eq, Hash)]
pub struct SwarmName(String);

impl SwarmName {
    /// A validated swarm name.
    pub fn new(name: &str) -> Result<Self, KeyError> {
        let valid = !name.is_empty()
            && name.len() <= MAX_SWARM_NAME_LEN
            && name.bytes().all(|b| b.is_ascii_alphanumeric() || b == b'_' || b == b'-');
        if valid {
            Ok(SwarmName(name.to_owned()))
        } else {
            Err(KeyError::BadSwarmName { name: name.to_owned() })
        }
    }

    /// The name.
    pub fn as_str(&self) -> &str {
        &self.0
    }
}

impl fmt::Display for SwarmName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::str::FromStr for SwarmName {
    type Err = KeyError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        SwarmName::new(s)
    }
}

/// What an emergency-stop message does; each has its own key.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum EstopAction {
    /// Stop every robot (`engaged: true`).
    Engage,
    /// Let them go again (`engaged: false`).
    Release,
}

impl EstopAction {
    /// The action of an `Estop` message whose `engaged` field is `engaged`.
    pub fn of(engaged: bool) -> Self {
        if engaged {
            EstopAction::Engage
        } else {
            EstopAction::Release
        }
    }

    /// The key's last segment.
    pub fn as_str(&self) -> &'static str {
        match self {
            EstopAction::Engage => "engage",
            EstopAction::Release => "release",
        }
    }
}

/// One concrete key of the protocol.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Topic {
    /// `swarm/{swarm}/robot/{id}/probe`
    Probe(RobotId),
    /// `swarm/{swarm}/robot/{id}/task`
    Task(RobotId),
    /// `swarm/{swarm}/groundtruth/{id}`
    GroundTruth(RobotId),
    /// `swarm/{swarm}/alive/{id}`
    Alive(RobotId),
    /// `swarm/{swarm}/estop/engage` or `swarm/{swarm}/estop/release`: two keys, so that an
    /// access-control policy can let anyone stop the swarm and only an operator release it.
    Estop(EstopAction),
    /// `sim/{swarm}/robot/{id}/scan`
    SimScan(RobotId),
    /// `sim/{swarm}/robot/{id}/wheels`
    SimWheels(RobotId),
    /// `sim/{swarm}/robot/{id}/cmd`
    SimCommand(RobotId),
    /// `sim/{swarm}/clock`
    SimClock,
    /// `sim/{swarm}/truth`
    SimTruth,
}

impl Topic {
    /// The key of this topic in `swarm`.
    pub fn key(&self, swarm: &SwarmName) -> String {
        match self {
            Topic::Probe(id) => format!("swarm/{swarm}/robot/{id}/probe"),
            Topic::Task(id) => format!("swarm/{swarm}/robot/{id}/task"),
            Topic::GroundTruth(id) => format!("swarm/{swarm}/groundtruth/{id}"),
            Topic::Alive(id) => format!("swarm/{swarm}/alive/{id}"),
            Topic::Estop(action) => format!("swarm/{swarm}/estop/{}", action.as_str()),
            Topic::SimScan(id) => format!("sim/{swarm}/robot/{id}/scan"),
            Topic::SimWheels(id) => format!("sim/{swarm}/robot/{id}/wheels"),
            Topic::SimCommand(id) => format!("sim/{swarm}/robot/{id}/cmd"),
            Topic::SimClock => format!("sim/{swarm}/clock"),
            Topic::SimTruth => format!("sim/{swarm}/truth"),
        }
    }

    /// The robot named in the key, if any.
    pub fn robot_id(&self) -> Option<RobotId> {
        match self {
            Topic::Probe(id)
            | Topic::Task(id)
            | Topic::GroundTruth(id)
            | Topic::Alive(id)
            | Topic::SimScan(id)
            | Topic::SimWheels(id)
            | Topic::SimCommand(id) => Some(*id),
            Topic::Estop(_) | Topic::SimClock | Topic::SimTruth => None,
        }
    }

    /// Whether the topic is one of the simulator's (`sim/…`).
    pub fn is_sim(&self) -> bool {
        matches!(
            self,
            Topic::SimScan(_) | Topic::SimWheels(_) | Topic::SimCommand(_) | Topic::SimClock | Topic::SimTruth
        )
    }

    /// Parses a concrete key of `swarm`.
    pub fn parse(swarm: &SwarmName, key: &str) -> Result<Topic, KeyError> {
        let unrecognised = || KeyError::Unrecognised { key: key.to_owned(), swarm: swarm.as_str().to_owned() };
        let segments: Vec<&str> = key.split('/').collect();
        if segments.len() < 3 || segments[1] != swarm.as_str() {
            return Err(unrecognised());
        }
        let id = |segment: &str| parse_robot_id(key, segment);
        match (segments[0], &segments[2..]) {
            ("swarm", ["robot", robot, "probe"]) => Ok(Topic::Probe(id(robot)?)),
            ("swarm", ["robot", robot, "task"]) => Ok(Topic::Task(id(robot)?)),
            ("swarm", ["groundtruth", robot]) => Ok(Topic::GroundTruth(id(robot)?)),
            ("swarm", ["alive", robot]) => Ok(Topic::Alive(id(robot)?)),
            ("swarm", ["estop", "engage"]) => Ok(Topic::Estop(EstopAction::Engage)),
            ("swarm", ["estop", "release"]) => Ok(Topic::Estop(EstopAction::Release)),
            ("sim", ["robot", robot, "scan"]) => Ok(Topic::SimScan(id(robot)?)),
            ("sim", ["robot", robot, "wheels"]) => Ok(Topic::SimWheels(id(robot)?)),
            ("sim", ["robot", robot, "cmd"]) => Ok(Topic::SimCommand(id(robot)?)),
            ("sim", ["clock"]) => Ok(Topic::SimClock),
            ("sim", ["truth"]) => Ok(Topic::SimTruth),
            _ => Err(unrecognised()),
        }
    }
}

/// A robot id in canonical decimal form (no sign, no leading zero, fits u32).
fn parse_robot_id(key: &str, segment: &str) -> Result<RobotId, KeyError> {
    let canonical = !segment.is_empty()
        && segment.bytes().all(|b| b.is_ascii_digit())
        && (segment == "0" || !segment.starts_with('0'));
    let bad = || KeyError::BadRobotId { key: key.to_owned(), segment: segment.to_owned() };
    if !canonical {
        return Err(bad());
    }
    segment.parse::<u32>().map(RobotId).map_err(|_| bad())
}

/// A key expression with wildcards, for subscriptions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Pattern {
    /// Every robot's probes.
    AllProbes,
    /// Every robot's task messages.
    AllTasks,
    /// Ground truth of every robot.
    AllGroundTruth,
    /// Every robot's liveliness token.
    AllAlive,
    /// Both emergency-stop keys.
    AllEstops,
    /// Every swarm key (probes, tasks, ground truth).
    AllSwarm,
    /// Every simulator key.
    AllSim,
    /// Every robot's wheel commands in the simulator.
    AllSimCommands,
}

impl Pattern {
    /// The key expression of this pattern in `swarm`.
    pub fn key_expr(&self, swarm: &SwarmName) -> String {
        match self {
            Pattern::AllProbes => format!("swarm/{swarm}/robot/*/probe"),
            Pattern::AllTasks => format!("swarm/{swarm}/robot/*/task"),
            Pattern::AllGroundTruth => format!("swarm/{swarm}/groundtruth/*"),
            Pattern::AllAlive => format!("swarm/{swarm}/alive/*"),
            Pattern::AllEstops => format!("swarm/{swarm}/estop/*"),
            Pattern::AllSwarm => format!("swarm/{swarm}/**"),
            Pattern::AllSim => format!("sim/{swarm}/**"),
            Pattern::AllSimCommands => format!("sim/{swarm}/robot/*/cmd"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lab() -> SwarmName {
        SwarmName::new("lab").expect("valid name")
    }

    #[test]
    fn every_topic_parses_back_from_its_key() {
        let topics = [
            Topic::Probe(RobotId(3)),
            Topic::Task(RobotId(0)),
            Topic::GroundTruth(RobotId(4_294_967_295)),
            Topic::Alive(RobotId(12)),
            Topic::Estop(EstopAction::Engage),
            Topic::Estop(EstopAction::Release),
            Topic::SimScan(RobotId(1)),
            Topic::SimWheels(RobotId(2)),
            Topic::SimCommand(RobotId(3)),
            Topic::SimClock,
            Topic::SimTruth,
        ];
        for topic in topics {
            let key = topic.key(&lab());
            assert_eq!(Topic::parse(&lab(), &key), Ok(topic), "{key}");
        }
    }

    #[test]
    fn keys_match_the_architecture_table() {
        assert_eq!(Topic::Probe(RobotId(3)).key(&lab()), "swarm/lab/robot/3/probe");
        assert_eq!(Topic::GroundTruth(RobotId(3)).key(&lab()), "swarm/lab/groundtruth/3");
        assert_eq!(Pattern::AllProbes.key_expr(&lab()), "swarm/lab/robot/*/probe");
        assert_eq!(Pattern::AllSimCommands.key_expr(&lab()), "sim/lab/robot/*/cmd");
        assert_eq!(Topic::Estop(EstopAction::Release).key(&lab()), "swarm/lab/estop/release");
        assert_eq!(Pattern::AllEstops.key_expr(&lab()), "swarm/lab/estop/*");
    }

    #[test]
    fn non_canonical_robot_ids_are_refused() {
        for key in [
            "swarm/lab/robot/03/probe",
            "swarm/lab/robot/-1/probe",
            "swarm/lab/robot/+1/probe",
            "swarm/lab/robot//probe",
            "swarm/lab/robot/4294967296/probe",
            "swarm/lab/robot/*/probe",
        ] {
            assert!(matches!(Topic::parse(&lab(), key), Err(KeyError::BadRobotId { .. })), "{key}");
        }
    }

    #[test]
    fn other_swarms_and_unknown_keys_are_refused() {
        for key in [
            "swarm/other/robot/1/probe",
            "swarm/lab/robot/1/pose",
            "swarm/lab",
            "",
            "sim/lab/clock/x",
            "swarm/lab/robot/1/probe/extra",
            "swarm/lab/estop",
            "swarm/lab/estop/pause",
        ] {
            assert!(matches!(Topic::parse(&lab(), key), Err(KeyError::Unrecognised { .. })), "{key}");
        }
    }

    #[test]
    fn swarm_names_with_wildcards_are_refused() {
        for name in ["", "a/b", "*", "**", "a$b", "x?", &"n".repeat(65)] {
            assert!(SwarmName::new(name).is_err(), "{name}");
        }
        assert!(SwarmName::new("lab-2_A").is_ok());
    }
}
