//! A fake RPLidar S3 on its serial line, sans-IO: it answers GET_INFO, GET_HEALTH,
//! GET_SAMPLERATE and the typical scan mode (GET_LIDAR_CONF) with their descriptors, takes the
//! motor speed, starts streaming dense capsules on EXPRESS_SCAN and stops on STOP (a request with a bad checksum is ignored, as the device does), and turns a
//! synthesised turn of measurements into the capsules the device sends. The serial tests put it
//! behind a pseudo-terminal and corrupt or drop bytes on the way.
//!
//! Its bytes come from the S3's protocol tables (SLAMTEC's "RPLIDAR S-series interface protocol"
//! and the A-series protocol for the legacy express capsule) written out here, not from the
//! agent's driver: the golden byte strings of the tests are checked by the driver's tests too.

/// Request bytes (after the 0xA5 start byte).
pub mod command {
    /// STOP: leave the scan state.
    pub const STOP: u8 = 0x25;
    /// RESET: restart the core.
    pub const RESET: u8 = 0x40;
    /// GET_INFO: model, firmware, hardware, serial number.
    pub const GET_INFO: u8 = 0x50;
    /// GET_HEALTH: status and error code.
    pub const GET_HEALTH: u8 = 0x52;
    /// GET_SAMPLERATE: microseconds per sample, standard and express.
    pub const GET_SAMPLERATE: u8 = 0x59;
    /// EXPRESS_SCAN: payload mode and four reserved bytes.
    pub const EXPRESS_SCAN: u8 = 0x82;
    /// GET_LIDAR_CONF: payload entry (u32) and its argument.
    pub const GET_LIDAR_CONF: u8 = 0x84;
    /// MOTOR_SPEED_CTRL: payload rpm (u16).
    pub const MOTOR_SPEED: u8 = 0xA8;
}

/// Answer types (a descriptor's last byte).
pub mod answer {
    /// GET_INFO's.
    pub const DEVICE_INFO: u8 = 0x04;
    /// GET_HEALTH's.
    pub const DEVICE_HEALTH: u8 = 0x06;
    /// GET_SAMPLERATE's.
    pub const SAMPLE_RATE: u8 = 0x15;
    /// GET_LIDAR_CONF's.
    pub const LIDAR_CONF: u8 = 0x20;
    /// Standard scan nodes.
    pub const MEASUREMENT: u8 = 0x81;
    /// Legacy express capsules.
    pub const CAPSULED: u8 = 0x82;
    /// Dense capsules.
    pub const DENSE_CAPSULED: u8 = 0x85;
}

/// Bytes of a capsule, dense or express.
pub const CAPSULE_BYTES: usize = 84;
/// Distances of a dense capsule.
pub const DENSE_DISTANCES: usize = 40;
/// Samples of a legacy express capsule (16 cabins of two).
pub const EXPRESS_SAMPLES: usize = 32;

/// A capsule's start angle word: the angle in 1/64 degree (`q6`, 15 bits) with the new-scan
/// flag in bit 15.
fn start_word(start_deg: f64, new_scan: bool) -> [u8; 2] {
    let q6 = (start_deg.rem_euclid(360.0) * 64.0).round() as u32 % (360 * 64);
    (q6 as u16 | (u16::from(new_scan) << 15)).to_le_bytes()
}

/// Writes the two sync nibbles (0xA, 0x5) and the checksum (XOR of bytes 2..84, low nibble in
/// byte 0, high nibble in byte 1).
fn seal_capsule(capsule: &mut [u8; CAPSULE_BYTES]) {
    let xor = capsule[2..].iter().fold(0u8, |acc, b| acc ^ b);
    capsule[0] = 0xA0 | (xor & 0x0F);
    capsule[1] = 0x50 | (xor >> 4);
}

/// A dense capsule: the start angle, then 40 distances in millimetres (u16).
pub fn dense_capsule(start_deg: f64, new_scan: bool, distances_mm: &[u16; DENSE_DISTANCES]) -> [u8; CAPSULE_BYTES] {
    let mut capsule = [0u8; CAPSULE_BYTES];
    capsule[2..4].copy_from_slice(&start_word(start_deg, new_scan));
    for (slot, d) in capsule[4..].chunks_exact_mut(2).zip(distances_mm) {
        slot.copy_from_slice(&d.to_le_bytes());
    }
    seal_capsule(&mut capsule);
    capsule
}

