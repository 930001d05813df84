//! The RPLidar serial protocol, sans-IO: requests with their checksum, response descriptors,
//! the device info, health and sample-rate answers, the configuration entries that describe the
//! scan modes, standard scan nodes, and the capsules of the express scan: dense capsules (the
//! S2/S3's DenseBoost) and the legacy express capsules with their angle compensation (the
//! A-series), decoded from a byte stream that may hold corrupt or missing bytes (the capsule
//! decoder resynchronises on the next capsule whose sync nibbles and checksum hold).
//!
//! Angles here are the device's own: degrees, clockwise seen from above. [`rep103_angle_rad`]
//! turns one into REP-103 (counter-clockwise, radians).

/// First byte of every request.
pub const REQUEST_SYNC: u8 = 0xA5;
/// The two first bytes of every response descriptor.
pub const DESCRIPTOR_SYNC: [u8; 2] = [0xA5, 0x5A];
/// Bytes of a response descriptor.
pub const DESCRIPTOR_LEN: usize = 7;
/// Bytes of a standard scan node.
pub const NODE_LEN: usize = 5;
/// Bytes of a dense (and of an express) capsule.
pub const CAPSULE_LEN: usize = 84;
/// Distances in a dense capsule.
pub const DENSE_CABINS: usize = 40;
/// Distances in a legacy express capsule: 16 cabins of two.
pub const EXPRESS_SAMPLES: usize = 32;

/// Requests.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u8)]
pub enum Command {
    /// Leave the scan state.
    Stop = 0x25,
    /// Restart the core.
    Reset = 0x40,
    /// Standard scan (5-byte nodes).
    Scan = 0x20,
    /// Scan whatever the motor's speed.
    ForceScan = 0x21,
    /// Model, firmware, hardware, serial number.
    GetInfo = 0x50,
    /// Status and error code.
    GetHealth = 0x52,
    /// Time per sample of the standard and express modes.
    GetSampleRate = 0x59,
    /// Express scan in a working mode (payload: mode, then 4 reserved bytes).
    ExpressScan = 0x82,
    /// A configuration entry (payload: the entry's type, u32 little-endian, then its argument).
    GetLidarConf = 0x84,
    /// The motor's speed in rpm (payload: u16 little-endian; S-series).
    MotorSpeed = 0xA8,
}

/// Response types (the descriptor's last byte).
pub mod answer {
    /// GET_INFO.
    pub const DEVICE_INFO: u8 = 0x04;
    /// GET_HEALTH.
    pub const DEVICE_HEALTH: u8 = 0x06;
    /// GET_SAMPLERATE.
    pub const SAMPLE_RATE: u8 = 0x15;
    /// GET_LIDAR_CONF.
    pub const LIDAR_CONF: u8 = 0x20;
    /// Standard scan nodes.
    pub const MEASUREMENT: u8 = 0x81;
    /// Express (legacy) capsules.
    pub const CAPSULED: u8 = 0x82;
    /// Dense capsules (S2, S3).
    pub const DENSE_CAPSULED: u8 = 0x85;
}

/// Entries of GET_LIDAR_CONF (the request's payload: the entry, u32 little-endian, then the
/// mode id, u16, for the per-mode entries).
pub mod conf {
    /// How many scan modes (u16).
    pub const SCAN_MODE_COUNT: u32 = 0x70;
    /// A mode's time per sample (u32, microseconds × 256).
    pub const SCAN_MODE_US_PER_SAMPLE: u32 = 0x71;
    /// A mode's longest range (u32, metres × 256).
    pub const SCAN_MODE_MAX_DISTANCE: u32 = 0x74;
    /// The answer type a mode's EXPRESS_SCAN streams (u8, see [`answer`]).
    pub const SCAN_MODE_ANS_TYPE: u32 = 0x75;
    /// The mode the device recommends (u16).
    pub const SCAN_MODE_TYPICAL: u32 = 0x7C;
    /// A mode's name (text, NUL-terminated).
    pub const SCAN_MODE_NAME: u32 = 0x7F;
}

/// The GET_LIDAR_CONF payload for `entry`, with `mode` for the per-mode entries.
pub fn conf_payload(entry: u32, mode: Option<u16>) -> Vec<u8> {
    let mut payload = entry.to_le_bytes().to_vec();
    if let Some(m) = mode {
        payload.extend_from_slice(&m.to_le_bytes());
    }
    payload
}

