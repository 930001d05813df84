//! Simulator streams on `sim/…` keys: LiDAR scans, wheel readings and commands, the sim clock
//! and true poses. They mirror what real hardware gives, so the agent cannot tell them apart.

use base64::Engine as _;
use serde_json::Value;

use crate::codec::{message_family, SIM_PAYLOAD_LIMIT_BYTES};
use crate::error::DecodeError;
use crate::messages::swarm::MAX_SWARM_ROBOTS;
use crate::types::{Pose2, RobotId, Stamp};
use crate::wire::{check_len, wire_struct, wrong_type, FieldPath, Validate, Wire};

/// The most wheels a robot may report or be commanded.
pub const MAX_WHEELS: usize = 8;
/// Highest AX-12W present position (0..=1023 spans 0..300°).
pub const AX12_POSITION_MAX: u16 = 1023;
/// Highest AX-12W speed or load word: 10 bits of magnitude and a direction bit (bit 10).
pub const AX12_SPEED_WORD_MAX: u16 = 2047;

/// One LiDAR return, in the laser frame (REP-103: angle counter-clockwise from x forward).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanPoint {
    /// Bearing in radians.
    pub angle_rad: f32,
    /// Range in metres; 0 means no return (as the RPLidar reports it).
    pub range_m: f32,
    /// When the point was measured, in nanoseconds after the scan's `stamp`.
    pub offset_ns: u32,
    /// Return strength, 0–255 (0 when the device reports none).
    pub intensity: u8,
}

/// Bytes per point in the compact form: angle f32, range f32, offset u32, intensity u8, all
/// little-endian.
pub const SCAN_POINT_BYTES: usize = 13;

/// Scan points, sent compactly as base64 of packed little-endian records.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ScanPoints(pub Vec<ScanPoint>);

impl ScanPoints {
    fn check(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        let mut previous_offset = 0u32;
        for (i, point) in self.0.iter().enumerate() {
            let point_path = path.index(i);
            if !point.angle_rad.is_finite() {
                return Err(DecodeError::NonFinite { field: point_path.field("angle_rad").render() });
            }
            if !point.range_m.is_finite() {
                return Err(DecodeError::NonFinite { field: point_path.field("range_m").render() });
            }
            if point.range_m < 0.0 {
                return Err(DecodeError::OutOfRange {
                    field: point_path.field("range_m").render(),
                    value: point.range_m.to_string(),
                    expected: "a range of zero (no return) or more metres",
                });
            }
            if point.offset_ns < previous_offset {
                return Err(DecodeError::OutOfRange {
                    field: point_path.field("offset_ns").render(),
                    value: point.offset_ns.to_string(),
                    expected: "offsets in measurement order (never decreasing)",
                });
            }
            previous_offset = point.offset_ns;
        }
        Ok(())
    }
}

impl Wire for ScanPoints {
    fn write(&self, path: &FieldPath<'_>) -> Result<Value, DecodeError> {
        self.check(path)?;
        let mut bytes = Vec::with_capacity(self.0.len() * SCAN_POINT_BYTES);
        for point in &self.0 {
            bytes.extend_from_slice(&point.angle_rad.to_le_bytes());
            bytes.extend_from_slice(&point.range_m.to_le_bytes());
            bytes.extend_from_slice(&point.offset_ns.to_le_bytes());
            bytes.push(point.intensity);
        }
        Ok(Value::String(base64::engine::general_purpose::STANDARD.encode(bytes)))
    }

    fn read(value: &Value, path: &FieldPath<'_>) -> Result<Self, DecodeError> {
        let text = value.as_str().ok_or_else(|| wrong_type(path, "a base64 string of packed scan points"))?;
        let bytes = base64::engine::general_purpose::STANDARD.decode(text).map_err(|err| DecodeError::BadEncoding {
            field: path.render(),
            detail: format!("invalid base64: {err}"),
        })?;
        if bytes.len() % SCAN_POINT_BYTES != 0 {
            return Err(DecodeError::BadEncoding {
                field: path.render(),
                detail: format!("{} bytes is not a whole number of {SCAN_POINT_BYTES}-byte points", bytes.len()),
            });
        }
        let points = bytes
            .chunks_exact(SCAN_POINT_BYTES)
            .map(|c| ScanPoint {
                angle_rad: f32::from_le_bytes([c[0], c[1], c[2], c[3]]),
                range_m: f32::from_le_bytes([c[4], c[5], c[6], c[7]]),
                offset_ns: u32::from_le_bytes([c[8], c[9], c[10], c[11]]),
                intensity: c[12],
            })
            .collect();
        let out = ScanPoints(points);
        out.check(path)?;
        Ok(out)
    }
}

fn check_range_f64(value: f64, path: &FieldPath<'_>, ok: bool, expected: &'static str) -> Result<(), DecodeError> {
    if ok {
        Ok(())
    } else {
        Err(DecodeError::OutOfRange { field: path.render(), value: value.to_string(), expected })
    }
}

wire_struct! {
    /// One LiDAR revolution with a time per point (the robot moves during a scan).
    pub struct Scan {
        /// The robot carrying the LiDAR.
        pub robot_id: RobotId,
        /// The publisher's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// When the first point was measured.
        pub stamp: Stamp,
        /// The device's shortest valid range in metres.
        pub range_min_m: f64,
        /// The device's longest valid range in metres.
        pub range_max_m: f64,
        /// The points in measurement order.
        pub points: ScanPoints,
    }
}

