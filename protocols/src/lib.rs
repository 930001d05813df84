//! The swarm's wire protocol: message types, their strict JSON codec, key expressions, and the
//! `Bus` every process talks through (Zenoh between processes, in-memory inside unit tests).
//!
//! Every payload is a JSON object `{"v":3,"kind":"probe",…}`. Decoding is strict: an unknown
//! version or kind, a missing or unknown field, NaN or infinity anywhere, a negative variance, an
//! asymmetric or indefinite covariance, an over-long list or an oversized payload each give a
//! [`DecodeError`] that names the field. Encoding refuses whatever decoding would refuse, and
//! `decode(encode(m)) == m` exactly, floats included.
//!
//! ```
//! use swarm_protocols::{Covariance3, Pose2, PoseSource, Probe, RobotId, Stamp, SwarmMessage};
//!
//! let probe = Probe {
//!     robot_id: RobotId(3),
//!     incarnation: 1,
//!     message_id: 42,
//!     stamp: Stamp(1_700_000_000_000_000_000),
//!     pose: Pose2::new(0.5, -0.25, 1.2),
//!     covariance: Covariance3::from_diagonal([1e-4, 1e-4, 1e-3]).unwrap(),
//!     source: PoseSource::Fused,
//! };
//! let bytes = SwarmMessage::from(probe.clone()).encode().unwrap();
//! assert_eq!(SwarmMessage::decode(&bytes).unwrap(), SwarmMessage::Probe(probe));
//! ```
#![warn(missing_docs)]

#[cfg(feature = "bus")]
pub mod bus;
mod codec;
#[cfg(feature = "credentials")]
pub mod credentials;
pub mod error;
pub mod examples;
pub mod keys;
#[cfg(feature = "cli")]
pub mod logging;
pub mod loopback;
#[cfg(feature = "nalgebra")]
mod matrix;
pub mod messages;
mod receive;
pub mod sequence;
pub mod types;
mod wire;

#[cfg(feature = "bus")]
pub use bus::{Bus, BusError, Liveliness, LivelinessWatcher, Sample, Subscriber};
pub use codec::{PROTOCOL_VERSION, SIM_PAYLOAD_LIMIT_BYTES, SWARM_PAYLOAD_LIMIT_BYTES};
pub use error::{DecodeError, DecodeErrorKind, EncodeError, KeyError};
pub use keys::{EstopAction, Pattern, SwarmName, Topic};
pub use messages::sim::{
    RobotPose, Scan, ScanPoint, ScanPoints, SimClock, SimMessage, TruePoses, WheelCommands, WheelReading, WheelReadings,
};
pub use messages::swarm::{
    Estop, GroundTruth, ObjectDetected, PathFollowing, PoseSource, Probe, RobotPath, SwarmMessage, Task, TaskAck,
    TaskConflict, TaskDone, TaskProgress, TaskSuccessful, TaskVote, MAX_PATH_WAYPOINTS, MAX_SWARM_ROBOTS,
};
pub use receive::{allowed_kinds, decode_on_key, Received};
pub use sequence::{incarnation_at, Arrival, MessageCounter, SequenceTracker};
pub use types::{wrap_angle, Covariance, Covariance2, Covariance3, Point2, Pose2, RobotId, Stamp};