/// The data of a GET_LIDAR_CONF answer, after the entry it echoes (which must be `entry`).
pub fn conf_data(entry: u32, bytes: &[u8]) -> Result<&[u8], ProtocolError> {
    let head = need(bytes, 4, "a configuration answer")?;
    let echoed = u32::from_le_bytes([head[0], head[1], head[2], head[3]]);
    if echoed != entry {
        return Err(ProtocolError::WrongConfEntry { asked: entry, got: echoed });
    }
    Ok(&bytes[4..])
}

/// A u16, u32 or u8 configuration value.
pub fn conf_u32(data: &[u8], what: &'static str) -> Result<u32, ProtocolError> {
    match *data {
        [a] => Ok(u32::from(a)),
        [a, b] => Ok(u32::from(u16::from_le_bytes([a, b]))),
        [a, b, c, d, ..] => Ok(u32::from_le_bytes([a, b, c, d])),
        _ => Err(ProtocolError::Short { what, needed: 1, got: data.len() }),
    }
}

/// A scan mode, as the device describes it.
#[derive(Debug, Clone, PartialEq)]
pub struct ScanMode {
    /// Its id (the EXPRESS_SCAN payload's first byte).
    pub id: u16,
    /// Its name ("Standard", "DenseBoost", …).
    pub name: String,
    /// Time per sample, microseconds.
    pub us_per_sample: f64,
    /// Longest range, metres.
    pub max_distance_m: f64,
    /// The answer type its scan streams (0x85: dense capsules).
    pub answer_type: u8,
}

/// A mode's name from its configuration data: text up to the first NUL.
pub fn conf_name(data: &[u8]) -> String {
    let end = data.iter().position(|&b| b == 0).unwrap_or(data.len());
    String::from_utf8_lossy(&data[..end]).into_owned()
}

/// Why bytes were refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ProtocolError {
    /// A payload longer than its length byte can count.
    #[error("a request payload of {0} bytes does not fit (at most 255)")]
    PayloadTooLong(usize),
    /// Fewer bytes than the structure needs.
    #[error("{what} needs {needed} bytes, got {got}")]
    Short {
        /// What was being decoded.
        what: &'static str,
        /// Bytes it needs.
        needed: usize,
        /// Bytes there were.
        got: usize,
    },
    /// A descriptor without its A5 5A.
    #[error("a response descriptor starts A5 5A, got {0:02X} {1:02X}")]
    BadDescriptorSync(u8, u8),
    /// A configuration answer for another entry than the one asked.
    #[error("asked for configuration entry 0x{asked:X}, the answer is for 0x{got:X}")]
    WrongConfEntry {
        /// The entry asked for.
        asked: u32,
        /// The entry answered.
        got: u32,
    },
    /// A scan node whose check bits are wrong.
    #[error("a scan node's check bits are wrong (start flags {start:?}, check bit {check})")]
    BadNode {
        /// The start flag and its inverse.
        start: (bool, bool),
        /// The check bit (must be 1).
        check: bool,
    },
}

/// A request: `A5 cmd`, or `A5 cmd size payload… checksum` with the checksum the XOR of every
/// byte before it.
pub fn request(command: Command, payload: &[u8]) -> Result<Vec<u8>, ProtocolError> {
    let mut bytes = vec![REQUEST_SYNC, command as u8];
    if payload.is_empty() && (command as u8) & 0x80 == 0 {
        return Ok(bytes);
    }
    let size = u8::try_from(payload.len()).map_err(|_| ProtocolError::PayloadTooLong(payload.len()))?;
    bytes.push(size);
    bytes.extend_from_slice(payload);
    bytes.push(bytes.iter().fold(0, |x, b| x ^ b));
    Ok(bytes)
}

/// A response descriptor: what follows and how.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Descriptor {
    /// Bytes per answer (per node or capsule when streaming).
    pub length: u32,
    /// 0: a single answer; 1: answers keep coming.
    pub send_mode: u8,
    /// The answer's type (see [`answer`]).
    pub data_type: u8,
}

impl Descriptor {
    /// Decodes the 7 bytes of a descriptor.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        let b = bytes.get(..DESCRIPTOR_LEN).ok_or(ProtocolError::Short {
            what: "a response descriptor",
            needed: DESCRIPTOR_LEN,
            got: bytes.len(),
        })?;
        if b[..2] != DESCRIPTOR_SYNC {
            return Err(ProtocolError::BadDescriptorSync(b[0], b[1]));
        }
        let word = u32::from_le_bytes([b[2], b[3], b[4], b[5]]);
        Ok(Descriptor { length: word & 0x3FFF_FFFF, send_mode: (word >> 30) as u8, data_type: b[6] })
    }
}