/// A legacy express capsule with no angle compensation: the start angle, then 16 cabins of two
/// distance words (millimetres × 4, whose two low bits hold dθ's high bits: zero here) and a
/// byte of both dθ's low nibbles (zero).
pub fn express_capsule(start_deg: f64, new_scan: bool, distances_mm: &[u16; EXPRESS_SAMPLES]) -> [u8; CAPSULE_BYTES] {
    let mut capsule = [0u8; CAPSULE_BYTES];
    capsule[2..4].copy_from_slice(&start_word(start_deg, new_scan));
    for (cabin, pair) in capsule[4..].chunks_exact_mut(5).zip(distances_mm.chunks_exact(2)) {
        let quarter_mm = |d: u16| (u32::from(d.min(16_383)) * 4) as u16;
        cabin[0..2].copy_from_slice(&quarter_mm(pair[0]).to_le_bytes());
        cabin[2..4].copy_from_slice(&quarter_mm(pair[1]).to_le_bytes());
        cabin[4] = 0;
    }
    seal_capsule(&mut capsule);
    capsule
}

/// The fake's identity and state.
#[derive(Debug, Clone)]
pub struct FakeRplidar {
    /// The GET_INFO answer's 20 bytes.
    pub info: [u8; 20],
    /// The GET_HEALTH answer: status and error code.
    pub health: (u8, u16),
    /// Microseconds per sample (standard, express).
    pub sample_rate_us: (u16, u16),
    scanning: bool,
    /// The typical scan mode it reports (the S3's DenseBoost).
    pub typical_mode: u16,
    /// Its scan modes: name, microseconds per sample, range in metres, answer type.
    pub modes: Vec<(String, f64, f64, u8)>,
    /// The mode the last EXPRESS_SCAN asked for.
    pub scan_mode: Option<u8>,
    /// The motor speed last set, rpm.
    pub motor_rpm: u16,
    /// Stream legacy express capsules (an A-series device) instead of dense ones.
    pub legacy_express: bool,
    requests: Vec<u8>,
    /// Requests understood so far.
    pub handled: u64,
}

impl Default for FakeRplidar {
    fn default() -> Self {
        let mut info = [0u8; 20];
        // Model 0x61 (S3), firmware 1.02, hardware 18, a made-up serial number.
        info[..4].copy_from_slice(&[0x61, 0x02, 0x01, 0x12]);
        for (i, b) in info[4..].iter_mut().enumerate() {
            *b = 0xA0 + i as u8;
        }
        FakeRplidar {
            info,
            health: (0, 0),
            sample_rate_us: (31, 31),
            scanning: false,
            typical_mode: 1,
            modes: vec![
                ("Standard".into(), 62.5, 40.0, answer::MEASUREMENT),
                ("DenseBoost".into(), 31.25, 40.0, answer::DENSE_CAPSULED),
            ],
            scan_mode: None,
            motor_rpm: 0,
            legacy_express: false,
            requests: Vec::new(),
            handled: 0,
        }
    }
}

fn descriptor(length: u32, multiple: bool, data_type: u8) -> Vec<u8> {
    let word = length | (u32::from(multiple) << 30);
    let mut d = vec![0xA5, 0x5A];
    d.extend_from_slice(&word.to_le_bytes());
    d.push(data_type);
    d
}

impl FakeRplidar {
    /// The answer to a GET_LIDAR_CONF request (the entry echoed, then its data), or `None` for
    /// an entry or mode it does not know.
    fn conf_answer(&self, request: &[u8]) -> Option<Vec<u8>> {
        let b = request.get(3..7)?;
        let entry = u32::from_le_bytes([b[0], b[1], b[2], b[3]]);
        let mode = request.get(7..9).map(|m| usize::from(u16::from_le_bytes([m[0], m[1]])));
        let of_mode = || mode.and_then(|m| self.modes.get(m));
        let q8 = |v: f64| ((v * 256.0).round() as u32).to_le_bytes().to_vec();
        let data = match entry {
            0x70 => (self.modes.len() as u16).to_le_bytes().to_vec(),
            0x7C => self.typical_mode.to_le_bytes().to_vec(),
            0x71 => q8(of_mode()?.1),
            0x74 => q8(of_mode()?.2),
            0x75 => vec![of_mode()?.3],
            0x7F => [of_mode()?.0.as_bytes(), &[0]].concat(),
            _ => return None,
        };
        Some([entry.to_le_bytes().to_vec(), data].concat())
    }

