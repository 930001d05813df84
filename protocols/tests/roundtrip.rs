//! Every message survives encode → decode exactly, floats included, and encodes to the same
//! bytes again: for the documented examples and for thousands of random ones.

use swarm_protocols::examples::{sim_examples, swarm_examples};
use swarm_protocols::*;

/// A small deterministic generator (xorshift64*), so failures reproduce.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    /// Any finite f64, every exponent equally likely: subnormals, huge values, -0.0.
    fn any_finite(&mut self) -> f64 {
        loop {
            let v = f64::from_bits(self.next_u64());
            if v.is_finite() {
                return v;
            }
        }
    }
    /// A finite f64 of moderate magnitude with random mantissa bits (so products stay finite).
    fn moderate(&mut self) -> f64 {
        let mantissa = (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64;
        let exponent = (self.next_u64() % 60) as i32 - 40;
        let sign = if self.next_u64() % 2 == 0 { 1.0 } else { -1.0 };
        sign * mantissa * 2f64.powi(exponent)
    }
    fn any_f32(&mut self) -> f32 {
        loop {
            let v = f32::from_bits(self.next_u64() as u32);
            if v.is_finite() {
                return v;
            }
        }
    }
    fn below(&mut self, n: u64) -> u64 {
        self.next_u64() % n
    }
}

fn random_pose(rng: &mut Rng) -> Pose2 {
    Pose2::new(rng.any_finite(), rng.any_finite(), rng.any_finite())
}

/// A · Aᵀ, symmetrised: positive semi-definite by construction.
fn random_covariance3(rng: &mut Rng) -> Covariance3 {
    let a: [[f64; 3]; 3] = std::array::from_fn(|_| std::array::from_fn(|_| rng.moderate()));
    let mut p = [[0.0; 3]; 3];
    for i in 0..3 {
        for j in 0..3 {
            p[i][j] = (0..3).map(|k| a[i][k] * a[j][k]).sum();
        }
    }
    Covariance3::symmetrized(p).expect("A·Aᵀ is positive semi-definite")
}

fn random_covariance2(rng: &mut Rng) -> Covariance2 {
    let (a, b, c) = (rng.moderate(), rng.moderate(), rng.moderate());
    Covariance2::symmetrized([[a * a + b * b, b * c], [b * c, c * c]]).expect("positive semi-definite")
}

fn random_swarm_message(rng: &mut Rng) -> SwarmMessage {
    let robot_id = RobotId(rng.next_u64() as u32);
    let incarnation = rng.next_u64();
    let message_id = rng.next_u64();
    let stamp = Stamp(rng.next_u64());
    let term = rng.next_u64();
    match rng.below(7) {
        0 => Probe {
            robot_id,
            incarnation,
            message_id,
            stamp,
            pose: random_pose(rng),
            covariance: random_covariance3(rng),
            source: PoseSource::ALL[rng.below(5) as usize],
        }
        .into(),
        1 => GroundTruth {
            robot_id,
            marker_id: rng.next_u64() as u32,
            camera_id: rng.next_u64() as u32,
            incarnation,
            message_id,
            stamp,
            pose: random_pose(rng),
            covariance: random_covariance3(rng),
        }
        .into(),
        2 => ObjectDetected {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            position: Point2::new(rng.any_finite(), rng.any_finite()),
            position_covariance: random_covariance2(rng),
            radius_m: rng.any_finite().abs(),
            radius_variance_m2: rng.any_finite().abs(),
        }
        .into(),
        3 => Task {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            object: Point2::new(rng.any_finite(), rng.any_finite()),
        }
        .into(),
        4 => TaskConflict {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            priority_queue: (0..rng.below(MAX_SWARM_ROBOTS as u64 + 1))
                .map(|_| RobotId(rng.next_u64() as u32))
                .collect(),
        }
        .into(),
        5 => TaskSuccessful {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            task_master: RobotId(rng.next_u64() as u32),
        }
        .into(),
        _ => PathFollowing {
            robot_id,
            incarnation,
            message_id,
            term,
            stamp,
            paths: (0..rng.below(4))
                .map(|_| RobotPath {
                    robot_id: RobotId(rng.next_u64() as u32),
                    depart_ns: Stamp(rng.next_u64()),
                    waypoints: (0..rng.below(40)).map(|_| random_pose(rng)).collect(),
                })
                .collect(),
            acks: (0..rng.below(4))
                .map(|_| TaskAck { robot_id: RobotId(rng.next_u64() as u32), stamp: Stamp(rng.next_u64()) })
                .collect(),
        }
        .into(),
    }
}