fn need<'a>(bytes: &'a [u8], n: usize, what: &'static str) -> Result<&'a [u8], ProtocolError> {
    bytes.get(..n).ok_or(ProtocolError::Short { what, needed: n, got: bytes.len() })
}

/// The GET_INFO answer.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceInfo {
    /// Model id.
    pub model: u8,
    /// Firmware major and minor version.
    pub firmware: (u8, u8),
    /// Hardware version.
    pub hardware: u8,
    /// Serial number, as hex.
    pub serial: String,
}

impl DeviceInfo {
    /// Decodes the 20 bytes of the answer.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        let b = need(bytes, 20, "the device info")?;
        Ok(DeviceInfo {
            model: b[0],
            firmware: (b[2], b[1]),
            hardware: b[3],
            serial: b[4..20].iter().map(|x| format!("{x:02X}")).collect(),
        })
    }
}

/// The GET_HEALTH answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Health {
    /// 0 good, 1 warning, 2 error (the device needs a reset).
    pub status: u8,
    /// The device's error code.
    pub error_code: u16,
}

impl Health {
    /// Decodes the 3 bytes of the answer.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        let b = need(bytes, 3, "the health")?;
        Ok(Health { status: b[0], error_code: u16::from_le_bytes([b[1], b[2]]) })
    }
}

/// The GET_SAMPLERATE answer: microseconds per sample.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct SampleRate {
    /// In the standard scan mode.
    pub standard_us: u16,
    /// In the express scan mode.
    pub express_us: u16,
}

impl SampleRate {
    /// Decodes the 4 bytes of the answer.
    pub fn decode(bytes: &[u8]) -> Result<Self, ProtocolError> {
        let b = need(bytes, 4, "the sample rate")?;
        Ok(SampleRate { standard_us: u16::from_le_bytes([b[0], b[1]]), express_us: u16::from_le_bytes([b[2], b[3]]) })
    }
}

/// One measurement, in the device's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Measurement {
    /// Bearing, degrees clockwise, in [0, 360).
    pub angle_deg: f64,
    /// Range in millimetres; 0: no return.
    pub distance_mm: f64,
    /// Quality (0 when the mode reports none).
    pub quality: u8,
    /// The first measurement of a new turn.
    pub start: bool,
}

/// Decodes a standard scan node: quality and start flags, angle (q6, with the check bit) and
/// distance (q2).
pub fn decode_node(bytes: &[u8]) -> Result<Measurement, ProtocolError> {
    let b = need(bytes, NODE_LEN, "a scan node")?;
    let (start, inverse, check) = (b[0] & 1 == 1, b[0] & 2 == 2, b[1] & 1 == 1);
    if start == inverse || !check {
        return Err(ProtocolError::BadNode { start: (start, inverse), check });
    }
    let angle_q6 = u16::from_le_bytes([b[1], b[2]]) >> 1;
    Ok(Measurement {
        angle_deg: f64::from(angle_q6) / 64.0,
        distance_mm: f64::from(u16::from_le_bytes([b[3], b[4]])) / 4.0,
        quality: b[0] >> 2,
        start,
    })
}

/// A dense capsule: the start angle of its 40 distances and the distances (mm).
#[derive(Debug, Clone, PartialEq)]
pub struct DenseCapsule {
    /// Bearing of the first distance, degrees clockwise.
    pub start_angle_deg: f64,
    /// The first capsule of a new scan.
    pub start: bool,
    /// Distances in millimetres, evenly spread up to the next capsule's start angle.
    pub distances_mm: [u16; DENSE_CABINS],
}

/// Whether 84 bytes hold a capsule: sync nibbles A and 5, and the checksum (low nibbles of the
/// first two bytes) equal to the XOR of the other 82.
fn capsule_ok(b: &[u8]) -> bool {
    b.len() >= CAPSULE_LEN && b[0] >> 4 == 0xA && b[1] >> 4 == 0x5 && {
        let checksum = (b[0] & 0x0F) | ((b[1] & 0x0F) << 4);
        b[2..CAPSULE_LEN].iter().fold(0u8, |x, y| x ^ y) == checksum
    }
}