    /// Whether it streams capsules.
    pub fn scanning(&self) -> bool {
        self.scanning
    }

    /// Bytes from the host: the answers to the requests they complete.
    pub fn on_bytes(&mut self, bytes: &[u8]) -> Vec<u8> {
        self.requests.extend_from_slice(bytes);
        let mut out = Vec::new();
        loop {
            let Some(at) = self.requests.iter().position(|&b| b == 0xA5) else {
                self.requests.clear();
                break;
            };
            self.requests.drain(..at);
            let Some(&cmd) = self.requests.get(1) else { break };
            // Commands with the 0x80 bit carry a size, a payload and a checksum.
            let len = if cmd & 0x80 != 0 {
                let Some(&size) = self.requests.get(2) else { break };
                4 + usize::from(size)
            } else {
                2
            };
            if self.requests.len() < len {
                break;
            }
            let request: Vec<u8> = self.requests.drain(..len).collect();
            if cmd & 0x80 != 0 && request.iter().fold(0u8, |x, b| x ^ b) != 0 {
                // A bad checksum: the device ignores the request.
                continue;
            }
            self.handled += 1;
            match cmd {
                command::GET_INFO => {
                    out.extend(descriptor(20, false, answer::DEVICE_INFO));
                    out.extend_from_slice(&self.info);
                }
                command::GET_HEALTH => {
                    out.extend(descriptor(3, false, answer::DEVICE_HEALTH));
                    out.push(self.health.0);
                    out.extend_from_slice(&self.health.1.to_le_bytes());
                }
                command::GET_SAMPLERATE => {
                    out.extend(descriptor(4, false, answer::SAMPLE_RATE));
                    out.extend_from_slice(&self.sample_rate_us.0.to_le_bytes());
                    out.extend_from_slice(&self.sample_rate_us.1.to_le_bytes());
                }
                command::GET_LIDAR_CONF => {
                    let Some(data) = self.conf_answer(&request) else {
                        self.handled -= 1;
                        continue;
                    };
                    out.extend(descriptor(data.len() as u32, false, answer::LIDAR_CONF));
                    out.extend(data);
                }
                command::MOTOR_SPEED => {
                    if let Some(b) = request.get(3..5) {
                        self.motor_rpm = u16::from_le_bytes([b[0], b[1]]);
                    }
                }
                command::EXPRESS_SCAN => {
                    self.scan_mode = request.get(3).copied();
                    let kind = if self.legacy_express { answer::CAPSULED } else { answer::DENSE_CAPSULED };
                    out.extend(descriptor(84, true, kind));
                    self.scanning = true;
                }
                command::STOP | command::RESET => self.scanning = false,
                _ => self.handled -= 1,
            }
        }
        out
    }

