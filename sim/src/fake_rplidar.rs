//! A fake RPLidar S3 on its serial line, sans-IO: it answers GET_INFO, GET_HEALTH,
//! GET_SAMPLERATE and the typical scan mode (GET_LIDAR_CONF) with their descriptors, takes the
//! motor speed, starts streaming dense capsules on EXPRESS_SCAN and stops on STOP (a request with a bad checksum is ignored, as the device does), and turns a
//! synthesised turn of measurements into the capsules the device sends. The serial tests put it
//! behind a pseudo-terminal and corrupt or drop bytes on the way.

use swarm_agent::rplidar::protocol::{answer, Command, DenseCapsule, ExpressCapsule, DENSE_CABINS, EXPRESS_SAMPLES};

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
                c if c == Command::GetInfo as u8 => {
                    out.extend(descriptor(20, false, answer::DEVICE_INFO));
                    out.extend_from_slice(&self.info);
                }
                c if c == Command::GetHealth as u8 => {
                    out.extend(descriptor(3, false, answer::DEVICE_HEALTH));
                    out.push(self.health.0);
                    out.extend_from_slice(&self.health.1.to_le_bytes());
                }
                c if c == Command::GetSampleRate as u8 => {
                    out.extend(descriptor(4, false, answer::SAMPLE_RATE));
                    out.extend_from_slice(&self.sample_rate_us.0.to_le_bytes());
                    out.extend_from_slice(&self.sample_rate_us.1.to_le_bytes());
                }
                c if c == Command::GetLidarConf as u8 => {
                    let Some(data) = self.conf_answer(&request) else {
                        self.handled -= 1;
                        continue;
                    };
                    out.extend(descriptor(data.len() as u32, false, answer::LIDAR_CONF));
                    out.extend(data);
                }
                c if c == Command::MotorSpeed as u8 => {
                    if let Some(b) = request.get(3..5) {
                        self.motor_rpm = u16::from_le_bytes([b[0], b[1]]);
                    }
                }
                c if c == Command::ExpressScan as u8 => {
                    self.scan_mode = request.get(3).copied();
                    let kind = if self.legacy_express { answer::CAPSULED } else { answer::DENSE_CAPSULED };
                    out.extend(descriptor(84, true, kind));
                    self.scanning = true;
                }
                c if c == Command::Stop as u8 || c == Command::Reset as u8 => self.scanning = false,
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
        if self.legacy_express {
            let mut out = Vec::with_capacity(n / EXPRESS_SAMPLES * 84);
            for (k, chunk) in distances_mm.chunks_exact(EXPRESS_SAMPLES).enumerate() {
                let mut samples = [(0.0, 0.0); EXPRESS_SAMPLES];
                for (s, &d) in samples.iter_mut().zip(chunk) {
                    *s = (f64::from(d), 0.0);
                }
                let capsule = ExpressCapsule {
                    start_angle_deg: (start_deg + 360.0 * (k * EXPRESS_SAMPLES) as f64 / n as f64).rem_euclid(360.0),
                    start: k == 0,
                    samples,
                };
                out.extend_from_slice(&capsule.encode());
            }
            return out;
        }
        let mut out = Vec::with_capacity(n / DENSE_CABINS * 84);
        for (k, chunk) in distances_mm.chunks_exact(DENSE_CABINS).enumerate() {
            let mut distances = [0u16; DENSE_CABINS];
            distances.copy_from_slice(chunk);
            let capsule = DenseCapsule {
                start_angle_deg: (start_deg + 360.0 * (k * DENSE_CABINS) as f64 / n as f64).rem_euclid(360.0),
                start: k == 0,
                distances_mm: distances,
            };
            out.extend_from_slice(&capsule.encode());
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use swarm_agent::rplidar::protocol::{request, CapsuleStream, Descriptor, DeviceInfo, Health, SampleRate};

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
        assert_eq!(first.len(), 3200 - DENSE_CABINS);
        let next = stream.push(&lidar.turn(0.0, &distances));
        assert_eq!(next.len(), 3200 - DENSE_CABINS + DENSE_CABINS);
        for (i, m) in first.iter().enumerate() {
            assert!((m.angle_deg - 360.0 * i as f64 / 3200.0).abs() < 0.02, "{i}: {m:?}");
            assert_eq!(m.distance_mm, f64::from(distances[i]));
        }
        assert!(first[0].start && !first[1].start);
        lidar.on_bytes(&request(Command::Stop, &[]).expect("valid"));
        assert!(!lidar.scanning());
    }
}
