//! Typed errors of the codec and of key parsing, each naming the field or key at fault.

use crate::types::RobotId;

/// The category of a [`DecodeError`], stable across versions: drop counters and tests key on it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum DecodeErrorKind {
    /// The payload is larger than its family's limit.
    TooLarge,
    /// The payload is not valid UTF-8 JSON.
    Syntax,
    /// The payload is JSON but not an object.
    NotAnObject,
    /// The `"v"` field names a version this build does not speak.
    UnsupportedVersion,
    /// The `"kind"` field names no message of this family.
    UnknownKind,
    /// A required field is absent.
    MissingField,
    /// A field this message does not have is present.
    UnknownField,
    /// A field has the wrong JSON type.
    WrongType,
    /// A number or string is outside the field's range.
    OutOfRange,
    /// A NaN or infinite number (including JSON tokens such as `NaN` and `1e999`).
    NonFinite,
    /// A variance (covariance diagonal or scalar variance) is negative.
    NegativeVariance,
    /// A covariance matrix is not symmetric.
    NotSymmetric,
    /// A covariance matrix is not positive semi-definite.
    NotPositiveSemiDefinite,
    /// A list is longer than its limit (a path over 1,000 waypoints, say).
    TooManyItems,
    /// A compact (base64) field does not decode to whole records.
    BadEncoding,
    /// The message kind does not belong on the key it arrived on.
    KindNotAllowedOnKey,
    /// The robot id in the key differs from the `robot_id` of the payload.
    KeyIdMismatch,
    /// An emergency stop that engages on the release key, or releases on the engage key.
    EstopKeyMismatch,
    /// The key expression is not one of the protocol's keys.
    BadKey,
}

impl DecodeErrorKind {
    /// A snake_case name for logs and counters.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::TooLarge => "too_large",
            Self::Syntax => "syntax",
            Self::NotAnObject => "not_an_object",
            Self::UnsupportedVersion => "unsupported_version",
            Self::UnknownKind => "unknown_kind",
            Self::MissingField => "missing_field",
            Self::UnknownField => "unknown_field",
            Self::WrongType => "wrong_type",
            Self::OutOfRange => "out_of_range",
            Self::NonFinite => "non_finite",
            Self::NegativeVariance => "negative_variance",
            Self::NotSymmetric => "not_symmetric",
            Self::NotPositiveSemiDefinite => "not_positive_semi_definite",
            Self::TooManyItems => "too_many_items",
            Self::BadEncoding => "bad_encoding",
            Self::KindNotAllowedOnKey => "kind_not_allowed_on_key",
            Self::KeyIdMismatch => "key_id_mismatch",
            Self::EstopKeyMismatch => "estop_key_mismatch",
            Self::BadKey => "bad_key",
        }
    }
}

/// Why a payload was refused. Every variant that concerns a field names it with its full path
/// (`pose.theta`, `paths[2].waypoints`, `covariance[0][1]`).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// See [`DecodeErrorKind::TooLarge`].
    #[error("payload of {len} bytes exceeds the {limit}-byte limit")]
    TooLarge {
        /// Payload length in bytes.
        len: usize,
        /// The family's limit in bytes.
        limit: usize,
    },
    /// See [`DecodeErrorKind::Syntax`].
    #[error("payload is not valid JSON: {detail}")]
    Syntax {
        /// What the JSON parser said.
        detail: String,
    },
    /// See [`DecodeErrorKind::NotAnObject`].
    #[error("payload is not a JSON object")]
    NotAnObject,
    /// See [`DecodeErrorKind::UnsupportedVersion`].
    #[error("field `v`: unsupported protocol version {found} (this build speaks {supported})")]
    UnsupportedVersion {
        /// The value found, as JSON text.
        found: String,
        /// The version this build speaks.
        supported: u64,
    },
    /// See [`DecodeErrorKind::UnknownKind`].
    #[error("field `kind`: unknown message kind {kind:?}")]
    UnknownKind {
        /// The kind found.
        kind: String,
    },
    /// See [`DecodeErrorKind::MissingField`].
    #[error("field `{field}` is missing")]
    MissingField {
        /// Path of the missing field.
        field: String,
    },
    /// See [`DecodeErrorKind::UnknownField`].
    #[error("field `{field}` is not part of this message")]
    UnknownField {
        /// Path of the unexpected field.
        field: String,
    },
    /// See [`DecodeErrorKind::WrongType`].
    #[error("field `{field}`: expected {expected}")]
    WrongType {
        /// Path of the field.
        field: String,
        /// What the field must hold.
        expected: &'static str,
    },
    /// See [`DecodeErrorKind::OutOfRange`].
    #[error("field `{field}`: {value} is out of range ({expected})")]
    OutOfRange {
        /// Path of the field.
        field: String,
        /// The offending value, as text.
        value: String,
        /// The accepted range.
        expected: &'static str,
    },
    /// See [`DecodeErrorKind::NonFinite`].
    #[error("field `{field}`: NaN or infinite number")]
    NonFinite {
        /// Path of the field (for a bare `NaN` token, the nearest key before it).
        field: String,
    },
    /// See [`DecodeErrorKind::NegativeVariance`].
    #[error("field `{field}`: negative variance {value}")]
    NegativeVariance {
        /// Path of the variance.
        field: String,
        /// The variance found.
        value: f64,
    },
    /// See [`DecodeErrorKind::NotSymmetric`].
    #[error("field `{field}`: covariance is not symmetric ([{row}][{col}] = {upper} but [{col}][{row}] = {lower})")]
    NotSymmetric {
        /// Path of the matrix.
        field: String,
        /// Row of the first asymmetric pair.
        row: usize,
        /// Column of the first asymmetric pair.
        col: usize,
        /// The value at `[row][col]`.
        upper: f64,
        /// The value at `[col][row]`.
        lower: f64,
    },
    /// See [`DecodeErrorKind::NotPositiveSemiDefinite`].
    #[error("field `{field}`: covariance is not positive semi-definite (a principal minor is {minor})")]
    NotPositiveSemiDefinite {
        /// Path of the matrix.
        field: String,
        /// The negative principal minor found.
        minor: f64,
    },
    /// See [`DecodeErrorKind::TooManyItems`].
    #[error("field `{field}`: {count} items exceed the limit of {limit}")]
    TooManyItems {
        /// Path of the list.
        field: String,
        /// How many items it holds.
        count: usize,
        /// The limit.
        limit: usize,
    },
    /// See [`DecodeErrorKind::BadEncoding`].
    #[error("field `{field}`: {detail}")]
    BadEncoding {
        /// Path of the field.
        field: String,
        /// What is wrong with it.
        detail: String,
    },
    /// See [`DecodeErrorKind::KindNotAllowedOnKey`].
    #[error("a {kind:?} message does not belong on key {key:?}")]
    KindNotAllowedOnKey {
        /// The message kind.
        kind: &'static str,
        /// The key it arrived on.
        key: String,
    },
    /// See [`DecodeErrorKind::EstopKeyMismatch`].
    #[error("field `engaged`: {engaged} on key {key}")]
    EstopKeyMismatch {
        /// The key it arrived on.
        key: String,
        /// The payload's `engaged`.
        engaged: bool,
    },
    /// See [`DecodeErrorKind::KeyIdMismatch`].
    #[error("field `robot_id`: key names robot {key_id} but the payload says {payload_id}")]
    KeyIdMismatch {
        /// The id in the key.
        key_id: RobotId,
        /// The id in the payload.
        payload_id: RobotId,
    },
    /// See [`DecodeErrorKind::BadKey`].
    #[error(transparent)]
    BadKey(#[from] KeyError),
}

