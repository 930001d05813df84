//! Typed reading and writing of JSON values: the one place that turns `serde_json::Value` into
//! our types and back, with the path of every field so errors can name it.

use serde_json::{Map, Number, Value};

use crate::error::DecodeError;

/// One step of a field path.
#[derive(Clone, Copy)]
enum Segment<'a> {
    Root,
    Field(&'a str),
    Index(usize),
}

/// Where a value sits inside a message, built on the stack as the reader descends and rendered
/// to text (`paths[2].waypoints[7].x`) only when an error needs it.
#[derive(Clone, Copy)]
pub(crate) struct FieldPath<'a> {
    parent: Option<&'a FieldPath<'a>>,
    segment: Segment<'a>,
}

impl<'a> FieldPath<'a> {
    /// The path of the message itself.
    pub(crate) const ROOT: FieldPath<'static> = FieldPath { parent: None, segment: Segment::Root };

    /// The path of field `name` of the object at `self`.
    pub(crate) fn field(&'a self, name: &'a str) -> FieldPath<'a> {
        FieldPath { parent: Some(self), segment: Segment::Field(name) }
    }

    /// The path of element `index` of the array at `self`.
    pub(crate) fn index(&'a self, index: usize) -> FieldPath<'a> {
        FieldPath { parent: Some(self), segment: Segment::Index(index) }
    }

    /// The path as text.
    pub(crate) fn render(&self) -> String {
        let mut segments = Vec::new();
        let mut at = Some(self);
        while let Some(path) = at {
            segments.push(path.segment);
            at = path.parent;
        }
        let mut out = String::new();
        for segment in segments.iter().rev() {
            match segment {
                Segment::Root => {}
                Segment::Field(name) => {
                    if !out.is_empty() {
                        out.push('.');
                    }
                    out.push_str(name);
                }
                Segment::Index(i) => {
                    out.push('[');
                    out.push_str(&i.to_string());
                    out.push(']');
                }
            }
        }
        out
    }
}

/// A type with a JSON form. `write` refuses what `read` would refuse, so whatever encodes,
/// decodes, and `read(write(x)) == x`.
pub(crate) trait Wire: Sized {
    /// The JSON form of `self`, or the rule it breaks.
    fn write(&self, path: &FieldPath<'_>) -> Result<Value, DecodeError>;
    /// Parse and validate a value.
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError>;
}

/// Semantic rules of a whole struct that no single field can check (list lengths, ranges).
/// Checked on encode and on decode.
pub(crate) trait Validate {
    /// Ok, or the first rule broken.
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError>;
}

pub(crate) fn wrong_type(path: &FieldPath<'_>, expected: &'static str) -> DecodeError {
    DecodeError::WrongType { field: path.render(), expected }
}

pub(crate) fn check_finite(value: f64, path: &FieldPath<'_>) -> Result<f64, DecodeError> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(DecodeError::NonFinite { field: path.render() })
    }
}

/// A list no longer than `limit`.
pub(crate) fn check_len<T>(items: &[T], limit: usize, path: &FieldPath<'_>) -> Result<(), DecodeError> {
    if items.len() > limit {
        Err(DecodeError::TooManyItems { field: path.render(), count: items.len(), limit })
    } else {
        Ok(())
    }
}

impl Wire for f64 {
    fn write(&self, path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        let value = check_finite(*self, path)?;
        Number::from_f64(value).map(Value::Number).ok_or_else(|| DecodeError::NonFinite { field: path.render() })
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        match value {
            Value::Number(n) => check_finite(n.as_f64().ok_or_else(|| wrong_type(path, "a number"))?, path),
            // serde_json writes NaN and infinities as null: treat null where a number belongs
            // as what it almost always is.
            Value::Null => Err(DecodeError::NonFinite { field: path.render() }),
            _ => Err(wrong_type(path, "a number")),
        }
    }
}

impl Wire for u64 {
    fn write(&self, _path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        Ok(Value::Number(Number::from(*self)))
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        match value {
            Value::Number(n) => n.as_u64().ok_or_else(|| DecodeError::OutOfRange {
                field: path.render(),
                value: n.to_string(),
                expected: "an integer from 0 to 18446744073709551615",
            }),
            _ => Err(wrong_type(path, "an unsigned integer")),
        }
    }
}

/// Reads an unsigned integer that must fit `T`.
fn read_narrow<T: TryFrom<u64>>(value: &Value, path: &FieldPath<'_>, expected: &'static str) -> Result<T, DecodeError> {
    let wide = u64::read(value, path)?;
    T::try_from(wide).map_err(|_| DecodeError::OutOfRange { field: path.render(), value: wide.to_string(), expected })
}