impl Scan {
    /// Nanoseconds from the first point to the last (0 without points).
    pub fn duration_ns(&self) -> u64 {
        self.points.0.last().map_or(0, |p| u64::from(p.offset_ns))
    }

    /// When the last point was measured: the end of the revolution, when the scan can be used.
    pub fn last_point_stamp(&self) -> Stamp {
        Stamp(self.stamp.0.saturating_add(self.duration_ns()))
    }
}

impl Validate for Scan {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        check_range_f64(self.range_min_m, &path.field("range_min_m"), self.range_min_m >= 0.0, "zero or more metres")?;
        check_range_f64(
            self.range_max_m,
            &path.field("range_max_m"),
            self.range_max_m >= self.range_min_m,
            "at least range_min_m",
        )
    }
}

wire_struct! {
    /// One servo's registers as read in wheel mode (AX-12W control table words).
    #[derive(Copy)]
    pub struct WheelReading {
        /// When this servo answered (servos are read one after another).
        pub stamp: Stamp,
        /// Present position, 0..=1023 over 0..300°; meaningless in the 300–360° blind zone.
        pub position_raw: u16,
        /// Present speed: magnitude in bits 0–9, direction in bit 10 (set: clockwise).
        pub speed_raw: u16,
        /// Present load: magnitude in bits 0–9, direction in bit 10.
        pub load_raw: u16,
    }
}

impl Validate for WheelReading {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        check_u16(self.position_raw, AX12_POSITION_MAX, &path.field("position_raw"))?;
        check_u16(self.speed_raw, AX12_SPEED_WORD_MAX, &path.field("speed_raw"))?;
        check_u16(self.load_raw, AX12_SPEED_WORD_MAX, &path.field("load_raw"))
    }
}

fn check_u16(value: u16, max: u16, path: &FieldPath<'_>) -> Result<(), DecodeError> {
    if value > max {
        Err(DecodeError::OutOfRange {
            field: path.render(),
            value: value.to_string(),
            expected: if max == AX12_POSITION_MAX { "0 to 1023" } else { "0 to 2047" },
        })
    } else {
        Ok(())
    }
}

wire_struct! {
    /// One reading of every wheel of a robot.
    pub struct WheelReadings {
        /// The robot.
        pub robot_id: RobotId,
        /// The publisher's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// When the sweep over the servos started.
        pub stamp: Stamp,
        /// One reading per wheel, in the robot's wheel order.
        pub wheels: Vec<WheelReading>,
    }
}

impl Validate for WheelReadings {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        check_len(&self.wheels, MAX_WHEELS, &path.field("wheels"))
    }
}

wire_struct! {
    /// Moving-speed words for every wheel of a robot, as an AX-12W in wheel mode takes them: an
    /// output ratio in bits 0–9 (not a speed) and the direction in bit 10.
    pub struct WheelCommands {
        /// The robot.
        pub robot_id: RobotId,
        /// The sender's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// When the command was issued.
        pub stamp: Stamp,
        /// One word per wheel, 0..=2047.
        pub moving_speed_raw: Vec<u16>,
    }
}

impl Validate for WheelCommands {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        let field = path.field("moving_speed_raw");
        check_len(&self.moving_speed_raw, MAX_WHEELS, &field)?;
        for (i, word) in self.moving_speed_raw.iter().enumerate() {
            check_u16(*word, AX12_SPEED_WORD_MAX, &field.index(i))?;
        }
        Ok(())
    }
}

wire_struct! {
    /// The simulator's clock: every process in sim mode takes its time from it.
    pub struct SimClock {
        /// The simulator's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// Simulated time now.
        pub stamp: Stamp,
    }
}

impl Validate for SimClock {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// One robot's true pose.
    #[derive(Copy)]
    pub struct RobotPose {
        /// The robot.
        pub robot_id: RobotId,
        /// Its true pose in the `map` frame.
        pub pose: Pose2,
    }
}

impl Validate for RobotPose {
    fn validate(&self, _path: &FieldPath<'_>) -> Result<(), DecodeError> {
        Ok(())
    }
}

wire_struct! {
    /// Every robot's true pose at one instant, for evaluation and the overhead renderer.
    pub struct TruePoses {
        /// The simulator's incarnation.
        pub incarnation: u64,
        /// Grows by one per message within the incarnation.
        pub message_id: u64,
        /// The instant.
        pub stamp: Stamp,
        /// One pose per robot.
        pub robots: Vec<RobotPose>,
    }
}

impl Validate for TruePoses {
    fn validate(&self, path: &FieldPath<'_>) -> Result<(), DecodeError> {
        check_len(&self.robots, MAX_SWARM_ROBOTS, &path.field("robots"))
    }
}

message_family! {
    /// Every message of the `sim/…` keys; payloads up to [`SIM_PAYLOAD_LIMIT_BYTES`].
    pub enum SimMessage, limit SIM_PAYLOAD_LIMIT_BYTES;
    "scan" => Scan(Scan),
    "wheel_readings" => WheelReadings(WheelReadings),
    "wheel_commands" => WheelCommands(WheelCommands),
    "sim_clock" => SimClock(SimClock),
    "true_poses" => TruePoses(TruePoses),
}

impl SimMessage {
    /// The robot the message concerns, for per-robot streams.
    pub fn robot_id(&self) -> Option<RobotId> {
        match self {
            Self::Scan(m) => Some(m.robot_id),
            Self::WheelReadings(m) => Some(m.robot_id),
            Self::WheelCommands(m) => Some(m.robot_id),
            Self::SimClock(_) | Self::TruePoses(_) => None,
        }
    }
}