impl DecodeError {
    /// The category of this error.
    pub fn kind(&self) -> DecodeErrorKind {
        use DecodeErrorKind as K;
        match self {
            Self::TooLarge { .. } => K::TooLarge,
            Self::Syntax { .. } => K::Syntax,
            Self::NotAnObject => K::NotAnObject,
            Self::UnsupportedVersion { .. } => K::UnsupportedVersion,
            Self::UnknownKind { .. } => K::UnknownKind,
            Self::MissingField { .. } => K::MissingField,
            Self::UnknownField { .. } => K::UnknownField,
            Self::WrongType { .. } => K::WrongType,
            Self::OutOfRange { .. } => K::OutOfRange,
            Self::NonFinite { .. } => K::NonFinite,
            Self::NegativeVariance { .. } => K::NegativeVariance,
            Self::NotSymmetric { .. } => K::NotSymmetric,
            Self::NotPositiveSemiDefinite { .. } => K::NotPositiveSemiDefinite,
            Self::TooManyItems { .. } => K::TooManyItems,
            Self::BadEncoding { .. } => K::BadEncoding,
            Self::KindNotAllowedOnKey { .. } => K::KindNotAllowedOnKey,
            Self::KeyIdMismatch { .. } => K::KeyIdMismatch,
            Self::EstopKeyMismatch { .. } => K::EstopKeyMismatch,
            Self::BadKey(_) => K::BadKey,
        }
    }

    /// The path of the field at fault, where the error concerns one field.
    pub fn field(&self) -> Option<&str> {
        match self {
            Self::UnsupportedVersion { .. } => Some("v"),
            Self::UnknownKind { .. } => Some("kind"),
            Self::KeyIdMismatch { .. } => Some("robot_id"),
            Self::EstopKeyMismatch { .. } => Some("engaged"),
            Self::MissingField { field }
            | Self::UnknownField { field }
            | Self::WrongType { field, .. }
            | Self::OutOfRange { field, .. }
            | Self::NonFinite { field }
            | Self::NegativeVariance { field, .. }
            | Self::NotSymmetric { field, .. }
            | Self::NotPositiveSemiDefinite { field, .. }
            | Self::TooManyItems { field, .. }
            | Self::BadEncoding { field, .. } => Some(field),
            Self::TooLarge { .. }
            | Self::Syntax { .. }
            | Self::NotAnObject
            | Self::KindNotAllowedOnKey { .. }
            | Self::BadKey(_) => None,
        }
    }
}

/// Why a message could not be encoded. The encoder refuses anything the decoder would refuse,
/// so a message that encodes is a message every peer accepts.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The message breaks a rule of the protocol (a NaN, a negative variance, a path too long…).
    #[error("refusing to encode an invalid message: {0}")]
    Invalid(#[from] DecodeError),
}

/// Why a key expression was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    /// A swarm name must be 1–64 characters of `[A-Za-z0-9_-]`.
    #[error("invalid swarm name {name:?}: use 1-64 characters of A-Z, a-z, 0-9, '_' or '-'")]
    BadSwarmName {
        /// The name given.
        name: String,
    },
    /// The key is not one of the protocol's keys for this swarm.
    #[error("key {key:?} is not a key of swarm {swarm:?}")]
    Unrecognised {
        /// The key given.
        key: String,
        /// The swarm it was parsed against.
        swarm: String,
    },
    /// The robot id segment of a key is not a decimal u32 in canonical form.
    #[error("key {key:?}: robot id {segment:?} is not a decimal number from 0 to 4294967295")]
    BadRobotId {
        /// The key given.
        key: String,
        /// The offending segment.
        segment: String,
    },
}