    /// One turn as capsules (dense, or legacy express with no angle compensation):
    /// `distances_mm` evenly spread clockwise from `start_deg` (a multiple of 40, or of 32, of
    /// them; the first capsule carries the new-scan flag).
    pub fn turn(&self, start_deg: f64, distances_mm: &[u16]) -> Vec<u8> {
        let n = distances_mm.len();
        let per_capsule = if self.legacy_express { EXPRESS_SAMPLES } else { DENSE_DISTANCES };
        let mut out = Vec::with_capacity(n / per_capsule * CAPSULE_BYTES);
        for (k, chunk) in distances_mm.chunks_exact(per_capsule).enumerate() {
            let at_deg = (start_deg + 360.0 * (k * per_capsule) as f64 / n as f64).rem_euclid(360.0);
            let capsule = if self.legacy_express {
                chunk.try_into().map(|c| express_capsule(at_deg, k == 0, c))
            } else {
                chunk.try_into().map(|c| dense_capsule(at_deg, k == 0, c))
            };
            if let Ok(capsule) = capsule {
                out.extend_from_slice(&capsule);
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_robot::rplidar::{request, CapsuleStream, Command, Descriptor, DeviceInfo, Health, SampleRate};

    include!("../../robot/golden/rplidar.rs");

    #[test]
    fn capsules_and_answers_match_the_golden_bytes() {
        let dense: [u16; DENSE_DISTANCES] = std::array::from_fn(|i| 250 + 100 * i as u16);
        assert_eq!(dense_capsule(90.0, true, &dense).to_vec(), hex(DENSE_90));
        let express: [u16; EXPRESS_SAMPLES] = std::array::from_fn(|i| 1000 + 37 * i as u16);
        assert_eq!(express_capsule(123.5, false, &express).to_vec(), hex(EXPRESS_123_5));
        let mut lidar = FakeRplidar::default();
        assert_eq!(lidar.on_bytes(&[0xA5, command::GET_HEALTH]), HEALTH_GOOD);
        let streaming = lidar.on_bytes(&EXPRESS_SCAN_MODE_0);
        assert_eq!(streaming, [0xA5, 0x5A, 0x54, 0x00, 0x00, 0x40, answer::DENSE_CAPSULED]);
        assert!(lidar.scanning());
    }

    #[test]
    fn it_answers_the_queries_with_their_descriptors() {
        let mut lidar = FakeRplidar::default();
        let mut bytes = request(Command::GetHealth, &[]).expect("valid");
        bytes.extend(request(Command::GetInfo, &[]).expect("valid"));
        bytes.extend(request(Command::GetSampleRate, &[]).expect("valid"));
        let out = lidar.on_bytes(&bytes);
        let health = Descriptor::decode(&out).expect("descriptor");
        assert_eq!((health.length, health.data_type), (3, answer::DEVICE_HEALTH));
        assert_eq!(Health::decode(&out[7..]).expect("health"), Health { status: 0, error_code: 0 });
        let info = Descriptor::decode(&out[10..]).expect("descriptor");
        assert_eq!(info.length, 20);
        assert_eq!(DeviceInfo::decode(&out[17..]).expect("info").model, 0x61);
        assert_eq!(SampleRate::decode(&out[44..]).expect("rate").express_us, 31);
        assert_eq!(lidar.handled, 3);
    }

    #[test]
    fn a_turn_streams_as_capsules_the_host_decodes_back() {
        let mut lidar = FakeRplidar::default();
        // The request arrives split, after noise; a corrupt request is ignored.
        assert!(lidar.on_bytes(&[0x00, 0x13]).is_empty());
        assert!(lidar.on_bytes(&[0xA5, 0x82, 0x05, 0, 0, 0, 0, 0, 0x23]).is_empty(), "bad checksum");
        let express = request(Command::ExpressScan, &[0, 0, 0, 0, 0]).expect("valid");
        let answer_bytes = [lidar.on_bytes(&express[..3]), lidar.on_bytes(&express[3..])].concat();
        let descriptor = Descriptor::decode(&answer_bytes).expect("descriptor");
        assert_eq!((descriptor.length, descriptor.send_mode, descriptor.data_type), (84, 1, answer::DENSE_CAPSULED));
        assert!(lidar.scanning());
        let distances: Vec<u16> = (0..3200).map(|i| 500 + (i % 700) as u16).collect();
        let mut stream = CapsuleStream::new();
        let first = stream.push(&lidar.turn(0.0, &distances));
        // The last capsule waits for the next turn's first.
        assert_eq!(first.len(), 3200 - DENSE_DISTANCES);
        let next = stream.push(&lidar.turn(0.0, &distances));
        assert_eq!(next.len(), 3200 - DENSE_DISTANCES + DENSE_DISTANCES);
        for (i, m) in first.iter().enumerate() {
            assert!((m.angle_deg - 360.0 * i as f64 / 3200.0).abs() < 0.02, "{i}: {m:?}");
            assert_eq!(m.distance_mm, f64::from(distances[i]));
        }
        assert!(first[0].start && !first[1].start);
        lidar.on_bytes(&request(Command::Stop, &[]).expect("valid"));
        assert!(!lidar.scanning());
    }
}