/// Writes a capsule's sync nibbles and checksum (the XOR of its other 82 bytes).
fn seal(b: &mut [u8; CAPSULE_LEN]) {
    let checksum = b[2..].iter().fold(0u8, |x, y| x ^ y);
    b[0] = 0xA0 | (checksum & 0x0F);
    b[1] = 0x50 | (checksum >> 4);
}

impl DenseCapsule {
    /// Decodes 84 bytes, or `None` when their sync nibbles or checksum are wrong.
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        if !capsule_ok(bytes) {
            return None;
        }
        let word = u16::from_le_bytes([bytes[2], bytes[3]]);
        let mut distances_mm = [0u16; DENSE_CABINS];
        for (i, d) in distances_mm.iter_mut().enumerate() {
            *d = u16::from_le_bytes([bytes[4 + 2 * i], bytes[5 + 2 * i]]);
        }
        Some(DenseCapsule { start_angle_deg: f64::from(word & 0x7FFF) / 64.0, start: word & 0x8000 != 0, distances_mm })
    }

    /// Encodes the capsule (what a fake device sends).
    pub fn encode(&self) -> [u8; CAPSULE_LEN] {
        let mut b = [0u8; CAPSULE_LEN];
        let q6 =
            ((self.start_angle_deg.rem_euclid(360.0) * 64.0).round() as u16 & 0x7FFF) | (u16::from(self.start) << 15);
        b[2..4].copy_from_slice(&q6.to_le_bytes());
        for (i, d) in self.distances_mm.iter().enumerate() {
            b[4 + 2 * i..6 + 2 * i].copy_from_slice(&d.to_le_bytes());
        }
        seal(&mut b);
        b
    }
}

/// A legacy express capsule (answer type 0x82): the start angle and 16 cabins of two samples,
/// each with its distance and its angle compensation dθ. Sample k of a capsule lies at
/// `start + span·k/32 − dθ_k`, the span reaching the next capsule's start angle.
#[derive(Debug, Clone, PartialEq)]
pub struct ExpressCapsule {
    /// The capsule's start angle, degrees clockwise.
    pub start_angle_deg: f64,
    /// The first capsule of a new scan.
    pub start: bool,
    /// Per sample: the distance (millimetres: a quarter-millimetre word whose two low bits
    /// carry dθ, so whole millimetres) and dθ (degrees, 0 to 7.875 in eighths).
    pub samples: [(f64, f64); EXPRESS_SAMPLES],
}

impl ExpressCapsule {
    /// Decodes 84 bytes, or `None` when their sync nibbles or checksum are wrong. A cabin is
    /// two words (distance in quarter millimetres above bits 0–1, which are the high bits of
    /// that sample's dθ) and a byte with the low four bits of both dθ (in eighths of a degree).
    pub fn decode(bytes: &[u8]) -> Option<Self> {
        if !capsule_ok(bytes) {
            return None;
        }
        let word = u16::from_le_bytes([bytes[2], bytes[3]]);
        let mut samples = [(0.0, 0.0); EXPRESS_SAMPLES];
        for (c, cabin) in bytes[4..CAPSULE_LEN].chunks_exact(5).enumerate() {
            let d1 = u16::from_le_bytes([cabin[0], cabin[1]]);
            let d2 = u16::from_le_bytes([cabin[2], cabin[3]]);
            let o1 = (cabin[4] & 0x0F) | (((d1 & 0x3) as u8) << 4);
            let o2 = (cabin[4] >> 4) | (((d2 & 0x3) as u8) << 4);
            samples[2 * c] = (f64::from(d1 & 0xFFFC) / 4.0, f64::from(o1) / 8.0);
            samples[2 * c + 1] = (f64::from(d2 & 0xFFFC) / 4.0, f64::from(o2) / 8.0);
        }
        Some(ExpressCapsule { start_angle_deg: f64::from(word & 0x7FFF) / 64.0, start: word & 0x8000 != 0, samples })
    }