impl Wire for u32 {
    fn write(&self, _path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        Ok(Value::Number(Number::from(*self)))
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        read_narrow(value, path, "an integer from 0 to 4294967295")
    }
}

impl Wire for u16 {
    fn write(&self, _path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        Ok(Value::Number(Number::from(*self)))
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        read_narrow(value, path, "an integer from 0 to 65535")
    }
}

impl Wire for bool {
    fn write(&self, _path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        Ok(Value::Bool(*self))
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        value.as_bool().ok_or_else(|| wrong_type(path, "true or false"))
    }
}

impl<T: Wire> Wire for Vec<T> {
    fn write(&self, path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        let mut out = Vec::with_capacity(self.len());
        for (i, item) in self.iter().enumerate() {
            out.push(item.write(&path.index(i))?);
        }
        Ok(Value::Array(out))
    }
    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        let items = value.as_array().ok_or_else(|| wrong_type(path, "an array"))?;
        let mut out = Vec::with_capacity(items.len());
        for (i, item) in items.iter().enumerate() {
            out.push(T::read(item, &path.index(i))?);
        }
        Ok(out)
    }
}

/// A struct whose JSON form is an object of its fields, declared with `wire_struct!`.
pub(crate) trait WireStruct: Wire {
    /// The JSON field names, in order.
    const FIELDS: &'static [&'static str];
    /// Validates `self` and writes its fields.
    fn write_fields(&self, writer: &mut ObjectWriter<'_>, path: &FieldPath<'_>) -> Result<(), DecodeError>;
    /// Reads and validates the fields (the caller checks for unknown ones).
    fn read_fields(reader: &ObjectReader<'_, '_>, path: &FieldPath<'_>) -> Result<Self, DecodeError>;
}

/// Reads the fields of one JSON object, checking at the end that none was left unread.
pub(crate) struct ObjectReader<'v, 'p> {
    map: &'v Map<String, Value>,
    path: &'p FieldPath<'p>,
}

impl<'v, 'p> ObjectReader<'v, 'p> {
    pub(crate) fn new(value: &'v Value, path: &'p FieldPath<'p>) -> Result<Self, DecodeError> {
        match value {
            Value::Object(map) => Ok(Self { map, path }),
            _ => Err(wrong_type(path, "an object")),
        }
    }

    /// Reads field `name`; every field of our messages is required.
    pub(crate) fn take<T: Wire>(&self, name: &'static str) -> Result<T, DecodeError> {
        let path = self.path.field(name);
        match self.map.get(name) {
            Some(value) => T::read(value, &path),
            None => Err(DecodeError::MissingField { field: path.render() }),
        }
    }

    /// Fails on the first field in neither `known` nor `also`.
    pub(crate) fn finish(&self, known: &[&str], also: &[&str]) -> Result<(), DecodeError> {
        match self.map.keys().find(|key| !known.contains(&key.as_str()) && !also.contains(&key.as_str())) {
            Some(key) => Err(DecodeError::UnknownField { field: self.path.field(key).render() }),
            None => Ok(()),
        }
    }
}

/// Writes fields into a JSON object in declaration order.
pub(crate) struct ObjectWriter<'p> {
    map: Map<String, Value>,
    path: &'p FieldPath<'p>,
}

impl<'p> ObjectWriter<'p> {
    pub(crate) fn new(path: &'p FieldPath<'p>) -> Self {
        Self { map: Map::new(), path }
    }

    /// Starts from an existing object (the envelope's `v` and `kind`).
    pub(crate) fn with(map: Map<String, Value>, path: &'p FieldPath<'p>) -> Self {
        Self { map, path }
    }

    pub(crate) fn put<T: Wire>(&mut self, name: &'static str, value: &T) -> Result<(), DecodeError> {
        let json = value.write(&self.path.field(name))?;
        self.map.insert(name.to_owned(), json);
        Ok(())
    }

    pub(crate) fn finish(self) -> Value {
        Value::Object(self.map)
    }
}

