//! The JSON envelope `{"v":3,"kind":…, fields…}`: size limits, parsing, version and kind, and
//! the families of messages that share an envelope.

use serde_json::{Map, Value};

use crate::error::{DecodeError, EncodeError};
use crate::wire::{find_non_finite_token, FieldPath, ObjectReader, ObjectWriter, WireStruct};

/// The protocol version this build speaks, sent as `"v"`.
pub const PROTOCOL_VERSION: u64 = 3;
/// The largest swarm payload (probes, ground truth, task messages) a receiver accepts.
pub const SWARM_PAYLOAD_LIMIT_BYTES: usize = 256 * 1024;
/// The largest simulator payload (scans above all) a receiver accepts.
pub const SIM_PAYLOAD_LIMIT_BYTES: usize = 1024 * 1024;

/// Fields of the envelope itself, present in every message.
const ENVELOPE_FIELDS: &[&str] = &["v", "kind"];

/// Parses a payload and checks its size, that it is an object and its version.
pub(crate) fn parse_envelope(bytes: &[u8], limit: usize) -> Result<Value, DecodeError> {
    if bytes.len() > limit {
        return Err(DecodeError::TooLarge { len: bytes.len(), limit });
    }
    let value: Value = match serde_json::from_slice(bytes) {
        Ok(value) => value,
        Err(err) => {
            return Err(match find_non_finite_token(bytes) {
                Some(field) => DecodeError::NonFinite { field },
                None => DecodeError::Syntax { detail: err.to_string() },
            })
        }
    };
    let Value::Object(map) = &value else {
        return Err(DecodeError::NotAnObject);
    };
    match map.get("v") {
        None => return Err(DecodeError::MissingField { field: "v".to_owned() }),
        Some(v) if v.as_u64() == Some(PROTOCOL_VERSION) => {}
        Some(v) => return Err(DecodeError::UnsupportedVersion { found: v.to_string(), supported: PROTOCOL_VERSION }),
    }
    Ok(value)
}

/// The `"kind"` of a parsed envelope.
pub(crate) fn kind_of(value: &Value) -> Result<&str, DecodeError> {
    match value.get("kind") {
        None => Err(DecodeError::MissingField { field: "kind".to_owned() }),
        Some(Value::String(kind)) => Ok(kind),
        Some(_) => Err(DecodeError::WrongType { field: "kind".to_owned(), expected: "a string" }),
    }
}

/// Reads the body of an envelope whose version and kind have been checked.
pub(crate) fn decode_body<T: WireStruct>(value: &Value) -> Result<T, DecodeError> {
    let root = FieldPath::ROOT;
    let reader = ObjectReader::new(value, &root)?;
    let out = T::read_fields(&reader, &root)?;
    reader.finish(T::FIELDS, ENVELOPE_FIELDS)?;
    Ok(out)
}

/// Writes `message` in an envelope of `kind`, refusing it if it breaks a rule or the limit.
pub(crate) fn encode_body<T: WireStruct>(
    kind: &'static str,
    message: &T,
    limit: usize,
) -> Result<Vec<u8>, EncodeError> {
    let root = FieldPath::ROOT;
    let mut envelope = Map::new();
    envelope.insert("v".to_owned(), Value::from(PROTOCOL_VERSION));
    envelope.insert("kind".to_owned(), Value::from(kind));
    let mut writer = ObjectWriter::with(envelope, &root);
    message.write_fields(&mut writer, &root)?;
    let bytes = serde_json::to_vec(&writer.finish()).map_err(|err| DecodeError::Syntax { detail: err.to_string() })?;
    if bytes.len() > limit {
        return Err(DecodeError::TooLarge { len: bytes.len(), limit }.into());
    }
    Ok(bytes)
}

/// Declares an enum of the messages that share one payload limit, with `kind`, `encode` and
/// `decode`, and a `From` for each member.
macro_rules! message_family {
    (
        $(#[$meta:meta])*
        pub enum $family:ident, limit $limit:expr;
        $( $kind:literal => $variant:ident($ty:ty) ),* $(,)?
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq)]
        pub enum $family {
            $( #[doc = concat!("A `", $kind, "` message.")] $variant($ty) ),*
        }

        impl $family {
            /// Every `"kind"` of this family.
            pub const KINDS: &'static [&'static str] = &[$($kind),*];
            /// The payload limit of this family in bytes.
            pub const LIMIT_BYTES: usize = $limit;

            /// The `"kind"` of this message.
            pub fn kind(&self) -> &'static str {
                match self { $( Self::$variant(_) => $kind ),* }
            }

            /// The JSON payload, or the rule the message breaks.
            pub fn encode(&self) -> Result<Vec<u8>, $crate::error::EncodeError> {
                match self { $( Self::$variant(m) => $crate::codec::encode_body($kind, m, $limit) ),* }
            }

            /// Parses and validates a payload. Never panics, whatever the bytes.
            pub fn decode(bytes: &[u8]) -> Result<Self, $crate::error::DecodeError> {
                let value = $crate::codec::parse_envelope(bytes, $limit)?;
                match $crate::codec::kind_of(&value)? {
                    $( $kind => $crate::codec::decode_body::<$ty>(&value).map(Self::$variant), )*
                    other => Err($crate::error::DecodeError::UnknownKind { kind: other.to_owned() }),
                }
            }
        }

        $(
            impl From<$ty> for $family {
                fn from(message: $ty) -> Self {
                    Self::$variant(message)
                }
            }
        )*
    };
}
pub(crate) use message_family;