    /// Encodes the capsule (what a fake device sends); distances round to whole millimetres
    /// (at most 16,383 mm), dθ to eighths of a degree (at most 7.875°).
    pub fn encode(&self) -> [u8; CAPSULE_LEN] {
        let mut b = [0u8; CAPSULE_LEN];
        let q6 =
            ((self.start_angle_deg.rem_euclid(360.0) * 64.0).round() as u16 & 0x7FFF) | (u16::from(self.start) << 15);
        b[2..4].copy_from_slice(&q6.to_le_bytes());
        for (c, cabin) in b[4..].chunks_exact_mut(5).enumerate() {
            let part = |(mm, dtheta): (f64, f64)| -> (u16, u8) {
                let q2 = ((mm * 4.0).round().clamp(0.0, 65532.0) as u16) & 0xFFFC;
                let q3 = ((dtheta * 8.0).round().clamp(0.0, 63.0)) as u8;
                (q2 | u16::from(q3 >> 4), q3 & 0x0F)
            };
            let (w1, l1) = part(self.samples[2 * c]);
            let (w2, l2) = part(self.samples[2 * c + 1]);
            cabin[0..2].copy_from_slice(&w1.to_le_bytes());
            cabin[2..4].copy_from_slice(&w2.to_le_bytes());
            cabin[4] = l1 | (l2 << 4);
        }
        seal(&mut b);
        b
    }
}

/// Which capsules a stream carries (the express scan's descriptor says).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum CapsuleKind {
    /// Dense capsules (answer type 0x85): 40 distances evenly spread.
    #[default]
    Dense,
    /// Legacy express capsules (answer type 0x82): 32 samples with angle compensation.
    Express,
}

impl CapsuleKind {
    /// The kind an express scan's answer type streams, if it is a capsule type.
    pub fn of_answer(data_type: u8) -> Option<Self> {
        match data_type {
            answer::DENSE_CAPSULED => Some(CapsuleKind::Dense),
            answer::CAPSULED => Some(CapsuleKind::Express),
            _ => None,
        }
    }

    /// Samples per capsule.
    pub fn samples(self) -> usize {
        match self {
            CapsuleKind::Dense => DENSE_CABINS,
            CapsuleKind::Express => EXPRESS_SAMPLES,
        }
    }

    /// The largest span one capsule may cover; more means capsules were lost in between.
    fn max_span_deg(self) -> f64 {
        match self {
            CapsuleKind::Dense => 20.0,
            // 32 samples at the A-series' coarsest spacing (about 0.9°).
            CapsuleKind::Express => 45.0,
        }
    }
}

/// A decoded capsule of either kind.
#[derive(Debug, Clone, PartialEq)]
enum Capsule {
    Dense(DenseCapsule),
    Express(Box<ExpressCapsule>),
}

impl Capsule {
    fn decode(kind: CapsuleKind, bytes: &[u8]) -> Option<Self> {
        match kind {
            CapsuleKind::Dense => DenseCapsule::decode(bytes).map(Capsule::Dense),
            CapsuleKind::Express => ExpressCapsule::decode(bytes).map(|c| Capsule::Express(Box::new(c))),
        }
    }

    fn start(&self) -> (f64, bool) {
        match self {
            Capsule::Dense(c) => (c.start_angle_deg, c.start),
            Capsule::Express(c) => (c.start_angle_deg, c.start),
        }
    }

    /// Its measurements, spread over `span` degrees from its start angle.
    fn measurements(&self, span: f64, out: &mut Vec<Measurement>) {
        let (start_deg, start) = self.start();
        match self {
            Capsule::Dense(c) => {
                let step = span / DENSE_CABINS as f64;
                out.extend(c.distances_mm.iter().enumerate().map(|(i, &d)| Measurement {
                    angle_deg: (start_deg + step * i as f64).rem_euclid(360.0),
                    distance_mm: f64::from(d),
                    quality: 0,
                    start: start && i == 0,
                }));
            }
            Capsule::Express(c) => {
                let step = span / EXPRESS_SAMPLES as f64;
                out.extend(c.samples.iter().enumerate().map(|(i, &(d, dtheta))| Measurement {
                    angle_deg: (start_deg + step * i as f64 - dtheta).rem_euclid(360.0),
                    distance_mm: d,
                    quality: 0,
                    start: start && i == 0,
                }));
            }
        }
    }
}

/// What the capsule stream decoder threw away, counted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct StreamStats {
    /// Capsules decoded.
    pub capsules: u64,
    /// Bytes skipped to find the next valid capsule.
    pub skipped_bytes: u64,
    /// Capsules whose measurements were lost: their successor was missing (the angles of a
    /// capsule need the next one's start angle).
    pub orphaned: u64,
}

/// Turns a stream of capsule bytes (dense or express) into measurements. A capsule's
/// measurements come out once the next capsule arrives (its start angle closes the span); bytes
/// that do not make a valid capsule are skipped one at a time until one does.
#[derive(Debug, Default)]
pub struct CapsuleStream {
    kind: CapsuleKind,
    buffer: Vec<u8>,
    previous: Option<Capsule>,
    stats: StreamStats,
}