/// Declares a plain struct whose JSON form is an object with one entry per field, in order.
/// The struct must also implement [`Validate`].
macro_rules! wire_struct {
    (
        $(#[$meta:meta])*
        pub struct $name:ident {
            $( $(#[$field_meta:meta])* pub $field:ident : $ty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[derive(Debug, Clone, PartialEq)]
        pub struct $name {
            $( $(#[$field_meta])* pub $field: $ty ),*
        }

        impl $crate::wire::WireStruct for $name {
            const FIELDS: &'static [&'static str] = &[$(stringify!($field)),*];

            fn write_fields(
                &self,
                writer: &mut $crate::wire::ObjectWriter<'_>,
                path: &$crate::wire::FieldPath<'_>,
            ) -> Result<(), $crate::error::DecodeError> {
                $crate::wire::Validate::validate(self, path)?;
                $( writer.put(stringify!($field), &self.$field)?; )*
                Ok(())
            }

            fn read_fields(
                reader: &$crate::wire::ObjectReader<'_, '_>,
                path: &$crate::wire::FieldPath<'_>,
            ) -> Result<Self, $crate::error::DecodeError> {
                let out = Self { $( $field: reader.take(stringify!($field))? ),* };
                $crate::wire::Validate::validate(&out, path)?;
                Ok(out)
            }
        }

        impl $crate::wire::Wire for $name {
            fn write(&self, path: &$crate::wire::FieldPath<'_>) -> Result<serde_json::Value, $crate::error::DecodeError> {
                let mut writer = $crate::wire::ObjectWriter::new(path);
                $crate::wire::WireStruct::write_fields(self, &mut writer, path)?;
                Ok(writer.finish())
            }
            fn read(value: &serde_json::Value, path: &$crate::wire::FieldPath<'_>) -> Result<Self, $crate::error::DecodeError> {
                let reader = $crate::wire::ObjectReader::new(value, path)?;
                let out = <Self as $crate::wire::WireStruct>::read_fields(&reader, path)?;
                reader.finish(<Self as $crate::wire::WireStruct>::FIELDS, &[])?;
                Ok(out)
            }
        }
    };
}
pub(crate) use wire_struct;

/// Finds, in text that failed to parse, a token that stands for a non-finite number (`NaN`,
/// `Infinity`, `-Infinity`, or a literal such as `1e999` that overflows f64), and returns the
/// nearest object key before it. Python's `json.dumps` writes such tokens by default, so a peer
/// in another language can send them; they deserve a better error than "syntax".
pub(crate) fn find_non_finite_token(text: &[u8]) -> Option<String> {
    let mut last_string: Option<(usize, usize)> = None;
    let mut last_key: Option<(usize, usize)> = None;
    let mut i = 0;
    while i < text.len() {
        match text[i] {
            b'"' => {
                let start = i + 1;
                i += 1;
                while i < text.len() && text[i] != b'"' {
                    if text[i] == b'\\' {
                        i += 1;
                    }
                    i += 1;
                }
                last_string = Some((start, i.min(text.len())));
                i += 1;
            }
            b':' => {
                last_key = last_string;
                i += 1;
            }
            b'N' | b'I' | b'-' | b'+' | b'0'..=b'9' => {
                let start = i;
                while i < text.len() && matches!(text[i], b'a'..=b'z' | b'A'..=b'Z' | b'0'..=b'9' | b'.' | b'-' | b'+')
                {
                    i += 1;
                }
                let token = std::str::from_utf8(&text[start..i]).unwrap_or("");
                let non_finite = match token {
                    "NaN" | "-NaN" | "Infinity" | "-Infinity" | "+Infinity" | "inf" | "-inf" | "nan" => true,
                    _ => token.parse::<f64>().map(|v| v.is_infinite()).unwrap_or(false),
                };
                if non_finite {
                    let key =
                        last_key.and_then(|(s, e)| std::str::from_utf8(&text[s..e]).ok()).unwrap_or("").to_owned();
                    return Some(key);
                }
            }
            _ => i += 1,
        }
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paths_render_like_accessors() {
        let root = FieldPath::ROOT;
        let paths = root.field("paths");
        let second = paths.index(2);
        let waypoints = second.field("waypoints");
        let x = waypoints.index(7);
        let x = x.field("x");
        assert_eq!(x.render(), "paths[2].waypoints[7].x");
        assert_eq!(root.render(), "");
    }

    #[test]
    fn non_finite_tokens_are_found_with_their_key() {
        assert_eq!(find_non_finite_token(br#"{"pose":{"x":NaN}}"#).as_deref(), Some("x"));
        assert_eq!(find_non_finite_token(br#"{"theta": -Infinity}"#).as_deref(), Some("theta"));
        assert_eq!(find_non_finite_token(br#"{"y": 1e999}"#).as_deref(), Some("y"));
        assert_eq!(find_non_finite_token(br#"{"s": "NaN", "y": 1e99}"#), None);
        assert_eq!(find_non_finite_token(br#"{"a": "x\"NaN", "b": 2}"#), None);
    }
}