fn random_sim_message(rng: &mut Rng) -> SimMessage {
    let robot_id = RobotId(rng.next_u64() as u32);
    let incarnation = rng.next_u64();
    let message_id = rng.next_u64();
    let stamp = Stamp(rng.next_u64());
    match rng.below(5) {
        0 => {
            let mut offset = 0u32;
            let points = (0..rng.below(500))
                .map(|_| {
                    offset = offset.saturating_add(rng.below(100_000) as u32);
                    ScanPoint {
                        angle_rad: rng.any_f32(),
                        range_m: rng.any_f32().abs(),
                        offset_ns: offset,
                        intensity: rng.next_u64() as u8,
                    }
                })
                .collect();
            let range_min_m = rng.moderate().abs();
            Scan {
                robot_id,
                incarnation,
                message_id,
                stamp,
                range_min_m,
                range_max_m: range_min_m + rng.moderate().abs(),
                points: ScanPoints(points),
            }
            .into()
        }
        1 => WheelReadings {
            robot_id,
            incarnation,
            message_id,
            stamp,
            wheels: (0..rng.below(9))
                .map(|_| WheelReading {
                    stamp: Stamp(rng.next_u64()),
                    position_raw: rng.below(1024) as u16,
                    speed_raw: rng.below(2048) as u16,
                    load_raw: rng.below(2048) as u16,
                })
                .collect(),
        }
        .into(),
        2 => WheelCommands {
            robot_id,
            incarnation,
            message_id,
            stamp,
            moving_speed_raw: (0..rng.below(9)).map(|_| rng.below(2048) as u16).collect(),
        }
        .into(),
        3 => SimClock { incarnation, message_id, stamp }.into(),
        _ => TruePoses {
            incarnation,
            message_id,
            stamp,
            robots: (0..rng.below(10))
                .map(|_| RobotPose { robot_id: RobotId(rng.next_u64() as u32), pose: random_pose(rng) })
                .collect(),
        }
        .into(),
    }
}

#[test]
fn every_documented_example_round_trips() {
    let swarm = swarm_examples();
    let sim = sim_examples();
    let mut kinds: Vec<&str> = swarm.iter().map(|(_, m)| m.kind()).chain(sim.iter().map(|(_, m)| m.kind())).collect();
    kinds.sort();
    let mut all: Vec<&str> = SwarmMessage::KINDS.iter().chain(SimMessage::KINDS).copied().collect();
    all.sort();
    assert_eq!(kinds, all, "one example of every kind");
    for (_, message) in swarm {
        let bytes = message.encode().expect("valid example encodes");
        assert_eq!(SwarmMessage::decode(&bytes).expect("decodes"), message);
    }
    for (_, message) in sim {
        let bytes = message.encode().expect("valid example encodes");
        assert_eq!(SimMessage::decode(&bytes).expect("decodes"), message);
    }
}

#[test]
fn random_swarm_messages_round_trip_bit_exactly() {
    let mut rng = Rng(0x5eed_0001);
    for _ in 0..5_000 {
        let message = random_swarm_message(&mut rng);
        let bytes = message.encode().expect("valid message encodes");
        let decoded =
            SwarmMessage::decode(&bytes).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&bytes)));
        assert_eq!(decoded, message);
        assert_eq!(decoded.encode().expect("re-encodes"), bytes, "same bytes again, so every float bit survived");
    }
}

#[test]
fn random_sim_messages_round_trip_bit_exactly() {
    let mut rng = Rng(0x5eed_0002);
    for _ in 0..2_000 {
        let message = random_sim_message(&mut rng);
        let bytes = message.encode().expect("valid message encodes");
        let decoded = SimMessage::decode(&bytes).unwrap_or_else(|e| panic!("{e}: {}", String::from_utf8_lossy(&bytes)));
        assert_eq!(decoded, message);
        assert_eq!(decoded.encode().expect("re-encodes"), bytes);
    }
}

#[test]
fn negative_zero_and_subnormals_keep_their_bits() {
    let probe = Probe {
        robot_id: RobotId(1),
        incarnation: 0,
        message_id: 0,
        stamp: Stamp(0),
        pose: Pose2::new(-0.0, f64::MIN_POSITIVE / 3.0, f64::MAX),
        covariance: Covariance3::from_diagonal([5e-324, 0.0, f64::MAX]).expect("valid"),
        source: PoseSource::SimTruth,
    };
    let bytes = SwarmMessage::from(probe.clone()).encode().expect("encodes");
    let SwarmMessage::Probe(back) = SwarmMessage::decode(&bytes).expect("decodes") else { panic!("kind changed") };
    assert_eq!(back.pose.x.to_bits(), (-0.0f64).to_bits());
    assert_eq!(back.pose.y.to_bits(), (f64::MIN_POSITIVE / 3.0).to_bits());
    assert_eq!(back.covariance.get(0, 0).to_bits(), 5e-324f64.to_bits());
}

#[test]
fn every_example_is_accepted_on_its_own_key() {
    let swarm = SwarmName::new("lab").expect("valid");
    for (key, payload) in examples::encoded_examples(&swarm).expect("examples are valid") {
        let (topic, _) = decode_on_key(&swarm, &key, &payload).unwrap_or_else(|e| panic!("{key}: {e}"));
        assert_eq!(topic.key(&swarm), key);
    }
}
