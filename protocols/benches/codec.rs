//! Encode and decode of a Probe (the message every robot sends 10–50 times a second), and of a
//! full 3,200-point scan (the heaviest simulator stream).
//!
//! `cargo bench -p swarm-protocols --bench codec`

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use swarm_protocols::examples::swarm_examples;
use swarm_protocols::*;

fn probe() -> SwarmMessage {
    swarm_examples().into_iter().map(|(_, m)| m).find(|m| m.kind() == "probe").expect("a probe example")
}

fn scan(points: u32) -> SimMessage {
    let points = (0..points)
        .map(|i| ScanPoint {
            angle_rad: i as f32 * (std::f32::consts::TAU / points as f32),
            range_m: 0.5 + (i % 97) as f32 * 0.01,
            offset_ns: i * 31_250,
            intensity: 40,
        })
        .collect();
    Scan {
        robot_id: RobotId(1),
        incarnation: 1,
        message_id: 1,
        stamp: Stamp(1),
        range_min_m: 0.05,
        range_max_m: 40.0,
        points: ScanPoints(points),
    }
    .into()
}

fn bench_probe(c: &mut Criterion) {
    let message = probe();
    let bytes = message.encode().expect("valid");
    let swarm = SwarmName::new("lab").expect("valid");
    let key = Topic::Probe(RobotId(3)).key(&swarm);
    let mut group = c.benchmark_group("probe");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.bench_function("encode", |b| b.iter(|| black_box(&message).encode().expect("valid")));
    group.bench_function("decode", |b| b.iter(|| SwarmMessage::decode(black_box(&bytes)).expect("valid")));
    group.bench_function("decode_on_key", |b| {
        b.iter(|| decode_on_key(&swarm, black_box(&key), black_box(&bytes)).expect("valid"))
    });
    group.finish();
}

/// The same probe as a plain serde-derived struct with no validation at all: the reference our
/// strict codec is measured against.
mod reference {
    #[derive(serde::Serialize, serde::Deserialize)]
    pub struct Pose {
        pub x: f64,
        pub y: f64,
        pub theta: f64,
    }
    #[derive(serde::Serialize, serde::Deserialize)]
    pub struct Probe {
        pub v: u64,
        pub kind: String,
        pub robot_id: u32,
        pub incarnation: u64,
        pub message_id: u64,
        pub stamp: u64,
        pub pose: Pose,
        pub covariance: [[f64; 3]; 3],
        pub source: String,
    }
}

fn bench_reference(c: &mut Criterion) {
    let bytes = probe().encode().expect("valid");
    let message: reference::Probe = serde_json::from_slice(&bytes).expect("same layout");
    let mut group = c.benchmark_group("probe_serde_derive_reference");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.bench_function("encode", |b| b.iter(|| serde_json::to_vec(black_box(&message)).expect("valid")));
    group.bench_function("decode", |b| {
        b.iter(|| serde_json::from_slice::<reference::Probe>(black_box(&bytes)).expect("valid"))
    });
    group.finish();
}

fn bench_scan(c: &mut Criterion) {
    let message = scan(3_200);
    let bytes = message.encode().expect("valid");
    let mut group = c.benchmark_group("scan_3200_points");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.bench_function("encode", |b| b.iter(|| black_box(&message).encode().expect("valid")));
    group.bench_function("decode", |b| b.iter(|| SimMessage::decode(black_box(&bytes)).expect("valid")));
    group.finish();
}

criterion_group!(benches, bench_probe, bench_reference, bench_scan);
criterion_main!(benches);
