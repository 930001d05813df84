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
    Scan { robot_id: RobotId(1), incarnation: 1, message_id: 1, stamp_ns: Stamp(1), range_min_m: 0.05, range_max_m: 40.0, points: ScanPoints(points) }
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

fn bench_scan(c: &mut Criterion) {
    let message = scan(3_200);
    let bytes = message.encode().expect("valid");
    let mut group = c.benchmark_group("scan_3200_points");
    group.throughput(Throughput::Bytes(bytes.len() as u64));
    group.bench_function("encode", |b| b.iter(|| black_box(&message).encode().expect("valid")));
    group.bench_function("decode", |b| b.iter(|| SimMessage::decode(black_box(&bytes)).expect("valid")));
    group.finish();
}

criterion_group!(benches, bench_probe, bench_scan);
criterion_main!(benches);
