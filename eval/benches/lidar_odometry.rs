//! Time per scan of the agent's LiDAR odometry on the simulator's 3,200-point RPLidar S3 scans
//! (default arena, robot 1 driving a figure eight at 0.3 m/s), one core: the localizer's whole
//! scan path (cloud, deskew, cell means, point-to-line ICP, threshold, keyframe rule) after the
//! map has been built from the first second of scans. The wheel prior is the true motion
//! between the scans and the deskew twist the true mean twist over the revolution (the
//! localizer takes both from wheel odometry), so the bench times the registration, not the
//! wheel odometry. The odometry state is cloned before and dropped after the timed part.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use swarm_agent::lidar::{Cloud, LidarOdometry, LidarOdometryConfig};
use swarm_eval::true_motion_prior;
use swarm_protocols::{Pose2, RobotId, Scan, Stamp};
use swarm_sim::engine::SimConfig;
use swarm_sim::script::{scans_with_truth, ScriptConfig, Trajectory};
use swarm_sim::world::World;

/// Robot 1's scans over `seconds`, each with the true pose at its stamp.
fn scans(seconds: u64) -> Vec<(Scan, Pose2)> {
    let world = World::default_arena().expect("the default arena is valid");
    let script = ScriptConfig { max_speed_m_s: 0.3, ..ScriptConfig::default() };
    let until = Stamp(seconds * 1_000_000_000);
    scans_with_truth(world, SimConfig::default(), Trajectory::FigureEight, script, until, RobotId(1))
        .expect("the drive runs")
}

fn cloud(scan: &Scan, config: &LidarOdometryConfig) -> Cloud {
    Cloud::from_scan(scan, config.range_min_m, config.range_max_m)
}

fn per_scan(c: &mut Criterion) {
    let scans = scans(12);
    let config = LidarOdometryConfig::default();
    let mut odometry = LidarOdometry::new(config.clone());
    let prior = |k: usize| true_motion_prior(&scans, k).expect("scan k exists");
    // The first second builds the map; the bench then cycles through the following scans,
    // each registered by a copy of the odometry as it stood before that scan.
    let mut primed = Vec::new();
    for (k, (scan, _)) in scans.iter().enumerate() {
        if k >= 10 && k + 1 < scans.len() {
            primed.push((odometry.clone(), k));
        }
        odometry.process(scan.stamp, &cloud(scan, &config), &prior(k)).expect("registers");
    }
    let mut next = 0;
    c.bench_function("lidar odometry: one 3,200-point scan, default arena, 0.3 m/s", |b| {
        b.iter_batched(
            || {
                let (state, k) = primed[next % primed.len()].clone();
                next += 1;
                (state, k, prior(k))
            },
            |(mut state, k, prior)| {
                let scan = &scans[k].0;
                let iterations =
                    state.process(scan.stamp, &cloud(scan, &config), &prior).expect("registers").iterations;
                (state, iterations)
            },
            BatchSize::SmallInput,
        )
    });
}

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(30);
    targets = per_scan
}
criterion_main!(benches);