impl CapsuleStream {
    /// An empty decoder of dense capsules.
    pub fn new() -> Self {
        Self::default()
    }

    /// An empty decoder of capsules of `kind`.
    pub fn of(kind: CapsuleKind) -> Self {
        Self { kind, ..Self::default() }
    }

    /// The capsules it decodes.
    pub fn kind(&self) -> CapsuleKind {
        self.kind
    }

    /// Feeds received bytes; returns the measurements they complete, in order.
    pub fn push(&mut self, bytes: &[u8]) -> Vec<Measurement> {
        self.buffer.extend_from_slice(bytes);
        let mut out = Vec::new();
        let mut at = 0;
        while self.buffer.len() - at >= CAPSULE_LEN {
            let Some(capsule) = Capsule::decode(self.kind, &self.buffer[at..at + CAPSULE_LEN]) else {
                at += 1;
                self.stats.skipped_bytes += 1;
                // A gap in the stream: the capsule waiting for its successor cannot be placed.
                if self.previous.take().is_some() {
                    self.stats.orphaned += 1;
                }
                continue;
            };
            at += CAPSULE_LEN;
            self.stats.capsules += 1;
            let next_start = capsule.start().0;
            if let Some(previous) = self.previous.replace(capsule) {
                let span = (next_start - previous.start().0).rem_euclid(360.0);
                if span == 0.0 || span > self.kind.max_span_deg() {
                    self.stats.orphaned += 1;
                    continue;
                }
                previous.measurements(span, &mut out);
            }
        }
        self.buffer.drain(..at);
        out
    }

    /// What was decoded and thrown away so far.
    pub fn stats(&self) -> StreamStats {
        self.stats
    }
}

/// A device bearing (degrees clockwise) in REP-103: radians counter-clockwise, in (-π, π].
pub fn rep103_angle_rad(device_deg: f64) -> f64 {
    let a = (-device_deg).to_radians();
    let wrapped = a.rem_euclid(std::f64::consts::TAU);
    if wrapped > std::f64::consts::PI {
        wrapped - std::f64::consts::TAU
    } else {
        wrapped
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    include!("../golden/rplidar.rs");

    #[test]
    fn the_golden_bytes_decode_to_what_they_were_made_from() {
        let dense = DenseCapsule::decode(&hex(DENSE_90)).expect("a dense capsule");
        assert_eq!((dense.start_angle_deg, dense.start), (90.0, true));
        assert!(dense.distances_mm.iter().enumerate().all(|(i, &d)| d == 250 + 100 * i as u16));
        let express = ExpressCapsule::decode(&hex(EXPRESS_123_5)).expect("an express capsule");
        assert_eq!((express.start_angle_deg, express.start), (123.5, false));
        assert!(express.samples.iter().enumerate().all(|(i, &s)| s == (1000.0 + 37.0 * i as f64, 0.0)));
        let descriptor = Descriptor::decode(&HEALTH_GOOD).expect("a descriptor");
        assert_eq!((descriptor.length, descriptor.data_type), (3, answer::DEVICE_HEALTH));
        assert_eq!(Health::decode(&HEALTH_GOOD[7..]).expect("health"), Health { status: 0, error_code: 0 });
        assert_eq!(request(Command::ExpressScan, &[0; 5]).expect("valid"), EXPRESS_SCAN_MODE_0);
    }

    #[test]
    fn requests_match_the_protocol_document() {
        assert_eq!(request(Command::Scan, &[]).expect("valid"), [0xA5, 0x20]);
        assert_eq!(request(Command::Stop, &[]).expect("valid"), [0xA5, 0x25]);
        assert_eq!(request(Command::GetHealth, &[]).expect("valid"), [0xA5, 0x52]);
        assert_eq!(request(Command::GetInfo, &[]).expect("valid"), [0xA5, 0x50]);
        // Express scan in the default mode: A5 82 05 00 00 00 00 00 22.
        assert_eq!(
            request(Command::ExpressScan, &[0, 0, 0, 0, 0]).expect("valid"),
            [0xA5, 0x82, 0x05, 0x00, 0x00, 0x00, 0x00, 0x00, 0x22]
        );
        assert_eq!(request(Command::MotorSpeed, &[0; 256]), Err(ProtocolError::PayloadTooLong(256)));
    }

    #[test]
    fn descriptors_match_the_protocol_document() {
        // The scan's: 5-byte nodes, multiple responses, type 0x81.
        let scan = Descriptor::decode(&[0xA5, 0x5A, 0x05, 0x00, 0x00, 0x40, 0x81]).expect("valid");
        assert_eq!(scan, Descriptor { length: 5, send_mode: 1, data_type: answer::MEASUREMENT });
        // GET_HEALTH's and GET_INFO's: single answers of 3 and 20 bytes.
        let health = Descriptor::decode(&[0xA5, 0x5A, 0x03, 0x00, 0x00, 0x00, 0x06]).expect("valid");
        assert_eq!(health, Descriptor { length: 3, send_mode: 0, data_type: answer::DEVICE_HEALTH });
        let info = Descriptor::decode(&[0xA5, 0x5A, 0x14, 0x00, 0x00, 0x00, 0x04]).expect("valid");
        assert_eq!(info.length, 20);
        assert!(matches!(Descriptor::decode(&[0xA5, 0x5B, 0, 0, 0, 0, 0]), Err(ProtocolError::BadDescriptorSync(..))));
        assert!(matches!(Descriptor::decode(&[0xA5]), Err(ProtocolError::Short { .. })));
    }

    #[test]
    fn answers_decode() {
        assert_eq!(Health::decode(&[0x02, 0x34, 0x12]).expect("valid"), Health { status: 2, error_code: 0x1234 });
        let rate = SampleRate::decode(&[0xFA, 0x00, 0x7D, 0x00]).expect("valid");
        assert_eq!(rate, SampleRate { standard_us: 250, express_us: 125 });
        let mut info = vec![0x61, 0x1D, 0x01, 0x12];
        info.extend(1..=16u8);
        let info = DeviceInfo::decode(&info).expect("valid");
        assert_eq!((info.model, info.firmware, info.hardware), (0x61, (1, 29), 0x12));
        assert_eq!(info.serial, "0102030405060708090A0B0C0D0E0F10");
    }

    #[test]
    fn a_scan_node_decodes_and_a_bad_check_bit_is_refused() {
        // Quality 15, start of a turn, 90°, 1000 mm.
        let q6: u16 = 90 * 64;
        let angle = (q6 << 1) | 1;
        let node = [(15 << 2) | 0b01, angle as u8, (angle >> 8) as u8, 0xA0, 0x0F];
        let m = decode_node(&node).expect("valid");
        assert_eq!((m.angle_deg, m.distance_mm, m.quality, m.start), (90.0, 1000.0, 15, true));
        let mut bad = node;
        bad[1] &= !1;
        assert!(matches!(decode_node(&bad), Err(ProtocolError::BadNode { check: false, .. })));
        bad = node;
        bad[0] |= 0b10;
        assert!(matches!(decode_node(&bad), Err(ProtocolError::BadNode { .. })));
    }

    fn capsule(start_deg: f64, start: bool, base: u16) -> DenseCapsule {
        let mut distances_mm = [0u16; DENSE_CABINS];
        for (i, d) in distances_mm.iter_mut().enumerate() {
            *d = base + i as u16;
        }
        DenseCapsule { start_angle_deg: start_deg, start, distances_mm }
    }

    #[test]
    fn dense_capsules_round_trip_and_spread_their_angles_to_the_next() {
        let (a, b) = (capsule(350.0, false, 1000), capsule(355.0, true, 2000));
        assert_eq!(DenseCapsule::decode(&a.encode()), Some(a.clone()));
        let mut stream = CapsuleStream::new();
        assert!(stream.push(&a.encode()).is_empty(), "a capsule waits for the next one's angle");
        let out = stream.push(&b.encode());
        assert_eq!(out.len(), DENSE_CABINS);
        assert_eq!(out[0].angle_deg, 350.0);
        assert!((out[39].angle_deg - (350.0 + 5.0 * 39.0 / 40.0)).abs() < 1e-9);
        assert_eq!(out[39].distance_mm, 1039.0);
        assert!(!out[0].start);
        // The next one's measurements start the turn.
        let out = stream.push(&capsule(0.0, false, 3000).encode());
        assert!(out[0].start && out[0].angle_deg == 355.0);
        assert!((out[39].angle_deg - (355.0 + 5.0 * 39.0 / 40.0)).abs() < 1e-9);
    }

    #[test]
    fn the_stream_resynchronises_after_corrupt_and_missing_bytes() {
        let capsules: Vec<DenseCapsule> = (0..10).map(|k| capsule(k as f64 * 5.0, k == 0, 100 * k as u16)).collect();
        let mut bytes: Vec<u8> = vec![0x13, 0xA7, 0x51];
        for (k, c) in capsules.iter().enumerate() {
            let mut encoded = c.encode().to_vec();
            if k == 4 {
                encoded[30] ^= 0x55; // corrupt: its checksum fails
            }
            if k == 7 {
                encoded.truncate(50); // cut short
            }
            bytes.extend(encoded);
        }
        let mut stream = CapsuleStream::new();
        let mut out = Vec::new();
        for chunk in bytes.chunks(13) {
            out.extend(stream.push(chunk));
        }
        // Capsules 0-2 are placed by their successors; 3 lost its successor (4 is corrupt),
        // 5 is placed by 6, 6 lost its successor (7 was cut), 8 by 9; 9 waits.
        let starts: Vec<f64> = out.chunks(DENSE_CABINS).map(|c| c[0].angle_deg).collect();
        assert_eq!(starts, vec![0.0, 5.0, 10.0, 25.0, 40.0]);
        assert!(stream.stats().skipped_bytes > 0);
        assert_eq!(stream.stats().capsules, 8);
    }

    #[test]
    fn device_angles_turn_counter_clockwise() {
        assert_eq!(rep103_angle_rad(0.0), 0.0);
        assert!((rep103_angle_rad(90.0) + std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((rep103_angle_rad(270.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((rep103_angle_rad(180.0).abs() - std::f64::consts::PI).abs() < 1e-12);
    }

    #[test]
    fn the_fuzz_seeds_hold_valid_capsules() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz/seeds/rplidar_stream/dense_turn");
        let bytes = std::fs::read(path).expect("the seed");
        let descriptor = Descriptor::decode(&bytes[1..]).expect("a descriptor first");
        assert_eq!((descriptor.length, descriptor.data_type), (84, answer::DENSE_CAPSULED));
        let mut stream = CapsuleStream::new();
        let measurements = stream.push(&bytes[1 + DESCRIPTOR_LEN..]);
        // 20 capsules: 19 placed (the last waits for its successor), none skipped.
        assert_eq!(measurements.len(), 19 * DENSE_CABINS);
        assert_eq!(stream.stats().skipped_bytes, 0);
        assert!(measurements[0].start);
    }

    #[test]
    fn express_capsules_round_trip_and_their_angles_take_the_compensation() {
        let mut samples = [(0.0, 0.0); EXPRESS_SAMPLES];
        for (k, sample) in samples.iter_mut().enumerate() {
            *sample = (1000.0 + k as f64, (k % 8) as f64 * 0.625);
        }
        let first = ExpressCapsule { start_angle_deg: 10.0, start: true, samples };
        let bytes = first.encode();
        assert_eq!(ExpressCapsule::decode(&bytes), Some(first.clone()));
        // Sample 7 (second of cabin 3): 1007 mm, dθ 4.375° = 35 eighths = 0b10_0011: low nibble
        // 0x3 in the upper half of the cabin's offsets byte, high bits 0b10 in its distance word.
        let cabin3 = &bytes[4 + 15..4 + 20];
        assert_eq!(u16::from_le_bytes([cabin3[2], cabin3[3]]), (1007 << 2) | 0b10);
        assert_eq!(cabin3[4] >> 4, 0x3);
        let second = ExpressCapsule { start_angle_deg: 26.0, start: false, samples };
        let mut stream = CapsuleStream::of(CapsuleKind::Express);
        assert!(stream.push(&bytes).is_empty(), "the first waits for the second's start angle");
        let out = stream.push(&second.encode());
        assert_eq!(out.len(), EXPRESS_SAMPLES);
        // 16° over 32 samples: sample 3 at 10 + 1.5 − 1.875 degrees.
        assert!((out[3].angle_deg - 9.625).abs() < 1e-9, "{:?}", out[3]);
        assert_eq!(out[3].distance_mm, 1003.0);
        assert!(out[0].start && !out[1].start);
        // A dense decoder refuses nothing here (the checksum holds) but an express stream is
        // told by the descriptor: the kinds are the answer types.
        assert_eq!(CapsuleKind::of_answer(answer::CAPSULED), Some(CapsuleKind::Express));
        assert_eq!(CapsuleKind::of_answer(answer::DENSE_CAPSULED), Some(CapsuleKind::Dense));
        assert_eq!(CapsuleKind::of_answer(answer::MEASUREMENT), None);
    }
}
